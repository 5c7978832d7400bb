"""A log's channels on one time grid, as the toolkit's 6-DOF state and the motors' PWM.

The grid is the attitude stream's own instants (ATTITUDE, or DataFlash ATT: the fastest
stream an identification needs). Every other channel is interpolated onto it within its
own sample interval and NaN beyond (:meth:`~wievle_ocp.vehicle_logs.series.Series.at`);
the PWM is held (zero-order) between its samples, as the ESC holds it. The body velocity
is R^T v_NED with the attitude of the same instant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wievle_ocp.models.rotations import body_to_ned
from wievle_ocp.vehicle_logs.errors import LogError
from wievle_ocp.vehicle_logs.log import VehicleLog
from wievle_ocp.vehicle_logs.series import Series


@dataclass(frozen=True)
class Samples:
    """A log on the attitude grid.

    Attributes
    ----------
    t : (n,) array
        Autopilot time [s].
    state : (n, 12) array
        ``x, y, z, phi, theta, psi, u, v, w, p, q, r`` (docs/design.md, Conventions; SI),
        NaN where the log has no such channel or it is missing at that instant.
    pwm : (n, m) array
        Pulse width of motors 1..m [us] (m = 0 without SERVO_OUTPUT_RAW / RCOU).
    """

    t: np.ndarray
    state: np.ndarray
    pwm: np.ndarray


def on_attitude_grid(log: VehicleLog) -> Samples:
    """The log's channels on its attitude grid (module docstring).

    Raises
    ------
    LogError
        The log has no attitude stream (no grid).
    """
    ch = log.channels
    if ch.attitude is None or len(ch.attitude) < 2:
        raise LogError(f"{log.path}: no attitude stream (ATTITUDE / ATT): nothing to put the "
                       "other channels on")
    grid = ch.attitude.t

    def at(series: Series | None, k: int, hold: bool = False) -> np.ndarray:
        return np.full((len(grid), k), np.nan) if series is None or len(series) < 2 \
            else series.at(grid, hold)

    att = at(ch.attitude, 3)
    v_ned = at(ch.velocity_ned, 3)
    nu = np.einsum("nji,nj->ni", body_to_ned(att[:, 0], att[:, 1], att[:, 2]), v_ned)
    state = np.column_stack([at(ch.position, 2), at(ch.depth, 1), att, nu, at(ch.rates, 3)])
    pwm = at(ch.pwm, 0 if ch.pwm is None else len(ch.pwm.fields), hold=True)
    return Samples(grid, state, pwm)
