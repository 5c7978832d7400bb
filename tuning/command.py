"""``wievle tune CONTROLLER``: search the gains or weights, validate, write the files.

**Optimiser.** SciPy's differential evolution (Storn & Price 1997, rand/1/bin), seeded,
over the knobs of :mod:`wievle_ocp.tuning.space`. Chosen over optuna's TPE or CMA-ES because it is
already a dependency (SciPy), handles the integer horizon (``integrality``), and evaluates
a whole generation at once (``vectorized``), which is what the executor parallelises; a
cost from closed-loop simulations with saturations, walls and penalties is not smooth, so
a derivative-free population method is the right kind. The first generation is a seeded
Latin hypercube whose first member is the *shipped* tuning, so the best candidate on the
tuning set is never worse than the shipped one there. Every candidate flies every
scenario of the tuning set; the trials of a generation run in parallel through
:func:`wievle_ocp.executor.run_cases` (local processes, ``--jobs``), whose results come
back in case order, so the same seed gives the same search on any number of jobs.

**Validation.** The best candidate and the shipped tuning then fly a validation set that
the search never saw. The file written is the tuned one when it is no worse than the
shipped one there, else the shipped one (the report says which and by how much): a
tuning that does not carry over to unseen scenarios is not shipped.

Files: ``DIR/gains.toml`` (pid) or ``DIR/mpc.toml`` (the shipped layout; ``wievle sim
SCENARIO --gains FILE`` / ``--mpc-settings FILE`` or a scenario's ``[controller] gains`` /
``mpc`` fly it), ``DIR/report.json`` (``validation: {tuned_cost, shipped_cost, ...}``,
the history), ``DIR/report.md``, ``DIR/history.png``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.optimize import differential_evolution  # noqa: E402
from scipy.stats import qmc  # noqa: E402

from wievle_ocp.atomic import atomic_directory, atomic_write_text  # noqa: E402
from wievle_ocp.models.params import load_params  # noqa: E402
from wievle_ocp.plots import save_figure  # noqa: E402
from wievle_ocp.provenance import with_version  # noqa: E402
from wievle_ocp.scenario_draws import base_raw, draw_family  # noqa: E402
from wievle_ocp.tuning.cost import (  # noqa: E402
    TUNING_SET,
    VALIDATION_SET,
    CostWeights,
    Trial,
    check_names,
    fly,
    run_cost,
)
from wievle_ocp.tuning.space import (  # noqa: E402
    CONTROLLERS,
    TuneError,
    TuningSpace,
    check_file,
    tuning_space,
)

Scenarios = list[tuple[str, str]]     # (label, scenario tables as JSON)


def scenario_set(names: list[str], preset: str, mismatch: int, seed: int) -> Scenarios:
    """The named built-in scenarios on ``preset`` and ``mismatch`` draws of the off-nominal
    study's mismatch family (:func:`wievle_ocp.scenario_draws.draw_family`) on their targets."""
    out = [(n, json.dumps(base_raw(n, preset), sort_keys=True)) for n in names]
    if mismatch:
        for d in draw_family("mismatch", mismatch, preset, seed, targets=tuple(names)):
            out.append((f"{d.target}-mismatch-{d.run}", d.scenario_json))
    return out


def evaluate(space: TuningSpace, vectors: list[np.ndarray], scenarios: Scenarios,
             weights: CostWeights, jobs: int | None, first: int, label: str
             ) -> list[dict[str, Any]]:
    """Fly every candidate on every scenario; per candidate its mean cost and its runs."""
    # deferred: the executor pulls in multiprocessing and tqdm (~30 ms), and this module
    # is loaded whenever the CLI builds its parser (`wievle --help`)
    from wievle_ocp.executor import CaseFailure, run_cases

    trials = [Trial(first + i, name, raw, space.controller, space.file_name,
                    space.text(v, f"candidate {first + i}"), weights)
              for i, v in enumerate(vectors) for name, raw in scenarios]
    rows = run_cases(fly, trials, jobs=jobs, label=label)
    out = []
    for i, v in enumerate(vectors):
        runs = []
        for j, (name, raw) in enumerate(scenarios):
            row = rows[i * len(scenarios) + j]
            if isinstance(row, CaseFailure):
                row = {"label": name, "error": row.error,
                       "cost": run_cost(None, json.loads(raw)["duration"], weights,
                                        row.error)}
            runs.append(row)
        out.append({"candidate": first + i, "vector": [float(x) for x in v],
                    "values": space.values(v),
                    "cost": float(np.mean([r["cost"]["total"] for r in runs])),
                    "runs": runs})
    return out


def budget(trials: int, dims: int) -> tuple[int, int]:
    """Population and generations of a budget of ``trials`` candidates: a population of
    2 x the knobs (at least 5, at most a third of the budget) and as many generations as
    the rest allows."""
    population = max(5, min(2 * dims, trials // 3))
    return population, max(trials // population - 1, 0)


def search(space: TuningSpace, scenarios: Scenarios, weights: CostWeights, trials: int,
           seed: int, jobs: int | None) -> list[dict[str, Any]]:
    """Differential evolution over the knobs; every candidate evaluated, in order (the
    shipped tuning is candidate 0)."""
    bounds = space.bounds()
    population, generations = budget(trials, len(bounds))
    rng = np.random.default_rng(seed)
    lows, highs = np.array(bounds).T
    init = qmc.scale(qmc.LatinHypercube(d=len(bounds), rng=rng).random(population),
                     lows, highs)
    init[0] = space.shipped_vector()
    integer = np.array([k.kind == "integer" for k in space.knobs])
    init[:, integer] = np.round(init[:, integer])
    history: list[dict[str, Any]] = []

    def batch(x: np.ndarray) -> np.ndarray:
        vectors = list(np.atleast_2d(x.T))
        rows = evaluate(space, vectors, scenarios, weights, jobs, len(history),
                        f"tune {space.controller} (generation "
                        f"{len(history) // population})")
        history.extend(rows)
        return np.array([r["cost"] for r in rows])

    differential_evolution(batch, bounds, maxiter=generations, init=init,
                           integrality=integer, rng=rng, polish=False, vectorized=True,
                           updating="deferred", tol=0.0, atol=0.0)
    return history


def plot_history(path: Path, history: list[dict[str, Any]], shipped: float) -> Path:
    """Cost of every candidate and the running best, against the candidate index."""
    cost = np.array([r["cost"] for r in history])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogy(cost, ".", color="0.5", label="candidate")
    ax.semilogy(np.minimum.accumulate(cost), lw=1.5, label="best so far")
    ax.axhline(shipped, ls="--", color="k", lw=1.0, label="shipped")
    ax.set_xlabel("candidate (in evaluation order)")
    ax.set_ylabel("mean cost over the tuning set")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def report_md(rep: dict[str, Any]) -> str:
    """report.md from the numbers of report.json."""
    v = rep["validation"]
    lines = [f"# Tuning `{rep['controller']}` on `{rep['preset']}`", "",
             f"Command: `{rep['command']}`", "",
             f"Search: differential evolution, seed {rep['seed']}, {rep['candidates']} "
             f"candidates ({rep['population']} x {rep['generations'] + 1} generations), each "
             f"on the tuning set {', '.join(rep['tuning_set'])}; candidate 0 is the shipped "
             f"tuning ({rep['shipped_file']}).", "",
             f"Tuning-set cost: shipped {rep['tuning']['shipped_cost']:.4g}, best candidate "
             f"{rep['tuning']['best_cost']:.4g} (candidate {rep['tuning']['best']}).", "",
             "## Validation (scenarios the search never flew)", "",
             f"Validation set: {', '.join(rep['validation_set'])}.", ""]
    if v["kept"] == "tuned":
        lines.append(f"The tuned file costs {v['tuned_cost']:.4g} against the shipped "
                     f"{v['shipped_cost']:.4g}: {v['improvement_pct']:.3g} % lower.")
    else:
        lines.append(f"The best candidate costs {v['candidate_cost']:.4g} on validation "
                     f"against the shipped {v['shipped_cost']:.4g}: it does not carry over, "
                     "so the file written is the shipped tuning (improvement 0 %).")
    for term, what in (("wall", "touch a wall"), ("unstable", "go unstable")):
        both = [n for n, c in v["scenarios"].items()
                if c["shipped"].get(term, 0.0) > 0.0 and c["candidate"].get(term, 0.0) > 0.0]
        if both:
            lines += ["", f"Both tunings {what} in {', '.join(both)}: that hard penalty "
                      "is in both totals."]
    shared = v["without_shared_penalties"]
    if shared["shipped"] != v["shipped_cost"]:
        lines += ["", f"Without the hard penalties both carry, the best candidate costs "
                  f"{shared['candidate']:.4g} against the shipped {shared['shipped']:.4g} "
                  f"({100 * (shared['shipped'] - shared['candidate']) / shared['shipped']:.3g} "
                  "% lower)."]
    terms = [k for k in rep["validation"]["scenarios"][rep["validation_set"][0]]["shipped"]
             if k != "total"]
    lines += ["", "| scenario | tuning | total | " + " | ".join(terms) + " |",
              "|---|---|---|" + "---|" * len(terms)]
    for name, both in v["scenarios"].items():
        for which in ("shipped", "candidate"):
            c = both[which]
            lines.append(f"| {name} | {which} | {c['total']:.4g} | "
                         + " | ".join(f"{c.get(t, 0.0):.3g}" for t in terms) + " |")
    lines += ["", "Cost weights (tuning/cost.py): " + ", ".join(
        f"{k} {w:g}" for k, w in rep["weights"].items()) + ".", "",
        "## Knobs", "", "| knob | shipped | tuned (written) |", "|---|---|---|"]
    for name, shipped in rep["shipped_values"].items():
        lines.append(f"| {name} | {shipped:.4g} | {rep['tuned_values'][name]:.4g} |")
    lines += ["", "history.png: every candidate's tuning-set cost and the best so far."]
    return "\n".join(lines) + "\n"


def without_shared_penalties(pairs: list[tuple[dict[str, float], dict[str, float]]]
                             ) -> dict[str, float]:
    """Mean validation costs of (shipped, candidate) run pairs with the hard penalties
    that both runs of a scenario carry taken out of both (they cannot tell them apart)."""
    totals: dict[str, list[float]] = {"shipped": [], "candidate": []}
    for shipped, candidate in pairs:
        common = sum(min(shipped.get(t, 0.0), candidate.get(t, 0.0))
                     for t in ("wall", "unstable"))
        totals["shipped"].append(shipped["total"] - common)
        totals["candidate"].append(candidate["total"] - common)
    return {k: float(np.mean(v)) for k, v in totals.items()}


def run(args: argparse.Namespace) -> int:
    """The ``wievle tune`` command."""
    # the shipped tuning of a parameter file is its preset's (controllers look it up by
    # params.name): a fitted.toml of `wievle identify` starts from its base's gains
    space = tuning_space(args.controller, load_params(args.preset).name)
    preset = str(Path(args.preset).resolve()) if Path(args.preset).suffix == ".toml" \
        else args.preset
    tune_names = args.scenarios or list(TUNING_SET)
    val_names = args.validation or list(VALIDATION_SET)
    check_names(tune_names, "--scenarios")
    check_names(val_names, "--validation")
    shared = sorted(set(tune_names) & set(val_names))
    if shared:
        raise TuneError(f"--validation: {', '.join(shared)} also in --scenarios (validation "
                        "must be scenarios the search never flies)")
    if args.trials < 5:
        raise TuneError(f"--trials: at least 5 candidates, got {args.trials}")
    if args.mismatch < 0:
        raise TuneError(f"--mismatch: must be >= 0, got {args.mismatch}")
    weights = CostWeights()
    tuning = scenario_set(tune_names, preset, args.mismatch, args.seed)
    validation = scenario_set(val_names, preset, args.mismatch, args.seed + 1)
    history = search(space, tuning, weights, args.trials, args.seed, args.jobs)
    best = min(history, key=lambda r: r["cost"])       # ties: the earlier (shipped first)
    shipped = history[0]
    vectors = [np.asarray(shipped["vector"]), np.asarray(best["vector"])]
    shipped_val, best_val = evaluate(space, vectors, validation, weights, args.jobs, 0,
                                     f"validate {space.controller}")
    kept = "tuned" if best_val["cost"] <= shipped_val["cost"] else "shipped"
    chosen = best if kept == "tuned" else shipped
    written_cost = best_val["cost"] if kept == "tuned" else shipped_val["cost"]
    population, generations = budget(args.trials, len(space.knobs))
    command = (f"wievle tune {args.controller} --preset {args.preset} --scenarios "
               f"{' '.join(tune_names)} --validation {' '.join(val_names)} --trials "
               f"{args.trials} --seed {args.seed} --mismatch {args.mismatch}")
    rep: dict[str, Any] = {
        "controller": args.controller, "preset": args.preset, "command": command,
        "seed": args.seed, "candidates": len(history), "population": population,
        "generations": generations, "shipped_file": space.source,
        "tuning_set": [n for n, _ in tuning], "validation_set": [n for n, _ in validation],
        "weights": asdict(weights),
        "tuning": {"shipped_cost": shipped["cost"], "best_cost": best["cost"],
                   "best": best["candidate"]},
        "validation": {
            "tuned_cost": written_cost, "shipped_cost": shipped_val["cost"],
            "candidate_cost": best_val["cost"], "kept": kept,
            "improvement_pct": 100.0 * (shipped_val["cost"] - written_cost)
            / shipped_val["cost"],
            "without_shared_penalties": without_shared_penalties(
                [(s["cost"], c["cost"]) for s, c in zip(shipped_val["runs"], best_val["runs"],
                                                         strict=True)]),
            "scenarios": {s["label"]: {"shipped": s["cost"], "candidate": c["cost"],
                                       "shipped_metrics": s.get("metrics"),
                                       "candidate_metrics": c.get("metrics")}
                          for s, c in zip(shipped_val["runs"], best_val["runs"],
                                          strict=True)}},
        "shipped_values": shipped["values"], "tuned_values": chosen["values"],
        "history": [{k: r[k] for k in ("candidate", "cost", "values")} for r in history],
    }
    header = (f"{space.file_name} written by `{command}`\n"
              f"(tuning/command.py; {kept}: validation cost {written_cost:.4g}, shipped "
              f"{shipped_val['cost']:.4g}).\nDrop into "
              f"controllers/{'gains' if args.controller == 'pid' else 'mpc'}/ or fly with "
              f"`wievle sim SCENARIO {space.flag} FILE`.")
    out = Path(args.out or f"results/tune-{args.controller}")
    with atomic_directory(out) as stage:
        atomic_write_text(stage / space.file_name,
                          space.text(np.asarray(chosen["vector"]), header))
        check_file(space, stage / space.file_name)
        atomic_write_text(stage / "report.json", json.dumps(with_version(rep), indent=2) + "\n")
        atomic_write_text(stage / "report.md", report_md(rep))
        plot_history(stage / "history.png", history, shipped["cost"])
    print(f"tuning set ({len(tuning)} scenarios, {len(history)} candidates): shipped "
          f"{shipped['cost']:.4g}, best {best['cost']:.4g}")
    print(f"validation ({len(validation)} scenarios): shipped {shipped_val['cost']:.4g}, "
          f"tuned {best_val['cost']:.4g}: wrote the {kept} tuning "
          f"({rep['validation']['improvement_pct']:.3g} % better than shipped)")
    print(f"wrote {out}/ ({space.file_name}, report.json, report.md, history.png)")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle tune`` on the CLI's subparsers."""
    p = sub.add_parser("tune", help="tune a controller's gains or weights (differential "
                       "evolution over closed-loop runs)")
    p.add_argument("controller", choices=CONTROLLERS, metavar="CONTROLLER",
                   help=f"one of {', '.join(CONTROLLERS)}")
    p.add_argument("--preset", default="physical", help="vehicle preset (default physical)")
    p.add_argument("--scenarios", nargs="+", metavar="NAME",
                   help=f"tuning set (default {' '.join(TUNING_SET)})")
    p.add_argument("--validation", nargs="+", metavar="NAME",
                   help=f"validation set (default {' '.join(VALIDATION_SET)})")
    p.add_argument("--mismatch", type=int, default=0, metavar="N",
                   help="add N model-mismatch draws of the off-nominal study to each set")
    p.add_argument("--trials", type=int, default=60, help="candidates (default 60)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--jobs", type=int, help="parallel runs (default all cores)")
    p.add_argument("--out", help="output folder (default results/tune-CONTROLLER)")
    p.set_defaults(func=run)
