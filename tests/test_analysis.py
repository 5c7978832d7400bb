"""Trim, linearisation, controllability, observability and authority (issue 3)."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from wievle_ocp.models import dynamics, load_params
from wievle_ocp.models.analysis import controllability, gramian, imu_output_matrix, observability
from wievle_ocp.models.authority import attainable_wrench, steady_speed, yaw_authority_sweep
from wievle_ocp.models.linearise import linearise
from wievle_ocp.models.trim import TrimError, trim

SIN45 = math.sin(math.radians(45.0))


def _lin(params, dof):
    point = trim(params, 5.0)
    return linearise(params, point.x, point.thrust, dof)


@pytest.fixture(scope="module")
def thesis():
    return load_params("thesis")


@pytest.fixture(scope="module")
def physical():
    return load_params("physical")


def test_hover_trim_equals_analytic_value(thesis):
    # (B - W) / (4 sin 45 deg) per thruster, from rho g V and m g written out here.
    B = 997.0 * 9.81 * (4.0 / 3.0) * math.pi * 0.15**3
    W = 2.26796 * 9.81
    point = trim(thesis, 5.0).require()
    assert point.feasible
    np.testing.assert_allclose(point.thrust, (B - W) / (4 * SIN45), atol=1e-6)
    np.testing.assert_allclose(point.x[3:5], 0.0, atol=1e-9)


def test_steady_surge_trim_balances_quadratic_drag(thesis):
    point = trim(thesis, 5.0, (0.5, 0.0, 0.0, 0.0)).require()
    # Surge row of eqs. 34: 0.5 (T1 + T2) - 0.5 (T3 + T4) = 0.5 rho CdF A_s u^2.
    surge = 0.5 * (point.thrust[0] + point.thrust[1]) - 0.5 * (point.thrust[2] + point.thrust[3])
    drag = 0.5 * 997.0 * 0.5 * 4 * math.pi * 0.15**2 * 0.5**2
    assert surge == pytest.approx(drag, rel=1e-6)


def test_unattainable_trim_is_reported_not_returned(thesis):
    point = trim(thesis, 5.0, (1.5, 0.0, 0.0, 0.0))
    assert not point.feasible
    assert "no trim" in point.message and "unbalanced" in point.message
    assert point.at_limit.any()
    with pytest.raises(TrimError, match="no trim"):
        point.require()
    # The best attempt stays inside the limits.
    assert point.thrust.max() <= thesis.thrusters.t_fwd_n + 1e-9
    assert point.thrust.min() >= thesis.thrusters.t_rev_n - 1e-9


def test_trim_rejects_bad_requests(thesis):
    with pytest.raises(ValueError, match="depth_m"):
        trim(thesis, -1.0)
    with pytest.raises(ValueError, match="velocity"):
        trim(thesis, 5.0, (float("nan"), 0, 0, 0))


@pytest.mark.parametrize("preset", ["thesis", "physical"])
@pytest.mark.parametrize("dof", [6, 4])
def test_linearisation_matches_central_differences(preset, dof):
    params = load_params(preset)
    point = trim(params, 5.0, (0.3, -0.2, 0.1, 0.2))
    rng = np.random.default_rng(1)
    x_full = point.x + 0.01 * rng.standard_normal(12)  # off the trim, too
    lin_off = linearise(params, x_full, point.thrust, dof)
    f = dynamics(params, dof)
    x0, u0 = lin_off.x0, lin_off.u0
    h = 1e-6
    A_fd = np.column_stack([
        (np.asarray(f(x0 + h * e, u0)) - np.asarray(f(x0 - h * e, u0))).ravel() / (2 * h)
        for e in np.eye(lin_off.n_states)])
    B_fd = np.column_stack([
        (np.asarray(f(x0, u0 + h * e)) - np.asarray(f(x0, u0 - h * e))).ravel() / (2 * h)
        for e in np.eye(4)])
    # Central differences are accurate to ~h^2 * f''' + eps/h ~ 1e-8 relative here.
    np.testing.assert_allclose(lin_off.A, A_fd, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(lin_off.B, B_fd, rtol=1e-5, atol=1e-6)


def test_discretised_model_matches_short_simulation(thesis):
    lin = _lin(thesis, 6)
    dt = 0.02
    Ad, Bd = lin.discretise(dt)
    dx0 = np.zeros(12)
    dx0[3] = math.radians(2.0)  # small roll
    dx0[6] = 0.05
    du = np.array([1.0, -0.5, 0.3, 0.0])
    # Integrate the continuous linear model with CVODES and compare after 10 steps.
    x = ca.MX.sym("x", 12)
    ode = {"x": x, "ode": ca.DM(lin.A) @ x + ca.DM(lin.B) @ ca.DM(du)}
    sim = ca.integrator("lin", "cvodes", ode, 0.0, 10 * dt, {"reltol": 1e-12, "abstol": 1e-12})
    x_cont = np.asarray(sim(x0=dx0)["xf"]).ravel()
    x_disc = dx0.copy()
    for _ in range(10):
        x_disc = Ad @ x_disc + Bd @ du
    np.testing.assert_allclose(x_disc, x_cont, atol=1e-9)
    ss = lin.to_statespace()
    assert ss.nstates == 12 and ss.ninputs == 4


def test_thesis_6dof_rank_8_roll_pitch_uncontrollable_and_stable(thesis):
    rep = controllability(_lin(thesis, 6))
    assert rep.n_states == 12 and rep.rank == 8
    assert sorted(rep.uncontrollable_states()) == ["p", "phi", "q", "theta"]
    unc = rep.uncontrollable_modes
    assert sum(m.uncontrollable_dim for m in unc) == 4
    assert all("roll" in m.label or "pitch" in m.label for m in unc)
    assert all(m.stability != "unstable" for m in unc)
    assert rep.stabilisable
    # Honest about the linearisation: eq. 16 drag is quadratic, so the pendulum is undamped
    # at hover (sqrt(rho g V r / I) = 20.16 rad/s) and not strictly stabilisable.
    omega = math.sqrt(997.0 * 9.81 * (4 / 3) * math.pi * 0.15**3 * 0.15 / (2.26796 * 0.15**2))
    assert {round(abs(m.eigenvalue.imag), 2) for m in unc} == {round(omega, 2)}
    assert not rep.strictly_stabilisable


def test_thesis_4dof_fully_controllable(thesis):
    rep = controllability(_lin(thesis, 4))
    assert rep.rank == 8 and rep.n_states == 8 and not rep.uncontrollable_modes


def test_yaw_uncontrollable_without_reaction_torque_or_cant(thesis):
    params = load_params("thesis", {"thrusters": {"reaction_torque_m": 0.0, "cant_deg": 0.0}})
    rep = controllability(_lin(params, 4))
    assert rep.rank == 6
    assert sorted(rep.uncontrollable_states()) == ["psi", "r"]
    assert any("yaw" in m.label for m in rep.uncontrollable_modes)
    assert attainable_wrench(params, trim(params, 5.0)).alone["yaw_nm"] == pytest.approx(0.0,
                                                                                       abs=1e-9)


def test_yaw_sweep_finds_controllability_boundary(thesis):
    sweep = yaw_authority_sweep(thesis, np.array([0.0, 0.05, 0.1]), np.array([0.0, 10.0]))
    assert not sweep.yaw_controllable[0, 0]
    assert sweep.yaw_controllable[1:, :].all() and sweep.yaw_controllable[:, 1].all()
    # With body-z reaction torque and no cant the yaw moment is 2 k_m (T_FWD - trim) x 2.
    trim_t = trim(thesis, 5.0).thrust[0]
    assert sweep.yaw_moment_nm[2, 0] == pytest.approx(0.1 * 4 * (53.2030 - trim_t), rel=1e-6)


def test_attainable_surge_at_hover_matches_eqs_30_31():
    params = load_params("thesis", {"hydrostatics": {"rho_kg_m3": 1026.0}})
    wrench = attainable_wrench(params, trim(params, 5.0))
    # Eqs. 30-31: 2 thrusters up by T_increase, 2 down by it: surge = 2 x 10.7717 N.
    assert wrench.alone["surge"] == pytest.approx(21.5, abs=0.1)
    assert wrench.alone["sway"] == pytest.approx(wrench.alone["surge"], rel=1e-6)


def test_attainable_wrench_and_speeds_at_default_density(thesis):
    point = trim(thesis, 5.0)
    w = attainable_wrench(thesis, point)
    trim_t = point.thrust[0]
    assert w.alone["surge"] == pytest.approx(2 * (53.2030 - trim_t), rel=1e-6)
    assert w.alone["heave_down"] == pytest.approx(4 * SIN45 * (53.2030 - trim_t), rel=1e-6)
    assert w.alone["heave_up"] == pytest.approx(4 * SIN45 * (trim_t + 17.8487), rel=1e-6)
    k = thesis.force_drag_gain
    assert w.steady_speed["surge"] == pytest.approx(math.sqrt(w.alone["surge"] / k), rel=1e-9)
    assert steady_speed(2.0, 3.0, 5.0) == pytest.approx(1.0)  # 2 v^2 + 3 v = 5 at v = 1
    assert w.vertices.shape == (16, 4)


def _unit_rows(*states):
    """Output rows of sensors that measure 6-DOF states directly (by name)."""
    names = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
    return np.eye(12)[[names.index(s) for s in states]]


def test_observability_without_gps_loses_horizontal_position(thesis):
    lin = _lin(thesis, 6)
    imu = imu_output_matrix(thesis, lin)
    depth, compass, dvl, gps = (_unit_rows("z"), _unit_rows("psi"), _unit_rows("u", "v", "w"),
                                _unit_rows("x", "y"))
    base = observability(lin, {"imu": imu, "depth": depth, "compass": compass})
    with_dvl = observability(lin, {"imu": imu, "depth": depth, "compass": compass, "dvl": dvl})
    with_gps = observability(lin, {"imu": imu, "depth": depth, "compass": compass, "dvl": dvl,
                                   "gps": gps})
    assert {"x", "y"} <= set(base.unobservable_states)
    assert set(with_dvl.unobservable_states) == {"x", "y"}
    assert with_gps.rank == 12 and not with_gps.unobservable_states
    assert (base.n_outputs, with_gps.n_outputs) == (8, 13)
    # the IMU alone: gyro and accelerometer see the rates and the tilt (through gravity),
    # never the position or the heading
    alone = observability(lin, {"imu": imu})
    assert {"x", "y", "z", "psi"} <= set(alone.unobservable_states)
    assert not {"phi", "theta", "p", "q", "r"} & set(alone.unobservable_states)
    with pytest.raises(ValueError, match="sonar"):
        observability(lin, {"imu": imu, "sonar": np.ones(11)})


def test_observability_suites_are_the_navigation_filters_suites():
    """One definition of the suite names: wievle_ocp.estimation.sensors.SUITES. Each suite appears
    underwater (its aiding sensors but the GPS, with the IMU) and at the surface (all)."""
    from wievle_ocp.estimation.sensors import SUITES
    from wievle_ocp.studies.controllability import SUITE_WITHOUT_GPS, observability_suites

    suites = observability_suites()
    assert len(suites) == 2 * len(SUITES)
    for name, aiding in SUITES.items():
        assert set(suites[f"{name} at the surface"]) == {"imu", *aiding}
        assert set(suites[f"{name} underwater"]) == {"imu", *aiding} - {"gps"}
    assert suites[SUITE_WITHOUT_GPS] == ("imu", "depth", "compass", "dvl")


def test_gramian_energy_matches_double_integrator_formula(thesis):
    # At hover heave is a pure double integrator z'' = sin45 sum(T) / m (quadratic drag has
    # no linear term) and decoupled from the other axes in B B^T, so its Gramian block is
    # b^2 [[T^3/3, T^2/2], [T^2/2, T]] with b^2 = 4 sin45^2 / m^2; the least energy to
    # reach z = 1 m, w = 0 from rest is e_z^T W^-1 e_z.
    lin = _lin(thesis, 6)
    g = gramian(lin, 5.0)
    b2 = 4 * SIN45**2 / 2.26796**2
    W_zz, W_zw, W_ww = b2 * 5.0**3 / 3, b2 * 5.0**2 / 2, b2 * 5.0
    e_z = np.array([1.0, 0.0])
    W = np.array([[W_zz, W_zw], [W_zw, W_ww]])
    expected = e_z @ np.linalg.solve(W, e_z)
    assert g.unit_step_energy_n2s["z"] == pytest.approx(expected, rel=1e-6)
    assert math.isinf(g.unit_step_energy_n2s["phi"])


def test_report_cli_writes_json_with_documented_keys(tmp_path):
    from wievle_ocp.cli import main

    assert main(["report", "controllability", "--preset", "thesis", "--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "report.json").read_text())
    t = data["thesis"]
    assert t["dof6"]["n_states"] == 12 and t["dof6"]["controllable_rank"] == 8
    assert t["dof4"]["controllable_rank"] == 8
    assert len(t["dof6"]["uncontrollable_modes"]) == 2
    assert set(t["attainable_at_hover_n"]) == {"surge", "sway", "heave_down", "heave_up",
                                               "yaw_nm"}
    assert t["attainable_surge_vs_density_n"]["1026"] == pytest.approx(21.5, abs=0.1)
    for name in ("report.md", "poles.png", "gramian.png", "wrench_slices.png",
                 "yaw_sweep_thesis.png"):
        assert (tmp_path / name).stat().st_size > 0


# --------------------------------------------------------------------------- report text

@pytest.fixture(scope="module")
def thesis_analysis(thesis):
    from wievle_ocp.studies.controllability import analyse

    return analyse(thesis, 5.0)


def test_report_labels_the_gramian_rows_with_the_horizon_it_ran(thesis, thesis_analysis):
    from wievle_ocp.studies.controllability import analyse, to_markdown

    five = to_markdown({"thesis": thesis_analysis}, {})
    two = to_markdown({"thesis": analyse(thesis, 2.0)}, {})
    assert "Gramian condition number (5 s)" in five and "in z in 5 s" in five
    assert "Gramian condition number (2 s)" in two and "in z in 2 s" in two
    assert "5 s" not in two


def test_conclusion_says_4dof_controllable_only_when_its_rank_is_full(thesis_analysis):
    from wievle_ocp.studies.controllability import conclusion

    full = conclusion(thesis_analysis)
    assert "4-DOF (surge, sway, heave, yaw) model is fully controllable (rank 8 of 8)" in full
    # The same analysis with a 4-DOF rank of 7: yaw rate r outside the controllable subspace.
    dof4 = replace(thesis_analysis.dof4, rank=7, controllable_subspace=np.eye(8)[:, :7])
    deficient = conclusion(replace(thesis_analysis, dof4=dof4))
    assert "fully controllable (rank" not in deficient
    assert "NOT fully controllable: rank 7 of 8, r out of the thrusters' reach" in deficient


def test_conclusion_on_observability_follows_the_unobservable_states(thesis_analysis):
    from wievle_ocp.studies.controllability import SUITE_WITHOUT_GPS, conclusion

    assert "x, y are unobservable" in conclusion(thesis_analysis)
    obs = {**thesis_analysis.observability,
           SUITE_WITHOUT_GPS: {"rank": 12, "unobservable_states": []}}
    seen = conclusion(replace(thesis_analysis, observability=obs))
    assert "every state is observable" in seen and "drifts" not in seen
