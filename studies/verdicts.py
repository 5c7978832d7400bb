"""How the control study's verdicts are written: which controllers the runs separate, and by
what measure (the rules of docs/control.md, "How a verdict is written").

Pure functions over each controller's run outcomes in one family (or condition), the same
draws for every controller:

- a success rate comes with its 95 % Wilson score interval; two controllers are ranked on
  success only when their intervals do not overlap;
- otherwise on the final position error: the medians, with at least ``MIN_PERCENTILE_RUNS``
  runs each, else every run of one against every run of the other; errors within
  ``TIE_ERROR_M`` or ``TIE_ERROR_FRACTION`` of the larger do not separate;
- the best are the controllers no undominated controller beats: one is "ahead", several
  are "tied"; when no controller succeeded nobody is ranked and the verdict says what failed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

Z95 = 1.959963984540054       # two-sided 95 % normal quantile
MIN_PERCENTILE_RUNS = 10      # fewer runs: the runs themselves, no median or 95th percentile
TIE_ERROR_M = 1e-3            # final errors this close are a tie: 1 mm ...
TIE_ERROR_FRACTION = 0.05     # ... or 5 % of the larger


@dataclass(frozen=True)
class Outcome:
    """One controller's runs in one family (or condition).

    Attributes
    ----------
    controller : str
    runs : int
        Runs flown (raised ones included).
    successes : int
        Runs that met the success rule.
    final_errors_m : tuple of float
        Final position error [m] of every run that finished (not raised), in run order.
    failed_checks : tuple of (str, int)
        Each check of the success rule (``position``, ``yaw``, ``wall``, ``depth``, or
        ``raised``) with the number of runs that failed it, most failed first.
    """

    controller: str
    runs: int
    successes: int
    final_errors_m: tuple[float, ...]
    failed_checks: tuple[tuple[str, int], ...] = ()

    @classmethod
    def from_rows(cls, controller: str, rows: Sequence[Mapping[str, Any]]) -> Outcome:
        """The outcome of run rows (``studies.offnominal.run_case``'s) of one controller."""
        counts: dict[str, int] = {}
        for r in rows:
            for check in (["raised"] if "error" in r else r.get("failed_checks", [])):
                counts[check] = counts.get(check, 0) + 1
        return cls(controller, len(rows), sum(bool(r["success"]) for r in rows),
                   tuple(float(r["final_error_m"]) for r in rows if "error" not in r),
                   tuple(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))))


@dataclass(frozen=True)
class Verdict:
    """Which controllers one family's (or condition's) runs put first, and why.

    Attributes
    ----------
    family : str
    condition : str or None
        None for the family as a whole.
    outcome : str
        ``"ahead"`` (one controller first), ``"tied"`` (several the runs do not separate),
        ``"all failed"`` (no success: nobody ranked) or ``"only controller"``.
    leaders : tuple of str
        The controllers put first (empty when all failed).
    runner_up : str or None
        The best of the others.
    measure : str or None
        What separated the leaders from the runner-up: ``"success"`` or ``"final error"``.
    text : str
        The verdict in plain words.
    """

    family: str
    condition: str | None
    outcome: str
    leaders: tuple[str, ...]
    runner_up: str | None
    measure: str | None
    text: str

    def as_dict(self) -> dict[str, Any]:
        """The JSON form (``report.json`` ``verdict`` / ``condition_verdict`` entries)."""
        out: dict[str, Any] = {"family": self.family, "outcome": self.outcome,
                               "leaders": list(self.leaders), "runner_up": self.runner_up,
                               "measure": self.measure, "text": self.text}
        if self.condition is not None:
            out["condition"] = self.condition
        return out


def wilson_interval(successes: int, runs: int) -> tuple[float, float]:
    """95 % Wilson score interval [low, high] of a success rate (0/20 -> [0, 0.161]).

    Raises
    ------
    ValueError
        ``runs`` < 1 or ``successes`` outside [0, runs].
    """
    if runs < 1 or not 0 <= successes <= runs:
        raise ValueError(f"wilson_interval: need 0 <= successes <= runs, runs >= 1; got "
                         f"{successes} of {runs}")
    p, z2 = successes / runs, Z95 * Z95
    denom = 1.0 + z2 / runs
    centre = (p + z2 / (2 * runs)) / denom
    half = Z95 * math.sqrt(p * (1 - p) / runs + z2 / (4 * runs * runs)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _rate(o: Outcome) -> float:
    return o.successes / o.runs if o.runs else 0.0


def _pct(fraction: float) -> str:
    return f"{100 * fraction:.0f} %"


def _m(v: float) -> str:
    return f"{v:.3g} m"


def percentile(values: Sequence[float], q: float) -> float:
    """q-th percentile as the report's tables take it: the next run up (a value of a run,
    never an interpolation between two)."""
    return float(np.percentile(np.asarray(values, dtype=float), q, method="higher"))


def error_text(errors: Sequence[float]) -> str:
    """The final errors as a reader should take them: below ``MIN_PERCENTILE_RUNS`` the runs
    themselves ("2 runs: 6.4e-07 m, 5.17 m"), else the median and 95th percentile."""
    if not errors:
        return "no run finished"
    if len(errors) < MIN_PERCENTILE_RUNS:
        return f"{len(errors)} run{'s' * (len(errors) > 1)}: " + ", ".join(
            _m(e) for e in errors)
    return f"median {_m(percentile(errors, 50))}, 95th percentile {_m(percentile(errors, 95))}"


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= max(TIE_ERROR_M, TIE_ERROR_FRACTION * max(a, b))


def _error_winner(a: Outcome, b: Outcome) -> Outcome | None:
    """The one with the lower final errors beyond the tie rule, or None."""
    ea, eb = a.final_errors_m, b.final_errors_m
    if not ea or not eb:
        return None
    if min(len(ea), len(eb)) >= MIN_PERCENTILE_RUNS:
        ma, mb = percentile(ea, 50), percentile(eb, 50)
        return None if _close(ma, mb) else (a if ma < mb else b)
    # few runs: separated only when every run of one ended closer than every run of the other
    for lo, hi in ((a, b), (b, a)):
        worst, best = max(lo.final_errors_m), min(hi.final_errors_m)
        if worst < best and not _close(worst, best):
            return lo
    return None


def separation(a: Outcome, b: Outcome) -> tuple[Outcome, str] | None:
    """Which of ``a`` and ``b`` the runs put ahead, and on what (``"success"``, ``"final
    error"``); None when they do not separate them."""
    (la, ha), (lb, hb) = wilson_interval(a.successes, a.runs), wilson_interval(b.successes,
                                                                              b.runs)
    if la > hb or lb > ha:
        return (a if la > hb else b), "success"
    winner = _error_winner(a, b)
    return None if winner is None else (winner, "final error")


def _runs_each(outcomes: Sequence[Outcome]) -> str:
    runs = sorted({o.runs for o in outcomes})
    if len(runs) > 1:
        return "runs " + ", ".join(f"{o.controller} {o.runs}" for o in outcomes)
    return f"{runs[0]} run{'s' * (runs[0] != 1)} each"


def _why(winner: Outcome, loser: Outcome, measure: str) -> str:
    """The measure that separated two controllers, in plain words."""
    pair = (winner, loser)
    if measure == "success":
        return (f"{_pct(_rate(winner))} against {_pct(_rate(loser))} success "
                f"({_runs_each(pair)})")
    success = (f"same success ({_pct(_rate(winner))}" if winner.successes * loser.runs
               == loser.successes * winner.runs else
               f"success {_pct(_rate(winner))} against {_pct(_rate(loser))} does not separate "
               "them (95 % intervals overlap")
    return (f"{success}, {_runs_each(pair)}); final error {error_text(winner.final_errors_m)} "
            f"against {error_text(loser.final_errors_m)}")


def _all_failed_text(outcomes: Sequence[Outcome]) -> str:
    errors = "; ".join(f"{o.controller} {error_text(o.final_errors_m)}" for o in outcomes)

    def checks(o: Outcome) -> str:
        return ", ".join(f"{c} {n} of {o.runs}" for c, n in o.failed_checks) or "-"

    failed = ({checks(o) for o in outcomes}.pop() + " (every controller)"
              if len({checks(o) for o in outcomes}) == 1 else
              "; ".join(f"{o.controller} {checks(o)}" for o in outcomes))
    return (f"no controller succeeded (0 of {_runs_each(outcomes)}), not ranked; final "
            f"error: {errors}; failed checks: {failed}")


def verdict(family: str, outcomes: Sequence[Outcome],
            condition: str | None = None) -> Verdict:
    """The verdict over the controllers' outcomes of one family (or ``condition``).

    The leaders are the controllers that no undominated controller (one no other beats) is
    ahead of: one is ``"ahead"``, several are ``"tied"``. No success at all: ``"all
    failed"``, nobody ranked. Ordering among equals is by name, for a stable text.

    Raises
    ------
    ValueError
        No outcomes.
    """
    if not outcomes:
        raise ValueError(f"verdict {family}: no controller outcomes")
    outcomes = sorted(outcomes, key=lambda o: o.controller)
    if len(outcomes) == 1:
        return Verdict(family, condition, "only controller", (outcomes[0].controller,), None,
                       None, f"{outcomes[0].controller} only controller")
    if all(o.successes == 0 for o in outcomes):
        return Verdict(family, condition, "all failed", (), None, None,
                       _all_failed_text(outcomes))
    beats: dict[tuple[str, str], str] = {}      # (ahead, behind): the measure
    for a in outcomes:
        for b in outcomes:
            if a is not b and (s := separation(a, b)) is not None and s[0] is a:
                beats[(a.controller, b.controller)] = s[1]
    undominated = [o for o in outcomes
                   if not any((p.controller, o.controller) in beats for p in outcomes)]
    leaders = [o for o in outcomes if not any((u.controller, o.controller) in beats
                                              for u in undominated)]
    rest = sorted((o for o in outcomes if o not in leaders),
                  key=lambda o: (-_rate(o), percentile(o.final_errors_m, 50)
                                 if o.final_errors_m else math.inf, o.controller))
    names = tuple(o.controller for o in leaders)
    rates = {_pct(_rate(o)) for o in leaders}
    tied = (f"tied: {', '.join(names)} (the runs do not separate them: success "
            + (f"{rates.pop()} each" if len(rates) == 1 else
               ", ".join(f"{o.controller} {_pct(_rate(o))}" for o in leaders))
            + f", {_runs_each(leaders)})")
    if not rest:            # every controller tied (or beaten only in a cycle)
        return Verdict(family, condition, "tied", names, None, None, tied)
    runner = rest[0]
    winner = next(u for u in undominated if (u.controller, runner.controller) in beats)
    measure = beats[(winner.controller, runner.controller)]
    why = _why(winner, runner, measure)
    if len(leaders) == 1:
        return Verdict(family, condition, "ahead", names, runner.controller, measure,
                       f"{names[0]} ahead of {runner.controller}: {why}")
    return Verdict(family, condition, "tied", names, runner.controller, measure,
                   f"{tied}; {winner.controller} ahead of {runner.controller}: {why}")
