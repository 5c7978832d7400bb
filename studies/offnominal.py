"""Where each controller breaks: the off-nominal Monte Carlo of ``wievle study control``.

Five families of seeded runs, each flown by every controller with the same draws (paired
comparison): the same target, the same plant and the same sensor errors for every
controller of a run.

The families (``mismatch``, ``estimation``, ``failure``, ``compute``, ``current``) and
their seeded draws are :mod:`wievle_ocp.scenario_draws`'s (``wievle tune --mismatch``
flies the mismatch family too); this module flies them and judges the runs.

A run succeeds when the final position error is below 0.1 m, the final yaw error below
2 deg (not asked of a dead thruster: three thrusters cannot hold four DOF), the hull never
more than 1 cm inside a wall, and the depth within 0.5 m of its reference once reached.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.models.rotations import wrap_angle
from wievle_ocp.scenario import scenario_from_dict
from wievle_ocp.scenario_draws import SLOWDOWN, RunDraw, base_raw
from wievle_ocp.simulate import simulate
from wievle_ocp.studies.verdicts import wilson_interval

QUICK_TARGETS = ("pose-fig34",)
QUICK_DURATION_S = 30.0     # pose-fig34 settles in ~20 s; the quick study cuts its runs here
SUCCESS_POSITION_M = 0.1
SUCCESS_YAW_DEG = 2.0
SUCCESS_DEPTH_M = 0.5
SUCCESS_WALL_M = 0.01
PROFILE_SCENARIO = "pose-fig35"
PROFILE_DURATION_S = 15.0
# the per-run metrics summarised by their median and 95th percentile
SUMMARY_METRICS = ("final_error_m", "final_yaw_error_deg", "settling_time_s",
                   "max_depth_deviation_m", "max_wall_violation_m", "energy_j",
                   "saturation_fraction", "compute_overruns")


@dataclass(frozen=True)
class McCase:
    """A run flown by one controller (what a worker receives)."""

    draw: RunDraw
    controller: str
    compute: Mapping[str, Any] | None = None

    def __str__(self) -> str:
        return f"{self.draw.family}/{self.draw.run} {self.draw.target} {self.controller}"


def compute_table(profile: Mapping[str, float]) -> dict[str, Any]:
    """The ``[compute]`` table of the compute family for a controller's solve-time
    profile ``{"median_ms", "p95_ms"}`` (this machine)."""
    return {"delay": {"median_ms": float(profile["median_ms"]),
                      "p95_ms": float(profile["p95_ms"])},
            "slowdown": SLOWDOWN}


def profile_case(case: tuple[str, str]) -> dict[str, float]:
    """Solve-time profile of one controller: median and 95th percentile of its call time
    [ms] over the first ``PROFILE_DURATION_S`` of ``PROFILE_SCENARIO`` (worker function)."""
    controller, preset = case
    raw = base_raw(PROFILE_SCENARIO, preset)
    raw["duration"] = PROFILE_DURATION_S
    result = simulate(scenario_from_dict(raw, source=PROFILE_SCENARIO), controller)
    ms = result.controller_time_s * 1e3
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95))}


def run_case(case: McCase) -> dict[str, Any]:
    """Fly one run with one controller; the row of the report (worker function).

    A controller or plant that raises is a result: the row carries the error.
    """
    d = case.draw
    row: dict[str, Any] = {"family": d.family, "condition": d.condition, "run": d.run,
                           "target": d.target, "controller": case.controller}
    raw = json.loads(d.scenario_json)
    if case.compute is not None:
        raw["compute"] = dict(case.compute)
    try:
        result = simulate(scenario_from_dict(raw, source=f"{d.family}/{d.run}"),
                          case.controller)
    except Exception as exc:  # a controller that blows up is a result of the study
        row.update(success=False, error=f"{type(exc).__name__}: {exc}")
        return row
    m = compute_metrics(result)
    ref = result.reference[-1]
    final = result.x[-1]
    errors = {"x": abs(final[0] - ref[0]), "y": abs(final[1] - ref[1]),
              "z": abs(final[2] - ref[2]),
              "yaw": math.degrees(abs(float(wrap_angle(final[5] - ref[3]))))}
    dead = d.family == "failure" and d.condition.endswith("-h0")
    depth_dev = m["max_depth_deviation_m"]
    wall = m["max_wall_violation_m"] or 0.0
    checks = {
        "position": m["final_position_error_m"] < SUCCESS_POSITION_M,
        "yaw": dead or m["final_yaw_error_deg"] < SUCCESS_YAW_DEG,
        "wall": wall <= SUCCESS_WALL_M,
        "depth": depth_dev is not None and depth_dev <= SUCCESS_DEPTH_M,
    }
    tolerance = {"x": SUCCESS_POSITION_M, "y": SUCCESS_POSITION_M, "z": SUCCESS_POSITION_M,
                 "yaw": SUCCESS_YAW_DEG}
    # the DOF furthest out of its tolerance: what the controller gave up (if any)
    worst = max(errors, key=lambda k: errors[k] / tolerance[k])
    row.update(
        success=all(checks.values()),
        failed_checks=[k for k, ok in checks.items() if not ok],
        gave_up=worst if errors[worst] > tolerance[worst] else None,
        final_error_m=m["final_position_error_m"],
        final_yaw_error_deg=m["final_yaw_error_deg"],
        settling_time_s=m["settling_time_s"],
        max_depth_deviation_m=depth_dev,
        max_wall_violation_m=wall,
        energy_j=m["energy_j"],
        saturation_fraction=m["saturation_fraction"],
        compute_overruns=m["compute_overruns"],
        controller_ms_median=m["controller_ms_median"],
    )
    x_hat = getattr(result, "x_hat", None)
    if x_hat is not None:
        # what the controller achieved on its estimate, and how wrong the estimate was
        row["estimate_error_m"] = float(np.linalg.norm(x_hat[-1, 0:3] - ref[0:3]))
        row["navigation_error_m"] = float(np.linalg.norm(x_hat[-1, 0:3] - final[0:3]))
    return row


# --------------------------------------------------------------------------- summaries

def _percentile(values: Sequence[float | None], q: float) -> float | None:
    """q-th percentile of the values; a missing value (never settled, never reached its
    depth) counts as +inf, so a percentile that lands on one is None."""
    if not values:
        return None
    arr = np.array([np.inf if v is None else v for v in values], dtype=float)
    p = float(np.percentile(arr, q, method="higher"))
    return None if math.isinf(p) else p


def summarise(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Per-controller statistics of one family's rows (deterministic numbers only: the
    controller's wall time goes to ``timing.json``); the success rate with its 95 % Wilson
    interval ``success_rate_ci95`` = [low, high]."""
    done = [r for r in rows if "error" not in r]
    gave_up: dict[str, int] = {}
    for r in done:
        if r["gave_up"]:
            gave_up[r["gave_up"]] = gave_up.get(r["gave_up"], 0) + 1
    successes = sum(bool(r["success"]) for r in rows)
    out: dict[str, Any] = {
        "runs": len(rows),
        "errors": len(rows) - len(done),
        "successes": successes,
        "success_rate": successes / len(rows) if rows else 0.0,
        "success_rate_ci95": list(wilson_interval(successes, len(rows))) if rows else None,
        "gave_up": gave_up,
    }
    metrics = list(SUMMARY_METRICS)
    if done and "navigation_error_m" in done[0]:
        metrics += ["navigation_error_m", "estimate_error_m"]
    for key in metrics:
        values = [r[key] for r in done]
        out[f"{key}_p50"] = _percentile(values, 50)
        out[f"{key}_p95"] = _percentile(values, 95)
    return out
