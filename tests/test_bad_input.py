"""Bad input from users: every file and flag gives one line naming the file, the field and
what is wrong, exit status 2 and no traceback (unless ``wievle --debug``); an internal
failure is not disguised as bad input."""

import math
import warnings
from pathlib import Path

import pytest

from wievle_ocp.cli import main
from wievle_ocp.compute import compute_model
from wievle_ocp.controllers import TuningFiles, make_controller
from wievle_ocp.controllers.cascade import GainsError, load_pid_gains
from wievle_ocp.controllers.mpc_config import (
    MPC_DIR,
    MPCConfigError,
    SettingsFallbackWarning,
    load_mpc_config,
)
from wievle_ocp.estimation.config import estimator_config
from wievle_ocp.models.environment import environment_from_dict
from wievle_ocp.models.params import PRESET_DIR, ParameterError, load_params
from wievle_ocp.models.validation import InputError
from wievle_ocp.scenario import ScenarioError, looks_like_radians, scenario_from_dict
from wievle_ocp.studies.control import ProfileError

ROOT = Path(__file__).resolve().parent.parent
PRESET = (PRESET_DIR / "thesis.toml").read_text()
MPC = (MPC_DIR / "physical.toml").read_text()
GAINS = (ROOT / "controllers" / "gains" / "thesis.toml").read_text()


def pose_scenario(**changes):
    raw = {"name": "bad", "preset": "thesis", "duration": 1.0,
           "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
           "reference": {"kind": "pose", "value": [1.0, 0.0, 5.0, 0.0]}}
    raw.update(changes)
    return scenario_from_dict(raw, source="s.toml")


def mutated(tmp_path, text, old, new, name="f.toml"):
    assert old in text
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1))
    return path


def one_line_error(capsys, argv):
    """Run the CLI; it must exit 2 with one line on stderr and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


# --------------------------------------------------------------------------- one error type

def test_every_user_error_is_an_input_error():
    for error in (ScenarioError, ParameterError, MPCConfigError, GainsError, ProfileError):
        assert issubclass(error, InputError)
    with pytest.raises(InputError):
        estimator_config({"imu": "navy"})
    with pytest.raises(InputError):
        compute_model({"slowdown": math.nan})
    with pytest.raises(InputError):
        environment_from_dict({"depth": [5.0, 1.0]})


# --------------------------------------------------------------------------- parameters

@pytest.mark.parametrize("old, new, message", [
    ("radius_m = ", "radius_mm = ", r"hull\.radius_mm: unknown key; did you mean 'radius_m'"),
    ("rho_kg_m3 = 997.0", 'rho_kg_m3 = "997"', r"hydrostatics\.rho_kg_m3: expected a number"),
    ("cg_m = [0.0, 0.0, 0.0]", "cg_m = [0.0, 0.0]", r"mass\.cg_m: expected a list of 3"),
    ("rho_kg_m3 = 997.0", "rho_kg_m3 = nan", r"hydrostatics\.rho_kg_m3: NaN or infinite"),
    ("rho_kg_m3 = 997.0", "rho_kg_m3 = inf", r"hydrostatics\.rho_kg_m3: NaN or infinite"),
    ("lag_s = ", "lag_s = -1.0 #", r"thrusters\.lag_s: must be >= 0"),
    ("t_rev_n = ", "t_rev_n = 60.0 #", r"thrusters\.t_rev_n: must be < 0 N"),
    ("pwm_min_us = ", "pwm_min_us = 2500.0 #", r"thrusters\.pwm_min_us: 2500\.0 us must be "
     "below pwm_max_us"),
])
def test_a_bad_parameter_file_names_the_file_and_the_field(tmp_path, old, new, message):
    path = mutated(tmp_path, PRESET, old, new)
    with pytest.raises(ParameterError, match=f"^{path}: {message}"):
        load_params(path)


def test_parameter_files_that_are_missing_or_not_toml(tmp_path):
    with pytest.raises(ParameterError, match="nope.toml: parameter file not found"):
        load_params(tmp_path / "nope.toml")
    with pytest.raises(ParameterError, match=r"unknown preset 'thesys'; did you mean 'thesis'"):
        load_params("thesys")
    (tmp_path / "x.toml").write_text("this is = = not toml")
    with pytest.raises(ParameterError, match="x.toml: not valid TOML"):
        load_params(tmp_path / "x.toml")
    (tmp_path / "b.toml").write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ParameterError, match="b.toml: not a TOML file"):
        load_params(tmp_path / "b.toml")
    with pytest.raises(ParameterError, match=r"overrides\): drag\.cdf: unknown key; did you "
                       "mean 'force_coefficient'|drag.cdf: unknown key"):
        load_params("thesis", {"drag": {"cdf": 0.4}})


# --------------------------------------------------------------------------- scenarios

@pytest.mark.parametrize("changes, message", [
    ({"refrence": {}}, r"refrence: unknown key; did you mean 'reference'"),
    ({"reference": {"kind": "pose", "vlaue": [0, 0, 1, 0]}},
     r"reference\.vlaue: unknown key; did you mean 'value'"),
    ({"duration": "10"}, r"duration: expected a number, got '10'"),
    ({"duration": 0.0}, r"duration: must be > 0 s"),
    ({"duration": -3.0}, r"duration: must be > 0 s"),
    ({"duration": math.inf}, r"duration: NaN or infinite"),
    ({"initial": {"pose": [0.0, 0.0, 5.0]}}, r"initial\.pose: expected a list of 4 numbers"),
    ({"initial": {"pose": [0.0, math.nan, 5.0, 0.0]}}, r"initial\.pose\[1\]: NaN"),
    ({"rates": {"controller_hz": 0.0}}, r"rates\.controller_hz: must be > 0 Hz"),
    ({"rates": {"controller_hz": -10.0}}, r"rates\.controller_hz: must be > 0 Hz"),
    ({"rates": {"controller_hz": 300.0}},
     r"rates\.controller_hz: 300 Hz is not a whole number of plant steps"),
    ({"estimator": {"kind": "ekf", "imu_hz": 330.0}},
     r"estimator\.imu_hz: 330 Hz is not a whole number of plant steps"),
    ({"estimator": {"imu": "mem"}}, r"estimator\.imu: 'mem' is not one of .*did you mean "
     "'mems'"),
    ({"estimator": {"imu_hz": 0.0}}, r"estimator\.imu_hz: must be > 0 Hz"),
    ({"compute": {"slowdwn": 4.0}}, r"compute\.slowdwn: unknown key; did you mean 'slowdown'"),
    ({"compute": {"delay": -5.0}}, r"compute\.delay: must be >= 0 ms"),
    ({"controller": "pdi"}, r"controller\.name: 'pdi' is not one of .*did you mean 'pid'"),
    ({"controller": {"name": "pid", "gians": "g.toml"}},
     r"controller\.gians: unknown key; did you mean 'gains'"),
    ({"fault": [{"thruster": 1, "at": 0.5, "health": 0.0, "known": "yes"}]},
     r"fault\[0\]\.known: expected true or false"),
    ({"fault": [{"thruster": 1.0, "at": 0.5, "health": 0.0}]},
     r"fault\[0\]\.thruster: expected an integer"),
    ({"constraints": {"depth": [5.0, 5.0]}}, r"constraints\.depth: need min < max"),
    ({"constraints": {"wall": [{"point": [0, 0], "normal": [0.0, math.inf]}]}},
     r"constraints\.wall\[0\]\.normal\[1\]: NaN or infinite"),
    ({"constraints": {"wall": [{"point": [0, 0], "normal": [0.0, 0.0]}]}},
     r"constraints\.wall\[0\]\.normal: must not be zero"),
    ({"constraints": {"box": [{"x": [0.0, math.inf], "y": [0.0, 1.0]}]}},
     r"constraints\.box\[0\]\.x\[1\]: NaN or infinite"),
    ({"reference": {"kind": "pose", "value": [0.0, 0.0, -1.0, 0.0]}},
     r"reference\.value: target z = -1\.0 m is above the surface"),
    ({"constraints": {"depth": [0.5, 4.0]}},
     r"reference\.value: target depth 5\.0 m is outside constraints\.depth \[0\.5, 4\.0\]"),
    ({"constraints": {"wall": [{"point": [1.1, 0.0], "normal": [-1.0, 0.0]}]}},
     r"reference\.value: target \(x, y\) = \(1\.0, 0\.0\) m puts the hull .* inside "
     r"constraints\.wall\[0\]"),
    ({"constraints": {"box": [{"x": [0.5, 2.0], "y": [-1.0, 1.0]}]}},
     r"reference\.value: .* inside constraints\.box\[0\]"),
    ({"initial": {"pose": [0.0, 0.0, 5.0, 1.5708]}},
     r"initial\.pose\[3\]: yaw = 1\.5708 looks like radians \(90 deg\)"),
    ({"reference": {"kind": "pose", "value": [1.0, 0.0, 5.0, -3.1416]}},
     r"reference\.value\[3\]: yaw = -3\.1416 looks like radians \(-180 deg\)"),
    ({"initial": {"pose": [0.0, 0.0, 5.0, 0.0], "attitude": [0.0, 0.785]}},
     r"initial\.attitude\[1\]: pitch = 0\.785 looks like radians"),
    ({"failsafe": {"behavior": "hold"}},
     r"failsafe\.behavior: unknown key; did you mean 'behaviour'"),
    ({"failsafe": {"behaviour": "hover"}}, r"failsafe\.behaviour: 'hover' is not one of"),
    ({"failsafe": {"sigma_xy_m": 0.0}}, r"failsafe\.sigma_xy_m: must be > 0 m"),
    ({"failsafe": {"sigma_xy_m": math.nan}}, r"failsafe\.sigma_xy_m: NaN"),
    ({"failsafe": {"sensors": ["dlv"]}},
     r"failsafe\.sensors\[0\]: 'dlv' is not one of .*did you mean 'dvl'"),
    ({"failsafe": {"on_divergence": 1}}, r"failsafe\.on_divergence: expected true or false"),
    ({"sensor_fault": [{"sensor": "dvl", "kind": "drop", "at": 0.5}]},
     r"sensor_fault\[0\]\.kind: 'drop' is not one of .*did you mean 'dropout'"),
    ({"sensor_fault": [{"sensor": "dvl", "kind": "dropout", "at": 0.5, "duration": 0.0}]},
     r"sensor_fault\[0\]\.duration: must be > 0 s"),
    ({"sensor_fault": [{"sensor": "dvl", "kind": "dropout", "at": 5.0}]},
     r"sensor_fault\[0\]\.at: 5\.0 s is after the end of the run"),
    ({"sensor_fault": [{"sensor": "compass", "kind": "step", "at": 0.5}]},
     r"sensor_fault\[0\]\.value: missing"),
    ({"sensor_fault": [{"sensor": "depth", "kind": "nan", "at": 0.5, "value": 1.0}]},
     r"sensor_fault\[0\]\.value: only a 'step' or 'outliers' fault has a value"),
    ({"sensor_fault": [{"sensor": "dvl", "kind": "outliers", "at": 0.5, "value": 0.5,
                        "probability": 1.5}]},
     r"sensor_fault\[0\]\.probability: must be <= 1"),
    ({"sensor_fault": {"sensor": "dvl"}}, r"sensor_fault: expected a list of tables"),
])
def test_a_bad_scenario_names_the_file_and_the_field(changes, message):
    with pytest.raises(ScenarioError, match=f"^s.toml: {message}"):
        pose_scenario(**changes)


@pytest.mark.parametrize("yaw", [0.0, 0.5, 1.5, 2.0, 3.0, 7.5, 45.0, -90.0, 270.0, 0.79])
def test_legitimate_degree_values_are_not_taken_for_radians(yaw):
    assert looks_like_radians(yaw) is None
    pose_scenario(initial={"pose": [0.0, 0.0, 5.0, yaw]})


def test_scenario_files_that_are_missing_or_not_toml(tmp_path, capsys):
    err = one_line_error(capsys, ["sim", str(tmp_path / "missing.toml")])
    assert "missing.toml: scenario file not found" in err
    (tmp_path / "x.toml").write_text("[initial\npose = 1")
    assert "x.toml: not valid TOML" in one_line_error(capsys, ["sim", str(tmp_path / "x.toml")])
    err = one_line_error(capsys, ["sim", "hovr"])
    assert "unknown scenario 'hovr'; did you mean 'hover'" in err
    err = one_line_error(capsys, ["sim", "hover", "--preset", str(tmp_path / "nope.toml")])
    assert "nope.toml: parameter file not found" in err


# --------------------------------------------------------------------------- MPC settings

@pytest.mark.parametrize("old, new, message", [
    ("horizon = 20 ", "horizon = 20.0 ", r"horizon: expected an integer, got 20\.0"),
    ("horizon = 20 ", "horizon = 0 ", r"horizon: must be >= 1"),
    ("dt_s = 0.1", "dt_s = 0.0", r"dt_s: must be > 0 s"),
    ("dof = 4", "dof = 5", r"dof: must be 4 or 6"),
    ("q_yaw = 5.0", "q_yaw = nan", r"q_yaw: NaN or infinite"),
    ("q_yaw = 5.0", "q_yew = 5.0", r"q_yew: unknown key; did you mean 'q_yaw'"),
    ("q_position = [10.0, 10.0, 20.0]", "q_position = [10.0, 10.0]",
     r"q_position: expected a list of 3 numbers"),
    ("r_effort = 0.001", "r_effort = -0.001", r"r_effort: must be >= 0"),
])
def test_a_bad_mpc_settings_file_names_the_file_and_the_field(tmp_path, old, new, message):
    path = mutated(tmp_path, MPC, old, new)
    with pytest.raises(MPCConfigError, match=f"^{path}: {message}"):
        load_mpc_config(path)


def test_a_preset_without_mpc_settings_says_which_file_it_flies():
    with pytest.warns(SettingsFallbackWarning, match=r"no MPC settings for preset 'myrov'.*"
                      r"using .*controllers/mpc/physical\.toml"):
        config = load_mpc_config("myrov")
    assert config == load_mpc_config("physical")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        load_mpc_config("thesis")          # a preset with its own file: no warning


def test_a_scenario_or_a_flag_names_the_mpc_settings_and_the_gains(tmp_path, capsys):
    mpc = mutated(tmp_path, MPC, "horizon = 20 ", "horizon = 7 ", "my-mpc.toml")
    gains = mutated(tmp_path, GAINS, "x = { kp = 0.5 }\ny", "x = { kp = 0.9 }\ny",
                    "my-gains.toml")
    params = load_params("thesis")
    ctrl = make_controller("mpc-linear", params, "pose", 0.01, tuning=TuningFiles(mpc=str(mpc)))
    assert ctrl.config.horizon == 7
    ctrl = make_controller("pid", params, "pose", 0.01, tuning=TuningFiles(gains=str(gains)))
    assert ctrl.gains == load_pid_gains(gains)[0] != load_pid_gains("thesis")[0]
    sc = scenario_from_dict({"name": "t", "preset": "thesis", "duration": 1.0,
                             "initial": {"pose": [0.0, 0.0, 5.0, 0.0]},
                             "reference": {"kind": "pose", "value": [0.0, 0.0, 5.0, 0.0]},
                             "controller": {"name": "lqr", "mpc": "my-mpc.toml",
                                            "gains": "my-gains.toml"}},
                            source=str(tmp_path / "s.toml"))
    assert (sc.controller_mpc, sc.controller_gains) == (str(mpc), str(gains))
    bad = mutated(tmp_path, MPC, "horizon = 20 ", "horizon = 20.0 ", "bad.toml")
    err = one_line_error(capsys, ["sim", "pose-fig35", "--controller", "mpc-linear",
                                  "--mpc-settings", str(bad), "--out", str(tmp_path)])
    assert f"controller.mpc: {bad}: horizon: expected an integer, got 20.0" in err
    bad = mutated(tmp_path, GAINS, "kp = ", "kpp = ", "bad-gains.toml")
    err = one_line_error(capsys, ["sim", "pose-fig35", "--gains", str(bad)])
    assert "unknown key; did you mean 'kp'" in err


# --------------------------------------------------------------------------- CLI

def test_bad_flags_are_one_line(capsys):
    assert "--runs: must be >= 1, got 0" in one_line_error(capsys, ["bench", "sim", "--runs",
                                                                    "0"])
    assert "--runs" in one_line_error(capsys, ["bench", "ekf", "--runs", "-2"])
    assert "--runs: must be >= 1, got 0" in one_line_error(capsys, ["bench", "reliability",
                                                                    "--runs", "0"])
    with pytest.raises(SystemExit) as stop:
        main(["study", "control", "--runs", "x"])
    assert stop.value.code == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--runs" in err
    err = one_line_error(capsys, ["study", "control", "--mc-controllers", "nmcp"])
    assert "did you mean 'nmpc'" in err
    err = one_line_error(capsys, ["sim", "hover", "--slowdown", "nan"])
    assert "--compute/--slowdown.slowdown: NaN" in err


def test_debug_shows_the_traceback_of_bad_input():
    with pytest.raises(ScenarioError, match="scenario file not found"):
        main(["--debug", "sim", "missing.toml"])


def test_an_internal_failure_is_not_reported_as_bad_input(monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("internal: something inside SciPy")

    # `wievle sim` runs through wievle_ocp.studies.main_job.run_scenario
    import wievle_ocp.studies.main_job

    monkeypatch.setattr(wievle_ocp.studies.main_job, "simulate", broken)
    with pytest.raises(ValueError, match="internal"):
        main(["sim", "hover"])


def test_a_folder_named_like_a_built_in_scenario_does_not_shadow_it(tmp_path, monkeypatch):
    """``wievle sim hover --out hover`` leaves a folder ``hover`` in the working directory;
    the next ``wievle sim hover`` (or ``wievle all``) there must still load the built-in
    (it used to fail: "hover: scenario file not found"), and a folder that is no built-in
    is refused as a folder, not as a missing file."""
    from wievle_ocp.scenario import load_scenario

    monkeypatch.chdir(tmp_path)
    (tmp_path / "hover").mkdir()
    assert load_scenario("hover").name == "hover"
    (tmp_path / "results").mkdir()
    with pytest.raises(ScenarioError, match="results: a folder, not a scenario file"):
        load_scenario("results")
