"""``wievle all``: every report and study on its defaults, and the index of the results.

In order: the controllability report (thesis and physical presets), every built-in
scenario simulated into ``OUT/sim/NAME`` (through the executor, with a summary table),
the control study on the thesis and on the physical vehicle, the EKF study, and
``OUT/index.md`` with the headline numbers and the wall time (:mod:`wievle_ocp.index`).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.executor import CaseFailure, run_cases
from wievle_ocp.index import ReportSummary, load_json, prose_number, write_index
from wievle_ocp.metrics import run_metrics
from wievle_ocp.progress import format_duration
from wievle_ocp.run_files import write_run
from wievle_ocp.scenario import Scenario, load_scenario, scenario_names
from wievle_ocp.simulate import simulate
from wievle_ocp.studies import control, controllability, ekf

#: Monte Carlo runs per family and controller of the control studies (``wievle study
#: control`` runs 20; the main job stays within about 10 minutes on two cores).
ALL_MC_RUNS = 2
#: Runs per configuration of the EKF study.
ALL_EKF_RUNS = 12


def run_scenario(scenario: Scenario, controller: str | None, out: Path,
                 estimator: str | None = None) -> dict:
    """Simulate a scenario and write its results (time series, metrics, figures) into
    ``out``; returns the metrics."""
    result = simulate(scenario, controller, estimator=estimator)
    metrics = run_metrics(result)
    write_run(result, out, metrics)
    return metrics


def _builtin_case(case: tuple[str, Path]) -> dict:
    """Simulate a built-in scenario into its folder (an executor case)."""
    name, out = case
    return run_scenario(load_scenario(name), None, out)


def _scenario_summary(rows: list[tuple[str, dict]]) -> str:
    lines = ["# Built-in scenarios", "", "Written by `wievle all`.", "",
             "| scenario | controller | final x, y, z [m] | final yaw [deg] | "
             "max depth deviation [m] | energy [J] |", "|---|---|---|---|---|---|"]
    for name, m in rows:
        fs = m["final_state"]
        depth = m["max_depth_deviation_m"]
        lines.append(
            f"| {name} | {m['controller']} | {fs['x']:.3f}, {fs['y']:.3f}, {fs['z']:.3f} | "
            f"{np.degrees(fs['psi']):.2f} | {'-' if depth is None else f'{depth:.3f}'} | "
            f"{m['energy_j']:.1f} |")
    return "\n".join(lines) + "\n"


def sim_headlines(folder: Path) -> list[str]:
    """The built-in scenarios' lines in ``results/index.md``, from their metrics.json:
    how many and by which controllers, the worst final position error of the pose
    scenarios, the largest depth deviation."""
    runs = {path.parent.name: load_json(path) for path in sorted(folder.glob("*/metrics.json"))}
    if not runs:
        return ["No `*/metrics.json` under it."]
    controllers = sorted({m["controller"] for m in runs.values()})
    lines = [f"- {len(runs)} scenarios, controllers: {', '.join(controllers)}."]
    pose = [(m["final_position_error_m"], name) for name, m in runs.items()   # pose only
            if m.get("final_position_error_m") is not None]
    if pose:
        err, name = max(pose)
        lines.append(f"- Pose scenarios ({len(pose)}): worst final position error "
                     f"{prose_number(err)} m (`{name}`).")
    depth = [(m["max_depth_deviation_m"], name) for name, m in runs.items()
             if m.get("max_depth_deviation_m") is not None]
    if depth:
        dev, name = max(depth)
        lines.append(f"- Largest depth deviation: {prose_number(dev)} m (`{name}`).")
    return lines


#: ``OUT/sim``: a folder per built-in scenario and the summary table (:func:`run_all`).
SIM_SUMMARY = ReportSummary("sim", sim_headlines, document="summary.md")
#: How each report of ``wievle all`` appears in ``OUT/index.md``, in the index's order
#: (the one place a study's summary is registered).
INDEX_SUMMARIES = (controllability.INDEX_SUMMARY, SIM_SUMMARY, control.INDEX_SUMMARY,
                   ekf.INDEX_SUMMARY)


def run_all(out: Path, quick: bool) -> float:
    """The main job into ``out`` (``quick``: every study in its --quick form); returns its
    wall time [s]."""
    tic = time.perf_counter()
    controllability.write_report(["thesis", "physical"], out / "controllability")
    print(f"report controllability: {out / 'controllability'}/report.md", flush=True)
    names = scenario_names()
    results = run_cases(_builtin_case, [(name, out / "sim" / name) for name in names],
                        label="all: built-in scenarios", describe=lambda c: c[0])
    rows = []
    for name, metrics in zip(names, results, strict=True):
        if isinstance(metrics, CaseFailure):
            raise RuntimeError(f"built-in scenario {name}: {metrics.error}")
        rows.append((name, metrics))
    atomic_write_text(out / "sim" / "summary.md", _scenario_summary(rows))
    print(f"wrote {out / 'sim' / 'summary.md'}", flush=True)
    # The full nmpc costs ~10x nmpc-rt per run: its Monte Carlo is `wievle study control`'s
    mc = None if quick else [c for c in control.CONTROLLERS if c != "nmpc"]
    runs = None if quick else ALL_MC_RUNS
    for preset, folder in (("thesis", "control"), ("physical", "control-physical")):
        control.write_report(out / folder, quick, preset=preset, runs=runs, mc_controllers=mc)
        print(f"study control: {out / folder}/report.md", flush=True)
    ekf.write_report(out / "ekf", None if quick else ALL_EKF_RUNS, quick=quick)
    print(f"study ekf: {out / 'ekf'}/report.md", flush=True)
    wall = time.perf_counter() - tic
    write_index(out, INDEX_SUMMARIES, wall)
    print(f"wrote {out / 'index.md'}; wievle all took {format_duration(wall)}")
    return wall
