"""Seeded off-nominal variants of the built-in scenarios: the families of the off-nominal
Monte Carlo (:mod:`wievle_ocp.studies.offnominal`), also drawn by ``wievle tune
--mismatch`` (:mod:`wievle_ocp.tuning.command`).

A draw is a scenario file's content (the tables as JSON) without its controller: every
controller of a comparison flies the same draw (the same target, plant and sensor
errors). Each family draws from its own random stream of the seed, so adding runs of one
family changes no other family's draws.

- ``mismatch``: the controller designs with the preset; the plant has quadratic drag
  (force and moment coefficients) x U(0.7, 1.3), added mass and entrained water
  x U(0.7, 1.3), net buoyancy +-1 N (displaced volume), the CG moved up to 1 cm in a random
  direction, and on half the runs the T200 at 12 V instead of the preset's thrust curve
  (battery sag; the controller still believes its own limits).
- ``estimation``: the controller flies on the INS/EKF estimate (``mems`` IMU): DVL-aided,
  without the DVL (IMU + depth + compass, the thesis's Pixhawk situation), and DVL-aided
  after 10 s at the surface with a flickering GPS before the dive.
- ``failure``: one thruster (drawn) at health 0 or 0.5 from t = 10 s, known to the
  controller (``set_health``) or not.
- ``compute``: the target alone; the study adds each controller's ``[compute]`` table
  (its solve-time profile on this machine x ``SLOWDOWN``, a Raspberry-Pi-4-class
  computer, ``docs/compute.md``), so a draw holds no ``[compute]`` table.
- ``current``: 0.2 or 0.4 m/s from a random horizontal direction.

Targets are drawn from the given built-in scenarios (default ``TARGETS``: the thesis poses,
Figs. 34-36, the 30 m move and the corridor).
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from wievle_ocp.models.output_layer import ThrustCurve
from wievle_ocp.models.params import load_params
from wievle_ocp.scenario import SCENARIO_DIR

FAMILIES = ("mismatch", "estimation", "failure", "compute", "current")
TARGETS = ("pose-fig34", "pose-fig35", "pose-fig36", "translate-30m", "mpc-corridor")
SLOWDOWN = 4.0
FAULT_AT_S = 10.0
SURFACE_HOLD_S = 10.0
_CONDITIONS = {
    "mismatch": ("preset-curve", "12V-curve"),
    "estimation": ("dvl", "no-dvl", "gps-flicker"),
    "failure": ("known-h0", "unknown-h0", "known-h0.5", "unknown-h0.5"),
    "compute": (f"slowdown-{SLOWDOWN:g}",),
    "current": ("0.2 m/s", "0.4 m/s"),
}
_FAMILY_STREAM = {name: i for i, name in enumerate(FAMILIES)}


@dataclass(frozen=True)
class RunDraw:
    """One run of a family: what every controller flies.

    Attributes
    ----------
    family, condition : str
    run : int
        Index within the family.
    target : str
        Built-in scenario the run starts from.
    scenario_json : str
        The scenario file's content (JSON of the TOML tables), without the controller
        and, in the compute family, without the ``[compute]`` table (per controller).
    """

    family: str
    condition: str
    run: int
    target: str
    scenario_json: str


def base_raw(name: str, preset: str) -> dict[str, Any]:
    """A built-in scenario's tables, flown with ``preset`` and without its controller
    (the controller under test flies it)."""
    raw = tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())
    raw.pop("controller", None)
    raw["preset"] = preset
    return raw


def _mismatch(raw: dict[str, Any], preset: str, rng: np.random.Generator, condition: str
              ) -> None:
    p = load_params(preset)
    rho_g = p.hydrostatics.rho_kg_m3 * p.hydrostatics.g_m_s2
    direction = rng.standard_normal(3)
    cg = np.asarray(p.mass.cg_m) + direction / np.linalg.norm(direction) * rng.uniform(0, 0.01)
    mass_factor = rng.uniform(0.7, 1.3)
    overrides: dict[str, Any] = {
        "drag": {"force_coefficient": p.drag.force_coefficient * rng.uniform(0.7, 1.3),
                 "moment_coefficient": p.drag.moment_coefficient * rng.uniform(0.7, 1.3)},
        "mass": {"added_mass_kg": [a * mass_factor for a in p.mass.added_mass_kg],
                 "entrained_water_kg": p.mass.entrained_water_kg * mass_factor,
                 "cg_m": cg.tolist()},
        "hydrostatics": {"displaced_volume_m3": p.hydrostatics.displaced_volume_m3
                         + rng.uniform(-1.0, 1.0) / rho_g},
    }
    if condition == "12V-curve":
        curve = ThrustCurve.t200("12v", p.thrusters.pwm_neutral_us)
        overrides["thrusters"] = {"esc": "t200_12v", "t_fwd_n": float(curve.t_max),
                                  "t_rev_n": float(curve.t_min)}
    raw["params"] = overrides
    raw["controller"] = {"model": preset}


def _estimation(raw: dict[str, Any], rng: np.random.Generator, condition: str) -> None:
    raw["estimator"] = {
        "kind": "ekf", "imu": "mems",
        "suite": "imu+depth+compass" if condition == "no-dvl" else "imu+depth+compass+dvl",
        "gps": "flicker" if condition == "gps-flicker" else "nominal",
        "seed": int(rng.integers(2**31))}
    if condition == "gps-flicker":
        # at the surface with the GPS flickering for SURFACE_HOLD_S, then the dive
        ref = raw["reference"]
        x0 = raw["initial"]["pose"]
        raw["initial"]["pose"] = [x0[0], x0[1], 0.0, x0[3]]
        ref["step"] = [{"at": SURFACE_HOLD_S, "value": ref["value"]}] + [
            {**s, "at": s["at"] + SURFACE_HOLD_S} for s in ref.get("step", [])]
        ref["value"] = [x0[0], x0[1], 0.0, x0[3]]
        raw["duration"] += SURFACE_HOLD_S


def draw_family(family: str, runs: int, preset: str, seed: int,
                targets: Sequence[str] = TARGETS, duration_s: float | None = None
                ) -> list[RunDraw]:
    """The seeded runs of one family (the same for every controller and executor).

    Parameters
    ----------
    family : str
        One of ``FAMILIES``.
    runs : int
    preset : str
        Vehicle preset the controllers design with (and, but for mismatch, the plant).
    seed : int
    targets : sequence of str
        Built-in scenarios to draw the target from.
    duration_s : float, optional
        Fly each run this long instead of its scenario's duration (before the surface
        phase of the GPS-flicker condition).
    """
    rng = np.random.default_rng([seed, _FAMILY_STREAM[family]])
    conditions = _CONDITIONS[family]
    draws = []
    for run in range(runs):
        condition = conditions[run % len(conditions)]
        # no constrained shallow start for the surface phase: the corridor keeps 0.5 m
        pool = [t for t in targets if not (condition == "gps-flicker" and t == "mpc-corridor")]
        target = pool[int(rng.integers(len(pool)))] if pool else targets[0]
        raw = base_raw(target, preset)
        raw["name"] = f"{target}-{family}-{run}"
        if duration_s is not None:
            raw["duration"] = duration_s
        if family == "mismatch":
            _mismatch(raw, preset, rng, condition)
        elif family == "estimation":
            _estimation(raw, rng, condition)
        elif family == "failure":
            known, health = condition.split("-h")
            raw["fault"] = [{"thruster": int(rng.integers(1, 5)), "at": FAULT_AT_S,
                             "health": float(health), "known": known == "known"}]
        elif family == "current":
            speed = float(condition.split()[0])
            heading = rng.uniform(0.0, 2.0 * math.pi)
            raw["disturbance"] = {"current": [speed * math.cos(heading),
                                              speed * math.sin(heading), 0.0]}
        draws.append(RunDraw(family, condition, run, target, json.dumps(raw, sort_keys=True)))
    return draws
