"""Thruster geometry and the 6x4 effectiveness matrix B (tau = B T).

Column i of B is the wrench of one newton of thrust on thruster i (docs/design.md,
Conventions):

    B[:, i] = [ d_i ; r_i x d_i + s_i k_m a_i ]

with d_i the unit force direction, r_i the nozzle position in {B}, s_i = +-1 the spin
direction, k_m the reaction torque per newton and a_i the axis of the reaction torque:
a_i = d_i for a propeller (as in PX4's rotor effectiveness), a_i = e_z for the thesis's
pure yaw coupling (eq. 37).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wievle_ocp.models.params import ThrusterParams, VehicleParams

# Rows of the 6-DOF wrench that the WIEVLE controls (surge, sway, heave, yaw).
CONTROLLED_ROWS = (0, 1, 2, 5)


@dataclass(frozen=True)
class ThrusterGeometry:
    """Nozzle positions, force directions and effectiveness matrix.

    Attributes
    ----------
    positions_m : (4, 3) array
        r_i in {B} [m].
    directions : (4, 3) array
        Unit force directions d_i in {B}.
    B : (6, 4) array
        Effectiveness matrix [N per N, N m per N].
    """

    positions_m: np.ndarray
    directions: np.ndarray
    B: np.ndarray

    @property
    def B4(self) -> np.ndarray:
        """Surge, sway, heave and yaw rows of B (thesis eqs. 34-37), shape (4, 4)."""
        return self.B[list(CONTROLLED_ROWS), :]


def thruster_geometry(params: VehicleParams | ThrusterParams, radius_m: float | None = None
                      ) -> ThrusterGeometry:
    """Build the nozzle geometry and B from the parameters.

    Parameters
    ----------
    params : VehicleParams or ThrusterParams
        With bare ``ThrusterParams`` (e.g. in a design sweep) also give ``radius_m``.
    radius_m : float, optional
        Hull radius [m]; taken from ``params.hull`` when ``params`` is a VehicleParams.

    Notes
    -----
    Un-canted direction (thesis eqs. 20-23):
    d0_i = [cos(el) cos(az_i), cos(el) sin(az_i), sin(el)] (positive z pushes down, against
    buoyancy); nozzle r_i = -R d0_i (eqs. 24-27). A cant gamma turns d0_i about the radial
    line by d_i = cos(gamma) d0_i + sin(gamma) c_i t_i, t_i the horizontal tangent, with
    c_i chosen so the cant's yaw moment has the sign of s_i.
    """
    if isinstance(params, VehicleParams):
        radius_m = params.hull.radius_m
        tp = params.thrusters
    else:
        tp = params
        if radius_m is None:
            raise ValueError("radius_m: required when passing ThrusterParams")
    el = np.deg2rad(tp.elevation_deg)
    az = np.deg2rad(np.asarray(tp.azimuth_deg))
    spin = np.asarray(tp.spin, dtype=float)
    d0 = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az),
                          np.full(4, np.sin(el))])
    positions = -radius_m * d0
    tangent = np.column_stack([-np.sin(az), np.cos(az), np.zeros(4)])
    # Yaw moment of a unit tangential force at r_i is (r_i x t_i)_z; pick the cant sign so
    # that it adds to the spin's reaction torque instead of cancelling it.
    yaw_of_tangent = np.cross(positions, tangent)[:, 2]
    cant_sign = spin * np.sign(yaw_of_tangent)
    gamma = np.deg2rad(tp.cant_deg)
    directions = np.cos(gamma) * d0 + np.sin(gamma) * cant_sign[:, None] * tangent
    if tp.reaction_axis == "thrust":
        reaction_axis = directions
    else:
        reaction_axis = np.tile([0.0, 0.0, 1.0], (4, 1))
    moments = np.cross(positions, directions) + (spin * tp.reaction_torque_m)[:, None] * (
        reaction_axis
    )
    B = np.vstack([directions.T, moments.T])
    return ThrusterGeometry(positions_m=positions, directions=directions, B=B)
