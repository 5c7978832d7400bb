"""wievle excite + wievle identify: synthetic identification against known perturbed
parameters, end to end.

The experiment is designed by `wievle excite` on the nominal `physical` preset (as before a
pool test), flown as it is written (`excitation.toml` plus a `[params]` table: the
"real" vehicle) and identified from its CSV and its tlog with the `mems` IMU, depth and DVL
noise. Oracle: the perturbation applied to the `physical` preset (drag x 1.3, added mass
x 0.8, net buoyancy + 1 N through the displaced volume, thrust lag 80 ms), not the code
under test.
"""

from __future__ import annotations

import json
import tomllib
import warnings
from importlib.metadata import version
from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.linalg import expm

from wievle_ocp.cli import main
from wievle_ocp.identification.estimate import covariance
from wievle_ocp.identification.logs import read_log, segments
from wievle_ocp.identification.model import (
    SymbolicVehicle,
    parse_fit,
    rk4_step_function,
    sample_step_function,
    state_derivative,
    substeps,
)
from wievle_ocp.identification.tlog import write_tlog
from wievle_ocp.models import load_params
from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.models.dynamics import state_derivative as plant_derivative
from wievle_ocp.vehicle_logs import read_log as read_vehicle_log
from wievle_ocp.vehicle_logs.samples import on_attitude_grid

BASE = load_params("physical")
RHO_G = BASE.hydrostatics.rho_kg_m3 * BASE.hydrostatics.g_m_s2
TRUTH = {
    "drag.force_coefficient": 0.47 * 1.3,
    "mass.added_mass_kg[0]": 7.2524 * 0.8,
    "mass.added_mass_kg[1]": 7.2524 * 0.8,
    "mass.added_mass_kg[2]": 7.2524 * 0.8,
    "hydrostatics.displaced_volume_m3": 0.00226017 + 1.0 / RHO_G,
    "thrusters.lag_s": 0.08,
}
FIT = ["drag.force_coefficient", "mass.added_mass_kg", "hydrostatics.displaced_volume_m3",
       "thrusters.lag_s", "mass.added_inertia_kgm2[2]"]

PERTURBED = """
[params]
drag = {{ force_coefficient = {cd} }}
mass = {{ added_mass_kg = [{ma}, {ma}, {ma}] }}
hydrostatics = {{ displaced_volume_m3 = {vol} }}
thrusters = {{ lag_s = 0.08 }}
""".format(cd=TRUTH["drag.force_coefficient"], ma=TRUTH["mass.added_mass_kg[0]"],
           vol=TRUTH["hydrostatics.displaced_volume_m3"])
# A small design search (12 closed-loop candidates, ~7 s); `wievle excite` defaults to 48.
EXCITE = ["--preset", "physical", "--population", "6", "--generations", "1", "--seed", "0"]
# The depth-only run: what it fits, and the parameter it cannot see (no yaw motion at all:
# equal thrusts on the four thrusters, whose reaction torques cancel).
DEPTH_FIT = ["drag.force_coefficient", "mass.added_mass_kg[2]",
             "hydrostatics.displaced_volume_m3", "thrusters.lag_s", "drag.linear_damping[5]"]
YAW_DAMPING = "drag.linear_damping[5]"

SCENARIO = """
name = "{name}"
preset = "physical"
duration = 20.0
controller = "pid"
[params]
drag = {{ force_coefficient = {cd} }}
mass = {{ added_mass_kg = [{ma}, {ma}, {ma}] }}
hydrostatics = {{ displaced_volume_m3 = {vol} }}
thrusters = {{ lag_s = 0.08 }}
[initial]
pose = [0.0, 0.0, 3.0, 0.0]
[reference]
kind = "pose"
value = {first}
{steps}
"""


def _scenario(path: Path, name: str, first: list, steps: list[tuple[float, list]]) -> Path:
    text = SCENARIO.format(
        name=name, cd=TRUTH["drag.force_coefficient"], ma=TRUTH["mass.added_mass_kg[0]"],
        vol=TRUTH["hydrostatics.displaced_volume_m3"], first=first,
        steps="\n".join(f"[[reference.step]]\nat = {at}\nvalue = {v}" for at, v in steps))
    path.write_text(text)
    return path


def _fly_perturbed(design: Path, out: Path, tlog: Path | None = None) -> Path:
    """Fly `wievle excite`'s excitation.toml on the perturbed vehicle; its timeseries.csv."""
    truth = design.parent / "perturbed.toml"
    truth.write_text(design.read_text() + PERTURBED)
    argv = ["sim", str(truth), "--out", str(out)]
    assert main(argv + (["--tlog", str(tlog)] if tlog else [])) == 0
    return out / "timeseries.csv"


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The `wievle excite` experiment for FIT (x, y, z multisine under `pid`, 20 s, no yaw
    reference) flown on the perturbed plant with `wievle sim --tlog`, and a validation run
    of pose steps."""
    tmp = tmp_path_factory.mktemp("ident")
    assert main(["excite", *EXCITE, "--fit", *FIT, "--duration", "20", "--axes", "x", "y",
                 "z", "--out", str(tmp / "design")]) == 0
    csv = _fly_perturbed(tmp / "design" / "excitation.toml", tmp / "fit", tmp / "fit.tlog")
    val_sc = _scenario(tmp / "val.toml", "ident-val", [-1.5, 1.0, 3.5, 0.0],
                       [(8.0, [0.5, -1.0, 2.8, 0.0])])
    assert main(["sim", str(val_sc), "--out", str(tmp / "val")]) == 0
    return {"dir": tmp, "csv": csv, "tlog": tmp / "fit.tlog",
            "val": tmp / "val" / "timeseries.csv",
            "expected": tmp / "design" / "expected_ci.json"}


@pytest.fixture(scope="module")
def csv_report(runs: dict[str, Path]) -> dict:
    out = runs["dir"] / "id-csv"
    assert main(["identify", str(runs["csv"]), "--preset", "physical", "--fit", *FIT,
                 "--add-noise", "1", "--validate", str(runs["val"]), "--out", str(out)]) == 0
    return json.loads((out / "report.json").read_text())


def test_symbolic_model_equals_plant_model() -> None:
    """With no fitted symbols the identification model is wievle_ocp.models.dynamics, to
    rounding."""
    fit = parse_fit(BASE, ["drag.force_coefficient", "thrusters.lag_s"])
    theta = ca.SX.sym("theta", len(fit))
    s, u = ca.SX.sym("s", 14), ca.SX.sym("u", 4)
    f = ca.Function("f", [s, u, theta], [state_derivative(SymbolicVehicle(BASE, fit, theta),
                                                          s, u)])
    x, T = ca.SX.sym("x", 12), ca.SX.sym("T", 4)
    g = ca.Function("g", [x, T], [plant_derivative(BASE, x, T, ca.DM.zeros(3),
                                                   with_surface=False)])
    rng = np.random.default_rng(3)
    for _ in range(5):
        x0 = rng.normal(size=12) * 0.4
        x0[2] = 4.0
        thrust = rng.normal(size=4) * 15.0
        ours = np.asarray(f(np.r_[x0[2:], thrust], thrust, [0.47, 0.05])).ravel()
        np.testing.assert_allclose(ours[:10], np.asarray(g(x0, thrust)).ravel()[2:],
                                   atol=1e-12)


def _hover() -> tuple[np.ndarray, np.ndarray, ca.Function]:
    """The identification state at rest at 2 m with the thrusts that hold it there, and
    the model's right-hand side."""
    theta = ca.SX.sym("theta", 0)
    s, u = ca.SX.sym("s", 14), ca.SX.sym("u", 4)
    f = ca.Function("f", [s, u], [state_derivative(SymbolicVehicle(BASE, (), theta), s, u)])
    x = np.r_[2.0, np.zeros(13)]
    dnu = ca.Function("dnu", [s], [ca.jacobian(f(s, s[10:14])[4:10], s[10:14])])
    thrust = np.linalg.lstsq(np.asarray(dnu(x)), -np.asarray(f(x, np.zeros(4)))[4:10, 0],
                             rcond=None)[0]
    x[10:] = thrust
    assert np.abs(np.asarray(f(x, thrust))).max() < 1e-12     # an equilibrium
    return x, thrust, f


@pytest.mark.parametrize("h", [0.001, 0.01, 0.1, 0.2, 0.5, 1.0])
def test_one_sample_map_is_stable_at_every_log_rate(h: float) -> None:
    """The map of one log sample (RK4 sub-stepped, as identification integrates it) at
    1 kHz .. 1 Hz samples: at the hover equilibrium its Jacobian is the exact flow's,
    expm(A h) (A the model's Jacobian, whose eigenvalues have real parts <= 0), to 1e-4;
    its spectral radius is 1 from the depth and yaw integrators alone (A's two zero
    eigenvalues: depth and heading do not restore) and every other mode decays. The single
    RK4 step per sample this replaces has radius 5 at 0.2 s (R(h lambda) at the thrust
    lag's lambda = -1 / 0.05 s)."""
    x, thrust, f = _hover()
    theta = ca.SX.sym("theta", 0)
    veh = SymbolicVehicle(BASE, (), theta)
    step = sample_step_function(veh, 0, theta, substeps(h))
    s = ca.MX.sym("s", 14)
    jac = np.asarray(ca.Function("j", [s], [ca.jacobian(step(s, thrust, h, []), s)])(x))
    sx = ca.SX.sym("s", 14)
    a = np.asarray(ca.Function("a", [sx], [ca.jacobian(f(sx, thrust), sx)])(x))
    np.testing.assert_allclose(jac, expm(a * h), atol=1e-4)
    modulus = np.sort(np.abs(np.linalg.eigvals(jac)))
    assert modulus[-1] <= 1.0 + 1e-9 and modulus[-3] < 1.0, modulus
    if h == 0.2:
        rk4 = rk4_step_function(veh, 0, theta)
        one = np.asarray(ca.Function("o", [sx], [ca.jacobian(rk4(sx, thrust, h, []),
                                                             sx)])(x))
        assert np.abs(np.linalg.eigvals(one)).max() == pytest.approx(5.0, rel=1e-6)


def test_identifies_drag_from_2_hz_samples(runs: dict[str, Path]) -> None:
    """`wievle excite`'s experiment flown with its controller at 2 Hz (the PWM changes at
    the log's instants only, so the held samples are the input the plant had) on a plant
    whose drag is 1.3 x the preset's, thinned to 2 Hz samples by `wievle identify
    --log-rate 2` (every 50th of the 100 Hz run, 41 samples, each with the sensors' noise
    at 100 Hz): the drag within 10 % of the plant's and its 95 % interval around it."""
    scenario = runs["dir"] / "two-hz.toml"
    cd = TRUTH["drag.force_coefficient"]
    scenario.write_text((runs["dir"] / "design" / "excitation.toml").read_text()
                        + f"\n[rates]\ncontroller_hz = 2.0\n[params]\n"
                        f"drag = {{ force_coefficient = {cd} }}\n")
    assert main(["sim", str(scenario), "--out", str(runs["dir"] / "two-hz")]) == 0
    out = runs["dir"] / "id-two-hz"
    assert main(["identify", str(runs["dir"] / "two-hz" / "timeseries.csv"), "--preset",
                 "physical", "--fit", "drag.force_coefficient", "--add-noise", "4",
                 "--log-rate", "2", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["logs"][0]["samples"] == 41
    e = rep["estimates"]["drag.force_coefficient"]
    assert abs(e["value"] - cd) <= 0.1 * cd, (e, cd)
    assert e["ci95_low"] <= cd <= e["ci95_high"], (e, cd)


def test_recovers_perturbed_parameters(csv_report: dict) -> None:
    """Each perturbed parameter within its 95 % interval and 5 % (buoyancy 0.1 N), none
    flagged."""
    assert not set(TRUTH) & set(csv_report["unidentifiable"])
    est = csv_report["estimates"]
    for name, truth in TRUTH.items():
        e = est[name]
        assert e["ci95_low"] <= truth <= e["ci95_high"], (name, e, truth)
        assert abs(e["value"] - truth) <= 0.05 * abs(truth), (name, e, truth)
    buoyancy_err = (est["hydrostatics.displaced_volume_m3"]["value"]
                    - TRUTH["hydrostatics.displaced_volume_m3"]) * RHO_G
    assert abs(buoyancy_err) < 0.1


def test_expected_intervals_match_the_fit(csv_report: dict, runs: dict[str, Path]) -> None:
    """The intervals `wievle excite` printed before the run (Cramer-Rao bound on the
    nominal preset) are those the fit of the flown run reports, to a factor 2 (the
    flown vehicle is not the designed one: lag 1.6 x, drag 1.3 x, added mass 0.8 x the
    preset's, and its closed loop moves differently), and contain the truth."""
    expected = json.loads(runs["expected"].read_text())
    assert expected["unidentifiable"] == []
    for name, truth in TRUTH.items():
        e, got = expected["estimates"][name], csv_report["estimates"][name]
        ratio = (got["ci95_high"] - got["value"]) / (e["ci95_high"] - e["value"])
        assert 0.5 < ratio < 2.0, (name, ratio)
        half = e["ci95_high"] - e["value"]
        assert abs(got["value"] - truth) <= half, name


def test_flags_parameter_without_excitation(tmp_path: Path,
                                            capsys: pytest.CaptureFixture) -> None:
    """A depth-only `wievle excite` experiment has no yaw motion: the yaw damping is
    flagged by the design (expected_ci.json) and by `wievle identify` on the flown run,
    while drag, heave added mass, buoyancy and thrust lag, which heave excites, are
    recovered within their intervals and 5 % (buoyancy 0.1 N) and not flagged."""
    tmp = tmp_path
    assert main(["excite", *EXCITE[:2], "--population", "5", "--generations", "0",
                 "--fit", *DEPTH_FIT, "--duration", "12", "--axes", "z",
                 "--out", str(tmp / "depth-design")]) == 0
    assert "expected unidentifiable: drag.linear_damping[5]" in capsys.readouterr().out
    design = json.loads((tmp / "depth-design" / "expected_ci.json").read_text())
    assert design["unidentifiable"] == [YAW_DAMPING]
    csv = _fly_perturbed(tmp / "depth-design" / "excitation.toml", tmp / "depth")
    assert np.abs(np.loadtxt(csv, delimiter=",", skiprows=1, usecols=12)).max() < 1e-6  # r
    out = tmp / "id-depth"
    assert main(["identify", str(csv), "--preset", "physical", "--fit", *DEPTH_FIT,
                 "--add-noise", "2", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["unidentifiable"] == [YAW_DAMPING]
    for name in DEPTH_FIT[:4]:
        e = rep["estimates"][name]
        assert e["ci95_low"] <= TRUTH[name] <= e["ci95_high"], name
        assert abs(e["value"] - TRUTH[name]) <= 0.05 * TRUTH[name], name
    vol = rep["estimates"]["hydrostatics.displaced_volume_m3"]["value"]
    assert abs(vol - TRUTH["hydrostatics.displaced_volume_m3"]) * RHO_G < 0.1


def test_covariance_names_a_null_direction() -> None:
    """A direction the information matrix cannot see (built with a known null vector
    (0, 1, 1) in scaled units) is named, with its members only."""
    fit = parse_fit(BASE, ["drag.force_coefficient", "mass.added_mass_kg[0]",
                           "thrusters.lag_s"])
    null = np.array([0.0, 1.0, 1.0]) / np.sqrt(2.0)
    info = 1e6 * (np.eye(3) - np.outer(null, null))
    scale = np.array([p.scale for p in fit])
    _, names, directions = covariance(info / np.outer(scale, scale), fit)
    assert set(names) == {"mass.added_mass_kg[0]", "thrusters.lag_s"}
    assert len(directions) == 1
    assert directions[0]["components"] == {"mass.added_mass_kg[0]": 1.0,
                                           "thrusters.lag_s": 1.0}


def test_outputs(csv_report: dict, runs: dict[str, Path]) -> None:
    out = runs["dir"] / "id-csv"
    fitted = load_params(out / "fitted.toml")   # drop-in as a preset
    assert fitted.thrusters.lag_s == pytest.approx(
        csv_report["estimates"]["thrusters.lag_s"]["value"])
    assert tomllib.loads((out / "fitted.toml").read_text())["name"] == "physical"
    assert (out / "validation.png").stat().st_size > 10_000
    rms, rms_pre = csv_report["validation_rms"], csv_report["validation_rms_preset"]
    assert rms["z"] < rms_pre["z"] and rms["u"] < rms_pre["u"]
    assert np.asarray(csv_report["correlation"]["matrix"]).shape == (len(TRUTH) + 1,) * 2
    assert csv_report["version"]["wievle-ocp"] == version("wievle-ocp")
    # written whole: the four files and nothing half-written beside them
    assert sorted(p.name for p in out.iterdir()) == [
        "fitted.toml", "report.json", "report.md", "validation.png"]
    assert not list(out.parent.glob(".id-csv.*"))


def test_a_failed_identify_leaves_the_previous_folder(runs: dict[str, Path],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """A write that fails half-way (report.md, after report.json) leaves the folder as the
    last run left it: the results are written whole or not at all."""
    import wievle_ocp.identification.command as command

    def broken(rep: dict) -> str:
        raise OSError("disk full")

    monkeypatch.setattr(command, "report_md", broken)
    out = runs["dir"] / "id-kept"
    out.mkdir()
    (out / "report.json").write_text("{}\n")
    with pytest.raises(OSError, match="disk full"):
        main(["identify", str(runs["csv"]), "--preset", "physical", "--fit", "thrusters.lag_s",
              "--out", str(out)])
    assert [p.name for p in out.iterdir()] == ["report.json"]
    assert (out / "report.json").read_text() == "{}\n"
    assert not list(out.parent.glob(".id-kept.*"))


def test_tlog_gives_the_csv_estimates(csv_report: dict, runs: dict[str, Path]) -> None:
    """Same run, same noise seed: the tlog differs by its uint16 PWM and float32 fields."""
    out = runs["dir"] / "id-tlog"
    assert main(["identify", str(runs["tlog"]), "--preset", "physical", "--fit", *FIT,
                 "--add-noise", "1", "--out", str(out)]) == 0
    tlog = json.loads((out / "report.json").read_text())["estimates"]
    for name in TRUTH:
        a, b = tlog[name], csv_report["estimates"][name]
        # PWM rounding to 1 us (~0.1 N of thrust) moves the estimates by < 0.5 %
        assert abs(a["value"] - b["value"]) < 0.005 * abs(b["value"]), name


def test_tlog_reads_back_the_run(runs: dict[str, Path]) -> None:
    """`wievle sim --tlog` read by the reader of real logs (vehicle_logs.read_log, on its
    attitude grid) gives the run back: without a warning (every parameter the reader
    takes is in the tlog), the firmware, frame and motors it names, the times to the
    millisecond ATTITUDE carries, the 12 states to float32 and 1 ms rounding, the PWM to
    the 1 us of SERVO_OUTPUT_RAW; and identification's reader keeps all of it."""
    with np.load(runs["dir"] / "fit" / "timeseries.npz") as npz:
        run = dict(npz)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = read_vehicle_log(runs["tlog"])
    assert log.warnings == ()
    assert log.firmware.startswith("wievle-ocp ") and log.firmware.endswith(" sim")
    assert (log.frame, log.motors, log.params.ground_pressure_pa) == ("CUSTOM", 4, 101325.0)
    samples = on_attitude_grid(log)
    np.testing.assert_allclose(samples.t, np.round(run["t_s"] * 1e3) / 1e3, rtol=0,
                               atol=1e-12)
    state = np.column_stack([run[n] for n in STATE_NAMES_6DOF])
    np.testing.assert_allclose(samples.state, state, atol=2e-5)
    pwm = np.column_stack([run[f"pwm_{i}"] for i in range(1, 5)])
    assert np.max(np.abs(samples.pwm - pwm)) <= 0.5 + 1e-9
    flight = read_log(runs["tlog"], BASE)
    assert len(flight.t) == len(run["t_s"])
    np.testing.assert_allclose(flight.y, state[:, 2:], atol=2e-5)


def _one_line_error(capsys: pytest.CaptureFixture, argv: list[str], *words: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.startswith("wievle: error:"), err
    for w in words:
        assert w in err, err


def test_bad_logs_one_line_errors(runs: dict[str, Path], tmp_path: Path,
                                  capsys: pytest.CaptureFixture) -> None:
    lines = runs["csv"].read_text().splitlines()
    args = ["--preset", "physical", "--fit", "thrusters.lag_s", "--out", str(tmp_path / "o")]
    no_w = tmp_path / "no_w.csv"
    header = lines[0].split(",")
    j = header.index("w")
    no_w.write_text("\n".join(",".join(c for i, c in enumerate(r.split(",")) if i != j)
                              for r in lines) + "\n")
    _one_line_error(capsys, ["identify", str(no_w), *args], "no_w.csv", "'w'", "missing")
    nan = tmp_path / "nan.csv"
    row = lines[5].split(",")
    row[j] = "nan"
    nan.write_text("\n".join([*lines[:5], ",".join(row), *lines[6:]]) + "\n")
    _one_line_error(capsys, ["identify", str(nan), *args], "nan.csv", "'w'", "NaN", "row 5")
    empty = tmp_path / "empty.tlog"
    empty.write_bytes(b"")
    _one_line_error(capsys, ["identify", str(empty), *args], "empty.tlog", "empty")
    shallow = tmp_path / "shallow.tlog"
    with np.load(runs["dir"] / "fit" / "timeseries.npz") as npz:
        write_tlog(shallow, {**dict(npz), "z": np.full(len(npz["t_s"]), 0.02)}, BASE)
    _one_line_error(capsys, ["identify", str(shallow), *args], "shallow.tlog",
                    "no usable segment", "at the surface")
    _one_line_error(capsys, ["identify", str(runs["csv"]), *args, "--log-rate", "0"],
                    "timeseries.csv", "log rate 0.0 Hz", "must be > 0")
    _one_line_error(capsys, ["identify", str(runs["tlog"]), *args, "--motors", "1", "2",
                             "3", "3"], "--motors 1 2 3 3", "4 different motors")
    _one_line_error(capsys, ["identify", str(runs["csv"]), "--preset", "physical", "--fit",
                             "thrusters.azimuth_deg", "--out", str(tmp_path / "o")],
                    "thrusters.azimuth_deg", "not a fittable")


def test_unordered_and_gappy_log(runs: dict[str, Path], tmp_path: Path) -> None:
    """Out-of-order rows are sorted, a repeated timestamp dropped, a gap splits the log."""
    lines = runs["csv"].read_text().splitlines()
    body = lines[1:]
    rng = np.random.default_rng(0)
    kept = body[:600] + body[900:]             # 3 s gap
    kept.append(kept[10])                      # a repeated sample
    order = rng.permutation(len(kept))
    path = tmp_path / "shuffled.csv"
    path.write_text("\n".join([lines[0], *[kept[i] for i in order]]) + "\n")
    log = read_log(path, BASE)
    assert np.all(np.diff(log.t) > 0) and log.duplicates == 1 and log.reordered > 0
    assert segments(log, BASE.hull.radius_m) == [(0, 600), (600, len(log.t))]


@pytest.mark.campaign
def test_pool_campaign_default_design(tmp_path: Path) -> None:
    """The full-budget version (campaign: ~5 min): `wievle excite` on its defaults (48
    candidates, every axis, 60 s) for the perturbed parameters and the yaw ones, flown on
    the perturbed vehicle, identified with `mems` noise: each perturbed parameter within
    its interval and 5 % (buoyancy 0.1 N), nothing flagged."""
    fit = [*FIT, "drag.linear_damping[5]"]
    assert main(["excite", "--preset", "physical", "--fit", *fit, "--duration", "60",
                 "--out", str(tmp_path / "design")]) == 0
    design = json.loads((tmp_path / "design" / "expected_ci.json").read_text())
    assert design["criterion"]["evaluations"] == 48 and design["unidentifiable"] == []
    csv = _fly_perturbed(tmp_path / "design" / "excitation.toml", tmp_path / "fit")
    out = tmp_path / "id"
    assert main(["identify", str(csv), "--preset", "physical", "--fit", *fit,
                 "--add-noise", "3", "--out", str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["unidentifiable"] == []
    for name, truth in TRUTH.items():
        e = rep["estimates"][name]
        assert e["ci95_low"] <= truth <= e["ci95_high"], (name, e, truth)
        assert abs(e["value"] - truth) <= 0.05 * abs(truth), name
    vol = rep["estimates"]["hydrostatics.displaced_volume_m3"]["value"]
    assert abs(vol - TRUTH["hydrostatics.displaced_volume_m3"]) * RHO_G < 0.1
