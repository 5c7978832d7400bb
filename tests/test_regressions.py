"""Regressions the rest of the suite did not catch (issue 14): each test names the bug it
is there for and checks it against an oracle that is not the code under test."""

import dataclasses
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from wievle_ocp.controllers import make_controller
from wievle_ocp.controllers.linear_mpc import (
    REF_DEPTH_MARGIN_M,
    LinearMPC,
    hover_model,
    riccati_terminal,
)
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.controllers.nmpc import NonlinearMPC
from wievle_ocp.controllers.nmpc_reference import ReferenceOCP, governed_reference, model_state
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.environment import Environment, Wall
from wievle_ocp.models.params import load_params
from wievle_ocp.models.trim import trim
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate


def _short(name: str, duration: float):
    return dataclasses.replace(load_scenario(name), duration=duration)


# --------------------------------------------------------------------------- yaw wrap

@pytest.mark.parametrize("controller", ["lqr", "mpc-linear", "nmpc-rt"])
def test_a_yaw_step_across_180_deg_turns_the_short_way(controller):
    """``yaw-wrap``: 170 -> -170 deg is a 20 deg turn to starboard (psi increasing through
    180 deg). A yaw error left unwrapped (340 deg) turns the other way, so the yaw read off
    the logged state, unwrapped here with NumPy, leaves [0, 40] deg at once."""
    result = simulate(_short("yaw-wrap", 6.0), controller)
    turned = np.degrees(np.unwrap(result.x[:, 5]) - result.x[0, 5])
    assert turned.min() > -2.0 and turned.max() < 40.0
    assert turned[-1] == pytest.approx(20.0, abs=2.0)


# --------------------------------------------------------------------------- thrust bounds

@pytest.mark.parametrize("controller, scenario_name", [("mpc-linear", "translate-30m"),
                                                       ("nmpc-rt", "pose-fig35")])
def test_every_planned_thrust_is_inside_the_bounds_before_the_final_clip(controller,
                                                                         scenario_name):
    """The MPCs' optimisations carry [T_REV, T_FWD] (x health) themselves: every thrust of
    every plan (``HorizonController.plan``, what the solver returned, before the final clip
    of the command) is inside them. The scenarios drive the thrusters to their forward bound
    (a plan within 0.2 N of it); with the bounds removed from the optimisation the plans
    leave the box although the clipped commands never do."""
    scenario = _short(scenario_name, 4.0)
    params = scenario.vehicle_params()
    ctrl = make_controller(controller, params, "pose", 1.0 / scenario.controller_hz,
                           scenario.environment)
    plans = []
    step = ctrl.step

    def recording_step(t, x_hat, reference):
        out = step(t, x_hat, reference)
        if ctrl.plan is not None and ctrl.last_status in ("ok", "rt", "maxiter"):
            plans.append(np.array(ctrl.plan, copy=True))
        return out

    ctrl.step = recording_step
    simulate(scenario, ctrl)
    planned = np.concatenate(plans)
    lo, hi = params.thrusters.t_rev_n, params.thrusters.t_fwd_n
    # OSQP (nmpc-rt) stops at eps_abs + eps_rel |A z| on every row (the box rows too): a
    # plan may leave the box by that much (0.054 N at 53 N, eps 1e-3). DAQP (mpc-linear)
    # holds its simple bounds exactly (an active bound is fixed at its value). A plan
    # without the bounds leaves them by newtons.
    eps = ctrl.config.osqp_eps
    tol = 1e-6 if controller == "mpc-linear" else eps + eps * max(abs(lo), hi)
    assert len(plans) > 20
    assert planned.min() >= lo - tol and planned.max() <= hi + tol
    assert planned.max() >= hi - 0.2       # the bound is active: the test can see it go


# --------------------------------------------------------------------------- RK4 sub-steps

def _rk4_gain(z: np.ndarray) -> np.ndarray:
    """|R(z)| of classical RK4, R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 (Butcher 2016)."""
    return np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)


@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_rk4_substeps_are_stable_everywhere_in_the_velocity_box(preset):
    """The prediction's sub-step h = dt / M against the model itself: the eigenvalues of
    d(nu_dot)/d(nu) of the 4-DOF model (central differences), at every corner of the
    velocity box (all axes at their bounds at once: with isotropic drag the translational
    rate is largest there), times h, inside RK4's stability region |R(h lambda)| <= 1.
    Replaces a check pinned to the sub-step count of one preset (``M == 19``)."""
    import casadi as ca

    from wievle_ocp.controllers.mpc_config import load_mpc_config
    from wievle_ocp.controllers.prediction import rk4_substeps, velocity_bounds
    from wievle_ocp.models.dynamics import state_derivative
    from wievle_ocp.models.params import load_params

    params = load_params(preset)
    dt = load_mpc_config(preset).dt_s
    nu_max = velocity_bounds(params)
    h = dt / rk4_substeps(params, dt, nu_max)
    x = ca.SX.sym("x", 8)
    f = ca.Function("f", [x], [state_derivative(params, x, ca.DM.zeros(4), ca.DM.zeros(3), 4)])
    worst = 0.0
    for signs in np.array(np.meshgrid(*[[-1.0, 1.0]] * 4)).reshape(4, -1).T:
        x0 = np.r_[0.0, 0.0, 5.0, 0.0, signs * nu_max]
        J = np.column_stack([
            (np.asarray(f(x0 + d)).ravel() - np.asarray(f(x0 - d)).ravel())[4:8] / 2e-6
            for d in 1e-6 * np.eye(8)[4:8]])
        worst = max(worst, float(_rk4_gain(h * np.linalg.eigvals(J)).max()))
    assert worst <= 1.0


# --------------------------------------------------------------------------- offset-free

def test_nmpc_rt_is_offset_free_against_a_current():
    """``mpc-current`` (0.2 m/s, unknown to the controller) flown for 80 s: an offset-free
    controller's steady state is exact, so the error goes to zero, below 1 mm as for the
    other offset-free MPCs (without the observer the offset is centimetres). Replaces a
    bound set just above one run's 60 s figure ("measured 6.9 mm")."""
    result = simulate(_short("mpc-current", 80.0), "nmpc-rt")
    error = np.linalg.norm(result.x[-1, 0:3] - result.reference[-1, 0:3])
    yaw = abs(np.degrees(np.angle(np.exp(1j * (result.x[-1, 5] - result.reference[-1, 3])))))
    assert error < 1e-3 and yaw < 0.1


# --------------------------------------------------------------------------- the NMPC's OCP

def test_the_nmpc_plan_is_the_ipopt_solution_of_the_ocp_it_states():
    """The optimal control problem of controllers/nmpc.py's docstring, written out in
    CasADi Opti (controllers/nmpc_reference.py: shooting map, thrust box, hard velocity
    bounds; position, yaw residual 2 sin(e/2), velocity, Riccati terminal and effort
    costs) and solved by IPOPT, against
    the converged plan of the C step's Gauss-Newton SQP for a 90 deg yaw step at hover
    (open water: the soft depth rows stay inactive; observer off). A fixed point of the SQP
    is a KKT point of the NLP, so they must agree: measured 8e-6 N over the plan; with the
    yaw residual replaced by the plain error e the plan moves by 0.05 N."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), osqp_eps=1e-8, osqp_max_iter=200000,
                  tol_thrust_n=1e-8, tol_state=1e-10, max_iter=100, disturbance_time_s=0.0)
    ctrl = NonlinearMPC(params, cfg)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ref = np.array([0.0, 0.0, 5.0, math.radians(90.0)])
    ctrl.reset(x0)
    ctrl.step(0.0, x0, ref)
    plan = ctrl.plan

    oracle = ReferenceOCP(params, cfg, tol=1e-12).solve(x0[list(DOF4_IN_DOF6)], ref)
    assert oracle.status == "Solve_Succeeded"
    ipopt_plan = oracle.plan
    np.testing.assert_allclose(plan, ipopt_plan, rtol=0.0, atol=2e-3)


def test_the_reference_ocp_poses_the_problem_the_c_step_solves_for_a_far_target():
    """``wievle bench nlp`` compares nmpc's plans with IPOPT's solution of the OCP at the
    reference the C step plans for (controllers/nmpc_reference.py, governed_reference): for
    a target 3 m ahead, 1 m ahead (position_cap_m). Solved to convergence (85 SQP iterations with
    these tolerances), the C step's plan is IPOPT's for the governed target to 1e-4 N
    (measured 6e-7 N), and 18 N away from IPOPT's for the raw target, so a missing cap is
    seen. From a start at 3.5 m/s, beyond the prediction's surge bound, the plan is IPOPT's
    from the clipped start (6e-7 N) and 0.1 N from the unclipped one's (model_state). A
    target above the soft depth floor is placed REF_DEPTH_MARGIN_M below it. The yaw wrap
    of model_state is not seen here: the OCP is 2 pi periodic in the yaw."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), osqp_eps=1e-8, osqp_max_iter=200000,
                  tol_thrust_n=1e-8, tol_state=1e-10, max_iter=100, disturbance_time_s=0.0)
    ctrl = NonlinearMPC(params, cfg)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    target = np.array([3.0, 0.0, 5.0, 0.0])
    ctrl.reset(x0)
    ctrl.step(0.0, x0, target)
    assert ctrl.last_status == "ok"
    ref = governed_reference(x0, target, cfg, Environment())
    np.testing.assert_allclose(ref, [cfg.position_cap_m, 0.0, 5.0, 0.0], atol=1e-12)
    governed = ReferenceOCP(params, cfg, tol=1e-12).solve(model_state(x0, ref, ctrl.nu_max),
                                                          ref)
    raw = ReferenceOCP(params, cfg, tol=1e-12).solve(model_state(x0, target, ctrl.nu_max),
                                                     target)
    np.testing.assert_allclose(ctrl.plan, governed.plan, rtol=0.0, atol=1e-4)
    assert np.abs(ctrl.plan - raw.plan).max() > 1.0
    # a start faster than the prediction's surge bound (3.07 m/s): the C step clips it
    fast = np.r_[0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 3.5, np.zeros(5)]
    ctrl.reset(fast)
    ctrl.step(0.0, fast, target)
    assert ctrl.last_status == "ok"
    ref = governed_reference(fast, target, cfg, Environment())
    clipped = ReferenceOCP(params, cfg, tol=1e-12).solve(model_state(fast, ref, ctrl.nu_max),
                                                         ref)
    unclipped = ReferenceOCP(params, cfg, tol=1e-12).solve(fast[list(DOF4_IN_DOF6)], ref)
    np.testing.assert_allclose(ctrl.plan, clipped.plan, rtol=0.0, atol=1e-4)
    assert np.abs(ctrl.plan - unclipped.plan).max() > 0.01
    near_floor = np.r_[0.0, 0.0, 0.5, np.zeros(9)]
    above = governed_reference(near_floor, np.array([0.0, 0.0, 0.1, 0.0]), cfg, Environment())
    assert above[2] == pytest.approx(cfg.depth_min_m + REF_DEPTH_MARGIN_M)


# --------------------------------------------------------------------------- the linear MPC's QP

@pytest.mark.parametrize("yaw_deg, rate_limit, rate_weight",
                         [(0.0, 0.0, 0.0), (35.0, 0.0, 0.0), (35.0, 0.5, 0.01)])
def test_the_mpc_linear_plan_is_the_solution_of_the_qp_it_states(yaw_deg, rate_limit,
                                                                 rate_weight):
    """The QP of controllers/linear_mpc.py's LinearMPC docstring, written out here with the
    states as variables (CasADi Opti, IPOPT), against the C step's plan, which solves it
    condensed (controllers/condensing.py) with DAQP. The start is chosen so that the cost,
    the thrust box and a soft wall row are all active: the vehicle 0.2 m behind a wall at
    x = 1 m (free side x < 1, margin = hull radius + wall margin), the target 0.4 m beyond
    it, a heading 40 deg off the target's, the soft depth floor 0.1 m below (observer off,
    with and without a thrust-rate cost and limit, the previous thrust the hover trim). The
    plan must agree to 1e-5 N; a wall row not turned into the error frame, or a condensed
    gradient without the start's velocities, moves it by newtons."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), disturbance_time_s=0.0,
                  rate_limit_n=rate_limit, r_rate=rate_weight)
    env = Environment(depth_min_m=0.5, walls=(Wall(point=(1.0, 0.0), normal=(-1.0, 0.0)),))
    ctrl = LinearMPC(params, cfg, env)
    psi = math.radians(yaw_deg)
    x0 = np.r_[0.63, 0.05, 0.6, 0.0, 0.0, psi, 0.1, -0.05, 0.02, 0.0, 0.0, 0.1]
    ref = np.array([1.23, 0.3, 0.6, psi + math.radians(40.0)])
    ctrl.reset(x0)
    ctrl.step(0.0, x0, ref)
    plan = ctrl.plan

    N = cfg.horizon
    Ad, Bd = hover_model(params, cfg.dt_s)
    Q = np.diag([*cfg.q_position, cfg.q_yaw, *cfg.q_velocity])
    P_terminal = riccati_terminal(params, cfg)
    t, hover = params.thrusters, trim(params, 5.0).thrust
    margin = params.hull.radius_m + cfg.wall_margin_m
    depth_min = max(env.depth_min_m, cfg.depth_min_m)
    c, s = math.cos(psi), math.sin(psi)
    R = np.array([[c, -s], [s, c]])                         # body-yaw axes -> NED
    e0 = np.r_[R.T @ (x0[0:2] - ref[0:2]), x0[2] - ref[2], x0[5] - ref[3],
               x0[[6, 7, 8, 11]]]
    opti = ca.Opti()
    E, U = opti.variable(8, N + 1), opti.variable(4, N)
    S = opti.variable(3, N)                                 # depth min, depth max, wall
    opti.subject_to(E[:, 0] == e0)
    opti.subject_to(ca.vec(S) >= 0)
    cost = 0
    for k in range(N):
        e = E[:, k + 1]
        opti.subject_to(e == Ad @ E[:, k] + Bd @ U[:, k])
        opti.subject_to(opti.bounded(t.t_rev_n - hover, U[:, k], t.t_fwd_n - hover))
        p_xy = ref[0:2] + R @ e[0:2]
        z = ref[2] + e[2]
        opti.subject_to(z + S[0, k] >= depth_min)
        opti.subject_to(-z + S[1, k] >= -env.depth_max_m if math.isfinite(env.depth_max_m)
                        else S[1, k] >= 0)
        n, p0 = np.array([-1.0, 0.0]), np.array([1.0, 0.0])
        opti.subject_to(ca.dot(n, p_xy - p0) + S[2, k] >= margin)
        cost += ca.bilin(Q, e, e) if k < N - 1 else ca.bilin(P_terminal, e, e)
        cost += cfg.r_effort * ca.sumsqr(U[:, k])
        du = U[:, k] - (U[:, k - 1] if k > 0 else 0.0)     # u_prev = 0: the hover trim
        cost += cfg.r_rate * ca.sumsqr(du)
        if rate_limit > 0.0:
            opti.subject_to(opti.bounded(-rate_limit, du, rate_limit))
        cost += cfg.slack_l1 * ca.sum1(S[:, k]) + cfg.slack_l2 * ca.sumsqr(S[:, k])
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-12,
                                                   "sb": "yes"})
    sol = opti.solve()
    oracle = np.asarray(sol.value(U)).T + hover
    e_opt = np.asarray(sol.value(E))
    x_pred = ref[0] + (R @ e_opt[0:2])[0]                 # NED x of every stage
    assert np.max(x_pred) > 1.0 - margin - 1e-4            # the wall row is active
    steps = np.abs(np.diff(np.vstack([hover, oracle]), axis=0))
    if rate_limit > 0.0:                                   # the rate rows are active
        assert steps.max() > rate_limit - 1e-4
    else:                                                  # the thrust box is active
        assert oracle.max() > t.t_fwd_n - 1e-3 or oracle.min() < t.t_rev_n + 1e-3
    np.testing.assert_allclose(plan, oracle, rtol=0.0, atol=1e-5)
