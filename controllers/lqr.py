"""``lqr``: discrete LQR on the 4-DOF hover linearisation, through the constrained allocation.

The baseline for the MPCs: the same error state
(:func:`wievle_ocp.controllers.linear_mpc.error_state`: position error in the current-yaw frame,
wrapped yaw, body velocities) and the same weights Q, R (``controllers/mpc/<preset>.toml``),
but no constraints in the design. The gain is python-control's ``dlqr`` at the
controller's own period (Anderson & Moore 1990, ch. 2)::

    du = -K e,   tau = B4 (T_hover + du) - d_hat   (4-DOF wrench [X, Y, Z, N])

and the wrench goes through :class:`wievle_ocp.models.allocation.ConstrainedAllocator`, which keeps
every thrust inside [T_REV, T_FWD] x health and, when the demand is not attainable, gives
up surge, sway and yaw before heave (it keeps depth). The position error is capped to
``position_cap_m`` before the gain, so a far target gives a saturated steady approach
instead of a linear law asked for hundreds of newtons. d_hat is the disturbance estimate
in body axes (:mod:`wievle_ocp.controllers.disturbance`, ``disturbance_time_s``), which removes the
steady offset a current or a buoyancy error would leave.
"""

from __future__ import annotations

import time

import control
import numpy as np

from wievle_ocp.controllers.disturbance import DisturbanceObserver, body_disturbance
from wievle_ocp.controllers.linear_mpc import error_state, hover_model
from wievle_ocp.controllers.mpc_config import MPCConfig, load_mpc_config
from wievle_ocp.models.allocation import ConstrainedAllocator
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim


class LQRController:
    """Discrete LQR at hover with constrained allocation.

    Parameters
    ----------
    params : VehicleParams
    dt : float
        Control period [s] (the scenario's rate).
    config : MPCConfig, optional
        Weights; default ``controllers/mpc/<preset>.toml``.

    Attributes
    ----------
    K : (4, 8) array
        Gain [N per SI unit of the error state].
    last_status : str
        "ok", or "saturated" when the allocator could not meet the wrench.
    status_counts : dict
    last_iterations : int
        Always 0 (closed form).
    last_solve_ms : float
    """

    def __init__(self, params: VehicleParams, dt: float, config: MPCConfig | None = None
                 ) -> None:
        self.name = "lqr"
        self.dt = dt
        self.params = params
        self.config = cfg = config or load_mpc_config(params.name)
        point = trim(params, HOVER_DEPTH_M).require()
        self._hover = point.thrust
        Ad, Bd = hover_model(params, dt)
        Q = np.diag([*cfg.q_position, cfg.q_yaw, *cfg.q_velocity])
        self.K, _, _ = control.dlqr(Ad, Bd, Q, cfg.r_effort * np.eye(4))
        self._B4 = thruster_geometry(params).B4
        self.observer = DisturbanceObserver(params, dt, cfg.disturbance_time_s)
        t = params.thrusters
        self._allocator = ConstrainedAllocator(self._B4, np.full(4, t.t_rev_n),
                                               np.full(4, t.t_fwd_n),
                                               preferred_thrust=self._hover)
        self.reset(point.x)

    def reset(self, x0: np.ndarray) -> None:
        """Clear the statistics and the disturbance estimate."""
        self.observer.reset()
        self.status_counts: dict[str, int] = {}
        self.last_status = "ok"
        self.last_iterations = 0
        self.last_solve_ms = 0.0

    def set_health(self, health: np.ndarray) -> None:
        """Thruster health factors 0..1: the allocator's box shrinks with them."""
        h = np.clip(np.asarray(health, dtype=float), 0.0, 1.0)
        t = self.params.thrusters
        self._allocator.set_limits(t.t_rev_n * h, t.t_fwd_n * h)

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Thrust command [N] (4,) for the pose reference [x, y, z, psi] (m, rad)."""
        tic = time.perf_counter()
        x_hat = np.asarray(x_hat, dtype=float)
        e = error_state(x_hat, np.asarray(reference, dtype=float))
        dist = np.linalg.norm(e[0:3])
        if dist > self.config.position_cap_m:
            e[0:3] *= self.config.position_cap_m / dist
        d_body = body_disturbance(self.observer.update(x_hat), float(x_hat[5]))
        tau = self._B4 @ (self._hover - self.K @ e) - d_body
        result = self._allocator.allocate(tau)
        self.observer.record(x_hat, result.thrust)
        self.last_status = "ok" if result.attainable else "saturated"
        self.status_counts[self.last_status] = self.status_counts.get(self.last_status, 0) + 1
        self.last_solve_ms = (time.perf_counter() - tic) * 1e3
        return result.thrust
