"""Trim: thruster forces and attitude that hold the vehicle in a steady condition.

Hover at a depth, or steady motion at a body velocity (u, v, w, r): find T (4) and the
roll and pitch (phi, theta) such that nu_dot = 0 in the 6-DOF model, with T inside
[T_REV, T_FWD] (times each thruster's health). Solved as bounded nonlinear least squares
(scipy ``least_squares``, trust-region reflective, CasADi Jacobians); a trim exists when the
residual acceleration is below ``tol``. When it does not, the result says so, with the
best attempt and how far off it is, instead of returning a wrong answer.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from wievle_ocp.models.dynamics import state_derivative
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.thrusters import thruster_geometry

# A trim exists when every residual acceleration is below this [m/s^2, rad/s^2].
TRIM_TOL = 1e-8
# The hover operating point every linear model, hover trim and analysis uses [m]: the centre
# 5 m down, well below the surface (hull radius 0.15 m), where no surface model acts and
# the trim does not depend on the depth.
HOVER_DEPTH_M = 5.0


class TrimError(ValueError):
    """No trim exists within the thrust limits (the message says how far off it is)."""


@dataclass(frozen=True)
class TrimResult:
    """A trim point.

    Attributes
    ----------
    x : (12,) array
        6-DOF state at trim (position x = y = 0, the requested depth, yaw 0).
    thrust : (4,) array
        Trim thrust [N].
    residual : (6,) array
        nu_dot left at the best attempt [m/s^2, rad/s^2]: zero when feasible.
    feasible : bool
        True when every |residual| < TRIM_TOL.
    at_limit : (4,) bool array
        Thrusters on a limit.
    message : str
        What was solved and, if infeasible, how far off it is.
    """

    x: np.ndarray
    thrust: np.ndarray
    residual: np.ndarray
    feasible: bool
    at_limit: np.ndarray
    message: str

    def require(self) -> TrimResult:
        """Return self if feasible, else raise :class:`TrimError` with the message."""
        if not self.feasible:
            raise TrimError(self.message)
        return self


@lru_cache(maxsize=64)
def _residual_functions(params: VehicleParams) -> tuple[ca.Function, ca.Function]:
    """nu_dot(T, phi, theta; depth, nu) and its Jacobian w.r.t. (T, phi, theta)."""
    dec = ca.SX.sym("dec", 6)  # T1..T4, phi, theta
    depth = ca.SX.sym("depth")
    nu = ca.SX.sym("nu", 6)
    x = ca.vertcat(0, 0, depth, dec[4], dec[5], 0, nu)
    nu_dot = state_derivative(params, x, dec[0:4], ca.DM.zeros(3), dof=6)[6:12]
    f = ca.Function("trim_residual", [dec, depth, nu], [nu_dot])
    jac = ca.Function("trim_jacobian", [dec, depth, nu], [ca.jacobian(nu_dot, dec)])
    return f, jac


def trim(
    params: VehicleParams,
    depth_m: float = HOVER_DEPTH_M,
    velocity: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0),
    health: np.ndarray | None = None,
) -> TrimResult:
    """Trim thrust and attitude for hover or steady motion.

    Parameters
    ----------
    params : VehicleParams
    depth_m : float
        Depth of the centre [m] (>= hull radius, so the hull is submerged).
    velocity : (u, v, w, r)
        Steady body velocity [m/s, m/s, m/s, rad/s]; zeros for hover.
    health : (4,) array, optional
        Thruster health factors 0..1 scaling the limits.

    Returns
    -------
    TrimResult
        Always returned; check ``feasible`` or call ``require()``.
    """
    if not np.isfinite(depth_m) or depth_m < params.hull.radius_m:
        raise ValueError(f"depth_m: must be >= the hull radius {params.hull.radius_m} m "
                         f"(submerged), got {depth_m}")
    vel = np.asarray(velocity, dtype=float)
    if vel.shape != (4,) or not np.all(np.isfinite(vel)):
        raise ValueError(f"velocity: expected 4 finite numbers (u, v, w, r), got {velocity!r}")
    h = np.ones(4) if health is None else np.asarray(health, dtype=float)
    t = params.thrusters
    lo = np.r_[t.t_rev_n * h, -np.pi / 2 + 0.1, -np.pi / 2 + 0.1]
    hi = np.r_[t.t_fwd_n * h, np.pi / 2 - 0.1, np.pi / 2 - 0.1]
    nu = np.array([vel[0], vel[1], vel[2], 0.0, 0.0, vel[3]])
    f, jac = _residual_functions(params)
    # Start from equal thrust carrying the net buoyancy: the symmetric hover solution.
    heave_gain = float(thruster_geometry(params).B[2].sum())
    guess = np.r_[np.full(4, params.net_buoyancy_n / heave_gain), 0.0, 0.0]
    guess = np.clip(guess, lo + 1e-9, hi - 1e-9)
    # A tiny pull towards the start point picks one solution when B has a null space
    # (e.g. no yaw authority); its weight biases a feasible trim by < 1e-9 N.
    reg = 1e-10

    def fun(d: np.ndarray) -> np.ndarray:
        return np.r_[np.asarray(f(d, depth_m, nu)).ravel(), reg * (d[:4] - guess[:4])]

    def jacobian(d: np.ndarray) -> np.ndarray:
        return np.vstack([np.asarray(jac(d, depth_m, nu)), np.c_[reg * np.eye(4),
                                                                 np.zeros((4, 2))]])

    sol = least_squares(fun, guess, jac=jacobian, bounds=(lo, hi), xtol=1e-15, ftol=1e-15,
                        gtol=1e-15, max_nfev=200, method="trf")
    dec = sol.x
    residual = np.asarray(f(dec, depth_m, nu)).ravel()
    feasible = bool(np.all(np.abs(residual) < TRIM_TOL))
    at_limit = (dec[:4] <= lo[:4] + 1e-6) | (dec[:4] >= hi[:4] - 1e-6)
    x = np.r_[0.0, 0.0, depth_m, dec[4], dec[5], 0.0, nu]
    what = ("hover" if not vel.any()
            else "steady motion (u, v, w, r) = (" + ", ".join(f"{v:g}" for v in vel) + ")")
    if feasible:
        message = f"trim for {what} at {depth_m} m: T = {np.round(dec[:4], 4)} N"
    else:
        # Express the shortfall as the missing force/moment M * residual.
        shortfall = params.M @ residual
        message = (
            f"no trim for {what} at {depth_m} m within thrust limits "
            f"[{t.t_rev_n}, {t.t_fwd_n}] N: best attempt T = {np.round(dec[:4], 3)} N "
            f"(thrusters {np.nonzero(at_limit)[0] + 1} on a limit) leaves "
            f"{np.round(shortfall, 3)} N / N m unbalanced"
        )
    return TrimResult(x=x, thrust=dec[:4].copy(), residual=residual, feasible=feasible,
                      at_limit=at_limit, message=message)
