"""Sensor faults: injected into the aiding measurements, and detected before the filter.

A scenario describes the faults in ``[[sensor_fault]]`` tables::

    [[sensor_fault]]
    sensor = "dvl"        # "depth" | "compass" | "dvl" | "gps"
    kind = "dropout"      # "dropout": no output; "frozen": repeats its last reading;
                          # "nan": NaN readings; "step": adds `value` to every reading;
                          # "outliers": a reading jumps by `value` (random sign or
                          # direction) with `probability`
    at = 20.0             # start [s]
    duration = 30.0       # [s], optional (default: to the end of the run)
    value = 30.0          # step, outliers: m (depth, gps), deg (compass), m/s (dvl)
    probability = 0.1     # outliers only

:class:`SensorFaultInjector` applies them to the measurements of a :class:`SensorRig`
(:mod:`wievle_ocp.estimation.sensors`); :class:`SensorMonitor` is what the navigation computer does
about it before the EKF sees a measurement (:class:`wievle_ocp.estimation.navigation.Navigator`):

- a non-finite reading is rejected and counted (never given to the filter: its NIS is NaN,
  and four in a row would count as the filter's divergence and inflate P by 2^60);
- a sensor whose readings are bit-for-bit identical ``FROZEN_SAMPLES`` times in a row is
  frozen (only checked for a sensor with noise: with noise sigma and quantum q <= sigma, two
  readings agree with probability below 0.4, so 25 in a row is below 0.4^24 = 3e-10 a
  sample): its readings are dropped until they change;
- a sensor with no valid reading for ``STALE_PERIODS`` of its periods (and at least
  ``STALE_MIN_S``) is stale (the DVL's ASSUMED 5 % ping dropout makes 5 in a row a 3e-7
  event). GPS is not watched: it is absent whenever the vehicle is submerged.

Without the lost sensor the filter propagates on the IMU and its covariance grows; that
growth, the divergence recoveries of the innovation gate and the lost sensors are what the
navigation failsafe (:mod:`wievle_ocp.failsafe`) watches.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wievle_ocp.estimation.aiding import AIDING_SENSORS
from wievle_ocp.estimation.sensors import SensorSpecs
from wievle_ocp.models.rotations import wrap_angle
from wievle_ocp.models.validation import Fields, InputError

FAULT_KINDS = ("dropout", "frozen", "nan", "step", "outliers")
SIZED = ("step", "outliers")
FROZEN_SAMPLES = 25
STALE_PERIODS = 5
STALE_MIN_S = 1.0


class SensorFaultError(InputError):
    """A ``[[sensor_fault]]`` entry is invalid; the message names the field."""


@dataclass(frozen=True)
class SensorFault:
    """A fault of one aiding sensor over [at, at + duration) [s].

    Attributes
    ----------
    sensor : str
        A registered aiding sensor (``wievle_ocp.estimation.aiding.AIDING_SENSORS``).
    kind : str
        One of ``FAULT_KINDS``.
    at, duration : float
        Start and length [s] (``inf``: to the end).
    offset : float
        ``step``: added to every component; ``outliers``: the size of a jump; SI (m, rad
        or m/s; an angle sensor's value is given in degrees in a scenario file).
    probability : float
        ``outliers``: probability that a reading jumps.
    """

    sensor: str
    kind: str
    at: float
    duration: float = math.inf
    offset: float = 0.0
    probability: float = 0.0

    @property
    def end(self) -> float:
        """End of the fault [s]."""
        return self.at + self.duration


def sensor_faults(entries: Sequence[Any], duration_s: float, where: str = "sensor_fault"
                  ) -> tuple[SensorFault, ...]:
    """Validate a scenario's ``[[sensor_fault]]`` entries (module docstring).

    Raises
    ------
    SensorFaultError
        Naming the entry and the field, e.g. ``sensor_fault[0].kind: 'drop' is not one of
        [...]; did you mean 'dropout'?``.
    """
    check = Fields(error=SensorFaultError)
    if not isinstance(entries, list):
        raise check.fail(where, f"expected a list of tables ([[{where}]]), got {entries!r}")
    out = []
    for i, entry in enumerate(entries):
        here = f"{where}[{i}]"
        check.table(entry, here, ("sensor", "kind", "at", "duration", "value", "probability"),
                    required=("sensor", "kind", "at"))
        sensor = check.choice(entry["sensor"], AIDING_SENSORS, f"{here}.sensor")
        kind = check.choice(entry["kind"], FAULT_KINDS, f"{here}.kind")
        at = check.number(entry["at"], f"{here}.at", non_negative=True, unit="s")
        if at > duration_s:
            raise check.fail(f"{here}.at", f"{at} s is after the end of the run "
                             f"({duration_s} s)")
        length = check.number(entry.get("duration", math.inf), f"{here}.duration",
                              positive=True, finite=False, unit="s")
        if kind in SIZED:
            if "value" not in entry:
                raise check.fail(f"{here}.value", f"missing (a {kind!r} fault needs its "
                                 "size)")
            value = check.number(entry["value"], f"{here}.value")
            offset = math.radians(value) if AIDING_SENSORS[sensor].angle else value
        elif "value" in entry:
            raise check.fail(f"{here}.value", f"only a 'step' or 'outliers' fault has a "
                             f"value, not {kind!r}")
        else:
            offset = 0.0
        probability = 0.0
        if kind == "outliers":
            probability = check.number(entry.get("probability", 0.1), f"{here}.probability",
                                       positive=True)
            if probability > 1.0:
                raise check.fail(f"{here}.probability", f"must be <= 1, got {probability}")
        elif "probability" in entry:
            raise check.fail(f"{here}.probability", f"only an 'outliers' fault has a "
                             f"probability, not {kind!r}")
        out.append(SensorFault(sensor, kind, at, length, offset, probability))
    return tuple(out)


class SensorFaultInjector:
    """Applies the faults to the aiding measurements of a :class:`SensorRig`.

    Parameters
    ----------
    faults : sequence of SensorFault
    dt : float
        IMU interval [s]: a measurement at sample index k is taken at k dt.
    seed : int
        Of the outliers' random stream.
    """

    def __init__(self, faults: Sequence[SensorFault], dt: float, seed: int = 0) -> None:
        self.faults = tuple(faults)
        self.dt = dt
        self._rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5EF]))
        self._held: dict[int, np.ndarray] = {}   # fault number -> reading a frozen one repeats

    def apply(self, aiding: Mapping[str, tuple[np.ndarray, np.ndarray]]
              ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The measurements ``{sensor: (sample indices (j,), values (j, d))}`` as the faulty
        sensors give them."""
        out = dict(aiding)
        for n, fault in enumerate(self.faults):
            if fault.sensor not in out:
                continue
            idx, values = out[fault.sensor]
            t = idx * self.dt
            before = t < fault.at - 1e-9
            if before.any():
                self._held[n] = values[np.nonzero(before)[0][-1]].copy()
            active = (t >= fault.at - 1e-9) & (t < fault.end - 1e-9)
            if not active.any():
                continue
            values = values.copy()
            if fault.kind == "dropout":
                idx, values = idx[~active], values[~active]
            elif fault.kind == "nan":
                values[active] = np.nan
            elif fault.kind == "outliers":
                rows = np.nonzero(active)[0]
                jump = rows[self._rng.random(len(rows)) < fault.probability]
                direction = self._rng.standard_normal((len(jump), values.shape[1]))
                direction /= np.linalg.norm(direction, axis=1, keepdims=True)
                values[jump] += fault.offset * direction
                if AIDING_SENSORS[fault.sensor].angle:
                    values[jump] = wrap_angle(values[jump])
            elif fault.kind == "step":
                values[active] += fault.offset
                if AIDING_SENSORS[fault.sensor].angle:
                    values[active] = wrap_angle(values[active])
            else:   # frozen: the last reading before the fault (or its first one)
                held = self._held.setdefault(n, values[np.nonzero(active)[0][0]].copy())
                values[active] = held
            out[fault.sensor] = (idx, values)
        return out


@dataclass(frozen=True)
class SensorEvent:
    """A change in a sensor's health seen by :class:`SensorMonitor`.

    Attributes
    ----------
    t : float
        Time [s].
    sensor : str
    kind : {"non-finite", "frozen", "stale", "recovered"}
    """

    t: float
    sensor: str
    kind: str


class SensorMonitor:
    """Screens the aiding measurements before the filter (module docstring).

    Parameters
    ----------
    specs : SensorSpecs
        The suite and the sensors' rates and noise.

    Attributes
    ----------
    non_finite : dict
        Sensor -> non-finite readings rejected.
    lost : dict
        Sensor -> None (healthy), "frozen" or "stale".
    events : list of SensorEvent
    """

    def __init__(self, specs: SensorSpecs) -> None:
        watched = [name for name in specs.suite if not specs.sensor(name).surface_only]
        self.stale_s = {name: max(STALE_MIN_S, STALE_PERIODS / specs.sensor(name).rate_hz)
                        for name in watched}
        self._noisy = {name: specs.sensor(name).noisy for name in watched}
        self.non_finite = dict.fromkeys(specs.suite, 0)
        self.lost: dict[str, str | None] = dict.fromkeys(watched)
        self.events: list[SensorEvent] = []
        self._last_valid = dict.fromkeys(watched, 0.0)
        self._previous: dict[str, np.ndarray] = {}
        self._same = dict.fromkeys(specs.suite, 0)
        self._in_nan_run = dict.fromkeys(specs.suite, False)

    def screen(self, t: float, observations: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The readings at time t [s] the filter may use (non-finite and frozen ones removed)."""
        clean = {}
        for name, z in observations.items():
            z = np.asarray(z, dtype=float)
            if not np.isfinite(z).all():
                self.non_finite[name] += 1
                if not self._in_nan_run[name]:
                    self._in_nan_run[name] = True
                    self.events.append(SensorEvent(t, name, "non-finite"))
                continue
            self._in_nan_run[name] = False
            previous = self._previous.get(name)
            self._previous[name] = z
            noisy = self._noisy.get(name, False)
            if noisy and previous is not None and np.array_equal(z, previous):
                self._same[name] += 1
                if self._same[name] >= FROZEN_SAMPLES - 1:
                    if self.lost.get(name) != "frozen":
                        self._set(t, name, "frozen")
                    continue
            else:
                self._same[name] = 0
            if name in self._last_valid:
                self._last_valid[name] = t
                if self.lost[name] is not None:
                    self._set(t, name, None)
            clean[name] = z
        return clean

    def check(self, t: float) -> None:
        """Mark the sensors without a valid reading for their staleness time as stale."""
        for name, last in self._last_valid.items():
            if self.lost[name] is None and t - last > self.stale_s[name] + 1e-9:
                self._set(t, name, "stale")

    def _set(self, t: float, name: str, state: str | None) -> None:
        self.lost[name] = state
        self.events.append(SensorEvent(t, name, state or "recovered"))
