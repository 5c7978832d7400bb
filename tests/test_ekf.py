"""The INS/EKF: exactness, Jacobians, consistency, gating, divergence, the harness hook.

Truths come from the study's own missions (:mod:`wievle_ocp.studies.ekf`), flown once per module by
the closed-loop harness; Monte Carlo sizes are kept small (whole file well under 90 s).
"""

import copy
import json
import math
from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
import pytest
from scipy.stats import chi2

from wievle_ocp.cli import main
from wievle_ocp.estimation.aiding import AIDING_SENSORS, AidingSensor, register
from wievle_ocp.estimation.ekf import (
    BA_,
    BC_,
    BD_,
    BG_,
    DEFAULT_TUNING,
    N_ERROR,
    P_,
    TH_,
    V_,
    InsEkf,
    NavState,
    initial_covariance,
)
from wievle_ocp.estimation.geometry import rot_exp, tilt_heading_exp, tilt_heading_log
from wievle_ocp.estimation.navigation import Navigator, run_navigation
from wievle_ocp.estimation.sensors import SensorRig, SensorSpecs, true_increments
from wievle_ocp.estimator import NavSimResult, thrust_rate
from wievle_ocp.models.analysis import observability
from wievle_ocp.models.linearise import linearise
from wievle_ocp.models.rotations import body_to_ned as euler_to_rot
from wievle_ocp.models.rotations import wrap_angle
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import ScenarioError, scenario_from_dict
from wievle_ocp.simulate import simulate
from wievle_ocp.studies.ekf import (
    LOG_EVERY,
    SCENARIOS,
    StudyConfig,
    monte_carlo,
    nees_band,
    run_one,
    summarise,
    truth_trajectory,
)

DVL_MEMS = StudyConfig("imu+depth+compass+dvl", "mems")


@pytest.fixture(scope="module")
def survey_short():
    """30 s surface, dive, 3 min of lawnmower (turns included): 225 s."""
    return truth_trajectory("survey", quick=True)


@pytest.fixture(scope="module")
def station_short():
    return truth_trajectory("station", quick=True)


# --------------------------------------------------------------------------- exactness

@pytest.mark.parametrize("suite", ["imu+depth+compass+dvl", "imu"])
def test_noise_free_sensors_follow_the_truth(survey_short, suite):
    tr = survey_short
    specs = SensorSpecs.preset("mems", suite)
    run = run_navigation(tr.states, tr.dt, specs.ideal(), 0, tr.g, filter_specs=specs,
                         perturb_initial=False)
    # The IMU increments make the mechanisation exact for attitude and velocity; position
    # is a trapezoidal sum of the velocity against the plant's RK4 (measured 2.3e-6 m
    # aided, and free-inertial for 195 s without any aiding underwater).
    assert np.abs(run.error[:, 0:3]).max() < 1e-3
    assert np.abs(run.error[:, 3:6]).max() < 1e-5
    assert np.abs(run.error[:, 6:9]).max() < 1e-6
    assert sum(s["rejected"] for s in run.sensors.values()) == 0


def random_navs(n, invariant=True):
    rng = np.random.default_rng(4)
    for _ in range(n):
        R = euler_to_rot(*rng.normal(0.0, [0.3, 0.3, 2.0]))
        yield NavState(rng.normal(0, 20, 3), rng.normal(0, 0.5, 3), R, rng.normal(0, 0.02, 3),
                       rng.normal(0, 1e-3, 3), 0.01, 0.05, invariant)


def assert_jacobian_matches_finite_differences(sensor, invariant):
    """H of sensor.h against central differences of its h over the error state (17 steps
    of 1e-6 through NavState.inject, the filter's own error definition; angle differences
    wrapped), on random states, to 1e-7 (the differences' truncation error is ~1e-12 of
    these O(1)-curvature maps, rounding ~1e-10)."""
    for nav in random_navs(5, invariant):
        h0, H = sensor.h(nav)
        assert h0.shape == (sensor.dim,) and H.shape == (sensor.dim, N_ERROR)
        numeric = np.zeros_like(H)
        for i in range(N_ERROR):
            d = np.zeros(N_ERROR)
            d[i] = 1e-6
            diff = sensor.h(nav.inject(d))[0] - sensor.h(nav.inject(-d))[0]
            numeric[:, i] = (wrap_angle(diff) if sensor.angle else diff) / 2e-6
        assert np.allclose(numeric, H, atol=1e-7), sensor.name


@pytest.mark.parametrize("invariant", [True, False])
@pytest.mark.parametrize("name", list(AIDING_SENSORS))
def test_every_registered_sensors_jacobian_matches_finite_differences(name, invariant):
    assert_jacobian_matches_finite_differences(AIDING_SENSORS[name], invariant)


@pytest.mark.parametrize("invariant", [True, False])
def test_inject_minus_subtract_are_consistent(invariant):
    for nav in random_navs(3, invariant):
        dx = np.random.default_rng(0).normal(0.0, 0.05, N_ERROR)
        assert np.allclose(nav.inject(dx).minus(nav), dx, atol=1e-12)
        back = nav.inject(dx).subtract(dx)
        assert np.allclose(back.p, nav.p) and np.allclose(back.v, nav.v)
        assert np.allclose(back.R, nav.R)


@pytest.mark.parametrize("invariant", [True, False])
def test_transition_matches_the_linearised_mechanisation(survey_short, invariant):
    """Phi against finite differences of the nonlinear mechanisation over 0.2 s (a turn)."""
    tr = survey_short
    k0 = int(150.0 / tr.dt)
    seg = tr.states[k0:k0 + 21]
    dtheta, dvel = true_increments(seg, tr.dt, tr.g)
    specs = SensorSpecs.preset("mems")
    nav0 = NavState.from_state12(seg[0], invariant)
    nav0.ba[:], nav0.bg[:] = [0.01, -0.02, 0.03], [1e-3, -2e-3, 5e-4]
    tuning = replace(DEFAULT_TUNING, covariance_dt_s=10.0)

    def fly(nav):
        ekf = InsEkf(specs, nav, tr.dt, tr.g, tuning, invariant_velocity=invariant)
        for k in range(20):
            ekf.propagate(dtheta[k].tolist(), dvel[k].tolist())
        return ekf

    ref = fly(nav0)
    Phi, Q = ref.transition()
    numeric = np.zeros((N_ERROR, N_ERROR))
    for i in range(N_ERROR):
        d = np.zeros(N_ERROR)
        d[i] = 1e-6
        numeric[:, i] = (fly(nav0.inject(d)).nav.minus(ref.nav)
                         - fly(nav0.inject(-d)).nav.minus(ref.nav)) / 2e-6
    # Exact to first order for constant A; the interval means cost < 1 % of the largest entry.
    assert np.abs(numeric - Phi).max() < 0.01 * np.abs(Phi).max()
    # Block by block, relative to each block: the small ones (position against the gyro bias,
    # entries ~T^2 g / 6) must be right too, not only below 1 % of the largest entry. The
    # mid-point v_hat and the summed C cost up to ~3 % of a block (second order in T); a
    # missing or wrong-signed block is 100 % or more. Zero blocks stay zero (1e-8 floor:
    # the finite differences' rounding).
    blocks = (P_, V_, TH_, BA_, BG_, slice(BD_, BD_ + 1), slice(BC_, BC_ + 1))
    for rows in blocks:
        for cols in blocks:
            n, a = numeric[rows, cols], Phi[rows, cols]
            assert np.abs(n - a).max() <= 0.05 * np.abs(n).max() + 1e-8, (rows, cols)
    assert np.allclose(Q, Q.T) and np.all(np.linalg.eigvalsh(Q) > -1e-15)


# --------------------------------------------------------------------------- consistency

@pytest.fixture(scope="module")
def station_10_min():
    return truth_trajectory("station")


@pytest.mark.parametrize("mission, imu", [("survey_short", "mems"), ("survey_short", "tactical"),
                                          ("station_10_min", "mems")])
def test_nees_in_its_band_for_90_percent_of_the_time_with_the_dvl(mission, imu, request):
    """Run-averaged NEES inside its two-sided 99 % band (Bar-Shalom 2001 §5.4.2).

    10 min of station keeping with the `mems` IMU is the hard case: no turns, so tilt and
    accelerometer bias stay one constraint for the whole mission, with a 3 deg heading
    error the DVL cannot see (77 % with an Exp(dth) attitude error and body-frame biases).
    """
    truth = request.getfixturevalue(mission)
    runs = 10
    results = [run_one(truth, StudyConfig("imu+depth+compass+dvl", imu), seed)
               for seed in range(runs)]
    nees = np.mean([r["nees"] for r in results], axis=0)
    # runs x NEES ~ chi-square with runs x 17 degrees of freedom: its 0.5 % and 99.5 % points.
    lo, hi = chi2.ppf([0.005, 0.995], runs * N_ERROR) / runs
    inside = np.mean((nees >= lo) & (nees <= hi))
    assert inside >= 0.9, f"NEES in band {inside:.2f}, mean {nees.mean():.1f}"


def test_velocity_error_rate_is_linear_in_tilt_and_bias_whatever_the_heading_error():
    """The DVL-aided velocity error rate must be what the filter's linear model says.

    Exact rate of the invariant velocity error ``dv = v - E v_hat`` (E constant, i.e. no
    gyro-bias error): ``(f_n + g) - E (f_hat_n + g)`` with f_n = R (f_m - ba), for any
    specific force f_m, against the filter's ``[g x] dth - dba`` (horizontal rows). With a
    3 deg heading error, a 3 mrad tilt and the `mems` turn-on bias (3 mg) the difference is
    g (|tilt| - sin|tilt|), third order in the tilt alone (~1e-7 m/s^2); with an Exp(dth)
    attitude error and a body-frame bias error it is ~1e-3 m/s^2 - the products of the
    heading error with the bias and tilt errors that made 10 min of station keeping
    inconsistent.
    """
    g = np.array([0.0, 0.0, 9.81])
    rng = np.random.default_rng(3)
    for _ in range(20):
        R_hat = euler_to_rot(*rng.normal(0.0, [0.05, 0.05, 2.0]))
        est = NavState(np.zeros(3), np.zeros(3), R_hat, rng.normal(0.0, 0.03, 3))
        dx = np.zeros(N_ERROR)
        dx[6:9] = [3e-3 * rng.standard_normal(), 3e-3 * rng.standard_normal(), np.radians(3.0)]
        dx[9:12] = rng.normal(0.0, 0.03, 3)
        truth = est.inject(dx)
        f_m = truth.R.T @ -g + truth.ba + rng.normal(0.0, 0.5, 3)
        E = truth.R @ est.R.T
        exact = (truth.R @ (f_m - truth.ba) + g) - E @ (est.R @ (f_m - est.ba) + g)
        linear = np.cross(g, dx[6:9]) - dx[9:12]
        # Exp(tilt) g has the horizontal part g sin|tilt|, the model g |tilt|:
        tilt = np.hypot(dx[6], dx[7])
        assert np.hypot(*(exact - linear)[0:2]) == pytest.approx(
            9.81 * (tilt - np.sin(tilt)), abs=1e-13)


def test_tilt_heading_map_inverse_and_first_order():
    rng = np.random.default_rng(5)
    for _ in range(20):
        a = rng.normal(0.0, 0.5, 3)
        E = tilt_heading_exp(a)
        assert np.allclose(E @ E.T, np.eye(3), atol=1e-14)
        assert np.allclose(tilt_heading_log(E), a, atol=1e-12)
        # the heading does not move the vertical: E z = Exp(tilt) z
        assert np.allclose(E[:, 2], rot_exp([a[0], a[1], 0.0])[:, 2], atol=1e-14)
        small = 1e-5 * a
        assert np.abs(tilt_heading_exp(small) - rot_exp(small)).max() < 1e-9


def test_imu_only_mems_drifts_past_10_m_within_120_s_but_no_faster_than_its_spec(
        station_short):
    """Free-inertial drift, checked both ways against the error growth the specs allow
    (every term at k sigma and aligned; velocity s_v, accelerometer bias s_ba, tilt s_tilt,
    gyro bias s_bg, to third order in t):

    - horizontal, after the last GPS fix: past 10 m within 120 s (the study's claim), and
      not before t_lo, when 3 [s_v t + (s_ba + g s_tilt) t^2 / 2 + g s_bg t^3 / 6] = 10 m;
    - vertical (never aided without a depth sensor), from the start: within
      4 [s_z + s_v t + s_ba t^2 / 2]. A gravity of the wrong sign is 200x over it.
    """
    tr = station_short
    specs = SensorSpecs.preset("mems", "imu")
    imu, tuning = specs.imu, DEFAULT_TUNING
    horizontal = np.polynomial.Polynomial([
        0.0, 3.0 * tuning.velocity_sigma_m_s,
        1.5 * (imu.accel_turn_on_bias + tr.g * tuning.tilt_sigma_rad),
        0.5 * tr.g * imu.gyro_turn_on_bias])
    t_lo = min(r.real for r in (horizontal - 10.0).roots()
               if abs(r.imag) < 1e-9 and r.real > 0)
    assert 3.0 < t_lo < 20.0
    for seed in range(5):
        run = run_navigation(tr.states, tr.dt, specs, seed, tr.g, log_every=LOG_EVERY)
        vertical = 4.0 * (tuning.position_z_sigma_m + tuning.velocity_sigma_m_s * run.t
                          + 0.5 * imu.accel_turn_on_bias * run.t**2)
        assert np.all(np.abs(run.error[:, 2]) <= vertical)
        gps = run.sensors["gps"]
        last_gps = float(gps["t"][gps["ok"]][-1])
        after = run.t >= last_gps
        over = np.nonzero(np.hypot(run.error[after, 0], run.error[after, 1]) > 10.0)[0]
        assert over.size, "never passed 10 m"
        assert t_lo < run.t[after][over[0]] - last_gps < 120.0


def test_dvl_aided_mems_survey_error_below_2_percent_of_distance():
    """10 min lawnmower, 238 m travelled: final horizontal error < 2 % of the distance.

    Assumptions (docs/ekf.md): compass bias 3 deg (1 sigma), DVL scale and bias calibrated,
    positions relative to the GPS datum, flat seabed at 15 m. The alternating legs bring
    the heading-bias error back: on a straight 100 m line it is ~3 % (the study's transit).
    """
    tr = truth_trajectory("survey")
    final = [run_one(tr, DVL_MEMS, seed)["h_err"][-1] for seed in range(4)]
    assert np.median(final) < 0.02 * tr.distance_m
    assert tr.distance_m > 200.0


# --------------------------------------------------------------------------- gating

@pytest.fixture(scope="module")
def converged_once():
    """DVL suite, 20 s at rest at the surface with GPS: a converged filter."""
    x = np.zeros((2001, 12))
    x[:, 2] = 0.1
    nav = Navigator(SensorSpecs.preset("mems", "imu+depth+compass+dvl"), 0.01, 2, 9.81, x[0])
    for k in range(2000):
        nav.step(x[k], x[k + 1])
    return nav


@pytest.fixture
def converged_at_surface(converged_once):
    """A copy of the converged filter for a test to change."""
    return copy.deepcopy(converged_once)


@pytest.mark.parametrize("sensor, outlier", [("gps", [50.0, 0.0]), ("dvl", [5.0, 0.0, 0.0])])
def test_injected_outliers_are_rejected_counted_and_harmless(converged_at_surface, sensor,
                                                             outlier):
    ekf = converged_at_surface.ekf
    before, sigma = ekf.nav, np.sqrt(np.diag(ekf.P))
    rejected = ekf.sensors[sensor].rejected
    z = np.array(outlier)                       # truth is at rest at the origin
    assert ekf.innovation(sensor, z)[2] > 100.0
    accepted = ekf.correct(ekf.t, {sensor: z})
    assert accepted == {sensor: False}
    assert ekf.sensors[sensor].rejected == rejected + 1
    assert np.all(np.abs(ekf.nav.minus(before)) <= 3.0 * sigma)
    P = ekf.P
    assert np.allclose(P, P.T) and np.all(np.linalg.eigvalsh(P) > 0.0)


@pytest.mark.parametrize("sensor, size", [("depth", 1), ("dvl", 3)])
def test_non_finite_measurements_are_refused_counted_and_never_absorbed(
        converged_at_surface, sensor, size):
    """Ten NaN readings in a row (a dead sensor's output): refused before the gate, counted,
    no divergence recovery (which inflates P), and the filter ends where a filter that got
    no reading at those epochs ends (the same prediction, to rounding)."""
    ekf = converged_at_surface.ekf
    oracle = copy.deepcopy(ekf)
    rejected, events = ekf.sensors[sensor].rejected, len(ekf.divergence)
    for k in range(10):
        z = np.full(size, np.nan)
        if k % 2:
            z[0] = np.inf
        assert ekf.correct(ekf.t, {sensor: z}) == {sensor: False}
        oracle.correct(oracle.t, {})
    assert ekf.sensors[sensor].non_finite == 10
    assert ekf.sensors[sensor].rejected == rejected and len(ekf.divergence) == events
    np.testing.assert_allclose(ekf.P, oracle.P, rtol=1e-12, atol=1e-15)
    assert np.all(np.isfinite(ekf.nav.minus(oracle.nav)))


def _h_oracle(name, nav):
    """The aiding measurements written out from the sensor definitions (docs/ekf.md)."""
    if name == "depth":
        return np.array([nav.p[2] + nav.bd])
    if name == "compass":
        return np.array([math.atan2(nav.R[1, 0], nav.R[0, 0]) + nav.bc])
    if name == "dvl":
        return nav.R.T @ nav.v
    return nav.p[0:2]


@pytest.mark.parametrize("sensor", ["depth", "compass", "dvl", "gps"])
@pytest.mark.parametrize("ratio", [0.5, 2.0])
def test_the_gate_accepts_below_and_rejects_above_the_chi_square_quantile(
        converged_at_surface, sensor, ratio):
    """The NIS that correct() logs and gates on against one computed here: H by central
    differences of the measurement written out, S = H P H^T + R from the spec's noise,
    the gate SciPy's 99 % chi-square quantile. A measurement at half the gate's NIS passes,
    one at twice it is rejected; innovation() reports the same NIS."""
    ekf = converged_at_surface.ekf
    specs = SensorSpecs.preset("mems", "imu+depth+compass+dvl")
    noise = {"depth": [specs.depth.variance], "compass": [specs.compass.noise_rad ** 2],
             "dvl": [specs.dvl.noise_m_s ** 2] * 3, "gps": [specs.gps.noise_m ** 2] * 2}
    nav, P = ekf.nav, ekf.P.copy()
    H = np.column_stack([(_h_oracle(sensor, nav.inject(d)) - _h_oracle(sensor, nav.inject(-d)))
                         / 2e-6 for d in 1e-6 * np.eye(N_ERROR)])
    S = H @ P @ H.T + np.diag(noise[sensor])
    m = len(S)
    gate = chi2.ppf(DEFAULT_TUNING.gate_probability, m)
    direction = np.random.default_rng(m).normal(size=m)
    y = direction * math.sqrt(ratio * gate / (direction @ np.linalg.solve(S, direction)))
    z = _h_oracle(sensor, nav) + y
    assert ekf.innovation(sensor, z)[2] == pytest.approx(ratio * gate, rel=1e-4)
    accepted = ekf.correct(ekf.t, {sensor: z})
    assert accepted == {sensor: ratio < 1.0}
    assert ekf.sensors[sensor].nis[-1] == pytest.approx(ratio * gate, rel=1e-4)


def test_gps_outliers_in_a_run_are_all_rejected(station_short):
    tr = station_short
    specs = replace(SensorSpecs.preset("mems", "imu+depth+compass+dvl", "flicker"))
    specs = specs.with_sensor(replace(specs.gps, outlier_prob=0.1))
    run = run_navigation(tr.states, tr.dt, specs, 5, tr.g)
    idx, fixes = SensorRig(specs, tr.dt, 5, tr.g).sample(tr.states, 0).aiding["gps"]
    jumped = np.hypot(*(fixes - tr.states[idx, 0:2]).T) > 25.0
    assert jumped.sum() >= 5
    assert not np.any(run.sensors["gps"]["ok"][jumped])
    assert run.sensors["gps"]["rejected"] >= jumped.sum()


def _reading(ekf, sensor, offset):
    """A reading `offset` away from the filter's own prediction of it."""
    z0 = np.asarray(offset, dtype=float)
    return ekf.innovation(sensor, np.zeros_like(z0))[0] * -1.0 + z0


def test_four_agreeing_rejections_are_a_divergence_whose_last_reading_is_not_applied(
        converged_at_surface):
    """A 0.1 m step in the depth readings: rejected four times with the same innovation, a
    divergence at the fourth (P inflated), which is not applied (the nominal state does not
    move); the fifth, gated on the inflated P, is accepted and moves the depth."""
    ekf = converged_at_surface.ekf
    P0 = ekf.P.copy()
    for k in range(4):
        before = ekf.nav
        assert ekf.correct(ekf.t, {"depth": _reading(ekf, "depth", [0.1])}) == {"depth": False}
        assert len(ekf.divergence) == (1 if k == 3 else 0)
        np.testing.assert_allclose(ekf.nav.minus(before), np.zeros(N_ERROR), atol=1e-15)
    assert ekf.divergence[0].kind == "rejection-run" and ekf.divergence[0].sensor == "depth"
    assert ekf.P[2, 2] > 100.0 * P0[2, 2]
    before = ekf.nav
    assert ekf.correct(ekf.t, {"depth": _reading(ekf, "depth", [0.1])}) == {"depth": True}
    moved = ekf.nav.minus(before)
    assert moved[2] + moved[BD_] == pytest.approx(0.1, abs=0.01)


def test_outliers_of_alternating_sign_are_no_divergence_until_the_run_is_sustained(
        converged_at_surface):
    """+-1 m depth outliers in turn: no two agree, so only the eighth rejection in a row
    (``sustained_count``) is a divergence; DVL outliers of 0.5 m/s in random directions
    likewise."""
    ekf = converged_at_surface.ekf
    fresh = copy.deepcopy(ekf)
    assert (DEFAULT_TUNING.divergence_count, DEFAULT_TUNING.sustained_count) == (4, 8)
    for k in range(8):
        sign = 1.0 if k % 2 else -1.0
        assert ekf.correct(ekf.t, {"depth": _reading(ekf, "depth", [sign])}) == {
            "depth": False}
        assert len(ekf.divergence) == (1 if k == 7 else 0)
    direction = np.random.default_rng(3).normal(size=(7, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    for d in direction:
        assert fresh.correct(fresh.t, {"dvl": _reading(fresh, "dvl", 0.5 * d)}) == {
            "dvl": False}
    assert fresh.divergence == []


def test_divergence_is_detected_reported_and_survived(converged_at_surface):
    nav = converged_at_surface
    ekf = nav.ekf
    wrong = ekf.nav
    wrong.p[0] += 5.0                           # a 5 m error the filter is sure it has not
    ekf.set_nav(wrong)
    ekf.kf.P = ekf.kf.P * 1e-4
    x = np.zeros((1501, 12))
    x[:, 2] = 0.1
    for k in range(1500):
        nav.step(x[k], x[k + 1])
    events = [e for e in ekf.divergence if e.sensor == "gps"]
    assert events and events[0].kind == "rejection-run"
    assert abs(ekf.nav.p[0]) < 1.0              # re-acquired the GPS and came back
    assert ekf.sensors["gps"].ok[-1]
    # One recovery, not a cascade: the inflation is capped at 10 initial sigmas outside the
    # horizontal position (uncapped, this case inflated the attitude to radians and P
    # reached 1e94 within 6 s).
    assert len(ekf.divergence) == 1
    sigma0 = np.sqrt(np.diag(initial_covariance(SensorSpecs.preset("mems",
                                                                   "imu+depth+compass+dvl"))))
    assert np.all(np.sqrt(np.diag(ekf.P))[2:] <= 10.0 * sigma0[2:])


# --------------------------------------------------------------------------- a new sensor

@dataclass(frozen=True)
class UsblSpec(AidingSensor):
    """A sensor defined here and nowhere else: a USBL position fix, NED position plus white
    noise (figures ASSUMED for the test: 0.5 m per axis at 1 Hz)."""

    rate_hz: float = 1.0
    noise_m: float = 0.5
    name: ClassVar[str] = "usbl"
    dim: ClassVar[int] = 3
    observes: ClassVar[tuple[int, ...]] = (0, 1, 2)

    def noise_covariance(self):
        return self.noise_m ** 2 * np.eye(3)

    @property
    def noisy(self):
        return self.noise_m > 0.0

    def sampler(self, seed):
        return _UsblModel(self, seed)

    def h(self, nav):
        H = np.zeros((3, N_ERROR))
        H[:, P_] = np.eye(3)
        return nav.p.copy(), H

    def ideal(self):
        return replace(self, noise_m=0.0)


class _UsblModel:
    def __init__(self, spec, seed):
        self.spec, self._rng = spec, np.random.default_rng(seed)

    def measure(self, states, t, seabed_depth_m):
        return states[:, 0:3] + self.spec.noise_m * self._rng.standard_normal((len(t), 3)), None


@pytest.fixture
def usbl():
    """The USBL registered for one test (and taken out again)."""
    sensor = register(UsblSpec())
    yield sensor
    del AIDING_SENSORS[sensor.name]


def test_registering_a_new_sensor_is_enough_to_sample_fuse_and_analyse_it(usbl):
    """Registered, and named in a suite, the USBL is sampled by the rig (its readings scatter
    about the truth by its noise; the other sensors' readings do not change), fused by the
    filter (the horizontal position, which nothing else observes underwater, is held
    to its noise; its NIS is logged and is chi-square distributed), its Jacobian matches
    finite differences of its h, and the observability analysis counts its three rows and
    finds the position observable underwater."""
    from wievle_ocp.models.params import load_params
    from wievle_ocp.models.trim import HOVER_DEPTH_M, trim
    from wievle_ocp.studies.controllability import sensor_outputs

    n, dt = 12000, 0.01
    x = np.zeros((n + 1, 12))
    x[:, 2] = 5.0
    base = SensorSpecs.preset("mems", "imu+depth+compass+dvl")
    assert [s.name for s in base.aiding][-1] == "usbl" and base.usbl == usbl
    specs = replace(base, suite=(*base.suite, "usbl"))
    batch = SensorRig(specs, dt, 4, 9.81).sample(x, 0)
    idx, fixes = batch.aiding["usbl"]
    assert len(idx) == n // 100                                   # 1 Hz on the 100 Hz clock
    assert np.std(fixes - x[idx, 0:3]) == pytest.approx(usbl.noise_m, rel=0.1)
    without = replace(base, aiding=base.aiding[:-1])
    old = SensorRig(without, dt, 4, 9.81).sample(x, 0)
    for name in without.suite:
        np.testing.assert_array_equal(batch.aiding[name][1], old.aiding[name][1])
    np.testing.assert_array_equal(batch.dtheta, old.dtheta)

    fused = run_navigation(x, dt, specs, 4, 9.81)
    alone = run_navigation(x, dt, without, 4, 9.81)
    sigma_xy = np.hypot(fused.sigma[-1, 0], fused.sigma[-1, 1])
    assert sigma_xy < usbl.noise_m < np.hypot(alone.sigma[-1, 0], alone.sigma[-1, 1])
    assert np.all(np.abs(fused.error[-1, P_]) <= 3.0 * fused.sigma[-1, P_])
    log = fused.sensors["usbl"]
    assert log["accepted"] + log["rejected"] == len(log["nis"]) == n // 100
    m = len(log["nis"])
    lo, hi = chi2.ppf([0.005, 0.995], 3 * m) / m
    assert lo <= np.mean(log["nis"]) <= hi

    for invariant in (True, False):
        assert_jacobian_matches_finite_differences(usbl, invariant)

    params = load_params("physical")
    point = trim(params, HOVER_DEPTH_M).require()
    lin6 = linearise(params, point.x, point.thrust, 6)
    suite = ("imu", "depth", "compass", "dvl")
    before = observability(lin6, sensor_outputs(params, lin6, suite))
    after = observability(lin6, sensor_outputs(params, lin6, (*suite, "usbl")))
    assert after.n_outputs == before.n_outputs + 3
    assert set(before.unobservable_states) == {"x", "y"} and after.rank == 12


# --------------------------------------------------------------------------- harness

def station_keeping(estimator, duration=150.0):
    raw = {
        "name": "sk-flicker", "preset": "physical", "duration": duration, "controller": "pid",
        "initial": {"pose": [0.0, 0.0, 0.13, 0.0]},
        "reference": {"kind": "pose", "value": [0.0, 0.0, 0.1, 0.0]},
        "disturbance": {"current": [0.04, 0.025, 0.0]},
    }
    if estimator is not None:
        raw["estimator"] = estimator
    return scenario_from_dict(raw)


def test_closed_loop_station_keeping_through_gps_flicker():
    """The thesis's test-cart failure (ch. V B), with the EKF in the loop.

    Station keeping at the surface; from 60 s the GPS flickers (on 4 s / off 3 s, 10 %
    dropouts, 2 % 50 m jumps). The 30 s before are the alignment the study also gives.
    """
    scenario = station_keeping({"kind": "ekf", "imu": "mems", "suite": "imu+depth+compass+dvl",
                                "gps": "flicker", "flicker_start_s": 60.0, "seed": 1})
    ekf_run = simulate(scenario)
    truth_run = simulate(scenario, estimator="truth")
    assert isinstance(ekf_run, NavSimResult) and type(truth_run) is SimResult
    settled = ekf_run.t >= 30.0
    horizontal = np.hypot(ekf_run.x[:, 0], ekf_run.x[:, 1])
    assert horizontal[settled].max() < 0.5
    rate = thrust_rate(ekf_run)
    before = (ekf_run.t[1:] >= 30.0) & (ekf_run.t[1:] < 60.0)
    during = ekf_run.t[1:] >= 60.0
    rms = lambda a: float(np.sqrt(np.mean(a**2)))  # noqa: E731
    # Not erratic: the flicker does not raise the thrust rate (measured ~3.5 N/s against
    # ~4.5 N/s before it), it stays a few percent of the 91 N thrust range per second, and
    # the thrust stays within a few newtons of the truth-state run's, never saturating.
    assert rms(rate[during]) < 1.5 * rms(rate[before])
    assert rms(rate[during]) < 10.0
    assert np.abs(ekf_run.thrust_cmd - truth_run.thrust_cmd)[settled].max() < 5.0
    assert np.all((ekf_run.thrust_cmd < ekf_run.t_max) & (ekf_run.thrust_cmd > ekf_run.t_min))
    assert ekf_run.sensors["gps"]["rejected"] > 0       # the 50 m jumps were caught
    assert ekf_run.divergence == ()


@pytest.mark.parametrize("controller", ["mpc-linear", "nmpc-rt"])
def test_the_offset_free_mpcs_hold_station_on_the_ekf_estimate(controller):
    """Every controller runs on the estimate: DVL-aided `mems` EKF, 2 m deep (no GPS), the
    4.7 cm/s current the disturbance observer has to learn through the estimate's noise.

    What the controller can achieve is the estimate at the reference: within 5 cm after
    the 30 s the observer needs (5 tau, plus the approach); the truth is then off by the
    navigation error, which the EKF's own position error bounds. No command replaced by the
    safe command, no solver fallbacks, and a thrust rate well below the 91 N range per
    second.
    """
    raw = {"name": "sk-mpc-ekf", "preset": "physical", "duration": 90.0,
           "controller": controller, "initial": {"pose": [0.0, 0.0, 2.0, 0.0]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, 2.0, 0.0]},
           "disturbance": {"current": [0.04, 0.025, 0.0]},
           "estimator": {"kind": "ekf", "imu": "mems", "suite": "imu+depth+compass+dvl",
                         "seed": 1}}
    run = simulate(scenario_from_dict(raw))
    late = run.t >= 30.0
    estimate_off = np.linalg.norm(run.x_hat[late, 0:3] - run.reference[late, 0:3], axis=1)
    nav_error = np.linalg.norm(run.x_hat[late, 0:3] - run.x[late, 0:3], axis=1)
    truth_off = np.linalg.norm(run.x[late, 0:3] - run.reference[late, 0:3], axis=1)
    assert estimate_off.max() < 0.05
    assert np.all(truth_off <= nav_error + 0.05)
    # (the MPCs' own bounds are checked on their plans, tests/test_regressions.py; their
    # commands are clipped, so a bound on the command could not fail)
    assert run.invalid_commands == 0
    assert not np.any(np.char.startswith(run.controller_status.astype(str), "fallback"))
    assert np.sqrt(np.mean(thrust_rate(run) ** 2)) < 10.0


def test_truth_mode_is_unchanged():
    plain = simulate(station_keeping(None, duration=5.0))
    with_entry = simulate(station_keeping("truth", duration=5.0))
    assert type(plain) is SimResult and type(with_entry) is SimResult
    assert np.array_equal(plain.x, with_entry.x)
    assert np.array_equal(plain.thrust_cmd, with_entry.thrust_cmd)


@pytest.mark.parametrize("entry, field", [
    ("kalman", "estimator.kind"),
    ({"kind": "ekf", "imu": "navy"}, "estimator.imu"),
    ({"kind": "ekf", "suite": "imu+sonar"}, "estimator.suite"),
    ({"kind": "ekf", "sead": 1}, "estimator.sead"),
    ({"kind": "ekf", "seed": -1}, "estimator.seed"),
    ({"kind": "ekf", "seabed_depth_m": -3.0}, "estimator.seabed_depth_m"),
    (3, "estimator"),
])
def test_bad_estimator_entries_name_the_field(entry, field):
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        station_keeping(entry, duration=1.0)


GOOD = """\
name = "ekf-cli"
preset = "physical"
duration = 3.0
[initial]
pose = [0.0, 0.0, 5.0, 0.0]
[reference]
kind = "pose"
value = [0.0, 0.0, 5.0, 0.0]
"""


def test_cli_sim_estimator_writes_the_estimate_and_rejections(tmp_path, capsys):
    path = tmp_path / "s.toml"
    path.write_text(GOOD)
    out = tmp_path / "out"
    assert main(["sim", str(path), "--estimator", "ekf", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    est = metrics["estimator"]
    assert est["kind"] == "ekf" and set(est["rejections"]) == {"depth", "compass", "dvl", "gps"}
    assert est["position_error_rms_m"] < 5.0  # no GPS at 5 m: the initial 1 m sigma stays
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    assert "x_hat" in header and "psi_hat" in header
    assert "estimator ekf" in capsys.readouterr().out
    assert main(["sim", str(path), "--out", str(tmp_path / "t")]) == 0
    assert "estimator" not in json.loads((tmp_path / "t" / "metrics.json").read_text())


def test_study_cli_rejects_too_few_runs(capsys):
    assert main(["study", "ekf", "--runs", "1", "--out", "/nonexistent/x"]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "runs" in err


def test_nees_band_is_the_two_sided_99_percent_chi_square_band():
    for runs in (1, 12, 20):
        expected = chi2.ppf([0.005, 0.995], runs * N_ERROR) / runs
        assert nees_band(runs) == pytest.approx(tuple(expected), rel=1e-9)
    assert nees_band(10, dof=3, probability=0.95) == pytest.approx(
        tuple(chi2.ppf([0.025, 0.975], 30) / 10), rel=1e-9)


def test_summary_nees_fraction_counts_the_samples_inside_the_band():
    """summarise() on synthetic runs whose averaged NEES is inside the SciPy band for 3 of
    8 samples (below it for 3, above for 2): the fraction is 3/8, the mean the mean."""
    from types import SimpleNamespace

    runs = 4
    lo, hi = chi2.ppf([0.005, 0.995], runs * N_ERROR) / runs
    nees = np.array([0.5 * lo, 0.9 * lo, lo + 0.01, 0.5 * (lo + hi), hi - 0.01, 1.2 * hi,
                     0.1 * lo, 3.0 * hi])
    t = np.arange(len(nees), dtype=float)

    def run(k):
        return {"t": t, "h_err": np.full(len(t), 0.1 * (k + 1)), "e_final": np.zeros(2),
                "nees": nees, "last_gps_s": 0.0, "nis": {"depth": (t, np.ones(len(t)))},
                "rejections": {"depth": 0}, "accepted": {"depth": len(t)}, "divergence": 0}

    m = summarise(SimpleNamespace(distance_m=0.0), [run(k) for k in range(runs)])
    assert m["nees_in_bounds_fraction"] == pytest.approx(3 / 8)
    assert m["nees_mean"] == pytest.approx(nees.mean())


def test_study_metrics_have_the_report_keys(survey_short):
    mc = monte_carlo({"survey": survey_short}, runs=2, processes=1)
    assert len(mc) == 8
    m = summarise(survey_short, mc[("survey", 2)])
    for key in ("final_error_m_median", "final_error_pct_distance", "cep50_m",
                "nees_in_bounds_fraction", "rejections"):
        assert key in m
    assert set(m["rejections"]) == {"depth", "compass", "dvl", "gps"}
    assert 0.0 <= m["nees_in_bounds_fraction"] <= 1.0
    assert "survey" in SCENARIOS


# --------------------------------------------------------------------------- report text

def _fake_report(compass_bias_deg=3.0, **changes):
    """A study report with the same metrics in every configuration and scenario;
    ``changes`` maps (config label, scenario, key) -> value."""
    from dataclasses import asdict

    from wievle_ocp.studies.ekf import CONFIGS

    def metrics(config, scenario):
        return {"final_error_m_median": 2.0, "final_error_pct_distance": 2.9,
                "distance_m": 100.0, "time_to_10m_after_gps_s_median": None,
                "nees_in_bounds_fraction": 1.0, "nees_mean": 17.0, "divergence_events": 0,
                "rejections": {s: 1 for s in config.specs().suite}}

    results = {c.label: {s: metrics(c, s) for s in SCENARIOS} for c in CONFIGS}
    for (label, scenario, key), value in changes.get("set", {}).items():
        results[label][scenario][key] = value
    compass = replace(SensorSpecs.preset().compass, bias_rad=np.radians(compass_bias_deg))
    return {"results": results, "sensors": {"compass": asdict(compass)}}


def test_heading_sentence_comes_from_the_compass_spec_and_the_measured_drift():
    from wievle_ocp.studies.ekf import MEMS_DVL, dvl_sentence

    base = dvl_sentence(_fake_report())
    assert "tan(3 deg) = 5.2 % of the distance" in base and "measured 2.90 %" in base
    assert "5 % of the distance" not in base
    other = dvl_sentence(_fake_report(6.0, set={(MEMS_DVL.label, "transit",
                                                 "final_error_pct_distance"): 4.1}))
    assert "tan(6 deg) = 10.5 %" in other and "measured 4.10 %" in other
    # return legs: "undo most of it" only when the survey's % is well below the transit's
    assert "do not undo it" in base
    undone = dvl_sentence(_fake_report(set={(MEMS_DVL.label, "survey",
                                             "final_error_pct_distance"): 0.7}))
    assert "return legs undo most of it" in undone


def test_flicker_sentence_says_as_without_flicker_only_when_it_is():
    from wievle_ocp.studies.ekf import MEMS_FLICKER, flicker_sentence

    assert "as without flicker (2.00 m)" in flicker_sentence(_fake_report())
    worse = flicker_sentence(_fake_report(set={(MEMS_FLICKER.label, "survey",
                                                "final_error_m_median"): 3.0}))
    assert "as without flicker" not in worse and "3.00 m off, against 2.00 m" in worse


def test_consistency_sentence_follows_the_nees_fractions():
    from wievle_ocp.studies.ekf import CONFIGS, consistency_sentence

    assert "consistent (>=" in consistency_sentence(_fake_report())
    free = {(c.label, s, "nees_in_bounds_fraction"): 0.3 for c in CONFIGS
            if "dvl" not in c.suite for s in SCENARIOS}
    text = consistency_sentence(_fake_report(set=free))
    assert "inside 30-30 % of the time: the free-inertial errors" in text
    assert "optimistic" not in consistency_sentence(_fake_report())


def test_assumptions_state_the_sensor_specs_of_the_run():
    from wievle_ocp.studies.ekf import assumptions

    specs = SensorSpecs.preset()
    text = " ".join(assumptions(specs, 600.0))
    assert "white noise 2 deg plus a constant bias 3 deg" in text
    assert "at most 0.60 m over the 10 min" in text and "seabed at 15 m" in text
    other = replace(specs.with_sensor(replace(specs.compass, noise_rad=np.radians(4.0))),
                    seabed_depth_m=30.0)
    text = " ".join(assumptions(other, 300.0))
    assert "white noise 4 deg" in text and "seabed at 30 m" in text
    assert "at most 0.30 m over the 5 min" in text
