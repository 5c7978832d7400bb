"""The computer the controller runs on: when a command reaches the plant.

A real controller needs time to compute: the command computed from the measurement at t_k
reaches the thrusters at t_k + d_k, and the previous command holds until then. The
``[compute]`` table of a scenario says how d_k is found::

    [compute]
    delay = "measured"     # "none" (default: at once) | "measured" | a number of ms
                           # | { median_ms = 3.9, p95_ms = 6.0 } (a solve-time profile)
    slowdown = 4.0         # measured or profiled solve time x this: a slower CPU
    budget_ms = 100.0      # a delay longer than this is an overrun (default: the period)
    seed = 0               # draws of a profile

- ``"measured"``: the wall time of the controller's ``step`` on this machine, times
  ``slowdown``. Honest, but it depends on the machine's load, so two runs differ.
- a profile ``{median_ms, p95_ms}``: each delay drawn from the log-normal with that median
  and 95th percentile (seeded), times ``slowdown``: the same numbers on every run and on
  every machine, for Monte Carlo studies (``wievle study control`` measures the profile of
  each controller on this machine first, and writes it down).
- a number: that fixed delay [ms], as it stands (``slowdown`` does not apply).

An overrun (d_k > budget) means the solve missed its deadline: at t_k + budget the
controller's fallback acts instead (:class:`wievle_ocp.controllers.base.OverrunAware`: the shifted
previous plan for the MPCs; for a controller without one the previous command holds).
Delays are rounded up to whole plant steps. The budget cannot exceed the control period:
a solve that long would still run when the next measurement arrives.

Why ``slowdown`` = 4 stands for a Raspberry-Pi-4-class companion computer: ``docs/compute.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from wievle_ocp.models.validation import Fields, InputError

DELAY_KINDS = ("none", "measured", "fixed", "profile")
# z of the 95th percentile of the standard normal: p95 = median * exp(Z95 sigma).
Z95 = 1.6448536269514722


class ComputeError(InputError):
    """A ``[compute]`` entry is invalid; the message names the field."""


@dataclass(frozen=True)
class ComputeModel:
    """A validated ``[compute]`` entry (module docstring).

    Attributes
    ----------
    delay : str
        One of ``DELAY_KINDS``.
    fixed_ms : float
        The delay of ``delay = "fixed"`` [ms].
    median_ms, p95_ms : float
        The profile of ``delay = "profile"`` [ms] (this machine's solve times).
    slowdown : float
        Factor on measured or profiled times (>= 1 for a slower computer).
    budget_ms : float or None
        Deadline after the measurement [ms]; None: the control period.
    seed : int
        Stream of the profile's draws.
    """

    delay: str = "none"
    fixed_ms: float = 0.0
    median_ms: float = 0.0
    p95_ms: float = 0.0
    slowdown: float = 1.0
    budget_ms: float | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        if self.delay not in DELAY_KINDS:
            raise ComputeError(f"compute.delay: unknown {self.delay!r}")
        for name in ("fixed_ms", "median_ms", "p95_ms", "slowdown"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                raise ComputeError(f"compute.{name}: must be a finite number >= 0, got {value}")
        if self.slowdown <= 0.0:
            raise ComputeError(f"compute.slowdown: must be > 0, got {self.slowdown}")
        if self.delay == "profile" and not 0.0 < self.median_ms <= self.p95_ms:
            raise ComputeError("compute.delay: a profile needs 0 < median_ms <= p95_ms, got "
                               f"median_ms = {self.median_ms}, p95_ms = {self.p95_ms}")
        if self.budget_ms is not None and not (math.isfinite(self.budget_ms)
                                               and self.budget_ms > 0.0):
            raise ComputeError(f"compute.budget_ms: must be > 0 ms, got {self.budget_ms}")

    @property
    def active(self) -> bool:
        """Whether commands are delayed at all."""
        return self.delay != "none"

    def budget_s(self, period_s: float, where: str = "compute.budget_ms") -> float:
        """The deadline [s] for a controller of period ``period_s``.

        Raises
        ------
        ComputeError
            A budget longer than the period.
        """
        if self.budget_ms is None:
            return period_s
        budget = self.budget_ms * 1e-3
        if budget > period_s + 1e-12:
            raise ComputeError(f"{where}: {self.budget_ms} ms exceeds the control period "
                               f"{period_s * 1e3:.6g} ms (the next solve would start before "
                               "this one ends)")
        return budget


class DelayClock:
    """The delay of each command of one run, in seconds.

    Parameters
    ----------
    model : ComputeModel
    """

    def __init__(self, model: ComputeModel) -> None:
        self.model = model
        self._rng = np.random.default_rng(model.seed)
        if model.delay == "profile":
            self._mu = math.log(model.median_ms * 1e-3)
            self._sigma = (math.log(model.p95_ms / model.median_ms) / Z95)

    def delay_s(self, measured_s: float) -> float:
        """Delay [s] of a command whose ``step`` took ``measured_s`` of wall time here."""
        m = self.model
        if m.delay == "none":
            return 0.0
        if m.delay == "fixed":
            return m.fixed_ms * 1e-3
        if m.delay == "measured":
            return measured_s * m.slowdown
        return math.exp(self._mu + self._sigma * self._rng.standard_normal()) * m.slowdown


def compute_model(value: Any = None, where: str = "compute") -> ComputeModel:
    """Validate a scenario's ``[compute]`` table (None: no delay).

    Raises
    ------
    ComputeError
        Naming the field, e.g. ``compute.slowdown: expected a number, got 'x'``.
    """
    if value is None:
        return ComputeModel()
    check = Fields(error=ComputeError)
    check.table(value, where, ("delay", "slowdown", "budget_ms", "seed"))

    def number(key: str, default: float | None) -> float | None:
        v = value.get(key, default)
        return None if v is None else check.number(v, f"{where}.{key}")

    delay = value.get("delay", "none")
    bad_delay = ComputeError(f"{where}.delay: expected \"none\", \"measured\", a number of ms "
                             f"or a {{median_ms, p95_ms}} table, got {delay!r}")
    fields: dict[str, Any] = {}
    if isinstance(delay, str):
        if delay not in ("none", "measured"):
            raise bad_delay
        fields["delay"] = delay
    elif isinstance(delay, Mapping):
        if set(delay) != {"median_ms", "p95_ms"}:
            raise ComputeError(f"{where}.delay: a profile has exactly the keys median_ms and "
                               f"p95_ms, got {sorted(delay)}")
        for key in ("median_ms", "p95_ms"):
            fields[key] = check.number(delay[key], f"{where}.delay.{key}")
        fields["delay"] = "profile"
    elif isinstance(delay, int | float) and not isinstance(delay, bool):
        fields.update(delay="fixed", fixed_ms=check.number(delay, f"{where}.delay",
                                                           non_negative=True, unit="ms"))
    else:
        raise bad_delay
    seed = check.number(value.get("seed", 0), f"{where}.seed", integer=True, non_negative=True)
    return ComputeModel(slowdown=number("slowdown", 1.0), budget_ms=number("budget_ms", None),
                        seed=seed, **fields)


def as_table(model: ComputeModel) -> dict[str, Any]:
    """The ``[compute]`` table that :func:`compute_model` turns back into ``model``."""
    delay: Any = {"none": "none", "measured": "measured", "fixed": model.fixed_ms,
                  "profile": {"median_ms": model.median_ms, "p95_ms": model.p95_ms}
                  }[model.delay]
    table: dict[str, Any] = {"delay": delay, "slowdown": model.slowdown, "seed": model.seed}
    if model.budget_ms is not None:
        table["budget_ms"] = model.budget_ms
    return table
