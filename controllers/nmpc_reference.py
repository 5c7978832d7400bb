"""The nonlinear MPC's optimal control problem written out in CasADi Opti and solved by IPOPT.

The OCP of :mod:`controllers.nmpc`'s docstring for the 4-DOF prediction in open water
with the disturbance observer off (d = 0, T_ref = the hover trim), stated here
independently of the C step's SQP (``controllers/native/wievle_ctrl.c``): shooting map
(:func:`controllers.prediction.shooting_map`), thrust box, hard velocity bounds, position,
yaw residual 2 sin(e/2), velocity, Riccati terminal and effort costs. IPOPT (interior
point, exact Hessian, filter line search; Waechter & Biegler 2006) solves it to its
tolerance, so its solution is the oracle of the SQP's converged plan
(``tests/test_regressions.py``) and its iteration count is what a converged Newton-type
method needs on this NLP (``wievle bench nlp``, :mod:`studies.nlp_bench`). The soft depth
and wall rows are left out: use it where they are inactive.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from controllers.linear_mpc import riccati_terminal
from controllers.mpc_config import MPCConfig
from controllers.prediction import N_THRUST, rk4_substeps, shooting_map, velocity_bounds
from models.params import VehicleParams
from models.trim import HOVER_DEPTH_M, trim


@dataclass(frozen=True)
class ReferenceSolution:
    """One IPOPT solve of the OCP.

    Attributes
    ----------
    plan : (N, 4) array
        Thrusts T_0..T_{N-1} [N].
    states : (N, 8) array
        Predicted 4-DOF states x_1..x_N (DESIGN.md order: x y z psi u v w r).
    iterations : int
        IPOPT iterations.
    status : str
        IPOPT's return status ("Solve_Succeeded" when converged).
    solve_s : float
        Wall time of the solve [s].
    cost : float
        The OCP's cost at the solution.
    """

    plan: np.ndarray
    states: np.ndarray
    iterations: int
    status: str
    solve_s: float
    cost: float


class ReferenceOCP:
    """The OCP, built once; each :meth:`solve` warm-starts from the previous solution
    shifted by one step (primal and multipliers), as a controller along a closed loop.

    Parameters
    ----------
    params : VehicleParams
    config : MPCConfig
        Horizon, dt, weights (its observer and soft-constraint settings are not used).
    tol : float
        IPOPT's convergence tolerance.
    """

    def __init__(self, params: VehicleParams, config: MPCConfig, tol: float = 1e-8) -> None:
        N, dt = config.horizon, config.dt_s
        nu_max = velocity_bounds(params)
        F, _ = shooting_map(params, 4, dt, rk4_substeps(params, dt, nu_max), 1)
        weights = np.array([*config.q_position, config.q_yaw, *config.q_velocity])
        P_terminal = riccati_terminal(params, config)
        t = params.thrusters
        self._hover = trim(params, HOVER_DEPTH_M).require().thrust

        def stage_cost(x: ca.MX, u: ca.MX, ref: ca.MX, k: int) -> ca.MX:
            r = ca.vertcat(x[0:3] - ref[0:3], 2 * ca.sin((x[3] - ref[3]) / 2), x[4:8])
            state = ca.dot(weights, r**2) if k < N - 1 else ca.bilin(P_terminal, r, r)
            return state + config.r_effort * ca.sumsqr(u - self._hover)

        opti = ca.Opti()
        X, U = opti.variable(8, N), opti.variable(N_THRUST, N)
        x0, ref = opti.parameter(8), opti.parameter(4)
        cost = 0
        for k in range(N):
            opti.subject_to(X[:, k] == F(x0 if k == 0 else X[:, k - 1], U[:, k],
                                         ca.DM.zeros(4)))
            opti.subject_to(opti.bounded(t.t_rev_n, U[:, k], t.t_fwd_n))
            opti.subject_to(opti.bounded(-nu_max, X[4:8, k], nu_max))
            cost += stage_cost(X[:, k], U[:, k], ref, k)
        # the same cost of any plan, its states rolled out from x0 (single shooting)
        x0_s, ref_s, U_s = ca.MX.sym("x0", 8), ca.MX.sym("ref", 4), ca.MX.sym("U", N_THRUST, N)
        x_s, rolled = x0_s, 0
        for k in range(N):
            x_s = F(x_s, U_s[:, k], ca.DM.zeros(4))
            rolled += stage_cost(x_s, U_s[:, k], ref_s, k)
        self._plan_cost = ca.Function("plan_cost", [x0_s, ref_s, U_s], [rolled])
        opti.minimize(cost)
        opti.solver("ipopt", {"print_time": False},
                    {"print_level": 0, "tol": tol, "sb": "yes", "max_iter": 3000,
                     "warm_start_init_point": "yes"})
        self._opti, self._X, self._U, self._x0, self._ref = opti, X, U, x0, ref
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def plan_cost(self, x0: np.ndarray, reference: np.ndarray, plan: np.ndarray) -> float:
        """The OCP's cost of the thrust plan (N, 4) [N] from the 4-DOF state x0, its states
        rolled out through the shooting map (feasible by construction)."""
        return float(self._plan_cost(x0, reference, np.asarray(plan).T))

    def solve(self, x0: np.ndarray, reference: np.ndarray) -> ReferenceSolution:
        """Solve from the 4-DOF state x0 (8,) for the pose reference [x, y, z, psi]
        (m, rad; yaw within pi of x0's)."""
        opti = self._opti
        opti.set_value(self._x0, x0)
        opti.set_value(self._ref, reference)
        if self._warm is None:
            N = self._U.shape[1]
            opti.set_initial(self._X, np.tile(x0, (N, 1)).T)
            opti.set_initial(self._U, np.tile(self._hover, (N, 1)).T)
        else:
            X, U, lam = self._warm
            opti.set_initial(self._X, X)
            opti.set_initial(self._U, U)
            opti.set_initial(opti.lam_g, lam)
        tic = time.perf_counter()
        try:
            sol = opti.solve()
        except RuntimeError:       # not converged: the last iterate and IPOPT's status
            sol = opti.debug
        elapsed = time.perf_counter() - tic
        X, U = np.asarray(sol.value(self._X)), np.asarray(sol.value(self._U))
        lam = np.asarray(sol.value(opti.lam_g)).reshape(U.shape[1], -1)   # rows: stages
        self._warm = (np.c_[X[:, 1:], X[:, -1:]], np.c_[U[:, 1:], U[:, -1:]],
                      np.r_[lam[1:], lam[-1:]].ravel())
        stats = sol.stats()
        return ReferenceSolution(U.T.copy(), X.T.copy(), int(stats["iter_count"]),
                                 str(stats["return_status"]), elapsed,
                                 float(sol.value(opti.f)))
