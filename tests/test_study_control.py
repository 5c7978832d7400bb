"""The control study's off-nominal Monte Carlo: draws, verdicts, report files, executors."""

import json
import math

import numpy as np
import pytest
from scipy.stats import binomtest

from wievle_ocp import scenario_draws
from wievle_ocp.cli import main
from wievle_ocp.models.params import load_params
from wievle_ocp.provenance import version_info
from wievle_ocp.scenario import scenario_from_dict
from wievle_ocp.studies import control, offnominal


def _scenario(draw):
    return scenario_from_dict(json.loads(draw.scenario_json), source="draw")


@pytest.mark.parametrize("preset", ["thesis", "physical"])
def test_mismatch_draws_stay_in_their_ranges(preset):
    """The plant of every mismatch run against the controller's model, by independent
    quantities: drag coefficients x [0.7, 1.3], net buoyancy (B - W from VehicleParams)
    within +-1 N, the CG within 1 cm, the 12 V curve on the 12V-curve runs only."""
    model = load_params(preset)
    draws = scenario_draws.draw_family("mismatch", 12, preset, seed=5)
    assert {d.condition for d in draws} == {"preset-curve", "12V-curve"}
    for d in draws:
        sc = _scenario(d)
        plant, ctrl = sc.vehicle_params(), sc.controller_params()
        assert ctrl == model
        for name in ("force_coefficient", "moment_coefficient"):
            ratio = getattr(plant.drag, name) / getattr(model.drag, name)
            assert 0.7 <= ratio <= 1.3
        assert abs(plant.net_buoyancy_n - model.net_buoyancy_n) <= 1.0 + 1e-9
        assert np.linalg.norm(np.subtract(plant.mass.cg_m, model.mass.cg_m)) <= 0.01 + 1e-12
        assert (plant.thrusters.esc == "t200_12v") == (d.condition == "12V-curve")
        if d.condition == "12V-curve":
            assert plant.thrusters.t_fwd_n < model.thrusters.t_fwd_n


def test_draws_are_seeded_and_shared_by_every_controller():
    a = scenario_draws.draw_family("current", 6, "thesis", seed=1)
    assert a == scenario_draws.draw_family("current", 6, "thesis", seed=1)
    assert a != scenario_draws.draw_family("current", 6, "thesis", seed=2)
    for d in a:
        speed = float(d.condition.split()[0])
        assert np.linalg.norm(_scenario(d).current) == pytest.approx(speed)
    failures = scenario_draws.draw_family("failure", 4, "thesis", seed=0)
    faults = [_scenario(d).faults[0] for d in failures]
    assert {(f.known, f.health) for f in faults} == {(True, 0.0), (False, 0.0), (True, 0.5),
                                                    (False, 0.5)}
    assert all(f.at == scenario_draws.FAULT_AT_S for f in faults)
    flicker = [d for d in scenario_draws.draw_family("estimation", 6, "thesis", seed=0)
               if d.condition == "gps-flicker"]
    sc = _scenario(flicker[0])
    assert sc.initial_state[2] == 0.0 and sc.reference_steps[0].value[2] == 0.0
    assert sc.reference_steps[1].at == scenario_draws.SURFACE_HOLD_S


def test_a_case_that_raises_is_a_row_and_the_study_completes(tmp_path, monkeypatch):
    """A controller that cannot be built: its rows carry the error (nominal, profile and
    Monte Carlo), the other controller's rows are results and every file is written."""
    monkeypatch.setenv("WIEVLE_PROGRESS", "0")
    monkeypatch.setattr(control, "QUICK_SCENARIOS", ("pose-fig34",))
    monkeypatch.setattr(control, "QUICK_CONTROLLERS", ("pid", "open-loop"))
    monkeypatch.setattr(offnominal, "QUICK_DURATION_S", 12.0)
    control.write_report(tmp_path / "s", quick=True, jobs=1, runs=1)
    data = json.loads((tmp_path / "s" / "report.json").read_text())
    assert data["version"] == version_info()
    assert json.loads((tmp_path / "s" / "timing.json").read_text())["version"] == version_info()
    assert "open-loop" in data["cases"]["pose-fig34/open-loop"]["error"]
    assert "error" not in data["cases"]["pose-fig34/pid"]
    bad = [r for r in data["runs"] if r["controller"] == "open-loop"]
    good = [r for r in data["runs"] if r["controller"] == "pid"]
    assert len(bad) == len(good) == len(scenario_draws.FAMILIES)
    assert all("error" in r and not r["success"] for r in bad)
    assert all("error" not in r for r in good)
    assert data["monte_carlo"]["current"]["open-loop"]["errors"] == 1
    assert "raised" in (tmp_path / "s" / "report.md").read_text()


def test_an_interrupted_study_leaves_the_previous_results_whole(tmp_path, monkeypatch):
    monkeypatch.setenv("WIEVLE_PROGRESS", "0")
    monkeypatch.setattr(control, "QUICK_SCENARIOS", ("pose-fig34",))
    monkeypatch.setattr(control, "QUICK_CONTROLLERS", ("pid",))
    out = tmp_path / "control"
    out.mkdir()
    (out / "report.json").write_text('{"old": true}\n')

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(control, "_markdown", interrupted)  # after the other files
    with pytest.raises(KeyboardInterrupt):
        control.write_report(out, quick=True, jobs=1, runs=0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["control"]
    assert sorted(p.name for p in out.iterdir()) == ["report.json"]
    assert json.loads((out / "report.json").read_text()) == {"old": True}


def test_quick_study_every_family_and_dask_gives_the_same_report(tmp_path, monkeypatch):
    """`wievle study control --quick` writes every family's tables, figures and the
    monte_carlo and verdict entries; a second run with the same seed and the first run's
    solve-time profile, on a Dask LocalCluster, writes the same report.json byte for byte."""
    monkeypatch.setenv("WIEVLE_PROGRESS", "0")
    first = tmp_path / "local"
    assert main(["study", "control", "--quick", "--jobs", "2", "--out", str(first)]) == 0
    data = json.loads((first / "report.json").read_text())
    md = (first / "report.md").read_text()
    assert set(data["monte_carlo"]) == set(scenario_draws.FAMILIES)
    keys = {"runs", "success_rate", "final_error_m_p50", "final_error_m_p95",
            "max_depth_deviation_m_p95", "settling_time_s_p50"}
    for family in scenario_draws.FAMILIES:
        assert set(data["monte_carlo"][family]) == set(control.QUICK_CONTROLLERS)
        for stats in data["monte_carlo"][family].values():
            assert keys <= set(stats) and stats["runs"] == control.QUICK_RUNS
            assert 0.0 <= stats["success_rate"] <= 1.0
        assert (first / f"mc_{family}.png").stat().st_size > 10_000
        assert f"### {family}" in md
    assert [v["family"] for v in data["verdict"]] == list(scenario_draws.FAMILIES)
    index_lines = control.index_headlines(first)          # what results/index.md prints
    for v in data["verdict"]:
        family = v["family"]
        for stats in data["monte_carlo"][family].values():
            # the 95 % Wilson interval of the family's successes, against scipy's
            ci = binomtest(stats["successes"], stats["runs"]).proportion_ci(method="wilson")
            assert stats["success_rate_ci95"] == pytest.approx([ci.low, ci.high], abs=1e-12)
        assert set(v["leaders"]) <= set(control.QUICK_CONTROLLERS)
        assert v["runner_up"] not in v["leaders"]
        # 2 runs cannot separate on success (their Wilson intervals always overlap)
        assert v["measure"] != "success"
        assert f"| {family} | all | {v['text']} |" in md
        assert f"- Verdict `{family}`: {v['text']}." in index_lines
        if v["outcome"] == "tied":
            assert v["text"].startswith("tied: " + ", ".join(v["leaders"]))
    # 2 runs: each metric is the runs themselves, no median / 95th percentile
    assert md.count("Each metric: the runs themselves") == len(scenario_draws.FAMILIES)
    assert "Each metric: median / 95th percentile" not in md
    # a dead thruster: the success rule waives yaw, so a success never failed on yaw
    assert all("yaw" not in r["failed_checks"] for r in data["runs"]
               if r["condition"].endswith("-h0") and "failed_checks" in r)
    timing = json.loads((first / "timing.json").read_text())
    assert set(timing["monte_carlo_controller_ms"]) == set(control.QUICK_CONTROLLERS)
    assert "controller_ms_median" not in json.dumps(data)

    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        control.write_report(tmp_path / "dask", quick=True, scheduler=cluster.scheduler_address,
                             profile=first / "compute_profile.json")
    assert (tmp_path / "dask" / "report.json").read_text() == (first / "report.json").read_text()


def test_bad_compute_profile_names_the_file_and_field(tmp_path):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"pid": {"median_ms": 0.1, "p95_ms": math.nan}}))
    with pytest.raises(control.ProfileError, match=r"p.json: pid.p95_ms"):
        control.load_profile(path, ["pid"])
    with pytest.raises(control.ProfileError, match=r"mpc-linear: missing"):
        control.load_profile(path, ["mpc-linear"])
    path.write_text("{not json")
    assert main(["study", "control", "--quick", "--compute-profile", str(path),
                 "--out", str(tmp_path / "x")]) == 2


# --------------------------------------------------------------------------- report text

def _row(scenario, controller, **metrics):
    return {"scenario": scenario, "controller": controller, **metrics}


def test_rates_sentence_reports_the_rates_the_cases_ran_at():
    rows = [_row("pose-fig35", "pid", controller_hz=100.0),
            _row("pose-fig35", "mpc-linear", controller_hz=10.0),
            _row("mpc-corridor", "mpc-linear", controller_hz=10.0),
            _row("pose-fig35", "nmpc", error="boom")]
    text = control.rates_sentence(rows)
    assert "called mpc-linear at 10 Hz; pid at 100 Hz" in text and "nmpc" not in text
    rows[0]["controller_hz"] = 50.0
    assert "pid at 50 Hz" in control.rates_sentence(rows)


def test_pid_thesis_is_described_only_when_it_was_flown():
    assert control.thesis_cascade_lines(control.CONTROLLERS)
    assert control.thesis_cascade_lines(control.QUICK_CONTROLLERS) == []


def test_wall_lines_split_the_controllers_at_the_stated_threshold():
    limit = control.WALL_CLEAR_M
    rows = [_row("mpc-corridor", "pid", max_wall_violation_m=2 * limit, time_in_wall_s=1.5),
            _row("mpc-corridor", "mpc-linear", max_wall_violation_m=0.5 * limit,
                 time_in_wall_s=0.0)]
    (line,) = control.wall_lines("mpc-corridor", rows)
    assert f"(< {limit:g} m): mpc-linear; in a wall: pid (" in line
    rows[0]["max_wall_violation_m"] = 0.0
    assert "in a wall: none" in control.wall_lines("mpc-corridor", rows)[0]
    assert "begins" not in control.wall_lines("mpc-corridor", rows)[0]
    assert control.wall_lines("mpc-wall-start", rows) == []
    rows[1]["start_wall_clearance_m"] = -0.12          # started 12 cm inside a wall
    assert "the run begins 0.12 m inside one" in control.wall_lines("mpc-corridor", rows)[0]


def test_translate_remark_follows_the_measured_depth_loss_and_pitch():
    def rows(lost4, lost6, pitch):
        return [_row("translate-30m", c, max_depth_deviation_m=lost4, max_pitch_deg=pitch)
                for c in ("mpc-linear", "nmpc-rt")] + [
            _row("translate-30m", "nmpc-6dof-rt", max_depth_deviation_m=lost6,
                 max_pitch_deg=1.0)]

    (pitched,) = control.translate_lines(rows(0.8, 0.2, 12.0))
    assert "lose 0.80-0.80 m where" in pitched and "pitches up to 12 deg" in pitched
    (level,) = control.translate_lines(rows(0.8, 0.2, 2.0))
    assert "with at most 2.0 deg of pitch" in level and "pitches up to" not in level
    (close,) = control.translate_lines(rows(0.3, 0.2, 12.0))
    assert close.endswith("nmpc-6dof-rt 0.20 m.")
    assert control.translate_lines([]) == []
