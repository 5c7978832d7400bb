"""Performance metrics shared by every controller (``metrics.json``).

Definitions (all measured after the last reference change, ``t_ref``):

- ``rise_time_s``: time for the response to go from 10 % to 90 % of the step. Pose: the
  distance to the target falling from 90 % to 10 % of its value at ``t_ref``. Velocity: the
  commanded axes' velocity (the slowest axis).
- ``settling_time_s``: time after ``t_ref`` from which the error stays within 2 % of the
  step size (pose: of the initial distance; velocity: of the commanded value).
- ``overshoot_pct``: pose: largest excursion past the target along the approach direction;
  velocity: largest excursion past the command; both in % of the step.
- ``steady_state_error_pct``: velocity references only: mean |error| over the last 10 % of
  the run in % of the command (worst axis).
- ``final_position_error_m``, ``final_yaw_error_deg``: at the end (pose references).
- ``iae``: integral of the absolute error (pose: distance [m s]; velocity: sum over the
  commanded axes [m, rad]).
- ``energy_j``: ideal (momentum-theory, bollard) propulsive energy,
  sum_i int |T_i|^1.5 / sqrt(2 rho A_disk) dt with the T200's 76 mm propeller disk: a lower
  bound on the electrical energy, comparable between controllers.
- ``saturation_fraction``: fraction of control steps with any thruster command at or beyond
  a limit (1e-6 N).
- ``max_depth_deviation_m``: pose: largest |z - z_ref| after the depth first came within
  5 cm of its target; velocity with w = 0 and thrust references: largest |z - z(0)|.
- ``crabbing_deg``: pose references with a horizontal move: the yaw change [deg] already
  made while the horizontal distance to the target is still above 50 % of its value at
  ``t_ref`` (thesis ch. IV D "crabbing": turning while translating). 0 means the vehicle
  translated without turning first; the full commanded turn means it turned first.
- ``yaw_travel_deg``: pose references: largest |psi(t) - psi(t_ref)| [deg] on the
  unwrapped yaw, i.e. how far the vehicle turned (20 for 170 -> -170 deg the short way,
  340 the long way).
- ``thrust_min_n``, ``thrust_max_n``: extremes of the controller's commands [N].
- ``controller_ms_median``, ``controller_ms_p95``: wall time per controller call [ms].
- ``compute_delay_ms_median``, ``compute_delay_ms_p95``: time from a measurement to its
  command reaching the plant [ms] (:mod:`wievle_ocp.compute`; 0 without a compute model);
  ``compute_overruns``: commands whose computation overran the budget (the fallback
  acted); ``invalid_commands``: commands replaced by the safe command (hover trim, zero
  thrust at the surface), ``invalid_command_reasons`` per reason (a non-finite estimate, a
  non-finite command, a command outside [T_REV, T_FWD] x the health the controller knows).
- ``controller_model``: the preset the controller designed with, when not the plant's.
- ``controller_status_counts``: how often each ``last_status`` occurred (MPCs: "ok", "rt",
  "maxiter", "fallback-shifted", "fallback-hover"); ``solver_fallbacks``: the fallbacks.
- ``min_wall_clearance_m``: closest hull-to-wall distance over the run (null without walls);
  ``max_wall_violation_m``: how far the hull went into a wall (0 if never);
  ``time_in_wall_s``: how long the hull was in a wall (a start inside one counts).

A run's ``metrics.json`` (:func:`run_metrics`) adds a section per part the run had: with an
estimator, ``"estimator"`` (:func:`estimator_metrics`); with a failsafe or a seabed guard,
``"failsafe"`` (:func:`failsafe_metrics`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from wievle_ocp.estimator import NavSimResult, thrust_rate
from wievle_ocp.failsafe import SafetyResult
from wievle_ocp.models.rotations import wrap_angle
from wievle_ocp.results import SimResult

T200_DISK_AREA_M2 = np.pi * 0.038**2
_VEL_COLUMNS = (6, 7, 8, 11)  # u, v, w, r in the 6-DOF state


def _integrate(y: np.ndarray, t: np.ndarray) -> float:
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def _rise_time(t: np.ndarray, progress: np.ndarray) -> float | None:
    """10-90 % rise time [s] of a normalised response (0 -> 1); None if it never rose."""
    above10 = np.nonzero(progress >= 0.1)[0]
    above90 = np.nonzero(progress >= 0.9)[0]
    return float(t[above90[0]] - t[above10[0]]) if above90.size and above10.size else None


def _settling_time(t: np.ndarray, error_fraction: np.ndarray) -> float | None:
    """Time [s] from t[0] after which the error stays within 2 % (``error_fraction``: the
    error over the step's scale); None if it is still outside at the end."""
    outside = np.nonzero(error_fraction > 0.02)[0]
    if outside.size == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return None
    return float(t[outside[-1] + 1] - t[0])


def _last_step(result: SimResult) -> int:
    """Index of the first sample after the last reference change (0 without one)."""
    changes = np.nonzero(np.any(np.diff(result.reference, axis=0) != 0.0, axis=1))[0]
    return int(changes[-1] + 1) if changes.size else 0


# --------------------------------------------------------------------------- metrics
# Each function below takes the run and returns some of its metrics; compute_metrics merges
# them in order. A new metric is one more function in METRICS.

def identity_metrics(result: SimResult) -> dict[str, Any]:
    """What the run was: scenario, controller, preset, reference kind."""
    return {"scenario": result.scenario, "controller": result.controller,
            "preset": result.preset, "reference_kind": result.reference_kind}


def response_metrics(result: SimResult) -> dict[str, Any]:
    """Step-response metrics after the last reference change (module docstring), by kind."""
    out: dict[str, Any] = dict.fromkeys(
        ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_pct",
         "final_position_error_m", "final_yaw_error_deg", "iae", "max_depth_deviation_m",
         "crabbing_deg", "yaw_travel_deg"))
    if result.reference_kind == "pose":
        out.update(pose_metrics(result))
    elif result.reference_kind == "velocity":
        out.update(velocity_metrics(result))
    else:
        out["max_depth_deviation_m"] = float(np.abs(result.x[:, 2] - result.x[0, 2]).max())
    return out


def pose_metrics(result: SimResult) -> dict[str, Any]:
    """Pose references: rise, settling, overshoot, final errors, IAE, depth deviation,
    crabbing and yaw travel."""
    t, x, ref = result.t, result.x, result.reference
    k0 = _last_step(result)
    ts, xs, rs = t[k0:], x[k0:], ref[k0:]
    out: dict[str, Any] = {}
    err = xs[:, 0:3] - rs[:, 0:3]
    dist = np.linalg.norm(err, axis=1)
    d0 = dist[0]
    if d0 > 1e-9:
        out["rise_time_s"] = _rise_time(ts - ts[0], 1.0 - dist / d0)
        out["settling_time_s"] = _settling_time(ts - ts[0], dist / d0)
        approach = -err[0] / d0
        out["overshoot_pct"] = float(max(0.0, (err @ approach).max()) / d0 * 100.0)
    yaw_err = wrap_angle(xs[:, 5] - rs[:, 3])
    out["final_position_error_m"] = float(dist[-1])
    out["final_yaw_error_deg"] = float(np.degrees(abs(yaw_err[-1])))
    out["iae"] = _integrate(dist, ts)
    depth_err = np.abs(x[:, 2] - ref[:, 2])
    acquired = np.nonzero(depth_err <= 0.05)[0]
    out["max_depth_deviation_m"] = (float(depth_err[acquired[0]:].max())
                                    if acquired.size else float(depth_err.max()))
    yaw_change = np.degrees(np.unwrap(xs[:, 5]) - xs[0, 5])
    out["yaw_travel_deg"] = float(np.abs(yaw_change).max())
    horizontal = np.linalg.norm(err[:, 0:2], axis=1)
    if horizontal[0] > 1e-9:
        halfway = np.nonzero(horizontal <= 0.5 * horizontal[0])[0]
        before = yaw_change[:halfway[0]] if halfway.size else yaw_change
        out["crabbing_deg"] = float(np.abs(before).max())
    return out


def velocity_metrics(result: SimResult) -> dict[str, Any]:
    """Velocity references, per commanded axis and worst over them: rise time and overshoot
    in % of the step, settling within 2 % and steady-state error in % of the command, IAE,
    depth deviation when no heave is commanded."""
    t, x, ref = result.t, result.x, result.reference
    k0 = _last_step(result)
    ts, xs, rs = t[k0:], x[k0:], ref[k0:]
    vel = xs[:, list(_VEL_COLUMNS)]
    axes = np.nonzero(np.abs(rs[-1]) > 1e-9)[0]
    per_axis = {}
    for a in axes:
        cmd = rs[-1, a]
        step = cmd - vel[0, a]
        # A step that starts at its command has no rise and no overshoot in % of the step.
        progress = (vel[:, a] - vel[0, a]) / step if abs(step) > 1e-9 * abs(cmd) else None
        tail = ts >= ts[0] + 0.9 * (ts[-1] - ts[0])
        per_axis["uvwr"[a]] = {
            "rise_time_s": None if progress is None else _rise_time(ts - ts[0], progress),
            "settling_time_s": _settling_time(ts - ts[0], np.abs(vel[:, a] - cmd) / abs(cmd)),
            "overshoot_pct": (None if progress is None
                              else float(max(0.0, (progress.max() - 1.0) * 100.0))),
            "steady_state_error_pct": float(
                np.mean(np.abs(vel[tail, a] - cmd)) / abs(cmd) * 100.0),
        }
    out: dict[str, Any] = {"axes": per_axis}
    for key in ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_pct"):
        vals = [m[key] for m in per_axis.values()]
        out[key] = None if (not vals or None in vals) else float(max(vals))
    out["iae"] = _integrate(np.abs(vel[:, axes] - rs[:, axes]).sum(axis=1), ts)
    if abs(ref[-1, 2]) < 1e-9:
        out["max_depth_deviation_m"] = float(np.abs(x[:, 2] - x[0, 2]).max())
    return out


def thrust_metrics(result: SimResult) -> dict[str, Any]:
    """Saturation fraction, command extremes and the ideal propulsive energy."""
    cmd = result.thrust_cmd[:-1]
    at_limit = (cmd >= result.t_max - 1e-6) | (cmd <= result.t_min + 1e-6)
    power = (np.abs(result.thrust_act) ** 1.5).sum(axis=1) / np.sqrt(
        2.0 * result.rho_kg_m3 * T200_DISK_AREA_M2)
    return {"saturation_fraction": float(np.mean(np.any(at_limit, axis=1))),
            "thrust_min_n": float(cmd.min()), "thrust_max_n": float(cmd.max()),
            "energy_j": _integrate(power, result.t)}


def compute_time_metrics(result: SimResult) -> dict[str, Any]:
    """Controller wall time, compute delay and overruns."""
    ms = result.controller_time_s * 1e3
    delay_ms = result.compute_delay_s * 1e3 if result.compute_delay_s.size else np.zeros(1)
    return {"controller_ms_median": float(np.median(ms)),
            "controller_ms_p95": float(np.percentile(ms, 95)),
            "compute_delay_ms_median": float(np.median(delay_ms)),
            "compute_delay_ms_p95": float(np.percentile(delay_ms, 95)),
            "compute_overruns": int(np.sum(result.overrun))}


def health_metrics(result: SimResult) -> dict[str, Any]:
    """Commands replaced by the safe command, the controller's model, its statuses."""
    out: dict[str, Any] = {
        "invalid_commands": int(result.invalid_commands),
        "invalid_command_reasons": {k: int(v) for k, v in
                                    result.invalid_command_reasons.items()}}
    if result.controller_preset:
        out["controller_model"] = result.controller_preset
    statuses, counts = np.unique(result.controller_status, return_counts=True)
    out["controller_status_counts"] = {str(s): int(c) for s, c in zip(statuses, counts,
                                                                      strict=True)}
    out["solver_fallbacks"] = int(sum(c for s, c in zip(statuses, counts, strict=True)
                                      if str(s).startswith("fallback")))
    return out


def wall_metrics(result: SimResult) -> dict[str, Any]:
    """Closest clearance, deepest violation and time in a wall (None without walls)."""
    clearance, t = result.wall_clearance_m, result.t
    finite = clearance[np.isfinite(clearance)] if clearance.size else clearance
    return {
        "min_wall_clearance_m": float(finite.min()) if finite.size else None,
        "max_wall_violation_m": float(max(0.0, -finite.min())) if finite.size else None,
        "time_in_wall_s": (float(np.sum(clearance[:-1] < 0.0) * (t[1] - t[0]))
                           if finite.size else None)}


def final_state_metrics(result: SimResult) -> dict[str, Any]:
    """The last state, by name."""
    return {"final_state": {n: float(v) for n, v in zip(
        "x y z phi theta psi u v w p q r".split(), result.x[-1], strict=True)}}


METRICS: tuple[Callable[[SimResult], dict[str, Any]], ...] = (
    identity_metrics, response_metrics, thrust_metrics, compute_time_metrics,
    health_metrics, wall_metrics, final_state_metrics)


def compute_metrics(result: SimResult) -> dict[str, Any]:
    """Metrics of a run as a JSON-ready dict (see the module docstring)."""
    out: dict[str, Any] = {}
    for metric in METRICS:
        out.update(metric(result))
    return out


def estimator_metrics(result: NavSimResult) -> dict[str, Any]:
    """The ``"estimator"`` section of metrics.json: the estimator entry, the sensors'
    counts and events, and the estimate's errors.

    Errors are estimate minus truth over the run: ``position_error_rms_m`` (3-D),
    ``horizontal_error_max_m``, ``depth_error_rms_m``, ``yaw_error_rms_deg``,
    ``velocity_error_rms_m_s`` (body); ``thrust_rate_rms_n_s`` is the RMS of
    :func:`wievle_ocp.estimator.thrust_rate` over all thrusters and steps;
    ``estimator_ms_median`` the median wall time of an IMU interval's step [ms].
    """
    err = result.x_hat - result.x
    return {
        **result.estimator,
        "rejections": {k: v["rejected"] for k, v in result.sensors.items()},
        "accepted": {k: v["accepted"] for k, v in result.sensors.items()},
        "divergence_events": list(result.divergence),
        "non_finite_rejected": dict(result.non_finite),
        "sensor_events": list(result.sensor_events),
        "position_error_rms_m": float(np.sqrt(np.mean(np.sum(err[:, 0:3]**2, axis=1)))),
        "horizontal_error_max_m": float(np.max(np.hypot(err[:, 0], err[:, 1]))),
        "depth_error_rms_m": float(np.sqrt(np.mean(err[:, 2]**2))),
        "yaw_error_rms_deg": float(np.degrees(np.sqrt(np.mean(wrap_angle(err[:, 5])**2)))),
        "velocity_error_rms_m_s": float(np.sqrt(np.mean(np.sum(err[:, 6:9]**2, axis=1)))),
        "thrust_rate_rms_n_s": float(np.sqrt(np.mean(thrust_rate(result)**2))),
        "estimator_ms_median": float(np.median(result.estimator_time_s) * 1e3),
    }


def failsafe_metrics(result: SafetyResult) -> dict[str, Any]:
    """The ``"failsafe"`` section of metrics.json: the settings, the events in time order
    and the control steps the seabed guard capped."""
    return {**result.failsafe, "events": list(result.failsafe_events),
            "seabed_guard_steps": result.seabed_guard_steps}


def run_metrics(result: SimResult) -> dict[str, Any]:
    """What a run's ``metrics.json`` holds: :func:`compute_metrics` and the sections of
    the parts the run had (module docstring)."""
    out = compute_metrics(result)
    if isinstance(result, NavSimResult):
        out["estimator"] = estimator_metrics(result)
    if isinstance(result, SafetyResult):
        out["failsafe"] = failsafe_metrics(result)
    return out
