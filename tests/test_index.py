"""results/index.md: sections, links and headline figures from a fake results folder, each
study's figures from the summary it declares."""

import json

from wievle_ocp.index import ReportSummary, load_json, write_index
from wievle_ocp.provenance import version_line
from wievle_ocp.studies.main_job import INDEX_SUMMARIES


def _put(path, content):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(content if isinstance(content, str) else json.dumps(content))


def _dof(rank, n, stabilisable=True):
    return {"controllable_rank": rank, "n_states": n, "stabilisable": stabilisable}


def _case(scenario, controller, err, wall=None):
    return {"scenario": scenario, "controller": controller, "final_position_error_m": err,
            "max_wall_violation_m": wall}


def _mission(err, pct, distance, nees):
    return {"final_error_m_median": err, "final_error_pct_distance": pct,
            "distance_m": distance, "nees_in_bounds_fraction": nees}


def _results(root):
    """A results folder as ``wievle all`` writes it, small, plus broken and unknown reports."""
    _put(root / "report.md", "# Not a section: the folder itself\n")
    _put(root / "controllability" / "report.md", "# Controllability report\n\ntext\n")
    _put(root / "controllability" / "report.json", {
        "thesis": {"dof6": _dof(8, 12), "dof4": _dof(8, 8),
                   "attainable_at_hover_n": {"surge": 24.36}},
        "physical": {"dof6": _dof(11, 12, False), "dof4": _dof(7, 8),
                     "attainable_at_hover_n": {"surge": 80.18}}})
    _put(root / "sim" / "summary.md", "# Built-in scenarios\n")
    _put(root / "sim" / "hover" / "metrics.json",
         {"controller": "pid", "final_position_error_m": 0.002,
          "max_depth_deviation_m": 0.4})
    _put(root / "sim" / "fig35" / "metrics.json",
         {"controller": "pid", "final_position_error_m": 0.05,
          "max_depth_deviation_m": 0.1})
    _put(root / "sim" / "surge" / "metrics.json",
         {"controller": "open-loop", "final_position_error_m": None,
          "max_depth_deviation_m": 1.25})
    _put(root / "control" / "report.md", "# PID vs MPC (thesis)\n")
    _put(root / "control" / "report.json", {
        "cases": {
            "fig35/pid": _case("fig35", "pid", 0.01),
            "fig35/nmpc": _case("fig35", "nmpc", 0.002),
            "corridor/pid": _case("corridor", "pid", 0.3, wall=2.5),
            "corridor/nmpc": _case("corridor", "nmpc", 0.004, wall=0.02),
            "corridor/lqr": {"scenario": "corridor", "controller": "lqr",
                             "error": "RuntimeError: boom"}},
        "monte_carlo": {
            "current": {"pid": {"runs": 20, "success_rate": 0.75},
                        "nmpc": {"runs": 20, "success_rate": 1.0}},
            "fault": {"pid": {"runs": 10, "success_rate": 0.4},
                      "nmpc": {"runs": 10, "success_rate": 0.9}}},
        "verdict": [{"family": "current", "outcome": "tied", "leaders": ["nmpc", "pid"],
                     "text": "tied: nmpc, pid (the runs do not separate them)"},
                    {"family": "fault", "outcome": "ahead", "leaders": ["nmpc"],
                     "text": "nmpc ahead of pid: 90 % against 40 % success (10 runs each)"}]})
    _put(root / "control-physical" / "report.md", "# PID vs MPC (physical)\n")
    _put(root / "control-physical" / "report.json", '{"fig35/pid": {"scenario": ')   # cut off
    _put(root / "ekf" / "report.md", "# EKF study\n")
    _put(root / "ekf" / "report.json", {
        "settings": {"runs": 4, "wall_s": 75.4, "processes": 2},
        "scenarios": {"station": {}, "transit": {}},
        "results": {
            "imu / mems": {"station": _mission(1051.2, None, 0.2, 0.1),
                           "transit": _mission(1395.0, 1395.0, 100.0, 0.0)},
            "imu+dvl / mems": {"station": _mission(0.12, None, 0.2, 0.97),
                               "transit": _mission(2.77, 2.77, 100.0, 0.99)}}})
    _put(root / "extra" / "report.md", "# Extra report\n")                      # no report.json
    _put(root / "studies" / "drift" / "report.md", "no heading here\n")
    _put(root / "studies" / "drift" / "report.json", {"a": 1, "b": [2]})
    _put(root / "control-odd" / "report.md", "# Odd\n")
    _put(root / "control-odd" / "report.json", {"verdict": [{"family": "x"}]})  # keys missing


def _sections(text):
    """Section heading -> its lines (without blanks)."""
    out, current = {}, None
    for line in text.splitlines():
        if line.startswith("## "):
            current = line[3:]
            out[current] = []
        elif current and line:
            out[current].append(line)
    return out


def test_index_sections_links_and_headlines(tmp_path):
    _results(tmp_path)
    path = write_index(tmp_path, INDEX_SUMMARIES, wall_time_s=512.3)
    assert path == tmp_path / "index.md"
    text = path.read_text()
    assert "Total wall time: 8m32s (512 s)." in text
    sections = _sections(text)
    assert list(sections) == [
        "controllability: Controllability report", "sim: Built-in scenarios",
        "control: PID vs MPC (thesis)", "control-odd: Odd",
        "control-physical: PID vs MPC (physical)", "ekf: EKF study", "extra: Extra report",
        "studies/drift"]
    assert sections["controllability: Controllability report"] == [
        "[controllability/report.md](controllability/report.md)",
        "- `thesis`: 6-DOF controllable rank 8 of 12 (stabilisable), 4-DOF 8 of 8; "
        "surge thrust left at hover 24.4 N.",
        "- `physical`: 6-DOF controllable rank 11 of 12 (NOT stabilisable), 4-DOF 7 of 8; "
        "surge thrust left at hover 80.2 N."]
    assert sections["sim: Built-in scenarios"] == [
        "[sim/summary.md](sim/summary.md)",
        "- 3 scenarios, controllers: open-loop, pid.",
        "- Pose scenarios (2): worst final position error 0.05 m (`fig35`).",
        "- Largest depth deviation: 1.25 m (`surge`)."]
    assert sections["control: PID vs MPC (thesis)"] == [
        "[control/report.md](control/report.md)",
        "- 5 cases (2 scenarios x 3 controllers), 1 failed: `corridor/lqr`.",
        "- Final position error: median 0.007 m over 4 cases, worst 0.3 m (`corridor/pid`).",
        "- Walls: 1 of 2 cases kept the hull out (< 0.02 m); deepest 2.5 m (`corridor/pid`).",
        "- Monte Carlo: 2 families x 2 controllers, 60 runs; success rate from 40 % "
        "(`fault/pid`) to 100 % (`current/nmpc`).",
        "- Verdict `current`: tied: nmpc, pid (the runs do not separate them).",
        "- Verdict `fault`: nmpc ahead of pid: 90 % against 40 % success (10 runs each)."]
    assert sections["ekf: EKF study"] == [
        "[ekf/report.md](ekf/report.md)",
        "- 4 Monte Carlo runs per configuration, 2 configurations, 1m15s on 2 processes.",
        "- station: median final error 0.12 m with `imu+dvl / mems`, NEES in its 99 % band "
        "97 % of the time; worst 1,051 m (`imu / mems`).",
        "- transit: median final error 2.77 m (2.8 % of 100 m) with `imu+dvl / mems`, NEES in "
        "its 99 % band 99 % of the time; worst 1,395 m (`imu / mems`)."]
    assert sections["studies/drift"] == [
        "[studies/drift/report.md](studies/drift/report.md)",
        "- report.json: 2 top-level entries (a, b)."]


def test_index_says_what_is_missing_or_malformed(tmp_path):
    _results(tmp_path)
    sections = _sections(write_index(tmp_path, INDEX_SUMMARIES).read_text())
    broken = sections["control-physical: PID vs MPC (physical)"]
    assert len(broken) == 2
    assert broken[1].startswith("No headline figures: the files of `control-physical/` are "
                                "malformed (ValueError: report.json is not valid JSON")
    assert sections["control-odd: Odd"][1] == ("No headline figures: the files of "
                                               "`control-odd/` are malformed (KeyError: 'text').")
    assert sections["extra: Extra report"] == [
        "[extra/report.md](extra/report.md)",
        "No headline figures: `extra/report.json` is missing."]


def test_index_without_reports_or_wall_time(tmp_path):
    (tmp_path / "sim").mkdir()
    text = write_index(tmp_path, INDEX_SUMMARIES).read_text()
    assert "Total wall time" not in text
    assert _sections(text) == {"sim": ["No `sim/summary.md`.", "No `*/metrics.json` under it."]}
    (tmp_path / "sim").rmdir()
    assert "No reports found." in write_index(tmp_path, INDEX_SUMMARIES).read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["index.md"]    # no temporary left


def test_each_study_describes_its_own_report(tmp_path):
    """Summaries declared here, not in the index: their sections in the summaries' order
    (variants included, a claimed folder listed even without its document), with the lines
    their own functions read; the reports no summary claims after them."""
    _put(tmp_path / "drift" / "report.md", "# Drift\n")
    _put(tmp_path / "drift" / "report.json", {"version": {"wievle-ocp": "9"}, "rate": 0.25})
    _put(tmp_path / "drift-physical" / "report.md", "# Drift (physical)\n")
    _put(tmp_path / "drift-physical" / "report.json", {"rate": 0.5})
    (tmp_path / "tank").mkdir()                                   # claimed, still empty
    _put(tmp_path / "aaa" / "report.md", "# Unclaimed\n")
    _put(tmp_path / "aaa" / "report.json", {"version": {"wievle-ocp": "9"}, "x": 1})

    def drift(folder):
        return [f"- rate {load_json(folder / 'report.json')['rate']}"]

    def tank(folder):
        return [f"- {len(list(folder.glob('*/log.csv')))} logs"]

    summaries = (ReportSummary("tank", tank, document="log.md"),
                 ReportSummary("drift", drift, variants=True))
    sections = _sections(write_index(tmp_path, summaries).read_text())
    assert sections == {
        "tank": ["No `tank/log.md`.", "- 0 logs"],
        "drift: Drift": ["[drift/report.md](drift/report.md)", "- rate 0.25"],
        "drift-physical: Drift (physical)": ["[drift-physical/report.md](drift-physical/"
                                             "report.md)", "- rate 0.5"],
        "aaa: Unclaimed": ["[aaa/report.md](aaa/report.md)",
                           "- report.json: 1 top-level entries (x)."]}   # version aside
    assert list(sections) == ["tank", "drift: Drift", "drift-physical: Drift (physical)",
                              "aaa: Unclaimed"]


def test_without_summaries_the_index_knows_no_study(tmp_path):
    """The harness alone: every report gets the generic line, the sim folder (no report.md,
    no summary) is not a section; the index names the toolkit that wrote it."""
    _results(tmp_path)
    text = write_index(tmp_path).read_text()
    sections = _sections(text)
    assert "sim: Built-in scenarios" not in sections
    assert sections["controllability: Controllability report"][1:] == [
        "- report.json: 2 top-level entries (thesis, physical)."]
    assert sections["ekf: EKF study"][1:] == [
        "- report.json: 3 top-level entries (settings, scenarios, results)."]
    assert f"when this index was written, by {version_line()}." in text
