"""The closed-loop harness (RK4 plant, logs, faults), its metrics and the output layer."""

import math
import tomllib

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.models.dynamics import dynamics
from wievle_ocp.models.output_layer import OutputLayer, ThrustCurve
from wievle_ocp.models.params import load_params
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict, thrust_level
from wievle_ocp.simulate import simulate

T_FWD = 53.2030  # thesis Table 1
T_REV = -17.8487


def surge_pulse_10s(**changes):
    """Built-in ol-surge-pos cut to its constant-thrust first 10 s."""
    raw = tomllib.loads((SCENARIO_DIR / "ol-surge-pos.toml").read_text())
    raw["duration"] = 10.0
    del raw["reference"]["step"]
    raw.update(changes)
    return scenario_from_dict(raw)


def cvodes_final_state(params, x0, thrust_target, t_end, lag_s=0.0):
    """Integrate dynamics(params, 6) with CVODES at reltol = abstol = 1e-10."""
    f = dynamics(params, 6)
    target = ca.SX.sym("T", 4)
    if lag_s > 0.0:
        z = ca.SX.sym("z", 16)
        ode = ca.vertcat(f(z[:12], z[12:]), (target - z[12:]) / lag_s)
        z0 = np.r_[x0, np.zeros(4)]  # the harness starts with the thrusters at rest
    else:
        z = ca.SX.sym("z", 12)
        ode = f(z, target)
        z0 = x0
    integrator = ca.integrator("ivp", "cvodes", {"x": z, "p": target, "ode": ode}, 0.0, t_end,
                               {"reltol": 1e-10, "abstol": 1e-10})
    return np.asarray(integrator(x0=z0, p=thrust_target)["xf"]).ravel()[:12]


def test_rk4_agrees_with_cvodes_thesis():
    scenario = surge_pulse_10s()
    params = scenario.vehicle_params()
    assert params.thrusters.lag_s == 0.0
    res = simulate(scenario)
    assert res.t[-1] == pytest.approx(10.0)
    thrust = res.thrust_cmd[0]
    assert np.all(res.thrust_cmd[:-1] == thrust)  # constant over the run
    ref = cvodes_final_state(params, scenario.initial_state, thrust, 10.0)
    # RK4 at h = 1 ms against time constants >= 30 ms: global error ~ (h / tau)^4 ~ 1e-6
    # relative on the velocity transient; measured 1e-10 m. 1e-6 m on the 5.4 m travelled.
    assert np.max(np.abs(res.x[-1, :3] - ref[:3])) < 1e-6
    assert np.max(np.abs(res.x[-1, 6:9] - ref[6:9])) < 1e-6
    assert ref[0] == pytest.approx(5.3, abs=0.2)  # ~0.545 m/s for 10 s, minus the start


def test_rk4_agrees_with_cvodes_physical_with_lag():
    scenario = surge_pulse_10s(preset="physical", params={})
    params = scenario.vehicle_params()
    assert params.thrusters.lag_s > 0.0
    res = simulate(scenario)
    target = OutputLayer(params).apply(res.thrust_cmd[0]).thrust_target_n
    ref = cvodes_final_state(params, scenario.initial_state, target, 10.0,
                             lag_s=params.thrusters.lag_s)
    # The lag (50 ms) and the 10x heavier vehicle are still well resolved by 1 ms RK4
    # steps; looser than the thesis check because the lag state's start is a kink.
    assert np.max(np.abs(res.x[-1, :3] - ref[:3])) < 1e-5
    assert np.linalg.norm(ref[:3] - scenario.initial_state[:3]) > 0.5  # it did move
    assert np.allclose(res.thrust_act[-1], target, rtol=1e-6)  # lag settled after 200 tau


@pytest.fixture(scope="module")
def surge_result():
    raw = tomllib.loads((SCENARIO_DIR / "ol-surge-pos.toml").read_text())
    return simulate(scenario_from_dict(raw))


def test_result_shapes_and_time(surge_result):
    res = surge_result
    n = 1501  # 15 s at 100 Hz, both ends included
    assert res.t.shape == (n,)
    assert res.x.shape == (n, 12)
    for arr in (res.reference, res.thrust_cmd, res.thrust_act, res.pwm):
        assert arr.shape == (n, 4)
    assert res.controller_time_s.shape == (n - 1,)
    assert res.t[0] == 0.0 and res.t[-1] == pytest.approx(15.0)
    assert np.allclose(np.diff(res.t), 0.01)
    assert np.all(np.isfinite(res.x))


def test_pwm_within_esc_range(surge_result):
    assert np.all((surge_result.pwm >= 1100.0) & (surge_result.pwm <= 1900.0))
    # Linear thesis ESC: full thrust is 1900 us, off is 1500 us.
    assert np.allclose(surge_result.pwm[0, :2], 1900.0)
    assert np.allclose(surge_result.pwm[-1], 1500.0)


def test_thrust_act_follows_command_without_lag(surge_result):
    res = surge_result
    # Thesis: linear ESC and no lag, so the thrusters give exactly what was commanded.
    # Compared where the command is the same on both sides of the sample, which holds
    # whichever instant (before / after the zero-order-hold switch) is logged.
    steady = np.r_[False, np.all(res.thrust_cmd[1:] == res.thrust_cmd[:-1], axis=1)]
    assert steady.sum() > 1400
    assert np.allclose(res.thrust_act[steady], res.thrust_cmd[steady], rtol=0, atol=1e-9)


def test_thrust_act_equals_command_at_every_sample(surge_result):
    # Regression: with lag_s = 0 thrust_act used to be logged one control step late
    # (thrust_act[0] = 0 while thrust_cmd[0] = [53.2, 53.2, 31.66, 31.66]).
    res = surge_result
    assert np.allclose(res.thrust_act, res.thrust_cmd, rtol=0, atol=1e-9)


def test_thruster_fault_zeroes_thrust_after_2s():
    raw = tomllib.loads((SCENARIO_DIR / "ol-surge-pos.toml").read_text())
    raw["duration"] = 5.0
    del raw["reference"]["step"]
    raw["fault"] = [{"thruster": 3, "at": 2.0, "health": 0.0}]
    res = simulate(scenario_from_dict(raw))
    after = res.t > 2.0
    assert np.all(res.thrust_act[after, 2] == 0.0)
    assert np.all(res.thrust_act[(res.t > 0.0) & (res.t < 2.0), 2] > 30.0)
    assert np.all(res.thrust_cmd[:, 2] > 30.0)  # the controller still commands it
    assert np.all(res.thrust_act[after][:, [0, 1, 3]] > 30.0)  # the others are healthy


# --------------------------------------------------------------------------- output layer

@pytest.fixture(scope="module")
def t200():
    return ThrustCurve.t200("16v")


def test_t200_limits_match_table(t200):
    # data/t200_16v.csv ends at 5.25 kgf (1900 us) and -4.07 kgf (1100 us).
    assert t200.t_max == pytest.approx(5.25 * 9.80665, abs=1e-9)
    assert t200.t_min == pytest.approx(-4.07 * 9.80665, abs=1e-9)


@settings(deadline=None, max_examples=100)
@given(fraction=st.floats(-1.0, 1.0, allow_nan=False))
def test_t200_pwm_thrust_roundtrip(fraction):
    curve = ThrustCurve.t200("16v")
    thrust = fraction * (curve.t_max if fraction >= 0 else -curve.t_min)
    pwm = curve.pwm(np.array([thrust]))
    assert 1100.0 <= pwm[0] <= 1900.0
    assert curve.thrust(pwm)[0] == pytest.approx(thrust, abs=1e-9)


def test_t200_zero_thrust_and_deadband(t200):
    assert t200.pwm(np.array([0.0]))[0] == 1500.0
    assert t200.thrust(np.array([1500.0]))[0] == 0.0
    # The deadband is the flat zero piece around neutral.
    assert np.all(t200.thrust(np.array([1475.0, 1490.0, 1510.0, 1525.0])) == 0.0)
    # Any non-zero thrust maps outside it, on the correct side.
    pwm = t200.pwm(np.array([1e-6, -1e-6]))
    assert pwm[0] > 1520.0 and pwm[1] < 1480.0


def test_t200_monotone(t200):
    pwm = np.linspace(1000.0, 2000.0, 4001)
    assert np.all(np.diff(t200.thrust(pwm)) >= 0.0)
    thrust = np.linspace(t200.t_min, t200.t_max, 4001)
    assert np.all(np.diff(t200.pwm(thrust)) > 0.0)


def test_linear_thesis_map():
    curve = ThrustCurve.linear(T_FWD, T_REV)
    pwm = curve.pwm(np.array([T_FWD, T_REV, T_FWD / 2.0, 0.0, T_REV / 2.0]))
    assert np.allclose(pwm, [1900.0, 1100.0, 1700.0, 1500.0, 1300.0], rtol=0, atol=1e-9)
    t = np.linspace(T_REV, T_FWD, 101)
    assert np.allclose(curve.thrust(curve.pwm(t)), t, atol=1e-9)


@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_output_layer_clips_commands(preset):
    params = load_params(preset)
    layer = OutputLayer(params)
    t_fwd, t_rev = params.thrusters.t_fwd_n, params.thrusters.t_rev_n
    sample = layer.apply(np.array([1000.0, -1000.0, 0.0, t_fwd / 3.0]))
    assert np.allclose(sample.thrust_cmd_n, [t_fwd, t_rev, 0.0, t_fwd / 3.0])
    assert sample.pwm_us[0] == pytest.approx(1900.0, abs=0.01)
    assert sample.pwm_us[1] == pytest.approx(1100.0, abs=0.01)
    assert sample.pwm_us[2] == 1500.0
    assert np.allclose(sample.thrust_target_n, sample.thrust_cmd_n, atol=1e-9)
    if preset == "thesis":
        assert math.isclose(sample.pwm_us[0], 1900.0) and math.isclose(sample.pwm_us[1], 1100.0)


class _FlakyHover:
    """A controller that reports a status, failing every third call (harness logging test)."""

    name = "flaky"
    dt = 0.01

    def __init__(self, thrust):
        self.thrust = np.asarray(thrust)
        self.calls = 0
        self.last_status = "ok"

    def reset(self, x0):
        self.calls = 0

    def step(self, t, x_hat, reference):
        self.last_status = "fallback-hover" if self.calls % 3 == 2 else "ok"
        self.calls += 1
        return self.thrust


def test_controller_status_and_wall_clearance_are_logged_and_counted():
    raw = {
        "name": "walls", "preset": "thesis", "duration": 3.0,
        "initial": {"pose": [0.0, 0.5, 5.0, 0.0]},
        "reference": {"kind": "pose", "value": [0.0, 0.5, 5.0, 0.0]},
        "constraints": {"wall": [{"point": [0.0, 0.0], "normal": [0.0, 1.0]}],
                        "box": [{"x": [1.0, 2.0], "y": [-1.0, 0.3]}]},
    }
    scenario = scenario_from_dict(raw)
    params = scenario.vehicle_params()
    hover = thrust_level("hover", params)
    result = simulate(scenario, _FlakyHover([hover] * 4))
    n = len(result.t) - 1
    assert result.controller_status.shape == (n,)
    metrics = compute_metrics(result)
    expected_fails = n // 3
    assert metrics["controller_status_counts"] == {"fallback-hover": expected_fails,
                                                   "ok": n - expected_fails}
    assert metrics["solver_fallbacks"] == expected_fails
    # Hovering at y = 0.5 m: 0.5 m from the wall y = 0, and sqrt(1^2 + 0.2^2) from the box
    # corner (1, 0.3); minus the 0.15 m hull radius.
    assert metrics["min_wall_clearance_m"] == pytest.approx(0.5 - 0.15, abs=1e-6)
    assert metrics["max_wall_violation_m"] == 0.0
    assert metrics["time_in_wall_s"] == 0.0
    assert np.isinf(simulate(load_scenario("hover")).wall_clearance_m).all()


# --------------------------------------------------------------------------- metrics
# On synthetic responses whose figures are known in closed form: a first-order step
# y = 1 - exp(-t / tau) rises 10 -> 90 % in tau ln 9 and settles within 2 % at tau ln 50;
# a second-order one with damping zeta overshoots by exp(-zeta pi / sqrt(1 - zeta^2)).

DT_METRICS = 1e-3
TAU = 0.8


def _synthetic(kind, states, reference):
    n = len(states)
    t = np.arange(n) * DT_METRICS
    return SimResult(
        scenario="synthetic", controller="none", preset="thesis", reference_kind=kind, t=t,
        x=states, reference=reference, thrust_cmd=np.zeros((n, 4)),
        thrust_act=np.zeros((n, 4)), pwm=np.full((n, 4), 1500.0),
        controller_time_s=np.full(n - 1, 1e-4), t_min=T_REV, t_max=T_FWD, rho_kg_m3=1000.0,
        controller_status=np.array([], dtype=str), wall_clearance_m=np.full(n, np.inf))


def _first_order(n=8000):
    return 1.0 - np.exp(-np.arange(n) * DT_METRICS / TAU)


def test_metrics_of_a_first_order_velocity_step():
    y = _first_order()
    x = np.zeros((len(y), 12))
    x[:, 6] = 0.4 * y                                   # surge to 0.4 m/s
    ref = np.tile([0.4, 0.0, 0.0, 0.0], (len(y), 1))
    m = compute_metrics(_synthetic("velocity", x, ref))
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=2 * DT_METRICS)
    assert m["settling_time_s"] == pytest.approx(TAU * math.log(50.0), abs=2 * DT_METRICS)
    assert m["overshoot_pct"] == 0.0
    tail = y[int(0.9 * len(y)):]                        # the last 10 % of the run
    assert m["steady_state_error_pct"] == pytest.approx(np.mean(1.0 - tail) * 100, rel=1e-3)


def test_metrics_of_a_first_order_pose_step():
    y = _first_order()
    x = np.zeros((len(y), 12))
    x[:, 0], x[:, 1], x[:, 2] = 3.0 * y, 4.0 * y, 5.0  # 5 m away in the horizontal plane
    ref = np.tile([3.0, 4.0, 5.0, 0.0], (len(y), 1))
    m = compute_metrics(_synthetic("pose", x, ref))
    assert m["rise_time_s"] == pytest.approx(TAU * math.log(9.0), abs=2 * DT_METRICS)
    assert m["settling_time_s"] == pytest.approx(TAU * math.log(50.0), abs=2 * DT_METRICS)
    assert m["overshoot_pct"] == pytest.approx(0.0, abs=1e-9)
    assert m["final_position_error_m"] == pytest.approx(5.0 * (1.0 - y[-1]), rel=1e-9)
    assert m["iae"] == pytest.approx(5.0 * TAU * y[-1], rel=1e-4)   # int_0^T 5 e^{-t/tau} dt


def test_overshoot_of_a_second_order_step():
    zeta, wn = 0.3, 4.0
    wd = wn * math.sqrt(1 - zeta**2)
    t = np.arange(8000) * DT_METRICS
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2)
                                      * np.sin(wd * t))
    x = np.zeros((len(t), 12))
    x[:, 11] = 0.5 * y                                  # yaw rate to 0.5 rad/s
    ref = np.tile([0.0, 0.0, 0.0, 0.5], (len(t), 1))
    m = compute_metrics(_synthetic("velocity", x, ref))
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2))
    assert m["overshoot_pct"] == pytest.approx(expected, abs=0.01)


def test_a_velocity_step_that_starts_at_its_command_has_settled_at_once():
    """Already at the command (settling within 2 % of the commanded value): settled at 0 s,
    no rise to time and no overshoot of a step of size zero. Dividing by (command - start)
    reported no settling time at all."""
    n = 2000
    x = np.zeros((n, 12))
    x[:, 6] = 0.3 * (1.0 + 0.01 * np.sin(np.arange(n) * DT_METRICS))   # within 1 %
    ref = np.tile([0.3, 0.0, 0.0, 0.0], (n, 1))
    m = compute_metrics(_synthetic("velocity", x, ref))
    assert m["settling_time_s"] == 0.0
    assert m["axes"]["u"]["rise_time_s"] is None and m["axes"]["u"]["overshoot_pct"] is None
    assert m["steady_state_error_pct"] < 1.0


def test_angular_rates_are_degrees_per_second_at_the_scenario_edge():
    """One rule at the edge (docs/design.md, Units): angles in degrees, angular rates in
    deg/s; the state and the reference are SI inside."""
    sc = scenario_from_dict({
        "name": "rates", "preset": "thesis", "duration": 1.0,
        "initial": {"pose": [0.0, 0.0, 5.0, 90.0], "velocity": [0.1, 0.0, 0.0, 0.0, 0.0, 45.0]},
        "reference": {"kind": "velocity", "value": [0.2, 0.0, 0.0, 30.0]}})
    assert sc.initial_state[5] == pytest.approx(math.pi / 2)
    assert sc.initial_state[6] == pytest.approx(0.1)                 # m/s stay m/s
    assert sc.initial_state[11] == pytest.approx(math.pi / 4)
    _, values = sc.reference_table(sc.vehicle_params())
    np.testing.assert_allclose(values[0], [0.2, 0.0, 0.0, math.pi / 6])
