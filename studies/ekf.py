"""Dead-reckoning study of the INS/EKF: ``wievle study ekf`` and ``wievle bench ekf``.

Question (thesis ch. V-VI): once GPS is lost below the surface, how far off is the
vehicle's own position estimate, with which sensors?

Method:

- **Truth, once per scenario.** The closed-loop harness flies the ``physical`` WIEVLE with
  the ``pid`` cascade *on the true state* through each mission: 30 s holding 0.1 m depth at
  the surface (GPS antenna out of the water), a dive to 5 m, then station keeping for
  10 min, a 100 m straight transit, or a 10 min lawnmower survey (40 m legs, 10 m apart,
  0.4 m/s), all against a 4.7 cm/s current. The logged 6-DOF state at 100 Hz is the truth
  the sensors see; being a real closed-loop trajectory it has the thrust transients,
  pitching and current compensation an IMU on the WIEVLE would feel.
- **Monte Carlo on the sensors and filter only.** Each run draws every sensor error and the
  initial alignment error from its seed (:class:`wievle_ocp.estimation.sensors.SensorRig`) and runs
  the EKF over the truth (:func:`wievle_ocp.estimation.navigation.run_navigation`). Run i uses seed
  i in every configuration, so configurations are compared on the same noise.
- **Configurations:** suites ``imu`` (GPS at the surface only), ``imu+depth+compass`` and
  ``imu+depth+compass+dvl``, each with the ``mems`` and ``tactical`` IMU, plus the DVL suite
  with GPS flicker at the surface (on/off, dropouts, 50 m outliers).

Outputs (``results/ekf``): ``report.md``, ``report.json`` (per configuration and scenario:
``final_error_m_median``, ``final_error_pct_distance``, ``cep50_m``,
``nees_in_bounds_fraction``, ``rejections`` and more) and PNG figures: horizontal error
(median and 95 % band), NEES against its 99 % chi-square band, NIS per sensor.

Definitions: *horizontal error* |p_xy - p_hat_xy| [m]; *final* = at the end of the mission;
``final_error_pct_distance`` = final error / horizontal distance travelled x 100 (null when
the vehicle travelled less than 1 m, i.e. station keeping); ``cep50_m`` = radius about the
mean final error (the runs' common offset) holding half the runs' final errors - with
``final_error_m_median`` (about the truth) it separates scatter from bias; NEES averaged
over the N runs at each 1 Hz log time, against [chi2(0.005, 17 N), chi2(0.995, 17 N)] / N.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from multiprocessing import Pool
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wievle_ocp.atomic import atomic_write_text  # noqa: E402
from wievle_ocp.estimation.aiding import AIDING_SENSORS  # noqa: E402
from wievle_ocp.estimation.ekf import (  # noqa: E402
    DEFAULT_TUNING,
    N_ERROR,
    FilterTuning,
    InsEkf,
    NavState,
    chi2_quantile,
)
from wievle_ocp.estimation.navigation import run_navigation  # noqa: E402
from wievle_ocp.estimation.sensors import (  # noqa: E402
    GPS_CONDITIONS,
    SUITES,
    SensorRig,
    SensorSpecs,
)
from wievle_ocp.index import ReportSummary, load_json, percent, prose_number  # noqa: E402
from wievle_ocp.models.rotations import wrap_angle  # noqa: E402
from wievle_ocp.plots import save_figure  # noqa: E402
from wievle_ocp.progress import Progress, format_duration  # noqa: E402
from wievle_ocp.provenance import with_version  # noqa: E402
from wievle_ocp.scenario import Scenario, scenario_from_dict  # noqa: E402
from wievle_ocp.simulate import simulate  # noqa: E402

PRESET = "physical"
SURFACE_S = 30.0          # at the surface with GPS before diving [s]
DIVE_S = 15.0             # time allowed for the dive [s]
DEPTH_M = 5.0
SURFACE_DEPTH_M = 0.1     # centre depth held at the surface (antenna out of the water)
CURRENT = (0.04, 0.025, 0.0)
SURVEY_SPEED = 0.4        # [m/s]
SURVEY_LEG_M = 40.0
SURVEY_SPACING_M = 10.0
TRANSIT_M = 100.0
MISSION_S = {"station": 600.0, "survey": 600.0}
QUICK_MISSION_S = {"station": 180.0, "survey": 180.0}
SCENARIOS = ("station", "transit", "survey")
DEFAULT_RUNS, QUICK_RUNS = 20, 4
LOG_EVERY = 100           # 1 Hz at the 100 Hz IMU
FIXED_ERROR_M = 10.0      # the "passes 10 m" threshold of the thesis's IMU finding


# --------------------------------------------------------------------------- configs

@dataclass(frozen=True)
class StudyConfig:
    """One sensor configuration of the study."""

    suite: str
    imu: str
    gps: str = "nominal"

    @property
    def label(self) -> str:
        """``suite / imu`` (``/ gps-flicker`` when the GPS flickers)."""
        tail = "" if self.gps == "nominal" else f" / gps-{self.gps}"
        return f"{self.suite} / {self.imu}{tail}"

    def specs(self) -> SensorSpecs:
        """The sensors of this configuration."""
        return SensorSpecs.preset(self.imu, self.suite, self.gps)


CONFIGS = tuple([StudyConfig(suite, imu) for imu in ("mems", "tactical") for suite in SUITES]
                + [StudyConfig("imu+depth+compass+dvl", imu, "flicker")
                   for imu in ("mems", "tactical")])


# --------------------------------------------------------------------------- truth

def _lawnmower(t0: float, duration: float) -> list[dict[str, Any]]:
    """Pose references every second along a lawnmower path at SURVEY_SPEED.

    Legs along +x and -x, joined by half circles of radius SURVEY_SPACING_M / 2; the yaw
    reference is the path tangent.
    """
    r = 0.5 * SURVEY_SPACING_M
    segment = SURVEY_LEG_M + math.pi * r
    steps = []
    for k in range(1, int(duration) + 1):
        leg, u = divmod(SURVEY_SPEED * k, segment)
        forward = int(leg) % 2 == 0
        y0 = int(leg) * SURVEY_SPACING_M
        if u <= SURVEY_LEG_M:
            x = u if forward else SURVEY_LEG_M - u
            y, psi = y0, (0.0 if forward else math.pi)
        else:
            a = (u - SURVEY_LEG_M) / r
            x = (SURVEY_LEG_M + r * math.sin(a)) if forward else -r * math.sin(a)
            y = y0 + r - r * math.cos(a)
            psi = a if forward else math.pi + a
        psi = wrap_angle(psi)
        steps.append({"at": t0 + k, "value": [x, y, DEPTH_M, math.degrees(psi)]})
    return steps


def truth_scenario(name: str, quick: bool = False) -> Scenario:
    """The harness scenario that generates a mission's truth (module docstring).

    Raises
    ------
    ValueError
        Unknown scenario name.
    """
    if name not in SCENARIOS:
        raise ValueError(f"scenario: unknown {name!r}; choose one of {list(SCENARIOS)}")
    t0 = SURFACE_S + DIVE_S
    mission = (QUICK_MISSION_S if quick else MISSION_S).get(name, 0.0)
    dive = [{"at": SURFACE_S, "value": [0.0, 0.0, DEPTH_M, 0.0]}]
    if name == "station":
        steps, duration = dive, t0 + mission
        description = f"hold (0, 0, {DEPTH_M:g} m) for {mission / 60:g} min"
    elif name == "transit":
        steps = dive + [{"at": t0, "value": [TRANSIT_M, 0.0, DEPTH_M, 0.0]}]
        duration = t0 + TRANSIT_M / 0.5 + 15.0     # pid speed limit 0.5 m/s, 15 s to settle
        description = f"{TRANSIT_M:g} m straight north at 0.5 m/s"
    else:
        steps, duration = dive + _lawnmower(t0, mission), t0 + mission
        description = (f"lawnmower, {SURVEY_LEG_M:g} m legs {SURVEY_SPACING_M:g} m apart at "
                       f"{SURVEY_SPEED:g} m/s for {mission / 60:g} min")
    return scenario_from_dict({
        "name": f"ekf-{name}", "preset": PRESET, "duration": duration, "controller": "pid",
        "description": description,
        "initial": {"pose": [0.0, 0.0, SURFACE_DEPTH_M, 0.0]},
        "reference": {"kind": "pose", "value": [0.0, 0.0, SURFACE_DEPTH_M, 0.0],
                      "step": steps},
        "disturbance": {"current": list(CURRENT)},
    })


@dataclass(frozen=True)
class Truth:
    """A mission's true trajectory.

    Attributes
    ----------
    name : str
    states : (n + 1, 12) array
        6-DOF states at the IMU rate.
    dt : float
        [s].
    g : float
        Gravity of the vehicle preset [m/s^2].
    distance_m : float
        Horizontal distance travelled [m].
    submerged_s : float
        First time the vehicle is deeper than the GPS's limit [s].
    """

    name: str
    states: np.ndarray
    dt: float
    g: float
    distance_m: float
    submerged_s: float


def truth_trajectory(name: str, quick: bool = False) -> Truth:
    """Fly a mission once in the harness (truth-state ``pid``) and keep its states."""
    scenario = truth_scenario(name, quick)
    result = simulate(scenario)
    params = scenario.vehicle_params()
    x = result.x
    deep = np.nonzero(x[:, 2] >= GPS_CONDITIONS["nominal"].max_depth_m)[0]
    return Truth(name, x, float(result.t[1] - result.t[0]), params.hydrostatics.g_m_s2,
                 float(np.sum(np.hypot(*np.diff(x[:, 0:2], axis=0).T))),
                 float(result.t[deep[0]]) if deep.size else math.inf)


# --------------------------------------------------------------------------- runs

_TRUTHS: dict[str, Truth] = {}


def _init_worker(truths: dict[str, Truth]) -> None:
    _TRUTHS.clear()
    _TRUTHS.update(truths)


def run_one(truth: Truth, config: StudyConfig, seed: int) -> dict[str, Any]:
    """One Monte Carlo run: sensors + EKF over a truth; compact logs at 1 Hz.

    Returns
    -------
    dict
        ``t`` [s], ``h_err`` horizontal error [m], ``h_sigma`` filter's 1-sigma horizontal
        error (sqrt of the trace of the 2 x 2 block) [m], ``e_final`` final (x, y) error
        [m], ``nees``, ``nis`` (sensor -> (t, NIS)), ``rejections``, ``accepted``,
        ``divergence`` (count), ``last_gps_s`` (last accepted GPS fix) [s].
    """
    specs = config.specs()
    run = run_navigation(truth.states, truth.dt, specs, seed, truth.g, log_every=LOG_EVERY)
    gps = run.sensors["gps"]
    last_gps = float(gps["t"][gps["ok"]][-1]) if np.any(gps["ok"]) else 0.0
    return {
        "t": run.t,
        "h_err": np.hypot(run.error[:, 0], run.error[:, 1]),
        "h_sigma": np.sqrt(run.sigma[:, 0] ** 2 + run.sigma[:, 1] ** 2),
        "e_final": run.error[-1, 0:2],
        "nees": run.nees,
        "nis": {s: (run.sensors[s]["t"], run.sensors[s]["nis"]) for s in specs.suite},
        "rejections": {s: run.sensors[s]["rejected"] for s in specs.suite},
        "accepted": {s: run.sensors[s]["accepted"] for s in specs.suite},
        "divergence": len(run.divergence),
        "last_gps_s": last_gps,
    }


def _task(args: tuple[str, int, int]) -> tuple[str, int, int, dict[str, Any]]:
    name, ci, seed = args
    return name, ci, seed, run_one(_TRUTHS[name], CONFIGS[ci], seed)


def monte_carlo(truths: dict[str, Truth], runs: int, processes: int | None = None
                ) -> dict[tuple[str, int], list[dict[str, Any]]]:
    """All runs of every configuration and scenario, in a process pool.

    Returns
    -------
    dict
        (scenario name, config index) -> the :func:`run_one` dicts, by seed.
    """
    if runs < 1:
        raise ValueError(f"runs: must be >= 1, got {runs}")
    tasks = [(name, ci, seed) for name in truths for ci in range(len(CONFIGS))
             for seed in range(runs)]
    processes = processes or min(2, os.cpu_count() or 1)
    out: dict[tuple[str, int], list[dict[str, Any]]] = {}
    done = []
    with Progress(len(tasks), "study ekf: Monte Carlo") as progress:
        if processes > 1:
            with Pool(processes, initializer=_init_worker, initargs=(truths,)) as pool:
                for d in pool.imap_unordered(_task, tasks, chunksize=max(
                        1, len(tasks) // (8 * processes))):
                    done.append(d)
                    progress.advance(f"{d[0]} {CONFIGS[d[1]].label} seed {d[2]}")
        else:
            _init_worker(truths)
            for t in tasks:
                done.append(_task(t))
                progress.advance(f"{t[0]} {CONFIGS[t[1]].label} seed {t[2]}")
    for name, ci, _seed, res in sorted(done, key=lambda d: (d[0], d[1], d[2])):
        out.setdefault((name, ci), []).append(res)
    return out


# --------------------------------------------------------------------------- metrics

NEES_BAND_PROBABILITY = 0.99   # two-sided probability of the NEES band in the report


def nees_band(runs: int, dof: int = N_ERROR, probability: float = NEES_BAND_PROBABILITY
              ) -> tuple[float, float]:
    """Two-sided band of the NEES averaged over ``runs`` runs (Bar-Shalom 2001 §5.4.2)."""
    tail = 0.5 * (1.0 - probability)
    return (chi2_quantile(tail, dof * runs) / runs,
            chi2_quantile(1.0 - tail, dof * runs) / runs)


def summarise(truth: Truth, results: list[dict[str, Any]]) -> dict[str, Any]:
    """Metrics of one configuration on one scenario (module docstring for definitions)."""
    h = np.array([r["h_err"] for r in results])
    t = results[0]["t"]
    final = h[:, -1]
    e_final = np.array([r["e_final"] for r in results])
    cep = float(np.median(np.linalg.norm(e_final - e_final.mean(axis=0), axis=1)))
    nees = np.array([r["nees"] for r in results]).mean(axis=0)
    lo, hi = nees_band(len(results))
    to_10 = []
    for r in results:
        over = np.nonzero(r["h_err"] > FIXED_ERROR_M)[0]
        to_10.append(float(t[over[0]] - r["last_gps_s"]) if over.size else math.inf)
    sensors = list(results[0]["rejections"])
    nis_mean = {}
    for s in sensors:
        values = np.concatenate([r["nis"][s][1] for r in results])
        nis_mean[s] = float(values.mean() / AIDING_SENSORS[s].dim) if values.size else None
    pct = (float(np.median(final) / truth.distance_m * 100.0)
           if truth.distance_m >= 1.0 else None)
    return {
        "final_error_m_median": float(np.median(final)),
        "final_error_m_p95": float(np.percentile(final, 95)),
        "final_error_pct_distance": pct,
        "cep50_m": cep,
        "max_error_m_median": float(np.median(h.max(axis=1))),
        "time_to_10m_after_gps_s_median": _finite(float(np.median(to_10))),
        "nees_in_bounds_fraction": float(np.mean((nees >= lo) & (nees <= hi))),
        "nees_mean": float(nees.mean()),
        "nis_mean_per_dof": nis_mean,
        "rejections": {s: int(sum(r["rejections"][s] for r in results)) for s in sensors},
        "accepted": {s: int(sum(r["accepted"][s] for r in results)) for s in sensors},
        "divergence_events": int(sum(r["divergence"] for r in results)),
        "distance_m": truth.distance_m,
        "duration_s": float(t[-1]),
        "runs": len(results),
    }


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


# --------------------------------------------------------------------------- figures

def _grid() -> tuple[plt.Figure, np.ndarray]:
    fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True, sharey=True)
    return fig, axes


def _panel(ci: int, axes: np.ndarray) -> plt.Axes:
    config = CONFIGS[ci]
    col = list(SUITES).index(config.suite) if config.gps == "nominal" else 3
    ax = axes[["mems", "tactical"].index(config.imu), col]
    ax.set_title(config.label, fontsize=9)
    return ax


def plot_errors(truth: Truth, mc: dict[tuple[str, int], list[dict]], out: Path) -> Path:
    """Horizontal error against time: median, 95 % band and the filter's 1 sigma."""
    fig, axes = _grid()
    for ci in range(len(CONFIGS)):
        res = mc[(truth.name, ci)]
        t = res[0]["t"]
        h = np.array([r["h_err"] for r in res])
        sig = np.median([r["h_sigma"] for r in res], axis=0)
        ax = _panel(ci, axes)
        ax.fill_between(t, np.percentile(h, 2.5, axis=0), np.percentile(h, 97.5, axis=0),
                        alpha=0.3, label="95 % of runs")
        ax.plot(t, np.median(h, axis=0), label="median")
        ax.plot(t, sig, "--", label="filter 1 sigma (median)")
        ax.axvline(truth.submerged_s, color="k", lw=0.8, ls=":")
        ax.axhline(FIXED_ERROR_M, color="r", lw=0.6)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0, 0].legend(fontsize=8, loc="upper left")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    for ax in axes[:, 0]:
        ax.set_ylabel("horizontal error [m]")
    fig.suptitle(f"{truth.name}: horizontal error (dotted: GPS lost, red: 10 m), "
                 f"{len(res)} runs")
    fig.tight_layout()
    return save_figure(fig, out / f"error_{truth.name}.png", dpi=100)


def plot_nees(truth: Truth, mc: dict[tuple[str, int], list[dict]], out: Path) -> Path:
    """NEES averaged over the runs against its two-sided 99 % chi-square band."""
    fig, axes = _grid()
    for ci in range(len(CONFIGS)):
        res = mc[(truth.name, ci)]
        lo, hi = nees_band(len(res))
        ax = _panel(ci, axes)
        ax.plot(res[0]["t"], np.mean([r["nees"] for r in res], axis=0), lw=0.8)
        ax.axhline(lo, color="k", ls="--", lw=0.8)
        ax.axhline(hi, color="k", ls="--", lw=0.8)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    for ax in axes[:, 0]:
        ax.set_ylabel(f"mean NEES ({N_ERROR} dof)")
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"{truth.name}: NEES averaged over {len(res)} runs, "
                 f"{100 * NEES_BAND_PROBABILITY:g} % band dashed")
    fig.tight_layout()
    return save_figure(fig, out / f"nees_{truth.name}.png", dpi=100)


def plot_nis(truth: Truth, mc: dict[tuple[str, int], list[dict]], out: Path) -> Path:
    """NIS per degree of freedom per sensor, averaged over runs in 10 s bins."""
    fig, axes = plt.subplots(len(AIDING_SENSORS), 1, figsize=(10, 10), sharex=True)
    edges = np.arange(0.0, truth.states.shape[0] * truth.dt + 10.0, 10.0)
    for ax, sensor in zip(axes, AIDING_SENSORS, strict=True):
        dof = AIDING_SENSORS[sensor].dim
        band_drawn = False
        for ci, config in enumerate(CONFIGS):
            if sensor not in config.specs().suite:
                continue
            res = mc[(truth.name, ci)]
            t = np.concatenate([r["nis"][sensor][0] for r in res])
            v = np.concatenate([r["nis"][sensor][1] for r in res])
            if not t.size:
                continue
            idx = np.digitize(t, edges)
            bins = [k for k in np.unique(idx) if np.sum(idx == k) > 0]
            centres = [0.5 * (edges[k - 1] + edges[k]) for k in bins]
            means = [v[idx == k].mean() / dof for k in bins]
            ax.plot(centres, means, ".-", lw=0.8, label=config.label)
            if not band_drawn:
                counts = np.array([np.sum(idx == k) for k in bins])
                lo = [chi2_quantile(0.005, dof * c) / (dof * c) for c in counts]
                hi = [chi2_quantile(0.995, dof * c) / (dof * c) for c in counts]
                ax.fill_between(centres, lo, hi, color="k", alpha=0.12,
                                label="99 % band of the bin mean")
                band_drawn = True
        ax.set_ylabel(f"{sensor} NIS / dof")
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(f"{truth.name}: NIS per sensor (all measurements, accepted or not)")
    fig.tight_layout()
    return save_figure(fig, out / f"nis_{truth.name}.png", dpi=100)


# --------------------------------------------------------------------------- report

def _metres(v: float) -> str:
    """A distance for prose: 0.85, 12.3, 1,770."""
    return f"{v:.2f}" if v < 10 else f"{v:.1f}" if v < 100 else f"{v:,.0f}"


def _fmt(v: Any, nd: int = 2) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return f"{v:.{nd}f}" if abs(v) < 1e4 else f"{v:.3g}"
    return str(v)


# The configurations the conclusions compare (all in CONFIGS).
MEMS_IMU, TACTICAL_IMU = StudyConfig("imu", "mems"), StudyConfig("imu", "tactical")
MEMS_DC, TACTICAL_DC = (StudyConfig("imu+depth+compass", "mems"),
                        StudyConfig("imu+depth+compass", "tactical"))
MEMS_DVL, TACTICAL_DVL = (StudyConfig("imu+depth+compass+dvl", "mems"),
                          StudyConfig("imu+depth+compass+dvl", "tactical"))
MEMS_FLICKER = StudyConfig("imu+depth+compass+dvl", "mems", "flicker")
SAME_REL = 0.1            # two medians within 10 % of the larger are "the same" in the prose
IN_BAND_FRACTION = 0.9    # NEES inside its band this often counts as consistent (the tests')
RETURN_LEGS_UNDO = 0.5    # the survey's % of distance below this x the transit's: "undo most"


def _metric(report: dict[str, Any], config: StudyConfig, scenario: str, key: str) -> Any:
    return report["results"][config.label][scenario][key]


def _same(a: float, b: float) -> bool:
    """Whether two (non-negative) medians differ by at most ``SAME_REL`` of the larger."""
    return abs(a - b) <= SAME_REL * max(abs(a), abs(b))


def imu_alone_sentences(report: dict[str, Any]) -> list[str]:
    """The free-inertial findings: time to ``FIXED_ERROR_M`` and the station-keeping error
    with each IMU alone, and whether that bears out the thesis's finding."""
    lines = []
    for config, lead in ((MEMS_IMU, "IMU alone (Pixhawk-class `mems`)"),
                         (TACTICAL_IMU, "Tactical IMU alone")):
        t10 = _metric(report, config, "transit", "time_to_10m_after_gps_s_median")
        station = _metric(report, config, "station", "final_error_m_median")
        text = (f"{lead}: the horizontal error passes {FIXED_ERROR_M:g} m "
                + (f"{t10:.0f} s after the last GPS fix (median)" if t10 is not None
                   else "never within the run")
                + f" and the station keeping ends {_metres(station)} m off")
        if station > FIXED_ERROR_M:
            text += (" - the thesis's finding that the autopilot's IMU cannot hold position "
                     "without GPS, quantified." if config is MEMS_IMU else
                     " - not enough either (free-inertial error grows with the cube of time "
                     "through the gyro bias).")
        else:
            text += f", within {FIXED_ERROR_M:g} m."
        lines.append(text)
    return lines


def depth_compass_sentence(report: dict[str, Any]) -> str:
    """What depth and compass aiding leave of the horizontal drift on the transit."""
    e_mems = _metric(report, MEMS_DC, "transit", "final_error_m_median")
    e_tac = _metric(report, TACTICAL_DC, "transit", "final_error_m_median")
    verdict = ("Depth and compass do not stop the horizontal drift" if
               min(e_mems, e_tac) > FIXED_ERROR_M else
               "With depth and compass the horizontal error stays small")
    return (f"{verdict}: {_metres(e_mems)} m (`mems`) and {_metres(e_tac)} m (tactical) at "
            f"the end of the {TRANSIT_M:g} m transit.")


def dvl_sentence(report: dict[str, Any]) -> str:
    """The DVL-aided errors, whether the IMU grade matters, and the heading drift: the
    compass bias of the run's specs against the measured % of distance."""
    def get(config: StudyConfig, scenario: str, key: str = "final_error_m_median") -> Any:
        return _metric(report, config, scenario, key)

    transit_pct = get(MEMS_DVL, "transit", "final_error_pct_distance")
    survey_pct = get(MEMS_DVL, "survey", "final_error_pct_distance")
    bias_rad = report["sensors"]["compass"]["bias_rad"]
    bias_deg = math.degrees(bias_rad)
    text = (
        f"With the DVL it is an INS: `mems` ends the survey {_metres(get(MEMS_DVL, 'survey'))}"
        f" m off ({_fmt(survey_pct)} % of the {get(MEMS_DVL, 'survey', 'distance_m'):.0f} m "
        f"travelled), the station keeping {_metres(get(MEMS_DVL, 'station'))} m and the "
        f"transit {_metres(get(MEMS_DVL, 'transit'))} m ({_fmt(transit_pct)} %); the tactical "
        f"IMU gives {_metres(get(TACTICAL_DVL, 'survey'))} m and "
        f"{_metres(get(TACTICAL_DVL, 'transit'))} m. ")
    grade_matters = not all(_same(get(MEMS_DVL, s), get(TACTICAL_DVL, s))
                            for s in ("survey", "transit"))
    text += ("The IMU grade still changes these by more than "
             f"{100 * SAME_REL:.0f} %; the heading adds to them: " if grade_matters else
             "The heading, not the IMU grade, limits it: ")
    text += (f"a straight line drifts sideways at the heading error (the compass bias, "
             f"{bias_deg:g} deg 1 sigma here: tan({bias_deg:g} deg) = "
             f"{100 * math.tan(bias_rad):.1f} % of the distance at one sigma; "
             f"the transit measured {_fmt(transit_pct)} %)")
    if None not in (transit_pct, survey_pct):
        text += (", the lawnmower's return legs undo most of it."
                 if survey_pct < RETURN_LEGS_UNDO * transit_pct else
                 f", and the lawnmower's return legs do not undo it ({_fmt(survey_pct)} %).")
    else:
        text += "."
    return text


def flicker_sentence(report: dict[str, Any]) -> str:
    """GPS flicker at the surface: rejections, recoveries and the survey error compared
    with the clean GPS's."""
    def total(config: StudyConfig, key: str) -> int:
        return sum(_metric(report, config, s, key) for s in SCENARIOS)

    def gps_rejected(config: StudyConfig) -> int:
        return sum(_metric(report, config, s, "rejections")["gps"] for s in SCENARIOS)

    flick = _metric(report, MEMS_FLICKER, "survey", "final_error_m_median")
    clean = _metric(report, MEMS_DVL, "survey", "final_error_m_median")
    return (f"GPS flicker at the surface: {gps_rejected(MEMS_FLICKER)} GPS fixes rejected by "
            f"the NIS gate over all runs (against {gps_rejected(MEMS_DVL)} with a clean GPS), "
            f"{total(MEMS_FLICKER, 'divergence_events')} divergence recovery(ies); the survey "
            f"ends {_metres(flick)} m off, "
            + (f"as without flicker ({_metres(clean)} m)." if _same(flick, clean) else
               f"against {_metres(clean)} m without flicker."))


def consistency_sentence(report: dict[str, Any]) -> str:
    """NEES in its band with and without velocity aiding, and what that says."""
    def fraction(config: StudyConfig, scenario: str) -> float:
        return _metric(report, config, scenario, "nees_in_bounds_fraction")

    def bands(config: StudyConfig) -> str:
        return ", ".join(f"{100 * fraction(config, s):.0f} % ({s})" for s in SCENARIOS)

    dvl = (MEMS_DVL, TACTICAL_DVL)
    means = [_metric(report, c, s, "nees_mean") for c in dvl for s in SCENARIOS]
    consistent = min(fraction(c, s) for c in dvl for s in SCENARIOS) >= IN_BAND_FRACTION
    free = [fraction(c, s) for c in CONFIGS if "dvl" not in c.suite for s in SCENARIOS]
    text = (f"Consistency with the DVL: the run-averaged NEES is inside its "
            f"{100 * NEES_BAND_PROBABILITY:g} % band for "
            f"{bands(MEMS_DVL)} of the time with `mems` and {bands(TACTICAL_DVL)} with the "
            f"tactical IMU (mean {min(means):.1f}-{max(means):.1f} against {N_ERROR} degrees "
            "of freedom): " + ("consistent" if consistent else "not consistent")
            + f" (>= {100 * IN_BAND_FRACTION:.0f} % everywhere). Without velocity aiding it is "
            f"inside {100 * min(free):.0f}-{100 * max(free):.0f} % of the time")
    if max(free) < IN_BAND_FRACTION:
        text += (": the free-inertial errors grow far past the linearisation's validity and "
                 "the filter is optimistic, which is why the error figures show its own "
                 "sigma next to the actual error.")
    else:
        text += "."
    return text


def conclusions(report: dict[str, Any]) -> list[str]:
    """Plain-language findings, each decided by the numbers of ``report["results"]`` and
    the sensor figures of ``report["sensors"]``."""
    return [*imu_alone_sentences(report), depth_compass_sentence(report),
            dvl_sentence(report), flicker_sentence(report), consistency_sentence(report)]


def to_markdown(report: dict[str, Any]) -> str:
    """report.md."""
    s = report["settings"]
    out = ["# INS/EKF dead-reckoning study", "",
           f"Written by `wievle study ekf{' --quick' if s['quick'] else ''}` "
           f"({s['runs']} Monte Carlo runs per configuration, seeds 0..{s['runs'] - 1}, "
           f"{s['wall_s']:.0f} s on {s['processes']} processes).", "",
           "## Conclusions", ""]
    out += [f"- {line}" for line in report["conclusions"]]
    out += ["", "## Method", "",
            f"Truth: the closed-loop harness flies the `{PRESET}` vehicle with the `pid` cascade "
            f"on the true state (IMU sampled at {1 / s['dt']:.0f} Hz): {SURFACE_S:.0f} s at "
            f"{SURFACE_DEPTH_M} m (GPS available above {s['gps_max_depth_m']} m), dive to "
            f"{DEPTH_M} m, then the mission; current {list(CURRENT)} m/s NED. Each run draws "
            "all sensor errors and the initial alignment error from its seed and runs the "
            "EKF over that truth (see `docs/ekf.md`).", "",
            "| scenario | mission | duration [s] | distance [m] | GPS lost at [s] |",
            "|---|---|---|---|---|"]
    for name, info in report["scenarios"].items():
        out.append(f"| {name} | {info['description']} | {info['duration_s']:.0f} | "
                   f"{info['distance_m']:.1f} | {info['submerged_s']:.1f} |")
    for name in SCENARIOS:
        out += ["", f"## {name}", "",
                "| configuration | final error median [m] | p95 [m] | % of distance | "
                "CEP50 [m] | time to 10 m [s] | NEES in band | NEES mean | rejections |",
                "|---|---|---|---|---|---|---|---|---|"]
        for config in CONFIGS:
            m = report["results"][config.label][name]
            rej = ", ".join(f"{k} {v}" for k, v in m["rejections"].items())
            out.append(
                f"| {config.label} | {_fmt(m['final_error_m_median'])} | "
                f"{_fmt(m['final_error_m_p95'])} | {_fmt(m['final_error_pct_distance'])} | "
                f"{_fmt(m['cep50_m'])} | {_fmt(m['time_to_10m_after_gps_s_median'], 0)} | "
                f"{100 * m['nees_in_bounds_fraction']:.0f} % | {_fmt(m['nees_mean'], 1)} | "
                f"{rej} |")
        out += ["", f"![error](error_{name}.png)", "", f"![NEES](nees_{name}.png)", "",
                f"![NIS](nis_{name}.png)"]
    out += ["", "## Assumptions", ""] + [f"- {a}" for a in report["assumptions"]]
    out += ["", "## Sensors", "", "```json", json.dumps(report["sensors"], indent=2), "```"]
    return "\n".join(out) + "\n"


DVL_LONG_TERM_BIAS_M_S = 0.001   # Water Linked DVL-A50 docs: +-0.1 cm/s long-term (not simulated)


def assumptions(specs: SensorSpecs, underwater_s: float,
                tuning: FilterTuning = DEFAULT_TUNING) -> list[str]:
    """The assumptions behind the numbers, stated from the sensor specs and filter tuning.

    Parameters
    ----------
    specs : SensorSpecs
        The study's depth, DVL, compass and GPS figures (every configuration shares them).
    underwater_s : float
        Longest time a mission spends below the GPS depth [s] (bounds the DVL bias drift).
    tuning : FilterTuning
        The filter's initial alignment errors.

    Returns
    -------
    list of str
    """
    dvl, compass, gps = specs.dvl, specs.compass, specs.gps
    return [
        "Flat, non-rotating NED earth in both the plant and the filter: no earth rate (a real "
        "tactical gyro sees 15 deg/h), no transport rate, constant gravity.",
        "Positions are relative to the GPS datum: the GPS's slowly varying error (2.5 m CEP for "
        "a u-blox M8) would offset the whole solution equally and is not simulated; the "
        f"fix-to-fix scatter is white, {gps.noise_m:g} m per axis.",
        f"DVL aligned with the body, at the centre, scale factor calibrated, white noise "
        f"{100 * dvl.noise_m_s:g} cm/s per axis and {100 * dvl.dropout_prob:g} % dropouts; its "
        f"+-{1e3 * DVL_LONG_TERM_BIAS_M_S:g} mm/s long-term bias is not simulated (at most "
        f"{DVL_LONG_TERM_BIAS_M_S * underwater_s:.2f} m over the {underwater_s / 60:.0f} min "
        f"under water). Flat seabed at {specs.seabed_depth_m:g} m.",
        f"Compass: white noise {math.degrees(compass.noise_rad):g} deg plus a constant bias "
        f"{math.degrees(compass.bias_rad):g} deg (1 sigma) per run; the filter carries the bias "
        "as a state, unobservable underwater, so its heading uncertainty stays honest.",
        "IMU biases: turn-on bias plus a random walk reaching the bias instability after its "
        "correlation time; the filter's bias model is the simulator's, so the NEES measures the "
        "filter's arithmetic and linearisation, not a model mismatch.",
        f"Initial alignment at the surface: horizontal position from the GPS noise "
        f"({gps.noise_m:g} m), depth {100 * tuning.position_z_sigma_m:g} cm, velocity "
        f"{100 * tuning.velocity_sigma_m_s:g} cm/s, roll/pitch "
        f"{math.degrees(tuning.tilt_sigma_rad):g} deg, yaw "
        f"{math.degrees(tuning.yaw_sigma_rad):g} deg (1 sigma); errors drawn from that P0.",
        "The truth is a closed-loop flight on the true state; the estimate is not fed back to "
        "the controller in the study (that is the harness's `estimator = \"ekf\"` mode, tested "
        "separately).",
    ]


def write_report(out_dir: Path, runs: int | None = None, quick: bool = False,
                 processes: int | None = None) -> list[Path]:
    """Run the study and write report.md, report.json and the figures.

    Parameters
    ----------
    out_dir : Path
    runs : int, optional
        Monte Carlo runs per configuration (default 20, 4 with ``quick``).
    quick : bool
        3 min station keeping and survey instead of 10 min, 4 runs.
    processes : int, optional
        Worker processes (default: min(2, CPUs)).

    Returns
    -------
    list of Path
    """
    runs = runs if runs is not None else (QUICK_RUNS if quick else DEFAULT_RUNS)
    if runs < 2:
        raise ValueError(f"runs: need >= 2 runs for the statistics, got {runs}")
    tic = time.perf_counter()
    truths = {name: truth_trajectory(name, quick) for name in SCENARIOS}
    processes = processes or min(2, os.cpu_count() or 1)
    mc = monte_carlo(truths, runs, processes)
    specs = SensorSpecs.preset()
    underwater_s = max((tr.states.shape[0] - 1) * tr.dt - tr.submerged_s
                       for tr in truths.values())
    report: dict[str, Any] = {
        "settings": {"runs": runs, "quick": quick, "processes": processes, "seeds": [0, runs - 1],
                     "dt": truths["station"].dt, "log_hz": 1.0 / (LOG_EVERY * truths["station"].dt),
                     "gps_max_depth_m": GPS_CONDITIONS["nominal"].max_depth_m,
                     "nees_band_99": list(nees_band(runs))},
        "scenarios": {name: {"description": truth_scenario(name, quick).description,
                             "duration_s": float((tr.states.shape[0] - 1) * tr.dt),
                             "distance_m": tr.distance_m, "submerged_s": tr.submerged_s}
                      for name, tr in truths.items()},
        "results": {config.label: {name: summarise(truths[name], mc[(name, ci)])
                                   for name in SCENARIOS}
                    for ci, config in enumerate(CONFIGS)},
        "assumptions": assumptions(specs, underwater_s),
        "sensors": {"imu": {c.imu: asdict(c.specs().imu) for c in CONFIGS},
                    **{s.name: asdict(s) for s in specs.aiding},
                    "gps": {g: asdict(spec) for g, spec in GPS_CONDITIONS.items()}},
    }
    report["conclusions"] = conclusions(report)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for truth in truths.values():
        paths += [plot_errors(truth, mc, out), plot_nees(truth, mc, out),
                  plot_nis(truth, mc, out)]
    report["settings"]["wall_s"] = time.perf_counter() - tic
    paths.append(atomic_write_text(out / "report.json",
                                   json.dumps(with_version(report), indent=2) + "\n"))
    paths.append(atomic_write_text(out / "report.md", to_markdown(report)))
    return paths


def index_headlines(folder: Path) -> list[str]:
    """The report's lines in ``results/index.md``, from its report.json: runs and wall
    time, and per mission the best and worst configuration's median final error (with the
    best one's share of the distance and its NEES consistency)."""
    data = load_json(folder / "report.json")
    s, res = data["settings"], data["results"]
    lines = [f"- {s['runs']} Monte Carlo runs per configuration, {len(res)} configurations, "
             f"{format_duration(s['wall_s'])} on {s['processes']} processes."]
    for mission in data["scenarios"]:
        ranked = sorted((m[mission]["final_error_m_median"], label, m[mission])
                        for label, m in res.items())
        best, label, m = ranked[0]
        share = m.get("final_error_pct_distance")
        of = f" ({share:.2g} % of {m['distance_m']:.0f} m)" if share is not None else ""
        lines.append(f"- {mission}: median final error {prose_number(best)} m{of} with "
                     f"`{label}`, NEES in its 99 % band "
                     f"{percent(m['nees_in_bounds_fraction'])} of the time; worst "
                     f"{prose_number(ranked[-1][0])} m (`{ranked[-1][1]}`).")
    return lines


INDEX_SUMMARY = ReportSummary("ekf", index_headlines)


# --------------------------------------------------------------------------- bench

def _percentiles_us(samples: Sequence[float]) -> dict[str, float]:
    a = np.asarray(samples) * 1e6
    return {"median_us": float(np.median(a)), "p10_us": float(np.percentile(a, 10)),
            "p90_us": float(np.percentile(a, 90)), "p99_us": float(np.percentile(a, 99))}


def bench(runs: int = 4, processes: int | None = None) -> dict[str, Any]:
    """Time the filter and the Monte Carlo throughput on this machine.

    - ``predict_imu``: strapdown mechanisation per IMU sample;
    - ``predict_covariance``: Phi, Q and filterpy ``predict`` per filter epoch;
    - ``update``: gating + filterpy ``update`` + injection per epoch (depth, compass, DVL);
    - ``runs_per_minute``: complete Monte Carlo runs (sensors + EKF) of the default
      study's 10 min survey with the ``mems`` DVL suite, on 1 and on ``processes``
      processes.

    Parameters
    ----------
    runs : int
        Runs per throughput measurement.
    processes : int, optional
        Default min(2, CPUs).

    Returns
    -------
    dict
    """
    if runs < 1:
        raise ValueError(f"runs: must be >= 1, got {runs}")
    truth = truth_trajectory("survey")
    config = StudyConfig("imu+depth+compass+dvl", "mems")
    specs = config.specs()
    rig = SensorRig(specs, truth.dt, 0, truth.g)
    batch = rig.sample(truth.states, 0)
    ekf = InsEkf(specs, NavState.from_state12(truth.states[0]), truth.dt, truth.g)
    events: dict[int, dict[str, np.ndarray]] = {}
    for name, (idx, values) in batch.aiding.items():
        for k, value in zip(idx.tolist(), values, strict=True):
            events.setdefault(k, {})[name] = value
    dtheta, dvel = batch.dtheta.tolist(), batch.dvel.tolist()
    t_imu, t_cov, t_upd = [], [], []
    clock = time.perf_counter
    for k in range(len(dtheta)):
        tic = clock()
        ekf.propagate(dtheta[k], dvel[k])
        t_imu.append(clock() - tic)
        obs = events.get(k + 1)
        if obs is not None:
            tic = clock()
            ekf.P  # noqa: B018 - propagates the covariance to now (timed separately)
            t_cov.append(clock() - tic)
            tic = clock()
            ekf.correct((k + 1) * truth.dt, obs)
            t_upd.append(clock() - tic)
    processes = processes or min(2, os.cpu_count() or 1)
    throughput = {}
    for p in sorted({1, processes}):
        tic = clock()
        monte = _throughput(truth, config, runs * p, p)
        throughput[f"{p}_process"] = {"runs": monte, "wall_s": clock() - tic,
                                      "runs_per_minute": monte / (clock() - tic) * 60.0}
    return {
        "scenario": f"survey, {(truth.states.shape[0] - 1) * truth.dt:.0f} s at "
                    f"{1 / truth.dt:.0f} Hz, {config.label}",
        "predict_imu": _percentiles_us(t_imu),
        "predict_covariance": _percentiles_us(t_cov),
        "update": _percentiles_us(t_upd),
        "epochs": len(t_upd),
        "imu_samples": len(t_imu),
        "monte_carlo": throughput,
    }


def _throughput(truth: Truth, config: StudyConfig, runs: int, processes: int) -> int:
    ci = CONFIGS.index(config)
    tasks = [(truth.name, ci, seed) for seed in range(runs)]
    if processes > 1:
        with Pool(processes, initializer=_init_worker, initargs=({truth.name: truth},)) as pool:
            pool.map(_task, tasks, chunksize=1)
    else:
        _init_worker({truth.name: truth})
        for task in tasks:
            _task(task)
    return runs


def run_bench(runs: int, json_path: str | None = None) -> dict:
    """``wievle bench ekf``: :func:`bench`, printed (medians with p10, p90, p99) and
    optionally written as JSON."""
    report = bench(runs)
    print(f"bench ekf: {report['scenario']}")
    for key, label in (("predict_imu", "predict (mechanisation) per IMU sample"),
                       ("predict_covariance", "predict (Phi, Q, P) per filter epoch"),
                       ("update", "update (gate, filterpy, inject) per epoch")):
        r = report[key]
        print(f"  {label:42s} median {r['median_us']:.1f} us, p10 {r['p10_us']:.1f}, "
              f"p90 {r['p90_us']:.1f}, p99 {r['p99_us']:.1f}")
    for name, r in report["monte_carlo"].items():
        print(f"  Monte Carlo, {name.replace('_', ' ')}: {r['runs_per_minute']:.1f} runs/min "
              f"({r['runs']} runs in {r['wall_s']:.1f} s)")
    if json_path:
        atomic_write_text(Path(json_path), json.dumps(with_version(report), indent=2) + "\n")
    return report
