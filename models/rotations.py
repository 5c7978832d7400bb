"""Angle wrapping and rotations: the one place for each (Fossen 2021 ch. 2).

Conventions (``docs/design.md``, Conventions): NED earth frame {E}, body frame {B}, ZYX
Euler angles (phi, theta, psi), ``R = R_b^n = Rz(psi) Ry(theta) Rx(phi)`` maps body vectors
to NED (Fossen 2021 eq. 2.18). Angles are wrapped to (-pi, pi] with atan2(sin a, cos a).

Every function takes the kind of number its caller works in and returns the same kind:
Python floats (the PID cascade's per-step arithmetic, where a NumPy call costs more than the
arithmetic), NumPy arrays (vectorised over leading axes: metrics, sensors, the EKF) or
CasADi symbols (the symbolic model, :mod:`wievle_ocp.models.kinematics`). The formula is written
once; only the sine and cosine are chosen to fit the argument.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import casadi as ca
import numpy as np

Rows = tuple[tuple[Any, Any, Any], tuple[Any, Any, Any], tuple[Any, Any, Any]]


_CASADI = (ca.SX, ca.MX, ca.DM)
_MATH = (math.cos, math.sin)
_NUMPY = (np.cos, np.sin)
_SYMBOLIC = (ca.cos, ca.sin)


def _trig(*angles: Any) -> tuple[Callable[[Any], Any], Callable[[Any], Any]]:
    """(cos, sin) fitting the angles: CasADi's for symbols, NumPy's for arrays, else math's
    (checked in that order of cost: the PID cascade calls this with floats every step)."""
    for a in angles:
        if type(a) is not float:
            break
    else:
        return _MATH
    if any(isinstance(a, _CASADI) for a in angles):
        return _SYMBOLIC
    if any(isinstance(a, np.ndarray) for a in angles):
        return _NUMPY
    return _MATH


def wrap_angle(a: Any) -> Any:
    """Angle(s) a [rad] wrapped to (-pi, pi] as atan2(sin a, cos a).

    A float gives a float (math), an array an array of its shape (NumPy).
    """
    if isinstance(a, np.ndarray):
        return np.arctan2(np.sin(a), np.cos(a))
    return math.atan2(math.sin(a), math.cos(a))


def body_to_ned_rows(phi: Any, theta: Any, psi: Any) -> Rows:
    """Rows of R_b^n(phi, theta, psi) (Fossen 2021 eq. 2.18), entries of the argument's kind.

    ``R[i][j]``; the third row is R^T e_z, the NED down direction in {B}
    (:func:`down_in_body`).
    """
    cos, sin = _trig(phi, theta, psi)
    cf, sf = cos(phi), sin(phi)
    ct, st = cos(theta), sin(theta)
    cp, sp = cos(psi), sin(psi)
    return ((cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st),
            (sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf),
            (-st, ct * sf, ct * cf))


def down_in_body(phi: Any, theta: Any) -> tuple[Any, Any, Any]:
    """R^T e_z = (-sin theta, cos theta sin phi, cos theta cos phi): NED down in {B}.

    The direction gravity and buoyancy act along in body axes (Fossen 2021 eq. 4.6).
    """
    cos, sin = _trig(phi, theta)
    return (-sin(theta), cos(theta) * sin(phi), cos(theta) * cos(phi))


def _matrix(rows: tuple[tuple[Any, ...], ...]) -> Any:
    """The matrix of ``rows``: CasADi when an entry is a CasADi value, else NumPy
    (..., n, m) broadcast over the entries' shapes."""
    if any(isinstance(e, _CASADI) for row in rows for e in row):
        return ca.vertcat(*(ca.horzcat(*row) for row in rows))
    return np.stack([np.stack(np.broadcast_arrays(*row), axis=-1) for row in rows], axis=-2)


def body_to_ned(phi: Any, theta: Any, psi: Any) -> Any:
    """R_b^n as a matrix (Fossen 2021 eq. 2.18): CasADi (3, 3) for symbols, else NumPy
    (..., 3, 3) broadcast over the angles' shape [rad]."""
    return _matrix(body_to_ned_rows(phi, theta, psi))


def skew(a: Any) -> Any:
    """S(a) with S(a) b = a x b (Fossen 2021 eq. 2.9): CasADi (3, 3) for a symbol, else
    NumPy (..., 3, 3) for a of shape (..., 3)."""
    if not isinstance(a, _CASADI):
        a = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    return _matrix(((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0)))


def rot_z(psi: float) -> np.ndarray:
    """Rotation about the z axis by psi [rad], (3, 3) (Fossen 2021 eq. 2.17)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def yaw_to_ned(psi: float, x: float, y: float) -> tuple[float, float]:
    """R(psi) [x, y]: a horizontal vector in the axes of a level vehicle at heading psi [rad],
    in NED (the top-left block of :func:`rot_z`)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * x - s * y, s * x + c * y


def ned_to_yaw(psi: float, x: float, y: float) -> tuple[float, float]:
    """R(psi)^T [x, y]: a NED horizontal vector in the axes of a level vehicle at heading
    psi [rad] (the inverse of :func:`yaw_to_ned`)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * x + s * y, -s * x + c * y
