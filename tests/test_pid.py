"""Tests for the PID element and the chapter IV cascades (``pid-thesis`` and ``pid``)."""

import dataclasses
import math
from functools import cache

import numpy as np
import pytest

from wievle_ocp.controllers import controller_names, make_controller
from wievle_ocp.controllers.cascade import (
    CascadeGains,
    CommandLimits,
    PIDCascade,
    ThesisCascade,
    eq43_yaw_command,
    first_crossing,
    load_pid_gains,
    load_thesis_gains,
)
from wievle_ocp.controllers.pid import PID, PIDGains
from wievle_ocp.metrics import compute_metrics
from wievle_ocp.models.params import load_params
from wievle_ocp.models.trim import trim
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate

DT = 0.01
VELOCITY_STEPS = [f"vel-{axis}-{sign}" for axis in ("surge", "sway", "heave", "yaw")
                  for sign in ("pos", "neg")]
POSE_TARGETS = ["pose-fig34", "pose-fig35", "pose-fig36"]
CONTROLLERS = ["pid", "pid-thesis"]


@cache
def run(scenario: str, controller: str) -> tuple[SimResult, dict]:
    """One closed-loop run per (scenario, controller), shared by the tests."""
    result = simulate(load_scenario(scenario), controller)
    return result, compute_metrics(result)


def unwrapped_yaw_deg(result: SimResult) -> np.ndarray:
    return np.degrees(np.unwrap(result.x[:, 5]))


# --------------------------------------------------------------------------- PID element

def test_pid_proportional_and_integral_follow_eq33():
    pid = PID(PIDGains(kp=2.0, ki=10.0), DT)
    outputs = [pid.step(0.5, 0.0) for _ in range(3)]
    # u_k = kp e + ki h sum_{j<k} e (forward-Euler integral of eq. 33).
    assert outputs == pytest.approx([1.0, 1.05, 1.10])
    assert pid.integral == pytest.approx(10.0 * DT * 0.5 * 3)


def test_pid_derivative_acts_on_the_measurement_through_the_filter():
    gains = PIDGains(kp=0.0, kd=3.0, tf=0.05)
    pid = PID(gains, DT)
    # A set-point step (error jumps, measurement constant) gives no derivative kick.
    assert pid.step(0.0, 1.0) == 0.0
    assert pid.step(5.0, 1.0) == 0.0
    # A measurement ramp of slope 2 /s: D -> -kd * 2 with the filter's time constant.
    ramp = [pid.step(0.0, 1.0 + 2.0 * DT * k) for k in range(1, 200)]
    assert ramp[-1] == pytest.approx(-6.0, rel=1e-6)
    a = gains.tf / (gains.tf + DT)
    assert ramp[0] == pytest.approx(-(1.0 - a) * 6.0)  # first-order filter, backward Euler


def test_pid_derivative_on_error_as_eq33_prints_it():
    pid = PID(PIDGains(kp=0.0, kd=1.0, derivative_on="error"), DT)
    pid.step(0.0, 0.0)
    assert pid.step(0.5, 0.0) == pytest.approx(0.5 / DT)  # kick: unfiltered de/dt


def test_pid_output_limits_clamp():
    pid = PID(PIDGains(kp=100.0, u_min=-1.0, u_max=2.0), DT)
    assert pid.step(1.0, 0.0) == 2.0
    assert pid.step(-1.0, 0.0) == -1.0


def test_back_calculation_bounds_the_integrator_under_saturation():
    """Constant error into a saturated output: I settles at u_max - kp e + ki tt e."""
    kp, ki, tt, u_max, e = 1.0, 20.0, 0.1, 1.0, 0.5
    with_aw = PID(PIDGains(kp=kp, ki=ki, u_max=u_max, tt=tt), DT)
    without = PID(PIDGains(kp=kp, ki=ki, u_max=u_max), DT)
    for _ in range(2000):
        with_aw.step(e, 0.0)
        without.step(e, 0.0)
    assert with_aw.integral == pytest.approx(u_max - kp * e + ki * tt * e, rel=1e-6)
    assert without.integral == pytest.approx(ki * DT * e * 2000)  # winds up without bound


def test_back_calculation_tracks_an_external_saturation():
    """update(applied) bleeds off what a saturation further down the chain removed."""
    pid = PID(PIDGains(kp=1.0, ki=10.0, tt=0.05), DT)
    for _ in range(1000):
        pid.output(1.0, 0.0)
        pid.update(0.3)  # the allocation only ever achieves 0.3
    assert pid.output(1.0, 0.0) - 0.3 == pytest.approx(10.0 * 0.05 * 1.0, rel=1e-6)


@pytest.mark.parametrize("bad", [{"kp": -1.0}, {"kp": 1.0, "tf": -0.1},
                                 {"kp": 1.0, "u_min": 1.0, "u_max": 0.0},
                                 {"kp": 1.0, "tt": 0.0},
                                 {"kp": 1.0, "derivative_on": "setpoint"}])
def test_pid_gains_reject_invalid_values(bad):
    with pytest.raises(ValueError):
        PIDGains(**bad)


def test_pid_gains_from_mapping_names_the_field():
    with pytest.raises(ValueError, match="here: unknown key"):
        PIDGains.from_mapping({"kp": 1.0, "kq": 2.0}, "here")
    with pytest.raises(ValueError, match=r"here\.kp: missing"):
        PIDGains.from_mapping({"ki": 1.0}, "here")


# --------------------------------------------------------------------------- gains, registry

@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_gains_ship_for_every_preset(preset):
    thesis = load_thesis_gains(preset)
    gains, limits = load_pid_gains(preset)
    assert isinstance(thesis, CascadeGains) and isinstance(gains, CascadeGains)
    assert isinstance(limits, CommandLimits)
    assert len(gains.velocity) == len(gains.pose) == 4
    assert all(g.tt is None for g in (*thesis.velocity, *thesis.pose))  # no anti-windup
    assert all(g.tt is not None for g in gains.velocity if g.ki > 0.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        limits.force_margin = 1.0


def test_missing_gains_file_is_reported():
    with pytest.raises(ValueError, match="no file for preset 'nope'"):
        load_pid_gains("nope")


def test_controllers_are_selectable_by_name():
    params = load_params("thesis")
    assert {"open-loop", "pid", "pid-thesis"} <= set(controller_names())
    assert make_controller("pid", params, "pose", DT).name == "pid"
    assert make_controller("pid-thesis", params, "velocity", DT).name == "pid-thesis"
    assert make_controller("open-loop", params, "thrust", DT).name == "open-loop"
    with pytest.raises(ValueError, match="follows"):
        make_controller("pid", params, "thrust", DT)


def test_scenarios_default_to_pid_and_accept_a_controller_name():
    assert load_scenario("pose-fig34").controller == "pid"
    result, _ = run("vel-yaw-pos", "pid-thesis")
    assert result.controller == "pid-thesis"


# --------------------------------------------------------------------------- helpers

def test_eq43_switch():
    assert math.degrees(eq43_yaw_command(math.radians(270.0))) == pytest.approx(-90.0)
    assert math.degrees(eq43_yaw_command(math.radians(-270.0))) == pytest.approx(90.0)
    assert eq43_yaw_command(math.radians(170.0)) == math.radians(170.0)
    assert eq43_yaw_command(math.radians(-170.0)) == math.radians(-170.0)


@pytest.mark.parametrize(("a", "b", "c"), [(2.0, 0.0, 0.5), (0.0, 3.0, 1.5), (1.0, 1.0, 0.5),
                                           (-1.0, -1.0, -0.5), (2.0, -1.0, 0.0),
                                           (-2.0, 1.0, 0.0), (3.0, -1.0, 0.5)])
def test_first_crossing_solves_the_load_equation(a, b, c):
    """The first s at which f(s) = a s^2 + b s passes c, against the roots of a s^2 + b s - c
    (numpy.roots) and a fine grid of f: f is on the allowed side of c before s, at c at s.
    c = 0 with f dipping to the allowed side first (a thruster trimmed at its limit whose
    load the command relieves) crosses at -b/a."""
    upper = a + b > c                                   # f(1) is past c upwards
    s = first_crossing(a, b, c, upper)
    assert 0.0 < s < 1.0
    roots = [r.real for r in np.roots([a, b, -c]) if abs(r.imag) < 1e-12 and r.real > 1e-12]
    assert s == pytest.approx(min(roots), rel=1e-12)
    before = np.linspace(0.0, s, 1001)[1:-1]
    f = a * before**2 + b * before
    assert np.all(f <= c) if upper else np.all(f >= c)


@pytest.mark.parametrize(("a", "b", "upper"), [(1.0, 0.5, True), (2.0, 0.0, True),
                                               (-1.0, -0.5, False), (-2.0, 0.0, False)])
def test_first_crossing_is_zero_for_a_load_that_starts_on_its_bound_and_leaves_at_once(
        a, b, upper):
    """c = 0 and the slope b (or the curvature, with b = 0) points past it: no command can
    be scaled in, s = 0 (it divided by zero here: wievle bench reliability, pid, a thruster
    at health 0.5 whose hover trim exceeds its range)."""
    assert first_crossing(a, b, 0.0, upper) == 0.0


def test_the_pid_commands_a_vehicle_with_a_thruster_trimmed_at_its_limit():
    """thesis, thruster 3 at health 0.5: its hover trim (41 N) is beyond its half range
    (26.6 N), so its margin is 0 and the command scale must still come out in [0, 1]."""
    params = load_params("thesis")
    cascade = PIDCascade(params, DT, "velocity")
    cascade.set_health(np.array([1.0, 1.0, 0.5, 1.0]))
    x = np.r_[0.0, 0.0, 5.0, np.zeros(9)]
    for ref in ([0.3, 0.0, 0.0, 0.0], [-0.3, 0.2, 0.1, 0.3], [0.0, 0.0, -0.2, -0.5]):
        t = cascade.step(0.0, x, np.array(ref))
        assert np.all(np.isfinite(t))
        scale = cascade.command_scale(tuple(ref), trim(params).thrust.tolist())
        assert 0.0 <= scale <= 1.0


def test_thesis_error_rotation_is_earth_to_body():
    """Eqs. 38-39 with R(psi)^T: at psi = 90 deg a northward error is to port (-y_B)."""
    params = load_params("thesis")
    cascade = ThesisCascade(params, DT, "pose")
    x_hat = np.zeros(12)
    x_hat[5] = math.pi / 2
    nu_c = cascade.velocity_command(x_hat, np.array([1.0, 0.0, 0.0, math.pi / 2]))
    kp = cascade.gains.pose[0].kp
    assert nu_c[0] == pytest.approx(0.0, abs=1e-12)
    assert nu_c[1] == pytest.approx(-kp)


def test_eq38_as_printed_diverges_and_the_transpose_converges():
    scenario = load_scenario("pose-fig34")
    params = scenario.vehicle_params()
    printed = compute_metrics(simulate(scenario, ThesisCascade(params, DT, "pose",
                                                               eq38="as_printed")))
    _, transpose = run("pose-fig34", "pid-thesis")
    assert printed["final_position_error_m"] > 10.0  # R(2 psi) feedback: runs away at 90 deg
    assert transpose["final_position_error_m"] < 0.05


# --------------------------------------------------------------------------- velocity steps

@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("scenario", VELOCITY_STEPS)
def test_velocity_steps_meet_the_thesis_goals(scenario, controller):
    """Thesis ch. IV B: rise time < 0.1 s and steady-state error < 10 %, every axis and sign."""
    _, m = run(scenario, controller)
    assert m["rise_time_s"] < 0.1
    assert m["steady_state_error_pct"] < 10.0


def test_pid_thesis_holds_the_buoyancy_on_its_heave_integrator():
    """No feedforward: the heave integrator ends at the net buoyancy, after a depth dip."""
    params = load_params("thesis")
    for name, cls, expected in (("pid-thesis", ThesisCascade, params.net_buoyancy_n),
                                ("pid", PIDCascade, 0.0)):
        controller = cls(params, DT, "velocity")
        result = simulate(load_scenario("vel-surge-pos"), controller)
        assert controller.inner[2].integral == pytest.approx(expected, abs=0.5)
        dip = compute_metrics(result)["max_depth_deviation_m"]
        assert (dip > 0.01) if name == "pid-thesis" else (dip < 1e-3)


def test_linear_drag_surge_step_is_infeasible_measured_cause():
    """Erratum 5: with eq. 15's linear drag the 0.5 m/s surge step needs 35 N, > 24 N left.

    pid-thesis saturates nearly all the time and loses depth; pid holds the largest speed
    the thrusters can keep and keeps its depth. Either way the SSE goal is missed.
    """
    scenario = load_scenario("vel-surge-pos")
    params = load_params("thesis", {"drag": {"law": "linear"}})
    thesis = compute_metrics(simulate(scenario, "pid-thesis", params=params))
    improved = compute_metrics(simulate(scenario, "pid", params=params))
    assert thesis["steady_state_error_pct"] > 10.0 and thesis["saturation_fraction"] > 0.9
    assert thesis["max_depth_deviation_m"] > 0.1
    assert improved["steady_state_error_pct"] > 10.0 and improved["saturation_fraction"] < 0.05
    assert improved["max_depth_deviation_m"] < 1e-3


def test_pid_limits_an_unholdable_velocity_command():
    """2 m/s surge asked; pid holds what the thrusters can (about 0.55 m/s) at depth."""
    scenario = scenario_from_dict({
        "name": "vel-surge-2", "preset": "thesis", "duration": 5.0,
        "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
        "reference": {"kind": "velocity", "value": [2.0, 0.0, 0.0, 0.0]}})
    result = simulate(scenario, "pid")
    m = compute_metrics(result)
    assert 0.4 < result.x[-1, 6] < 0.6
    assert m["saturation_fraction"] < 0.05 and m["max_depth_deviation_m"] < 1e-3


# --------------------------------------------------------------------------- pose targets

@pytest.mark.parametrize("scenario", POSE_TARGETS + [f"{s}-physical" for s in POSE_TARGETS])
def test_pid_reaches_the_pose_targets_within_60_s(scenario):
    result, m = run(scenario, "pid")
    assert result.t[-1] <= 60.0
    assert m["final_position_error_m"] < 0.05
    assert m["final_yaw_error_deg"] < 1.0
    assert m["crabbing_deg"] is not None


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_crabbing_is_measured(controller):
    """The turn to 90/120 deg is made while translating; no turn is asked in Fig. 35."""
    for scenario, commanded in (("pose-fig34", 90.0), ("pose-fig36", 120.0)):
        _, m = run(scenario, controller)
        assert m["crabbing_deg"] > 0.5 * commanded  # most of the turn before halfway
    _, fig35 = run("pose-fig35", "pid")
    assert fig35["crabbing_deg"] < 2.0


def test_pid_thesis_reaches_fig34_and_fig36_and_nears_fig35():
    """The thesis's own pose runs; Fig. 35 is still 0.3 m off at 60 s (saturated phase)."""
    for scenario in ("pose-fig34", "pose-fig36"):
        _, m = run(scenario, "pid-thesis")
        assert m["final_position_error_m"] < 0.05 and m["final_yaw_error_deg"] < 1.0
    _, fig35 = run("pose-fig35", "pid-thesis")
    assert fig35["final_position_error_m"] < 0.5
    assert fig35["saturation_fraction"] > 0.3  # the measured cause of its slow approach


# --------------------------------------------------------------------------- yaw

def test_yaw_step_across_180_turns_the_short_way_with_pid():
    result, m = run("yaw-wrap", "pid")
    yaw = unwrapped_yaw_deg(result)
    assert m["yaw_travel_deg"] == pytest.approx(20.0, abs=1.0)
    assert yaw[-1] - yaw[0] == pytest.approx(20.0, abs=1.0)  # 170 -> 190 = -170 deg
    assert np.abs(np.degrees(result.x[:, 5] % (2 * np.pi) - np.pi)).max() < 11.0  # near 180
    assert m["final_yaw_error_deg"] < 1.0


def test_yaw_step_across_180_turns_the_long_way_with_pid_thesis():
    """Eq. 43 leaves -170 deg alone and the error is raw: -340 deg, turned through 0."""
    result, m = run("yaw-wrap", "pid-thesis")
    yaw = unwrapped_yaw_deg(result)
    assert yaw[-1] - yaw[0] == pytest.approx(-340.0, abs=1.0)
    assert m["yaw_travel_deg"] >= 340.0  # plus the overshoot of its wound-up yaw integrator
    assert np.abs(yaw).min() < 1.0  # passes through 0 deg
    assert m["final_yaw_error_deg"] < 1.0


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_yaw_command_of_270_deg_turns_to_minus_90(controller):
    """Thesis eq. 43 example: 270 deg -> -90 deg; both controllers turn -90 deg."""
    result, m = run("yaw-270", controller)
    yaw = unwrapped_yaw_deg(result)
    assert yaw[-1] == pytest.approx(-90.0, abs=1.0)
    assert m["yaw_travel_deg"] < 120.0


# --------------------------------------------------------------------------- saturation

def test_thrust_commands_stay_within_the_limits_at_every_step():
    runs = [(s, c) for s in VELOCITY_STEPS + POSE_TARGETS + ["yaw-wrap", "yaw-270",
                                                             "translate-30m"]
            for c in CONTROLLERS] + [(f"{s}-physical", "pid") for s in POSE_TARGETS]
    for scenario, controller in runs:
        result, _ = run(scenario, controller)
        assert result.thrust_cmd.min() >= result.t_min - 1e-9, (scenario, controller)
        assert result.thrust_cmd.max() <= result.t_max + 1e-9, (scenario, controller)


def test_pid_30m_move_has_no_overshoot():
    _, m = run("translate-30m", "pid")
    assert m["overshoot_pct"] < 5.0
    assert m["final_position_error_m"] < 0.05
    assert m["max_depth_deviation_m"] < 0.01


class _NoCommandLimit(PIDCascade):
    """``pid`` with its velocity-command limit switched off: the thrusters saturate."""

    def command_scale(self, nu_c, thrust_ff):
        return 1.0


def test_back_calculation_prevents_windup_while_saturated():
    """Limit off: saturated for tens of seconds, still < 5 % overshoot; without it, not."""
    scenario = load_scenario("translate-30m")
    params = scenario.vehicle_params()
    gains, limits = load_pid_gains("thesis")
    wound = dataclasses.replace(gains, velocity=tuple(dataclasses.replace(g, tt=None)
                                                      for g in gains.velocity))
    with_aw = simulate(scenario, _NoCommandLimit(params, DT, "pose", gains, limits))
    m = compute_metrics(with_aw)
    assert m["saturation_fraction"] * scenario.duration > 10.0  # saturated > 10 s
    assert m["overshoot_pct"] < 5.0 and m["final_position_error_m"] < 0.05
    assert m["max_depth_deviation_m"] < 0.05  # heave priority of the allocation
    assert m["yaw_travel_deg"] < 1.0  # and yaw priority
    m_wound = compute_metrics(simulate(scenario, _NoCommandLimit(params, DT, "pose", wound,
                                                                 limits)))
    assert m_wound["overshoot_pct"] > 5.0


def test_pid_thesis_30m_move_saturates_and_loses_depth():
    """The thesis cascade: no command limit, no anti-windup, negatives dropped."""
    _, m = run("translate-30m", "pid-thesis")
    assert m["saturation_fraction"] > 0.3
    assert m["max_depth_deviation_m"] > 1.0
    assert m["overshoot_pct"] > 5.0


def test_pid_thesis_cannot_hold_depth_on_the_physical_preset():
    """Measured cause: 0.5 N net buoyancy leaves nothing to push up with once negative
    thrust is set to 0 (Figure 23), so every horizontal demand drives the vehicle down."""
    result, m = run("pose-fig35-physical", "pid-thesis")
    assert m["thrust_min_n"] == 0.0
    assert result.x[-1, 2] > 10.0  # target depth 8 m
    _, improved = run("pose-fig35-physical", "pid")
    assert improved["thrust_min_n"] < -10.0  # pid reverses thrusters instead
