"""One message type's samples on the autopilot clock, and taking them onto another grid."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

# A channel is missing where two samples are more than this many median intervals apart
# (one dropped telemetry message is tolerated, a stream that stopped is not).
GAP_INTERVALS = 2.5


@dataclass(frozen=True)
class Series:
    """Samples of one message type.

    Attributes
    ----------
    t : (n,) array
        Autopilot time [s] (time since the autopilot booted), non-decreasing.
    fields : mapping of str to (n,) array
        The message's numeric fields in the log's own units (MAVLink or DataFlash).
    """

    t: np.ndarray
    fields: Mapping[str, np.ndarray]

    def __len__(self) -> int:
        return len(self.t)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.fields[name]

    @property
    def rate_hz(self) -> float:
        """Median sample rate [Hz] (NaN with fewer than two distinct instants)."""
        dt = np.diff(self.t)
        dt = dt[dt > 0.0]
        return float(1.0 / np.median(dt)) if dt.size else float("nan")

    @property
    def interval_s(self) -> float:
        """Median sample interval [s] (NaN with fewer than two distinct instants)."""
        return 1.0 / self.rate_hz

    def at(self, grid: np.ndarray, hold: bool = False) -> np.ndarray:
        """The fields (len(grid), k), in field order, at ``grid`` [s]: linear between
        samples, or held (``hold``, zero-order), and NaN where the samples are more than
        :data:`GAP_INTERVALS` median intervals apart (the channel is missing there)."""
        values = np.column_stack(list(self.fields.values()))
        gap = GAP_INTERVALS * self.interval_s
        return sample_hold(self.t, values, grid, gap) if hold else \
            sample_linear(self.t, values, grid, gap)


def sample_linear(t: np.ndarray, values: np.ndarray, grid: np.ndarray,
                  max_gap_s: float) -> np.ndarray:
    """Linear interpolation of ``values`` (n, ...) at ``grid`` instants, NaN where the two
    neighbouring samples are more than ``max_gap_s`` apart or the instant lies outside the
    samples: a channel is trusted within its own sample interval only."""
    values = np.asarray(values, dtype=float)
    out = np.full((len(grid),) + values.shape[1:], np.nan)
    n = len(t)
    if n == 0:
        return out
    j = np.searchsorted(t, grid, side="right")          # t[j - 1] <= grid < t[j]
    lo, hi = np.clip(j - 1, 0, n - 1), np.clip(j, 0, n - 1)
    gap = t[hi] - t[lo]
    ok = ((j >= 1) & (j <= n - 1) & (gap <= max_gap_s)) | (grid == t[-1])
    w = np.where(gap > 0.0, (grid - t[lo]) / np.where(gap > 0.0, gap, 1.0), 0.0)
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    est = values[lo] * (1.0 - w) + values[hi] * w
    out[ok] = est[ok]
    return out


def sample_hold(t: np.ndarray, values: np.ndarray, grid: np.ndarray,
                max_age_s: float) -> np.ndarray:
    """Zero-order hold of ``values`` (n, ...) at ``grid``: the latest sample at or before each
    instant (as an ESC holds the last pulse width), NaN before the first sample or when the
    latest is older than ``max_age_s``."""
    values = np.asarray(values, dtype=float)
    out = np.full((len(grid),) + values.shape[1:], np.nan)
    j = np.searchsorted(t, grid, side="right") - 1
    ok = (j >= 0)
    ok[ok] &= (grid[ok] - t[j[ok]]) <= max_age_s
    out[ok] = values[j[ok]]
    return out


def running_median(x: np.ndarray, window: int) -> np.ndarray:
    """Median of the ``window`` (odd) values centred on each value of ``x``, the ends
    padded with the first and last values."""
    if len(x) == 0:
        return np.asarray(x, dtype=float)
    padded = np.pad(np.asarray(x, dtype=float), window // 2, mode="edge")
    return np.median(np.lib.stride_tricks.sliding_window_view(padded, window), axis=1)
