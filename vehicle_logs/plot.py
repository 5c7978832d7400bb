"""``wievle log plot``: a log's channels on one time axis (PNGs) and as ``timeseries.csv``.

The time axis is the attitude stream's instants (autopilot time, shifted to start at 0),
the channels on it as :func:`~wievle_ocp.vehicle_logs.samples.on_attitude_grid` puts them
(within their own sample interval, NaN beyond; the PWM held as the ESC holds it).

``timeseries.csv`` has the columns ``wievle sim`` writes for the same quantities
(``wievle_ocp.results.SimResult.columns``): ``t_s``, the 6-DOF state
``x, y, z, phi, theta, psi, u, v, w, p, q, r`` (x, y the EKF's where logged, else NaN; ``z``
from the pressure), then ``pwm_k`` [us] and ``T_act_k``
[N] for each motor k. A log has no controller reference or command, so the ``ref_k`` and
``T_cmd_k`` columns of a simulated run are absent. ``T_act_k`` is the steady thrust the
PWM stands for on the preset's thruster curve (the output layer,
:func:`wievle_ocp.models.output_layer.thrust_curve`), without the thrusters' lag.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

from wievle_ocp.models.dynamics import STATE_NAMES_6DOF
from wievle_ocp.models.output_layer import ThrustCurve
from wievle_ocp.vehicle_logs.log import VehicleLog
from wievle_ocp.vehicle_logs.samples import on_attitude_grid


def columns(log: VehicleLog, curve: ThrustCurve) -> dict[str, np.ndarray]:
    """The ``timeseries.csv`` columns of a log (module docstring), on the attitude grid
    (:func:`~wievle_ocp.vehicle_logs.samples.on_attitude_grid`, which raises
    :class:`~wievle_ocp.vehicle_logs.errors.LogError` without one)."""
    s = on_attitude_grid(log)
    cols = {"t_s": s.t - s.t[0]}
    cols.update({name: s.state[:, i] for i, name in enumerate(STATE_NAMES_6DOF)})
    thrust = np.where(np.isnan(s.pwm), np.nan, curve.thrust(np.nan_to_num(s.pwm)))
    for k in range(s.pwm.shape[1]):
        cols[f"pwm_{k + 1}"] = s.pwm[:, k]
    for k in range(s.pwm.shape[1]):
        cols[f"T_act_{k + 1}"] = thrust[:, k]
    return cols


def write_plots(log: VehicleLog, curve: ThrustCurve, out: Path) -> list[Path]:
    """Write ``timeseries.csv`` and the PNGs (depth, attitude, rates, body velocity where
    logged, PWM, thrust) into ``out``; return the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = columns(log, curve)
    out.mkdir(parents=True, exist_ok=True)
    written = [_write_csv(out / "timeseries.csv", cols)]
    t = cols["t_s"]
    motors = sorted(int(k.split("_")[1]) for k in cols if k.startswith("pwm_"))
    panels = [("depth", "depth [m]", {"z (pressure)": cols["z"]}),
              ("attitude", "angle [deg]", {k: np.degrees(cols[k]) for k in ("phi", "theta",
                                                                             "psi")}),
              ("rates", "rate [deg/s]", {k: np.degrees(cols[k]) for k in ("p", "q", "r")}),
              ("velocity", "body velocity [m/s]", {k: cols[k] for k in ("u", "v", "w")}),
              ("pwm", "PWM [us]", {f"motor {k}": cols[f"pwm_{k}"] for k in motors}),
              ("thrust", "thrust [N] (thruster curve)",
               {f"motor {k}": cols[f"T_act_{k}"] for k in motors})]
    own = log.channels.ardusub_depth
    if own is not None:
        panels[0][2]["ArduSub's estimate"] = own.at(log.channels.attitude.t)[:, 0]
    for name, label, lines in panels:
        if not any(np.isfinite(v).any() for v in lines.values()):
            continue  # not logged (body velocity without a position estimate)
        fig, ax = plt.subplots(figsize=(9, 3.2))
        for key, values in lines.items():
            ax.plot(t, values, label=key, lw=0.9)
        ax.set_xlabel(f"time [s] from autopilot time {log.channels.attitude.t[0]:.1f} s")
        ax.set_ylabel(label)
        if name == "depth":
            ax.invert_yaxis()
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4, loc="best")
        ax.set_title(f"{Path(log.path).name}: {log.firmware}, {log.frame}", fontsize=9)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written


def _write_csv(path: Path, cols: dict[str, np.ndarray]) -> Path:
    """The CSV as ``wievle sim`` writes it (header line, ``%.9g``), complete or absent."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    with os.fdopen(fd, "wb") as f:
        np.savetxt(f, np.column_stack(list(cols.values())), delimiter=",",
                   header=",".join(cols), comments="", fmt="%.9g")
    os.replace(tmp, path)
    return path
