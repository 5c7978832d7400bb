"""Off-nominal conditions in the harness: controller model mismatch, computation delay and
overruns, known and unknown thruster failures, and the estimator's own clock."""

import time

import numpy as np
import pytest

from wievle_ocp.compute import ComputeError, compute_model
from wievle_ocp.models.output_layer import OutputLayer
from wievle_ocp.models.params import load_params
from wievle_ocp.models.trim import trim
from wievle_ocp.scenario import ScenarioError, scenario_from_dict
from wievle_ocp.simulate import simulate


def scenario(**changes):
    """Station keeping of the thesis vehicle at 5 m (pose reference), 2 s."""
    raw = {"name": "t", "preset": "thesis", "duration": 2.0,
           "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, 5.0, 0.0]}}
    raw.update(changes)
    return scenario_from_dict(raw)


def open_loop_step(at: float, controller_hz: float = 100.0, **changes):
    """All thrusters off, then full at ``at``: a step whose arrival time is visible."""
    raw = {"name": "step", "preset": "thesis", "duration": 1.0,
           "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
           "rates": {"controller_hz": controller_hz},
           "reference": {"kind": "thrust", "value": ["off"] * 4,
                         "step": [{"at": at, "value": ["full", "full", "off", "off"]}]}}
    raw.update(changes)
    return scenario_from_dict(raw)


class SlowStep:
    """Open-loop thrust that takes ``sleep_s`` of wall time per call (a slow solver)."""

    name = "slow-open-loop"

    def __init__(self, dt: float, sleep_s: float) -> None:
        self.dt, self.sleep_s = dt, sleep_s

    def reset(self, x0):
        pass

    def step(self, t, x_hat, reference):
        end = time.perf_counter() + self.sleep_s
        while time.perf_counter() < end:
            pass
        return np.array(reference, dtype=float)


class SlowStepWithFallback(SlowStep):
    """SlowStep that declares its own overrun fallback (OverrunAware)."""

    FALLBACK = np.array([1.0, 2.0, 3.0, 4.0])

    def overrun(self):
        return self.FALLBACK.copy()


# --------------------------------------------------------------------------- model mismatch

def test_controller_designs_with_its_own_model_while_the_plant_is_the_scenarios():
    """PID hover feedforward and MPC trim come from [controller] model; the plant from preset.

    At zero pose error the PID's first command is its feedforward, the hover trim of the
    model it designs with, and the MPC's first command at rest is that trim too. The
    `physical` vehicle's trim (0.5 N net buoyancy) is ~0.2 N per thruster, the thesis
    vehicle's (116 N) ~41 N, so the two cannot be confused; the thesis plant, given only
    ~0.2 N, rises at once.
    """
    physical, thesis = load_params("physical"), load_params("thesis")
    trim_physical = trim(physical, 5.0).require().thrust
    trim_thesis = trim(thesis, 5.0).require().thrust
    assert np.min(np.abs(trim_thesis - trim_physical)) > 10.0
    sc = scenario(controller={"name": "pid", "model": "physical"})
    assert sc.vehicle_params().name == "thesis" and sc.controller_params().name == "physical"
    res = simulate(sc)
    np.testing.assert_allclose(res.thrust_cmd[0], trim_physical, atol=1e-6)
    assert res.preset == "thesis" and res.controller_preset == "physical"
    assert res.x[50, 2] < 5.0 - 0.1   # the buoyant thesis plant rises within 0.5 s
    same = simulate(scenario(controller="pid"))
    np.testing.assert_allclose(same.thrust_cmd[0], trim_thesis, atol=1e-6)
    assert same.controller_preset == ""

    mpc = simulate(scenario(duration=0.3, controller={"name": "mpc-linear", "model": "physical"}))
    np.testing.assert_allclose(mpc.thrust_cmd[0], trim_physical, atol=0.05)


def test_controller_params_overrides_apply_on_top_of_its_model():
    sc = scenario(controller={"model": "physical",
                              "params": {"drag": {"force_coefficient": 0.3}}},
                  params={"drag": {"force_coefficient": 0.9}})
    assert sc.controller_params().drag.force_coefficient == 0.3
    assert sc.vehicle_params().drag.force_coefficient == 0.9
    # without a model the controller starts from the plant's preset and [params]
    sc = scenario(params={"hydrostatics": {"rho_kg_m3": 1026.0}},
                  controller={"params": {"drag": {"force_coefficient": 0.3}}})
    cp = sc.controller_params()
    assert cp.hydrostatics.rho_kg_m3 == 1026.0 and cp.drag.force_coefficient == 0.3


def test_bad_controller_model_names_the_field():
    with pytest.raises(ScenarioError, match="controller.model"):
        scenario(controller={"model": "no-such-preset"})
    with pytest.raises(ScenarioError, match="controller.colour: unknown key"):
        scenario(controller={"colour": "red"})


# --------------------------------------------------------------------------- computation

def test_fixed_delay_equals_the_same_step_arriving_later():
    """A 7 ms delay at 100 Hz: the run is the undelayed run (at 1 kHz, so that the switch
    can fall between 10 ms samples) whose step comes 7 ms later."""
    delayed = simulate(open_loop_step(0.5, compute={"delay": 7.0}))
    shifted = simulate(open_loop_step(0.507, controller_hz=1000.0))
    np.testing.assert_allclose(delayed.x, shifted.x[::10], rtol=0, atol=1e-9)
    assert np.all(delayed.compute_delay_s == pytest.approx(0.007))
    assert not delayed.overrun.any()


def test_measured_delay_reaches_the_plant_one_scaled_solve_time_later():
    """delay = "measured": the log's delay is the wall time of the call x slowdown, rounded
    up to the 1 ms plant step (cut to the 10 ms budget on an overrun, when a loaded machine
    makes the call slow), and the plant moves exactly as if the step had come then (a
    1 kHz undelayed controller switching at that instant is the oracle)."""
    at, slowdown = 0.5, 1.5
    sc = open_loop_step(at, compute={"delay": "measured", "slowdown": slowdown})
    res = simulate(sc, SlowStep(0.01, 0.002))
    expected = np.ceil(res.controller_time_s * slowdown / 1e-3 - 1e-9) * 1e-3
    ok = ~res.overrun
    np.testing.assert_allclose(res.compute_delay_s[ok], expected[ok], atol=1e-12)
    np.testing.assert_allclose(res.compute_delay_s[~ok], 0.01)
    assert np.all(res.compute_delay_s >= 0.003 - 1e-12)   # 2 ms x 1.5 at the least
    k = int(np.flatnonzero(res.thrust_cmd[:, 0] > 0.0)[0])  # the step's first command
    assert k >= int(round(at / 0.01))
    arrival = res.t[k] + res.compute_delay_s[k]
    oracle = simulate(open_loop_step(round(arrival, 3), controller_hz=1000.0))
    np.testing.assert_allclose(res.x, oracle.x[::10], rtol=0, atol=1e-9)
    # until the delay has passed the previous command holds: at t_k the step is not there
    out = OutputLayer(sc.vehicle_params())
    np.testing.assert_allclose(res.thrust_act[k], out.apply(np.zeros(4)).thrust_target_n)


def test_overrun_counts_and_the_fallback_acts_at_the_budget():
    """4 ms x 2 = 8 ms > the 5 ms budget: every call overruns. A controller without a
    fallback keeps the command in effect (zero: the step never arrives); one with
    ``overrun()`` has its fallback applied 5 ms after each measurement."""
    compute = {"delay": "measured", "slowdown": 2.0, "budget_ms": 5.0}
    held = simulate(open_loop_step(0.2, duration=0.4, compute=compute), SlowStep(0.01, 0.004))
    assert held.overrun.all() and held.overrun.size == 40
    assert np.all(held.thrust_cmd == 0.0) and np.all(held.compute_delay_s == pytest.approx(5e-3))
    from wievle_ocp.metrics import compute_metrics

    assert compute_metrics(held)["compute_overruns"] == 40
    fb = simulate(open_loop_step(0.2, duration=0.4, compute=compute),
                  SlowStepWithFallback(0.01, 0.004))
    np.testing.assert_allclose(fb.thrust_cmd[:-1], np.tile(SlowStepWithFallback.FALLBACK,
                                                           (40, 1)))
    out = OutputLayer(load_params("thesis"))
    # at t_1 the fallback of t_0 (applied at 5 ms) is in effect
    np.testing.assert_allclose(fb.thrust_act[1],
                               out.apply(SlowStepWithFallback.FALLBACK).thrust_target_n)


def test_budget_longer_than_the_period_and_bad_compute_tables_are_rejected():
    with pytest.raises(ScenarioError, match="exceeds the control period"):
        simulate(open_loop_step(0.5, compute={"delay": "measured", "budget_ms": 20.0}))
    with pytest.raises(ComputeError, match="compute.slowdown"):
        compute_model({"delay": "measured", "slowdown": -1.0})
    with pytest.raises(ComputeError, match="compute.delay"):
        compute_model({"delay": "fast"})
    with pytest.raises(ScenarioError, match="compute.budget: unknown key"):
        open_loop_step(0.5, compute={"budget": 3.0})


def test_profile_delays_are_seeded_lognormal_draws():
    """delay = {median_ms, p95_ms}: same seed, same delays; another seed, other delays.
    Rounded up to the 1 ms plant step, half the 2000 delays are within median x slowdown
    = 4 ms and 95 % within p95 x slowdown = 8 ms (both on the step grid, so the rounding
    does not move them); binomial 3-sigma bands 0.034 and 0.015."""
    compute = {"delay": {"median_ms": 2.0, "p95_ms": 4.0}, "slowdown": 2.0, "seed": 3}
    sc = open_loop_step(0.5, duration=20.0, compute=compute)
    a, b = simulate(sc), simulate(sc)
    np.testing.assert_array_equal(a.compute_delay_s, b.compute_delay_s)
    other = simulate(open_loop_step(0.5, duration=20.0, compute={**compute, "seed": 4}))
    assert not np.array_equal(a.compute_delay_s, other.compute_delay_s)
    d = a.compute_delay_s
    assert np.mean(d <= 4e-3 + 1e-12) == pytest.approx(0.5, abs=0.034)
    assert np.mean(d <= 8e-3 + 1e-12) == pytest.approx(0.95, abs=0.015)
    # a draw above the 10 ms period is an overrun, its delay cut to the budget
    assert np.all(d <= 0.01 + 1e-12)
    np.testing.assert_allclose(d[a.overrun], 0.01)
    assert 0 < a.overrun.sum() < 0.05 * d.size


# --------------------------------------------------------------------------- failures

@pytest.mark.parametrize("known", [True, False])
def test_known_failure_changes_the_controllers_bounds_unknown_does_not(known):
    """Thruster 3 dies at 0.5 s. Known: the MPC's bounds for it shrink to [0, 0] from the
    fault on, so its commands are exactly 0; unknown: the MPC still commands it."""
    sc = scenario(duration=1.5, controller="mpc-linear",
                  reference={"kind": "pose", "value": [1.0, 0.5, 5.5, 20.0]},
                  fault=[{"thruster": 3, "at": 0.5, "health": 0.0, "known": known}])
    res = simulate(sc)
    before, after = res.t[:-1] < 0.5, res.t[:-1] >= 0.5
    assert np.abs(res.thrust_cmd[:-1][before, 2]).max() > 1.0
    if known:
        assert np.all(res.thrust_cmd[:-1][after, 2] == 0.0)
    else:
        assert np.abs(res.thrust_cmd[:-1][after, 2]).max() > 1.0
    assert np.all(res.thrust_act[res.t >= 0.5, 2] == 0.0)  # the plant's thruster is dead


def test_fault_known_must_be_a_boolean():
    with pytest.raises(ScenarioError, match=r"fault\[0\].known"):
        scenario(fault=[{"thruster": 1, "at": 0.5, "health": 0.0, "known": "yes"}])


# --------------------------------------------------------------------------- schedule

def test_estimator_instants_are_set_by_the_sensor_rates_alone():
    """The same scenario under a 10 Hz and a 100 Hz controller: the IMU and every aiding
    sensor are sampled at the same instants (IMU at imu_hz = 100 Hz, aiding at 5 Hz)."""
    est = {"kind": "ekf", "suite": "imu+depth+compass+dvl", "seed": 1}
    runs = [simulate(scenario(duration=3.0, rates={"controller_hz": hz}, estimator=est,
                              reference={"kind": "pose", "value": [0.5, 0.0, 5.0, 0.0]}))
            for hz in (10.0, 100.0)]
    slow, fast = runs
    assert len(slow.t) == 31 and len(fast.t) == 301
    np.testing.assert_array_equal(slow.imu_t, fast.imu_t)
    np.testing.assert_allclose(np.diff(slow.imu_t), 0.01, atol=1e-12)
    assert slow.imu_t[-1] == pytest.approx(3.0)
    assert set(slow.aiding_t) == {"depth", "compass", "dvl", "gps"}
    for name in ("depth", "compass", "dvl"):
        np.testing.assert_array_equal(slow.aiding_t[name], fast.aiding_t[name])
        gaps = np.diff(slow.aiding_t[name]) / 0.2   # whole 5 Hz periods (DVL drop-outs)
        np.testing.assert_allclose(gaps, np.round(gaps), atol=1e-9)
        assert np.all(gaps >= 1 - 1e-9) and len(gaps) >= 10
    assert not np.array_equal(slow.x, fast.x[::10])  # the flights themselves differ


def test_rates_that_do_not_divide_into_plant_steps_are_rejected():
    with pytest.raises(ScenarioError, match="not a whole number of plant steps"):
        simulate(scenario(rates={"controller_hz": 300.0}))
    with pytest.raises(ScenarioError, match=r"estimator\.imu_hz: 330 Hz is not a whole"):
        simulate(scenario(estimator={"kind": "ekf", "imu_hz": 330.0}))


def test_named_thrust_levels_come_from_the_controller_model():
    """Open loop at "hover": the operator's trim is the controller model's (eq. 29-31 levels
    and the exact trim are resolved with the model the controller believes)."""
    from wievle_ocp.scenario import thrust_level

    sc = scenario_from_dict({"name": "h", "preset": "thesis", "duration": 0.2,
                             "controller": {"model": "physical"},
                             "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
                             "reference": {"kind": "thrust", "value": ["hover"] * 4}})
    res = simulate(sc)
    np.testing.assert_allclose(res.thrust_cmd[0], thrust_level("hover", load_params("physical")))
    assert abs(thrust_level("hover", load_params("thesis"))
               - thrust_level("hover", load_params("physical"))) > 10.0


def test_mpc_overrun_applies_its_shifted_plan_and_a_known_pid_failure_shrinks_its_box():
    """mpc-linear with solve times drawn around its 100 ms budget: every overrun step
    reports an "overrun-*" status and the count matches; with every solve late the vehicle
    only ever gets the hover fallback. The pid told of a dead thruster never commands it."""
    compute = {"delay": {"median_ms": 60.0, "p95_ms": 150.0}, "seed": 2}
    sc = scenario(duration=4.0, controller="mpc-linear", compute=compute,
                  reference={"kind": "pose", "value": [1.0, 0.5, 5.5, 20.0]})
    res = simulate(sc)
    late = res.overrun
    assert 0 < late.sum() < late.size
    assert all(s.startswith("overrun") for s in res.controller_status[late])
    assert not any(s.startswith("overrun") for s in res.controller_status[~late])
    assert "overrun-shifted" in set(res.controller_status[late])
    all_late = simulate(scenario(duration=1.0, controller="mpc-linear",
                                 compute={"delay": 80.0, "budget_ms": 50.0},
                                 reference={"kind": "pose", "value": [1.0, 0.5, 5.5, 20.0]}))
    assert all_late.overrun.all()
    hover = trim(load_params("thesis"), 5.0).require().thrust
    np.testing.assert_allclose(all_late.thrust_cmd[:-1], np.tile(hover, (10, 1)), atol=1e-9)

    for known in (True, False):
        pid = simulate(scenario(duration=1.5, controller="pid",
                                reference={"kind": "pose", "value": [1.0, 0.5, 5.5, 20.0]},
                                fault=[{"thruster": 2, "at": 0.5, "health": 0.0,
                                        "known": known}]))
        after = pid.thrust_cmd[:-1][pid.t[:-1] >= 0.5, 1]
        assert np.all(after == 0.0) if known else np.abs(after).max() > 1.0


def test_a_controller_believing_higher_limits_is_clipped_by_the_plant_not_replaced():
    """Battery sag: the plant's T200 at 12 V gives less than the controller's model believes.
    A command within the model's limits but beyond the plant's is a valid command: the
    output layer clips it to the plant's curve; the harness must not swap it for the safe
    command (that box is the controller's model's)."""
    from wievle_ocp.models.output_layer import ThrustCurve

    curve = ThrustCurve.t200("12v", 1500.0)
    sc = scenario_from_dict({
        "name": "sag", "preset": "physical", "duration": 0.5,
        "params": {"thrusters": {"esc": "t200_12v", "t_fwd_n": float(curve.t_max),
                                 "t_rev_n": float(curve.t_min)}},
        "controller": {"model": "physical"},
        "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
        "reference": {"kind": "thrust", "value": ["full"] * 4}})
    res = simulate(sc)
    model_full = load_params("physical").thrusters.t_fwd_n
    assert model_full > curve.t_max + 5.0
    np.testing.assert_allclose(res.thrust_cmd[:-1], model_full)   # the model's "full"
    assert res.invalid_commands == 0
    assert np.all(res.thrust_act[1:] <= curve.t_max + 1e-9)       # the plant gives its own
