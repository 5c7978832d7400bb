"""``wievle identify``: fit preset parameters to logs and write the report.

Writes ``DIR/fitted.toml`` (the preset with the estimates, a complete parameter file that
``load_params`` accepts), ``DIR/report.json`` (``estimates`` {NAME: value, ci95_low,
ci95_high}, ``unidentifiable``, ``directions``, ``correlation``, ``validation_rms``),
``DIR/report.md`` and, with ``--validate``, ``DIR/validation.png`` (free-run replay of the
fitted and the preset model against the validation log).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from wievle_ocp.atomic import atomic_directory, atomic_write_text  # noqa: E402
from wievle_ocp.estimation.sensors import IMU_PRESETS, SensorSpecs  # noqa: E402
from wievle_ocp.identification.estimate import (  # noqa: E402
    Z95,
    Estimate,
    IdentifySettings,
    identify,
    replay,
)
from wievle_ocp.identification.excite import add_parser as add_excite_parser  # noqa: E402
from wievle_ocp.identification.flight_log import CHANNELS, FlightLog  # noqa: E402
from wievle_ocp.identification.logs import (  # noqa: E402
    MeasurementNoise,
    add_noise,
    read_log,
    sample_rate_hz,
    thinned,
)
from wievle_ocp.identification.model import parse_fit, with_values  # noqa: E402
from wievle_ocp.models.params import VehicleParams, load_params  # noqa: E402
from wievle_ocp.plots import save_figure  # noqa: E402
from wievle_ocp.provenance import with_version  # noqa: E402
from wievle_ocp.toml_text import toml_value  # noqa: E402

_SECTIONS = ("hull", "mass", "hydrostatics", "drag", "thrusters")


def params_toml(params: VehicleParams, header: str) -> str:
    """A complete parameter TOML of ``params`` (every key, as ``load_params`` reads it)."""
    lines = [f"# {line}" for line in header.splitlines()]
    lines += [f"name = {toml_value(params.name)}",
              f"description = {toml_value(params.description)}"]
    for section in _SECTIONS:
        table = getattr(params, section)
        lines += ["", f"[{section}]"]
        lines += [f"{f.name} = {toml_value(getattr(table, f.name))}" for f in fields(table)]
    return "\n".join(lines) + "\n"


def rms_by_channel(pred: np.ndarray, logged: np.ndarray) -> dict[str, float]:
    """RMS of predicted - logged per channel over the samples both have (SI)."""
    out = {}
    for c, name in enumerate(CHANNELS):
        ok = np.isfinite(pred[:, c]) & np.isfinite(logged[:, c])
        out[name] = float(np.sqrt(np.mean((pred[ok, c] - logged[ok, c]) ** 2))) if ok.any() \
            else float("nan")
    return out


def report_dict(est: Estimate, validation: dict[str, dict[str, float]] | None,
                logs: list[FlightLog]) -> dict[str, Any]:
    """The content of report.json."""
    s = est.sigma
    return {
        "estimates": {p.name: {"value": float(v), "ci95_low": float(v - Z95 * si),
                               "ci95_high": float(v + Z95 * si), "sigma": float(si),
                               "preset": p.initial}
                      for p, v, si in zip(est.fit, est.value, s, strict=True)},
        "unidentifiable": list(est.unidentifiable),
        "directions": list(est.directions),
        "correlation": {"names": [p.name for p in est.fit],
                        "matrix": np.round(est.correlation, 4).tolist()},
        "validation_rms": None if validation is None else validation["fitted"],
        "validation_rms_preset": None if validation is None else validation["preset"],
        "noise_ratio": est.cost / max(est.n_residuals, 1),
        "solver_status": est.solver_status,
        "logs": [{"file": log.source, "samples": len(log.t), "reordered": log.reordered,
                  "duplicates": log.duplicates} for log in logs],
        "segments": est.segments,
    }


def report_md(rep: dict[str, Any]) -> str:
    """report.md from the numbers of report.json."""
    lines = ["# Identification", "",
             f"Solver: {rep['solver_status']}; {rep['segments']} log segment(s); weighted "
             f"residual per measurement {rep['noise_ratio']:.3f} (1 when the model and the "
             "noise model fit the data).", "",
             "| parameter | preset | estimate | 95 % interval |", "|---|---|---|---|"]
    for name, e in rep["estimates"].items():
        lines.append(f"| `{name}` | {e['preset']:.6g} | {e['value']:.6g} | "
                     f"[{e['ci95_low']:.6g}, {e['ci95_high']:.6g}] |")
    lines.append("")
    if rep["unidentifiable"]:
        lines.append("Not identifiable from these logs (near-singular directions of the "
                     "Fisher information): " + ", ".join(f"`{n}`" for n in rep["unidentifiable"])
                     + ".")
        for d in rep["directions"]:
            comps = ", ".join(f"{w:+.2f} `{n}`" for n, w in d["components"].items())
            lines.append(f"- direction {comps}: relative 1-sigma {d['rel_sigma']:.3g}")
    else:
        lines.append("Every fitted parameter is identifiable from these logs.")
    if rep["validation_rms"] is not None:
        lines += ["", "## Validation replay (free run on a log not used for fitting)", "",
                  "| channel | RMS fitted | RMS preset |", "|---|---|---|"]
        for ch, v in rep["validation_rms"].items():
            lines.append(f"| {ch} | {v:.4g} | {rep['validation_rms_preset'][ch]:.4g} |")
        lines += ["", "SI units (m, rad, m/s, rad/s). See validation.png."]
    return "\n".join(lines) + "\n"


def plot_validation(path: Path, log: FlightLog, pred_fit: np.ndarray,
                    pred_preset: np.ndarray, rms: dict[str, float]) -> Path:
    """Predicted (fitted, preset) vs logged, one panel per channel, RMS in the titles."""
    fig, axes = plt.subplots(5, 2, figsize=(11, 12), sharex=True)
    for c, (ax, name) in enumerate(zip(axes.T.ravel(), CHANNELS, strict=True)):
        ax.plot(log.t, log.y[:, c], ".", ms=1.5, color="0.5", label="logged")
        ax.plot(log.t, pred_fit[:, c], lw=1.2, label="fitted")
        ax.plot(log.t, pred_preset[:, c], lw=1.0, ls="--", label="preset")
        ax.set_title(f"{name}: RMS fitted {rms[name]:.3g}", fontsize=9)
    axes[0, 0].legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.tight_layout()
    return save_figure(fig, path)


def run(args: argparse.Namespace) -> int:
    """The ``wievle identify`` command."""
    params = load_params(args.preset)
    names = [n for item in args.fit for n in item.split(",") if n.strip()]
    fit = parse_fit(params, names)
    specs = SensorSpecs.preset(args.imu)

    def load(path: str, offset: int) -> tuple[FlightLog, np.ndarray]:
        log = read_log(path, params, args.source, args.sysid, args.motors)
        noise = MeasurementNoise.from_specs(specs, sample_rate_hz(log))
        if args.log_rate is not None:   # the same streams sampled slower: same noise each
            log = thinned(log, args.log_rate)
        if args.add_noise is not None:
            log = add_noise(log, noise, args.add_noise + offset)
        return log, np.asarray(noise.sigma)

    loaded = [load(p, i) for i, p in enumerate(args.logs)]
    logs = [lg for lg, _ in loaded]
    est = identify(logs, [s for _, s in loaded], params, fit,
                   IdentifySettings(steps_per_interval=args.interval_steps))
    fitted = with_values(params, fit, est.value)
    out = Path(args.out)
    validation = None
    if args.validate:
        vlog, _ = load(args.validate, len(args.logs))
        pred_fit, pred_pre = replay(vlog, fitted), replay(vlog, params)
        validation = {"fitted": rms_by_channel(pred_fit, vlog.y),
                      "preset": rms_by_channel(pred_pre, vlog.y)}
    rep = report_dict(est, validation, logs)
    rep["settings"] = {"preset": args.preset, "source": args.source, "imu": args.imu,
                       "motors": args.motors, "log_rate_hz": args.log_rate,
                       "add_noise": args.add_noise,
                       **asdict(IdentifySettings(steps_per_interval=args.interval_steps))}
    header = (f"Fitted by wievle identify from {', '.join(args.logs)} on preset "
              f"{args.preset}:\n" + "\n".join(
                  f"{p.name} = {v:.6g} (preset {p.initial:.6g})"
                  for p, v in zip(fit, est.value, strict=True)))
    with atomic_directory(out) as stage:   # the folder is this run's whole, or the last one's
        atomic_write_text(stage / "report.json", json.dumps(with_version(rep), indent=2) + "\n")
        atomic_write_text(stage / "report.md", report_md(rep))
        atomic_write_text(stage / "fitted.toml", params_toml(fitted, header))
        if validation is not None:
            plot_validation(stage / "validation.png", vlog, pred_fit, pred_pre,
                            validation["fitted"])
    for name, e in rep["estimates"].items():
        print(f"{name:40s} {e['value']:.6g}  95% [{e['ci95_low']:.6g}, {e['ci95_high']:.6g}]")
    print(f"unidentifiable: {', '.join(est.unidentifiable) or 'none'}")
    print(f"wrote {out}/ (fitted.toml, report.json, report.md"
          f"{', validation.png' if validation else ''})")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle identify`` and ``wievle excite`` (:mod:`wievle_ocp.identification.excite`)
    on the CLI's subparsers."""
    add_excite_parser(sub)
    p = sub.add_parser("identify", help="fit preset parameters to flight logs")
    p.add_argument("logs", nargs="+", metavar="LOG",
                   help="timeseries.csv / timeseries.npz (wievle sim), or a vehicle's "
                   "ArduSub .tlog / DataFlash .BIN")
    p.add_argument("--preset", required=True, help="preset name or parameter TOML to fit")
    p.add_argument("--fit", nargs="+", required=True, metavar="NAME",
                   help="parameters by TOML path (drag.force_coefficient, mass.added_mass_kg, "
                   "mass.cg_m[2], ...); a vector without [i] gives one estimate per component")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--validate", metavar="LOG", help="log for the validation replay")
    p.add_argument("--source", choices=["truth", "estimate"], default="truth",
                   help="CSV/NPZ channels: the true-state columns or the EKF's *_hat "
                   "(default truth)")
    p.add_argument("--imu", choices=sorted(IMU_PRESETS), default="mems",
                   help="IMU whose gyro noise weighs the rates (default mems)")
    p.add_argument("--motors", nargs="+", type=int, metavar="N",
                   help=".tlog/.BIN: the log's motors (SERVOn_FUNCTION = 32 + N) driving "
                   "the preset's thrusters 1..4, e.g. --motors 1 2 3 4 (default: motors "
                   "1..4 when the log has exactly four)")
    p.add_argument("--sysid", type=int, help=".tlog: the vehicle's MAVLink system id (a "
                   "log with several submarines)")
    p.add_argument("--add-noise", type=int, metavar="SEED",
                   help="add the sensors' white noise (seeded) to noise-free simulated logs")
    p.add_argument("--log-rate", type=float, metavar="HZ",
                   help="thin every log to this rate before fitting (what a vehicle "
                   "logging at HZ would record; each sample keeps its noise)")
    p.add_argument("--interval-steps", type=int, default=IdentifySettings.steps_per_interval,
                   help="log samples per shooting interval (default %(default)s)")
    p.set_defaults(func=run)
