"""A vehicle's own log (ArduSub ``.tlog`` or DataFlash ``.BIN``) as a flight log to fit.

The log is read by :func:`wievle_ocp.vehicle_logs.read_log`, the reader of every command that
takes one, and put on its attitude grid
(:func:`wievle_ocp.vehicle_logs.samples.on_attitude_grid`: ATTITUDE / ATT instants, the
other channels interpolated within their own sample interval and NaN beyond, the PWM held).
Only the stretches :func:`wievle_ocp.vehicle_logs.segments.stretches` finds usable are kept
(submerged, the thrusters driven, every stream present); the gaps between them split the
log into segments (:func:`wievle_ocp.identification.logs.segments`).

The preset's thrusters 1..4 take the PWM of the log's motors named by ``motors`` (1-based,
``SERVOn_FUNCTION`` = 32 + motor), by default motors 1..4 when the log has exactly four.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from wievle_ocp.identification.flight_log import FlightLog, clean
from wievle_ocp.models.allocation import N_THRUSTERS
from wievle_ocp.vehicle_logs import LogError, read_log
from wievle_ocp.vehicle_logs.samples import on_attitude_grid
from wievle_ocp.vehicle_logs.segments import stretches


def read_vehicle_log(path: str | Path, sysid: int | None = None,
                     motors: Sequence[int] | None = None) -> FlightLog:
    """The usable stretches of a vehicle's log (module docstring).

    Parameters
    ----------
    path : str or Path
        ``.tlog`` or ``.BIN``.
    sysid : int, optional
        The vehicle's MAVLink system id (a tlog with several submarines).
    motors : sequence of int, optional
        The log's motor (1-based) driving each of the preset's thrusters 1..4.

    Raises
    ------
    LogError
        The log cannot be read, the motors cannot be mapped, or no stretch is usable (the
        message lists every stretch with its reason, as ``wievle log info`` shows them).
    """
    log = read_log(path, sysid)
    chosen = _motors(log.path, log.motors, motors)
    parts = stretches(log)
    usable = [s for s in parts if s.usable]
    if not usable:
        listed = "; ".join(f"{s.t0:.1f}..{s.t1:.1f} s {s.reason}" for s in parts)
        raise LogError(f"{log.path}: no usable segment for identification ({listed})")
    samples = on_attitude_grid(log)
    keep = np.zeros(len(samples.t), dtype=bool)
    for s in usable:
        keep |= (samples.t >= s.t0) & (samples.t <= s.t1)
    pwm = samples.pwm[:, [m - 1 for m in chosen]]
    # the state's columns 2.. are z, attitude, body velocity, rates: CHANNELS
    return clean(log.path, samples.t[keep], pwm[keep], samples.state[keep, 2:])


def _motors(path: str, count: int, motors: Sequence[int] | None) -> tuple[int, ...]:
    """The log's motors for thrusters 1..N_THRUSTERS (1-based)."""
    if motors is None:
        if count != N_THRUSTERS:
            raise LogError(f"{path}: the log has {count} motors (SERVOn_FUNCTION 33..), the "
                           f"preset {N_THRUSTERS} thrusters: choose them with --motors")
        return tuple(range(1, N_THRUSTERS + 1))
    chosen = tuple(int(m) for m in motors)
    if len(chosen) != N_THRUSTERS or len(set(chosen)) != len(chosen) or \
            not all(1 <= m <= count for m in chosen):
        raise LogError(f"{path}: --motors {' '.join(map(str, chosen))}: need "
                       f"{N_THRUSTERS} different motors of the log's {count} (1..{count})")
    return chosen
