"""``results/index.md``: one page linking every report, with its headline figures.

:func:`write_index` looks for the reports under a results folder - ``controllability/``,
``sim/`` (``sim/summary.md`` and the ``sim/NAME/metrics.json`` files), ``control/`` and any
``control-*/`` (one per vehicle preset), ``ekf/`` and any other folder holding a
``report.md`` - and writes one section per report: a link to it and a few figures read
from its ``report.json`` (or the ``metrics.json`` files), never typed in:

- controllability: per preset, the 6-DOF and 4-DOF controllable ranks, whether the 6-DOF
  model is stabilisable, the surge thrust left at hover;
- sim: how many scenarios, the worst final position error of the pose scenarios, the
  largest depth deviation;
- control: cases and failures, final position errors, the deepest wall violation, and,
  when the study has them, the Monte Carlo success rates (``monte_carlo[FAMILY]
  [CONTROLLER]["runs", "success_rate"]``, the rate a fraction) and the verdict table
  (``verdict``: ``family``, ``best``, ``runner_up``, ``margin``);
- ekf: runs and wall time, and per mission the best and worst configuration's median
  final error (with the best one's share of the distance and NEES consistency);
- any other report: what its ``report.json`` holds at the top level.

A missing or malformed file costs its section one line saying so; it never stops the index.
"""

from __future__ import annotations

import json
import statistics
from collections.abc import Callable
from pathlib import Path
from typing import Any

from wievle_ocp.atomic import atomic_write_text
from wievle_ocp.progress import format_duration

KINDS = ("controllability", "sim", "control", "ekf", "other")
WALL_CLEAR_M = 0.02   # the control study's "kept out of the walls" threshold [m]


def write_index(results_dir: Path, wall_time_s: float | None = None) -> Path:
    """Write ``results_dir/index.md`` (atomically) and return its path.

    Parameters
    ----------
    results_dir : Path
        The folder the reports were written to (``results`` for ``wievle all``).
    wall_time_s : float, optional
        Total wall time of the job that wrote them [s]; a line of the index when given.

    Returns
    -------
    Path
    """
    results_dir = Path(results_dir)
    lines = ["# Results", "",
             f"Every report under `{results_dir.name or results_dir}/`; the figures are read "
             "from each report's `report.json` (the scenarios' `metrics.json`) when this "
             "index was written.", ""]
    if wall_time_s is not None:
        lines += [f"Total wall time: {format_duration(wall_time_s)} ({wall_time_s:.0f} s).", ""]
    folders = _report_folders(results_dir)
    if not folders:
        lines += ["No reports found.", ""]
    for folder in folders:
        lines += _section(results_dir, folder)
    return atomic_write_text(results_dir / "index.md", "\n".join(lines))


def _kind(folder: Path) -> str:
    name = folder.name
    if name in ("controllability", "sim", "control", "ekf"):
        return name
    return "control" if name.startswith("control-") else "other"


def _report_folders(root: Path) -> list[Path]:
    """Folders below ``root`` holding a report.md, and ``sim/``; in the order of KINDS."""
    folders = {path.parent for path in root.rglob("report.md") if path.parent != root}
    if (root / "sim").is_dir():
        folders.add(root / "sim")
    return sorted(folders, key=lambda f: (KINDS.index(_kind(f)), f.relative_to(root).as_posix()))


def _title(doc: Path) -> str | None:
    """The first ``# `` heading of a markdown file, if it has one and can be read."""
    try:
        text = doc.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return None
    return next((line[2:].strip() for line in text.splitlines() if line.startswith("# ")),
                None)


def _section(root: Path, folder: Path) -> list[str]:
    rel = folder.relative_to(root).as_posix()
    kind = _kind(folder)
    doc = folder / ("summary.md" if kind == "sim" else "report.md")
    title = _title(doc)
    lines = [f"## {rel}" + (f": {title}" if title else ""), ""]
    lines.append(f"[{rel}/{doc.name}]({rel}/{doc.name})" if doc.is_file()
                 else f"No `{rel}/{doc.name}`.")
    lines.append("")
    try:
        body = SUMMARISERS[kind](folder)
    except FileNotFoundError as exc:
        missing = Path(exc.filename).relative_to(root).as_posix()
        body = [f"No headline figures: `{missing}` is missing."]
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as exc:
        detail = f"{type(exc).__name__}: {exc}".replace("\n", " ")
        body = [f"No headline figures: the files of `{rel}/` are malformed ({detail})."]
    return lines + body + [""]


def _load_json(path: Path) -> Any:
    """Parse a JSON file; a syntax error names the file (ValueError)."""
    with path.open(encoding="utf-8") as handle:
        try:
            return json.load(handle)
        except json.JSONDecodeError as exc:
            raise ValueError(f"{path.name} is not valid JSON ({exc})") from exc


def _num(v: float) -> str:
    """A figure for prose: 3 significant digits, thousands whole (1,051)."""
    return f"{v:,.0f}" if abs(v) >= 1000 else f"{v:.3g}"


def _pct(fraction: float) -> str:
    return f"{100 * fraction:.0f} %"


def _case(c: dict[str, Any]) -> str:
    return f"{c['scenario']}/{c['controller']}"


# --------------------------------------------------------------------------- summarisers

def _controllability(folder: Path) -> list[str]:
    data = _load_json(folder / "report.json")
    lines = []
    for preset, a in data.items():
        d6, d4 = a["dof6"], a["dof4"]
        stab = "stabilisable" if d6["stabilisable"] else "NOT stabilisable"
        lines.append(f"- `{preset}`: 6-DOF controllable rank {d6['controllable_rank']} of "
                     f"{d6['n_states']} ({stab}), 4-DOF {d4['controllable_rank']} of "
                     f"{d4['n_states']}; surge thrust left at hover "
                     f"{a['attainable_at_hover_n']['surge']:.1f} N.")
    return lines or ["No presets in report.json."]


def _sim(folder: Path) -> list[str]:
    runs = {path.parent.name: _load_json(path) for path in sorted(folder.glob("*/metrics.json"))}
    if not runs:
        return ["No `*/metrics.json` under it."]
    controllers = sorted({m["controller"] for m in runs.values()})
    lines = [f"- {len(runs)} scenarios, controllers: {', '.join(controllers)}."]
    pose = [(m["final_position_error_m"], name) for name, m in runs.items()   # pose only
            if m.get("final_position_error_m") is not None]
    if pose:
        err, name = max(pose)
        lines.append(f"- Pose scenarios ({len(pose)}): worst final position error "
                     f"{_num(err)} m (`{name}`).")
    depth = [(m["max_depth_deviation_m"], name) for name, m in runs.items()
             if m.get("max_depth_deviation_m") is not None]
    if depth:
        dev, name = max(depth)
        lines.append(f"- Largest depth deviation: {_num(dev)} m (`{name}`).")
    return lines


def _control(folder: Path) -> list[str]:
    data = _load_json(folder / "report.json")
    cases = [v for v in data.get("cases", {}).values()
             if isinstance(v, dict) and "scenario" in v and "controller" in v]
    done = [c for c in cases if "error" not in c]
    lines = []
    if cases:
        n_s = len({c["scenario"] for c in cases})
        n_c = len({c["controller"] for c in cases})
        failed = [f"`{_case(c)}`" for c in cases if "error" in c]
        lines.append(f"- {len(cases)} cases ({n_s} scenarios x {n_c} controllers), "
                     f"{len(failed)} failed" + (f": {', '.join(failed)}." if failed else "."))
    errors = [(c["final_position_error_m"], _case(c)) for c in done
              if c.get("final_position_error_m") is not None]
    if errors:
        worst, where = max(errors)
        median = statistics.median(e for e, _ in errors)
        lines.append(f"- Final position error: median {_num(median)} m over {len(errors)} "
                     f"cases, worst {_num(worst)} m (`{where}`).")
    walls = [(c["max_wall_violation_m"], _case(c)) for c in done
             if c.get("max_wall_violation_m") is not None]
    if walls:
        deepest, where = max(walls)
        clear = sum(v <= WALL_CLEAR_M for v, _ in walls)
        lines.append(f"- Walls: {clear} of {len(walls)} cases kept the hull out "
                     f"(< {WALL_CLEAR_M} m); deepest {_num(deepest)} m (`{where}`).")
    if data.get("monte_carlo"):
        lines.append(_monte_carlo(data["monte_carlo"]))
    if data.get("verdict"):
        lines += ["", "| family | best | runner-up | margin |", "|---|---|---|---|"]
        lines += [f"| {v['family']} | {v['best']} | {v.get('runner_up') or '-'} | "
                  f"{_num(v['margin']) if isinstance(v['margin'], float) else v['margin']} |"
                  for v in data["verdict"]]
    return lines or ["No cases in report.json."]


def _monte_carlo(mc: dict[str, dict[str, dict[str, Any]]]) -> str:
    rates = [(r["success_rate"], f"{family}/{controller}")
             for family, by_controller in mc.items() for controller, r in by_controller.items()]
    runs = sum(r["runs"] for by_controller in mc.values() for r in by_controller.values())
    controllers = {c for by_controller in mc.values() for c in by_controller}
    (low, low_at), (high, high_at) = min(rates), max(rates)
    return (f"- Monte Carlo: {len(mc)} families x {len(controllers)} controllers, {runs} runs; "
            f"success rate from {_pct(low)} (`{low_at}`) to {_pct(high)} (`{high_at}`).")


def _ekf(folder: Path) -> list[str]:
    data = _load_json(folder / "report.json")
    s, res = data["settings"], data["results"]
    lines = [f"- {s['runs']} Monte Carlo runs per configuration, {len(res)} configurations, "
             f"{format_duration(s['wall_s'])} on {s['processes']} processes."]
    for mission in data["scenarios"]:
        ranked = sorted((m[mission]["final_error_m_median"], label, m[mission])
                        for label, m in res.items())
        best, label, m = ranked[0]
        share = m.get("final_error_pct_distance")
        of = f" ({share:.2g} % of {m['distance_m']:.0f} m)" if share is not None else ""
        lines.append(f"- {mission}: median final error {_num(best)} m{of} with `{label}`, NEES "
                     f"in its 99 % band {_pct(m['nees_in_bounds_fraction'])} of the time; "
                     f"worst {_num(ranked[-1][0])} m (`{ranked[-1][1]}`).")
    return lines


def _other(folder: Path) -> list[str]:
    data = _load_json(folder / "report.json")
    return [f"- report.json: {len(data)} top-level entries ({', '.join(map(str, data))})."]


SUMMARISERS: dict[str, Callable[[Path], list[str]]] = {
    "controllability": _controllability, "sim": _sim, "control": _control, "ekf": _ekf,
    "other": _other,
}
