"""Experiment design for identification: ``wievle excite``.

**Closed loop, not open loop.** The experiment is a pose-reference excitation flown by a
stabilising controller (default the ``pid`` cascade), not an open-loop thrust schedule.
Before identification the model is exactly what is not known: an open-loop schedule
computed on it drifts with every error of it (1 N of buoyancy error alone moves the
30 cm vehicle ~1 m in 4 s, 0.5 a t^2 with a ~ 1 N / 27 kg) and, in a pool, ends on a wall,
the floor or the surface within seconds. In closed loop the controller holds the vehicle
in the box and the depth band whatever the model error, and the excitation is still
informative: the identification fits the *logged* thrust commands (direct closed-loop
identification, Ljung 1999, System Identification, 2nd ed., sec. 13.4). The price: the
input is fed back from the measurements; with white measurement noise and the true model
in the model set the output-error estimate stays consistent (the residual at t_k is the
noise at t_k, which the input, computed from earlier measurements, does not depend on),
whereas process noise (waves, a current that changes) would bias it.

**Family.** A multisine per excited axis (x, y, z [m], yaw [deg]) about the centre of the
pool and of the depth band (Pintelon & Schoukens 2012, System Identification: a Frequency
Domain Approach, sec. 5.2): harmonics k / T of the duration T, ``sines_per_axis`` per axis
on a logarithmic grid from 2 / T to ``f_max``, the axes on interleaved harmonics (no two
axes share a frequency, so their effects are not confounded), random phases from a phase
seed, normalised to a peak of 1, faded in and out over ``fade_s`` with a raised cosine, and
scaled by the axis amplitude. It is written as pose steps every ``reference_dt_s`` (the
piecewise-constant reference a scenario and an autopilot's waypoint queue both take).

**Criterion.** D-optimality (Goodwin & Payne 1977, Dynamic System Identification, ch. 6):
maximise log det of the scaled Fisher information of the fitted parameters plus the
estimator's prior (:func:`wievle_ocp.identification.estimate.log_det_criterion`). The information is
the one ``wievle identify`` computes
(:func:`wievle_ocp.identification.estimate.expected_information`,
the linearised sensitivities of the multiple-shooting output-error problem) on the
noise-free closed-loop simulation of the design with the preset, weighted by the sensor
noise of the IMU preset, depth sensor and DVL
(:class:`wievle_ocp.identification.logs.MeasurementNoise`).

**Constraints,** checked by simulating every candidate: the hull stays inside the pool
box (clearance >= 0 from every wall), the centre within the depth band, and every thrust
command within ``thrust_fraction`` of the limits [T_REV, T_FWD] (the controller keeps
authority to stabilise). A candidate that breaks one gets ``PENALTY`` plus its violation,
so any feasible design beats every infeasible one.

**Optimiser.** SciPy's differential evolution (Storn & Price 1997) over the axis
amplitudes (as fractions of the room the pool leaves), log f_max and the phase seed (an
integer variable), seeded, a Latin-hypercube population with the middle of the ranges as
its first member; each generation's candidates are simulated in parallel through
:func:`wievle_ocp.executor.run_cases`. Derivative-free because the criterion of a
closed-loop simulation with saturations is not smooth in the design, and the phase seed is
discrete.

Expected 95 % intervals: +-1.96 sqrt(diag F^-1) at the preset's values (the Cramer-Rao
bound, what ``wievle identify`` will report when the preset is close to the vehicle).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.optimize import differential_evolution
from scipy.stats import qmc

from wievle_ocp.atomic import atomic_directory, atomic_write_text
from wievle_ocp.controllers import controller_names
from wievle_ocp.estimation.sensors import IMU_PRESETS, SensorSpecs
from wievle_ocp.identification.estimate import (
    Z95,
    IdentifySettings,
    covariance,
    expected_information,
    log_det_criterion,
)
from wievle_ocp.identification.flight_log import CHANNELS
from wievle_ocp.identification.logs import (
    MeasurementNoise,
    sample_rate_hz,
    table_log,
    thinned,
)
from wievle_ocp.identification.model import parse_fit
from wievle_ocp.models.params import VehicleParams, load_params
from wievle_ocp.models.validation import InputError
from wievle_ocp.provenance import with_version
from wievle_ocp.scenario import load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate
from wievle_ocp.toml_text import toml_value

AXES = ("x", "y", "z", "yaw")
AXIS_UNITS = ("m", "m", "m", "deg")
PENALTY = 1e6
# The rounding of the written reference: 1 mm and 0.1 deg (a 0.1-deg grid never comes
# within wievle_ocp.scenario.RADIAN_TOL of a multiple of 15 deg in radians, so no yaw value
# looks like radians to the scenario loader).
_DECIMALS = (3, 3, 3, 1)


class ExciteError(InputError):
    """A ``wievle excite`` flag that cannot give an experiment; names the flag."""


@dataclass(frozen=True)
class Pool:
    """Where the experiment must stay.

    Attributes
    ----------
    length_m, width_m : float
        Box in x and y, centred on the origin [m]; the hull must stay inside.
    depth_min_m, depth_max_m : float
        Depth band of the centre [m].
    margin_m : float
        Room the reference leaves to the walls (hull surface) and to the depth limits [m],
        for the controller's tracking error.
    thrust_fraction : float
        Every thrust command within this fraction of [T_REV, T_FWD].
    """

    length_m: float = 6.0
    width_m: float = 4.0
    depth_min_m: float = 1.0
    depth_max_m: float = 3.0
    margin_m: float = 0.3
    thrust_fraction: float = 0.9


@dataclass(frozen=True)
class ExciteSettings:
    """The design problem besides the pool.

    Attributes
    ----------
    preset : str
        Preset name or parameter TOML the design is simulated on.
    fit : tuple of str
        ``--fit`` names.
    duration_s : float
        Length of the experiment [s].
    axes : tuple of str
        Excited axes, from :data:`AXES`.
    controller : str
        Stabilising controller (a pose controller of the registry).
    reference_dt_s : float
        Interval of the written pose steps [s].
    sines_per_axis : int
        Multisine components per axis.
    f_max_range_hz : (float, float)
        Range of the highest frequency the optimiser may choose [Hz].
    yaw_max_deg : float
        Largest yaw amplitude [deg].
    fade_s : float
        Raised-cosine fade in and out [s].
    phase_seeds : int
        Phase realisations the optimiser chooses from (0 .. phase_seeds - 1).
    population, generations : int
        Differential evolution: candidates per generation, generations after the first.
    seed : int
        Seed of the optimiser.
    imu : str
        IMU preset whose gyro noise weighs the rates.
    log_rate_hz : float or None
        Rate the vehicle will log at [Hz]: each candidate's run is thinned to it
        (:func:`wievle_ocp.identification.logs.thinned`) before its information is
        computed, each sample with the noise of the 100 Hz stream it is taken from (a
        telemetry stream samples the autopilot's estimate, it does not average it); None
        keeps the simulation's 100 Hz.
    """

    preset: str
    fit: tuple[str, ...]
    duration_s: float
    axes: tuple[str, ...] = AXES
    controller: str = "pid"
    reference_dt_s: float = 0.2
    sines_per_axis: int = 4
    f_max_range_hz: tuple[float, float] = (0.1, 0.6)
    yaw_max_deg: float = 60.0
    fade_s: float = 2.0
    phase_seeds: int = 8
    population: int = 12
    generations: int = 3
    seed: int = 0
    imu: str = "mems"
    log_rate_hz: float | None = None


@dataclass(frozen=True)
class Design:
    """One member of the multisine family.

    Attributes
    ----------
    amplitude : (4,) tuple
        Peak of each axis about the centre: x, y, z [m], yaw [deg] (0: not excited).
    f_max_hz : float
        Highest frequency [Hz].
    phase_seed : int
    """

    amplitude: tuple[float, float, float, float]
    f_max_hz: float
    phase_seed: int


def amplitude_limits(pool: Pool, settings: ExciteSettings, radius_m: float) -> np.ndarray:
    """Largest amplitude of each axis (4,): the room the pool leaves with the margin
    (x, y, z [m]), and ``yaw_max_deg``; 0 for an axis not excited.

    Raises
    ------
    ExciteError
        An excited axis with no room (a box or band too small for the hull and margin).
    """
    room = np.array([pool.length_m / 2 - radius_m - pool.margin_m,
                     pool.width_m / 2 - radius_m - pool.margin_m,
                     (pool.depth_max_m - pool.depth_min_m) / 2 - pool.margin_m,
                     settings.yaw_max_deg])
    flags = ("--pool (length)", "--pool (width)", "--depth", "--yaw-max")
    for i, axis in enumerate(AXES):
        if axis in settings.axes and room[i] <= 0.0:
            raise ExciteError(f"{flags[i]}: leaves no room to excite {axis} (hull radius "
                              f"{radius_m} m, margin {pool.margin_m} m)")
    return np.array([room[i] if a in settings.axes else 0.0 for i, a in enumerate(AXES)])


def frequencies(design: Design, settings: ExciteSettings) -> dict[str, np.ndarray]:
    """Frequencies of each excited axis [Hz]: harmonics of 1 / duration on a logarithmic
    grid from 2 / T to f_max, distinct integers, dealt to the axes in turn. When the band
    holds fewer harmonics than there are components, f_max is raised to (2 + components
    - 1) / T, the lowest that does (a short run has few harmonics)."""
    T = settings.duration_s
    axes = [a for a in AXES if a in settings.axes]
    need = len(axes) * settings.sines_per_axis
    k_max = max(round(design.f_max_hz * T), 1 + need)
    ks = np.unique(np.round(np.geomspace(2, k_max, need)).astype(int))
    while ks.size < need:                      # rounding merged neighbours: fill upwards
        ks = np.unique(np.r_[ks, np.setdiff1d(np.arange(2, k_max + need), ks)[: need - ks.size]])
    return {a: ks[i::len(axes)] / T for i, a in enumerate(axes)}


def reference(design: Design, settings: ExciteSettings, pool: Pool
              ) -> tuple[np.ndarray, np.ndarray]:
    """Switch times (n,) [s] and pose references (n, 4) [m, m, m, deg] of a design,
    rounded as written (:data:`_DECIMALS`)."""
    T, dt = settings.duration_s, settings.reference_dt_s
    t = np.arange(0.0, T - 1e-9, dt)
    fade = np.clip(np.minimum(t, T - t) / settings.fade_s, 0.0, 1.0)
    window = 0.5 - 0.5 * np.cos(np.pi * fade)
    rng = np.random.default_rng(design.phase_seed)
    centre = np.array([0.0, 0.0, 0.5 * (pool.depth_min_m + pool.depth_max_m), 0.0])
    values = np.tile(centre, (t.size, 1))
    fine = np.linspace(0.0, T, 20 * t.size)            # the peak of the periodic signal
    for axis, f in frequencies(design, settings).items():
        i = AXES.index(axis)
        phase = rng.uniform(0.0, 2.0 * np.pi, f.size)
        peak = np.abs(np.sin(2 * np.pi * np.outer(fine, f) + phase).sum(axis=1)).max()
        signal = np.sin(2 * np.pi * np.outer(t, f) + phase).sum(axis=1) / peak
        values[:, i] += design.amplitude[i] * window * signal
    for i, d in enumerate(_DECIMALS):
        values[:, i] = np.round(values[:, i], d)
    return np.round(t, 6), values


def scenario_dict(design: Design, settings: ExciteSettings, pool: Pool) -> dict[str, Any]:
    """The experiment as a scenario mapping (what ``excitation.toml`` holds)."""
    t, values = reference(design, settings, pool)
    half_l, half_w = pool.length_m / 2, pool.width_m / 2
    walls = [{"point": [-half_l, 0.0], "normal": [1.0, 0.0]},
             {"point": [half_l, 0.0], "normal": [-1.0, 0.0]},
             {"point": [0.0, -half_w], "normal": [0.0, 1.0]},
             {"point": [0.0, half_w], "normal": [0.0, -1.0]}]
    return {
        "name": "excitation",
        "description": f"wievle excite: multisine pose excitation of {', '.join(settings.axes)} "
                       f"for {', '.join(settings.fit)}",
        "preset": settings.preset,
        "duration": settings.duration_s,
        "controller": settings.controller,
        "initial": {"pose": [float(v) for v in values[0]]},
        "reference": {"kind": "pose", "value": [float(v) for v in values[0]],
                      "step": [{"at": float(a), "value": [float(v) for v in row]}
                               for a, row in zip(t[1:], values[1:], strict=True)]},
        "constraints": {"depth": [pool.depth_min_m, pool.depth_max_m], "wall": walls},
    }


def scenario_toml(raw: dict[str, Any], header: str) -> str:
    """TOML text of :func:`scenario_dict`'s mapping (the keys it uses)."""
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"{k} = {toml_value(raw[k])}"
              for k in ("name", "description", "preset", "duration", "controller")]
    lines += ["", "[initial]", f"pose = {toml_value(raw['initial']['pose'])}",
              "", "[constraints]", f"depth = {toml_value(raw['constraints']['depth'])}"]
    for wall in raw["constraints"]["wall"]:
        lines += ["[[constraints.wall]]", f"point = {toml_value(wall['point'])}",
                  f"normal = {toml_value(wall['normal'])}"]
    lines += ["", "[reference]", 'kind = "pose"',
              f"value = {toml_value(raw['reference']['value'])}"]
    for step in raw["reference"]["step"]:
        lines += ["[[reference.step]]", f"at = {toml_value(step['at'])}",
                  f"value = {toml_value(step['value'])}"]
    return "\n".join(lines) + "\n"


def decode(vector: np.ndarray, limits: np.ndarray, settings: ExciteSettings) -> Design:
    """A design from the optimiser's vector [amplitude fractions of the excited axes...,
    log10 f_max, phase seed]."""
    active = [i for i, a in enumerate(AXES) if a in settings.axes]
    amp = np.zeros(4)
    amp[active] = np.asarray(vector[:len(active)]) * limits[active]
    return Design(tuple(float(a) for a in amp), float(10.0 ** vector[len(active)]),
                  int(round(float(vector[len(active) + 1]))))


def violations(result: Any, pool: Pool, params: VehicleParams) -> dict[str, float]:
    """How far a simulated run leaves the pool, normalised: depth [m] outside the band,
    hull penetration of a wall [m], thrust beyond ``thrust_fraction`` of the limits (as a
    fraction of the limit). All 0 for a feasible run."""
    z = result.x[:, 2]
    t = params.thrusters
    cmd = result.thrust_cmd
    over = max(float(np.max(cmd)) / (pool.thrust_fraction * t.t_fwd_n) - 1.0,
               float(np.min(cmd)) / (pool.thrust_fraction * t.t_rev_n) - 1.0, 0.0)
    return {"depth_m": max(pool.depth_min_m - float(z.min()), float(z.max())
                           - pool.depth_max_m, 0.0),
            "wall_m": max(-float(np.min(result.wall_clearance_m)), 0.0),
            "thrust": over}


def evaluate(case: tuple[ExciteSettings, Pool, tuple[float, ...]]) -> dict[str, Any]:
    """Simulate one candidate (an executor case): its criterion, violations, information
    [SI] and what the run did (depth range, wall clearance, thrust extremes)."""
    settings, pool, vector = case
    params = load_params(settings.preset)
    fit = parse_fit(params, list(settings.fit))
    design = decode(np.asarray(vector), amplitude_limits(pool, settings, params.hull.radius_m),
                    settings)
    result = simulate(scenario_from_dict(scenario_dict(design, settings, pool),
                                         source="<excitation>"))
    viol = violations(result, pool, params)
    log = table_log("<excitation>", result.columns(), params)
    # a slower log samples the same streams: each sample keeps the noise of the stream
    # it is taken from (the simulation's rate), there are fewer of them
    sigma = np.asarray(MeasurementNoise.from_specs(SensorSpecs.preset(settings.imu),
                                                   sample_rate_hz(log)).sigma)
    if settings.log_rate_hz is not None:
        log = thinned(log, settings.log_rate_hz)
    info = expected_information([log], [sigma], params, fit)
    return {"design": asdict(design), "log_det": log_det_criterion(info, fit),
            "violations": viol, "information": info.tolist(), "sigma": sigma.tolist(),
            "depth_m": [float(result.x[:, 2].min()), float(result.x[:, 2].max())],
            "min_wall_clearance_m": float(np.min(result.wall_clearance_m)),
            "thrust_n": [float(result.thrust_cmd.min()), float(result.thrust_cmd.max())],
            "max_roll_pitch_deg": float(np.degrees(np.abs(result.x[:, 3:5]).max())),
            "max_yaw_rate_deg_s": float(np.degrees(np.abs(result.x[:, 11]).max()))}


def objective(row: dict[str, Any]) -> float:
    """What the optimiser minimises: -log det, or PENALTY + the violations."""
    bad = sum(row["violations"].values())
    return PENALTY * (1.0 + bad) if bad > 0.0 else -row["log_det"]


def optimise(settings: ExciteSettings, pool: Pool, jobs: int | None = None
             ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Differential evolution over the family; the best evaluated candidate and every
    evaluation in order (``generation``, ``objective`` added).

    Raises
    ------
    ExciteError
        No candidate stayed within the pool (the message gives the smallest violation).
    """
    # deferred: the executor pulls in multiprocessing and tqdm (~30 ms), and this module
    # is loaded whenever the CLI builds its parser (`wievle --help`)
    from wievle_ocp.executor import CaseFailure, run_cases

    params = load_params(settings.preset)
    limits = amplitude_limits(pool, settings, params.hull.radius_m)
    n_axes = sum(a in settings.axes for a in AXES)
    lo_f, hi_f = (math.log10(f) for f in settings.f_max_range_hz)
    bounds = [(0.2, 1.0)] * n_axes + [(lo_f, hi_f), (0.0, settings.phase_seeds - 1.0)]
    integrality = [False] * (n_axes + 1) + [True]
    rng = np.random.default_rng(settings.seed)
    lows, highs = np.array(bounds).T
    init = qmc.scale(qmc.LatinHypercube(d=len(bounds), rng=rng).random(settings.population),
                     lows, highs)
    init[0] = 0.5 * (lows + highs)
    init[:, -1] = np.round(init[:, -1])
    history: list[dict[str, Any]] = []

    def batch(x: np.ndarray) -> np.ndarray:
        vectors = [tuple(float(v) for v in col) for col in np.atleast_2d(x.T)]
        rows = run_cases(evaluate, [(settings, pool, v) for v in vectors], jobs=jobs,
                         label="excitation candidates",
                         describe=lambda case: str(decode(np.asarray(case[2]), limits,
                                                          settings)))
        generation = len(history) // settings.population
        out = []
        for v, row in zip(vectors, rows, strict=True):
            if isinstance(row, CaseFailure):
                row = {"design": asdict(decode(np.asarray(v), limits, settings)),
                       "log_det": None, "violations": {"failed": 1.0},
                       "error": row.error}
            row.update(generation=generation, objective=objective(row), vector=list(v))
            history.append(row)
            out.append(row["objective"])
        return np.array(out)

    differential_evolution(batch, bounds, maxiter=settings.generations,
                           init=init, integrality=integrality, rng=rng, polish=False,
                           vectorized=True, updating="deferred", tol=0.0)
    best = min(history, key=lambda r: r["objective"])
    if best["objective"] >= PENALTY:
        closest = min(history, key=lambda r: sum(r["violations"].values()))
        raise ExciteError(f"--pool/--depth/--thrust-fraction: no candidate of {len(history)} "
                          f"stayed within the pool (smallest violation "
                          f"{closest['violations']}); "
                          "widen the box or the depth band, or excite fewer axes")
    return best, history


def expected_ci(best: dict[str, Any], settings: ExciteSettings) -> dict[str, Any]:
    """The expected estimates' intervals and identifiability at the preset's values."""
    params = load_params(settings.preset)
    fit = parse_fit(params, list(settings.fit))
    cov, unident, directions = covariance(np.asarray(best["information"]), fit,
                                          IdentifySettings())
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    return {
        "estimates": {p.name: {"value": p.initial, "sigma": float(s),
                               "ci95_low": p.initial - Z95 * float(s),
                               "ci95_high": p.initial + Z95 * float(s),
                               "ci95_relative": Z95 * float(s) / p.scale}
                      for p, s in zip(fit, sigma, strict=True)},
        "unidentifiable": list(unident),
        "directions": list(directions),
    }


def run(args: argparse.Namespace) -> int:
    """The ``wievle excite`` command."""
    names = tuple(n for item in args.fit for n in item.split(",") if n.strip())
    params = load_params(args.preset)
    parse_fit(params, list(names))               # bad names fail before any simulation
    preset = str(Path(args.preset).resolve()) if Path(args.preset).suffix == ".toml" \
        else args.preset
    axes = tuple(a for item in args.axes for a in item.split(",") if a)
    for a in axes:
        if a not in AXES:
            raise ExciteError(f"--axes: {a!r}: not one of {', '.join(AXES)}")
    if args.duration <= 4 * ExciteSettings.fade_s:
        raise ExciteError(f"--duration: {args.duration} s is too short (> "
                          f"{4 * ExciteSettings.fade_s:g} s: the fades take "
                          f"{2 * ExciteSettings.fade_s:g} s)")
    if args.population < 5 or args.generations < 0:
        raise ExciteError(f"--population/--generations: need >= 5 candidates (differential "
                          f"evolution) and >= 0 generations, got {args.population}, "
                          f"{args.generations}")
    if not 0.0 < args.thrust_fraction <= 1.0:
        raise ExciteError(f"--thrust-fraction: must be within (0, 1], got {args.thrust_fraction}")
    if args.margin < 0.0:
        raise ExciteError(f"--margin: must be >= 0 m, got {args.margin}")
    if args.depth[0] < 0.0 or args.depth[0] >= args.depth[1]:
        raise ExciteError(f"--depth: need 0 <= min < max, got {args.depth}")
    if args.log_rate is not None and not 0.0 < args.log_rate <= 100.0:
        raise ExciteError(f"--log-rate: must be within (0, 100] Hz (the simulation logs at "
                          f"100 Hz), got {args.log_rate}")
    settings = ExciteSettings(preset=preset, fit=names, duration_s=args.duration, axes=axes,
                              controller=args.controller, population=args.population,
                              generations=args.generations, seed=args.seed, imu=args.imu,
                              log_rate_hz=args.log_rate)
    pool = Pool(length_m=args.pool[0], width_m=args.pool[1], depth_min_m=args.depth[0],
                depth_max_m=args.depth[1], margin_m=args.margin,
                thrust_fraction=args.thrust_fraction)
    amplitude_limits(pool, settings, params.hull.radius_m)
    best, history = optimise(settings, pool, args.jobs)
    design = Design(tuple(best["design"]["amplitude"]), best["design"]["f_max_hz"],
                    best["design"]["phase_seed"])
    ci = expected_ci(best, settings)
    baseline = history[0]
    report = {
        **ci,
        "design": {"amplitude": dict(zip([f"{a}_{u}" for a, u in zip(AXES, AXIS_UNITS,
                                                                      strict=True)],
                                         design.amplitude, strict=True)),
                   "f_max_hz": design.f_max_hz, "phase_seed": design.phase_seed,
                   "frequencies_hz": {a: f.tolist() for a, f in
                                      frequencies(design, settings).items()}},
        "criterion": {"log_det": best["log_det"], "first_candidate_log_det":
                      baseline["log_det"], "evaluations": len(history),
                      "feasible": sum(r["objective"] < PENALTY for r in history)},
        "simulated": {k: best[k] for k in ("depth_m", "min_wall_clearance_m", "thrust_n",
                                           "max_roll_pitch_deg", "max_yaw_rate_deg_s")},
        "noise_sigma": dict(zip(CHANNELS, best["sigma"], strict=True)),
        "pool": asdict(pool),
        "settings": {**asdict(settings), "fit": list(names)},
        "history": [{"generation": r["generation"], "objective": r["objective"],
                     "log_det": r["log_det"], "violations": r["violations"],
                     "design": r["design"]} for r in history],
    }
    raw = scenario_dict(design, settings, pool)
    rate = "" if args.log_rate is None else f" --log-rate {args.log_rate:g}"
    header = (f"wievle excite --preset {args.preset} --fit {' '.join(names)} --duration "
              f"{args.duration} --axes {' '.join(axes)} --seed {args.seed}{rate}\n"
              "Closed-loop multisine pose excitation (identification/excite.py). Fly it with\n"
              "`wievle sim excitation.toml`; on the vehicle replay excitation.csv as pose\n"
              "setpoints (t_s from the start) under the same controller.")
    t, values = reference(design, settings, pool)
    csv = "t_s,x_m,y_m,z_m,yaw_deg\n" + "".join(
        f"{a:.6g},{r[0]:.3f},{r[1]:.3f},{r[2]:.3f},{r[3]:.1f}\n"
        for a, r in zip(t, values, strict=True))
    out = Path(args.out)
    with atomic_directory(out) as stage:
        atomic_write_text(stage / "excitation.toml", scenario_toml(raw, header))
        load_scenario(stage / "excitation.toml")   # what wievle sim will read
        atomic_write_text(stage / "excitation.csv", csv)
        atomic_write_text(stage / "expected_ci.json",
                          json.dumps(with_version(report), indent=2) + "\n")
    first = math.nan if baseline["log_det"] is None else baseline["log_det"]
    amps = ", ".join(f"{a} {v:.3g} {u}" for a, v, u in zip(AXES, design.amplitude, AXIS_UNITS,
                                                           strict=True))
    print(f"design: amplitudes {amps}; "
          f"f_max {design.f_max_hz:.3g} Hz; phase seed {design.phase_seed}; log det "
          f"{best['log_det']:.2f} (first candidate {first:.2f}); "
          f"{report['criterion']['feasible']}/{len(history)} candidates feasible")
    print(f"simulated on {args.preset}: depth {best['depth_m'][0]:.2f}-{best['depth_m'][1]:.2f} m, "
          f"wall clearance >= {best['min_wall_clearance_m']:.2f} m, thrust "
          f"{best['thrust_n'][0]:.1f}..{best['thrust_n'][1]:.1f} N")
    at = "" if args.log_rate is None else f", logged at {args.log_rate:g} Hz"
    print(f"expected 95 % intervals (at the preset's values{at}):")
    for name, e in ci["estimates"].items():
        print(f"  {name:40s} {e['value']:.6g} +- {e['ci95_high'] - e['value']:.3g} "
              f"({100 * e['ci95_relative']:.3g} %)")
    print(f"expected unidentifiable: {', '.join(ci['unidentifiable']) or 'none'}")
    print(f"wrote {out}/ (excitation.toml, excitation.csv, expected_ci.json)")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle excite`` on the CLI's subparsers."""
    p = sub.add_parser("excite", help="design an identification experiment (D-optimal "
                       "closed-loop multisine)")
    p.add_argument("--preset", required=True, help="preset name or parameter TOML")
    p.add_argument("--fit", nargs="+", required=True, metavar="NAME",
                   help="parameters to identify, as for wievle identify")
    p.add_argument("--duration", type=float, required=True, help="experiment length [s]")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--axes", nargs="+", default=list(AXES), metavar="AXIS",
                   help="excited axes from x y z yaw (default all)")
    p.add_argument("--controller", default="pid",
                   choices=[c for c in controller_names() if c not in ("open-loop",)],
                   help="stabilising controller flying the excitation (default pid)")
    p.add_argument("--pool", nargs=2, type=float, default=[Pool.length_m, Pool.width_m],
                   metavar=("LENGTH", "WIDTH"), help="box centred on the start [m] "
                   "(default %(default)s)")
    p.add_argument("--depth", nargs=2, type=float, default=[Pool.depth_min_m,
                                                             Pool.depth_max_m],
                   metavar=("MIN", "MAX"), help="depth band [m] (default %(default)s)")
    p.add_argument("--margin", type=float, default=Pool.margin_m,
                   help="room the reference leaves to walls and depth limits [m] "
                   "(default %(default)s)")
    p.add_argument("--thrust-fraction", type=float, default=Pool.thrust_fraction,
                   help="commands within this fraction of the thrust limits "
                   "(default %(default)s)")
    p.add_argument("--population", type=int, default=ExciteSettings.population,
                   help="candidates per generation (default %(default)s)")
    p.add_argument("--generations", type=int, default=ExciteSettings.generations,
                   help="generations after the first (default %(default)s)")
    p.add_argument("--seed", type=int, default=0, help="optimiser seed (default 0)")
    p.add_argument("--jobs", type=int, help="parallel simulations (default all cores)")
    p.add_argument("--imu", choices=sorted(IMU_PRESETS), default="mems",
                   help="IMU whose gyro noise weighs the rates (default mems)")
    p.add_argument("--log-rate", type=float, metavar="HZ",
                   help="rate the vehicle logs at: the expected intervals are those of the "
                   "runs thinned to it (default: the simulation's 100 Hz)")
    p.set_defaults(func=run)
