"""The cost ``wievle tune`` minimises, and the scenario sets it is measured on.

Cost of one run (all terms from ``metrics.json``, :mod:`wievle_ocp.metrics`)::

    J = w_iae IAE + w_settle t_settle + w_over overshoot + w_depth max depth deviation
        + w_sat saturation fraction + w_energy energy
        + P_wall [hull touched a wall] + P_unstable [run unstable]

with t_settle the run's duration when it never settles, and the weights of
:class:`CostWeights` (each term's weight makes a typical value of it on the thesis poses
of the order of 1: IAE ~10 m s, settling ~20 s, overshoot ~5 %, depth deviation ~0.1 m,
energy ~1 kJ). *Unstable* is a run the harness stopped (a non-finite state, a controller
that broke its contract), a controller whose commands had to be replaced by the safe
command, or a run that ends more than ``DIVERGED_M`` further from its target than it
started. The hard penalties are larger than any sum of the other terms on these
scenarios, so no candidate that touches a wall or goes unstable can beat one that does
neither. The cost of a set is the mean over its scenarios.
"""

from __future__ import annotations

import json
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wievle_ocp.metrics import compute_metrics
from wievle_ocp.scenario import scenario_from_dict, scenario_names
from wievle_ocp.scenario_draws import base_raw
from wievle_ocp.simulate import simulate
from wievle_ocp.tuning.space import TuneError

# default sets: tuning on the thesis poses, the 30 m move and the current; validation on
# what tuning never flies (another pose, the corridor with its walls, the long yaw turn)
TUNING_SET = ("pose-fig34", "pose-fig35", "translate-30m", "mpc-current")
VALIDATION_SET = ("pose-fig36", "mpc-corridor", "yaw-270")
# a run ending this much further from its target than it started has diverged [m]
DIVERGED_M = 0.5


@dataclass(frozen=True)
class CostWeights:
    """Weights of the run cost (module docstring); units make each term dimensionless.

    Attributes
    ----------
    iae : float
        Per m s of integrated distance to the target.
    settling : float
        Per s of 2 % settling time.
    overshoot : float
        Per % of overshoot.
    depth : float
        Per m of largest depth deviation.
    saturation : float
        Per unit fraction of control steps with a saturated thruster.
    energy : float
        Per J of ideal propulsive energy.
    wall : float
        Hard penalty when the hull touches a wall.
    unstable : float
        Hard penalty for an unstable run.
    """

    iae: float = 0.1
    settling: float = 0.05
    overshoot: float = 0.2
    depth: float = 10.0
    saturation: float = 2.0
    energy: float = 0.001
    wall: float = 1.0e3
    unstable: float = 1.0e4


def run_cost(metrics: dict[str, Any] | None, duration_s: float,
             weights: CostWeights = CostWeights(), error: str | None = None
             ) -> dict[str, float]:
    """The cost terms of one run and their ``total``.

    Parameters
    ----------
    metrics : dict or None
        ``metrics.json`` of the run (None when the run raised).
    duration_s : float
        The scenario's duration [s] (the settling time of a run that never settles).
    weights : CostWeights
    error : str, optional
        Why the run did not finish (it is then unstable).
    """
    if metrics is None or error is not None:
        return {"unstable": weights.unstable, "total": weights.unstable}
    settle = metrics["settling_time_s"]
    final = metrics["final_position_error_m"]
    start = math.dist(metrics["start_position"], metrics["target_position"])
    terms = {
        "iae": weights.iae * (metrics["iae"] or 0.0),
        "settling": weights.settling * (duration_s if settle is None else settle),
        "overshoot": weights.overshoot * (metrics["overshoot_pct"] or 0.0),
        "depth": weights.depth * (metrics["max_depth_deviation_m"] or 0.0),
        "saturation": weights.saturation * metrics["saturation_fraction"],
        "energy": weights.energy * metrics["energy_j"],
        "wall": weights.wall if (metrics["max_wall_violation_m"] or 0.0) > 0.0 else 0.0,
        "unstable": weights.unstable if (metrics["invalid_commands"] > 0
                                         or not math.isfinite(final)
                                         or final > start + DIVERGED_M) else 0.0,
    }
    terms["total"] = sum(terms.values())
    return terms


def check_names(names: list[str], flag: str) -> None:
    """Every name a built-in pose scenario.

    Raises
    ------
    TuneError
    """
    known = scenario_names()
    for n in names:
        if n not in known:
            raise TuneError(f"{flag}: {n!r}: not a built-in scenario (`wievle scenarios`)")
        if base_raw(n, "physical")["reference"]["kind"] != "pose":
            raise TuneError(f"{flag}: {n!r}: not a pose scenario (the tuned controllers "
                            "fly pose references)")


@dataclass(frozen=True)
class Trial:
    """One run of one candidate (what a worker receives).

    Attributes
    ----------
    candidate : int
        Index of the candidate.
    label : str
        Name of the scenario in the report.
    scenario_json : str
        The scenario's tables (JSON).
    controller : str
    file_name : str
        ``gains.toml`` or ``mpc.toml``.
    file_text : str
        The candidate's tuning file.
    weights : CostWeights
    """

    candidate: int
    label: str
    scenario_json: str
    controller: str
    file_name: str
    file_text: str
    weights: CostWeights

    def __str__(self) -> str:
        return f"candidate {self.candidate} {self.label}"


def fly(trial: Trial) -> dict[str, Any]:
    """Fly one trial (an executor case): the run's cost terms and its key metrics."""
    raw = json.loads(trial.scenario_json)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / trial.file_name
        path.write_text(trial.file_text)
        pid = trial.file_name == "gains.toml"
        try:
            scenario = scenario_from_dict(raw, source=trial.label).with_tuning(
                None if pid else str(path), str(path) if pid else None)
            result = simulate(scenario, trial.controller)
        except Exception as exc:  # an unstable candidate is a result of the search
            return {"label": trial.label, "cost": run_cost(None, raw["duration"],
                                                           trial.weights, str(exc)),
                    "error": f"{type(exc).__name__}: {exc}"}
    metrics = compute_metrics(result)
    metrics["start_position"] = result.x[0, 0:3].tolist()
    metrics["target_position"] = result.reference[-1, 0:3].tolist()
    keep = ("iae", "settling_time_s", "overshoot_pct", "max_depth_deviation_m",
            "saturation_fraction", "energy_j", "max_wall_violation_m", "invalid_commands",
            "final_position_error_m", "start_position", "target_position")
    return {"label": trial.label, "cost": run_cost(metrics, raw["duration"], trial.weights),
            "metrics": {k: metrics[k] for k in keep}}
