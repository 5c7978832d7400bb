"""Rotations for the navigation filter: NumPy, vectorised over leading axes.

Conventions (docs/design.md, Fossen 2021 ch. 2): ``R = R_b^n`` maps body {B} vectors to NED {E};
ZYX Euler angles (phi, theta, psi), ``R = Rz(psi) Ry(theta) Rx(phi)`` (Fossen 2021
eq. 2.18). Rotation vectors use the exponential map ``Exp(a) = I + sin|a| S(u) +
(1 - cos|a|) S(u)^2``, u = a / |a| (Rodrigues; Groves 2013 eq. 2.39).

The Euler-angle rotation, the yaw rotation and angle wrapping are defined once, in
:mod:`wievle_ocp.models.rotations`; this module adds what only the filter needs (the exponential
map, its tilt/heading split, quaternions), in NumPy for the per-sample arithmetic, where a
CasADi call would cost more than the arithmetic itself.
"""

from __future__ import annotations

import numpy as np

from wievle_ocp.models.rotations import rot_z, skew

_SMALL = 1e-9


def rot_exp(a: np.ndarray) -> np.ndarray:
    """Rotation matrix Exp(a) of rotation vectors a (..., 3) [rad] -> (..., 3, 3)."""
    a = np.asarray(a, dtype=float)
    angle = np.linalg.norm(a, axis=-1)[..., None, None]
    K = skew(a)
    small = angle < _SMALL
    safe = np.where(small, 1.0, angle)
    s = np.where(small, 1.0, np.sin(safe) / safe)                 # sin(x) / x
    c = np.where(small, 0.5, (1.0 - np.cos(safe)) / safe**2)      # (1 - cos x) / x^2
    return np.eye(3) + s * K + c * (K @ K)


def rot_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector Log(R) (..., 3) [rad] of rotation matrices (..., 3, 3).

    Valid for rotation angles below pi (the filter only takes logs of small rotations:
    one IMU interval, or an estimation error).
    """
    R = np.asarray(R, dtype=float)
    cos_angle = np.clip((np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos_angle)
    v = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                  R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    small = angle < 1e-6
    sin_angle = np.where(small, 1.0, np.sin(angle))
    factor = np.where(small, 0.5 + angle**2 / 12.0, angle / (2.0 * sin_angle))
    return factor[..., None] * v


def tilt_heading_exp(a: np.ndarray) -> np.ndarray:
    """E = Exp([a_x, a_y, 0]) Rz(a_z): a heading rotation followed by a horizontal-axis tilt.

    The attitude-error map of the navigation filter. To first order it is Exp(a), but the
    heading part (about the vertical) and the tilt part are kept apart: E z = Exp(tilt) z
    whatever the heading error, so the gravity a tilt error couples into the horizontal
    channels is linear in the tilt to third order and free of heading.
    """
    a = np.asarray(a, dtype=float)
    return rot_exp(np.array([a[0], a[1], 0.0])) @ rot_z(a[2])


def tilt_heading_log(E: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tilt_heading_exp` (tilt below pi).

    E z = Exp(tilt) z = (sin|t| u_y, -sin|t| u_x, cos|t|) with u = t / |t| horizontal gives the
    tilt; the heading is the angle of Exp(tilt)^T E, a rotation about z.
    """
    E = np.asarray(E, dtype=float)
    s = float(np.hypot(E[0, 2], E[1, 2]))
    angle = float(np.arctan2(s, E[2, 2]))
    factor = angle / s if s > _SMALL else 1.0
    tilt = np.array([-E[1, 2] * factor, E[0, 2] * factor, 0.0])
    Z = rot_exp(tilt).T @ E
    return np.array([tilt[0], tilt[1], np.arctan2(Z[1, 0], Z[0, 0])])


def rot_to_euler(R: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (..., 3) = (phi, theta, psi) [rad] of R_b^n (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    phi = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    theta = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    psi = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([phi, theta, psi], axis=-1)


def rot_to_quat(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) with w >= 0 of one rotation matrix (3, 3)."""
    R = np.asarray(R, dtype=float)
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    candidates = np.array([trace, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(candidates))
    if i == 0:
        w = 0.5 * np.sqrt(1.0 + trace)
        q = [w, (R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w),
             (R[1, 0] - R[0, 1]) / (4 * w)]
    elif i == 1:
        x = 0.5 * np.sqrt(1.0 + 2 * R[0, 0] - trace)
        q = [(R[2, 1] - R[1, 2]) / (4 * x), x, (R[0, 1] + R[1, 0]) / (4 * x),
             (R[0, 2] + R[2, 0]) / (4 * x)]
    elif i == 2:
        y = 0.5 * np.sqrt(1.0 + 2 * R[1, 1] - trace)
        q = [(R[0, 2] - R[2, 0]) / (4 * y), (R[0, 1] + R[1, 0]) / (4 * y), y,
             (R[1, 2] + R[2, 1]) / (4 * y)]
    else:
        z = 0.5 * np.sqrt(1.0 + 2 * R[2, 2] - trace)
        q = [(R[1, 0] - R[0, 1]) / (4 * z), (R[0, 2] + R[2, 0]) / (4 * z),
             (R[1, 2] + R[2, 1]) / (4 * z), z]
    q = np.array(q)
    return q if q[0] >= 0 else -q

