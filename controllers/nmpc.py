"""Nonlinear MPC on the CasADi model: ``nmpc`` (SQP to convergence) and ``nmpc-rt`` (RTI).

Optimal control problem over N steps of dt (direct multiple shooting, Bock & Plitt 1984)::

    min  sum_{k=1}^{N-1} |p_k - p_ref|^2_Qp + q_psi (2 sin((psi_k - psi_ref)/2))^2 + |nu_k|^2_Qv
         + |e_N|^2_P + sum_k r |T_k - T_ref|^2 + r_rate |T_k - T_{k-1}|^2
         + sum_k l1 s_k + l2 |s_k|^2
    s.t. x_{k+1} = F(x_k, T_k, d_hat)        (M RK4 sub-steps of dt / M)
         T_REV h_i <= T_k,i <= T_FWD h_i     (h_i: thruster health)
         |nu_k| <= nu_max                    (keeps the explicit integrator stable)
         z_k + s >= depth_min, -z_k + s >= -depth_max, wall and block rows + s >= margin,
         s >= 0

d_hat is the disturbance estimate and T_ref = T_hover - B4^-1 d_hat (in body axes) the
thrust that cancels it (offset-free MPC, :mod:`wievle_ocp.controllers.disturbance`; d_hat = 0 and
T_ref = T_hover with the observer off). P is the discrete Riccati solution of the hover
linearisation (Rawlings, Mayne & Diehl
2017, sec. 2.5); e_N its error vector with the wrapped yaw. The residual 2 sin(e/2) equals
e near zero and its square 2 (1 - cos e) is 2 pi periodic, so +-180 deg never matters.
The state constraints are soft with an exact L1 penalty (Fletcher 1987, sec. 12.3), so
every QP is feasible: a start inside a wall is recovered from instead of making the
problem infeasible. Walls are linear in the earth-frame position; a block is the smooth
maximum of its four face distances, linearised at the current iterate.

Integration: explicit RK4 with M sub-steps inside each shooting interval. The thesis
preset is stiff (quadratic drag 70.5 |v| v N on 2.27 kg; yaw drag 4.76 |r| r N m on
0.051 kg m^2, time constant 4 ms at 1.2 rad/s), so one RK4 step per 0.1 s diverges. M is
chosen so that h lambda_max <= 2 (RK4's real-axis limit is 2.79) at the velocity bounds,
and those bounds (twice the speeds the thrusters can hold) keep every SQP iterate in that
region. Sub-stepping was chosen over collocation: it keeps the QP in the plain
(x, u) stage structure of :class:`wievle_ocp.controllers.linear_mpc.StageQP`, and the sub-steps only
cost CasADi function evaluations, done for all stages at once (``Function.map``).

Solver: our own sequential quadratic programming loop rather than CasADi ``sqpmethod``.
Measured on this problem: sqpmethod + qrqp needed 19-29 iterations at ~33 ms (exact
Hessian, regularised), a Gauss-Newton ``hess_lag`` made it fail, and hpipm either failed
on the x_0-eliminated structure or ran 23 ms per QP without converging; ipopt solves the
same NLP (~110 ms warm). Each iteration of the loop (C, ``wv_solve`` in
``controllers/native/wv_osqp.c``) is

1. F, dF/dx, dF/du at every stage from the generated shooting map of one stage (the
   stages are independent: the 6-DOF model shares them between two threads);
2. a Gauss-Newton model of the cost (a weighted sum of squared residuals, Hessian
   J^T W J, always positive semi-definite, so every QP is convex; Bock 1983), exact in
   everything but the yaw residual's curvature;
3. the sparse QP of :class:`~wievle_ocp.controllers.linear_mpc.StageQP` solved by OSQP's embedded
   code: only q, l, u and the values of the Jacobian and Hessian blocks change (same
   sparsity);
4. a full step (real-time iteration) or a backtracking line search on the L1 merit
   function cost + mu |defects|_1 (Nocedal & Wright 2006, eq. 18.27), halving the step
   up to four times: full Gauss-Newton steps oscillate when a far target saturates the
   thrusters (the drag's slope 2 k |v| changes a lot between iterates).

``nmpc`` iterates until the step is below ``tol_thrust_n`` / ``tol_state``, ``max_iter``,
half the time budget, or a QP after the first that runs into OSQP's iteration limit (the
iterate so far is then the plan, as at ``max_iter``), from the warm start projected onto
the thrust box (a health change
moves the box; a line-search step from outside it would leave plans outside it);
``nmpc-rt`` does one iteration per control step from the shifted previous solution: the
real-time iteration of Diehl, Bock & Schloeder (2005), which contracts along the closed loop
because consecutive problems differ by one step. On a failed or late solve the controller
applies the shifted previous plan, then the hover trim
(:class:`~wievle_ocp.controllers.horizon.HorizonController`).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from wievle_ocp.controllers.horizon import N_THRUST, HorizonController
from wievle_ocp.controllers.linear_mpc import (
    QPLayout,
    StageQP,
    environment_data,
    n_soft,
    riccati_terminal,
    soft_rows,
)
from wievle_ocp.controllers.mpc_config import MPCConfig, load_mpc_config
from wievle_ocp.controllers.native import NativeProblem, merge_data
from wievle_ocp.controllers.prediction import rk4_substeps, shooting_map, velocity_bounds
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.linearise import linearise
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim

_YAW = {4: 3, 6: 5}                                 # psi inside the model state
_VEL = {4: (4, 5, 6, 7), 6: (6, 7, 8, 9, 10, 11)}   # bounded velocities
# A full solve stops iterating (status "maxiter") once this share of the budget is used.
_ITERATE_SHARE = 0.5
# OSQP's Ruiz scaling iterations for the real-time iteration: every step changes the QP's
# matrices, so OSQP rescales and refactors each step; one iteration instead of ten halved
# the step (pose-fig35: 1.2 -> 0.68 ms) with the same closed loop, while the converged
# SQP kept ten (with one it stalled in mpc-corridor). docs/mpc.md has the numbers.
_RTI_SCALING = 1
# Threads for the shooting map's Jacobians in the C step, by model: each takes a share of
# the stages (controllers/native/wv_stages.c; the thrusts do not depend on the count).
# Measured with `wievle bench mpc`, in the same runs as the one-thread code: two took the
# 6-DOF map from 1.09-1.42 to 0.66-0.74 ms per step; on the 4-DOF map (0.15 ms) they did
# not help (0.16-0.19 ms, and the full SQP's 2.0-2.1 went to 2.5 ms): handing a range to a
# sleeping thread costs about what its half of the stages saves.
_STAGE_THREADS = {4: 1, 6: 2}


class NonlinearMPC(HorizonController):
    """Nonlinear MPC with thrust bounds and soft depth and wall constraints.

    Parameters
    ----------
    params : VehicleParams
    config : MPCConfig, optional
        Default: ``controllers/mpc/<preset>.toml``.
    environment : Environment, optional
        Depth limits, walls and blocks (scenario ``[constraints]``).
    real_time : bool
        One SQP iteration per call (real-time iteration) instead of a converged solve.

    Attributes
    ----------
    substeps : int
        RK4 sub-steps per shooting interval.
    nu_max : (4,) array
        Velocity bounds [m/s, rad/s] of the prediction.

    See :class:`~wievle_ocp.controllers.horizon.HorizonController` for the statistics.
    """

    def __init__(self, params: VehicleParams, config: MPCConfig | None = None,
                 environment: Environment | None = None, real_time: bool = False) -> None:
        super().__init__(params, config or load_mpc_config(params.name))
        cfg = self.config
        self.env = environment or Environment()
        self.real_time = real_time
        self.dof = cfg.dof
        self.name = "nmpc" + ("-6dof" if self.dof == 6 else "") + ("-rt" if real_time else "")
        self.n = 12 if self.dof == 6 else 8
        self.nu_max = velocity_bounds(params)
        self.substeps = rk4_substeps(params, self.dt, self.nu_max)
        self.layout = QPLayout(self.n, N_THRUST, n_soft(self.env), cfg.horizon)
        stage, terminal = self._weights()
        self.qp = StageQP(self.layout, stage, terminal, 2.0 * cfg.r_effort, 2.0 * cfg.r_rate,
                          2.0 * cfg.slack_l2, (0, 1, 2), cfg.rate_limit_n > 0, cfg.osqp_eps,
                          cfg.osqp_max_iter)
        self._start()

    def _weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Stage Hessian diagonal and terminal Hessian (OSQP's 1/2: twice the weights)."""
        cfg = self.config
        P4 = riccati_terminal(self.params, cfg)
        if self.dof == 4:
            return 2.0 * np.array([*cfg.q_position, cfg.q_yaw, *cfg.q_velocity]), 2.0 * P4
        qa = cfg.q_attitude
        stage = np.array([*cfg.q_position, qa[0], qa[1], cfg.q_yaw, *cfg.q_velocity[:3],
                          qa[2], qa[3], cfg.q_velocity[3]])
        terminal = np.diag(stage)
        idx = list(DOF4_IN_DOF6)
        terminal[np.ix_(idx, idx)] = P4
        return 2.0 * stage, 2.0 * terminal

    def _problem(self) -> NativeProblem:
        """The C step's data; OSQP is set up on the QP linearised at hover (a start there)."""
        cfg, L = self.config, self.layout
        margin = self.params.hull.radius_m + cfg.wall_margin_m
        depth_min = max(self.env.depth_min_m, cfg.depth_min_m)
        # Velocity bounds of the prediction (they keep the explicit RK4 stable).
        vmax = self.nu_max if self.dof == 4 else np.r_[self.nu_max[:3], np.inf, np.inf,
                                                      self.nu_max[3]]
        x_hi = np.full(self.n, np.inf)
        x_hi[list(_VEL[self.dof])] = vmax
        zeros = np.zeros((L.N, L.ns))
        z_lo = L.join(np.tile(-x_hi, (L.N, 1)), np.zeros((L.N, L.m)), zeros)
        z_hi = L.join(np.tile(x_hi, (L.N, 1)), np.zeros((L.N, L.m)), np.full((L.N, L.ns), np.inf))
        q_extra = np.zeros(L.nz)
        q_extra[L.s0:] = cfg.slack_l1
        budget = _ITERATE_SHARE * cfg.time_budget_ms if cfg.time_budget_ms > 0.0 else math.inf
        model_states = np.arange(12) if self.dof == 6 else np.array(DOF4_IN_DOF6)
        own = ({"WV_LINEAR": 0, "WV_REAL_TIME": int(self.real_time), "WV_YAW": _YAW[self.dof],
                "WV_ITERATE_BUDGET_MS": budget,
                "WV_STAGE_THREADS_DEFAULT": _STAGE_THREADS[self.dof]},
               {"wv_model_states": ("int", model_states), "wv_x_hi": ("double", x_hi),
                "wv_z_lo": ("double", z_lo.copy()), "wv_z_hi": ("double", z_hi.copy()),
                "wv_q_extra": ("double", q_extra)})
        defines, arrays = merge_data(self._common_data(), self.qp.native_data(),
                                     environment_data(self.env, depth_min, margin), own)
        params, dof, dt, substeps, N = self.params, self.dof, self.dt, self.substeps, L.N
        # one stage's map: the C step runs it for every stage (in threads for 6 DOF)
        model = self._model_code("nmpc", dof, substeps,
                                 extra=lambda: shooting_map(params, dof, dt, substeps, 1))
        # OSQP's initial data: the QP of a start at hover, with the ZOH linearisation there
        # (the first step's linearisation, to first order; it sets OSQP's scaling only).
        point = trim(params, HOVER_DEPTH_M).require()
        Ad, Bd = linearise(params, point.x, point.thrust, dof).discretise(dt)
        x_hover = point.x[model_states]
        X = np.tile(x_hover, (L.N, 1))
        c0 = x_hover - Ad @ x_hover - Bd @ point.thrust
        rows = soft_rows(self.env, X[:, 0:2], depth_min, margin, cfg.box_sharpness)
        Ax = self.qp.matrix_values(np.broadcast_to(Ad, (N, L.n, L.n)),
                                   np.broadcast_to(Bd, (N, L.n, L.m)), rows.G)
        lo_t, hi_t = self.thrust_bounds()
        z_lo[L.u0:L.s0].reshape(L.N, L.m)[:] = lo_t
        z_hi[L.u0:L.s0].reshape(L.N, L.m)[:] = hi_t
        lo, hi = self.qp.bounds(np.tile(-c0, (N, 1)), rows.g, cfg.rate_limit_n, z_lo, z_hi)
        Px = self.qp.hessian_values(np.ones(L.nz))
        arrays |= {"wv_Ax_setup": ("double", Ax), "wv_Px_setup": ("double", Px)}
        return NativeProblem(defines, arrays, model,
                             self.qp.osqp_problem(q_extra, lo, hi, Ax, Px,
                                                  _RTI_SCALING if self.real_time else 10),
                             f"{self.name} for the {self.params.name!r} vehicle")


def nmpc_variant(params: VehicleParams, environment: Environment | None, real_time: bool,
                 dof: int | None = None, settings: str | None = None) -> NonlinearMPC:
    """Build ``nmpc`` / ``nmpc-rt`` with the preset's settings, or those of ``settings`` (a
    preset name or settings TOML), optionally with another dof."""
    config = load_mpc_config(settings or params.name)
    if dof is not None:
        config = replace(config, dof=dof)
    return NonlinearMPC(params, config, environment, real_time)
