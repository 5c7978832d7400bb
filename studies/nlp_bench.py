"""``wievle bench nlp``: nmpc's plans against the best OCP solution found, and its cost.

``nmpc`` (observer off) flies ``pose-fig35`` in the closed-loop harness. At every control
step the same OCP (the same state and governed reference) is also solved by
:class:`wievle_ocp.controllers.nmpc_reference.ReferenceOCP` with IPOPT, cold from hover and warm
from its previous best solution, keeping the lower cost (the OCP is not convex: the best local
minimum found). Per step this records nmpc's status and SQP iterations, IPOPT's iterations
of both solves, and how far nmpc's first thrust, plan [N] and cost are from that
solution. The figures show what a step stopped at ``max_iter`` gives up, and how many
iterations a globalised exact-Hessian method needs on this NLP warm-started along the loop
(docs/mpc.md, "What the iterations stall on"). Timings are medians with p95 and
max; the bench's figures are not asserted in tests.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.controllers.nmpc import NonlinearMPC
from wievle_ocp.controllers.nmpc_reference import ReferenceOCP, governed_reference, model_state
from wievle_ocp.models.environment import Environment
from wievle_ocp.provenance import with_version
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate

SCENARIO = "pose-fig35"
#: The statuses whose plan starts at this step (after a fallback it is a shifted old one).
_PLANNED = ("ok", "maxiter")


class OracleLog:
    """Pass-through controller: steps ``nmpc`` and solves each step's OCP with IPOPT."""

    def __init__(self, controller: NonlinearMPC, oracle: ReferenceOCP, env: Environment
                 ) -> None:
        self.inner, self.oracle, self.env = controller, oracle, env
        self.name, self.dt = controller.name, controller.dt
        self.rows: list[dict[str, object]] = []

    def reset(self, x0: np.ndarray) -> None:
        self.inner.reset(x0)

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        cmd = self.inner.step(t, x_hat, reference)
        ref = governed_reference(x_hat, reference, self.inner.config, self.env)
        x4 = model_state(x_hat, ref, self.inner.nu_max)
        best = self.oracle.solve(x4, ref)
        plan = self.inner.plan if self.inner.last_status in _PLANNED else None
        self.rows.append({
            "status": self.inner.last_status, "sqp_iterations": self.inner.last_iterations,
            "ipopt_status": best.status, "from_warm": best.from_warm,
            "ipopt_iterations_warm": best.iterations_warm,
            "ipopt_iterations_cold": best.iterations_cold, "ipopt_ms_warm": best.solve_ms_warm,
            "ipopt_ms_cold": best.solve_ms_cold, "cost": best.cost,
            "first_thrust_diff_n": math.nan if plan is None else
            float(np.abs(plan[0] - best.plan[0]).max()),
            "plan_diff_n": math.nan if plan is None else float(np.abs(plan - best.plan).max()),
            "cost_excess": math.nan if plan is None else
            self.oracle.plan_cost(x4, ref, plan) - best.cost})
        return cmd


def _warm_solved(rows: list[dict[str, object]]) -> list[dict[str, object]]:
    """The steps that had a warm solve (all but the first, and any after a failed one)."""
    return [r for r in rows if math.isfinite(r["ipopt_ms_warm"])]


def _spread(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return {"median": math.nan, "p95": math.nan, "max": math.nan}
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def run(json_path: str | None = None) -> dict[str, object]:
    """Run the bench, print its table and return (and optionally write) the figures."""
    scenario = load_scenario(SCENARIO)
    params, env = scenario.vehicle_params(), scenario.environment
    config = replace(load_mpc_config(params.name), disturbance_time_s=0.0)
    log = OracleLog(NonlinearMPC(params, config, env), ReferenceOCP(params, config), env)
    print(f"bench nlp: nmpc (observer off) on '{scenario.name}' ({scenario.duration:.0f} s); "
          f"each step's OCP also solved by IPOPT (tol 1e-8), cold and warm, the lower cost "
          f"kept")
    simulate(scenario, log)
    rows = log.rows
    failed = sum(r["ipopt_status"] != "Solve_Succeeded" for r in rows)
    warm_rows = _warm_solved(rows)
    report: dict[str, object] = {
        "scenario": scenario.name, "steps": len(rows), "ipopt_failed": failed,
        "best_from_warm": int(sum(bool(r["from_warm"]) for r in rows)),
        "ipopt_iterations_warm": _spread([r["ipopt_iterations_warm"] for r in warm_rows]),
        "ipopt_ms_warm": _spread([r["ipopt_ms_warm"] for r in warm_rows]),
        "ipopt_iterations_cold": _spread([r["ipopt_iterations_cold"] for r in rows]),
        "ipopt_ms_cold": _spread([r["ipopt_ms_cold"] for r in rows])}
    w, c = report["ipopt_iterations_warm"], report["ipopt_iterations_cold"]
    print(f"  IPOPT iterations, warm: median {w['median']:.0f}, p95 {w['p95']:.0f}, max "
          f"{w['max']:.0f} ({report['ipopt_ms_warm']['median']:.0f} ms median per solve); "
          f"cold: median {c['median']:.0f}, p95 {c['p95']:.0f}, max {c['max']:.0f} "
          f"({report['ipopt_ms_cold']['median']:.0f} ms); the warm solve was the better on "
          f"{report['best_from_warm']} of {len(rows)} steps; {failed} steps without a "
          f"converged solve")
    by_status: dict[str, list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        by_status[str(r["status"])].append(r)
    print(f"  {'nmpc status':12s} {'steps':>6s} {'SQP it':>7s} {'IPOPT warm it':>14s}   "
          f"{'|T0 - T0*| [N] med/p95/max':>27s}   {'plan max|T - T*| [N] med/p95/max':>32s}   "
          f"{'J*':>8s} {'J - J* med/p95/max':>24s}")
    for status, group in sorted(by_status.items()):
        first = _spread([r["first_thrust_diff_n"] for r in group])
        whole = _spread([r["plan_diff_n"] for r in group])
        excess = _spread([r["cost_excess"] for r in group])
        warm_it = _spread([r["ipopt_iterations_warm"] for r in _warm_solved(group)])
        optimum = float(np.median([r["cost"] for r in group]))
        report[status] = {"steps": len(group),
                          "sqp_iterations_median": float(np.median(
                              [r["sqp_iterations"] for r in group])),
                          "ipopt_iterations_warm": warm_it,
                          "first_thrust_diff_n": first, "plan_diff_n": whole,
                          "cost_excess": excess, "cost_median": optimum}
        print(f"  {status:12s} {len(group):6d} {report[status]['sqp_iterations_median']:7.0f} "
              f"{warm_it['median']:8.0f} ({warm_it['p95']:.0f})   "
              f"{first['median']:9.3f} {first['p95']:7.3f} {first['max']:7.3f}    "
              f"{whole['median']:10.3f} {whole['p95']:9.3f} {whole['max']:9.3f}    "
              f"{optimum:8.3g} {excess['median']:8.3g} {excess['p95']:7.3g} {excess['max']:7.3g}")
    print("  T0 - T0*: nmpc's first thrust minus the best solution's (max over the thrusters; "
          "steps that planned); plan: the same over the whole plan; J*: the best solution's "
          "cost (median); J - J*: the OCP's cost of nmpc's plan (states rolled out) above "
          "it; IPOPT warm it: median (p95)")
    if json_path:
        atomic_write_text(Path(json_path), json.dumps(with_version(report), indent=2) + "\n")
    return report
