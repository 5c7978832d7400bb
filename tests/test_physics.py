"""Physics of the CasADi model against independent closed forms.

References: thesis eqs. 7, 20-37 and ch. III (Figs. 11-20); Fossen 2021 eqs. 2.18, 2.41
and 4.6. Every expected value is written out here; the library is only the thing tested.
"""

import math
import tomllib
from functools import cache, lru_cache

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from wievle_ocp.models.dynamics import dynamics, restoring_force
from wievle_ocp.models.kinematics import euler_rate_matrix, rotation_matrix
from wievle_ocp.models.params import PRESET_DIR, load_params
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate

G = 9.81
S45 = math.sqrt(2.0) / 2.0
T_FWD = 53.2030  # Table 1
A_THESIS = np.array([  # thesis eqs. 34-37 (surge, sway, heave, yaw rows)
    [0.5, 0.5, -0.5, -0.5],
    [0.5, -0.5, -0.5, 0.5],
    [S45, S45, S45, S45],
    [0.1, -0.1, 0.1, -0.1],
])
# x y z psi u v w r inside the 6-DOF state (docs/design.md, Conventions)
DOF4_ROWS = [0, 1, 2, 5, 6, 7, 8, 11]

angle = st.floats(-math.pi, math.pi, allow_nan=False)
pitch = st.floats(-1.4, 1.4, allow_nan=False)  # stay clear of the theta = +-90 deg singularity
speed = st.floats(-2.0, 2.0, allow_nan=False)
rate = st.floats(-3.0, 3.0, allow_nan=False)
depth = st.floats(0.5, 20.0, allow_nan=False)  # fully submerged: no surface model active
PROPERTY = settings(deadline=None, max_examples=60)


def neutral_overrides(preset: str) -> dict:
    """Overrides giving B = W exactly and CG = CB = 0 (no restoring force or moment)."""
    raw = tomllib.loads((PRESET_DIR / f"{preset}.toml").read_text())
    volume = raw["mass"]["dry_mass_kg"] / raw["hydrostatics"]["rho_kg_m3"]  # rho V = m
    return {"mass": {"cg_m": [0.0, 0.0, 0.0]},
            "hydrostatics": {"displaced_volume_m3": volume, "cb_m": [0.0, 0.0, 0.0]}}


@cache
def neutral_params(preset: str):
    return load_params(preset, neutral_overrides(preset))


@cache
def f6_of(preset: str, neutral: bool):
    return dynamics(neutral_params(preset) if neutral else load_params(preset), 6)


@cache
def run(name: str):
    """A built-in scenario's simulation, shared between tests (about 0.1 s each)."""
    return simulate(load_scenario(name))


def scenario_dict(name: str) -> dict:
    return tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())


# --------------------------------------------------------------------------- thrusters

def test_thesis_effectiveness_matrix_eqs_34_37():
    geo = thruster_geometry(load_params("thesis"))
    assert np.allclose(geo.B4, A_THESIS, rtol=0, atol=1e-12)
    assert np.allclose(geo.B[[0, 1, 2, 5]], A_THESIS, rtol=0, atol=1e-12)
    # Eq. 28: thrust lines through C, so r_i x d_i = 0 and there is no roll / pitch moment.
    assert np.allclose(np.cross(geo.positions_m, geo.directions), 0.0, atol=1e-15)
    assert np.allclose(geo.B[3:5], 0.0, atol=1e-15)
    # Eqs. 20-27: d_i as printed, r_i = -r d_i.
    d = np.array([[0.5, 0.5, S45], [0.5, -0.5, S45], [-0.5, -0.5, S45], [-0.5, 0.5, S45]])
    assert np.allclose(geo.directions, d, atol=1e-12)
    assert np.allclose(geo.positions_m, -0.15 * d, atol=1e-12)


def test_physical_cant_gives_pure_yaw_from_paired_thrusters():
    B = thruster_geometry(load_params("physical")).B
    equal = B @ np.full(4, 10.0)
    assert abs(equal[0]) < 1e-12 and abs(equal[1]) < 1e-12  # no horizontal force
    assert abs(equal[5]) < 1e-12  # no yaw moment
    assert equal[2] > 0.0  # pushes down
    yaw = B @ np.array([20.0, 10.0, 20.0, 10.0])  # T1, T3 > T2, T4
    assert yaw[5] > 0.0
    assert abs(yaw[0]) < 1e-12 and abs(yaw[1]) < 1e-12
    assert (B @ np.array([10.0, 20.0, 10.0, 20.0]))[5] < 0.0


@pytest.mark.parametrize("preset", ["thesis", "physical"])
@pytest.mark.parametrize("cant_deg", [-12.0, 10.0])
def test_nozzle_cant_turns_the_thrust_line_to_add_to_the_reaction_torque(preset, cant_deg):
    """A cant gamma tilts each thrust line by gamma about its radial line, towards the
    tangent: d_i . d0_i = cos(gamma), no radial component, unit length. Its lever arm
    R cos(el) sin(gamma) about z adds to the propeller's reaction torque with the spin's sign:
    N_i = s_i (R cos(el) sin(gamma) + k_m a_z) with a_z = cos(gamma) sin(el) along a canted
    shaft, 1 for the thesis's body-z axis (eq. 37). Equal thrusts still give no horizontal
    force or yaw."""
    params = load_params(preset, {"thrusters": {"cant_deg": cant_deg}})
    t = params.thrusters
    geo = thruster_geometry(params)
    el, gamma, R = math.radians(t.elevation_deg), math.radians(cant_deg), params.hull.radius_m
    az = np.radians(t.azimuth_deg)
    d0 = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                          np.full(4, math.sin(el))])
    assert np.allclose(np.linalg.norm(geo.directions, axis=1), 1.0, atol=1e-12)
    assert np.allclose(np.sum(geo.directions * d0, axis=1), math.cos(gamma), atol=1e-12)
    assert np.allclose(geo.positions_m, -R * d0, atol=1e-12)
    a_z = math.cos(gamma) * math.sin(el) if t.reaction_axis == "thrust" else 1.0
    expected = np.asarray(t.spin) * (R * math.cos(el) * math.sin(gamma)
                                     + t.reaction_torque_m * a_z)
    assert np.allclose(geo.B[5], expected, atol=1e-12)
    equal = geo.B @ np.full(4, 10.0)
    assert np.allclose(equal[[0, 1, 5]], 0.0, atol=1e-12)


# --------------------------------------------------------------------------- restoring

def fossen_g(W, B, rg, rb, phi, theta):
    """Fossen 2021 eq. 4.6, written out."""
    xg, yg, zg = rg
    xb, yb, zb = rb
    sphi, cphi, sth, cth = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(yg * W - yb * B) * cth * cphi + (zg * W - zb * B) * cth * sphi,
        (zg * W - zb * B) * sth + (xg * W - xb * B) * cth * cphi,
        -(xg * W - xb * B) * cth * sphi - (yg * W - yb * B) * sth,
    ])


offset = st.floats(-0.08, 0.08, allow_nan=False)  # |r_g| < 0.14 m: inside the hull


@PROPERTY
@given(phi=angle, theta=angle, psi=angle, z=depth,
       rg=st.tuples(offset, offset, offset), rb=st.tuples(offset, offset, offset),
       rho=st.floats(900.0, 1100.0))
def test_restoring_force_equals_fossen_eq_4_6(phi, theta, psi, z, rg, rb, rho):
    params = load_params("thesis", {"mass": {"cg_m": list(rg)},
                                    "hydrostatics": {"cb_m": list(rb), "rho_kg_m3": rho,
                                                     "surface": "stop"}})
    W = params.mass.dry_mass_kg * G
    B = rho * G * params.hydrostatics.displaced_volume_m3
    g = np.asarray(restoring_force(params, ca.DM([0.3, -0.2, z, phi, theta, psi]))).ravel()
    expected = fossen_g(W, B, rg, rb, phi, theta)
    # Same trigonometry in a different order: round-off ~1e-14 of B = 140 N.
    assert np.allclose(g, expected, rtol=1e-9, atol=1e-9 * B)


@pytest.mark.parametrize("z", [-0.2, -0.15, -0.1, -0.03, 0.0, 0.05, 0.12, 0.15, 0.3])
def test_waterline_buoyancy_is_the_submerged_volume_of_the_sphere(z):
    """``surface = "waterline"`` (physical preset): buoyancy rho g V_sub with V_sub the part
    of the sphere below z = 0, here the integral of the cross-sections pi (R^2 - s^2) over
    the submerged heights s (centre at depth z: s from max(-z, -R) to R); level attitude,
    so the heave row of g(eta) is B V_sub / V - W."""
    from scipy.integrate import quad

    params = load_params("physical")
    assert params.hydrostatics.surface == "waterline"
    R = params.hull.radius_m
    lower = max(-z, -R)
    v_sub = quad(lambda s: math.pi * (R * R - s * s), lower, R)[0] if lower < R else 0.0
    fraction = v_sub / (4.0 / 3.0 * math.pi * R**3)
    g = np.asarray(restoring_force(params, ca.DM([0.0, 0.0, z, 0.0, 0.0, 0.0]))).ravel()
    assert g[2] == pytest.approx(params.buoyancy_n * fraction - params.weight_n, abs=1e-9)


def test_thesis_eq12_buoyancy_moment_has_spurious_yaw():
    # Erratum 4: eq. 12 gives rho g V r cos(theta) cos(phi) about z at zero angles.
    eta = ca.DM([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
    eq12 = load_params("thesis", {"hydrostatics": {"buoyancy_moment": "thesis_eq12"}})
    b = 997.0 * G * eq12.hydrostatics.displaced_volume_m3
    g12 = np.asarray(restoring_force(eq12, eta)).ravel()
    assert abs(g12[5]) == pytest.approx(b * 0.15, rel=1e-9)  # 20.7 N m
    cross = np.asarray(restoring_force(load_params("thesis"), eta)).ravel()
    assert np.allclose(cross[3:], 0.0, atol=1e-12)
    # And the model then spins up in yaw from rest without thrust.
    x0 = np.zeros(12)
    x0[2] = 1.0
    r_dot = float(dynamics(eq12, 6)(x0, np.zeros(4))[11])
    assert abs(r_dot) > 100.0  # 20.7 N m / 0.051 kg m^2 = 406 rad/s^2
    assert abs(float(dynamics(load_params("thesis"), 6)(x0, np.zeros(4))[11])) < 1e-12


# --------------------------------------------------------------------------- kinematics

def thesis_eq7(phi, theta, psi):
    """The earth-to-body matrix printed in thesis eq. 7."""
    cf, sf, ct, st_, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta),
                               math.sin(theta), math.cos(psi), math.sin(psi))
    return np.array([
        [cp * ct, sp * ct, -st_],
        [cp * st_ * sf - sp * cf, sp * st_ * sf + cp * cf, ct * sf],
        [cp * st_ * cf + sp * sf, sp * st_ * cf - cp * sf, ct * cf],
    ])


def fossen_T(phi, theta):
    """Fossen 2021 eq. 2.41."""
    sf, cf, ct, tt = math.sin(phi), math.cos(phi), math.cos(theta), math.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def euler_zyx(R):
    return np.array([math.atan2(R[2, 1], R[2, 2]), -math.asin(R[2, 0]),
                     math.atan2(R[1, 0], R[0, 0])])


def so3_exp(w):
    """Rodrigues' formula for exp(S(w))."""
    th = np.linalg.norm(w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th < 1e-15:
        return np.eye(3) + K
    return np.eye(3) + math.sin(th) / th * K + (1.0 - math.cos(th)) / th**2 * K @ K


@PROPERTY
@given(phi=angle, theta=pitch, psi=angle)
def test_rotation_matrix_orthonormal_and_transpose_of_eq7(phi, theta, psi):
    R = np.asarray(rotation_matrix(phi, theta, psi))
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(R.T, thesis_eq7(phi, theta, psi), atol=1e-12)
    assert np.allclose(euler_zyx(R), [phi, theta, psi], atol=1e-9)


@PROPERTY
@given(phi=angle, theta=st.floats(-1.2, 1.2), psi=angle,
       w=st.tuples(rate, rate, rate))
def test_euler_rate_matrix_matches_finite_differences(phi, theta, psi, w):
    w = np.array(w)
    T = np.asarray(euler_rate_matrix(phi, theta))
    assert np.allclose(T, fossen_T(phi, theta), atol=1e-12)
    # A body turning at constant body rates w: R(t) = R(0) exp(S(w) t); central differences
    # of its ZYX angles (h = 1e-6 s: truncation ~1e-12, round-off ~1e-10).
    R0 = np.asarray(rotation_matrix(phi, theta, psi))
    h = 1e-6
    plus = euler_zyx(R0 @ so3_exp(w * h))
    minus = euler_zyx(R0 @ so3_exp(-w * h))
    diff = (plus - minus + math.pi) % (2 * math.pi) - math.pi  # angle wrap
    assert np.allclose(diff / (2 * h), T @ w, atol=1e-6 * (1.0 + np.abs(T @ w).max()))


# --------------------------------------------------------------------------- energy

def independent_dissipation(params, nu):
    """nu^T D(nu) nu from thesis eqs. 15-16 (isotropic quadratic drag, k |v| v along the
    velocity vector) plus the preset's linear damping."""
    h, d, r = params.hydrostatics, params.drag, params.hull.radius_m
    k_f = 0.5 * h.rho_kg_m3 * d.force_coefficient * d.force_area_m2
    k_m = 0.5 * h.rho_kg_m3 * d.moment_coefficient * r**3 * d.moment_area_m2
    v, w = nu[:3], nu[3:]
    force = k_f * np.linalg.norm(v) ** 3 if d.law == "quadratic" else k_f * np.sum(v**2)
    return force + k_m * np.linalg.norm(w) ** 3 + np.sum(np.asarray(d.linear_damping) * nu**2)


@pytest.mark.parametrize("preset", ["thesis", "physical"])
@PROPERTY
@given(eta=st.tuples(speed, speed, depth, angle, pitch, angle),
       nu=st.tuples(speed, speed, speed, rate, rate, rate))
def test_kinetic_energy_never_increases(preset, eta, nu):
    params = neutral_params(preset)
    assert params.net_buoyancy_n == pytest.approx(0.0, abs=1e-9)
    nu = np.array(nu)
    x_dot = np.asarray(f6_of(preset, True)(np.r_[eta, nu], np.zeros(4))).ravel()
    ke_dot = nu @ params.M @ x_dot[6:]
    # C(nu) is skew-symmetric, so d/dt KE = -nu^T D nu <= 0 exactly (Fossen 2021 §8.1).
    scale = 1.0 + independent_dissipation(params, nu)
    assert ke_dot <= 1e-9 * scale
    # rel 1e-7: the model's drag uses |v| ~ sqrt(v.v + eps^2) - eps with eps = 1e-9 m/s (a
    # NaN-free derivative at rest), which is off by k eps |v|^2, ~1e-9 relative here.
    assert ke_dot == pytest.approx(-independent_dissipation(params, nu), rel=1e-7, abs=1e-9)


@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_kinetic_energy_non_increasing_along_trajectory(preset):
    raw = {
        "name": "coast", "preset": preset, "duration": 10.0,
        "params": neutral_overrides(preset),
        "initial": {"pose": [0.0, 0.0, 5.0, 20.0], "attitude": [5.0, -5.0],
                    "velocity": [0.6, -0.4, 0.3, *np.degrees([0.8, -0.6, 1.5])]},
        "reference": {"kind": "thrust", "value": ["off"] * 4},
    }
    scenario = scenario_from_dict(raw)
    params = scenario.vehicle_params()
    result = simulate(scenario)
    nu = result.x[:, 6:12]
    ke = 0.5 * np.einsum("ki,ij,kj->k", nu, params.M, nu)
    assert np.all(np.isfinite(ke))
    # RK4 of a dissipative system: each 10 ms sample must not gain energy beyond round-off.
    assert np.all(np.diff(ke) <= 1e-9 * ke[:-1])
    assert ke[-1] < 0.5 * ke[0]  # and it does dissipate
    assert np.all(result.x[:, 2] > 0.5)  # stayed submerged: no surface force involved


# --------------------------------------------------------------------------- static stability

@pytest.mark.parametrize("name, column", [("static-roll", 3), ("static-pitch", 4)])
def test_roll_and_pitch_return_within_2_s(name, column):
    res = run(name)
    angle_deg = np.degrees(res.x[:, column])
    assert angle_deg[0] == pytest.approx(10.0)
    assert np.all(np.abs(angle_deg[res.t >= 2.0]) < 1.0)  # thesis ch. III C: "within 2 s"


def test_yaw_is_neutrally_stable():
    res = run("static-yaw")
    assert np.all(np.abs(np.degrees(res.x[:, 5]) - 10.0) < 0.01)


@pytest.mark.parametrize("name", ["static-roll", "static-pitch", "static-yaw"])
def test_vehicle_rises_and_stays_at_surface(name):
    res = run(name)
    z, w = res.x[:, 2], res.x[:, 8]
    assert np.all(np.isfinite(res.x))
    assert abs(z[-1]) < 0.02
    # The stop spring overshoots by (B - W) / k = 120 N / 20000 N/m = 6 mm.
    assert np.all(z >= -0.02)
    surfaced = np.nonzero(z <= 0.0)[0][0]
    assert res.t[surfaced] < res.t[-1] - 1.0
    assert np.all(np.abs(w[res.t >= res.t[-1] - 1.0]) < 1e-3)


@pytest.mark.parametrize("name", ["static-roll", "static-pitch"])
def test_rising_sphere_does_not_drift_sideways(name):
    res = run(name)
    assert np.max(np.abs(res.x[:, 0:2])) < 1e-3


# --------------------------------------------------------------------------- open loop (ch. III E)

def thesis_levels_1026():
    """'On 100%' and 'On depth hold' (= T_decrease) from eqs. 29-31 at rho = 1026."""
    b = 1026.0 * G * (4.0 / 3.0 * math.pi * 0.15**3)
    hold = 1.1928 * b / 4.0
    return T_FWD, hold - (T_FWD - hold)


def pulse_thrust(name):
    full, dec = thesis_levels_1026()
    levels = {"full": full, "balance": dec}
    return np.array([levels[v] for v in scenario_dict(name)["reference"]["value"]])


def drift_bound_10s(params):
    """|z - 1| bound over a 10 s pulse from the 1.1928 gain's heave imbalance."""
    full, dec = thesis_levels_1026()
    W = params.mass.dry_mass_kg * G
    B = 1026.0 * G * params.hydrostatics.displaced_volume_m3
    imbalance = (B - W) - S45 * (2 * full + 2 * dec)  # 0.029 N upwards
    w_drift = math.sqrt(abs(imbalance) / params.force_drag_gain)  # quadratic drag: 2 cm/s
    return 1.2 * w_drift * 10.0  # 10 s at the terminal drift speed, + 20 %


# name: (moving column, sign, columns that must stay put)
OPEN_LOOP = {
    "ol-surge-pos": (0, +1, (1, 5)),
    "ol-surge-neg": (0, -1, (1, 5)),
    "ol-sway-pos": (1, +1, (0, 5)),
    "ol-sway-neg": (1, -1, (0, 5)),
    "ol-yaw-pos": (5, +1, (0, 1)),
    "ol-yaw-neg": (5, -1, (0, 1)),
}


@pytest.mark.parametrize("name", sorted(OPEN_LOOP))
def test_open_loop_translation_and_rotation_directions(name):
    res = run(name)
    column, sign, fixed = OPEN_LOOP[name]
    pulse = res.t <= 10.0
    moved = res.x[pulse, column]
    assert sign * moved[-1] > 1.0  # metres or radians
    assert np.all(sign * np.diff(moved) >= 0.0)
    for c in fixed:
        assert np.max(np.abs(res.x[pulse, c])) < 1e-6
    assert np.max(np.abs(res.x[pulse, 3:5])) < 1e-6  # no roll or pitch either
    # Depth: the 1.1928 gain leaves a small upward imbalance (about 2 cm/s drift).
    params = load_scenario(name).vehicle_params()
    bound = drift_bound_10s(params)
    assert 0.1 < bound < 0.3
    assert np.max(np.abs(res.x[pulse, 2] - 1.0)) < bound


def test_open_loop_heave_dives():
    res = run("ol-heave")
    pulse = res.t <= 10.0
    z = res.x[pulse, 2]
    assert np.all(np.diff(z) >= 0.0) and z[-1] > 5.0
    assert np.max(np.abs(res.x[pulse][:, [0, 1, 3, 4, 5]])) < 1e-6


@pytest.mark.parametrize("name", ["ol-surge-pos", "ol-surge-neg", "ol-sway-pos", "ol-sway-neg"])
def test_steady_translation_speed_quadratic_drag(name):
    res = run(name)
    T = pulse_thrust(name)
    params = load_scenario(name).vehicle_params()
    k_f = 0.5 * 1026.0 * 0.5 * 4.0 * math.pi * 0.15**2  # eq. 15 with CdF 0.5, A = 4 pi r^2
    assert params.force_drag_gain == pytest.approx(k_f, rel=1e-6)
    force = A_THESIS[:2] @ T  # 21.5 N along the moving axis, 0 on the other
    k = np.searchsorted(res.t, 9.9)  # steady (time constant ~30 ms) and still in the pulse
    velocity = res.x[k, 6:8]
    expected = np.sign(force) * np.sqrt(np.abs(force) / k_f)  # 0.545 m/s
    axis = int(np.argmax(np.abs(force)))
    assert velocity[axis] == pytest.approx(expected[axis], rel=0.01)
    assert abs(velocity[1 - axis]) < 1e-6


@pytest.mark.parametrize("name", ["ol-yaw-pos", "ol-yaw-neg"])
def test_steady_yaw_rate(name):
    res = run(name)
    T = pulse_thrust(name)
    params = load_scenario(name).vehicle_params()
    k_m = 0.5 * 1026.0 * 10.0 * 0.15**3 * 4.0 * math.pi * 0.15**2  # eq. 16, CdM 10
    assert params.moment_drag_gain == pytest.approx(k_m, rel=1e-6)
    moment = 0.1 * ((T[0] + T[2]) - (T[1] + T[3]))  # eq. 37: 4.31 N m
    k = np.searchsorted(res.t, 9.9)
    expected = math.copysign(math.sqrt(abs(moment) / k_m), moment)  # 0.938 rad/s
    assert res.x[k, 11] == pytest.approx(expected, rel=0.01)


def test_linear_drag_option_erratum_5():
    raw = scenario_dict("ol-surge-pos")
    raw["params"]["drag"] = {"law": "linear"}
    res = simulate(scenario_from_dict(raw))
    T = pulse_thrust("ol-surge-pos")
    force = 0.5 * (T[0] + T[1]) - 0.5 * (T[2] + T[3])
    k_f = 0.5 * 1026.0 * 0.5 * 4.0 * math.pi * 0.15**2  # now in N s/m
    k = np.searchsorted(res.t, 9.9)
    assert res.x[k, 6] == pytest.approx(force / k_f, rel=0.01)  # 0.297 m/s
    # Erratum 5: with linear drag the most surge force at hover cannot reach 0.5 m/s,
    # with quadratic drag it can.
    assert force / k_f < 0.5 < math.sqrt(force / k_f)


# --------------------------------------------------------------------------- current

@pytest.mark.parametrize("preset, t_end", [("thesis", 60.0), ("physical", 150.0)])
def test_vehicle_drifts_with_the_current(preset, t_end):
    params = neutral_params(preset)
    f = dynamics(params, 6, current=True)
    v_c = np.array([0.3, -0.2, 0.05])
    zero = np.zeros(4)

    def rhs(_t, x):
        return np.asarray(f(x, zero, v_c)).ravel()

    x0 = np.zeros(12)
    x0[2], x0[5] = 5.0, math.radians(30.0)
    a0 = rhs(0.0, x0)[6:9]
    R0 = rotation_matrix(0.0, 0.0, x0[5])
    assert float((np.asarray(R0) @ a0) @ v_c) > 0.0  # accelerates towards the current
    t_eval = np.linspace(0.0, t_end, 301)
    sol = solve_ivp(rhs, (0.0, t_end), x0, method="LSODA", t_eval=t_eval,
                    rtol=1e-10, atol=1e-12)
    assert sol.success
    ground = []
    for x in sol.y.T:
        R = np.asarray(rotation_matrix(x[3], x[4], x[5]))
        ground.append(R @ x[6:9])
    error = np.linalg.norm(np.array(ground) - v_c, axis=1)
    assert np.all(np.diff(error) <= 1e-9)  # closes on the current monotonically
    # Quadratic drag closes as 1/t (thesis: m / (k t) = 5e-4 m/s at 60 s); linear damping
    # of the physical preset exponentially (tau = 21.7 kg / 2 N s/m = 11 s).
    assert error[-1] < 1e-3
    assert np.max(np.abs(sol.y[3:5])) < 1e-9 and np.max(np.abs(sol.y[9:12])) < 1e-9


def test_a_turning_vehicle_carried_by_the_current_keeps_the_currents_velocity():
    """Galilean invariance (Fossen 2021 sec. 10.3): a neutral vehicle at rest in the water,
    i.e. moving with a constant current over ground, feels no force from it however it
    turns: nu_r = [0; omega], so drag and added-mass Coriolis on the linear axes vanish and
    (M_RB + M_A) nu1_dot = M_RB nu_c_dot + M_A nu_c_dot, nu_c_dot = -omega x R^T v_c. Its
    ground velocity R nu1 stays v_c while it yaws. The physical preset has added mass, so
    the M_A nu_c_dot term is what keeps it there (0 for a vehicle that does not turn)."""
    params = neutral_params("physical")
    assert np.diag(params.M_A)[0] > 1.0
    f = dynamics(params, 6, current=True)
    v_c = np.array([0.3, -0.2, 0.05])
    x0 = np.zeros(12)
    x0[2], x0[5], x0[11] = 5.0, 0.3, 1.0           # yawing at 1 rad/s
    x0[6:9] = np.asarray(rotation_matrix(0.0, 0.0, x0[5])).T @ v_c
    sol = solve_ivp(lambda _t, x: np.asarray(f(x, np.zeros(4), v_c)).ravel(), (0.0, 5.0), x0,
                    method="LSODA", t_eval=np.linspace(0.0, 5.0, 101), rtol=1e-10, atol=1e-12)
    assert sol.success
    ground = np.array([np.asarray(rotation_matrix(*x[3:6])) @ x[6:9] for x in sol.y.T])
    assert np.abs(ground - v_c).max() < 1e-8
    assert abs(sol.y[5, -1] - x0[5]) > 0.1          # it did turn (drag stops it at ~9 deg)


# --------------------------------------------------------------------------- 4-DOF model

@PROPERTY
@given(x4=st.tuples(speed, speed, depth, angle, speed, speed, speed, rate),
       T=st.tuples(*[st.floats(-17.8, 53.2)] * 4))
def test_4dof_equals_6dof_rows_when_level(x4, T):
    params = load_params("thesis")
    x4 = np.array(x4)
    x6 = np.zeros(12)
    x6[DOF4_ROWS] = x4
    f4, f6 = _f4f6()
    d4 = np.asarray(f4(x4, T)).ravel()
    d6 = np.asarray(f6(x6, T)).ravel()
    assert params.mass.cg_m == (0.0, 0.0, 0.0)
    assert np.allclose(d4, d6[DOF4_ROWS], rtol=1e-12, atol=1e-10)


@lru_cache(maxsize=1)
def _f4f6():
    params = load_params("thesis")
    return dynamics(params, 4), dynamics(params, 6)
