"""Flight logs for identification: reading, cleaning, segments and measurement noise.

A log is what a vehicle records: the ESC pulse widths it sent (the input) and its
measurements (``CHANNELS``): depth, attitude (roll, pitch, yaw), body velocity (a DVL)
and body rates (the gyro). These formats are read:

- ``timeseries.csv`` / ``timeseries.npz`` as ``wievle sim`` writes them
  (:meth:`wievle_ocp.results.SimResult.columns`): ``t_s``, ``pwm_1..4`` (or, without them,
  ``T_cmd_1..4`` passed through the output layer's ESC map), and the channels from the
  true-state columns (``source="truth"``) or from the EKF estimate ``*_hat``
  (``source="estimate"``, what an autopilot logs). A simulated log holds the true states;
  :func:`add_noise` gives them the sensors' white noise, so that a simulated run looks
  like a measured one.
- a vehicle's own log, ArduSub telemetry ``.tlog`` or DataFlash ``.BIN``, through the
  reader of every command that takes one, :func:`wievle_ocp.vehicle_logs.read_log`
  (:mod:`wievle_ocp.identification.vehicle_log`: its usable stretches on the attitude grid,
  the preset's thrusters mapped to the log's motors).

Cleaning (:func:`~wievle_ocp.identification.flight_log.clean`, every format): samples are
sorted by time (a stable sort), repeated timestamps keep their first sample, and
:func:`segments` splits the log at gaps (an interval longer than 1.5 times the median)
and where the hull is within ``SURFACE_MARGIN_M`` of breaking the surface (the
identification model is the fully submerged one). A file that cannot be read, lacks a
column or message, or holds NaN is rejected with a ``LogError``
(:mod:`wievle_ocp.identification.flight_log`) naming the file, the column or message type
and the reason, in one line.
"""

from __future__ import annotations

import csv
import math
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from wievle_ocp.estimation.sensors import SensorSpecs
from wievle_ocp.identification.flight_log import CHANNELS, FlightLog, LogError, clean
from wievle_ocp.models.output_layer import OutputLayer
from wievle_ocp.models.params import VehicleParams

SURFACE_MARGIN_M = 0.05
GAP_FACTOR = 1.5
# ASSUMED: roll and pitch from the autopilot's AHRS, 0.2 deg white (1 sigma); no attitude
# sensor in estimation/sensors.py gives them directly.
ATTITUDE_NOISE_RAD = math.radians(0.2)


def segments(log: FlightLog, radius_m: float) -> list[tuple[int, int]]:
    """Index ranges [start, stop) of the pieces the shooting intervals may span.

    A new piece starts after a gap (an interval longer than ``GAP_FACTOR`` times the median
    interval) and after samples whose logged depth puts the hull within
    ``SURFACE_MARGIN_M`` of the surface (those samples are left out). Pieces shorter than
    10 samples are dropped.
    """
    dt = np.diff(log.t)
    nominal = float(np.median(dt))
    z = log.y[:, CHANNELS.index("z")]
    usable = ~(np.isfinite(z) & (z < radius_m + SURFACE_MARGIN_M))
    breaks = np.r_[False, dt > GAP_FACTOR * nominal]
    out: list[tuple[int, int]] = []
    start = None
    for k in range(len(log.t)):
        if start is not None and (breaks[k] or not usable[k]):
            out.append((start, k))
            start = None
        if start is None and usable[k]:
            start = k
    if start is not None:
        out.append((start, len(log.t)))
    return [(a, b) for a, b in out if b - a >= 10]


@dataclass(frozen=True)
class MeasurementNoise:
    """White measurement noise per channel, 1 sigma, at the log's sample rate (SI).

    Built by :meth:`from_specs` from :mod:`wievle_ocp.estimation.sensors`: depth from the Bar30
    spec (noise and quantisation, ``DepthSpec.variance``), yaw from the compass, body
    velocity from the DVL, body rates from the gyro's noise density N as N sqrt(f_s) (white
    noise of density N sampled at f_s), roll and pitch ``ATTITUDE_NOISE_RAD`` (ASSUMED).
    """

    sigma: tuple[float, ...]

    @classmethod
    def from_specs(cls, specs: SensorSpecs, rate_hz: float) -> MeasurementNoise:
        """Noise of the channels for the given sensors at a log rate ``rate_hz`` [Hz]."""
        gyro = specs.imu.gyro_noise_density * math.sqrt(rate_hz)
        return cls((math.sqrt(specs.depth.variance), ATTITUDE_NOISE_RAD, ATTITUDE_NOISE_RAD,
                    specs.compass.noise_rad, specs.dvl.noise_m_s, specs.dvl.noise_m_s,
                    specs.dvl.noise_m_s, gyro, gyro, gyro))


def sample_rate_hz(log: FlightLog) -> float:
    """1 / median sample interval [Hz]."""
    return 1.0 / float(np.median(np.diff(log.t)))


def add_noise(log: FlightLog, noise: MeasurementNoise, seed: int) -> FlightLog:
    """The log with seeded Gaussian white noise of ``noise.sigma`` on every channel.

    The noise of sample k depends only on the seed and k (one draw of shape (n, 10)), so
    two logs of the same run (a CSV and its tlog) get the same noise.
    """
    rng = np.random.default_rng(seed)
    draw = rng.standard_normal(log.y.shape) * np.asarray(noise.sigma)
    return replace(log, y=log.y + draw)


def thinned(log: FlightLog, rate_hz: float) -> FlightLog:
    """The log as a slower logger would have recorded it: its first sample in each window
    of 1 / ``rate_hz`` [s] (a 100 Hz ``wievle sim`` log at 2 Hz keeps every 50th sample),
    PWM and measurements alike.

    Raises
    ------
    LogError
        ``rate_hz`` not positive, or fewer than 2 samples left.
    """
    if not rate_hz > 0.0:
        raise LogError(f"{log.source}: log rate {rate_hz} Hz: must be > 0")
    window = np.floor((log.t - log.t[0]) * rate_hz + 1e-9)
    keep = np.r_[True, np.diff(window) > 0]
    if keep.sum() < 2:
        raise LogError(f"{log.source}: fewer than 2 samples at {rate_hz} Hz "
                       f"({log.t[-1] - log.t[0]:.3g} s long)")
    return replace(log, t=log.t[keep], pwm=log.pwm[keep], y=log.y[keep])


# --------------------------------------------------------------------------- CSV / NPZ

def _table_csv(path: Path) -> dict[str, np.ndarray]:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise LogError(f"{path}: cannot read ({exc})") from None
    rows = list(csv.reader(text.splitlines()))
    if len(rows) < 2:
        raise LogError(f"{path}: no data rows (an empty or header-only CSV)")
    header = [h.strip() for h in rows[0]]
    data = np.empty((len(rows) - 1, len(header)))
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise LogError(f"{path}: line {i}: {len(row)} values, the header has "
                           f"{len(header)} (a truncated or ragged file)")
        try:
            data[i - 2] = [float(v) for v in row]
        except ValueError:
            raise LogError(f"{path}: line {i}: a value that is not a number") from None
    return {name: data[:, j] for j, name in enumerate(header)}


def _table_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        with np.load(path) as npz:
            return {k: np.asarray(npz[k], dtype=float) for k in npz.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise LogError(f"{path}: not a readable .npz ({exc})") from None


def _column(path: str | Path, table: dict[str, np.ndarray], name: str, n: int) -> np.ndarray:
    if name not in table:
        raise LogError(f"{path}: column {name!r}: missing (a wievle sim timeseries has t_s, "
                       f"{', '.join(CHANNELS)}, pwm_1..4)")
    col = table[name]
    if col.shape != (n,):
        raise LogError(f"{path}: column {name!r}: {col.shape[0] if col.ndim else 0} values, "
                       f"t_s has {n}")
    bad = np.flatnonzero(~np.isfinite(col))
    if bad.size:
        raise LogError(f"{path}: column {name!r}: NaN or infinite value at row {bad[0] + 1}")
    return col


def read_table_log(path: str | Path, params: VehicleParams,
                   source: str = "truth") -> FlightLog:
    """Read a ``wievle sim`` timeseries (``.csv`` or ``.npz``).

    Parameters
    ----------
    path : str or Path
    params : VehicleParams
        The preset: its ESC map turns ``T_cmd_*`` into PWM when ``pwm_*`` is absent.
    source : {"truth", "estimate"}
        Channels from the true-state columns or from the EKF's ``*_hat`` columns.

    Raises
    ------
    LogError
        Unreadable file, a missing column, NaN, a ragged row.
    """
    path = Path(path)
    table = _table_npz(path) if path.suffix == ".npz" else _table_csv(path)
    return table_log(str(path), table, params, source)


def table_log(path: str, table: dict[str, np.ndarray], params: VehicleParams,
              source: str = "truth") -> FlightLog:
    """A log from the columns of a ``wievle sim`` timeseries
    (:meth:`wievle_ocp.results.SimResult.columns`, or a file's), named ``path``.

    Raises
    ------
    LogError
        A missing column, NaN, columns of different lengths.
    """
    if "t_s" not in table:
        raise LogError(f"{path}: column 't_s': missing (not a wievle sim timeseries)")
    n = table["t_s"].shape[0]
    t = _column(path, table, "t_s", n)
    suffix = "" if source == "truth" else "_hat"
    y = np.column_stack([_column(path, table, name + suffix, n) for name in CHANNELS])
    if all(f"pwm_{i}" in table for i in range(1, 5)):
        pwm = np.column_stack([_column(path, table, f"pwm_{i}", n) for i in range(1, 5)])
    else:
        cmd = np.column_stack([_column(path, table, f"T_cmd_{i}", n) for i in range(1, 5)])
        layer = OutputLayer(params)
        pwm = np.array([layer.apply(c).pwm_us for c in cmd])
    return clean(str(path), t, pwm, y)


def read_log(path: str | Path, params: VehicleParams, source: str = "truth",
             sysid: int | None = None, motors: Sequence[int] | None = None) -> FlightLog:
    """Read a log by its suffix: ``.npz`` or ``.csv`` (:func:`read_table_log`), a vehicle's
    ``.tlog`` or ``.BIN`` (:func:`wievle_ocp.identification.vehicle_log.read_vehicle_log`,
    with ``sysid`` and ``motors``).

    Raises
    ------
    LogError
        The file is missing, of an unknown format, or cannot be used (one line).
    """
    path = Path(path)
    if not path.is_file():
        raise LogError(f"{path}: no such file")
    if path.suffix.lower() in (".tlog", ".bin"):
        # deferred: pymavlink's dialect takes ~80 ms to import, and this module is loaded
        # whenever the CLI builds its parser (`wievle --help`)
        from wievle_ocp.identification.vehicle_log import read_vehicle_log

        return read_vehicle_log(path, sysid, motors)
    if path.suffix in (".csv", ".npz"):
        return read_table_log(path, params, source)
    raise LogError(f"{path}: unknown log format (expected .csv, .npz, .tlog or .BIN)")
