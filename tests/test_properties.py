"""Property tests (hypothesis) across the toolkit: random valid scenarios for every
controller, yaw the short way, allocation, model energy and restoring moments, and the EKF's
covariance and consistency under dropouts, NaN samples and outliers.

The default profile keeps a handful of examples per property (derandomised, so CI is
reproducible); ``pytest -m campaign`` runs the larger versions (``wievle bench
reliability`` runs the same generators at scale)."""

import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import chi2

from wievle_ocp.controllers import controller_names
from wievle_ocp.estimation.navigation import Navigator
from wievle_ocp.estimation.sensor_faults import SensorFault
from wievle_ocp.estimation.sensors import SensorSpecs
from wievle_ocp.metrics import compute_metrics
from wievle_ocp.models.allocation import ConstrainedAllocator
from wievle_ocp.models.dynamics import dynamics, restoring_force
from wievle_ocp.models.params import load_params
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.scenario import scenario_from_dict
from wievle_ocp.simulate import simulate
from wievle_ocp.studies.reliability import (
    NEES_BAND,
    OUTLIER_RATE,
    OUTLIER_SIZE,
    nees_band,
    nees_case,
    outlier_faults,
    random_scenario,
    run_random,
    thrust_violations,
)

SMALL = settings(max_examples=1, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow])
MEDIUM = settings(max_examples=5, deadline=None, derandomize=True)
BIG = settings(max_examples=100, deadline=None,
               suppress_health_check=[HealthCheck.too_slow])
SEEDS = st.integers(0, 2**31 - 1)
PRESETS = ("thesis", "physical")


def check_random_scenario(seed, controller, duration_s):
    raw = random_scenario(np.random.default_rng(seed), controller, duration_s)
    result, told = run_random(raw, f"random-{seed}")
    steps, violations = thrust_violations(result, raw, told)
    assert steps == round(raw["duration"] / (result.t[1] - result.t[0]))
    assert violations == 0, raw
    assert np.isfinite(result.x).all()


@pytest.mark.parametrize("controller", controller_names())
@SMALL
@given(seed=SEEDS)
def test_any_valid_scenario_runs_within_the_thrust_bounds(controller, seed):
    check_random_scenario(seed, controller, 1.0)


def test_random_scenario_574_pid():
    """Found by `wievle bench reliability`: pid on the thesis vehicle with thruster 3 at
    health 0.5 divided by zero in controllers/cascade.py first_crossing (fixed there)."""
    check_random_scenario(574, "pid", None)      # the bench's draw (duration 3.5 s)


@pytest.mark.campaign
@pytest.mark.parametrize("controller", controller_names())
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=SEEDS)
def test_campaign_any_valid_scenario(controller, seed):
    check_random_scenario(seed, controller, 4.0)


# --------------------------------------------------------------------------- yaw

@pytest.mark.parametrize("controller", ["pid", "lqr"])
@settings(max_examples=3, deadline=None, derandomize=True)
@given(start=st.integers(-180, 180), turn=st.integers(-170, 170).filter(lambda d: abs(d) > 5))
def test_any_yaw_target_is_reached_the_short_way(controller, start, turn):
    """From yaw `start`, a target `turn` degrees away the short way, written wrapped into
    [-180, 180]: the vehicle turns by |turn| (travel within 10 % + 3 deg), in its sign."""
    target = (start + turn + 180) % 360 - 180
    raw = {"name": "yaw", "preset": "physical", "duration": 12.0,
           "initial": {"pose": [0.0, 0.0, 5.0, start]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, 5.0, target]}}
    res = simulate(scenario_from_dict(raw), controller)
    metrics = compute_metrics(res)
    assert metrics["yaw_travel_deg"] <= 1.1 * abs(turn) + 3.0
    assert metrics["final_yaw_error_deg"] < 2.0
    moved = np.unwrap(res.x[:, 5]) - res.x[0, 5]
    assert math.copysign(1.0, moved[np.argmax(np.abs(moved) > math.radians(3.0))]) == \
        math.copysign(1.0, turn)


# --------------------------------------------------------------------------- allocation

@MEDIUM
@given(preset=st.sampled_from(PRESETS),
       fraction=st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4),
       health=st.lists(st.sampled_from([0.0, 0.5, 1.0]), min_size=4, max_size=4),
       scale=st.floats(0.0, 5.0))
def test_allocation_stays_in_bounds_and_meets_attainable_wrenches(preset, fraction, health,
                                                                   scale):
    """Oracle: a thrust T drawn inside the box makes tau = B4 T attainable, which must be
    met to 1e-6; the same wrench x `scale` (attainable or not) still gives thrusts in
    the box."""
    params = load_params(preset)
    t = params.thrusters
    lo, hi = t.t_rev_n * np.array(health), t.t_fwd_n * np.array(health)
    B4 = thruster_geometry(params).B4
    alloc = ConstrainedAllocator(B4, lo, hi)
    T = lo + np.array(fraction) * (hi - lo)
    tau = B4 @ T
    res = alloc.allocate(tau)
    assert np.all(res.thrust >= lo - 1e-9) and np.all(res.thrust <= hi + 1e-9)
    assert np.all(np.abs(B4 @ res.thrust - tau) <= 1e-6 * (1.0 + np.abs(tau)))
    big = alloc.allocate(scale * tau)
    assert np.all(big.thrust >= lo - 1e-9) and np.all(big.thrust <= hi + 1e-9)


# --------------------------------------------------------------------------- model

def neutral(preset):
    """The preset with buoyancy equal to weight (displaced volume W / (rho g))."""
    p = load_params(preset)
    hs = p.hydrostatics
    volume = p.weight_n / (hs.rho_kg_m3 * hs.g_m_s2)
    return load_params(preset, {"hydrostatics": {"displaced_volume_m3": volume}})


def energy(params, x):
    """Kinetic 1/2 nu^T M nu (rigid body + added mass, Fossen 2021 §6.5) plus the
    potential of weight and buoyancy, W (z_cb - z_cg) in NED with W = B [J]."""
    phi, theta = x[3], x[4]
    down = np.array([-math.sin(theta), math.cos(theta) * math.sin(phi),
                     math.cos(theta) * math.cos(phi)])     # third row of R (Fossen eq. 2.18)
    r = np.asarray(params.hydrostatics.cb_m) - np.asarray(params.mass.cg_m)
    return 0.5 * x[6:] @ params.M @ x[6:] + params.weight_n * down @ r


@MEDIUM
@given(preset=st.sampled_from(PRESETS),
       attitude=st.lists(st.floats(-0.6, 0.6), min_size=2, max_size=2),
       nu=st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6))
def test_unforced_energy_never_increases(preset, attitude, nu):
    params = neutral(preset)
    f = dynamics(params, 6)
    x = np.r_[0.0, 0.0, 5.0, attitude, 0.0, nu]
    h = 1e-3
    e = [energy(params, x)]
    zero = np.zeros(4)
    for _ in range(500):        # RK4, 0.5 s
        k1 = np.asarray(f(x, zero)).ravel()
        k2 = np.asarray(f(x + 0.5 * h * k1, zero)).ravel()
        k3 = np.asarray(f(x + 0.5 * h * k2, zero)).ravel()
        k4 = np.asarray(f(x + h * k3, zero)).ravel()
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        e.append(energy(params, x))
    # RK4's local error at 1 ms is ~1e-12 J here; allow 1e-9 J per step
    assert np.all(np.diff(e) <= 1e-9)


@MEDIUM
@given(preset=st.sampled_from(PRESETS), phi=st.floats(-1.5, 1.5), theta=st.floats(-1.5, 1.5))
def test_restoring_moments_oppose_roll_and_pitch(preset, phi, theta):
    """The restoring roll and pitch moments on the right-hand side, -g(eta)[3:5], against
    Fossen 2021 eq. 4.6 (CB and CG on the z axis), and their work against the tilt:
    (K, M) . (phi, theta) < 0 and K phi < 0 in pure roll, M theta < 0 in pure pitch."""
    params = load_params(preset)
    eta = ca.SX.sym("eta", 6)
    g = ca.Function("g", [eta], [restoring_force(params, eta, with_surface=False)])
    W, B = params.weight_n, params.buoyancy_n
    zg, zb = params.mass.cg_m[2], params.hydrostatics.cb_m[2]
    lever = zg * W - zb * B            # > 0: CG below CB in effect (both presets)
    assert lever > 0.0

    def moments(p, t):
        return -np.asarray(g([0.0, 0.0, 5.0, p, t, 0.0])).ravel()[3:5]

    K, M = moments(phi, theta)
    np.testing.assert_allclose([K, M], [-lever * math.cos(theta) * math.sin(phi),
                                        -lever * math.sin(theta)], atol=1e-12)
    if abs(phi) > 1e-6 or abs(theta) > 1e-6:
        assert K * phi + M * theta < 0.0
    if abs(phi) > 1e-6:
        assert moments(phi, 0.0)[0] * phi < 0.0
    if abs(theta) > 1e-6:
        assert moments(0.0, theta)[1] * theta < 0.0


# --------------------------------------------------------------------------- EKF

def random_stream(seed, dvl_out, nan_at, duration_s=20.0):
    """Station keeping at 5 m: a DVL dropout [dvl_out, dvl_out + 5 s), depth NaN for 4 s
    from nan_at, 10 % outliers on depth, compass and DVL. Returns the navigator and the
    number of depth readings in the NaN window."""
    dt = 0.01
    specs = SensorSpecs.preset("mems", "imu+depth+compass+dvl", "nominal")
    faults = (SensorFault("dvl", "dropout", dvl_out, 5.0),
              SensorFault("depth", "nan", nan_at, 4.0),
              *outlier_faults(duration_s, OUTLIER_SIZE))
    x = np.zeros(12)
    x[2] = 5.0
    nav = Navigator(specs, dt, seed, 9.81, x, faults=faults)
    n = int(round(duration_s / dt))
    for k in range(n):
        nav.step(x, x)
        if (k + 1) % 50 == 0:
            P = nav.ekf.P
            # symmetrised after every epoch; F P F^T + Q in between, symmetric to rounding
            assert np.abs(P - P.T).max() <= 1e-12 * np.abs(P).max()
            assert np.linalg.eigvalsh(P).min() > 0.0
            assert np.isfinite(nav.x_hat()).all()
    return nav, 20          # 4 s at 5 Hz


@settings(max_examples=2, deadline=None, derandomize=True)
@given(seed=SEEDS, dvl_out=st.floats(1.0, 12.0), nan_at=st.floats(1.0, 12.0))
def test_ekf_covariance_stays_symmetric_positive_definite(seed, dvl_out, nan_at):
    nav, nan_readings = random_stream(seed, dvl_out, nan_at)
    # every NaN reading rejected before the filter and counted; none reached the filter
    assert nav.monitor.non_finite["depth"] == nan_readings
    assert all(math.isfinite(v) for v in nav.ekf.sensors["depth"].nis)
    # the outliers were gated: about 10 % of the readings of each sensor rejected
    for name in ("depth", "compass"):
        log = nav.ekf.sensors[name]
        assert 0.03 < log.rejected / (log.accepted + log.rejected) < 0.25


@pytest.mark.parametrize("seed", range(20))
def test_dvl_aided_nees_is_in_band_with_outliers(seed):
    """With 10 % outliers on every aiding sensor the NEES (17 dof) of DVL-aided station
    keeping is inside its 99 % chi-square band (SciPy) >= 90 % of the time, on each of the
    first 20 seeds (2 min each). Before the divergence rule took only runs of agreeing or
    sustained rejections, and before it stopped applying the reading that ended the run,
    seeds 6 and 14 failed (82 % and 45 %)."""
    assert OUTLIER_RATE == 0.1
    assert NEES_BAND == 0.99
    lo, hi = chi2.ppf([0.005, 0.995], 17)
    assert nees_band() == pytest.approx((lo, hi), rel=1e-12)
    assert nees_case(seed, 120.0)["in_band"] >= 0.9


@pytest.mark.campaign
def test_campaign_dvl_aided_nees_is_in_band_with_outliers():
    """100 seeds of 5 min: the outliers never take a run below 90 % in band that is not
    below it without them. A single run's NEES sits high or low for the whole run when the
    errors drawn for the unobservable directions at rest (horizontal position, tilt
    against accelerometer bias, heading against compass bias, depth against its offset)
    are in the tail, outliers or not: seed 46 draws tilt -2.6 and accelerometer bias +2.3
    sigmas and is 89.3 % in band without outliers, 89.0 % with them; every other seed
    passes (before the divergence rule was fixed: 20 of the 98 that ran, and seeds 18 and
    86 ended in an exception once repeated recoveries had overflowed P)."""
    results = [nees_case(seed, 300.0) for seed in range(100)]
    below = [r for r in results if r["in_band"] < 0.9]
    assert all(r["in_band_without_outliers"] < 0.9 for r in below), below
    assert len(below) <= 2, below


@pytest.mark.campaign
@BIG
@given(seed=SEEDS, dvl_out=st.floats(1.0, 12.0), nan_at=st.floats(1.0, 12.0))
def test_campaign_ekf_covariance_stays_symmetric_positive_definite(seed, dvl_out, nan_at):
    test_ekf_covariance_stays_symmetric_positive_definite.hypothesis.inner_test(
        seed, dvl_out, nan_at)
