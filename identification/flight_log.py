"""A cleaned flight log, the record every log reader returns, and its error.

The readers (:mod:`wievle_ocp.identification.logs` for CSV/NPZ,
:mod:`wievle_ocp.identification.vehicle_log` for a vehicle's .tlog / .BIN) build a
:class:`FlightLog` through :func:`clean` and raise a ``LogError`` (this module's, or
:class:`wievle_ocp.vehicle_logs.LogError`: both are ``InputError``s, one line on the
command line); this module sits below both so that neither imports the other's reader.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wievle_ocp.models.validation import InputError

CHANNELS = ("z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")


class LogError(InputError):
    """A log that cannot be used; the message names the file, the column or message type
    and the reason."""


@dataclass(frozen=True)
class FlightLog:
    """One cleaned log.

    Attributes
    ----------
    source : str
        File it came from.
    t : (n,) array
        Time [s], strictly increasing.
    pwm : (n, 4) array
        ESC pulse widths [us]; row k acts from t[k] to t[k + 1].
    y : (n, 10) array
        Measurements in :data:`CHANNELS` order, SI (rad for angles, yaw unwrapped);
        NaN where a channel has no sample.
    reordered : int
        Samples that were out of time order in the file (sorted).
    duplicates : int
        Samples dropped for repeating a timestamp.
    """

    source: str
    t: np.ndarray
    pwm: np.ndarray
    y: np.ndarray
    reordered: int = 0
    duplicates: int = 0


def clean(source: str, t: np.ndarray, pwm: np.ndarray, y: np.ndarray) -> FlightLog:
    """Sort by time, drop repeated timestamps, unwrap the yaw channel."""
    if len(t) < 2:
        raise LogError(f"{source}: fewer than 2 samples")
    order = np.argsort(t, kind="stable")
    reordered = int(np.count_nonzero(order != np.arange(len(t))))
    t, pwm, y = t[order], pwm[order], y[order].copy()
    keep = np.r_[True, np.diff(t) > 0.0]
    t, pwm, y = t[keep], pwm[keep], y[keep]
    yaw = y[:, CHANNELS.index("psi")]
    finite = np.isfinite(yaw)
    yaw[finite] = np.unwrap(yaw[finite])
    return FlightLog(source, t, pwm, y, reordered, int(np.count_nonzero(~keep)))
