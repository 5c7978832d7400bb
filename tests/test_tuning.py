"""wievle tune pid: a small search, validated on scenarios it never flew.

Oracles: the shipped gains flown by `wievle sim` on the validation scenario (the report's
shipped number must be that run's cost, recomputed here from its metrics.json with the
weights the report states), and the tuned file flown the same way through `--gains` and a
scenario's `[controller] gains`.
"""

from __future__ import annotations

import json
import tomllib
from importlib.metadata import version
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp.cli import main
from wievle_ocp.controllers.cascade import load_pid_gains
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.tuning.command import without_shared_penalties
from wievle_ocp.tuning.space import tuning_space

TUNE = ["tune", "pid", "--preset", "physical", "--scenarios", "yaw-270", "pose-fig35",
        "--validation", "pose-fig36", "--trials", "10", "--seed", "1"]


@pytest.fixture(scope="module")
def tuned(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tune") / "pid"
    assert main([*TUNE, "--out", str(out)]) == 0
    return out


def _cost_from_metrics(metrics: dict, weights: dict, duration: float) -> float:
    """The cost docs/tuning.md states, from a metrics.json (no wall, stable run)."""
    settle = metrics["settling_time_s"]
    assert metrics["invalid_commands"] == 0 and not metrics["max_wall_violation_m"]
    return (weights["iae"] * metrics["iae"]
            + weights["settling"] * (duration if settle is None else settle)
            + weights["overshoot"] * metrics["overshoot_pct"]
            + weights["depth"] * metrics["max_depth_deviation_m"]
            + weights["saturation"] * metrics["saturation_fraction"]
            + weights["energy"] * metrics["energy_j"])


def _fly(argv: list[str], out: Path) -> dict:
    assert main([*argv, "--out", str(out)]) == 0
    return json.loads((out / "metrics.json").read_text())


# Seed 1 of TUNE finds ~21 % lower cost than the shipped gains on the tuning set and ~21 %
# on validation. 10 % leaves room for floating-point differences between machines, while a
# search that never leaves the shipped gains (0 %) fails.
IMPROVES_BY = 0.10


def test_best_candidate_beats_the_shipped_gains(tuned: Path) -> None:
    """The search's own best candidate, before the validation picks the file to write, is
    better than the shipped gains on the tuning set it searched and on the validation
    scenario it never flew (there is room: the shipped gains were set for the step-response
    goals of docs/pid.md, not against this cost); the file written is that candidate."""
    rep = json.loads((tuned / "report.json").read_text())
    t, v = rep["tuning"], rep["validation"]
    assert t["best"] != 0                                    # candidate 0 is the shipped file
    assert t["best_cost"] < (1 - IMPROVES_BY) * t["shipped_cost"]
    assert v["candidate_cost"] < (1 - IMPROVES_BY) * v["shipped_cost"]
    assert v["kept"] == "tuned" and v["tuned_cost"] == v["candidate_cost"]
    assert rep["tuned_values"] == rep["history"][t["best"]]["values"]
    assert rep["version"]["wievle-ocp"] == version("wievle-ocp")
    assert v["improvement_pct"] == pytest.approx(
        100 * (v["shipped_cost"] - v["tuned_cost"]) / v["shipped_cost"])
    assert f"{v['improvement_pct']:.3g} % lower" in (tuned / "report.md").read_text()
    # candidate 0 is the shipped file (controllers/gains/physical.toml), knob by knob
    shipped = tomllib.loads((Path(__file__).parents[1] / "controllers" / "gains"
                             / "physical.toml").read_text())
    for knob in tuning_space("pid", "physical").knobs:
        value = shipped
        for key in knob.entries[0]:
            value = value[key]
        assert rep["history"][0]["values"][knob.name] == value, knob.name
    assert len(rep["history"]) == rep["candidates"] == 10
    assert (tuned / "history.png").stat().st_size > 5_000


def test_report_numbers_come_from_real_runs(tuned: Path, tmp_path: Path) -> None:
    """The validation costs are those of `wievle sim pose-fig36` with the shipped gains and
    with the written gains.toml (--gains), recomputed from their metrics.json."""
    rep = json.loads((tuned / "report.json").read_text())
    weights, v = rep["weights"], rep["validation"]
    base = ["sim", "pose-fig36", "--preset", "physical", "--controller", "pid"]
    shipped = _fly(base, tmp_path / "shipped")
    assert _cost_from_metrics(shipped, weights, 60.0) == pytest.approx(v["shipped_cost"],
                                                                        rel=1e-9)
    flown = _fly([*base, "--gains", str(tuned / "gains.toml")], tmp_path / "tuned")
    assert _cost_from_metrics(flown, weights, 60.0) == pytest.approx(v["tuned_cost"],
                                                                      rel=1e-9)


def test_gains_file_flies_from_a_scenario(tuned: Path, tmp_path: Path) -> None:
    """`[controller] gains = FILE` in a scenario flies the same gains as --gains, and the
    file has the shipped layout (both tables, every key) with the tuned values."""
    raw = (Path(__file__).parents[1] / "wievle_ocp" / "scenarios" / "pose-fig36.toml"
           ).read_text()
    text = raw.replace('preset = "thesis"', 'preset = "physical"')
    text += f'\n[controller]\nname = "pid"\ngains = "{tuned / "gains.toml"}"\n'
    assert "[controller]" not in raw and 'controller = ' not in raw
    sc = tmp_path / "fig36.toml"
    sc.write_text(text)
    a = _fly(["sim", str(sc)], tmp_path / "a")
    b = _fly(["sim", "pose-fig36", "--preset", "physical", "--controller", "pid", "--gains",
              str(tuned / "gains.toml")], tmp_path / "b")
    assert a["iae"] == b["iae"] and a["energy_j"] == b["energy_j"]
    written = tomllib.loads((tuned / "gains.toml").read_text())
    shipped = tuning_space("pid", "physical").shipped
    assert written.keys() == shipped.keys()
    assert written["pid-thesis"] == shipped["pid-thesis"]
    rep = json.loads((tuned / "report.json").read_text())
    gains, limits = load_pid_gains(str(tuned / "gains.toml"))
    assert gains.pose[0].kp == pytest.approx(rep["tuned_values"]["pose.xy.kp"])
    assert limits.speed_max_m_s == pytest.approx(rep["tuned_values"]["limits.speed_max_m_s"])


def test_same_seed_same_gains(tuned: Path, tmp_path: Path) -> None:
    """A rerun with the same seed, in one process instead of a pool, writes the same
    gains; another seed searches other candidates from the same shipped gains, also for a
    parameter file that is not a preset name."""
    again = tmp_path / "again"
    assert main([*TUNE, "--jobs", "1", "--out", str(again)]) == 0
    assert (again / "gains.toml").read_text() == (tuned / "gains.toml").read_text()
    other = json.loads((tuned / "report.json").read_text())["history"]
    # on a parameter file named like its preset (a fitted.toml of `wievle identify`)
    fitted = tmp_path / "fitted.toml"
    fitted.write_text((Path(__file__).parents[1] / "models" / "presets" / "physical.toml"
                       ).read_text())
    assert main([*TUNE[:-1], "2", "--trials", "5", "--preset", str(fitted),
                 "--mismatch", "1", "--out", str(tmp_path / "s2")]) == 0
    rep2 = json.loads((tmp_path / "s2" / "report.json").read_text())
    seed2 = rep2["history"]
    # one off-nominal mismatch draw added to each set, on that set's targets
    assert rep2["tuning_set"][2].endswith("-mismatch-0") and len(rep2["tuning_set"]) == 3
    assert rep2["validation_set"] == ["pose-fig36", "pose-fig36-mismatch-0"]
    assert seed2[0]["values"] == other[0]["values"]            # the shipped candidate
    assert seed2[1]["values"] != other[1]["values"]


def test_bad_requests_one_line(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    for argv, words in (
            (["--validation", "pose-fig35"], ("--validation", "pose-fig35", "never")),
            (["--scenarios", "vel-surge-pos"], ("--scenarios", "not a pose scenario")),
            (["--scenarios", "pose-fig99"], ("--scenarios", "pose-fig99")),
            (["--trials", "2"], ("--trials",))):
        args = ["tune", "pid", "--scenarios", "pose-fig35", "--validation", "pose-fig36",
                "--out", str(tmp_path / "o")]
        for i in range(0, len(argv), 2):
            j = args.index(argv[i]) if argv[i] in args else None
            if j is None:
                args += argv[i:i + 2]
            else:
                args[j + 1] = argv[i + 1]
        assert main(args) == 2
        err = capsys.readouterr().err.strip()
        assert "\n" not in err and err.startswith("wievle: error:"), err
        for w in words:
            assert w in err, err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("controller", ["lqr", "mpc-linear", "nmpc-rt"])
def test_mpc_file_of_a_candidate(controller: str, tmp_path: Path) -> None:
    """The mpc.toml of a candidate at the far corner of every range loads with the MPCs'
    own loader, has every key of the shipped file, the tuned ones changed by the knob and
    the rest as shipped."""
    space = tuning_space(controller, "physical")
    shipped = load_mpc_config("physical")
    corner = np.array([k.high for k in space.knobs])
    path = tmp_path / "mpc.toml"
    path.write_text(space.text(corner, "test"))
    tuned = load_mpc_config(str(path))
    assert tuned.q_yaw == pytest.approx(shipped.q_yaw * 10.0)
    assert tuned.q_position[0] == tuned.q_position[1] == pytest.approx(
        shipped.q_position[0] * 10.0)
    assert tuned.slack_l1 == shipped.slack_l1 and tuned.dt_s == shipped.dt_s
    if controller == "lqr":
        assert tuned.horizon == shipped.horizon and tuned.r_rate == shipped.r_rate
    else:
        assert tuned.horizon == 2 * shipped.horizon and tuned.r_rate == pytest.approx(0.01)
    assert tomllib.loads(path.read_text()).keys() == space.shipped.keys()


def test_shared_penalties_taken_out_of_both() -> None:
    """A wall both tunings touch is removed from both; one only the shipped touches is
    kept (it is a difference between them)."""
    both = ({"total": 1008.0, "wall": 1000.0}, {"total": 1006.0, "wall": 1000.0})
    one = ({"total": 1010.0, "wall": 1000.0}, {"total": 4.0, "wall": 0.0})
    assert without_shared_penalties([both, one]) == {"shipped": (8.0 + 1010.0) / 2,
                                                     "candidate": (6.0 + 4.0) / 2}


@pytest.mark.campaign
def test_pid_campaign_default_budget(tmp_path: Path) -> None:
    """The full-budget version (campaign: ~5 min): `wievle tune pid` on its defaults (60
    candidates, the default tuning and validation sets). Its best candidate, before the
    choice, beats the shipped gains by IMPROVES_BY on the tuning set (seed 0: 25 %) and on
    validation once the wall penalty both tunings pay in mpc-corridor is taken out of both
    (22 %; with it, 0.7 %)."""
    out = tmp_path / "pid"
    assert main(["tune", "pid", "--preset", "physical", "--seed", "0", "--out",
                 str(out)]) == 0
    rep = json.loads((out / "report.json").read_text())
    assert rep["candidates"] == 60
    assert rep["tuning"]["best_cost"] < (1 - IMPROVES_BY) * rep["tuning"]["shipped_cost"]
    fair = rep["validation"]["without_shared_penalties"]
    assert fair["candidate"] < (1 - IMPROVES_BY) * fair["shipped"]
    assert rep["validation"]["kept"] == "tuned"
