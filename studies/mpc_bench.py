"""``wievle bench mpc``: time per step, iterations and construction of every MPC variant.

Each variant flies ``pose-fig35`` (thesis preset, horizon and weights of
``controllers/mpc/thesis.toml``) in the closed-loop harness; per step it records the wall
time of the controller call as the harness sees it, the time inside the compiled C step,
the SQP (or ADMM) iterations and the status. Construction is timed in fresh processes:
cold with an empty compile cache (code generation and every compile), then warm with that
cache (what every later construction on the machine costs). Timings are medians with
p95 and max of the same run; nothing here is asserted in tests (the machines are shared).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.controllers import LinearMPC, LQRController, NonlinearMPC
from wievle_ocp.controllers.disturbance import DisturbanceObserver
from wievle_ocp.controllers.mpc_config import MPCConfig, load_mpc_config
from wievle_ocp.models.validation import InputError
from wievle_ocp.provenance import with_version
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate

SCENARIO = "pose-fig35"


class StepLog:
    """Pass-through controller recording the iterations and C-step time of every step."""

    def __init__(self, controller: object) -> None:
        self.inner, self.name, self.dt = controller, controller.name, controller.dt
        self.iterations: list[int] = []
        self.inside_ms: list[float] = []
        self.model_ms: list[float] = []
        self.qp_ms: list[float] = []

    def reset(self, x0: np.ndarray) -> None:
        self.inner.reset(x0)

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        cmd = self.inner.step(t, x_hat, reference)
        self.iterations.append(getattr(self.inner, "last_iterations", 0))
        self.inside_ms.append(getattr(self.inner, "last_solve_ms", math.nan))
        timing = getattr(self.inner, "timing_ms", None)
        model, qp = timing() if timing is not None else (math.nan, math.nan)
        self.model_ms.append(model)
        self.qp_ms.append(qp)
        return cmd


def builders(config: MPCConfig) -> dict[str, Callable[[], object]]:
    """A constructor per variant, for the bench scenario's vehicle and constraints."""
    scenario = load_scenario(SCENARIO)
    params, env = scenario.vehicle_params(), scenario.environment
    dt_lqr = 1.0 / scenario.controller_hz
    return {"nmpc": lambda: NonlinearMPC(params, config, env),
            "nmpc-rt": lambda: NonlinearMPC(params, config, env, real_time=True),
            "nmpc-6dof-rt": lambda: NonlinearMPC(params, replace(config, dof=6), env,
                                                 real_time=True),
            "mpc-linear": lambda: LinearMPC(params, config, env),
            "lqr": lambda: LQRController(params, dt_lqr, config)}


def construction_s(variant: str, cache: Path, osqp_eps: float | None) -> float:
    """Construction time of a variant in a fresh process with this compile cache [s]."""
    code = ("import sys, time\nfrom wievle_ocp.studies.mpc_bench import bench_config, builders\n"
            f"build = builders(bench_config({osqp_eps!r}))[{variant!r}]\n"
            "tic = time.perf_counter()\nbuild()\nprint(time.perf_counter() - tic)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "WIEVLE_CACHE_DIR": str(cache)}, check=True)
    return float(done.stdout.strip().splitlines()[-1])


def bench_config(osqp_eps: float | None) -> MPCConfig:
    """The bench's MPC settings: the preset's, with another OSQP tolerance if given."""
    config = load_mpc_config(load_scenario(SCENARIO).vehicle_params().name)
    if osqp_eps is None:
        return config
    if not (math.isfinite(osqp_eps) and osqp_eps > 0.0):
        raise InputError(f"--osqp-eps: must be a positive number, got {osqp_eps}")
    return replace(config, osqp_eps=osqp_eps)


def observer_us(params: object, dt: float, states: np.ndarray, thrust: np.ndarray
                ) -> dict[str, float]:
    """Time of one step (update + record) of the Python disturbance observer the LQR uses,
    along a logged run [us] (the MPCs run theirs inside the C step)."""
    observer = DisturbanceObserver(params, dt, 1.0)
    us = []
    for x, t in zip(states, thrust, strict=True):
        tic = time.perf_counter()
        observer.update(x)
        observer.record(x, t)
        us.append((time.perf_counter() - tic) * 1e6)
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95))}


def _variant_run(name: str, build: Callable[[], object], scenario: object
                 ) -> tuple[dict[str, object], object]:
    """One closed-loop run of a variant: its per-step figures and the run's result."""
    log = StepLog(build())
    result = simulate(scenario, log)
    ms = result.controller_time_s * 1e3
    counts = dict(getattr(log.inner, "status_counts", {}))
    steps = max(1, sum(counts.values()))
    in_c = name != "lqr"
    row = {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
           "max_ms": float(ms.max()),
           "inside_c_median_ms": float(np.nanmedian(log.inside_ms)) if in_c else None,
           "model_median_ms": float(np.nanmedian(log.model_ms)) if in_c else None,
           "qp_median_ms": float(np.nanmedian(log.qp_ms)) if in_c else None,
           "iterations_median": float(np.median(log.iterations)),
           "maxiter_fraction": counts.get("maxiter", 0) / steps, "statuses": counts}
    return row, result


def _combined(rows: list[dict[str, object]]) -> dict[str, object]:
    """The runs of a variant as one row: the median over the runs of each timing (so
    ``max_ms`` is the median of the runs' maxima) and of the iterations, the statuses summed
    over the runs and ``maxiter_fraction`` from those sums, with the per-run medians and
    p95s alongside."""
    row = dict(rows[0])
    for key, value in rows[0].items():
        if isinstance(value, float):
            row[key] = float(np.median([r[key] for r in rows]))
    counts: Counter[str] = Counter()
    for r in rows:
        counts.update(r["statuses"])
    row["statuses"] = dict(counts)
    row["maxiter_fraction"] = counts.get("maxiter", 0) / max(1, sum(counts.values()))
    row["median_ms_runs"] = [r["median_ms"] for r in rows]
    row["p95_ms_runs"] = [r["p95_ms"] for r in rows]
    return row


def run(osqp_eps: float | None = None, cold: bool = True, json_path: str | None = None,
        runs: int = 1) -> dict[str, object]:
    """Run the bench (``runs`` closed-loop runs per variant, taken in turn so that the
    machine's load moves them alike), print its table and return (and optionally write)
    the figures."""
    config = bench_config(osqp_eps)
    scenario = load_scenario(SCENARIO)
    print(f"bench mpc: '{scenario.name}' ({scenario.duration:.0f} s), horizon {config.horizon}"
          f" steps, dt {config.dt_s} s (lqr at {scenario.controller_hz:.0f} Hz), "
          f"OSQP tolerance {config.osqp_eps:g}, {runs} run(s) per variant")
    report: dict[str, object] = {"scenario": scenario.name, "horizon": config.horizon,
                                 "dt": config.dt_s, "osqp_eps": config.osqp_eps, "runs": runs}
    variants = builders(config)
    construction: dict[str, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name in variants:
            cache = Path(tmp) / name
            construction[name] = ((construction_s(name, cache, osqp_eps),
                                   construction_s(name, cache, osqp_eps)) if cold
                                  else (math.nan, math.nan))
    rows: dict[str, list[dict[str, object]]] = {name: [] for name in variants}
    mpc_run = None
    for _ in range(runs):
        for name, build in variants.items():
            row, result = _variant_run(name, build, scenario)
            rows[name].append(row)
            if name == "nmpc-rt":
                mpc_run = result
    print(f"  {'variant':12s} {'median ms':>9s} {'p95 ms':>7s} {'max ms':>7s} {'in C ms':>8s} "
          f"{'iter':>5s} {'maxiter':>8s} {'cold s':>7s} {'warm s':>7s}  statuses")
    for name in variants:
        row = _combined(rows[name])
        row["construct_cold_s"], row["construct_warm_s"] = construction[name]
        report[name] = row
        inside = "-" if row["inside_c_median_ms"] is None else \
            f"{row['inside_c_median_ms']:.3f}"
        split = "" if row["model_median_ms"] is None else \
            f" (model {row['model_median_ms']:.3f}, QP {row['qp_median_ms']:.3f})"
        spread = "" if runs == 1 else \
            (f"; medians of the runs {min(row['median_ms_runs']):.3f}-"
             f"{max(row['median_ms_runs']):.3f}, p95 {min(row['p95_ms_runs']):.3f}-"
             f"{max(row['p95_ms_runs']):.3f}")
        print(f"  {name:12s} {row['median_ms']:9.3f} {row['p95_ms']:7.3f} "
              f"{row['max_ms']:7.2f} {inside:>8s} {row['iterations_median']:5.0f} "
              f"{row['maxiter_fraction']:8.1%} {row['construct_cold_s']:7.1f} "
              f"{row['construct_warm_s']:7.2f}  {row['statuses']}{split}{spread}")
    print("  in C: the step inside the compiled code (model: shooting map, Jacobians and "
          "observer; QP: OSQP with its updates (nmpc*), the condensed QP's data and DAQP "
          "(mpc-linear); medians); iterations: SQP (nmpc*), DAQP active-set "
          "(mpc-linear), none (lqr); maxiter: share of steps at the SQP iteration limit; "
          "cold/warm: construction in a fresh process with an empty / the filled compile "
          "cache; with several runs, every timing is the median over the runs (max: of the "
          "runs' maxima) and the statuses are summed over them")
    every = max(1, round(config.dt_s * scenario.controller_hz))   # log rate -> MPC rate
    assert mpc_run is not None
    report["observer"] = observer_us(scenario.vehicle_params(), config.dt_s,
                                     mpc_run.x[::every], mpc_run.thrust_cmd[::every])
    r = report["observer"]
    print(f"  LQR's Python disturbance observer: median {r['median_us']:.1f} us, "
          f"p95 {r['p95_us']:.1f} us per step")
    if json_path:
        atomic_write_text(Path(json_path), json.dumps(with_version(report), indent=2) + "\n")
    return report
