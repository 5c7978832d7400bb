"""``wievle bench sim``: real-time factors of whole simulated runs.

Open-loop ``hover`` (60 s, plant RK4 at the scenario's rate) with the interpreted and the
compiled CasADi plant, and the closed loop of ``pose-fig35`` on the ``physical`` vehicle
with ``pid`` and ``nmpc-rt`` (the plant as ``wievle sim`` runs it). Each variant is built
(and compiled) once outside the timing, then run ``runs`` times; the figures are medians
with p10 and p90 of the same run.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.provenance import with_version
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate


def percentiles(samples: list[float]) -> str:
    """'median M, p10 A, p90 B' of the samples."""
    a = np.asarray(samples)
    return (f"median {np.median(a):.4g}, p10 {np.percentile(a, 10):.4g}, "
            f"p90 {np.percentile(a, 90):.4g}")


def run(runs: int, json_path: str | None = None) -> dict[str, Any]:
    """Run the bench, print it and return (and optionally write) the figures."""
    hover = load_scenario("hover")
    closed = load_scenario("pose-fig35").with_preset("physical")
    cases = [("hover", "open-loop", hover, None, False)]
    if shutil.which(os.environ.get("CC", "cc")):
        cases.append(("hover", "open-loop", hover, None, True))
    cases += [("pose-fig35 physical", "pid", closed, "pid", None),
              ("pose-fig35 physical", "nmpc-rt", closed, "nmpc-rt", None)]
    print(f"bench sim: wall time of whole runs, {runs} runs per variant, plant RK4 at "
          f"{hover.plant_hz:.0f} Hz (closed loop: the plant compiled as `wievle sim` runs it)")
    report: dict[str, Any] = {}
    for label, name, scenario, controller, jit in cases:
        simulate(scenario, controller, jit=jit)  # build (and compile) once, outside the timing
        walls = []
        for _ in range(runs):
            tic = time.perf_counter()
            simulate(scenario, controller, jit=jit)
            walls.append(time.perf_counter() - tic)
        factors = [scenario.duration / w for w in walls]
        plant = {False: "interpreted plant", True: "compiled plant", None: "default plant"}[jit]
        key = f"{label} {name} ({plant})"
        print(f"  {key}: {scenario.duration:.0f} s simulated; real-time factor "
              f"{percentiles(factors)}")
        report[key] = {"wall_s": walls, "real_time_factor_median": float(np.median(factors))}
    report["rtf_pid"] = report["pose-fig35 physical pid (default plant)"][
        "real_time_factor_median"]
    report["rtf_nmpc_rt"] = report["pose-fig35 physical nmpc-rt (default plant)"][
        "real_time_factor_median"]
    print(f"closed loop: pid {report['rtf_pid']:.0f}x, nmpc-rt {report['rtf_nmpc_rt']:.0f}x "
          "real time (medians)")
    if json_path:
        atomic_write_text(Path(json_path), json.dumps(with_version(report), indent=2) + "\n")
    return report
