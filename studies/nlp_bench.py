"""``wievle bench nlp``: nmpc's plans against the converged OCP, and what converging costs.

``nmpc`` (observer off) flies ``pose-fig35`` in the closed-loop harness. At every control
step the same OCP (same state, the same governed reference) is also solved to IPOPT's
tolerance by :class:`controllers.nmpc_reference.ReferenceOCP`, warm-started from its own
previous solution. Per step this records nmpc's status and SQP iterations, IPOPT's
iterations, and the difference between the two first thrusts and the two plans [N].
The figures show what a step that stops at ``max_iter`` costs in plan quality, and how
many Newton-type iterations a method with an exact Hessian and a globalised line search
needs on this NLP (docs/mpc.md, "Why nmpc stops at max_iter"). Timings are medians with
p95 and max; nothing here is asserted in tests.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np

from controllers.linear_mpc import REF_DEPTH_MARGIN_M
from controllers.mpc_config import MPCConfig, load_mpc_config
from controllers.nmpc import NonlinearMPC
from controllers.nmpc_reference import ReferenceOCP
from models.dynamics import DOF4_IN_DOF6
from models.environment import Environment
from wievle_ocp.results import atomic_write_text
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate

SCENARIO = "pose-fig35"


def governed_reference(x: np.ndarray, reference: np.ndarray, config: MPCConfig,
                       env: Environment) -> np.ndarray:
    """The reference the C step plans for (``wievle_ctrl.c``, ``wievle_ctrl_step``): a
    target farther than ``position_cap_m`` brought within it along the line to it, its
    depth inside the allowed depths by REF_DEPTH_MARGIN_M, the yaw unchanged."""
    ref = np.array(reference, dtype=float)
    offset = ref[0:3] - x[0:3]
    dist = float(np.linalg.norm(offset))
    if dist > config.position_cap_m:
        ref[0:3] = x[0:3] + offset * (config.position_cap_m / dist)
    depth_min = max(env.depth_min_m, config.depth_min_m)
    ref[2] = min(max(ref[2], depth_min + REF_DEPTH_MARGIN_M),
                 env.depth_max_m - REF_DEPTH_MARGIN_M)
    return ref


def model_state(x: np.ndarray, ref: np.ndarray, nu_max: np.ndarray) -> np.ndarray:
    """The C step's 4-DOF model state of the 6-DOF state x: yaw within pi of the reference's,
    velocities clipped into the prediction's bounds."""
    x4 = np.array(x[list(DOF4_IN_DOF6)], dtype=float)
    x4[3] = ref[3] + math.remainder(x4[3] - ref[3], 2.0 * math.pi)
    x4[4:8] = np.clip(x4[4:8], -nu_max, nu_max)
    return x4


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
        plan = self.inner.plan
        self.rows.append({
            "status": self.inner.last_status, "sqp_iterations": self.inner.last_iterations,
            "ipopt_iterations": best.iterations, "ipopt_status": best.status,
            "ipopt_ms": best.solve_s * 1e3,
            "first_thrust_diff_n": float(np.abs(plan[0] - best.plan[0]).max())
            if plan is not None else math.nan,
            "plan_diff_n": float(np.abs(plan - best.plan).max())
            if plan is not None else math.nan,
            "cost": best.cost,
            "cost_excess": self.oracle.plan_cost(x4, ref, plan) - best.cost
            if plan is not None else math.nan})
        return cmd


def _spread(values: list[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "p95": float(np.percentile(v, 95)),
            "max": float(v.max())}


def run(json_path: str | None = None) -> dict[str, object]:
    """Run the bench, print its table and return (and optionally write) the figures."""
    scenario = load_scenario(SCENARIO)
    params, env = scenario.vehicle_params(), scenario.environment
    config = replace(load_mpc_config(params.name), disturbance_time_s=0.0)
    log = OracleLog(NonlinearMPC(params, config, env), ReferenceOCP(params, config), env)
    print(f"bench nlp: nmpc (observer off) on '{scenario.name}' ({scenario.duration:.0f} s), "
          f"each step's OCP also solved by IPOPT (tol 1e-8, warm-started)")
    simulate(scenario, log)
    rows = log.rows
    failed = sum(r["ipopt_status"] != "Solve_Succeeded" for r in rows)
    report: dict[str, object] = {
        "scenario": scenario.name, "steps": len(rows), "ipopt_failed": failed,
        "ipopt_iterations": _spread([r["ipopt_iterations"] for r in rows]),
        "ipopt_ms": _spread([r["ipopt_ms"] for r in rows])}
    by_status: dict[str, list[dict[str, object]]] = defaultdict(list)
    for r in rows:
        by_status[str(r["status"])].append(r)
    print(f"  IPOPT: iterations median {report['ipopt_iterations']['median']:.0f}, p95 "
          f"{report['ipopt_iterations']['p95']:.0f}, max {report['ipopt_iterations']['max']:.0f}"
          f"; {report['ipopt_ms']['median']:.0f} ms median per solve; {failed} of "
          f"{len(rows)} not converged")
    print(f"  {'nmpc status':12s} {'steps':>6s} {'SQP it':>7s} {'IPOPT it':>9s}   "
          f"{'|T0 - T0*| [N] med/p95/max':>27s}   {'plan max|T - T*| [N] med/p95/max':>32s}   "
          f"{'J*':>8s} {'J - J* med/p95/max':>24s}")
    for status, group in sorted(by_status.items()):
        first = _spread([r["first_thrust_diff_n"] for r in group])
        whole = _spread([r["plan_diff_n"] for r in group])
        excess = _spread([r["cost_excess"] for r in group])
        optimum = float(np.median([r["cost"] for r in group]))
        report[status] = {"steps": len(group),
                          "sqp_iterations_median": float(np.median(
                              [r["sqp_iterations"] for r in group])),
                          "ipopt_iterations": _spread([r["ipopt_iterations"] for r in group]),
                          "first_thrust_diff_n": first, "plan_diff_n": whole,
                          "cost_excess": excess, "cost_median": optimum}
        print(f"  {status:12s} {len(group):6d} {report[status]['sqp_iterations_median']:7.0f} "
              f"{report[status]['ipopt_iterations']['median']:9.0f}   "
              f"{first['median']:9.3f} {first['p95']:7.3f} {first['max']:7.3f}    "
              f"{whole['median']:10.3f} {whole['p95']:9.3f} {whole['max']:9.3f}    "
              f"{optimum:8.3g} {excess['median']:8.3g} {excess['p95']:7.3g} {excess['max']:7.3g}")
    print("  T0 - T0*: nmpc's first thrust minus the converged one (max over the thrusters); "
          "plan: the same over the whole plan; J*: the optimum's cost (median); J - J*: the "
          "OCP's cost of nmpc's plan (states rolled out) above it")
    if json_path:
        atomic_write_text(Path(json_path), json.dumps(report, indent=2) + "\n")
    return report
