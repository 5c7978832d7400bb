"""Vehicle failsafes: the navigation failsafe on sensor loss, the seabed guard and the
surface (wievle_ocp/failsafe.py, estimation/sensor_faults.py).

Every run is the `physical` vehicle holding its start pose [0, 0, 5 m, 0] on the DVL-aided
`mems` EKF with `pid` (the controller the README recommends after the 6-DOF MPC), so that
what changes is the fault alone. Oracles: the filter's own covariance before the fault, the
sensor rates (5 Hz) and the detection rules' arithmetic, the thruster geometry for the
horizontal wrench, the same run without the guard."""

import math

import numpy as np
import pytest

from wievle_ocp.estimation.sensor_faults import FROZEN_SAMPLES
from wievle_ocp.estimator import thrust_rate
from wievle_ocp.failsafe import SURFACE_SPEED_M_S
from wievle_ocp.models.params import load_params
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.scenario import scenario_from_dict
from wievle_ocp.simulate import simulate

FAULT_AT = 10.0
DEPTH_PERIOD = 0.2          # the depth, compass and DVL sample at 5 Hz
B4 = thruster_geometry(load_params("physical")).B4


def run(duration, faults=(), failsafe=None, controller="pid", z=5.0, **extra):
    raw = {"name": "fs", "preset": "physical", "duration": duration,
           "initial": {"pose": [0.0, 0.0, z, 0.0]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, z, 0.0]},
           "estimator": {"kind": "ekf", "seed": 3}, "sensor_fault": list(faults), **extra}
    if failsafe is not None:
        raw["failsafe"] = failsafe
    return simulate(scenario_from_dict(raw), controller)


def events(result, reason):
    return [e for e in result.failsafe_events if e["reason"] == reason]


@pytest.fixture(scope="module")
def dvl_dropout():
    return run(FAULT_AT + 32.0, [{"sensor": "dvl", "kind": "dropout", "at": FAULT_AT,
                                  "duration": 30.0}])


def test_a_nominal_dvl_aided_run_does_not_trip_the_failsafe():
    res = run(20.0)
    assert res.failsafe_events == () and res.sensor_events == ()
    assert res.failsafe == {"behaviour": "hold", "sigma_xy_m": 3.0, "sigma_z_m": 0.5,
                            "on_divergence": True, "sensors": ("depth",)}


def test_dvl_dropout_grows_the_covariance_and_trips_the_hold(dvl_dropout):
    res = dvl_dropout
    sigma = res.sigma[:, 0]
    t = res.t
    aided = sigma[np.searchsorted(t, FAULT_AT) - 1]
    out = (t >= FAULT_AT) & (t < FAULT_AT + 30.0)
    # honest growth: no information arrives about the horizontal position, so its sigma
    # never shrinks during the dropout (to rounding) and ends well above the aided value
    assert np.all(np.diff(sigma[out]) >= -1e-9 * aided)
    assert sigma[out][-1] > 2.0 * aided
    # the DVL is stale once a second has passed without a ping (last ping 0.2 s before)
    stale = [e for e in res.sensor_events if e["sensor"] == "dvl"]
    assert [e["kind"] for e in stale] == ["stale", "recovered"]
    assert FAULT_AT + 1.0 - DEPTH_PERIOD < stale[0]["t"] <= FAULT_AT + 1.0 + 0.011
    assert stale[1]["t"] == pytest.approx(FAULT_AT + 30.0)
    # the failsafe trips at the first control step whose sigma passes 3 m, holding
    (trip,) = events(res, "sigma_xy")
    k = np.searchsorted(t, trip["t"] - 1e-9)
    assert sigma[k] > 3.0 >= sigma[k - 1] and trip["action"] == "hold"
    assert FAULT_AT < trip["t"] < FAULT_AT + 30.0
    # hold: zero surge and sway demand from then on, depth kept
    after = res.t[:-1] >= trip["t"]
    wrench = res.thrust_cmd[:-1][after] @ B4.T
    assert np.abs(wrench[:, 0:2]).max() < 1e-6
    assert np.abs(res.x[:, 2] - 5.0).max() < 0.1


@pytest.mark.parametrize("kind", ["dropout", "nan"])
def test_a_lost_depth_sensor_trips_the_failsafe_and_depth_is_held(kind):
    res = run(FAULT_AT + 15.0, [{"sensor": "depth", "kind": kind, "at": FAULT_AT,
                                 "duration": 10.0}])
    (lost,) = events(res, "sensor_lost")
    assert lost["detail"] == "depth" and lost["action"] == "hold"
    assert FAULT_AT + 1.0 - DEPTH_PERIOD < lost["t"] <= FAULT_AT + 1.0 + 0.011
    # NaN readings: every one of the window's 50 rejected and counted, none absorbed
    assert res.non_finite["depth"] == (50 if kind == "nan" else 0)
    assert np.isfinite(res.x_hat).all()
    # the DVL-aided estimate carries the depth: the vehicle stays within 10 cm of it
    assert np.abs(res.x[:, 2] - 5.0).max() < 0.1
    assert res.sigma[-1, 1] < 0.5


def test_a_frozen_depth_sensor_is_detected():
    res = run(FAULT_AT + 8.0, [{"sensor": "depth", "kind": "frozen", "at": FAULT_AT}])
    (frozen,) = [e for e in res.sensor_events if e["sensor"] == "depth"]
    # at the latest the reading before the fault and FROZEN_SAMPLES - 1 repeats of it
    # (sooner when the last readings before it happened to be equal: 2 mm quanta)
    assert frozen["kind"] == "frozen"
    assert FAULT_AT < frozen["t"] <= FAULT_AT + (FROZEN_SAMPLES - 2) * DEPTH_PERIOD + 1e-6
    (lost,) = events(res, "sensor_lost")
    assert lost["t"] == pytest.approx(frozen["t"], abs=0.011)
    assert np.abs(res.x[:, 2] - 5.0).max() < 0.1


def test_a_30_deg_compass_step_is_a_divergence_that_trips_the_failsafe():
    res = run(FAULT_AT + 3.0, [{"sensor": "compass", "kind": "step", "at": FAULT_AT,
                                "value": 30.0}])
    (div,) = events(res, "divergence")
    # four rejections in a row (the filter's divergence_count) at 5 Hz: the 4th reading
    assert div["detail"] == "compass" and div["action"] == "hold"
    assert div["t"] == pytest.approx(FAULT_AT + 3 * DEPTH_PERIOD, abs=0.011)
    assert [d["sensor"] for d in res.divergence] == ["compass"]
    assert np.abs(res.x[:, 2] - 5.0).max() < 0.1


def test_off_logs_the_event_and_leaves_the_controller_flying(dvl_dropout):
    res = run(FAULT_AT + 3.0, [{"sensor": "depth", "kind": "dropout", "at": FAULT_AT}],
              failsafe={"behaviour": "off"})
    (lost,) = events(res, "sensor_lost")
    assert lost["action"] == "none"
    # pid keeps flying its position loop on the estimate: it asks for surge and sway
    after = res.t[:-1] >= lost["t"]
    assert np.abs(res.thrust_cmd[:-1][after] @ B4.T)[:, 0:2].max() > 1e-3


def test_surface_ascends_at_its_speed_to_neutral_thrust():
    res = run(20.0, [{"sensor": "depth", "kind": "dropout", "at": 1.0}],
              failsafe={"behaviour": "surface"}, z=3.0)
    (lost,) = events(res, "sensor_lost")
    assert lost["action"] == "surface"
    z = res.x[:, 2]
    rise = -np.diff(z) / np.diff(res.t)
    # 3 m at 0.25 m/s: 12 s (slower against the drag); never much faster than that
    assert rise.max() < 1.2 * SURFACE_SPEED_M_S
    assert z[-1] < 0.3
    at_surface = res.x_hat[:-1, 2] < load_params("physical").hull.radius_m
    assert at_surface.any() and not res.thrust_cmd[:-1][at_surface].any()


# --------------------------------------------------------------------------- seabed

def seabed_run(reference, controller=None, constraints=True, preset="thesis"):
    raw = {"name": "seabed", "preset": preset, "duration": 20.0,
           "initial": {"pose": [0.0, 0.0, 5.0, 0.0]}, "reference": reference}
    if constraints:
        raw["constraints"] = {"depth": [0.0, 8.0]}
    return simulate(scenario_from_dict(raw), controller)


def test_full_down_thrust_stops_above_the_seabed():
    full = {"kind": "thrust", "value": ["full"] * 4}
    assert seabed_run(full, constraints=False).x[:, 2].max() > 12.0   # it would sink
    res = seabed_run(full)
    assert 7.0 < res.x[:, 2].max() <= 8.0
    (event,) = res.failsafe_events
    assert event["reason"] == "seabed" and event["t"] == 0.0
    assert res.seabed_guard_steps > 0


@pytest.mark.parametrize("controller", ["pid-thesis", "lqr"])
def test_a_target_on_the_seabed_is_approached_without_touching_it(controller):
    """pid-thesis overshoots an 8 m target by 0.6 m and lqr by 7 mm without the guard."""
    pose = {"kind": "pose", "value": [3.0, 0.0, 8.0, 0.0]}
    res = seabed_run(pose, controller, preset="physical")
    assert res.x[:, 2].max() <= 8.0
    assert res.x[-1, 2] == pytest.approx(7.9, abs=0.02)


# --------------------------------------------------------------------------- surface

CHATTER_N_S = 1.0


@pytest.mark.parametrize("controller", ["pid", "lqr", "mpc-linear", "nmpc-rt"])
def test_no_chatter_at_a_surface_target(controller):
    """RMS thrust rate of the commands once settled (t >= 10 s) on a target at z = 0.

    1 N/s: holding still water at 5 m every controller's rate is below 0.01 N/s
    (measured), and a command swinging by 0.5 N at the MPCs' 10 Hz is 10 N/s.
    """
    raw = {"name": "surface", "preset": "physical", "duration": 20.0,
           "initial": {"pose": [0.0, 0.0, 1.0, 0.0]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, 0.0, 0.0]}}
    res = simulate(scenario_from_dict(raw), controller)
    settled = res.t[1:-1] >= 10.0
    assert res.x[res.t >= 10.0, 2].max() < 0.5          # near the surface
    rate = thrust_rate(res)[:-1][settled]
    assert math.sqrt(np.mean(rate**2)) < CHATTER_N_S
