"""``wievle bench reliability``: the reliability campaigns at scale, with their figures.

Five campaigns, each a list of independent cases run through
:func:`wievle_ocp.executor.run_cases` (local processes or a Dask cluster):

- ``scenarios``: random valid scenarios (:func:`random_scenario`: preset, controller and its
  reference kind and values, current, thruster faults, a seabed, the EKF with sensor faults
  and a failsafe behaviour), every controller in turn; counted: runs, exceptions, and the
  controller steps checked for thrust bounds (the command inside [T_REV, T_FWD] x the
  health the controller was told, the thrust inside [T_REV, T_FWD]) and the violations;
- ``malformed``: the shipped TOML files (scenarios, presets, MPC settings, gains) mutated one
  field at a time (:func:`mutations`: a typo in a key, a string for a number, NaN, inf, a
  vector one element short); counted: files tried, rejected with an ``InputError`` of one
  line naming the file and the field, and the others (with their message);
- ``solver``: MPC runs with solver failures injected at random calls
  (``HorizonController.inject_failures``); counted: failures injected and those the
  fallback caught (the command finite, inside the bounds, the status a fallback);
- ``nees``: DVL-aided station keeping with 10 % outliers on every aiding sensor
  (:func:`nees_case`); the fraction of time the NEES is inside its 99 % band;
- ``surface``: the thrust rate of each controller holding a target at the surface
  (:func:`surface_case`).

Every count comes from the run; nothing is assumed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import tempfile
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import chi2

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.controllers import HealthAware, TuningFiles, controller_names, make_controller
from wievle_ocp.controllers.cascade import GAINS_DIR, check_gains_file
from wievle_ocp.controllers.mpc_config import MPC_DIR, load_mpc_config
from wievle_ocp.estimation.ekf import N_ERROR
from wievle_ocp.estimation.navigation import run_navigation
from wievle_ocp.estimation.sensor_faults import SensorFault
from wievle_ocp.estimation.sensors import SUITES, SensorSpecs
from wievle_ocp.estimator import thrust_rate
from wievle_ocp.executor import CaseFailure, run_cases
from wievle_ocp.models.params import PRESET_DIR, load_params
from wievle_ocp.models.validation import InputError
from wievle_ocp.provenance import with_version
from wievle_ocp.scenario import SCENARIO_DIR, load_scenario, scenario_from_dict
from wievle_ocp.simulate import simulate

POSE_ONLY = ("nmpc", "nmpc-rt", "nmpc-6dof", "nmpc-6dof-rt", "mpc-linear", "lqr")
OUTLIER_RATE = 0.1
NEES_BAND = 0.99
SOLVER_CONTROLLERS = ("nmpc-rt", "mpc-linear")
# soak runs: long random scenarios of the controllers that run at 100 Hz, for the step count
SOAK_CONTROLLERS = ("pid", "pid-thesis", "lqr", "open-loop")
SOAK_DURATION_S = 100.0
BOX_TOL_N = 1e-9


# --------------------------------------------------------------------------- scenarios

def random_scenario(rng: np.random.Generator, controller: str,
                    duration_s: float | None = None) -> dict[str, Any]:
    """A valid random scenario (a parsed-TOML dict) for ``controller``.

    Short (1-4 s, unless ``duration_s``) so that a thousand runs are cheap; integer yaw
    angles in degrees (a fractional one may look like radians and is rejected, rightly).
    """
    preset = str(rng.choice(["thesis", "physical"]))
    duration = (float(np.round(rng.uniform(1.0, 4.0), 1)) if duration_s is None
                else float(duration_s))
    z0 = float(np.round(rng.uniform(0.5, 8.0), 2))
    raw: dict[str, Any] = {
        "name": "random", "preset": preset, "duration": duration, "controller": controller,
        "initial": {"pose": [float(np.round(rng.uniform(-2, 2), 2)),
                             float(np.round(rng.uniform(-2, 2), 2)), z0,
                             int(rng.integers(-180, 181))]},
    }
    if controller == "open-loop":
        t = load_params(preset).thrusters
        value = [float(np.round(rng.uniform(t.t_rev_n, t.t_fwd_n), 2)) for _ in range(4)]
        raw["reference"] = {"kind": "thrust", "value": value}
    elif controller in POSE_ONLY or rng.random() < 0.7:
        raw["reference"] = {"kind": "pose", "value": [
            float(np.round(rng.uniform(-3, 3), 2)), float(np.round(rng.uniform(-3, 3), 2)),
            float(np.round(rng.uniform(0.0, 8.0), 2)), int(rng.integers(-180, 181))]}
    else:
        raw["reference"] = {"kind": "velocity", "value": [   # m/s, and the yaw rate deg/s
            *(float(np.round(v, 3)) for v in rng.uniform(-0.3, 0.3, 3)),
            float(np.round(np.degrees(rng.uniform(-0.3, 0.3)), 2))]}
    if rng.random() < 0.5:
        raw["disturbance"] = {"current": [float(np.round(rng.uniform(-0.2, 0.2), 3)),
                                          float(np.round(rng.uniform(-0.2, 0.2), 3)), 0.0]}
    if rng.random() < 0.3:
        raw["fault"] = [{"thruster": int(rng.integers(1, 5)),
                         "at": float(np.round(rng.uniform(0, duration), 2)),
                         "health": float(rng.choice([0.0, 0.5])),
                         "known": bool(rng.random() < 0.5)}]
    if rng.random() < 0.3:
        deepest = max(z0, raw["reference"]["value"][2] if raw["reference"]["kind"] == "pose"
                      else z0)
        raw["constraints"] = {"depth": [0.0, float(np.round(deepest + rng.uniform(0.2, 3), 2))]}
    if rng.random() < 0.3:
        raw["estimator"] = {"kind": "ekf", "suite": str(rng.choice(list(SUITES))),
                            "imu": str(rng.choice(["mems", "tactical"])),
                            "seed": int(rng.integers(1000))}
        raw["failsafe"] = {"behaviour": str(rng.choice(["hold", "surface", "off"]))}
        if rng.random() < 0.5:
            kind = str(rng.choice(["dropout", "frozen", "nan", "step"]))
            fault = {"sensor": str(rng.choice(["depth", "compass", "dvl"])), "kind": kind,
                     "at": float(np.round(rng.uniform(0, duration), 2))}
            if kind == "step":
                fault["value"] = float(np.round(rng.uniform(-30, 30), 1))
            raw["sensor_fault"] = [fault]
    return raw


def thrust_violations(result: Any, raw: dict[str, Any], told_faults: bool) -> tuple[int, int]:
    """Controller steps of a run and those that broke a thrust bound.

    A step breaks a bound when its command leaves [T_REV, T_FWD] x the health the
    controller was told (known faults from their time on, when ``told_faults``: the
    controller is ``HealthAware``), or the thrust the thrusters gave leaves [T_REV, T_FWD]
    (to 1e-9 N).
    """
    t = load_params(raw["preset"]).thrusters
    steps = len(result.t) - 1
    told = np.ones((steps, 4))
    for fault in raw.get("fault", []) if told_faults else []:
        if fault.get("known", True):
            told[result.t[:-1] >= fault["at"] - 1e-9, fault["thruster"] - 1] = fault["health"]
    cmd = result.thrust_cmd[:-1]
    bad = ((cmd < t.t_rev_n * told - BOX_TOL_N) | (cmd > t.t_fwd_n * told + BOX_TOL_N)
           | ~np.isfinite(cmd)).any(axis=1)
    act = result.thrust_act[:-1]
    bad |= ((act < t.t_rev_n - BOX_TOL_N) | (act > t.t_fwd_n + BOX_TOL_N)).any(axis=1)
    return steps, int(bad.sum())


def run_random(raw: dict[str, Any], source: str) -> tuple[Any, bool]:
    """Simulate a random scenario; the result and whether its controller is told of
    known faults (``HealthAware``)."""
    sc = scenario_from_dict(raw, source=source)
    ctrl = make_controller(sc.controller, sc.vehicle_params(), sc.reference_kind,
                           1.0 / sc.controller_hz, sc.environment,
                           TuningFiles(sc.controller_mpc, sc.controller_gains))
    return simulate(sc, ctrl), isinstance(ctrl, HealthAware)


def scenario_case(case: tuple[Any, ...]) -> dict[str, Any]:
    """Run one random scenario (seed, controller[, duration]): steps, violations, or the
    exception."""
    seed, controller = case[:2]
    raw = random_scenario(np.random.default_rng(seed), controller, *case[2:])
    try:
        result, told = run_random(raw, f"random-{seed}")
    except Exception as exc:  # the figure counts exceptions: any is a finding
        return {"seed": seed, "controller": controller, "exception":
                f"{type(exc).__name__}: {exc}"[:300], "steps": 0, "violations": 0}
    steps, violations = thrust_violations(result, raw, told)
    return {"seed": seed, "controller": controller, "exception": None, "steps": steps,
            "violations": violations, "invalid_commands": result.invalid_commands,
            "failsafe_events": len(getattr(result, "failsafe_events", ()))}


# --------------------------------------------------------------------------- malformed files

# fields where inf is a documented value (no threshold, to the end of the run, no margin):
# the inf mutation is not tried on them
INF_ALLOWED = ("sensor_fault.duration", "failsafe.sigma_xy_m", "failsafe.sigma_z_m",
               "wall_margin_m")
_LINE = re.compile(r"^(?P<key>[A-Za-z_][A-Za-z0-9_]*)\s*=\s*(?P<value>.+?)\s*(#.*)?$")
_SECTION = re.compile(r"^\s*(\[\[?)\s*([A-Za-z0-9_.]+)\s*\]\]?")


def shipped_files() -> list[tuple[str, Path]]:
    """(loader, path) of every shipped user-facing TOML."""
    out = [("scenario", p) for p in sorted(SCENARIO_DIR.glob("*.toml"))]
    out += [("params", p) for p in sorted(PRESET_DIR.glob("*.toml"))]
    out += [("mpc", p) for p in sorted(MPC_DIR.glob("*.toml"))]
    out += [("gains", p) for p in sorted(GAINS_DIR.glob("*.toml"))]
    return out


def mutations(text: str) -> list[tuple[str, str, str]]:
    """(mutated text, field, what) of one-field mutations of a TOML text.

    ``field`` is the dotted name a correct message names: ``section.key`` (``key`` at the
    top level; for an inline table ``key = { a = 1 }`` and arrays of tables only the key).
    Mutations: a typo in the key (``key`` + ``x``), a string for a number, NaN and inf for a
    number with a decimal point (not inf where it is a documented value, ``INF_ALLOWED``),
    and a numeric vector one element short.
    """
    out = []
    lines = text.splitlines()
    section, array = "", False
    for i, line in enumerate(lines):
        head = _SECTION.match(line)
        if head:
            section, array = head.group(2), head.group(1) == "[["
            continue
        m = _LINE.match(line.strip())
        if not m or line.startswith(" "):
            continue
        key, value = m.group("key"), m.group("value")
        field = key if not section or array else f"{section}.{key}"

        def replaced(new_line: str, i: int = i) -> str:
            return "\n".join(lines[:i] + [new_line] + lines[i + 1:]) + "\n"

        out.append((replaced(f"{key}x = {value}"), f"{field}x", "typo"))
        if re.fullmatch(r"-?\d+(\.\d+)?([eE]-?\d+)?", value):
            out.append((replaced(f'{key} = "{value}"'), field, "string"))
            if "." in value or "e" in value.lower():
                out.append((replaced(f"{key} = nan"), field, "nan"))
                if f"{section}.{key}".lstrip(".") not in INF_ALLOWED:
                    out.append((replaced(f"{key} = inf"), field, "inf"))
        vec = re.fullmatch(r"\[([-\d.eE, ]+)\]", value)
        if vec and vec.group(1).count(",") >= 1:
            short = ", ".join(v.strip() for v in vec.group(1).split(",")[:-1])
            out.append((replaced(f"{key} = [{short}]"), field, "short vector"))
    return out


def names_field(message: str, field: str) -> bool:
    """Whether an error message names ``field``: the dotted name as one token, or (a key
    of an inline table of overrides, e.g. ``[params] hydrostatics = {...}``) its table
    followed later by the key as one token."""
    def token(name: str) -> str:
        return rf"(^|[ .:/]){re.escape(name)}(\[|:|\.| |$)"

    if re.search(token(field), message):
        return True
    table, _, key = field.rpartition(".")
    found = re.search(token(table), message) if table else None
    return found is not None and re.search(token(key), message[found.end():]) is not None


def _load(loader: str, path: Path) -> None:
    {"scenario": load_scenario, "params": load_params, "mpc": load_mpc_config,
     "gains": check_gains_file}[loader](path)


def malformed_case(case: tuple[str, str, str, str, str]) -> dict[str, Any]:
    """Load one mutated file: rejected with one line naming the file and the field?"""
    loader, name, text, field, what = case
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / name
        path.write_text(text)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                _load(loader, path)
        except InputError as exc:
            message = str(exc)
            names = (str(path) in message and len(message.splitlines()) == 1
                     and names_field(message, field))
            return {"file": name, "field": field, "what": what, "rejected": True,
                    "names_field": bool(names), "message": message.replace(tmp, "")}
        except Exception as exc:  # not an InputError: a traceback for the user
            return {"file": name, "field": field, "what": what, "rejected": False,
                    "names_field": False, "message": f"{type(exc).__name__}: {exc}"[:300]}
    return {"file": name, "field": field, "what": what, "rejected": False,
            "names_field": False, "message": "accepted"}


def malformed_cases(limit: int | None = None) -> list[tuple[str, str, str, str, str]]:
    """Every mutation of every shipped file (the first ``limit`` of them, spread evenly)."""
    cases = [(loader, path.name, text, field, what)
             for loader, path in shipped_files()
             for text, field, what in mutations(path.read_text())]
    if limit is not None and limit < len(cases):
        cases = [cases[i] for i in np.linspace(0, len(cases) - 1, limit).astype(int)]
    return cases


# --------------------------------------------------------------------------- solver failures

def solver_case(case: tuple[int, str]) -> dict[str, Any]:
    """An MPC run with failures injected at its second call and 10 % of the others
    (seeded): injected, caught.

    Caught: the command of that call is finite, inside [T_REV, T_FWD] and the controller
    reports a fallback status.
    """
    seed, name = case
    rng = np.random.default_rng(seed)
    raw = random_scenario(rng, name)
    raw.pop("estimator", None), raw.pop("failsafe", None), raw.pop("sensor_fault", None)
    sc = scenario_from_dict(raw, source=f"solver-{seed}")
    params = sc.vehicle_params()
    ctrl = make_controller(name, params, "pose", 1.0 / sc.controller_hz, sc.environment)
    n = int(round(sc.duration / ctrl.dt))
    calls = {1} | {int(k) for k in np.nonzero(rng.random(n) < 0.1)[0]}
    ctrl.inject_failures(calls)
    res = simulate(sc, ctrl)
    t = params.thrusters
    caught = 0
    for k in sorted(calls):
        cmd = res.thrust_cmd[k]
        ok = (np.isfinite(cmd).all() and (cmd >= t.t_rev_n - BOX_TOL_N).all()
              and (cmd <= t.t_fwd_n + BOX_TOL_N).all())
        caught += bool(ok and str(res.controller_status[k]).startswith("fallback"))
    return {"seed": seed, "controller": name, "injected": len(calls), "caught": caught}


# --------------------------------------------------------------------------- NEES

def outlier_faults(duration_s: float, size: dict[str, float]) -> tuple[SensorFault, ...]:
    """A 10 % outlier fault on each aiding sensor, of the given sizes (SI)."""
    return tuple(SensorFault(name, "outliers", 0.0, duration_s, value, OUTLIER_RATE)
                 for name, value in size.items())


OUTLIER_SIZE = {"depth": 1.0, "compass": math.radians(30.0), "dvl": 0.5}


def nees_band(dof: int = N_ERROR, probability: float = NEES_BAND) -> tuple[float, float]:
    """Two-sided chi-square band of a single run's NEES (scipy.stats.chi2)."""
    lo, hi = chi2.ppf([(1 - probability) / 2, (1 + probability) / 2], dof)
    return float(lo), float(hi)


def nees_case(seed: int, duration_s: float = 120.0) -> dict[str, Any]:
    """DVL-aided `mems` station keeping at 5 m with 10 % outliers on depth, compass and DVL
    (1 m, 30 deg, 0.5 m/s): NEES at 1 Hz, fraction inside its 99 % band; and the same
    fraction for the same seed without the outliers (``in_band_without_outliers``: the
    filter's own consistency on that draw of initial and sensor errors, which the outliers
    should not change)."""
    dt = 0.01
    n = int(round(duration_s / dt))
    states = np.zeros((n + 1, 12))
    states[:, 2] = 5.0
    specs = SensorSpecs.preset("mems", "imu+depth+compass+dvl", "nominal")
    lo, hi = nees_band()
    out: dict[str, Any] = {"seed": seed}
    for key, faults in (("in_band", outlier_faults(duration_s, OUTLIER_SIZE)),
                        ("in_band_without_outliers", ())):
        run = run_navigation(states, dt, specs, seed, 9.81, faults=faults)
        nees = run.nees[1:]
        out[key] = float(np.mean((nees >= lo) & (nees <= hi)))
        if faults:
            out["rejected"] = {k: v["rejected"] for k, v in run.sensors.items()}
            out["divergence"] = len(run.divergence)
    return out


# --------------------------------------------------------------------------- surface

SURFACE_CONTROLLERS = ("pid", "pid-thesis", "lqr", "mpc-linear", "nmpc-rt")
SURFACE_SETTLE_S = 10.0


def surface_case(controller: str) -> dict[str, Any]:
    """Thrust rate at the surface: the `physical` vehicle from 1 m to a pose target at
    z = 0 for 20 s; RMS of |dT_cmd/dt| over the thrusters once settled (t >= 10 s), and the
    depth band it settled in. Holding 5 m in still water gives < 0.01 N/s with every
    controller (tests/test_failsafe.py)."""
    raw = {"name": "surface", "preset": "physical", "duration": 20.0,
           "initial": {"pose": [0.0, 0.0, 1.0, 0.0]},
           "reference": {"kind": "pose", "value": [0.0, 0.0, 0.0, 0.0]}}
    res = simulate(scenario_from_dict(raw), controller)
    settled = res.t >= SURFACE_SETTLE_S
    rate = thrust_rate(res)[:-1][settled[1:-1]]
    return {"controller": controller, "thrust_rate_rms_n_s": float(np.sqrt(np.mean(rate**2))),
            "depth_m": [float(res.x[settled, 2].min()), float(res.x[settled, 2].max())]}


# --------------------------------------------------------------------------- campaign

def _describe(case: tuple[Any, ...]) -> str:
    return " ".join(str(c) for c in case[:2]) if isinstance(case, tuple) else str(case)


def campaign(runs: int, jobs: int | None = None, scheduler: str | None = None,
             malformed: int | None = None, nees_runs: int = 100, solver_runs: int = 20,
             soak_runs: int = 0, controllers: Sequence[str] | None = None,
             surface: Sequence[str] = SURFACE_CONTROLLERS) -> dict[str, Any]:
    """Run the campaigns: ``runs`` short random scenarios (spread over every controller)
    and ``soak_runs`` of ``SOAK_DURATION_S`` with the 100 Hz controllers; ``malformed``
    mutated files (None: all), ``nees_runs`` and ``solver_runs`` runs; ``controllers``:
    those of the short runs (default every registered one); ``surface``: the controllers
    of the surface campaign."""
    names = list(controllers or controller_names())
    report: dict[str, Any] = {}
    tic = time.perf_counter()

    def go(fn: Any, cases: list[Any], label: str) -> list[Any]:
        results = run_cases(fn, cases, jobs=jobs, scheduler=scheduler, label=label,
                            describe=_describe)
        return [{"exception": r.error} if isinstance(r, CaseFailure) else r for r in results]

    cases = [(seed, names[seed % len(names)]) for seed in range(runs)]
    cases += [(runs + i, SOAK_CONTROLLERS[i % len(SOAK_CONTROLLERS)], SOAK_DURATION_S)
              for i in range(soak_runs)]
    results = go(scenario_case, cases, "random scenarios")
    failed = [r for r in results if r.get("exception")]
    report["scenarios"] = {
        "runs": len(results), "short_runs": runs, "soak_runs": soak_runs,
        "soak_duration_s": SOAK_DURATION_S, "exceptions": len(failed),
        "exception_examples": [f"{r.get('controller')} seed {r.get('seed')}: "
                               f"{r['exception']}" for r in failed[:5]],
        "steps": int(sum(r.get("steps", 0) for r in results)),
        "violations": int(sum(r.get("violations", 0) for r in results)),
        "invalid_commands": int(sum(r.get("invalid_commands", 0) for r in results)),
        "runs_with_failsafe_events": sum(bool(r.get("failsafe_events")) for r in results),
    }
    cases = malformed_cases(malformed)
    results = go(malformed_case, cases, "malformed files")
    missed = [r for r in results if not r.get("names_field")]
    report["malformed"] = {
        "tried": len(results), "rejected": sum(bool(r.get("rejected")) for r in results),
        "rejected_naming_field": len(results) - len(missed),
        "misses": [f"{r.get('file')} {r.get('field')} ({r.get('what')}): {r.get('message')}"
                   for r in missed[:20]],
    }
    results = go(solver_case, [(seed, SOLVER_CONTROLLERS[seed % len(SOLVER_CONTROLLERS)])
                               for seed in range(solver_runs)], "solver failures")
    report["solver"] = {"runs": len(results),
                        "injected": sum(r.get("injected", 0) for r in results),
                        "caught": sum(r.get("caught", 0) for r in results),
                        "exceptions": sum(bool(r.get("exception")) for r in results)}
    results = go(nees_case, list(range(nees_runs)), "EKF NEES")
    done = [r for r in results if "in_band" in r]
    fractions = [r["in_band"] for r in done]
    report["nees"] = {"runs": len(results), "outlier_rate": OUTLIER_RATE,
                      "band": list(nees_band()),
                      "in_band_median": float(np.median(fractions)) if fractions else None,
                      "in_band_min": float(np.min(fractions)) if fractions else None,
                      "runs_below_90pct": sum(f < 0.9 for f in fractions),
                      "runs_below_90pct_without_outliers": sum(
                          r["in_band_without_outliers"] < 0.9 for r in done),
                      "runs_with_divergence": sum(r["divergence"] > 0 for r in done),
                      "exceptions": len(results) - len(fractions)}
    results = go(surface_case, list(surface), "surface")
    report["surface"] = {r["controller"]: {k: r[k] for k in ("thrust_rate_rms_n_s", "depth_m")}
                         for r in results if "controller" in r}
    report["wall_time_s"] = time.perf_counter() - tic
    return report


def summary(report: dict[str, Any]) -> str:
    """The figures as text, from the report's numbers."""
    s, m, v, e = (report[k] for k in ("scenarios", "malformed", "solver", "nees"))
    lines = [
        f"random valid scenarios: {s['runs']} runs ({s['short_runs']} of 1-4 s over every "
        f"controller, {s['soak_runs']} of {s['soak_duration_s']:g} s with "
        f"{', '.join(SOAK_CONTROLLERS)}), {s['exceptions']} exceptions",
        f"controller steps checked for thrust bounds: {s['steps']}, violations "
        f"{s['violations']} (invalid commands replaced by the safe command: "
        f"{s['invalid_commands']}; runs with failsafe events: "
        f"{s['runs_with_failsafe_events']})",
        f"malformed files: {m['tried']} tried, {m['rejected']} rejected, "
        f"{m['rejected_naming_field']} with one line naming the file and the field",
        f"injected solver failures: {v['injected']} in {v['runs']} runs, "
        f"{v['caught']} caught by the fallback",
        f"EKF NEES with {e['outlier_rate']:.0%} outliers: inside the 99 % band "
        f"[{e['band'][0]:.2f}, {e['band'][1]:.2f}] {e['in_band_median']:.1%} of the time "
        f"(median of {e['runs']} runs; worst {e['in_band_min']:.1%}; below 90 % in "
        f"{e['runs_below_90pct']} runs, {e['runs_below_90pct_without_outliers']} without "
        f"the outliers; {e['runs_with_divergence']} runs with a divergence recovery)",
        "thrust rate at a surface target (RMS once settled): " + ", ".join(
            f"{name} {v['thrust_rate_rms_n_s']:.3g} N/s (z {v['depth_m'][0]:.2f}-"
            f"{v['depth_m'][1]:.2f} m)" for name, v in report.get("surface", {}).items()),
        f"wall time {report['wall_time_s']:.0f} s",
    ]
    lines += [f"  exception: {x}" for x in s["exception_examples"]]
    lines += [f"  not named: {x}" for x in m["misses"]]
    return "\n".join(lines)


def command(args: argparse.Namespace) -> int:
    """``wievle bench reliability [--runs N] [--jobs N] [--json FILE]``: N short random
    scenarios, N / 10 soak runs, every mutation of the shipped files, 20 solver-failure
    runs, 100 NEES runs (each also without its outliers)."""
    report = campaign(args.runs, jobs=args.jobs, soak_runs=max(1, args.runs // 10))
    print(f"bench reliability ({args.runs} short random scenarios):")
    print(summary(report))
    if args.json:
        atomic_write_text(Path(args.json), json.dumps(with_version(report), indent=2) + "\n")
    return 0
