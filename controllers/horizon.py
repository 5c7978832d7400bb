"""What the MPCs share: the controller step in C, thrust bounds with health, statistics.

Every MPC (``mpc-linear``, ``nmpc``, ``nmpc-rt``, ``nmpc-6dof(-rt)``) runs its whole step in
the compiled C of :mod:`wievle_ocp.controllers.native`; this class is the Python face of it. Per
step the C code

1. moves the disturbance estimate with the new state (:mod:`wievle_ocp.controllers.disturbance`) and
   centres the effort cost on the thrust that cancels it (offset-free MPC);
2. brings a target farther than ``position_cap_m`` within that distance (reference
   governor: the vehicle approaches at full authority with its depth held);
3. solves the subclass's QP or SQP (:mod:`wievle_ocp.controllers.linear_mpc`,
:mod:`wievle_ocp.controllers.nmpc`);
4. on a failed QP, a solve over ``time_budget_ms`` or an injected failure applies the next
   thrust of the previous plan ("fallback-shifted"), and once that plan is used up the
   hover trim ("fallback-hover");
5. clips the command into [T_REV, T_FWD] x health and records it for the observer.

The subclass describes its problem (:meth:`_problem`); :meth:`_common_data` holds the part
every MPC shares.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

import casadi as ca
import numpy as np

from wievle_ocp.controllers.disturbance import observer_constants, observer_function
from wievle_ocp.controllers.mpc_config import MPCConfig
from wievle_ocp.controllers.native import ModelCode, NativeProblem, NativeStep, model_key
from wievle_ocp.controllers.prediction import renamed
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim

N_THRUST = 4


class HorizonController:
    """The MPCs' common interface over the compiled step.

    Attributes
    ----------
    name : str
    dt : float
        Call period = prediction step [s].
    health : (4,) array
        Thruster health factors the bounds follow.
    last_status : str
        "ok" (converged), "rt" (one real-time iteration), "maxiter" (full solve stopped
        before converging: at the iteration limit, at half the time budget, or on a QP
        that failed after the first iteration; its iterate is the plan),
        "fallback-shifted", "fallback-hover", and after :meth:`overrun`
        "overrun-shifted" or "overrun-hover".
    status_counts : collections.Counter
        Statuses since :meth:`reset`.
    last_iterations : int
        SQP iterations (nmpc) or ADMM iterations (mpc-linear) of the last call.
    last_qp_iterations : int
        OSQP iterations of the last call, summed over its SQP iterations.
    last_solve_ms : float
        Time of the last step inside the C code [ms].
    """

    name: str

    def __init__(self, params: VehicleParams, config: MPCConfig) -> None:
        self.params = params
        self.config = config
        self.dt = config.dt_s
        self.health = np.ones(N_THRUST)
        self._hover_nominal = trim(params, HOVER_DEPTH_M).require().thrust
        self._B4 = thruster_geometry(params).B4
        self._inject: set[int] = set()

    def _start(self) -> None:
        """Build (or load from the cache) the compiled step of :meth:`_problem`."""
        self.problem = self._problem()
        self._native = NativeStep(self.problem)
        self.reset(np.r_[0.0, 0.0, HOVER_DEPTH_M, np.zeros(9)])

    # ------------------------------------------------------------------ interface
    def reset(self, x0: np.ndarray) -> None:
        """Forget the previous plan and statistics before a run from the 6-DOF state x0.

        Raises
        ------
        ValueError
            x0 not finite (the controller is then reset at hover at the origin).
        """
        if self._native.reset(np.asarray(x0, dtype=float)) != 0:
            raise ValueError(f"{self.name}: reset from a non-finite state {list(x0)}")
        self._calls = 0
        self.status_counts: Counter[str] = Counter()
        self.last_status = "ok"
        self.last_iterations = 0
        self.last_qp_iterations = 0
        self.last_solve_ms = 0.0

    def set_health(self, health: np.ndarray) -> None:
        """Thruster health factors 0..1: the thrust bounds follow them, and the hover
        fallback and effort reference become the nominal trim clipped into them."""
        health = np.asarray(health, dtype=float)
        if health.shape != (N_THRUST,) or not np.all(np.isfinite(health)):
            raise ValueError(f"health: 4 finite factors expected, got {health}")
        self.health = np.clip(health, 0.0, 1.0)
        self._native.set_health(self.health)

    def inject_failures(self, calls: set[int]) -> None:
        """Test hook: treat the solves of these call indices (0-based, since reset) as failed."""
        self._inject = set(calls)

    def thrust_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """[T_REV, T_FWD] x health per thruster [N]."""
        t = self.params.thrusters
        return t.t_rev_n * self.health, t.t_fwd_n * self.health

    @property
    def plan(self) -> np.ndarray | None:
        """The thrust plan in effect (N, 4) [N], None while the hover trim is."""
        return self._native.plan()[0]

    @property
    def hover_command(self) -> np.ndarray:
        """The hover fallback: the nominal trim clipped into the health bounds [N]."""
        return np.clip(self._hover_nominal, *self.thrust_bounds())

    def timing_ms(self) -> tuple[float, float]:
        """Of the last step inside the C code: (model evaluations, QP solves) [ms]."""
        return self._native.timing()

    @property
    def disturbance_estimate(self) -> np.ndarray:
        """d_hat: NED force [N] and yaw moment [N m] (:mod:`wievle_ocp.controllers.disturbance`)."""
        return self._native.disturbance()

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Thrust command [N] (4,) for the pose reference [x, y, z, psi] (m, rad).

        Raises
        ------
        ValueError
            A non-finite state, time or reference, or a yaw reference beyond 2 pi (degrees?).
        """
        code, thrust = self._native.step(t, x_hat, reference, self._calls in self._inject)
        if code < 0:
            raise ValueError(f"{self.name}: bad input (code {code}): state and reference must "
                             f"be finite and the yaw reference within 2 pi rad, got "
                             f"t={t}, x={list(x_hat)}, reference={list(reference)}")
        self._calls += 1
        self._record()
        return thrust

    def overrun(self) -> np.ndarray:
        """The command when the last step's solve missed its deadline (the harness's
        compute model, :mod:`wievle_ocp.compute`): the previous plan shifted by one step,
        as after a failed solve, or the hover trim when it has run out. The late solution
        still warm-starts the next solve (it did finish, only too late to act)."""
        self.status_counts[self.last_status] -= 1
        thrust = self._native.overrun()
        self._record()
        return thrust

    def _record(self) -> None:
        (self.last_status, self.last_iterations, self.last_qp_iterations,
         self.last_solve_ms) = self._native.info()
        self.status_counts[self.last_status] += 1

    # ------------------------------------------------------------------ for subclasses
    def _problem(self) -> NativeProblem:
        raise NotImplementedError

    def _common_data(self) -> tuple[dict[str, int | float], dict[str, tuple[str, np.ndarray]]]:
        """Constants every MPC's C step needs: thrust limits, hover trim, the observer, the
        governor, the time budget."""
        cfg, t = self.config, self.params.thrusters
        enabled, gain, bound, nu_max = observer_constants(self.params, self.dt,
                                                          cfg.disturbance_time_s)
        defines: dict[str, int | float] = {
            "WV_T_REV": t.t_rev_n, "WV_T_FWD": t.t_fwd_n, "WV_HOVER_DEPTH": HOVER_DEPTH_M,
            "WV_OBSERVER": int(enabled), "WV_OBS_GAIN": gain,
            "WV_POSITION_CAP": cfg.position_cap_m,
            "WV_BUDGET_MS": cfg.time_budget_ms, "WV_RATE_WEIGHT": cfg.r_rate,
            "WV_EFFORT_WEIGHT": cfg.r_effort, "WV_SLACK_L1": cfg.slack_l1,
            "WV_RATE_LIMIT_N": cfg.rate_limit_n, "WV_MAX_ITER": cfg.max_iter,
            "WV_TOL_THRUST": cfg.tol_thrust_n, "WV_TOL_STATE": cfg.tol_state,
            "WV_KAPPA": cfg.box_sharpness,
        }
        arrays = {"wv_hover_nominal": ("double", self._hover_nominal),
                  "wv_B4inv": ("double", np.linalg.inv(self._B4)),
                  "wv_obs_bound": ("double", bound), "wv_obs_nu_max": ("double", nu_max)}
        return defines, arrays

    def _model_code(self, *parts: object,
                    extra: Callable[[], tuple[ca.Function, ...]] = tuple) -> ModelCode:
        """The CasADi Functions of the C step: the observer's one-step prediction (when it
        is on) and ``extra()``; ``parts`` name what else determines them (cache key)."""
        observer = self.config.disturbance_time_s > 0.0
        params, dt = self.params, self.dt

        def build() -> tuple[ca.Function, ...]:
            own = (renamed(observer_function(params, dt), "wv_obs"),) if observer else ()
            return (*own, *extra())

        return ModelCode(model_key(params, dt, observer, *parts), build)
