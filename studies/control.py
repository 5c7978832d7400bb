"""PID-vs-MPC study: ``wievle study control``.

Two parts, every case through the same harness, output layer and metrics:

- the nominal cases: every controller on the thesis pose targets (Figs. 34-36), the 30 m
  saturating move, the confined-space corridor, a 0.2 m/s current and a start inside a
  wall, the metrics of :mod:`wievle_ocp.metrics` side by side;
- where each controller breaks: the seeded off-nominal Monte Carlo of
  :mod:`wievle_ocp.studies.offnominal` (model mismatch, the EKF in the loop, thruster failure, a
  slow computer, currents), with a verdict per family written from the numbers of the run.

Every case runs through :func:`wievle_ocp.executor.run_cases` (local processes, or a Dask
cluster with ``scheduler``). The compute family needs each controller's solve-time profile
on this machine: measured first (``compute_profile.json``), or read from a file written by
an earlier run so that a rerun gives the same numbers. ``report.json`` holds only numbers
that the seed and the profile determine (same seed, same profile: the same file, whichever
executor ran it); wall times go to ``timing.json``. The files are written into a staging
folder that replaces ``out_dir`` at the end, so an interrupted study leaves the previous
results as they were and no half-written ones.
"""

from __future__ import annotations

import json
import math
import statistics
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wievle_ocp import scenario_draws  # noqa: E402
from wievle_ocp.atomic import atomic_directory, atomic_write_text  # noqa: E402
from wievle_ocp.controllers import controller_names  # noqa: E402
from wievle_ocp.executor import CaseFailure, run_cases  # noqa: E402
from wievle_ocp.index import ReportSummary, load_json, percent, prose_number  # noqa: E402
from wievle_ocp.metrics import compute_metrics  # noqa: E402
from wievle_ocp.models.params import load_params  # noqa: E402
from wievle_ocp.models.validation import InputError  # noqa: E402
from wievle_ocp.plots import save_figure  # noqa: E402
from wievle_ocp.provenance import with_version  # noqa: E402
from wievle_ocp.scenario import load_scenario  # noqa: E402
from wievle_ocp.simulate import simulate  # noqa: E402
from wievle_ocp.studies import offnominal, verdicts  # noqa: E402

SCENARIOS = ("pose-fig34", "pose-fig35", "pose-fig36", "translate-30m", "mpc-corridor",
             "mpc-current", "mpc-wall-start")
CONTROLLERS = ("pid-thesis", "pid", "lqr", "mpc-linear", "nmpc-rt", "nmpc", "nmpc-6dof-rt")
QUICK_SCENARIOS = ("pose-fig35", "mpc-corridor")
QUICK_CONTROLLERS = ("pid", "mpc-linear", "nmpc-rt")
DEFAULT_RUNS = 20
QUICK_RUNS = 2
COLUMNS = ("final_position_error_m", "final_yaw_error_deg", "settling_time_s",
           "overshoot_pct", "max_depth_deviation_m", "min_wall_clearance_m", "time_in_wall_s",
           "saturation_fraction", "energy_j", "solver_fallbacks", "controller_ms_median",
           "controller_ms_p95")
# wall-clock figures: in timing.json and report.md, never in report.json
TIMING_KEYS = ("controller_ms_median", "controller_ms_p95", "compute_delay_ms_median",
               "compute_delay_ms_p95")


class ProfileError(InputError):
    """A compute-profile file is unreadable or lacks a controller; names file and field."""


def run_case(case: tuple[str, str, str]) -> dict[str, Any]:
    """Simulate one nominal (scenario, controller, preset) case; failures are reported,
    not raised.

    The scenario is flown with the given vehicle preset instead of its own (the built-in
    study scenarios are written for ``thesis``; ``physical`` is the vehicle as built).
    """
    scenario_name, controller, preset = case
    scenario = load_scenario(scenario_name).with_preset(preset)
    try:
        result = simulate(scenario, controller)
    except Exception as exc:  # a controller that blows up is a result of the study
        return {"scenario": scenario_name, "controller": controller,
                "error": f"{type(exc).__name__}: {exc}"}
    metrics = compute_metrics(result)
    metrics["xy"] = result.x[:, 0:2].tolist() if scenario_name == "mpc-corridor" else None
    # the logs are sampled at the controller's calls: its rate, as flown
    metrics["controller_hz"] = round(float(1.0 / (result.t[1] - result.t[0])), 6)
    metrics["max_pitch_deg"] = float(np.degrees(np.abs(result.x[:, 4]).max()))
    start = float(result.wall_clearance_m[0])
    metrics["start_wall_clearance_m"] = start if math.isfinite(start) else None
    return metrics


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def load_profile(path: Path, controllers: Sequence[str]) -> dict[str, dict[str, float]]:
    """Solve-time profiles ``{controller: {"median_ms", "p95_ms"}}`` from a file written by
    an earlier study (``compute_profile.json``).

    Raises
    ------
    ProfileError
        Unreadable JSON, a missing controller or a bad number, naming the file and field.
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ProfileError(f"{path}: cannot read a compute profile ({exc})") from None
    out = {}
    for c in controllers:
        entry = data.get(c) if isinstance(data, dict) else None
        if not isinstance(entry, dict):
            raise ProfileError(f"{path}: {c}: missing (the profile has {sorted(data)})")
        for key in ("median_ms", "p95_ms"):
            v = entry.get(key)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v <= 0:
                raise ProfileError(f"{path}: {c}.{key}: expected a number > 0 ms, got {v!r}")
        if entry["p95_ms"] < entry["median_ms"]:
            raise ProfileError(f"{path}: {c}.p95_ms: below median_ms")
        out[c] = {"median_ms": float(entry["median_ms"]), "p95_ms": float(entry["p95_ms"])}
    return out


def write_report(out_dir: Path, quick: bool = False, jobs: int | None = None,
                 preset: str = "thesis", runs: int | None = None, seed: int = 0,
                 scheduler: str | None = None, profile: Path | None = None,
                 mc_controllers: Sequence[str] | None = None) -> list[Path]:
    """Run the study with the vehicle ``preset`` and write its files into ``out_dir``.

    Parameters
    ----------
    out_dir : Path
    quick : bool
        Two nominal scenarios, three controllers, ``QUICK_RUNS`` runs per family on one
        target (for the end-to-end test).
    jobs : int, optional
        Local worker processes (default: all cores). Not with ``scheduler``.
    preset : str
        Vehicle preset name or parameter TOML.
    runs : int, optional
        Monte Carlo runs per family and controller (default ``DEFAULT_RUNS``, or
        ``QUICK_RUNS`` with ``quick``); 0 skips the Monte Carlo.
    seed : int
        Seed of every draw.
    scheduler : str, optional
        Dask scheduler address: the cases run on that cluster.
    profile : Path, optional
        A ``compute_profile.json`` to use instead of measuring the solve times.
    mc_controllers : sequence of str, optional
        The controllers of the Monte Carlo (default: every controller of the nominal
        cases); ``wievle all`` leaves out the full ``nmpc`` to stay within its time.

    Raises
    ------
    ParameterError
        Unknown preset (before any simulation starts).
    ProfileError
        A bad profile file.
    """
    load_params(preset)
    scenarios = QUICK_SCENARIOS if quick else SCENARIOS
    controllers = QUICK_CONTROLLERS if quick else CONTROLLERS
    runs = (QUICK_RUNS if quick else DEFAULT_RUNS) if runs is None else runs
    if runs < 0:
        raise ValueError(f"runs: must be >= 0, got {runs}")
    targets = offnominal.QUICK_TARGETS if quick else scenario_draws.TARGETS
    mc_controllers = tuple(mc_controllers or controllers)
    unknown = sorted(set(mc_controllers) - set(controller_names()))
    if unknown:
        raise ValueError(f"mc_controllers: unknown {unknown}; available: {controller_names()}")
    profiles = load_profile(profile, mc_controllers) if profile is not None else None
    executor = {"jobs": jobs, "scheduler": scheduler}

    cases = [(s, c, preset) for s in scenarios for c in controllers]
    rows = [r if not isinstance(r, CaseFailure) else
            {"scenario": cases[r.case_index][0], "controller": cases[r.case_index][1],
             "error": r.error}
            for r in run_cases(run_case, cases, label="study control: nominal",
                               describe=lambda c: f"{c[0]} {c[1]}", **executor)]
    mc_rows: list[dict[str, Any]] = []
    if runs:
        profile_errors: dict[str, str] = {}
        if profiles is None:
            measured = run_cases(offnominal.profile_case, [(c, preset) for c in mc_controllers],
                                 label="study control: solve-time profiles", **executor)
            profiles = {c: m for c, m in zip(mc_controllers, measured, strict=True)
                        if not isinstance(m, CaseFailure)}
            profile_errors = {mc_controllers[m.case_index]: f"solve-time profile: {m.error}"
                              for m in measured if isinstance(m, CaseFailure)}
        draws = [d for family in scenario_draws.FAMILIES
                 for d in scenario_draws.draw_family(family, runs, preset, seed, targets,
                                                 offnominal.QUICK_DURATION_S if quick
                                                 else None)]
        mc_cases = [offnominal.McCase(d, c, offnominal.compute_table(profiles[c])
                                      if d.family == "compute" else None)
                    for d in draws for c in mc_controllers
                    if d.family != "compute" or c in profiles]
        results = iter(run_cases(offnominal.run_case, mc_cases,
                                 label="study control: Monte Carlo", **executor))
        for d in draws:
            for c in mc_controllers:
                # a controller whose profile failed cannot fly the compute family
                r = next(results) if d.family != "compute" or c in profiles \
                    else CaseFailure(-1, profile_errors[c])
                if isinstance(r, CaseFailure):
                    r = {"family": d.family, "condition": d.condition, "run": d.run,
                         "target": d.target, "controller": c, "success": False,
                         "error": r.error}
                mc_rows.append(r)

    monte_carlo = {f: {c: offnominal.summarise([r for r in mc_rows if r["family"] == f
                                                and r["controller"] == c])
                       for c in mc_controllers}
                   for f in scenario_draws.FAMILIES} if mc_rows else {}
    conditions = {f: {cond: {c: offnominal.summarise(
        [r for r in mc_rows if r["family"] == f and r["condition"] == cond
         and r["controller"] == c]) for c in mc_controllers}
        for cond in dict.fromkeys(r["condition"] for r in mc_rows if r["family"] == f)}
        for f in monte_carlo}
    family_verdicts = [_verdict(f, None, mc_rows, mc_controllers).as_dict() for f in monte_carlo]
    condition_verdicts = [_verdict(f, cond, mc_rows, mc_controllers).as_dict()
                          for f, by_cond in conditions.items() for cond in by_cond]
    data = {
        "config": {"preset": preset, "quick": quick, "seed": seed, "runs": runs,
                   "controllers": list(controllers), "scenarios": list(scenarios),
                   "mc_controllers": list(mc_controllers),
                   "targets": list(targets), "slowdown": scenario_draws.SLOWDOWN,
                   "compute_profile": profiles if runs else None},
        "cases": {f"{r['scenario']}/{r['controller']}":
                  {k: v for k, v in r.items() if k != "xy" and k not in TIMING_KEYS}
                  for r in rows},
        "monte_carlo": monte_carlo,
        "conditions": conditions,
        "verdict": family_verdicts,
        "condition_verdict": condition_verdicts,
        "runs": [{k: v for k, v in r.items() if k != "controller_ms_median"} for r in mc_rows],
    }
    timing = {
        "cases": {f"{r['scenario']}/{r['controller']}": {k: r.get(k) for k in TIMING_KEYS}
                  for r in rows if "error" not in r},
        "monte_carlo_controller_ms": {
            c: {"p50": float(np.percentile(ms, 50)), "p95": float(np.percentile(ms, 95))}
            for c in mc_controllers
            if (ms := [r["controller_ms_median"] for r in mc_rows
                       if r["controller"] == c and "error" not in r])},
    }
    with atomic_directory(out_dir) as stage:
        paths = [_plot_bars(rows, scenarios, controllers, stage)]
        if "mpc-corridor" in scenarios:
            paths.append(_plot_corridor(rows, stage))
        paths += [_plot_family(f, mc_rows, mc_controllers, stage) for f in monte_carlo]
        paths.append(atomic_write_text(stage / "report.json",
                                       json.dumps(with_version(data), indent=2) + "\n"))
        paths.append(atomic_write_text(stage / "timing.json",
                                       json.dumps(with_version(timing), indent=2) + "\n"))
        if profiles is not None:
            paths.append(atomic_write_text(stage / "compute_profile.json",
                                           json.dumps(profiles, indent=2) + "\n"))
        paths.append(atomic_write_text(stage / "report.md", _markdown(
            rows, scenarios, controllers, quick, preset, data, timing, profile)))
    return [out_dir / p.name for p in paths]


def _verdict(family: str, condition: str | None, mc_rows: Sequence[dict[str, Any]],
             controllers: Sequence[str]) -> verdicts.Verdict:
    """The verdict of a family's runs (or of one ``condition``'s), by the rules of
    :mod:`wievle_ocp.studies.verdicts`."""
    sel = [r for r in mc_rows if r["family"] == family
           and (condition is None or r["condition"] == condition)]
    return verdicts.verdict(family, [verdicts.Outcome.from_rows(
        c, [r for r in sel if r["controller"] == c]) for c in controllers], condition)


def _markdown(rows: list[dict[str, Any]], scenarios: tuple[str, ...],
              controllers: tuple[str, ...], quick: bool, preset: str, data: dict[str, Any],
              timing: dict[str, Any], profile: Path | None) -> str:
    cfg = data["config"]
    flags = (" --quick" if quick else "") + ("" if preset == "thesis" else f" --preset {preset}")
    if cfg["runs"] != (QUICK_RUNS if quick else DEFAULT_RUNS):
        flags += f" --runs {cfg['runs']}"
    if cfg["seed"]:
        flags += f" --seed {cfg['seed']}"
    if profile is not None:
        flags += f" --compute-profile {profile}"
    if cfg["mc_controllers"] != cfg["controllers"]:
        flags += " --mc-controllers " + " ".join(cfg["mc_controllers"])
    lines = [f"# PID vs MPC on the WIEVLE ({preset} preset)", "",
             f"Written by `wievle study control{flags}`: every "
             "controller through the same harness, output layer and metrics "
             "(definitions in `wievle_ocp/metrics.py`). " + rates_sentence(rows), ""]
    if data["verdict"]:
        lines += _verdict_lines(data)
    lines += ["## Nominal cases", ""]
    for scenario in scenarios:
        lines += [f"### {scenario}: {load_scenario(scenario).description}", "",
                  "| controller | " + " | ".join(COLUMNS) + " |",
                  "|---|" + "---|" * len(COLUMNS)]
        for r in (r for r in rows if r["scenario"] == scenario):
            if "error" in r:
                lines.append(f"| {r['controller']} | failed: {r['error']} |")
                continue
            lines.append(f"| {r['controller']} | " + " | ".join(_fmt(r.get(c)) for c in COLUMNS)
                         + " |")
        lines.append("")
    lines += ["### Reading the tables", ""]
    lines += thesis_cascade_lines(controllers)
    for scenario in ("mpc-corridor", "mpc-wall-start"):
        lines += wall_lines(scenario, rows)
    lines += translate_lines(rows)
    current = [r for r in rows if r["scenario"] == "mpc-current" and "error" not in r]
    if current:
        speed = float(np.linalg.norm(load_scenario("mpc-current").current))
        lines.append(f"- `mpc-current` ({speed:.2g} m/s, unknown to every controller): final "
                     "position error "
                     + ", ".join(f"{r['controller']} {r['final_position_error_m']:.3f} m"
                                 for r in current)
                     + " (the PIDs integrate the error; the MPCs and LQR estimate the current's "
                     "force and predict with it, `disturbance_time_s` in controllers/mpc/).")
    lines += ["", "Figures: `metrics.png`"
              + (", `corridor_paths.png`" if "mpc-corridor" in scenarios else "")
              + "".join(f", `mc_{f}.png`" for f in data["monte_carlo"]) + ".", ""]
    if data["monte_carlo"]:
        lines += _monte_carlo_lines(data, timing)
    return "\n".join(lines)


WALL_CLEAR_M = 0.02        # a hull at most this far into a wall counts as kept out
PITCH_REMARK_DEG = 5.0     # pitch at full surge that turns the heave thrust noticeably
DEPTH_LOSS_RATIO = 2.0     # 4-DOF depth loss this many times the 6-DOF's: worth a remark
DOF6_CONTROLLERS = ("nmpc-6dof-rt",)                   # predict with the 6-DOF model
DOF4_MPCS = ("mpc-linear", "nmpc-rt", "nmpc")          # predict level (4-DOF)


def thesis_cascade_lines(controllers: Sequence[str]) -> list[str]:
    """What ``pid-thesis`` is, only when the study flew it (``--quick`` does not)."""
    if "pid-thesis" not in controllers:
        return []
    return ["- `pid-thesis` is the cascade as the thesis built it; its failures (depth lost "
            "when saturated, windup, the long way round in yaw) are measured in `docs/pid.md`."]


def rates_sentence(rows: list[dict[str, Any]]) -> str:
    """How often each controller was called, as measured in the cases (``controller_hz``)."""
    by_rate: dict[float, list[str]] = {}
    for r in rows:
        if "error" not in r and r["controller"] not in by_rate.get(r["controller_hz"], []):
            by_rate.setdefault(r["controller_hz"], []).append(r["controller"])
    rates = "; ".join(f"{', '.join(names)} at {hz:g} Hz"
                      for hz, names in sorted(by_rate.items()))
    return ("Controller time is wall time per call on this machine (medians"
            + (f"; called {rates}" if rates else "") + ").")


def wall_lines(scenario: str, rows: list[dict[str, Any]]) -> list[str]:
    """Which controllers kept the hull out of the walls of ``scenario`` (none if not run)."""
    done = [r for r in rows if r["scenario"] == scenario and "error" not in r]
    if not done:
        return []
    hit = [f"{r['controller']} ({r['max_wall_violation_m']:.2f} m deep, "
           f"{r['time_in_wall_s']:.1f} s)" for r in done
           if r["max_wall_violation_m"] > WALL_CLEAR_M]
    clear = [r["controller"] for r in done if r["max_wall_violation_m"] <= WALL_CLEAR_M]
    start = min((r.get("start_wall_clearance_m") for r in done
                 if r.get("start_wall_clearance_m") is not None), default=None)
    return [f"- `{scenario}`: kept the hull out of the walls (< {WALL_CLEAR_M:g} m): "
            f"{', '.join(clear) or 'none'}; in a wall: {', '.join(hit) or 'none'}"
            " (only the MPCs are given the walls"
            + (f"; the run begins {-start:.2f} m inside one, so what counts there is the "
               "time to get out)." if start is not None and start < 0.0 else ").")]


def translate_lines(rows: list[dict[str, Any]]) -> list[str]:
    """``translate-30m``: the depth each controller lost, and why the 4-DOF MPCs lose more
    when the numbers say so: they lose over ``DEPTH_LOSS_RATIO`` x what the 6-DOF
    prediction loses while the vehicle pitches past ``PITCH_REMARK_DEG``."""
    far = [r for r in rows if r["scenario"] == "translate-30m" and "error" not in r]
    if not far:
        return []
    depths = ", ".join(f"{r['controller']} {r['max_depth_deviation_m']:.2f} m" for r in far)
    six = [r for r in far if r["controller"] in DOF6_CONTROLLERS]
    four = [r for r in far if r["controller"] in DOF4_MPCS]
    remark = "."
    if six and four:
        lost4 = [r["max_depth_deviation_m"] for r in four]
        lost6 = six[0]["max_depth_deviation_m"]
        pitch = max(r["max_pitch_deg"] for r in four)
        if min(lost4) > DEPTH_LOSS_RATIO * lost6:
            remark = (f" (the 4-DOF MPCs lose {min(lost4):.2f}-{max(lost4):.2f} m where the "
                      f"6-DOF prediction of `{six[0]['controller']}` loses {lost6:.2f} m"
                      + (f": the vehicle pitches up to {pitch:.0f} deg at full surge, which "
                         "turns the heave thrust, and only the 6-DOF model predicts it)."
                         if pitch > PITCH_REMARK_DEG else
                         f", with at most {pitch:.1f} deg of pitch).")
                      )
    return ["- `translate-30m` (a far target, thrusters saturated): largest depth deviation "
            + depths + remark]


def _verdict_lines(data: dict[str, Any]) -> list[str]:
    cfg = data["config"]
    lines = ["## Verdict: which controller where", "",
             f"{cfg['runs']} seeded runs per family and controller (seed {cfg['seed']}), "
             "the same draws for every controller. Controllers are ranked on success only "
             "when their 95 % Wilson intervals do not overlap, otherwise on the final "
             f"position error (medians from {verdicts.MIN_PERCENTILE_RUNS} runs up; below, "
             "every run of one against every run of the other; within "
             f"{verdicts.TIE_ERROR_M * 1e3:g} mm or {100 * verdicts.TIE_ERROR_FRACTION:g} % "
             "is a "
             "tie); controllers the runs do not separate are tied, and when none succeeded "
             "none is ranked (rules: docs/control.md, \"How a verdict is written\"; "
             "`failed checks`: the checks of the success rule the runs failed).", "",
             "| family | condition | verdict |", "|---|---|---|"]
    for v in data["verdict"]:
        lines.append(f"| {v['family']} | all | {v['text']} |")
        lines += [f"| {v['family']} | {cv['condition']} | {cv['text']} |"
                  for cv in data["condition_verdict"] if cv["family"] == v["family"]]
    lines.append("")
    return lines


def _metric_cell(data: dict[str, Any], family: str, controller: str, key: str,
                 few: bool) -> str:
    """A Monte Carlo table cell: median / 95th percentile, or with ``few`` runs the runs
    themselves (percentiles of 2 runs would be the worse run twice)."""
    if not few:
        s = data["monte_carlo"][family][controller]
        return f"{_fmt(s[key + '_p50'])} / {_fmt(s[key + '_p95'])}"
    return ", ".join(_fmt(r.get(key)) for r in data["runs"] if r["family"] == family
                     and r["controller"] == controller and "error" not in r) or "-"


def _monte_carlo_lines(data: dict[str, Any], timing: dict[str, Any]) -> list[str]:
    lines = ["## Where each controller breaks (Monte Carlo)", "",
             "A run succeeds with a final position error < "
             f"{offnominal.SUCCESS_POSITION_M} m, a final yaw error < "
             f"{offnominal.SUCCESS_YAW_DEG} deg (not asked with a dead thruster), the hull at "
             f"most {offnominal.SUCCESS_WALL_M} m inside a wall and the depth within "
             f"{offnominal.SUCCESS_DEPTH_M} m of its reference; percentiles over the runs "
             "that finished (- : the percentile lands on a run that never settled). "
             f"Families: `studies/offnominal.py`.", ""]
    ms = timing["monte_carlo_controller_ms"]
    cols = ("success", "final error [m]", "final yaw error [deg]", "settling [s]",
            "max depth dev [m]", "wall violation [m]", "energy [J]", "saturation",
            "overruns", "out of tolerance (runs)", "ctrl ms p50 / p95")

    for family, by_c in data["monte_carlo"].items():
        few = min(s["runs"] for s in by_c.values()) < verdicts.MIN_PERCENTILE_RUNS
        lines += [f"### {family}", "",
                  f"Each metric: the runs themselves (fewer than {verdicts.MIN_PERCENTILE_RUNS}"
                  " runs: no percentiles)." if few else
                  "Each metric: median / 95th percentile over the runs.",
                  "Success: the rate of the runs, with its 95 % Wilson interval.",
                  "", "| controller | " + " | ".join(cols) + " |",
                  "|---|" + "---|" * len(cols)]
        for c, s in by_c.items():
            gave = ", ".join(f"{k} {v}" for k, v in sorted(s["gave_up"].items())) or "-"
            err = f" ({s['errors']} raised)" if s["errors"] else ""
            low, high = s["success_rate_ci95"]
            t = ms.get(c)
            lines.append(
                f"| {c} | {s['successes']} of {s['runs']}{err}: {percent(s['success_rate'])} "
                f"({percent(low)}-{percent(high)}) | "
                + " | ".join(_metric_cell(data, family, c, k, few)
                             for k in offnominal.SUMMARY_METRICS)
                + f" | {gave} | "
                + ("-" if t is None else f"{_fmt(t['p50'])} / {_fmt(t['p95'])}") + " |")
        nav = [(c, s) for c, s in by_c.items() if "navigation_error_m_p50" in s]
        if nav:
            lines += ["", "On the estimate (" + ("runs" if few else "median / 95th percentile")
                      + "): final navigation error (estimate vs truth) "
                      + ", ".join(f"{c} {_metric_cell(data, family, c, 'navigation_error_m', few)}"
                                  " m" for c, _ in nav)
                      + "; final error of the estimate vs the target "
                      + ", ".join(f"{c} {_metric_cell(data, family, c, 'estimate_error_m', few)}"
                                  " m" for c, _ in nav)
                      + " (what the controller itself achieved)."]
        runs = [r for r in data["runs"] if r["family"] == family]
        targets = list(dict.fromkeys(r["target"] for r in runs))
        lines += ["", "Success by target: " + "; ".join(
            f"{t}: " + ", ".join(
                f"{c} {sum(r['success'] for r in sel)}/{len(sel)}"
                for c in by_c if (sel := [r for r in runs
                                          if r["target"] == t and r["controller"] == c]))
            for t in targets) + "."]
        by_cond = data["conditions"][family]
        lines += ["", "Success by condition: "
                  + "; ".join(f"{cond}: " + ", ".join(f"{c} {percent(s['success_rate'])}"
                                                      for c, s in by_c2.items())
                              for cond, by_c2 in by_cond.items()) + ".", "",
                  f"![{family}](mc_{family}.png)", ""]
    return lines


def _plot_corridor(rows: list[dict[str, Any]], out_dir: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 6))
    env = load_scenario("mpc-corridor").environment
    for box in env.boxes:
        # Plotted as (y east, x north), like the paths.
        ax.fill([box.y[0], box.y[0], box.y[1], box.y[1]], [box.x[0], box.x[1], box.x[1],
                box.x[0]], color="0.7")
    for r in rows:
        if r.get("xy"):
            xy = np.asarray(r["xy"])
            ax.plot(xy[:, 1], xy[:, 0], label=r["controller"])
    lim = ax.axis()
    for wall in env.walls:
        p, n = np.asarray(wall.point), np.asarray(wall.normal)
        d = np.array([-n[1], n[0]])
        seg = np.array([p - 50 * d, p + 50 * d])
        ax.plot(seg[:, 1], seg[:, 0], "k-", lw=2)
    ax.axis(lim)
    ax.set_xlabel("y (east) [m]")
    ax.set_ylabel("x (north) [m]")
    ax.set_title("mpc-corridor: paths (walls black, blocks grey)")
    ax.set_aspect("equal", adjustable="box")
    ax.grid(True)
    ax.legend(fontsize="small")
    path = out_dir / "corridor_paths.png"
    return save_figure(fig, path)


def _plot_bars(rows: list[dict[str, Any]], scenarios: tuple[str, ...],
               controllers: tuple[str, ...], out_dir: Path) -> Path:
    metrics = ("settling_time_s", "energy_j", "controller_ms_median")
    fig, axes = plt.subplots(len(metrics), 1, figsize=(10, 9), sharex=True)
    width = 0.8 / len(controllers)
    index = {(r["scenario"], r["controller"]): r for r in rows}
    for ax, metric in zip(axes, metrics, strict=True):
        for j, c in enumerate(controllers):
            vals = [index[(s, c)].get(metric) for s in scenarios]
            vals = [np.nan if v is None else v for v in vals]
            ax.bar(np.arange(len(scenarios)) + j * width, vals, width, label=c)
        ax.set_ylabel(metric)
        ax.grid(True, axis="y")
    axes[-1].set_xticks(np.arange(len(scenarios)) + 0.4 - width / 2)
    axes[-1].set_xticklabels(scenarios, rotation=20)
    axes[0].legend(ncol=len(controllers), fontsize="small")
    axes[0].set_title("PID vs MPC (missing bar: never settled)")
    path = out_dir / "metrics.png"
    return save_figure(fig, path)


def _plot_family(family: str, mc_rows: Sequence[dict[str, Any]],
                 controllers: tuple[str, ...], out_dir: Path) -> Path:
    """Success rate per condition and the final errors of every run, per controller."""
    rows = [r for r in mc_rows if r["family"] == family]
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 7.5))
    width = 0.8 / len(conditions)
    for j, cond in enumerate(conditions):
        rates = []
        for c in controllers:
            sel = [r for r in rows if r["controller"] == c and r["condition"] == cond]
            rates.append(100.0 * np.mean([bool(r["success"]) for r in sel]) if sel else np.nan)
        top.bar(np.arange(len(controllers)) + j * width, rates, width, label=cond)
    top.set_xticks(np.arange(len(controllers)) + 0.4 - width / 2)
    top.set_xticklabels(controllers)
    top.set_ylabel("success [%]")
    top.set_ylim(0, 105)
    top.grid(True, axis="y")
    top.legend(fontsize="small", ncol=len(conditions))
    top.set_title(f"{family}: success rate by condition")
    for i, c in enumerate(controllers):
        done = [r for r in rows if r["controller"] == c and "error" not in r]
        errs = [max(r["final_error_m"], 1e-6) for r in done]
        jitter = np.linspace(-0.25, 0.25, len(errs)) if len(errs) > 1 else np.zeros(len(errs))
        bottom.scatter(i + jitter, errs, s=14,
                       c=["tab:green" if r["success"] else "tab:red" for r in done])
    bottom.axhline(offnominal.SUCCESS_POSITION_M, color="k", ls="--", lw=1,
                   label=f"success: < {offnominal.SUCCESS_POSITION_M} m")
    bottom.set_yscale("log")
    bottom.set_xticks(np.arange(len(controllers)))
    bottom.set_xticklabels(controllers)
    bottom.set_ylabel("final position error [m]")
    bottom.grid(True, axis="y")
    bottom.legend(fontsize="small")
    bottom.set_title("every run (green: success, red: failure)")
    fig.tight_layout()
    path = out_dir / f"mc_{family}.png"
    return save_figure(fig, path, dpi=100)


# --------------------------------------------------------------------------- index

def _case_name(c: dict[str, Any]) -> str:
    return f"{c['scenario']}/{c['controller']}"


def index_headlines(folder: Path) -> list[str]:
    """The report's lines in ``results/index.md``, from its report.json: cases and
    failures, final position errors, the deepest wall violation, the Monte Carlo success
    rates and each family's verdict as report.json words it, ties and all (when the study
    ran them)."""
    data = load_json(folder / "report.json")
    cases = [v for v in data.get("cases", {}).values()
             if isinstance(v, dict) and "scenario" in v and "controller" in v]
    done = [c for c in cases if "error" not in c]
    lines = []
    if cases:
        n_s = len({c["scenario"] for c in cases})
        n_c = len({c["controller"] for c in cases})
        failed = [f"`{_case_name(c)}`" for c in cases if "error" in c]
        lines.append(f"- {len(cases)} cases ({n_s} scenarios x {n_c} controllers), "
                     f"{len(failed)} failed" + (f": {', '.join(failed)}." if failed else "."))
    errors = [(c["final_position_error_m"], _case_name(c)) for c in done
              if c.get("final_position_error_m") is not None]
    if errors:
        worst, where = max(errors)
        median = statistics.median(e for e, _ in errors)
        lines.append(f"- Final position error: median {prose_number(median)} m over "
                     f"{len(errors)} cases, worst {prose_number(worst)} m (`{where}`).")
    walls = [(c["max_wall_violation_m"], _case_name(c)) for c in done
             if c.get("max_wall_violation_m") is not None]
    if walls:
        deepest, where = max(walls)
        clear = sum(v <= WALL_CLEAR_M for v, _ in walls)
        lines.append(f"- Walls: {clear} of {len(walls)} cases kept the hull out "
                     f"(< {WALL_CLEAR_M} m); deepest {prose_number(deepest)} m (`{where}`).")
    if data.get("monte_carlo"):
        lines.append(_monte_carlo_headline(data["monte_carlo"]))
    lines += [f"- Verdict `{v['family']}`: {v['text']}." for v in data.get("verdict", [])]
    return lines or ["No cases in report.json."]


def _monte_carlo_headline(mc: dict[str, dict[str, dict[str, Any]]]) -> str:
    """One line: families, controllers, runs and the range of the success rates."""
    rates = [(r["success_rate"], f"{family}/{controller}")
             for family, by_controller in mc.items() for controller, r in by_controller.items()]
    runs = sum(r["runs"] for by_controller in mc.values() for r in by_controller.values())
    controllers = {c for by_controller in mc.values() for c in by_controller}
    (low, low_at), (high, high_at) = min(rates), max(rates)
    return (f"- Monte Carlo: {len(mc)} families x {len(controllers)} controllers, {runs} runs; "
            f"success rate from {percent(low)} (`{low_at}`) to {percent(high)} (`{high_at}`).")


#: ``results/control`` and one ``results/control-PRESET`` per other vehicle preset.
INDEX_SUMMARY = ReportSummary("control", index_headlines, variants=True)
