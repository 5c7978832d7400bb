"""Rigid-body kinematics with ZYX Euler angles (Fossen 2021, ch. 2).

The functions accept CasADi symbols (SX/MX) or numbers, so the same expressions serve the
symbolic model, the linearisation, the EKF and numerical checks.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

# skew, S(a) b = a x b (Fossen 2021 eq. 2.9), is defined with the rotations.
from wievle_ocp.models.rotations import body_to_ned, skew  # noqa: F401


def rotation_matrix(phi: ca.SX, theta: ca.SX, psi: ca.SX) -> ca.SX:
    """R_b^n(Theta): body {B} to NED {E} rotation, zyx convention (Fossen 2021 eq. 2.18),
    as a CasADi matrix whatever the arguments (:func:`wievle_ocp.models.rotations.body_to_ned` holds
    the formula). Its transpose is the matrix the thesis prints in eqs. 7 and 9.
    """
    R = body_to_ned(phi, theta, psi)
    return ca.DM(R) if isinstance(R, np.ndarray) else R


def euler_rate_matrix(phi: ca.SX, theta: ca.SX) -> ca.SX:
    """T(Theta) mapping body rates [p, q, r] to Euler-angle rates (Fossen 2021 eq. 2.41).

    Singular at theta = +-90 deg; the WIEVLE's pendulum stability keeps it far from there.
    """
    cphi, sphi = ca.cos(phi), ca.sin(phi)
    cth, tth = ca.cos(theta), ca.tan(theta)
    return ca.vertcat(
        ca.horzcat(1, sphi * tth, cphi * tth),
        ca.horzcat(0, cphi, -sphi),
        ca.horzcat(0, sphi / cth, cphi / cth),
    )

