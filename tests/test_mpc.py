"""Tests for the MPCs (``nmpc``, ``nmpc-rt``, ``mpc-linear``) and the ``lqr`` baseline."""

from dataclasses import replace
from functools import cache

import numpy as np
import pytest

from wievle_ocp.controllers import controller_names, make_controller
from wievle_ocp.controllers.disturbance import DisturbanceObserver
from wievle_ocp.controllers.linear_mpc import LinearMPC, StageQP
from wievle_ocp.controllers.lqr import LQRController
from wievle_ocp.controllers.mpc_config import MPC_DIR, load_mpc_config
from wievle_ocp.controllers.nmpc import NonlinearMPC
from wievle_ocp.controllers.nmpc_reference import ReferenceOCP, governed_reference, model_state
from wievle_ocp.controllers.prediction import rk4_substeps, shooting_map, velocity_bounds
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.params import load_params
from wievle_ocp.models.trim import trim
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate

POSE_TARGETS = ["pose-fig34", "pose-fig35", "pose-fig36"]
# Every (scenario, controller) run of this file; each is simulated once and shared.
# (nmpc-6dof-rt reaches pose-fig35 in tests/test_export.py; 8 ms a step, not three more runs)
RUNS = ([(s, c) for s in POSE_TARGETS for c in ("nmpc", "mpc-linear", "nmpc-rt")]
        + [("mpc-corridor", "nmpc"), ("mpc-wall-start", "nmpc"), ("mpc-current", "nmpc-rt"),
           ("pose-fig35", "lqr")])
BOUND_TOL_N = 1e-6


@cache
def run(scenario: str, controller: str) -> tuple[SimResult, object]:
    """Simulate once; return the result and the controller (for its status counts)."""
    sc = load_scenario(scenario)
    ctrl = make_controller(controller, sc.vehicle_params(), sc.reference_kind,
                           1.0 / sc.controller_hz, sc.environment)
    return simulate(sc, ctrl), ctrl


def final_errors(result: SimResult) -> tuple[float, float]:
    """Final position error [m] and wrapped yaw error [deg]."""
    x, ref = result.x[-1], result.reference[-1]
    yaw = np.degrees(np.arctan2(np.sin(x[5] - ref[3]), np.cos(x[5] - ref[3])))
    return float(np.linalg.norm(x[0:3] - ref[0:3])), float(abs(yaw))


def clearance(scenario: str, result: SimResult) -> np.ndarray:
    """Hull-to-wall clearance at every logged step [m]."""
    sc = load_scenario(scenario)
    return sc.environment.clearance(result.x[:, 0:2], sc.vehicle_params().hull.radius_m)


def test_registry_has_every_mpc_and_the_lqr():
    assert {"nmpc", "nmpc-rt", "nmpc-6dof", "nmpc-6dof-rt", "mpc-linear", "lqr"} <= set(
        controller_names())


@pytest.mark.parametrize(("scenario", "controller"), RUNS)
def test_every_thrust_stays_within_its_bounds(scenario, controller):
    result, _ = run(scenario, controller)
    assert np.all(result.thrust_cmd >= result.t_min - BOUND_TOL_N)
    assert np.all(result.thrust_cmd <= result.t_max + BOUND_TOL_N)


@pytest.mark.parametrize("controller", [
    "nmpc", "mpc-linear", "nmpc-rt",
    pytest.param("nmpc-6dof-rt", marks=pytest.mark.campaign)])   # 8 ms a step: -m campaign
@pytest.mark.parametrize("scenario", POSE_TARGETS)
def test_mpcs_reach_the_thesis_pose_targets_with_the_pid_tolerances(scenario, controller):
    result, ctrl = run(scenario, controller)
    position, yaw = final_errors(result)
    assert position < 0.05 and yaw < 1.0, (position, yaw, ctrl.status_counts)


def test_nmpc_stays_inside_the_corridor_and_reaches_its_end():
    result, ctrl = run("mpc-corridor", "nmpc")
    assert clearance("mpc-corridor", result).min() > -0.02
    position, yaw = final_errors(result)
    assert position < 0.05 and yaw < 1.0, (position, yaw)


def test_a_start_inside_a_wall_recovers_without_cascading_failures():
    result, ctrl = run("mpc-wall-start", "nmpc")
    c = clearance("mpc-wall-start", result)
    assert c[0] == pytest.approx(-0.1)
    # Out of the wall within 2 s, and inside the corridor from then on.
    assert c[int(2.0 / ctrl.dt):].min() > -0.02
    fallbacks = sum(v for k, v in ctrl.status_counts.items() if k.startswith("fallback"))
    assert fallbacks <= 2, ctrl.status_counts
    assert final_errors(result)[0] < 0.05


def test_an_injected_solver_failure_uses_the_shifted_plan_then_hover():
    params = load_params("thesis")
    ctrl = NonlinearMPC(params, real_time=True)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ref = np.array([2.0, 0.0, 5.0, 0.0])
    ctrl.reset(x0)
    ctrl.inject_failures({1, 2} | set(range(5, 5 + ctrl.config.horizon + 1)))
    ctrl.step(0.0, x0, ref)
    plan = ctrl.plan
    statuses, commands = [], []
    for k in range(1, 5 + ctrl.config.horizon + 1):
        commands.append(ctrl.step(k * ctrl.dt, x0, ref))
        statuses.append(ctrl.last_status)
    assert statuses[0:2] == ["fallback-shifted"] * 2
    np.testing.assert_allclose(commands[0:2], plan[1:3])
    assert statuses[2:4] == ["rt"] * 2
    assert statuses[-1] == "fallback-hover"
    np.testing.assert_allclose(commands[-1], trim(params, 5.0).thrust)
    counts = ctrl.status_counts
    assert counts["fallback-shifted"] + counts["fallback-hover"] == 2 + ctrl.config.horizon + 1


def test_near_hover_nmpc_and_linear_mpc_plan_the_same_thrust():
    """Small moves from hover: the hover linearisation is the NMPC's model to first order.

    Both are solved tightly (OSQP 1e-7, SQP to 1e-7 N) so that the comparison is of the
    formulations. Their models agree at hover to 1e-17; what the linear MPC lacks is the
    quadratic drag k |v| v, whose slope is zero at rest. Its share of the plan therefore
    grows with the speed of the move: the plans must agree to a few percent for a 1 mm
    move, and the difference must scale with the square of the move (x100 for x10),
    which a modelling error of any other order would not. Measured: 1.2 % at 1 mm,
    0.14 N vs 1.4e-3 N for 1 cm vs 1 mm (ratio 101).
    """
    params = load_params("thesis")
    config = replace(load_mpc_config("thesis"), osqp_eps=1e-7, osqp_max_iter=200000,
                     tol_thrust_n=1e-7, tol_state=1e-10, max_iter=50)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    diff = {}
    for move in (0.01, 0.001):
        plans = []
        for ctrl in (NonlinearMPC(params, config), LinearMPC(params, config)):
            ctrl.reset(x0)
            ctrl.step(0.0, x0, np.array([move, -move, 5.0 + move, 0.0]))
            plans.append(ctrl.plan)
        excursion = np.abs(plans[1] - plans[1][-1]).max()
        assert excursion > 10.0 * move  # the plans do move the thrusters
        diff[move] = (np.abs(plans[0] - plans[1]).max(), excursion)
    assert diff[0.001][0] < 0.03 * diff[0.001][1]
    assert 50.0 < diff[0.01][0] / diff[0.001][0] < 200.0


def _step_at_rest_towards_3m(ctrl, health: np.ndarray) -> np.ndarray:
    """Reset the controller at hover at rest, tell it the thruster health and take one step
    towards a target 3 m ahead; the thrust [N]."""
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ctrl.reset(x0)
    ctrl.set_health(health)
    return ctrl.step(0.0, x0, np.array([3.0, 0.0, 5.0, 0.0]))


@pytest.mark.parametrize("cls", [NonlinearMPC, LinearMPC])
def test_thrust_bounds_follow_thruster_health(cls):
    params = load_params("thesis")
    ctrl = cls(params)
    # a weak thruster that can still hold its share of the hover trim (41 of 45 N); the
    # move asks it for more (46.6 N healthy), so its bound is active
    health = np.array([1.0, 0.85, 1.0, 1.0])
    _step_at_rest_towards_3m(ctrl, health)
    # the plan itself (before the command's final clip), to OSQP's stopping tolerance
    plan, t = ctrl.plan, params.thrusters
    tol = ctrl.config.osqp_eps * (1.0 + t.t_fwd_n)
    assert np.all(plan <= t.t_fwd_n * health + tol) and np.all(plan >= t.t_rev_n * health - tol)
    assert plan[:, 1].max() > t.t_fwd_n * 0.85 - 0.2     # ... and reached


def test_lqr_thrust_is_allocated_within_the_bounds_at_any_error():
    params = load_params("thesis")
    lqr = LQRController(params, 0.01)
    x = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    for ref in ([100.0, -50.0, 20.0, 3.0], [0.01, 0.0, 5.0, 0.0]):
        t = lqr.step(0.0, x, np.array(ref))
        assert np.all(t <= params.thrusters.t_fwd_n + BOUND_TOL_N)
        assert np.all(t >= params.thrusters.t_rev_n - BOUND_TOL_N)


def test_rk4_substeps_keep_the_stiff_thesis_model_stable_at_the_velocity_bounds():
    params = load_params("thesis")
    cfg = load_mpc_config("thesis")
    nu_max = velocity_bounds(params)
    M = rk4_substeps(params, cfg.dt_s, nu_max)
    F_val, _ = shooting_map(params, 4, cfg.dt_s, M, 1)
    x = np.r_[0.0, 0.0, 5.0, 0.0, nu_max]
    x_next = np.asarray(F_val(x, np.full(4, params.thrusters.t_rev_n), np.zeros(4))).ravel()
    assert np.all(np.isfinite(x_next))
    # Drag decelerates: the speeds fall without overshooting through zero.
    assert np.all(x_next[4:8] < nu_max) and np.all(x_next[4:8] > -nu_max)


def test_the_qp_keeps_its_sparsity_when_values_change():
    ctrl = LinearMPC(load_params("thesis"))
    qp: StageQP = ctrl.qp
    A = np.broadcast_to(ctrl._Ad, (ctrl.layout.N, 8, 8))
    B = np.broadcast_to(ctrl._Bd, (ctrl.layout.N, 8, 4))
    G = np.zeros((ctrl.layout.N, ctrl.layout.ns, 3))
    # Explicit zeros are kept: the value vector length never depends on the values.
    assert qp.matrix_values(A, B, G).shape == qp.matrix_values(A, 2.0 * B, G + 1.0).shape


def test_mpc_settings_reject_unknown_keys(tmp_path, monkeypatch):
    text = (MPC_DIR / "thesis.toml").read_text() + "bogus = 1\n"
    (tmp_path / "thesis.toml").write_text(text)
    monkeypatch.setattr("wievle_ocp.controllers.mpc_config.MPC_DIR", tmp_path)
    with pytest.raises(ValueError, match="bogus: unknown key"):
        load_mpc_config("thesis")


@pytest.mark.parametrize("field", ["r_effort", "slack_l2"])
def test_mpc_settings_reject_a_weight_that_leaves_the_qp_not_strictly_convex(
        field, tmp_path, monkeypatch):
    """mpc-linear's condensed QP needs a positive definite Hessian (DAQP): a zero effort or
    slack weight is refused when the file is read, naming it, not deep in the build."""
    lines = [f"{field} = 0.0" if line.startswith(f"{field} ") else line
             for line in (MPC_DIR / "thesis.toml").read_text().splitlines()]
    (tmp_path / "thesis.toml").write_text("\n".join(lines) + "\n")
    monkeypatch.setattr("wievle_ocp.controllers.mpc_config.MPC_DIR", tmp_path)
    with pytest.raises(ValueError, match=f"thesis.toml.*{field}: must be > 0"):
        load_mpc_config("thesis")


def test_the_6dof_nmpc_builds_and_commands_bounded_thrust():
    params = load_params("physical")
    ctrl = NonlinearMPC(params, replace(load_mpc_config("physical"), dof=6), real_time=True)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ctrl.reset(x0)
    ctrl.step(0.0, x0, np.array([1.0, 0.0, 5.0, 0.0]))
    assert ctrl.name == "nmpc-6dof-rt" and ctrl.last_status == "rt"
    t, tol = params.thrusters, ctrl.config.osqp_eps * (1.0 + params.thrusters.t_fwd_n)
    assert np.all(ctrl.plan <= t.t_fwd_n + tol) and np.all(ctrl.plan >= t.t_rev_n - tol)


@pytest.mark.parametrize("name", ["nmpc-rt", "mpc-linear"])
def test_an_exceeded_time_budget_falls_back_to_hover(name):
    # A budget no solve can meet (1 ns) makes the timing check deterministic: every call is
    # late, there is never a plan to shift, so every command is the hover trim.
    params = load_params("thesis")
    config = replace(load_mpc_config("thesis"), time_budget_ms=1e-6)
    ctrl = (NonlinearMPC(params, config, real_time=True) if name == "nmpc-rt"
            else LinearMPC(params, config))
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ctrl.reset(x0)
    hover = trim(params, 5.0).thrust
    for k in range(3):
        np.testing.assert_allclose(ctrl.step(0.1 * k, x0, np.array([2.0, 0.0, 5.0, 0.0])),
                                   hover, atol=1e-9)
    assert ctrl.status_counts == {"fallback-hover": 3}


@pytest.mark.parametrize("controller", ["mpc-linear", "nmpc-rt"])
def test_mpcs_reach_a_pose_target_on_the_physical_preset(controller):
    # Ten times the moving mass, T200 16 V limits, 50 ms thruster lag the MPCs do not model:
    # the same tolerances as for the thesis preset.
    result, _ = run("pose-fig35-physical", controller)
    position, yaw = final_errors(result)
    assert position < 0.05 and yaw < 1.0
    lo, hi = result.t_min, result.t_max
    assert result.thrust_cmd.min() >= lo - 1e-6 and result.thrust_cmd.max() <= hi + 1e-6


# --------------------------------------------------------------------------- offset-free

def fly_observer(preset: str, d_true: np.ndarray, steps: int, wiggle: float = 0.0
                 ) -> tuple[DisturbanceObserver, np.ndarray]:
    """A plant that is the 4-DOF model (the observer's own RK4 sub-steps) plus the constant
    NED force and yaw moment d_true, at hover thrust plus a differential yaw ``wiggle`` [N]
    (sin); the observer (dt 0.1 s, tau 1 s) sees each new state. Returns it and the state."""
    params = load_params(preset)
    dt = 0.1
    obs = DisturbanceObserver(params, dt, 1.0)
    plant = shooting_map(params, 4, dt, rk4_substeps(params, dt, velocity_bounds(params)), 1)[0]
    x4 = np.r_[0.0, 0.0, 5.0, 0.0, np.zeros(4)]
    hover = trim(params, 5.0).require().thrust
    x12 = np.zeros(12)
    for k in range(steps + 1):
        x12[list(DOF4_IN_DOF6)] = x4
        obs.update(x12)
        if k == steps:
            break
        thrust = hover + wiggle * np.array([1.0, -1.0, 1.0, -1.0]) * np.sin(0.05 * k)
        obs.record(x12, thrust)
        x4 = np.asarray(plant(x4, thrust, d_true)).ravel()
    return obs, x4


def test_disturbance_observer_recovers_a_constant_force_while_turning():
    """The estimate converges to the plant's d (geometric rate 1 - k per step) while the
    heading sweeps, so the body-to-NED rotation is exercised."""
    d_true = np.array([1.5, -0.8, 0.6, 0.02])
    obs, x4 = fly_observer("physical", d_true, 150, wiggle=0.3)       # 15 tau
    assert abs(x4[3]) > np.radians(20.0)
    assert np.allclose(obs.estimate, d_true, rtol=1e-3, atol=1e-5)


@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_the_observer_time_constant_holds_on_a_stiff_model(preset):
    """After one tau the estimate has covered 1 - 1/e of a step in d, also on the stiff
    thesis model whose drag damps the one-step velocity error (with M4 / dt as the
    inverse sensitivity it covered only ~48 % there). Vehicle at hover, d a 2 N push."""
    d_true = np.array([2.0, -1.0, 0.5, 0.0])
    obs, _ = fly_observer(preset, d_true, 10)                           # 1 tau
    fraction = obs.estimate[0:3] / d_true[0:3]
    assert np.allclose(fraction, 1.0 - np.exp(-1.0), atol=0.02), fraction


def test_the_observer_is_off_with_a_zero_time_constant():
    obs = DisturbanceObserver(load_params("thesis"), 0.1, 0.0)
    x = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    obs.record(x, np.zeros(4))
    assert np.all(obs.update(x + 1.0) == 0.0)


def _current_run(controller: str, disturbance_time_s: float) -> SimResult:
    sc = load_scenario("mpc-current")
    params = sc.vehicle_params()
    cfg = replace(load_mpc_config(params.name), disturbance_time_s=disturbance_time_s)
    ctrl = (LQRController(params, 1.0 / sc.controller_hz, cfg) if controller == "lqr"
            else LinearMPC(params, cfg, sc.environment))
    return simulate(sc, ctrl)


@pytest.mark.parametrize("controller", ["lqr", "mpc-linear"])
def test_the_disturbance_estimate_removes_the_offset_a_current_leaves(controller):
    """0.2 m/s current: without the observer a steady offset of centimetres (the model has
    no current); with it the error after 60 s is below 1 mm (steady state is exact; the
    last transient has decayed by then)."""
    with_observer = final_errors(_current_run(controller, 1.0))[0]
    without = final_errors(_current_run(controller, 0.0))[0]
    assert without > 0.02
    assert with_observer < 1e-3


def test_nmpc_rt_holds_the_reference_against_a_current():
    result, ctrl = run("mpc-current", "nmpc-rt")
    position, yaw = final_errors(result)
    # The real-time iteration settles slower and lightly damped: within 1 cm at 60 s
    # (tests/test_regressions.py checks it offset-free, below 1 mm, at 80 s).
    assert position < 0.01 and yaw < 0.1, (position, yaw, ctrl.status_counts)


@pytest.mark.parametrize("real_time", [True, False], ids=["nmpc-rt", "mpc-linear"])
def test_offset_free_also_with_a_thrust_rate_cost(real_time):
    """With r_rate > 0 the rate term must be centred on the previous thrust, not on the hover
    trim: otherwise it pulls the steady state off the cancelling thrust (measured: 19 mm
    offset at r_rate 0.1 against 0.2 m/s). Physical preset, station keeping at 2 m."""
    sc = scenario_from_dict({
        "name": "sk-rate", "preset": "physical", "duration": 60.0, "controller": "pid",
        "initial": {"pose": [0.0, 0.0, 2.0, 0.0]},
        "reference": {"kind": "pose", "value": [0.0, 0.0, 2.0, 0.0]},
        "disturbance": {"current": [0.2, 0.0, 0.0]}})
    params = sc.vehicle_params()
    cfg = replace(load_mpc_config(params.name), r_rate=0.1)
    ctrl = (NonlinearMPC(params, cfg, sc.environment, real_time=True) if real_time
            else LinearMPC(params, cfg, sc.environment))
    result = simulate(sc, ctrl)
    late = result.t >= 40.0
    error = np.linalg.norm(result.x[late, 0:3] - result.reference[late, 0:3], axis=1)
    assert error.mean() < 1e-3, error.mean()


def test_the_6dof_prediction_keeps_depth_on_the_physical_vehicle():
    """The physical WIEVLE pitches ~10 deg at full surge (CG 5 cm low, reaction torques on
    the tilted shafts), which turns the heave thrust; the 4-DOF model cannot see that, so
    nmpc-rt loses about 1 m of depth on the 30 m move (measured 1.01 m), the 6-DOF
    prediction keeps it (measured 0.07 m). Both reach the target."""
    sc = replace(load_scenario("translate-30m"), preset="physical")
    params = sc.vehicle_params()
    depth = {}
    for name in ("nmpc-rt", "nmpc-6dof-rt"):
        ctrl = make_controller(name, params, sc.reference_kind, 1.0 / sc.controller_hz,
                               sc.environment)
        result = simulate(sc, ctrl)
        assert final_errors(result)[0] < 0.05, name
        depth[name] = np.abs(result.x[:, 2] - result.reference[:, 2]).max()
    assert depth["nmpc-6dof-rt"] < 0.15 < 0.5 < depth["nmpc-rt"], depth


def test_the_c_steps_observer_is_the_python_observer():
    """The MPCs' disturbance observer runs inside their C step (controllers/native); the
    LQR's is the Python class. Fed the states and thrusts of an nmpc-rt run against a
    current, the Python observer must give the estimate the C step held after each step
    (1e-9 N: the same arithmetic up to the order of a 4x4 solve)."""
    sc = load_scenario("mpc-current")
    params = sc.vehicle_params()
    ctrl = NonlinearMPC(params, None, sc.environment, real_time=True)
    log: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    class Tap:
        name, dt = ctrl.name, ctrl.dt

        def reset(self, x0: np.ndarray) -> None:
            ctrl.reset(x0)

        def step(self, t: float, x: np.ndarray, ref: np.ndarray) -> np.ndarray:
            thrust = ctrl.step(t, x, ref)
            log.append((x.copy(), thrust, ctrl.disturbance_estimate))
            return thrust

    simulate(sc, Tap())
    observer = DisturbanceObserver(params, ctrl.dt, ctrl.config.disturbance_time_s)
    python = []
    for x, thrust, _ in log:
        python.append(observer.update(x).copy())
        observer.record(x, thrust)
    c_estimates = np.array([d for _, _, d in log])
    assert np.abs(c_estimates[-1]).max() > 1.0          # the current is felt
    np.testing.assert_allclose(c_estimates, np.array(python), rtol=0.0, atol=1e-9)


def test_a_reset_from_a_non_finite_state_is_refused_and_leaves_a_usable_controller():
    """A NaN start would poison the warm start (every later QP fails): refused with an
    error, and the controller, started at hover instead, solves the next steps."""
    params = load_params("thesis")
    ctrl = NonlinearMPC(params, real_time=True)
    bad = np.r_[0.0, 0.0, 5.0, np.zeros(3), np.nan, np.zeros(5)]
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.reset(bad)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    for k in range(3):
        ctrl.step(0.1 * k, x0, np.array([1.0, 0.0, 5.0, 0.0]))
        assert ctrl.last_status == "rt"


def test_a_full_sqp_told_of_a_dead_thruster_at_rest_plans():
    """The full SQP (``nmpc``) told of a dead thruster at rest, its warm start the nominal
    hover thrust (outside the new box): started from it unprojected, the line search's
    iterates left the box and the second QP ran into OSQP's iteration limit, so the step
    fell back to the hover trim. Projected onto the box first, it plans: a solved step
    ("ok" or "maxiter"), every planned thrust within the health bounds, pushing towards the
    target (T1, T3 above the hover trim) with the dead thruster at 0."""
    params = load_params("thesis")
    ctrl = NonlinearMPC(params)
    health = np.array([1.0, 0.5, 1.0, 0.0])
    thrust = _step_at_rest_towards_3m(ctrl, health)
    assert ctrl.last_status in ("ok", "maxiter")
    t, tol = params.thrusters, ctrl.config.osqp_eps * (1.0 + params.thrusters.t_fwd_n)
    plan = ctrl.plan
    assert np.all(plan <= t.t_fwd_n * health + tol) and np.all(plan >= t.t_rev_n * health - tol)
    assert thrust[0] > ctrl.hover_command[0] + 0.3 and thrust[3] == 0.0


def test_a_qp_failing_after_the_first_sqp_iteration_leaves_the_iterate_as_the_plan():
    """``nmpc`` with tight QP settings (osqp_eps 1e-6, osqp_max_iter 20000), at rest, told
    to climb 1 m and turn 172 deg: the QP of the fifth SQP iteration runs into OSQP's
    iteration limit. That used to fail the whole step, so it fell back to the hover trim.
    The solve now ends where a limit of four SQP iterations ends it: status "maxiter" and
    the same plan (to 1e-12 N; with the time budget off nothing else differs), inside the
    thrust box. That iterate is better than hovering: its cost in the OCP written out in
    controllers/nmpc_reference.py, states rolled out, is below that of holding the hover
    trim (measured 6.4e3 against 8.7e3; IPOPT's minimum is 1.1e3)."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), osqp_eps=1e-6, osqp_max_iter=20000,
                  disturbance_time_s=0.0)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    target = np.array([0.0, 0.0, 4.0, 3.0])
    plans, qp_iterations = {}, {}
    for max_iter in (cfg.max_iter, 4):
        ctrl = NonlinearMPC(params, replace(cfg, max_iter=max_iter))
        ctrl.reset(x0)
        ctrl.step(0.0, x0, target)
        assert ctrl.last_status == "maxiter"
        plans[max_iter], qp_iterations[max_iter] = ctrl.plan, ctrl.last_qp_iterations
    # the fifth QP: OSQP's whole iteration limit
    assert qp_iterations[cfg.max_iter] - qp_iterations[4] == cfg.osqp_max_iter
    np.testing.assert_allclose(plans[cfg.max_iter], plans[4], rtol=0.0, atol=1e-12)
    plan = plans[cfg.max_iter]
    t, tol = params.thrusters, cfg.osqp_eps * (1.0 + params.thrusters.t_fwd_n)
    assert np.all(plan <= t.t_fwd_n + tol) and np.all(plan >= t.t_rev_n - tol)
    ref = governed_reference(x0, target, cfg, Environment())
    x4 = model_state(x0, ref, NonlinearMPC(params, cfg).nu_max)
    ocp = ReferenceOCP(params, cfg)
    hover = np.tile(NonlinearMPC(params, cfg).hover_command, (cfg.horizon, 1))
    assert ocp.plan_cost(x4, ref, plan) < ocp.plan_cost(x4, ref, hover)


def test_a_reset_controller_plans_what_it_planned_before_a_run_with_long_qps():
    """OSQP's memory (the controller's) outlives a run; its adaptive rho changes once a QP runs
    past adaptive_rho_interval (50) ADMM iterations, as the first steps of an SQP allowed
    100 iterations do. The same first step (at rest moving at 3.5 m/s, target 3 m ahead)
    planned before and after such a run, with a reset in between, must agree: measured
    5e-10 N; when the reset left rho where the run put it, 7 N apart."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), tol_thrust_n=1e-8, tol_state=1e-10,
                  max_iter=100, disturbance_time_s=0.0)
    ctrl = NonlinearMPC(params, cfg)
    fast = np.r_[0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 3.5, np.zeros(5)]
    target = np.array([3.0, 0.0, 5.0, 0.0])
    ctrl.reset(fast)
    ctrl.step(0.0, fast, target)
    before = ctrl.plan
    rest = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    ctrl.reset(rest)
    ctrl.step(0.0, rest, target)
    ctrl.reset(fast)
    ctrl.step(0.0, fast, target)
    np.testing.assert_allclose(ctrl.plan, before, rtol=0.0, atol=1e-6)


def test_a_time_budget_caps_the_qps_iterations():
    """OSQP's generated code has no time limit: at tight QP settings the climb-and-turn
    step above runs its first QP for thousands of ADMM iterations (measured 4389-5310,
    60-75 ms here, several times that on a slow board). With a time budget (2 ms here) the
    C step caps the QP's iterations at what the budget leaves at the measured time per
    iteration, so the QP ends at OSQP's limit long before that (about 140 iterations on
    the 2-core machine; a machine 30 times faster would still stop below 4389), and the
    step, whose first QP failed, falls back. No time is asserted: the iterations are."""
    params = load_params("thesis")
    cfg = replace(load_mpc_config("thesis"), osqp_eps=1e-6, osqp_max_iter=20000,
                  disturbance_time_s=0.0, max_iter=1)
    x0 = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    target = np.array([0.0, 0.0, 4.0, 3.0])
    free = NonlinearMPC(params, cfg)
    free.reset(x0)
    free.step(0.0, x0, target)
    uncapped = free.last_qp_iterations
    assert free.last_status == "maxiter" and uncapped > 4000
    capped = NonlinearMPC(params, replace(cfg, time_budget_ms=2.0))
    capped.reset(x0)
    capped.step(0.0, x0, target)
    assert capped.last_qp_iterations < uncapped
    assert capped.last_status == "fallback-hover"


def test_a_dead_thruster_known_at_rest_still_gives_a_plan():
    """With a thruster dead and another at half, the hover wrench is out of reach; the
    model linearised at rest has no drag slope, so the QP with the hard velocity bounds is
    infeasible. The step solves it without them once and brings the predicted velocities
    back inside: a plan (not the hover fallback), within the health bounds to OSQP's
    tolerance, that uses the weak thruster to its bound."""
    params = load_params("thesis")
    ctrl = NonlinearMPC(params, real_time=True)
    health = np.array([1.0, 0.5, 1.0, 0.0])
    _step_at_rest_towards_3m(ctrl, health)
    assert ctrl.last_status == "rt"
    t, tol = params.thrusters, ctrl.config.osqp_eps * (1.0 + params.thrusters.t_fwd_n)
    plan = ctrl.plan
    assert np.all(plan <= t.t_fwd_n * health + tol) and np.all(plan >= t.t_rev_n * health - tol)
    assert plan[:, 1].max() > t.t_fwd_n * 0.5 - 0.2
