"""Symbolic CasADi model of the WIEVLE (thesis eqs. 1-2 with Fossen's 6-DOF terms).

Kinetics (Fossen 2021 eq. 10.1 with a constant, irrotational NED current):

    M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = B T

with nu_r = nu - [R^T v_c; 0] the velocity relative to the water. For a constant current
nu_c_dot = [-S(omega) R^T v_c; 0], so that

    M nu_dot = B T - C_RB(nu) nu - C_A(nu_r) nu_r - D(nu_r) nu_r - g(eta) + M_A nu_c_dot.

Kinematics: eta_dot = J(eta) nu (:mod:`wievle_ocp.models.kinematics`).

State vectors (docs/design.md, Conventions): 6-DOF
``x = [x, y, z, phi, theta, psi, u, v, w, p, q, r]``; 4-DOF ``x = [x, y, z, psi, u, v, w, r]``
with roll and pitch held at zero (their constraint moments are not modelled, the remaining
rows are the 6-DOF rows at phi = theta = p = q = 0).
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from wievle_ocp.models.kinematics import euler_rate_matrix, rotation_matrix, skew
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import down_in_body
from wievle_ocp.models.thrusters import thruster_geometry

STATE_NAMES_6DOF = ("x", "y", "z", "phi", "theta", "psi", "u", "v", "w", "p", "q", "r")
STATE_NAMES_4DOF = ("x", "y", "z", "psi", "u", "v", "w", "r")
# Positions of the 4-DOF states inside the 6-DOF state vector.
DOF4_IN_DOF6 = (0, 1, 2, 5, 6, 7, 8, 11)
# Positions of surge, sway, heave, yaw inside nu.
NU4_IN_NU6 = (0, 1, 2, 5)


def coriolis_from_mass(M: np.ndarray, nu: ca.SX) -> ca.SX:
    """C(nu) nu for a symmetric inertia matrix M (Fossen 2021 Theorem 3.2 / eq. 6.43).

    Uses the skew-symmetric parametrisation
    C(nu) = [[0, -S(M11 nu1 + M12 nu2)], [-S(M11 nu1 + M12 nu2), -S(M21 nu1 + M22 nu2)]],
    valid for M_RB and for a constant added-mass matrix M_A.
    """
    nu1, nu2 = nu[0:3], nu[3:6]
    a = M[0:3, 0:3] @ nu1 + M[0:3, 3:6] @ nu2
    b = M[3:6, 0:3] @ nu1 + M[3:6, 3:6] @ nu2
    return ca.vertcat(-skew(a) @ nu2, -skew(a) @ nu1 - skew(b) @ nu2)


# Smoothing speed of the drag's |v|: |v| ~ sqrt(v.v + eps^2) - eps is exact to eps at speed
# and has a zero (not NaN) derivative at rest, so the hover linearisation stays exact.
_DRAG_EPS = 1e-9


def _smooth_norm(v: ca.SX) -> ca.SX:
    return ca.sqrt(ca.dot(v, v) + _DRAG_EPS**2) - _DRAG_EPS


def damping_force(params: VehicleParams, nu_r: ca.SX) -> ca.SX:
    """D(nu_r) nu_r: drag forces and moments opposing the relative motion [N, N m].

    Thesis eq. 15 (force: 0.5 rho CdF A |v| v for ``drag.law = "quadratic"``, or
    0.5 rho CdF A v for ``"linear"``) and eq. 16 (moment: 0.5 rho CdM r^3 A_s |w| w), plus
    linear damping. A sphere's drag is isotropic, so the quadratic terms act along the
    relative velocity vector (Hoerner, Fluid-Dynamic Drag, ch. 3) rather than per body axis
    as in Fossen's diagonal D_n (2021 §6.4): per-axis drag would push a tilted sphere
    sideways as it rises.
    """
    k_f = params.force_drag_gain
    k_m = params.moment_drag_gain
    lin = np.asarray(params.drag.linear_damping)
    v, w = nu_r[0:3], nu_r[3:6]
    force = k_f * _smooth_norm(v) * v if params.drag.law == "quadratic" else k_f * v
    moment = k_m * _smooth_norm(w) * w
    return ca.vertcat(force, moment) + lin * nu_r


def submerged_fraction(params: VehicleParams, z: ca.SX) -> ca.SX:
    """Fraction of the hull below the surface for a centre at depth z [m].

    Spherical cap of height h = clip(z + R, 0, 2R): V_cap / V = h^2 (3R - h) / (4 R^3).
    Smooth (C1) through full submergence at z = R.
    """
    R = params.hull.radius_m
    h = ca.fmin(ca.fmax(z + R, 0.0), 2.0 * R)
    return h**2 * (3.0 * R - h) / (4.0 * R**3)


def restoring_force(params: VehicleParams, eta: ca.SX, with_surface: bool = True) -> ca.SX:
    """g(eta): gravity and buoyancy forces and moments in {B}, on the left-hand side of eq. 1.

    Built as body-frame vectors: f_W = R^T [0, 0, W], f_B = R^T [0, 0, -B] (thesis eqs. 5-10)
    and moments r_g x f_W + r_b x f_B (eqs. 11-14 corrected, erratum 4); this equals Fossen
    2021 eq. 4.6 in closed form (checked in the tests). With ``surface = "waterline"`` the
    buoyancy is scaled by :func:`submerged_fraction` (unless ``with_surface`` is False).
    """
    hs = params.hydrostatics
    R = rotation_matrix(eta[3], eta[4], eta[5])
    W = params.weight_n
    buoy = params.buoyancy_n
    if with_surface and hs.surface == "waterline":
        buoy = buoy * submerged_fraction(params, eta[2])
    f_w = R.T @ ca.vertcat(0, 0, W)
    f_b = R.T @ ca.vertcat(0, 0, -buoy)
    r_g = np.asarray(params.mass.cg_m)
    r_b = np.asarray(params.hydrostatics.cb_m)
    if hs.buoyancy_moment == "thesis_eq12":
        phi, theta = eta[3], eta[4]
        m_b = buoy * params.hull.radius_m * ca.vertcat(*down_in_body(phi, theta))
    else:
        m_b = ca.cross(r_b, f_b)
    return -ca.vertcat(f_w + f_b, ca.cross(r_g, f_w) + m_b)


def surface_stop_force(params: VehicleParams, eta: ca.SX, nu: ca.SX) -> ca.SX:
    """Body-frame force of the ``stop`` surface model (zero when submerged) [N].

    A one-sided spring k and critical damper 2 sqrt(k m_z) act downwards on the vehicle
    while its centre is above z = 0: the thesis's saturation block made continuous, so the
    fixed-step integrator sees a stiff but bounded force (natural frequency
    sqrt(k / m_z) = 94 rad/s for the thesis preset, well inside RK4's stability at 1 kHz).
    """
    hs = params.hydrostatics
    if hs.surface != "stop":
        return ca.DM.zeros(3)
    R = rotation_matrix(eta[3], eta[4], eta[5])
    z = eta[2]
    z_dot = (R @ nu[0:3])[2]
    k = hs.surface_stiffness_n_m
    c = 2.0 * np.sqrt(k * params.M[2, 2])
    above = z < 0
    f_down = ca.if_else(above, -k * z - c * z_dot, 0.0)
    return R.T @ ca.vertcat(0, 0, f_down)


def generalized_force(
    params: VehicleParams, eta: ca.SX, nu: ca.SX, thrust: ca.SX, current: ca.SX,
    with_surface: bool = True, external_ned: ca.SX | None = None,
) -> ca.SX:
    """Right-hand side of M nu_dot = (...) (see the module docstring), shape (6,).

    ``with_surface = False`` drops the surface model: the fully submerged vehicle that
    optimisers and filters work with (they keep off the surface by constraints, and the
    stiff ``stop`` spring would make their integrators stiff).

    ``external_ned`` (6,): an external force [N] and moment [N m] in NED axes, e.g. the
    disturbance an offset-free MPC estimates (the environmental-load slot tau_wind +
    tau_wave on the right-hand side of Fossen's model), added as [R^T F; R^T M].
    """
    stop = (surface_stop_force(params, eta, nu) if with_surface else ca.DM.zeros(3))
    R = rotation_matrix(eta[3], eta[4], eta[5])
    external = (ca.DM.zeros(6) if external_ned is None
                else ca.vertcat(R.T @ external_ned[0:3], R.T @ external_ned[3:6]))
    nu_c1 = R.T @ current
    nu_r = nu - ca.vertcat(nu_c1, 0, 0, 0)
    nu_c_dot = ca.vertcat(-skew(nu[3:6]) @ nu_c1, 0, 0, 0)
    B = thruster_geometry(params).B
    return (
        B @ thrust
        + ca.vertcat(stop, 0, 0, 0)
        - coriolis_from_mass(params.M_RB, nu)
        - coriolis_from_mass(params.M_A, nu_r)
        - damping_force(params, nu_r)
        - restoring_force(params, eta, with_surface)
        + params.M_A @ nu_c_dot
        + external
    )


def state_derivative(
    params: VehicleParams, x: ca.SX, thrust: ca.SX, current: ca.SX, dof: int = 6,
    with_surface: bool = True, external_ned: ca.SX | None = None,
) -> ca.SX:
    """x_dot for the 6-DOF (x of size 12) or 4-DOF (size 8) state, as a CasADi expression.

    ``with_surface``, ``external_ned`` (NED force and moment (6,)): see
    :func:`generalized_force`.
    """
    if dof == 6:
        eta, nu = x[0:6], x[6:12]
        M_inv = np.linalg.inv(params.M)
        R = rotation_matrix(eta[3], eta[4], eta[5])
        T = euler_rate_matrix(eta[3], eta[4])
        nu_dot = M_inv @ generalized_force(params, eta, nu, thrust, current, with_surface,
                                           external_ned)
        return ca.vertcat(R @ nu[0:3], T @ nu[3:6], nu_dot)
    if dof == 4:
        # Embed in the 6-DOF state with phi = theta = p = q = 0; keep the controlled rows.
        eta = ca.vertcat(x[0:3], 0, 0, x[3])
        nu = ca.vertcat(x[4:7], 0, 0, x[7])
        idx = list(NU4_IN_NU6)
        M4_inv = np.linalg.inv(params.M[np.ix_(idx, idx)])
        nu4_dot = M4_inv @ generalized_force(params, eta, nu, thrust, current,
                                             with_surface, external_ned)[idx]
        R = rotation_matrix(0, 0, x[3])
        return ca.vertcat(R @ nu[0:3], x[7], nu4_dot)
    raise ValueError(f"dof: must be 6 or 4, got {dof!r}")


def specific_force(params: VehicleParams, x: ca.SX, thrust: ca.SX, current: ca.SX) -> ca.SX:
    """What an accelerometer at the body origin measures: the specific force in {B} [m/s^2].

    f_b = nu1_dot + omega x nu1 - R^T g, g = (0, 0, g) NED gravity (Fossen 2021 eq. 14.3
    without bias and noise): the acceleration of the origin relative to the earth, in body
    axes, minus gravity. At rest and level it reads (0, 0, -g).

    Parameters
    ----------
    params : VehicleParams
    x : (12,) CasADi expression
        6-DOF state (docs/design.md, Conventions).
    thrust : (4,) CasADi expression
        Thrust the thrusters give [N].
    current : (3,) CasADi expression
        NED water velocity [m/s].
    """
    nu1_dot = state_derivative(params, x, thrust, current, 6)[6:9]
    gravity_b = params.hydrostatics.g_m_s2 * ca.vertcat(*down_in_body(x[3], x[4]))
    return nu1_dot + ca.cross(x[9:12], x[6:9]) - gravity_b


def dynamics(params: VehicleParams, dof: int = 6, current: bool = False,
             with_surface: bool = True) -> ca.Function:
    """The WIEVLE's equations of motion as a CasADi Function.

    Parameters
    ----------
    params : VehicleParams
        From :func:`models.load_params`.
    dof : {6, 4}
        6: full rigid body, x of size 12. 4: surge, sway, heave, yaw with roll and pitch
        held level, x of size 8 (state order of docs/design.md, Conventions).
    current : bool
        If True the Function takes a third input, the NED water velocity v_c [m/s] (3,).
    with_surface : bool
        False drops the surface model (see :func:`generalized_force`).

    Returns
    -------
    casadi.Function
        ``f(x, T) -> x_dot`` (or ``f(x, T, v_c)``), T the four thruster forces [N].

    Examples
    --------
    >>> from models import load_params, dynamics
    >>> f = dynamics(load_params("thesis"), dof=4)
    >>> x_dot = f([0, 0, 5, 0, 0, 0, 0, 0], [41.0] * 4)
    """
    n = {6: 12, 4: 8}.get(dof)
    if n is None:
        raise ValueError(f"dof: must be 6 or 4, got {dof!r}")
    x = ca.SX.sym("x", n)
    thrust = ca.SX.sym("T", 4)
    v_c = ca.SX.sym("v_c", 3)
    x_dot = state_derivative(params, x, thrust, v_c, dof, with_surface)
    if current:
        return ca.Function(f"wievle_{dof}dof_current", [x, thrust, v_c], [x_dot],
                           ["x", "T", "v_c"], ["x_dot"])
    x_dot = ca.substitute(x_dot, v_c, ca.DM.zeros(3))
    return ca.Function(f"wievle_{dof}dof", [x, thrust], [x_dot], ["x", "T"], ["x_dot"])
