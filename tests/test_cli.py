"""The ``wievle`` command line: exit codes, outputs and one-line error messages."""

import importlib.metadata
import json

import pytest

from wievle_ocp.cli import main
from wievle_ocp.scenario import scenario_names
from wievle_ocp.studies.control import run_case

GOOD = """\
name = "cli-test"
preset = "thesis"
duration = 2.0

[initial]
pose = [0.0, 0.0, 1.0, 0.0]

[reference]
kind = "thrust"
value = ["off", "off", "off", "off"]
"""


def test_version_is_the_installed_distributions(capsys):
    """`wievle --version` prints the version pip installed (the distribution's metadata),
    exit 0."""
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out == f"wievle-ocp {importlib.metadata.version('wievle-ocp')}\n"


def test_scenarios_lists_names(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    names = scenario_names()
    assert {"static-yaw", "ol-surge-pos", "hover"} <= set(names)
    listed = [line.split()[0] for line in out.splitlines() if line.strip()]
    assert listed == names


def test_sim_writes_metrics(tmp_path, capsys):
    assert main(["sim", "static-yaw", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["scenario"] == "static-yaw"
    assert metrics["controller"] == "open-loop"
    assert (tmp_path / "timeseries.csv").is_file()
    assert "static-yaw" in capsys.readouterr().out


def test_sim_of_a_good_file(tmp_path, capsys):
    path = tmp_path / "good.toml"
    path.write_text(GOOD)
    out = tmp_path / "out"
    assert main(["sim", str(path), "--out", str(out)]) == 0
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "cli-test"


BAD = {
    "unknown key": (GOOD.replace('duration = 2.0', 'duration = 2.0\nspeed = 3.0'), "speed"),
    "unknown key in table": (GOOD.replace("[initial]\n", "[initial]\nheading = 1.0\n"),
                             "initial.heading"),
    "pose target above surface": (
        GOOD.replace('kind = "thrust"\nvalue = ["off", "off", "off", "off"]',
                     'kind = "pose"\nvalue = [0.0, 0.0, -1.0, 0.0]'),
        "reference.value"),
    "wrong-length pose": (GOOD.replace("pose = [0.0, 0.0, 1.0, 0.0]", "pose = [0.0, 1.0, 0.0]"),
                          "initial.pose"),
    "initial pose above surface": (
        GOOD.replace("pose = [0.0, 0.0, 1.0, 0.0]", "pose = [0.0, 0.0, -0.5, 0.0]"),
        "initial.pose"),
    "nan": (GOOD.replace("pose = [0.0, 0.0, 1.0, 0.0]", "pose = [0.0, 0.0, nan, 0.0]"),
            "initial.pose"),
    "nan duration": (GOOD.replace("duration = 2.0", "duration = nan"), "duration"),
    "fault thruster 7": (GOOD + "\n[[fault]]\nthruster = 7\nat = 1.0\nhealth = 0.0\n",
                         "fault[0].thruster"),
    "negative duration": (GOOD.replace("duration = 2.0", "duration = -1.0"), "duration"),
    "unknown thrust level": (
        GOOD.replace('"off", "off", "off", "off"', '"off", "max", "off", "off"'),
        "reference.value[1]"),
    "bad preset override": (GOOD + "\n[params]\nhydrostatics = { rho_kg_m3 = -1.0 }\n",
                            "hydrostatics.rho_kg_m3"),
    "not toml": ("name = \n", "not valid TOML"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenario_file_exits_2_with_one_line(case, tmp_path, capsys):
    text, field = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["sim", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert field in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # nothing half-written


def test_missing_scenario_file(tmp_path, capsys):
    assert main(["sim", str(tmp_path / "absent.toml")]) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "absent.toml" in err


def test_unknown_controller_lists_available(tmp_path, capsys):
    code = main(["sim", "static-yaw", "--controller", "no-such", "--out", str(tmp_path)])
    assert code == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1
    assert "no-such" in err and "open-loop" in err  # the available names
    assert "Traceback" not in err


@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_bench_mpc_rejects_a_bad_osqp_tolerance(value, capsys):
    assert main(["bench", "mpc", "--osqp-eps", value]) == 2
    err = capsys.readouterr().err
    assert "--osqp-eps" in err and "positive" in err


def test_bench_mpc_json_has_every_variants_figures_over_its_runs(tmp_path, capsys):
    """``wievle bench mpc --runs 2 --json F`` (no construction timings): per variant the
    issue's fields, each timing the median over the two runs, the statuses summed over
    them (each of pose-fig35's 600 MPC steps has one per run) and the share of steps at the
    SQP limit the one those counts give (nmpc stops at its limit on part of the saturated
    approach). No time is asserted, only that there are two of each."""
    path = tmp_path / "bench.json"
    assert main(["bench", "mpc", "--runs", "2", "--no-cold", "--json", str(path)]) == 0
    report = json.loads(path.read_text())
    assert report["runs"] == 2
    for name in ("nmpc", "nmpc-rt", "nmpc-6dof-rt", "mpc-linear", "lqr"):
        row = report[name]
        assert {"maxiter_fraction", "construct_cold_s", "construct_warm_s"} <= set(row)
        assert len(row["median_ms_runs"]) == 2 and len(row["p95_ms_runs"]) == 2
        assert row["median_ms"] == pytest.approx(sum(row["median_ms_runs"]) / 2)
        counts = row["statuses"]
        assert row["maxiter_fraction"] == counts.get("maxiter", 0) / sum(counts.values())
    assert sum(report["nmpc"]["statuses"].values()) == 2 * 600
    assert 0.0 < report["nmpc"]["maxiter_fraction"] < 1.0
    assert report["nmpc-rt"]["statuses"] == {"rt": 2 * 600}


def test_study_control_rejects_an_unknown_preset_before_simulating(tmp_path, capsys):
    assert main(["study", "control", "--preset", "no-such", "--out", str(tmp_path)]) == 2
    assert "no-such" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_sim_with_another_preset(tmp_path, capsys):
    assert main(["sim", "static-yaw", "--preset", "physical", "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["preset"] == "physical"
    assert main(["sim", "static-yaw", "--preset", "no-such", "--out", str(tmp_path / "x")]) == 2
    assert "no-such" in capsys.readouterr().err


def test_control_study_cases_fly_with_the_requested_preset():
    row = run_case(("vel-surge-pos", "pid", "physical"))
    assert "error" not in row and row["preset"] == "physical"
    assert run_case(("vel-surge-pos", "pid", "thesis"))["preset"] == "thesis"
