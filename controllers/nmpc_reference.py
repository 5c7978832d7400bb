"""The nonlinear MPC's optimal control problem written out in CasADi Opti and solved by IPOPT.

The OCP of :mod:`wievle_ocp.controllers.nmpc`'s docstring for the 4-DOF prediction in open water
with the disturbance observer off (d = 0, T_ref = the nominal hover trim, full thruster
health, no thrust-rate cost or limit), stated here independently of the C step's SQP
(``controllers/native/wv_osqp.c``): shooting map
(:func:`wievle_ocp.controllers.prediction.shooting_map`), thrust box, hard velocity bounds,
position, yaw residual 2 sin(e/2), velocity, Riccati terminal and effort costs. IPOPT (interior
point, exact Hessian, filter line search; Waechter & Biegler 2006) solves it to its
tolerance. The OCP is not convex, so IPOPT finds a local minimum; :meth:`ReferenceOCP.solve`
solves each problem twice, from a cold start at hover and warm from the previous best
solution shifted, and keeps the lower cost: the best local minimum found. It is the oracle
of the SQP's converged plan (``tests/test_regressions.py``) and the yardstick of
``wievle bench nlp`` (:mod:`wievle_ocp.studies.nlp_bench`). The soft depth and wall rows are left
out: use it where they are inactive.

:func:`governed_reference` and :func:`model_state` restate what the C step does to its
inputs before it solves (``wievle_ctrl_step_ex`` in ``wievle_ctrl.c``, ``wv_solve`` in
``wv_osqp.c``), so the same problem can be posed here.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import casadi as ca
import numpy as np

from wievle_ocp.controllers.linear_mpc import REF_DEPTH_MARGIN_M, riccati_terminal
from wievle_ocp.controllers.mpc_config import MPCConfig
from wievle_ocp.controllers.prediction import N_THRUST, rk4_substeps, shooting_map, velocity_bounds
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim

# IPOPT options of a warm start (Waechter & Biegler 2006, sec. 3.6): with the default
# barrier parameter (0.1) and bound pushes (1e-2) IPOPT first moves a good start away from
# its active bounds and then needs as many iterations as from a cold start.
_WARM_OPTIONS = {"warm_start_init_point": "yes", "mu_init": 1e-6,
                 "warm_start_bound_push": 1e-9, "warm_start_bound_frac": 1e-9,
                 "warm_start_slack_bound_push": 1e-9, "warm_start_slack_bound_frac": 1e-9,
                 "warm_start_mult_bound_push": 1e-9}


@dataclass(frozen=True)
class ReferenceSolution:
    """The best local minimum found for one problem (:meth:`ReferenceOCP.solve`).

    Attributes
    ----------
    plan : (N, 4) array
        Thrusts T_0..T_{N-1} [N].
    states : (N, 8) array
        Predicted 4-DOF states x_1..x_N (x y z psi u v w r: the state order of
        docs/design.md, "Conventions").
    cost : float
        The OCP's cost at the solution.
    status : str
        IPOPT's return status of that solve ("Solve_Succeeded" when converged).
    from_warm : bool
        The warm-started solve found it (else the cold one).
    iterations_cold, iterations_warm : int
        IPOPT iterations of the cold and the warm solve (warm: 0 when there was none).
    solve_ms_cold, solve_ms_warm : float
        Their wall times [ms] (warm: NaN when there was none).
    """

    plan: np.ndarray
    states: np.ndarray
    cost: float
    status: str
    from_warm: bool
    iterations_cold: int
    iterations_warm: int
    solve_ms_cold: float
    solve_ms_warm: float


@dataclass(frozen=True)
class _Solve:
    X: np.ndarray
    U: np.ndarray
    lam: np.ndarray
    cost: float
    status: str
    iterations: int
    ms: float

    @property
    def converged(self) -> bool:
        return self.status == "Solve_Succeeded"


class _OptiNLP:
    """The OCP in CasADi Opti with one set of IPOPT options; ``cost(x, u, ref, k)`` is
    stage k's cost (:func:`stage_cost` with the weights bound)."""

    def __init__(self, F: ca.Function, params: VehicleParams, N: int,
                 cost: Callable[[ca.MX, ca.MX, ca.MX, int], ca.MX],
                 options: dict[str, object]) -> None:
        nu_max = velocity_bounds(params)
        t = params.thrusters
        opti = ca.Opti()
        X, U = opti.variable(8, N), opti.variable(N_THRUST, N)
        x0, ref = opti.parameter(8), opti.parameter(4)
        total = 0
        for k in range(N):   # constraints in stage order: 8 dynamics, 4 thrust, 4 velocity
            opti.subject_to(X[:, k] == F(x0 if k == 0 else X[:, k - 1], U[:, k],
                                         ca.DM.zeros(4)))
            opti.subject_to(opti.bounded(t.t_rev_n, U[:, k], t.t_fwd_n))
            opti.subject_to(opti.bounded(-nu_max, X[4:8, k], nu_max))
            total += cost(X[:, k], U[:, k], ref, k)
        opti.minimize(total)
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "sb": "yes", "max_iter": 3000, **options})
        self.opti, self.X, self.U, self.x0, self.ref = opti, X, U, x0, ref

    def solve(self, x0: np.ndarray, ref: np.ndarray, X: np.ndarray, U: np.ndarray,
              lam: np.ndarray | None) -> _Solve:
        opti = self.opti
        opti.set_value(self.x0, x0)
        opti.set_value(self.ref, ref)
        opti.set_initial(self.X, X)
        opti.set_initial(self.U, U)
        opti.set_initial(opti.lam_g, 0.0 if lam is None else lam)
        tic = time.perf_counter()
        try:
            sol = opti.solve()
        except RuntimeError:       # not converged: the last iterate and IPOPT's status
            sol = opti.debug
        ms = (time.perf_counter() - tic) * 1e3
        stats = sol.stats()
        return _Solve(np.asarray(sol.value(self.X)).reshape(8, -1),
                      np.asarray(sol.value(self.U)).reshape(N_THRUST, -1),
                      np.asarray(sol.value(opti.lam_g)).ravel(), float(sol.value(opti.f)),
                      str(stats["return_status"]), int(stats["iter_count"]), ms)


def stage_cost(x: ca.MX, u: ca.MX, ref: ca.MX, k: int, N: int, weights: np.ndarray,
               P_terminal: np.ndarray, r_effort: float, hover: np.ndarray) -> ca.MX:
    """Cost of stage k of N (controllers/nmpc.py, docstring): the state x_{k+1} (8,) and
    the thrust T_k (4,) [N] against the pose reference ref [x, y, z, psi] (m, rad)."""
    r = ca.vertcat(x[0:3] - ref[0:3], 2 * ca.sin((x[3] - ref[3]) / 2), x[4:8])
    state = ca.dot(weights, r**2) if k < N - 1 else ca.bilin(P_terminal, r, r)
    return state + r_effort * ca.sumsqr(u - hover)


class ReferenceOCP:
    """The OCP, built once; :meth:`solve` it for each start along a closed loop.

    Parameters
    ----------
    params : VehicleParams
        The vehicle (its full-health thrust box and hover trim).
    config : MPCConfig
        Horizon, dt and weights; 4-DOF, no thrust-rate cost or limit (the observer and
        soft-constraint settings are not used).
    tol : float
        IPOPT's convergence tolerance.

    Raises
    ------
    ValueError
        If the settings ask for what this OCP leaves out (6 DOF, a thrust-rate cost or
        limit).
    """

    def __init__(self, params: VehicleParams, config: MPCConfig, tol: float = 1e-8) -> None:
        if config.dof != 4 or config.r_rate != 0.0 or config.rate_limit_n != 0.0:
            raise ValueError("ReferenceOCP: the written-out OCP is 4-DOF without a thrust-rate "
                             f"cost or limit (dof={config.dof}, r_rate={config.r_rate}, "
                             f"rate_limit_n={config.rate_limit_n})")
        N, dt = config.horizon, config.dt_s
        F, _ = shooting_map(params, 4, dt, rk4_substeps(params, dt, velocity_bounds(params)), 1)
        self._N = N
        self._hover = trim(params, HOVER_DEPTH_M).require().thrust
        cost = partial(stage_cost, N=N,
                       weights=np.array([*config.q_position, config.q_yaw, *config.q_velocity]),
                       P_terminal=riccati_terminal(params, config), r_effort=config.r_effort,
                       hover=self._hover)
        self._cold = _OptiNLP(F, params, N, cost, {"tol": tol})
        self._warm = _OptiNLP(F, params, N, cost, {"tol": tol, **_WARM_OPTIONS})
        self._last: _Solve | None = None
        # the same cost of any plan, its states rolled out from x0 (single shooting)
        x0, ref, U = ca.MX.sym("x0", 8), ca.MX.sym("ref", 4), ca.MX.sym("U", N_THRUST, N)
        x, rolled = x0, 0
        for k in range(N):
            x = F(x, U[:, k], ca.DM.zeros(4))
            rolled += cost(x, U[:, k], ref, k)
        self._plan_cost = ca.Function("plan_cost", [x0, ref, U], [rolled])

    def plan_cost(self, x0: np.ndarray, reference: np.ndarray, plan: np.ndarray) -> float:
        """The OCP's cost of a thrust plan, its states rolled out through the shooting map.

        Parameters
        ----------
        x0 : (8,) array
            4-DOF start (the state order of docs/design.md, "Conventions") [m, rad, m/s, rad/s].
        reference : (4,) array
            Pose reference [x, y, z, psi] (m, rad).
        plan : (N, 4) array
            Thrusts [N].

        Returns
        -------
        float
            The cost. The rolled-out states satisfy the dynamics; the velocity bounds are
            not checked.
        """
        return float(self._plan_cost(x0, reference, np.asarray(plan).T))

    def solve(self, x0: np.ndarray, reference: np.ndarray) -> ReferenceSolution:
        """The best local minimum found from the start x0 for the reference.

        Parameters
        ----------
        x0 : (8,) array
            4-DOF start [m, rad, m/s, rad/s] (:func:`model_state`: yaw within pi of the
            reference's, velocities within the bounds).
        reference : (4,) array
            Pose reference [x, y, z, psi] (m, rad) (:func:`governed_reference`).

        Returns
        -------
        ReferenceSolution
            Of the cold solve (from hover: x0 held, the hover trim) and the warm one
            (from the previous call's best solution shifted one step, multipliers too),
            the converged one with the lower cost, else the cold one.
        """
        N = self._N
        cold = self._cold.solve(x0, reference, np.tile(x0, (N, 1)).T,
                                np.tile(self._hover, (N, 1)).T, None)
        warm = None
        if self._last is not None:
            last = self._last
            lam = last.lam.reshape(N, -1)
            assert lam.shape == (N, 16)   # 8 dynamics, 4 thrust, 4 velocity rows per stage
            warm = self._warm.solve(x0, reference, np.c_[last.X[:, 1:], last.X[:, -1:]],
                                    np.c_[last.U[:, 1:], last.U[:, -1:]],
                                    np.r_[lam[1:], lam[-1:]].ravel())
        best = cold
        if warm is not None and warm.converged and (not cold.converged
                                                    or warm.cost < cold.cost):
            best = warm
        self._last = best if best.converged else None
        return ReferenceSolution(
            plan=best.U.T.copy(), states=best.X.T.copy(), cost=best.cost, status=best.status,
            from_warm=best is warm, iterations_cold=cold.iterations,
            iterations_warm=warm.iterations if warm is not None else 0,
            solve_ms_cold=cold.ms, solve_ms_warm=warm.ms if warm is not None else math.nan)


def governed_reference(x: np.ndarray, reference: np.ndarray, config: MPCConfig,
                       env: Environment) -> np.ndarray:
    """The reference the C step plans for (``wievle_ctrl_step_ex``).

    A target farther than ``position_cap_m`` is brought within it along the line to it,
    its depth inside the allowed depths by REF_DEPTH_MARGIN_M, the yaw unchanged.

    Parameters
    ----------
    x : (12,) array
        6-DOF state (the state order of docs/design.md, "Conventions") [m, rad, m/s, rad/s].
    reference : (4,) array
        Pose target [x, y, z, psi] (m, rad).
    config : MPCConfig
    env : Environment

    Returns
    -------
    (4,) array
        The governed reference (m, rad).
    """
    ref = np.array(reference, dtype=float)
    offset = ref[0:3] - x[0:3]
    dist = float(np.linalg.norm(offset))
    if dist > config.position_cap_m:
        ref[0:3] = x[0:3] + offset * (config.position_cap_m / dist)
    depth_min = max(env.depth_min_m, config.depth_min_m)
    ref[2] = min(max(ref[2], depth_min + REF_DEPTH_MARGIN_M),
                 env.depth_max_m - REF_DEPTH_MARGIN_M)
    return ref


def model_state(x: np.ndarray, reference: np.ndarray, nu_max: np.ndarray) -> np.ndarray:
    """The C step's 4-DOF model state (``solve``): yaw within pi of the reference's,
    velocities clipped into the prediction's bounds.

    Parameters
    ----------
    x : (12,) array
        6-DOF state [m, rad, m/s, rad/s].
    reference : (4,) array
        The governed reference (m, rad).
    nu_max : (4,) array
        Velocity bounds [m/s, rad/s] (:func:`wievle_ocp.controllers.prediction.velocity_bounds`).

    Returns
    -------
    (8,) array
    """
    x4 = np.array(x[list(DOF4_IN_DOF6)], dtype=float)
    x4[3] = reference[3] + math.remainder(x4[3] - reference[3], 2.0 * math.pi)
    x4[4:8] = np.clip(x4[4:8], -nu_max, nu_max)
    return x4
