"""Scenarios: what to simulate, loaded and validated from TOML.

A scenario file (degrees only here, at the user-facing edge; SI inside)::

    name = "my-run"
    preset = "thesis"            # built-in preset name or path to a parameter TOML
    duration = 20.0              # s
    controller = "open-loop"     # optional; default by reference kind
    [params]                     # optional overrides of the preset, same tables (the plant)
    hydrostatics = { rho_kg_m3 = 1026.0 }
    [rates]                      # optional
    controller_hz = 100.0
    plant_hz = 1000.0
    [initial]
    pose = [0.0, 0.0, 5.0, 0.0]  # x, y, z [m], yaw [deg]
    attitude = [0.0, 0.0]        # roll, pitch [deg], optional
    velocity = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # u, v, w [m/s], p, q, r [deg/s], optional
    [reference]
    kind = "pose"                # "pose" | "velocity" | "thrust"
    value = [1.0, 1.0, 5.0, 90.0]
    [[reference.step]]           # optional piecewise-constant changes
    at = 10.0
    value = [0.0, 0.0, 5.0, 0.0]
    [disturbance]
    current = [0.0, 0.0, 0.0]    # NED water velocity [m/s]
    [[fault]]
    thruster = 3                 # 1-based
    at = 10.0
    health = 0.0
    known = true                 # the controller is told (set_health); false: it is not
    [constraints]  # optional: depth limits and walls, see wievle_ocp.models.environment
    depth = [0.5, 20.0]
    [estimator]  # optional: what the controller sees, see wievle_ocp.estimation.config
    kind = "ekf"                 # "truth" (default) | "ekf"; also imu, suite, gps, seed
    [compute]                    # optional: computation delay, see wievle_ocp.compute
    delay = "measured"
    [failsafe]                   # optional: navigation failsafe, see wievle_ocp.failsafe
    behaviour = "hold"           # "hold" (default) | "surface" | "off"
    [[sensor_fault]]             # optional: see wievle_ocp.estimation.sensor_faults
    sensor = "dvl"
    kind = "dropout"             # "dropout" | "frozen" | "nan" | "step"
    at = 20.0
    duration = 30.0

Instead of the ``controller = NAME`` string, a table gives the controller its own model of
the vehicle (model mismatch; the plant stays the scenario's ``preset`` and ``[params]``)::

    [controller]
    name = "nmpc-rt"             # optional; default by reference kind
    model = "physical"           # preset name or parameter TOML (default: the plant's)
    mpc = "my-mpc.toml"          # optional: MPC/LQR settings (default controllers/mpc/)
    gains = "my-gains.toml"      # optional: PID gains (default controllers/gains/)
    [controller.params]          # optional overrides of that model, same tables
    drag = { force_coefficient = 0.47 }

Paths are relative to the scenario file. Rates must give whole numbers of plant steps
(``controller_hz`` and ``[estimator] imu_hz`` against ``plant_hz``); pose targets must lie
within ``[constraints]`` and clear of its walls and blocks; an angle that looks like radians
(:func:`looks_like_radians`) is rejected.

Reference values: pose ``[x, y, z, yaw_deg]``; velocity ``[u, v, w, r]`` in m/s and
deg/s; thrust ``[T1, T2, T3, T4]`` in N, or by name:
``"full"`` (T_FWD), ``"reverse"`` (T_REV), ``"off"``, ``"hover"`` (exact trim),
``"static_depth_hold"`` (thesis eq. 29) and ``"balance"`` (T_decrease, eq. 31).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from wievle_ocp.compute import ComputeModel, compute_model
from wievle_ocp.controllers import controller_names
from wievle_ocp.controllers.cascade import check_gains_file
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.estimation.config import estimator_config
from wievle_ocp.estimation.sensor_faults import SensorFault, sensor_faults
from wievle_ocp.failsafe import FailsafeConfig, failsafe_config
from wievle_ocp.models.environment import Environment, environment_from_dict
from wievle_ocp.models.params import ParameterError, VehicleParams, load_params
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.validation import Fields, InputError, did_you_mean, read_toml

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
REFERENCE_KINDS = ("pose", "velocity", "thrust")
THRUST_LEVELS = ("full", "reverse", "off", "hover", "static_depth_hold", "balance")
_TOP_KEYS = {"name", "description", "preset", "duration", "controller", "params", "rates",
             "initial", "reference", "disturbance", "fault", "constraints", "estimator",
             "compute", "failsafe", "sensor_fault"}


class ScenarioError(InputError):
    """A scenario file is invalid; the message names the file and the field."""


@dataclass(frozen=True)
class ReferenceStep:
    """A change of the reference at time ``at`` [s]; ``value`` in the file's units."""

    at: float
    value: tuple[Any, ...]


@dataclass(frozen=True)
class Fault:
    """Thruster ``index`` (0-based) drops to ``health`` (0..1) at time ``at`` [s]; a
    ``known`` fault is reported to the controller at that time."""

    index: int
    at: float
    health: float
    known: bool = True


@dataclass(frozen=True)
class Scenario:
    """A validated scenario. Angles are stored in radians.

    Attributes
    ----------
    initial_state : (12,) array
        6-DOF state at t = 0 (state order of docs/design.md, Conventions), SI units.
    reference_kind : str
    reference_steps : tuple of ReferenceStep
        The first step is at t = 0; values as written (degrees for pose yaw, names allowed
        for thrust) and resolved by :meth:`reference_table`.
    controller_mpc, controller_gains : str or None
        ``[controller] mpc`` / ``gains``: the MPC/LQR settings and PID gains file (preset
        name or TOML path); None: the controller model's preset's own.
    failsafe : FailsafeConfig
        ``[failsafe]``: the navigation failsafe (acts when the controller sees an estimate).
    sensor_faults : tuple of SensorFault
        ``[[sensor_fault]]``: faults of the aiding sensors (with an estimator).
    """

    name: str
    description: str
    preset: str
    param_overrides: Mapping[str, Any]
    duration: float
    controller: str
    controller_hz: float
    plant_hz: float
    initial_state: np.ndarray
    reference_kind: str
    reference_steps: tuple[ReferenceStep, ...]
    current: tuple[float, float, float]
    faults: tuple[Fault, ...] = ()
    environment: Environment = field(default_factory=Environment)
    source: str = "<scenario>"
    extra: Mapping[str, Any] = field(default_factory=dict)
    controller_model: str | None = None
    controller_overrides: Mapping[str, Any] = field(default_factory=dict)
    compute: ComputeModel = field(default_factory=ComputeModel)
    controller_mpc: str | None = None
    controller_gains: str | None = None
    failsafe: FailsafeConfig = field(default_factory=FailsafeConfig)
    sensor_faults: tuple[SensorFault, ...] = ()

    def vehicle_params(self) -> VehicleParams:
        """The plant: the scenario's preset with its ``[params]`` overrides applied."""
        try:
            return load_params(self.preset, self.param_overrides)
        except ParameterError as exc:
            raise ScenarioError(f"{self.source}: preset/params: {exc}") from None

    @property
    def mismatched(self) -> bool:
        """Whether the controller designs with a model other than the plant."""
        return self.controller_model is not None or bool(self.controller_overrides)

    def controller_params(self) -> VehicleParams:
        """The model the controller designs with: ``[controller] model`` (default: the
        plant's preset and ``[params]``) with ``[controller.params]`` applied."""
        if self.controller_model is None:
            preset, overrides = self.preset, merge_overrides(self.param_overrides,
                                                             self.controller_overrides)
        else:
            preset, overrides = self.controller_model, self.controller_overrides
        try:
            return load_params(preset, overrides)
        except ParameterError as exc:
            raise ScenarioError(f"{self.source}: controller.model/params: {exc}") from None

    def with_controller_model(self, model: str) -> Scenario:
        """The same scenario with the controller designing on the preset or parameter TOML
        ``model`` (``wievle sim --controller-model``).

        Raises
        ------
        ParameterError
            The model does not load (checked here, before any simulation).
        """
        load_params(model)
        return replace(self, controller_model=model, controller_overrides={})

    def with_tuning(self, mpc: str | None = None, gains: str | None = None) -> Scenario:
        """The same scenario with the controller's MPC/LQR settings and PID gains taken from
        these files (preset names or TOML paths; None keeps the scenario's), e.g.
        ``wievle sim --mpc-settings FILE --gains FILE``.

        Raises
        ------
        ScenarioError
            A file that does not load (checked here, before any simulation).
        """
        for key, value, load in (("mpc", mpc, load_mpc_config), ("gains", gains,
                                                                    check_gains_file)):
            if value is not None:
                try:
                    load(value)
                except InputError as exc:
                    raise ScenarioError(f"{self.source}: controller.{key}: {exc}") from None
        return replace(self, controller_mpc=mpc or self.controller_mpc,
                       controller_gains=gains or self.controller_gains)

    def with_preset(self, preset: str) -> Scenario:
        """The same scenario flown with another vehicle preset (name or TOML path).

        Raises
        ------
        ParameterError
            The preset does not load (checked here, before any simulation).
        """
        if preset == self.preset:
            return self
        load_params(preset)
        return replace(self, preset=preset)

    def reference_table(self, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
        """Switch times (n,) [s] and reference values (n, 4) in SI (yaw in rad)."""
        times = np.array([s.at for s in self.reference_steps])
        values = np.array([_resolve_value(self.reference_kind, s.value, params)
                           for s in self.reference_steps])
        return times, values


def merge_overrides(base: Mapping[str, Any], extra: Mapping[str, Any]) -> dict[str, Any]:
    """Parameter overrides ``extra`` on top of ``base``, table by table."""
    out = {k: dict(v) if isinstance(v, Mapping) else v for k, v in base.items()}
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


def thrust_level(name: str, params: VehicleParams) -> float:
    """Per-thruster thrust [N] of a named open-loop level (thesis ch. III D).

    ``hover`` is the exact trim (B - W) / sum(B_heave); ``static_depth_hold`` is eq. 29,
    1.1928 |B| / 4 (the gain is (B - W) / (4 sin 45 deg) / (B / 4): erratum 6);
    ``balance`` is eq. 31, 2 * static depth hold - T_FWD.
    """
    t = params.thrusters
    static = 1.1928 * params.buoyancy_n / 4.0
    levels = {
        "full": t.t_fwd_n,
        "reverse": t.t_rev_n,
        "off": 0.0,
        "hover": params.net_buoyancy_n / float(thruster_geometry(params).B[2].sum()),
        "static_depth_hold": static,
        "balance": static - (t.t_fwd_n - static),
    }
    return levels[name]


def _resolve_value(kind: str, value: tuple[Any, ...], params: VehicleParams) -> np.ndarray:
    if kind == "thrust":
        return np.array([thrust_level(v, params) if isinstance(v, str) else float(v)
                         for v in value])
    out = np.array(value, dtype=float)
    if kind in ("pose", "velocity"):   # yaw [deg] or yaw rate [deg/s] at the edge
        out[3] = math.radians(out[3])
    return out


# --------------------------------------------------------------------------- loading

def scenario_names() -> list[str]:
    """Names of the built-in scenarios."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a built-in scenario (by name) or a scenario TOML file.

    Raises
    ------
    ScenarioError
        With a one-line message naming the file and the field.
    """
    candidate = Path(name_or_path)
    # A file is a scenario file; a folder is not (``wievle sim NAME --out NAME`` leaves a
    # folder named like the built-in it ran, which must not shadow it).
    if candidate.suffix == ".toml" or candidate.is_file():
        path = candidate
        if not path.is_file():
            raise ScenarioError(f"{path}: scenario file not found")
    elif candidate.is_dir() and str(name_or_path) not in scenario_names():
        raise ScenarioError(f"{candidate}: a folder, not a scenario file (a scenario is a "
                            "built-in name or a .toml file)")
    else:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
        if not path.is_file():
            raise ScenarioError(
                f"unknown scenario {str(name_or_path)!r}"
                f"{did_you_mean(str(name_or_path), scenario_names())} "
                "(`wievle scenarios` lists the built-ins; a file needs the .toml suffix)")
    return scenario_from_dict(read_toml(path, ScenarioError), source=str(path))


def whole_plant_steps(period_s: float, plant_dt: float) -> int | None:
    """``period_s`` [s] as a whole number (>= 1) of plant steps of ``plant_dt`` [s], or None
    when it is not one (to a relative 1e-6)."""
    steps = period_s / plant_dt
    n = round(steps)
    if n < 1 or abs(steps - n) > 1e-6 * max(1.0, steps):
        return None
    return int(n)


def looks_like_radians(angle_deg: float) -> float | None:
    """The angle in degrees that ``angle_deg`` would be if it had been written in radians,
    when it looks like radians; else None.

    It looks like radians when it is not a whole number of degrees, lies within
    +-(2 pi + tol) and is within ``RADIAN_TOL`` = 2 mrad of a non-zero multiple of pi/12 (15
    deg): 1.5708, 1.57, 3.1416, 0.785, -4.712 do; 0.5, 1.5, 2.0, 3.0, 45.0 do not.
    """
    if angle_deg == int(angle_deg) or abs(angle_deg) > TWO_PI + RADIAN_TOL:
        return None
    k = round(angle_deg / (math.pi / 12.0))
    if k == 0 or abs(angle_deg - k * math.pi / 12.0) >= RADIAN_TOL:
        return None
    return k * 15.0


def scenario_from_dict(raw: Mapping[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a parsed scenario mapping (see the module docstring for the keys).

    One small parser per table below; each raises :class:`ScenarioError` naming the
    source and the field.
    """
    check = Fields(source, ScenarioError)
    check.table(raw, "", _TOP_KEYS, required=("name", "preset", "duration", "initial",
                                              "reference"))
    name = check.text(raw["name"], "name")
    description = check.text(raw.get("description", ""), "description")
    duration = check.number(raw["duration"], "duration", positive=True, unit="s")
    x0 = _initial_state(check, raw["initial"])
    kind, steps = _reference(check, raw["reference"], duration)
    dist = check.table(raw.get("disturbance", {}), "disturbance", ("current",))
    current = check.vector(dist.get("current", [0.0, 0.0, 0.0]), 3, "disturbance.current")
    faults = _faults(check, raw, duration)
    controller_hz, plant_hz = _rates(check, raw.get("rates", {}))
    controller = _controller_table(check, raw.get("controller", {}), kind, source)
    overrides = check.table(raw.get("params", {}), "params", None)
    preset = _relative_to(check.text(raw["preset"], "preset", "a preset name or path"), source)
    environment = _in_source(source, environment_from_dict, raw.get("constraints"))
    compute = _in_source(source, compute_model, raw.get("compute"))
    failsafe = _in_source(source, failsafe_config, raw.get("failsafe"))
    faults_of_sensors = _in_source(source, sensor_faults, raw.get("sensor_fault", []),
                                   duration)
    if "estimator" in raw:
        imu_hz = _in_source(source, estimator_config, raw["estimator"]).imu_hz
        _divides(check, imu_hz, plant_hz, "estimator.imu_hz")

    scenario = Scenario(
        name=name,
        description=description,
        preset=preset,
        param_overrides=dict(overrides),
        duration=duration,
        controller=controller["name"],
        controller_hz=controller_hz,
        plant_hz=plant_hz,
        initial_state=x0,
        reference_kind=kind,
        reference_steps=tuple(steps),
        current=tuple(current),
        faults=tuple(faults),
        environment=environment,
        source=source,
        extra={k: raw[k] for k in ("estimator",) if k in raw},
        controller_model=controller["model"],
        controller_overrides=dict(controller["params"]),
        compute=compute,
        failsafe=failsafe,
        sensor_faults=faults_of_sensors,
    ).with_tuning(controller["mpc"], controller["gains"])
    params = scenario.vehicle_params()  # surface parameter errors now, naming the scenario
    if scenario.mismatched:
        scenario.controller_params()
    if kind == "pose":
        _check_targets(check, steps, environment, params.hull.radius_m)
    return scenario


def _in_source(source: str, parse: Callable[..., Any], *args: Any) -> Any:
    """``parse(*args)`` of a table with its own parser; its InputError names the file."""
    try:
        return parse(*args)
    except InputError as exc:
        raise ScenarioError(f"{source}: {exc}") from None


def _initial_state(check: Fields, raw: Any) -> np.ndarray:
    """``[initial]``: the 6-DOF state (SI) from the pose, attitude [deg] and velocity."""
    initial = check.table(raw, "initial", ("pose", "attitude", "velocity"), required=("pose",))
    pose = check.vector(initial["pose"], 4, "initial.pose")
    if pose[2] < 0.0:
        raise check.fail("initial.pose", f"z = {pose[2]} m is above the surface "
                         "(z is depth, >= 0)")
    _degrees(check, pose[3], "initial.pose[3]", "yaw")
    attitude = check.vector(initial.get("attitude", [0.0, 0.0]), 2, "initial.attitude")
    for i, angle in enumerate(("roll", "pitch")):
        _degrees(check, attitude[i], f"initial.attitude[{i}]", angle)
    velocity = check.vector(initial.get("velocity", [0.0] * 6), 6, "initial.velocity")
    x0 = np.zeros(12)
    x0[0:3] = pose[0:3]
    x0[3:5] = np.deg2rad(attitude)
    x0[5] = math.radians(pose[3])
    x0[6:9] = velocity[0:3]                     # u, v, w [m/s]
    x0[9:12] = np.deg2rad(velocity[3:6])        # p, q, r: deg/s at the edge
    return x0


def _reference(check: Fields, raw: Any, duration: float
               ) -> tuple[str, list[ReferenceStep]]:
    """``[reference]``: its kind and the steps (the initial value at t = 0 first)."""
    ref = check.table(raw, "reference", ("kind", "value", "step"), required=("kind", "value"))
    kind = check.choice(ref["kind"], REFERENCE_KINDS, "reference.kind")
    steps = [ReferenceStep(0.0, _reference_value(kind, ref["value"], "reference.value",
                                                 check))]
    for i, step in enumerate(check.entries(ref, "step", "reference")):
        where = f"reference.step[{i}]"
        step = check.table(step, where, ("at", "value"), required=("at", "value"))
        at = check.number(step["at"], f"{where}.at")
        if not steps[-1].at < at <= duration:
            raise check.fail(f"{where}.at", f"{at} s must increase and lie within the duration")
        steps.append(ReferenceStep(at, _reference_value(kind, step["value"], f"{where}.value",
                                                        check)))
    return kind, steps


def _faults(check: Fields, raw: Mapping[str, Any], duration: float) -> list[Fault]:
    """``[[fault]]``: thruster faults (1-based thruster numbers in the file)."""
    faults = []
    for i, entry in enumerate(check.entries(raw, "fault", "")):
        where = f"fault[{i}]"
        entry = check.table(entry, where, ("thruster", "at", "health", "known"),
                            required=("thruster", "at", "health"))
        number = check.number(entry["thruster"], f"{where}.thruster", integer=True)
        if not 1 <= number <= 4:
            raise check.fail(f"{where}.thruster", f"must be 1..4 (1-based), got {number}")
        health = check.number(entry["health"], f"{where}.health")
        if not 0.0 <= health <= 1.0:
            raise check.fail(f"{where}.health", f"must be within [0, 1], got {health}")
        at = check.number(entry["at"], f"{where}.at")
        if not 0.0 <= at <= duration:
            raise check.fail(f"{where}.at", f"{at} s must lie within [0, duration]")
        known = entry.get("known", True)
        if not isinstance(known, bool):
            raise check.fail(f"{where}.known", f"expected true or false, got {known!r}")
        faults.append(Fault(number - 1, at, health, known))
    return faults


def _rates(check: Fields, raw: Any) -> tuple[float, float]:
    """``[rates]``: (controller_hz, plant_hz), the controller period whole plant steps."""
    rates = check.table(raw, "rates", ("controller_hz", "plant_hz"))
    controller_hz = check.number(rates.get("controller_hz", 100.0), "rates.controller_hz",
                                 positive=True, unit="Hz")
    plant_hz = check.number(rates.get("plant_hz", 1000.0), "rates.plant_hz", positive=True,
                            unit="Hz")
    if plant_hz < 500.0 or plant_hz < controller_hz:
        raise check.fail("rates.plant_hz", f"must be >= 500 Hz and >= controller_hz, got "
                         f"{plant_hz}")
    _divides(check, controller_hz, plant_hz, "rates.controller_hz")
    return controller_hz, plant_hz


def _controller_table(check: Fields, raw: Any, kind: str, source: str) -> dict[str, Any]:
    """``[controller]`` (or ``controller = "NAME"``): name (default by reference kind),
    model and tuning files (relative to the scenario) and model overrides."""
    entry = {"name": raw} if isinstance(raw, str) else raw
    entry = check.table(entry, "controller", ("name", "model", "params", "mpc", "gains"))
    name = entry.get("name", "open-loop" if kind == "thrust" else "pid")
    check.choice(name, controller_names(), "controller.name")
    return {"name": name, "model": _path_entry(check, entry, "model", source),
            "params": check.table(entry.get("params", {}), "controller.params", None),
            "mpc": _path_entry(check, entry, "mpc", source),
            "gains": _path_entry(check, entry, "gains", source)}


TWO_PI = 2.0 * math.pi
RADIAN_TOL = 2e-3   # rad: how close to a multiple of pi/12 a value must be to look like radians


def _degrees(check: Fields, value: float, where: str, what: str) -> None:
    """Reject an angle written in radians where the file wants degrees."""
    degrees = looks_like_radians(value)
    if degrees is not None:
        raise check.fail(where, f"{what} = {value} looks like radians ({degrees:g} deg); "
                         f"angles are in degrees here: write {degrees:g}")


def _divides(check: Fields, rate_hz: float, plant_hz: float, where: str) -> None:
    if whole_plant_steps(1.0 / rate_hz, 1.0 / plant_hz) is None:
        raise check.fail(where, f"{rate_hz:g} Hz is not a whole number of plant steps at "
                         f"rates.plant_hz = {plant_hz:g} Hz (plant_hz / rate = "
                         f"{plant_hz / rate_hz:.6g})")


def _check_targets(check: Fields, steps: list[ReferenceStep], environment: Environment,
                   hull_radius_m: float) -> None:
    """Pose targets must lie within the depth limits and clear of every wall and block."""
    for i, step in enumerate(steps):
        where = "reference.value" if i == 0 else f"reference.step[{i - 1}].value"
        x, y, z = step.value[:3]
        if not environment.depth_min_m <= z <= environment.depth_max_m:
            raise check.fail(where, f"target depth {z} m is outside constraints.depth "
                             f"[{environment.depth_min_m}, {environment.depth_max_m}] m")
        obstacle = environment.obstacle_at(np.array([x, y]), hull_radius_m)
        if obstacle is not None:
            raise check.fail(where, f"target (x, y) = ({x}, {y}) m puts the hull (radius "
                             f"{hull_radius_m} m) inside {obstacle}")


def _path_entry(check: Fields, entry: Mapping[str, Any], key: str, source: str) -> str | None:
    """``[controller] key``: a preset name or a TOML path (relative to the scenario)."""
    if key not in entry:
        return None
    return _relative_to(check.text(entry[key], f"controller.{key}", "a preset name or path"),
                        source)


def _relative_to(preset: str, source: str) -> str:
    """A relative parameter-file path is relative to the scenario file."""
    if Path(preset).suffix == ".toml" and not Path(preset).is_absolute():
        return str(Path(source).parent / preset)
    return preset


def _reference_value(kind: str, value: Any, where: str, check: Fields) -> tuple[Any, ...]:
    if kind == "thrust":
        if not isinstance(value, list) or len(value) != 4:
            raise check.fail(where, f"expected 4 thrusts [N] or level names, got {value!r}")
        return tuple(check.choice(v, THRUST_LEVELS, f"{where}[{i}]") if isinstance(v, str)
                     else check.number(v, f"{where}[{i}]") for i, v in enumerate(value))
    vec = check.vector(value, 4, where)
    if kind == "pose":
        if vec[2] < 0.0:
            raise check.fail(where, f"target z = {vec[2]} m is above the surface "
                             "(z is depth, >= 0)")
        _degrees(check, vec[3], f"{where}[3]", "yaw")
    return tuple(float(v) for v in vec)
