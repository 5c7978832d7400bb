"""Actuator authority: the wrench the thrusters can add at a trim point.

The extra wrench available around trim thrust T0 is the polytope (a zonotope)
{B4 (T - T0) : T_REV <= T <= T_FWD}; its extent along a direction is a small LP
(:func:`wievle_ocp.models.allocation.max_wrench`). Through the drag law each force maps to the
steady speed it can hold.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from wievle_ocp.models.allocation import max_wrench
from wievle_ocp.models.analysis import controllability
from wievle_ocp.models.linearise import linearise
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.thrusters import thruster_geometry
from wievle_ocp.models.trim import HOVER_DEPTH_M, TrimResult, trim

# Directions in wrench space [X, Y, Z, N]; body z is down, so "heave_up" is -Z.
AXIS_DIRECTIONS = {
    "surge": (1.0, 0.0, 0.0, 0.0),
    "sway": (0.0, 1.0, 0.0, 0.0),
    "heave_down": (0.0, 0.0, 1.0, 0.0),
    "heave_up": (0.0, 0.0, -1.0, 0.0),
    "yaw_nm": (0.0, 0.0, 0.0, 1.0),
}


@dataclass(frozen=True)
class AttainableWrench:
    """Extra wrench at a trim point, each axis alone [N, N m].

    Attributes
    ----------
    alone : dict
        Largest extra force/moment along each axis with the other three held at trim.
    steady_speed : dict
        The steady speed [m/s] or yaw rate [rad/s] that force holds against the drag.
    vertices : (16, 4) array
        B4 (T - T0) at the 16 corners of the thrust box: the polytope is their convex hull.
    """

    alone: dict[str, float]
    steady_speed: dict[str, float]
    vertices: np.ndarray


def _box_around(params: VehicleParams, point: TrimResult) -> tuple[np.ndarray, np.ndarray]:
    t = params.thrusters
    return np.full(4, t.t_rev_n) - point.thrust, np.full(4, t.t_fwd_n) - point.thrust


def steady_speed(gain_quadratic: float, gain_linear: float, force: float,
                 quadratic: bool = True) -> float:
    """Speed at which drag k_q v|v| + k_l v (or (k_q + k_l) v, linear law) equals force."""
    f = abs(force)
    if not quadratic:
        return f / (gain_quadratic + gain_linear)
    if gain_quadratic == 0.0:
        return f / gain_linear if gain_linear > 0 else float("inf")
    return float(-gain_linear + np.sqrt(gain_linear**2 + 4.0 * gain_quadratic * f)) / (
        2.0 * gain_quadratic)


def attainable_wrench(params: VehicleParams, point: TrimResult) -> AttainableWrench:
    """Attainable extra wrench at a trim point (hover by default:
    :func:`wievle_ocp.models.trim.trim`)."""
    B4 = thruster_geometry(params).B4
    lo, hi = _box_around(params, point)
    alone = {name: max(0.0, max_wrench(B4, lo, hi, d)) for name, d in AXIS_DIRECTIONS.items()}
    lin = params.drag.linear_damping
    quadratic = params.drag.law == "quadratic"
    speed = {
        "surge": steady_speed(params.force_drag_gain, lin[0], alone["surge"], quadratic),
        "sway": steady_speed(params.force_drag_gain, lin[1], alone["sway"], quadratic),
        "heave_down": steady_speed(params.force_drag_gain, lin[2], alone["heave_down"],
                                   quadratic),
        "heave_up": steady_speed(params.force_drag_gain, lin[2], alone["heave_up"], quadratic),
        "yaw_nm": steady_speed(params.moment_drag_gain, lin[5], alone["yaw_nm"]),
    }
    corners = np.array(np.meshgrid(*zip(lo, hi, strict=True), indexing="ij")).reshape(4, -1).T
    return AttainableWrench(alone=alone, steady_speed=speed, vertices=corners @ B4.T)


def wrench_slice(params: VehicleParams, point: TrimResult, axes: tuple[int, int],
                 n_directions: int = 72) -> np.ndarray:
    """Boundary of the attainable extra wrench in the plane of two wrench axes.

    The other two components are held at trim. Returns (n_directions, 2) points.
    """
    B4 = thruster_geometry(params).B4
    lo, hi = _box_around(params, point)
    out = []
    for angle in np.linspace(0.0, 2.0 * np.pi, n_directions, endpoint=False):
        d = np.zeros(4)
        d[axes[0]], d[axes[1]] = np.cos(angle), np.sin(angle)
        s = max(0.0, max_wrench(B4, lo, hi, d))
        out.append(s * d[list(axes)])
    return np.array(out)


@dataclass(frozen=True)
class YawSweep:
    """Yaw authority over reaction-torque coefficient and nozzle cant.

    Attributes
    ----------
    k_m : (a,) array
        Reaction torque per newton [m].
    cant_deg : (b,) array
    yaw_moment_nm : (a, b) array
        Largest extra yaw moment at hover.
    yaw_controllable : (a, b) bool array
        PBH verdict on the yaw mode of the 4-DOF linearisation at hover.
    """

    k_m: np.ndarray
    cant_deg: np.ndarray
    yaw_moment_nm: np.ndarray
    yaw_controllable: np.ndarray


def yaw_authority_sweep(params: VehicleParams, k_m: np.ndarray, cant_deg: np.ndarray,
                        depth_m: float = HOVER_DEPTH_M) -> YawSweep:
    """Where yaw becomes controllable and how much yaw moment is available at hover."""
    moment = np.zeros((len(k_m), len(cant_deg)))
    ctrl = np.zeros((len(k_m), len(cant_deg)), dtype=bool)
    for i, km in enumerate(k_m):
        for j, cant in enumerate(cant_deg):
            p = replace(params, thrusters=replace(params.thrusters,
                                                  reaction_torque_m=float(km),
                                                  cant_deg=float(cant)))
            point = trim(p, depth_m)
            moment[i, j] = attainable_wrench(p, point).alone["yaw_nm"]
            report = controllability(linearise(p, point.x, point.thrust, dof=4))
            ctrl[i, j] = not any("yaw" in m.label for m in report.uncontrollable_modes)
    return YawSweep(k_m=np.asarray(k_m, float), cant_deg=np.asarray(cant_deg, float),
                    yaw_moment_nm=moment, yaw_controllable=ctrl)
