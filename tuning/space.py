"""What ``wievle tune`` changes per controller, and the tuning file of a candidate.

A candidate is a vector of *knobs*. A ``log`` knob is a factor 10^v on the shipped value
of its entries (v in [-span, +span]; 0 is the shipped value), so one range fits gains of
any magnitude and the search is even in ratio; a ``linear`` knob is the value itself
within [low, high] (for entries whose shipped value is 0, e.g. the rate weight); an
``integer`` knob is a rounded linear one (the horizon). Tied entries share one knob where
the vehicle's symmetry makes them equal (surge and sway of a sphere).

Knobs per controller (entries of ``controllers/gains/<preset>.toml`` table ``[pid]`` or of
``controllers/mpc/<preset>.toml``):

- ``pid``: inner-loop kp and ki of u = v, of w and of r, the anti-windup tracking time of
  u, v, w; outer-loop kp of x = y, of z and of psi; the speed limit.
- ``lqr``: q_position of x = y and of z, q_yaw, q_velocity of u = v = w and of r,
  r_effort, position_cap_m.
- ``mpc-linear``, ``nmpc-rt``: those of lqr, the rate weight r_rate and the horizon.

The written file is the shipped file with the tuned entries replaced, every other entry
(and, for gains, the ``[pid-thesis]`` table) as shipped, in the same layout, so it drops
into ``controllers/gains/`` or ``controllers/mpc/`` and loads with the controllers' own
loaders (checked before it is written).
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wievle_ocp.controllers.cascade import check_gains_file, gains_path
from wievle_ocp.controllers.mpc_config import load_mpc_config, mpc_settings_path
from wievle_ocp.models.validation import InputError
from wievle_ocp.toml_text import toml_value

CONTROLLERS = ("pid", "lqr", "mpc-linear", "nmpc-rt")
LOG_SPAN = 0.6            # pid gains within 10^+-0.6 = x 0.25 .. x 4 of the shipped
WEIGHT_SPAN = 1.0         # MPC/LQR weights within x 0.1 .. x 10


class TuneError(InputError):
    """A ``wievle tune`` request that cannot be run; names the flag."""


@dataclass(frozen=True)
class Knob:
    """One tuned quantity.

    Attributes
    ----------
    name : str
        Label in the report.
    entries : tuple of tuple
        Paths of the file entries it sets (keys from the file's root; an int is a vector
        index).
    kind : {"log", "linear", "integer"}
    low, high : float
        Range of the knob's value (log: of the exponent).
    """

    name: str
    entries: tuple[tuple[Any, ...], ...]
    kind: str
    low: float
    high: float


def _pid_knobs() -> tuple[Knob, ...]:
    v, p = ("pid", "velocity"), ("pid", "pose")
    log = [("velocity.uv.kp", [(*v, "u", "kp"), (*v, "v", "kp")]),
           ("velocity.uv.ki", [(*v, "u", "ki"), (*v, "v", "ki")]),
           ("velocity.w.kp", [(*v, "w", "kp")]), ("velocity.w.ki", [(*v, "w", "ki")]),
           ("velocity.r.kp", [(*v, "r", "kp")]), ("velocity.r.ki", [(*v, "r", "ki")]),
           ("velocity.uvw.tt", [(*v, a, "tt") for a in "uvw"]),
           ("pose.xy.kp", [(*p, "x", "kp"), (*p, "y", "kp")]),
           ("pose.z.kp", [(*p, "z", "kp")]), ("pose.psi.kp", [(*p, "psi", "kp")])]
    knobs = [Knob(n, tuple(e), "log", -LOG_SPAN, LOG_SPAN) for n, e in log]
    # the speed limit: x 0.5 .. x 1.4 (the physical vehicle rolls at high thrust)
    knobs.append(Knob("limits.speed_max_m_s", (("pid", "limits", "speed_max_m_s"),), "log",
                      math.log10(0.5), math.log10(1.4)))
    return tuple(knobs)


def _weight_knobs(horizon: int | None) -> tuple[Knob, ...]:
    w = WEIGHT_SPAN
    knobs = [Knob("q_position.xy", (("q_position", 0), ("q_position", 1)), "log", -w, w),
             Knob("q_position.z", (("q_position", 2),), "log", -w, w),
             Knob("q_yaw", (("q_yaw",),), "log", -w, w),
             Knob("q_velocity.uvw", tuple(("q_velocity", i) for i in range(3)), "log", -w, w),
             Knob("q_velocity.r", (("q_velocity", 3),), "log", -w, w),
             Knob("r_effort", (("r_effort",),), "log", -w, w),
             Knob("position_cap_m", (("position_cap_m",),), "log", math.log10(0.5),
                  math.log10(3.0))]
    if horizon is not None:
        knobs += [Knob("r_rate", (("r_rate",),), "linear", 0.0, 0.01),
                  Knob("horizon", (("horizon",),), "integer", max(5, horizon // 2),
                       2 * horizon)]
    return tuple(knobs)


@dataclass(frozen=True)
class TuningSpace:
    """The knobs of one controller and the shipped file they act on.

    Attributes
    ----------
    controller : str
    source : str
        The shipped tuning file (path).
    shipped : dict
        Its parsed content.
    knobs : tuple of Knob
    """

    controller: str
    source: str
    shipped: dict[str, Any]
    knobs: tuple[Knob, ...]

    @property
    def file_name(self) -> str:
        """``gains.toml`` (pid) or ``mpc.toml``."""
        return "gains.toml" if self.controller == "pid" else "mpc.toml"

    @property
    def flag(self) -> str:
        """The ``wievle sim`` flag that flies the file."""
        return "--gains" if self.controller == "pid" else "--mpc-settings"

    def shipped_vector(self) -> np.ndarray:
        """The knob vector of the shipped file (log knobs 0)."""
        out = []
        for k in self.knobs:
            if k.kind == "log":
                out.append(0.0)
            else:
                out.append(float(_get(self.shipped, k.entries[0])))
        return np.array(out)

    def bounds(self) -> list[tuple[float, float]]:
        """Range of every knob."""
        return [(k.low, k.high) for k in self.knobs]

    def values(self, vector: np.ndarray) -> dict[str, float]:
        """The file values a vector sets, one per knob (the first entry's)."""
        tuned = self.apply(vector)
        return {k.name: float(_get(tuned, k.entries[0])) for k in self.knobs}

    def apply(self, vector: np.ndarray) -> dict[str, Any]:
        """The shipped content with the knobs of ``vector`` applied."""
        out = json.loads(json.dumps(self.shipped))
        for k, v in zip(self.knobs, vector, strict=True):
            for entry in k.entries:
                if k.kind == "log":
                    new: float | int = float(_get(self.shipped, entry)) * 10.0 ** float(v)
                    new = float(f"{new:.6g}")
                elif k.kind == "integer":
                    new = int(round(float(v)))
                else:
                    new = float(f"{float(v):.6g}")
                _set(out, entry, new)
        return out

    def text(self, vector: np.ndarray, header: str) -> str:
        """The tuning file of ``vector`` (TOML, the shipped layout)."""
        content = self.apply(vector)
        lines = [f"# {line}" for line in header.splitlines()]
        if self.controller == "pid":
            for ctrl, tables in content.items():
                for table, rows in tables.items():
                    lines += ["", f"[{ctrl}.{table}]"]
                    lines += [f"{key} = {toml_value(value)}" for key, value in rows.items()]
        else:
            lines += [f"{key} = {toml_value(value)}" for key, value in content.items()]
        return "\n".join(lines) + "\n"


def _get(content: dict[str, Any], entry: tuple[Any, ...]) -> Any:
    node: Any = content
    for key in entry:
        node = node[key]
    return node


def _set(content: dict[str, Any], entry: tuple[Any, ...], value: float | int) -> None:
    node: Any = content
    for key in entry[:-1]:
        node = node[key]
    node[entry[-1]] = value


def tuning_space(controller: str, preset: str) -> TuningSpace:
    """The knobs of ``controller`` on the shipped file of ``preset``.

    Raises
    ------
    TuneError
        A controller that is not tunable here.
    InputError
        The shipped file does not load.
    """
    if controller not in CONTROLLERS:
        raise TuneError(f"CONTROLLER: {controller!r} cannot be tuned (tunable: "
                        f"{', '.join(CONTROLLERS)})")
    if controller == "pid":
        path = gains_path(preset)
        check_gains_file(str(path))
        knobs = _pid_knobs()
    else:
        path = mpc_settings_path(preset)
        config = load_mpc_config(str(path))
        knobs = _weight_knobs(None if controller == "lqr" else config.horizon)
    shipped = tomllib.loads(Path(path).read_text())
    return TuningSpace(controller, str(path), shipped, knobs)


def check_file(space: TuningSpace, path: Path) -> None:
    """Load a written tuning file with the controllers' own loader (raises on a bad one)."""
    if space.controller == "pid":
        check_gains_file(str(path))
    else:
        load_mpc_config(str(path))
