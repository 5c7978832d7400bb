"""Controllability / linearisation report: ``wievle report controllability``.

For each preset: hover trim, 6-DOF and 4-DOF linearisation, Kalman rank and PBH modes,
the Gramian over the horizon of ``--horizon`` (default 5 s), observability per sensor
suite, attainable wrench at hover, and the yaw-authority sweep. Writes ``report.md``,
``report.json`` and PNG figures; every sentence of ``report.md`` is built from the numbers
of the run (:func:`conclusion`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wievle_ocp.atomic import atomic_write_text  # noqa: E402
from wievle_ocp.estimation.aiding import AIDING_SENSORS  # noqa: E402
from wievle_ocp.estimation.sensors import SUITES  # noqa: E402
from wievle_ocp.index import ReportSummary, load_json  # noqa: E402
from wievle_ocp.models.analysis import (  # noqa: E402
    RANK_RTOL,
    ControllabilityReport,
    GramianReport,
    controllability,
    gramian,
    imu_output_matrix,
    observability,
)
from wievle_ocp.models.authority import attainable_wrench, wrench_slice, yaw_authority_sweep  # noqa: E402
from wievle_ocp.models.linearise import (
    LinearModel,  # noqa: E402
    linearise,  # noqa: E402
)
from wievle_ocp.models.params import VehicleParams, load_params  # noqa: E402
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim  # noqa: E402
from wievle_ocp.plots import save_figure  # noqa: E402
from wievle_ocp.provenance import VERSION_KEY, with_version  # noqa: E402

K_M_SWEEP = np.linspace(0.0, 0.15, 16)
CANT_SWEEP_DEG = np.linspace(0.0, 20.0, 11)
DENSITIES = (997.0, 1026.0)


@dataclass(frozen=True)
class PresetAnalysis:
    """Everything the report says about one preset."""

    params: VehicleParams
    trim_thrust: np.ndarray
    dof6: ControllabilityReport
    dof4: ControllabilityReport
    gramian6: GramianReport
    gramian4: GramianReport
    observability: dict[str, Any]
    attainable: dict[str, float]
    steady_speed: dict[str, float]
    surge_vs_density: dict[str, float]


UNDERWATER = "underwater"
AT_THE_SURFACE = "at the surface"
# The richest suite of the navigation filter, flown underwater: what the conclusion is about.
SUITE_WITHOUT_GPS = f"{max(SUITES, key=lambda name: len(SUITES[name]))} {UNDERWATER}"


def observability_suites() -> dict[str, tuple[str, ...]]:
    """The navigation filter's suites (``wievle_ocp.estimation.sensors.SUITES``, the one
    definition) as
    sensor sets: each underwater (without its surface-only sensors, the GPS) and at the
    surface (all of them), with the IMU; e.g. ``"imu+depth+compass underwater": ("imu",
    "depth", "compass")``."""
    out = {}
    for where in (UNDERWATER, AT_THE_SURFACE):
        for name, aiding in SUITES.items():
            out[f"{name} {where}"] = ("imu", *(s for s in aiding if where == AT_THE_SURFACE
                                              or not AIDING_SENSORS[s].surface_only))
    return out


def sensor_outputs(params: VehicleParams, lin6: LinearModel, sensors: tuple[str, ...]
                   ) -> dict[str, np.ndarray]:
    """Each sensor's rows of the output matrix C on the 6-DOF hover linearisation: the IMU's
    from the model (:func:`wievle_ocp.models.analysis.imu_output_matrix`), every registered aiding
    sensor's from its own definition
    (:meth:`wievle_ocp.estimation.aiding.AidingSensor.output_rows`)."""
    rows = {"imu": imu_output_matrix(params, lin6)}
    rows |= {name: sensor.output_rows() for name, sensor in AIDING_SENSORS.items()}
    return {name: rows[name] for name in sensors}


def analyse(params: VehicleParams, horizon_s: float = 5.0) -> PresetAnalysis:
    """Run every analysis on one parameter set at hover; Gramians over ``horizon_s`` [s]."""
    point = trim(params, HOVER_DEPTH_M).require()
    lin6 = linearise(params, point.x, point.thrust, 6)
    lin4 = linearise(params, point.x, point.thrust, 4)
    wrench = attainable_wrench(params, point)
    surge_rho = {}
    for rho in DENSITIES:
        p = load_params_like(params, rho)
        at_rho = trim(p, HOVER_DEPTH_M).require()
        surge_rho[f"{rho:g}"] = attainable_wrench(p, at_rho).alone["surge"]
    obs = {}
    for suite, sensors in observability_suites().items():
        rep = observability(lin6, sensor_outputs(params, lin6, sensors))
        obs[suite] = {"rank": rep.rank, "unobservable_states": list(rep.unobservable_states)}
    return PresetAnalysis(
        params=params, trim_thrust=point.thrust, dof6=controllability(lin6),
        dof4=controllability(lin4), gramian6=gramian(lin6, horizon_s),
        gramian4=gramian(lin4, horizon_s),
        observability=obs, attainable=wrench.alone, steady_speed=wrench.steady_speed,
        surge_vs_density=surge_rho,
    )


def load_params_like(params: VehicleParams, rho: float) -> VehicleParams:
    """The same vehicle in water of density rho."""
    return replace(params, hydrostatics=replace(params.hydrostatics, rho_kg_m3=rho))


def _modes_json(rep: ControllabilityReport) -> list[dict[str, Any]]:
    return [{"eigenvalue": [m.eigenvalue.real, m.eigenvalue.imag],
             "multiplicity": m.multiplicity, "label": m.label, "states": list(m.states),
             "stability": m.stability, "uncontrollable_dim": m.uncontrollable_dim}
            for m in rep.uncontrollable_modes]


def _dof_json(rep: ControllabilityReport, gram: GramianReport) -> dict[str, Any]:
    return {
        "n_states": rep.n_states,
        "controllable_rank": rep.rank,
        "kalman_singular_values": rep.singular_values.tolist(),
        "rank_tolerance_relative": RANK_RTOL,
        "uncontrollable_modes": _modes_json(rep),
        "uncontrollable_states": rep.uncontrollable_states(),
        "stabilisable": rep.stabilisable,
        "strictly_stabilisable": rep.strictly_stabilisable,
        "gramian": {
            "horizon_s": gram.horizon_s,
            "singular_values": gram.singular_values.tolist(),
            "condition_number": gram.condition_number,
            "hardest_direction": dict(zip(rep.state_names,
                                          np.round(gram.hardest_direction, 4).tolist(),
                                          strict=True)),
            "hardest_energy_n2s": gram.hardest_energy_n2s,
            "unit_step_energy_n2s": {k: (v if np.isfinite(v) else None)
                                     for k, v in gram.unit_step_energy_n2s.items()},
        },
    }


def to_json(analyses: dict[str, PresetAnalysis]) -> dict[str, Any]:
    """``report.json`` content: per preset name, its hover trim thrust [N], the 6- and
    4-DOF linearisations (modes, controllability, Gramian), observability, the attainable
    wrench [N] and steady speeds at hover, and the attainable surge against water density
    (:func:`write_report` adds the ``"version"`` field and the yaw sweeps)."""
    return {
        name: {
            "hover_trim_thrust_n": a.trim_thrust.tolist(),
            "dof6": _dof_json(a.dof6, a.gramian6),
            "dof4": _dof_json(a.dof4, a.gramian4),
            "observability": a.observability,
            "attainable_at_hover_n": a.attainable,
            "steady_speed_at_hover": a.steady_speed,
            "attainable_surge_vs_density_n": a.surge_vs_density,
        }
        for name, a in analyses.items()
    }


# --------------------------------------------------------------------------- figures

def plot_poles(analyses: dict[str, PresetAnalysis], out: Path) -> Path:
    """Pole map of the 6-DOF hover linearisation, controllable vs uncontrollable."""
    fig, axes = plt.subplots(1, len(analyses), figsize=(5 * len(analyses), 4.5), squeeze=False)
    for ax, (name, a) in zip(axes[0], analyses.items(), strict=True):
        for m in a.dof6.modes:
            style = dict(marker="o", color="tab:blue") if m.controllable else dict(
                marker="x", color="tab:red", markersize=10)
            ax.plot(m.eigenvalue.real, m.eigenvalue.imag, ls="none", **style)
            ax.annotate(f"{m.label} (x{m.multiplicity})", (m.eigenvalue.real, m.eigenvalue.imag),
                        fontsize=7, xytext=(4, 4), textcoords="offset points")
        ax.axvline(0.0, color="k", lw=0.8)
        ax.set_title(f"{name}: 6-DOF poles at hover\no controllable, x uncontrollable")
        ax.set_xlabel("Re [1/s]")
        ax.set_ylabel("Im [rad/s]")
        ax.grid(True)
    return save_figure(fig, out / "poles.png")


def gramian_horizon_s(analyses: dict[str, PresetAnalysis]) -> float:
    """The one Gramian horizon [s] of the analyses (the report's ``--horizon``).

    Raises
    ------
    ValueError
        Analyses with Gramians over different horizons (one report, one horizon).
    """
    horizons = {g.horizon_s for a in analyses.values() for g in (a.gramian6, a.gramian4)}
    if len(horizons) != 1:
        raise ValueError(f"horizon_s: the analyses use different Gramian horizons "
                         f"{sorted(horizons)} s")
    return horizons.pop()


def plot_gramian(analyses: dict[str, PresetAnalysis], out: Path) -> Path:
    """Singular values of the Gramians over the report's horizon."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, a in analyses.items():
        for dof, g in (("6-DOF", a.gramian6), ("4-DOF", a.gramian4)):
            sv = np.maximum(g.singular_values, 1e-30)
            ax.semilogy(np.arange(1, len(sv) + 1), sv, "o-", label=f"{name} {dof}")
    ax.set_xlabel("index")
    ax.set_ylabel("singular value of W(T)")
    ax.set_title(f"Controllability Gramian, T = {gramian_horizon_s(analyses):g} s")
    ax.grid(True, which="both")
    ax.legend()
    return save_figure(fig, out / "gramian.png")


def plot_wrench_slices(analyses: dict[str, PresetAnalysis], out: Path) -> Path:
    """Attainable extra wrench at hover: surge-sway and surge-heave slices."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for name, a in analyses.items():
        point = trim(a.params, HOVER_DEPTH_M)
        for ax, axes_idx, labels in ((axes[0], (0, 1), ("surge X [N]", "sway Y [N]")),
                                     (axes[1], (0, 2), ("surge X [N]", "heave Z [N] (down +)"))):
            pts = wrench_slice(a.params, point, axes_idx)
            ax.fill(pts[:, 0], pts[:, 1], alpha=0.25, label=name)
            ax.plot(*np.vstack([pts, pts[:1]]).T, lw=1)
            ax.set_xlabel(labels[0])
            ax.set_ylabel(labels[1])
            ax.grid(True)
            ax.set_aspect("equal", adjustable="datalim")
    axes[0].set_title("extra wrench at hover (heave, yaw held)")
    axes[1].set_title("extra wrench at hover (sway, yaw held)")
    axes[0].legend()
    return save_figure(fig, out / "wrench_slices.png")


def plot_yaw_sweep(name: str, sweep: Any, out: Path) -> Path:
    """Available yaw moment over k_m and cant, with the uncontrollable region marked."""
    fig, ax = plt.subplots(figsize=(7, 5))
    mesh = ax.pcolormesh(sweep.cant_deg, sweep.k_m, sweep.yaw_moment_nm, shading="nearest")
    fig.colorbar(mesh, ax=ax, label="extra yaw moment at hover [N m]")
    bad = np.argwhere(~sweep.yaw_controllable)
    if bad.size:
        ax.plot(sweep.cant_deg[bad[:, 1]], sweep.k_m[bad[:, 0]], "rx", ms=10,
                label="yaw uncontrollable")
        ax.legend(loc="upper right")
    ax.set_xlabel("nozzle cant [deg]")
    ax.set_ylabel("reaction torque coefficient k_m [m]")
    ax.set_title(f"{name}: yaw authority")
    return save_figure(fig, out / f"yaw_sweep_{name}.png")


# --------------------------------------------------------------------------- conclusions

ROLL_PITCH_RATES = (3, 4)                     # p, q in nu (linear_damping order)


def _states(names: list[str]) -> str:
    return ", ".join(names) or "none"


def dof6_sentence(a: PresetAnalysis) -> str:
    """What the 6-DOF rank and PBH modes at hover say, e.g. "the thrusters cannot move the
    roll/pitch pendulum (phi, theta, p, q); these modes are marginally stable, so ..."."""
    rep = a.dof6
    unc = rep.uncontrollable_modes
    if not unc:
        t = a.params.thrusters
        reach = [what for what, present in (
            ("the reaction torques along the thrust axes",
             t.reaction_axis == "thrust" and t.reaction_torque_m > 0.0),
            (f"the {t.cant_deg:g} deg nozzle cant", t.cant_deg != 0.0)) if present]
        return (f"all {rep.n_states} states are controllable"
                + (f": {' and '.join(reach)} reach roll and pitch too." if reach else "."))
    modes = ", ".join(sorted({m.label for m in unc}))
    text = (f"the thrusters cannot move the {modes} ({_states(rep.uncontrollable_states())}); "
            f"these modes are {' / '.join(sorted({m.stability for m in unc}))}, so the "
            "vehicle is " + ("stabilisable: they need no control." if rep.stabilisable
                             else "NOT stabilisable."))
    undamped = sorted({m.label for m in unc if m.stability == "marginally stable"})
    if undamped:
        text += f" The {', '.join(undamped)} is undamped in the linearisation"
        drag = a.params.drag
        if drag.law == "quadratic" and not any(drag.linear_damping[i]
                                               for i in ROLL_PITCH_RATES):
            text += (" because thesis eq. 16 drag is purely quadratic in the rate (no linear "
                     "roll/pitch damping); in the nonlinear model that drag removes energy as "
                     "|w|^3, so the pendulum still settles (static-roll / static-pitch "
                     "scenarios)")
        text += "."
    return text


def dof4_sentence(rep: ControllabilityReport) -> str:
    """Whether the 4-DOF (surge, sway, heave, yaw) model is controllable, from its rank."""
    if rep.rank == rep.n_states:
        return (f"The 4-DOF (surge, sway, heave, yaw) model is fully controllable (rank "
                f"{rep.rank} of {rep.n_states}).")
    return (f"The 4-DOF (surge, sway, heave, yaw) model is NOT fully controllable: rank "
            f"{rep.rank} of {rep.n_states}, {_states(rep.uncontrollable_states())} out of "
            "the thrusters' reach.")


def observability_sentence(unobservable: list[str]) -> str:
    """What the best suite without GPS (``SUITE_WITHOUT_GPS``) cannot see."""
    if not unobservable:
        return f"Without GPS ({SUITE_WITHOUT_GPS}) every state is observable."
    horizontal = {"x", "y"} <= set(unobservable)
    return (f"Without GPS {_states(unobservable)} are unobservable even with every other "
            f"sensor ({SUITE_WITHOUT_GPS})"
            + (", so the horizontal position drifts in dead reckoning." if horizontal
               else "."))


def conclusion(a: PresetAnalysis) -> str:
    """The conclusion of one preset in words, every clause decided by its numbers."""
    return (f"rank {a.dof6.rank} of {a.dof6.n_states} at hover; {dof6_sentence(a)} "
            f"{dof4_sentence(a.dof4)} "
            + observability_sentence(a.observability[SUITE_WITHOUT_GPS]["unobservable_states"]))


# --------------------------------------------------------------------------- markdown

def _fmt(v: float, nd: int = 3) -> str:
    return f"{v:.{nd}f}"


def to_markdown(analyses: dict[str, PresetAnalysis], sweeps: dict[str, Any]) -> str:
    """``report.md``: tables for all presets side by side, and conclusions in words."""
    names = list(analyses)
    horizon = gramian_horizon_s(analyses)
    head = "| | " + " | ".join(names) + " |\n|---|" + "---|" * len(names)
    lines = [
        "# WIEVLE controllability and linearisation report",
        "",
        "Written by `wievle report controllability`; every number below comes from that "
        f"command. Operating point: hover at z = {HOVER_DEPTH_M:g} m, linearised with CasADi "
        f"Jacobians. Kalman rank from singular values of the time-scaled Kalman matrix, "
        f"relative tolerance {RANK_RTOL:g}.",
        "",
        "## Hover trim and rank",
        "",
        head,
    ]

    def row(label: str, fn: Any) -> None:
        lines.append(f"| {label} | " + " | ".join(fn(analyses[n]) for n in names) + " |")

    row("hover trim thrust per thruster [N]", lambda a: _fmt(a.trim_thrust.mean()))
    row("net buoyancy B - W [N]", lambda a: _fmt(a.params.net_buoyancy_n))
    row("6-DOF controllable rank", lambda a: f"{a.dof6.rank} of {a.dof6.n_states}")
    row("6-DOF uncontrollable states",
        lambda a: ", ".join(a.dof6.uncontrollable_states()) or "none")
    row("6-DOF uncontrollable modes", lambda a: "; ".join(
        f"{m.label} at {m.eigenvalue.real:+.3f}{m.eigenvalue.imag:+.3f}j ({m.stability})"
        for m in a.dof6.uncontrollable_modes) or "none")
    row("stabilisable (uncontrollable modes not unstable)",
        lambda a: "yes" if a.dof6.stabilisable else "NO")
    row("strictly stabilisable (uncontrollable modes Re < 0)",
        lambda a: "yes" if a.dof6.strictly_stabilisable else "no")
    row("4-DOF controllable rank", lambda a: f"{a.dof4.rank} of {a.dof4.n_states}")
    row(f"6-DOF Gramian condition number ({horizon:g} s)",
        lambda a: f"{a.gramian6.condition_number:.3g}")
    row("hardest direction (6-DOF)", lambda a: ", ".join(
        f"{s} {c:+.2f}" for s, c in zip(a.dof6.state_names, a.gramian6.hardest_direction,
                                        strict=True) if abs(c) > 0.1))
    row("energy for a unit step along it [N^2 s]",
        lambda a: f"{a.gramian6.hardest_energy_n2s:.3g}")
    for state in ("x", "z", "psi"):
        row(f"energy for a unit step in {state} in {horizon:g} s [N^2 s]",
            lambda a, s=state: f"{a.gramian6.unit_step_energy_n2s[s]:.3g}")

    lines += ["", "## Observability by sensor suite (6-DOF, hover)", "", head]
    for suite in observability_suites():
        row(suite, lambda a, s=suite: (
            f"rank {a.observability[s]['rank']}; unobservable: "
            + (", ".join(a.observability[s]["unobservable_states"]) or "none")))

    lines += ["", "## Attainable extra wrench at hover (each axis alone, others held)", "", head]
    for key, unit in (("surge", "N"), ("sway", "N"), ("heave_down", "N"), ("heave_up", "N"),
                      ("yaw_nm", "N m")):
        row(f"{key} [{unit}]", lambda a, k=key: _fmt(a.attainable[k], 2))
    for key, unit in (("surge", "m/s"), ("sway", "m/s"), ("heave_down", "m/s"),
                      ("heave_up", "m/s"), ("yaw_nm", "rad/s")):
        row(f"steady {key.removesuffix('_nm')} speed it holds [{unit}]",
            lambda a, k=key: _fmt(a.steady_speed[k], 3))
    for rho in DENSITIES:
        row(f"surge at hover with rho = {rho:g} [N]",
            lambda a, r=rho: _fmt(a.surge_vs_density[f"{r:g}"], 2))

    lines += ["", "## Yaw authority sweep", ""]
    for name, sweep in sweeps.items():
        bad = [(float(sweep.k_m[i]), float(sweep.cant_deg[j]))
               for i, j in np.argwhere(~sweep.yaw_controllable)]
        lines.append(
            f"- **{name}**: over k_m {sweep.k_m[0]:g}-{sweep.k_m[-1]:g} m and cant "
            f"{sweep.cant_deg[0]:g}-{sweep.cant_deg[-1]:g} deg, yaw is uncontrollable only at "
            f"{bad or 'no grid point'}; the yaw moment available at hover ranges "
            f"{sweep.yaw_moment_nm.min():.2f}-{sweep.yaw_moment_nm.max():.2f} N m "
            f"(figure `yaw_sweep_{name}.png`).")

    lines += ["", "## Conclusions", ""]
    lines += [f"- **{name}**: {conclusion(a)}" for name, a in analyses.items()]
    lines += ["", "Figures: `poles.png`, `gramian.png`, `wrench_slices.png`, "
              + ", ".join(f"`yaw_sweep_{n}.png`" for n in sweeps) + ".", ""]
    return "\n".join(lines)


def write_report(presets: list[str], out_dir: Path, horizon_s: float = 5.0) -> list[Path]:
    """Analyse the presets and write the report files into ``out_dir``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    analyses = {}
    for spec in presets:
        params = load_params(spec)
        analyses[params.name] = analyse(params, horizon_s)
    sweeps = {name: yaw_authority_sweep(a.params, K_M_SWEEP, CANT_SWEEP_DEG)
              for name, a in analyses.items()}
    data = to_json(analyses)
    for name, sweep in sweeps.items():
        data[name]["yaw_sweep"] = {
            "k_m": sweep.k_m.tolist(), "cant_deg": sweep.cant_deg.tolist(),
            "yaw_moment_nm": sweep.yaw_moment_nm.tolist(),
            "yaw_controllable": sweep.yaw_controllable.tolist(),
        }
    paths = [plot_poles(analyses, out_dir), plot_gramian(analyses, out_dir),
             plot_wrench_slices(analyses, out_dir)]
    paths += [plot_yaw_sweep(n, s, out_dir) for n, s in sweeps.items()]
    paths.append(atomic_write_text(out_dir / "report.json",
                                   json.dumps(with_version(data), indent=2) + "\n"))
    paths.append(atomic_write_text(out_dir / "report.md", to_markdown(analyses, sweeps)))
    return paths


def index_headlines(folder: Path) -> list[str]:
    """The report's lines in ``results/index.md``, from its report.json: per preset, the
    6-DOF and 4-DOF controllable ranks, whether the 6-DOF model is stabilisable, the surge
    thrust left at hover."""
    data = load_json(folder / "report.json")
    lines = []
    for preset, a in data.items():
        if preset == VERSION_KEY:
            continue
        d6, d4 = a["dof6"], a["dof4"]
        stab = "stabilisable" if d6["stabilisable"] else "NOT stabilisable"
        lines.append(f"- `{preset}`: 6-DOF controllable rank {d6['controllable_rank']} of "
                     f"{d6['n_states']} ({stab}), 4-DOF {d4['controllable_rank']} of "
                     f"{d4['n_states']}; surge thrust left at hover "
                     f"{a['attainable_at_hover_n']['surge']:.1f} N.")
    return lines or ["No presets in report.json."]


INDEX_SUMMARY = ReportSummary("controllability", index_headlines)
