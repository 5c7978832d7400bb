"""Disturbance observer for offset-free MPC and LQR.

A model-based controller with no integral action holds its reference only when its model
is right: a current, a buoyancy error or a tether leaves a steady offset (measured before
this observer, 0.2 m/s current on ``mpc-current``: 0.03-0.26 m for ``lqr``,
``mpc-linear``, ``nmpc``, ``nmpc-rt``; the PID's integrators removed it). The standard
remedy is offset-free MPC (Muske & Badgwell 2002; Pannocchia & Rawlings 2003; Maeder,
Borrelli & Morari 2009): add a constant disturbance d to the prediction model, estimate it
from what the model mispredicts, predict with it, and centre the effort cost on the thrust
that cancels it. If the closed loop settles, the estimate stops moving only when the model
with d predicts the measured motion, and the controller's steady state with that model is
the reference: no offset, whatever caused it.

Disturbance model (input disturbance): d = [X, Y, Z, N], a force in NED axes [N] and a
moment about the vertical [N m], added to the 4-DOF model's right-hand side
(:func:`wievle_ocp.models.dynamics.generalized_force`, ``external_ned``). NED axes because the loads
that matter (current, buoyancy, a tether) are fixed in the earth frame while the vehicle
turns.

Estimator: at each control step the previous state and the commanded thrust are
propagated one step with the current estimate (the 4-DOF model, RK4 sub-steps as in the
MPC's shooting map); the velocity the vehicle actually reached differs by
J (d - d_hat) to first order, J = d nu_next / d d the one-step sensitivity (M4^-1 dt for an
undamped model; less on a stiff one, where drag damps the step), so
``J^-1 (nu_measured - nu_predicted)``, turned into NED, is the force error, and d_hat
moves by ``k = 1 - exp(-dt / tau)`` times that error: a first-order estimate with time
constant tau, which converges for any constant d (error x (1 - k) per step) and averages
the velocity noise of an estimated state. (With M4 / dt instead of J^-1 the stiff
``thesis`` preset covered 48 % of a step in one tau instead of 63 %.) The estimate is clipped per
axis to |B4| T_max, the most the four thrusters could push on that axis together (an
anti-windup bound, not an attainable wrench: at the surface stop or against a wall the
"disturbance" is not one the thrusters could cancel).
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from wievle_ocp.controllers.prediction import (
    N_DISTURBANCE,
    N_THRUST,
    propagated,
    rk4_substeps,
    sensitivity_substep,
    velocity_bounds,
)
from wievle_ocp.models.codegen import Evaluator, compiled
from wievle_ocp.models.dynamics import DOF4_IN_DOF6
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.rotations import ned_to_yaw, yaw_to_ned
from wievle_ocp.models.thrusters import thruster_geometry

_DOF4 = np.array(DOF4_IN_DOF6)   # the 4-DOF state inside the 6-DOF one


def body_disturbance(d_ned: np.ndarray, psi: float) -> np.ndarray:
    """d in the axes of a level vehicle at heading psi: [R(psi)^T [X, Y], Z, N]."""
    x, y = ned_to_yaw(psi, d_ned[0], d_ned[1])
    return np.array([x, y, d_ned[2], d_ned[3]])


class DisturbanceObserver:
    """Estimate of a constant NED force and yaw moment on the 4-DOF model.

    Parameters
    ----------
    params : VehicleParams
    dt : float
        Call period of the controller [s].
    time_constant_s : float
        tau of the estimate [s] (module docstring); 0 switches the observer off (the
        estimate stays zero).

    Attributes
    ----------
    enabled : bool
    gain : float
        k = 1 - exp(-dt / tau) (0 when off).
    estimate : (4,) array
        d_hat = [X, Y, Z] NED [N], N [N m].
    bound : (4,) array
        Largest |d| per axis the thrusters can cancel (the clip) [N, N m].
    """

    def __init__(self, params: VehicleParams, dt: float, time_constant_s: float) -> None:
        self.enabled, self.gain, self.bound, self._nu_max = observer_constants(
            params, dt, time_constant_s)
        self.dt = dt
        self._B4_inv = np.linalg.inv(thruster_geometry(params).B4)
        if self.enabled:
            self._step = Evaluator(compiled(observer_function(params, dt)))
        self.reset()

    def reset(self) -> None:
        """Zero estimate, no previous step."""
        self.estimate = np.zeros(N_DISTURBANCE)
        self._previous: tuple[np.ndarray, np.ndarray] | None = None

    def record(self, x_hat: np.ndarray, thrust: np.ndarray) -> None:
        """The 6-DOF state (12,) the command was computed from and the thrust [N] (4,)."""
        if self.enabled:
            x4 = np.asarray(x_hat, dtype=float)[_DOF4]
            # the RK4 sub-steps are stable only within the velocity bounds (as in the MPC)
            x4[4:8] = np.minimum(np.maximum(x4[4:8], -self._nu_max), self._nu_max)
            self._previous = (x4, np.asarray(thrust, dtype=float).copy())

    def update(self, x_hat: np.ndarray) -> np.ndarray:
        """Move the estimate with the new 6-DOF state x_hat (12,); returns d_hat (4,)."""
        if self._previous is None:
            return self.estimate
        x_prev, thrust = self._previous
        step = self._step
        step.args[0][:] = x_prev
        step.args[1][:] = thrust
        step.args[2][:] = self.estimate
        step()
        predicted, dnu_dthrust_t = step.res
        nu_error = np.asarray(x_hat, dtype=float)[_DOF4[4:]] - predicted[4:8]
        # d enters the 4-DOF model as the body wrench B4 T does: d nu+/d d_body = J B4^-1
        sensitivity = dnu_dthrust_t.T @ self._B4_inv
        fx, fy, fz, fn = np.linalg.solve(sensitivity, nu_error).tolist()
        # body -> NED at the mid-step heading (the force acted over the whole step)
        psi = 0.5 * (float(x_prev[3]) + float(predicted[3]))
        force_ned = np.array([*yaw_to_ned(psi, fx, fy), fz, fn])
        self.estimate = np.minimum(np.maximum(self.estimate + self.gain * force_ned,
                                              -self.bound), self.bound)
        return self.estimate


def observer_constants(params: VehicleParams, dt: float, time_constant_s: float
                       ) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """(enabled, gain k, clip bound per axis [N, N m], velocity clip of the recorded state
    [m/s, rad/s]) of the observer (module docstring) for a call period dt [s] and tau [s]."""
    if not dt > 0.0:
        raise ValueError(f"dt: must be > 0 s, got {dt}")
    if not time_constant_s >= 0.0:
        raise ValueError(f"disturbance_time_s: must be >= 0 s, got {time_constant_s}")
    enabled = time_constant_s > 0.0
    gain = 1.0 - math.exp(-dt / time_constant_s) if enabled else 0.0
    B4 = thruster_geometry(params).B4
    t = params.thrusters
    bound = np.abs(B4) @ np.full(4, max(t.t_fwd_n, -t.t_rev_n))
    return enabled, gain, bound, velocity_bounds(params)


@lru_cache(maxsize=32)
def observer_function(params: VehicleParams, dt: float) -> ca.Function:
    """The observer's one-step prediction: (x (8,), T (4,), d (4,)) ->
    (x_next (8,), d nu_next / d T (4, 4)).

    x_next is the MPC's shooting interval (:func:`wievle_ocp.controllers.prediction.shooting_map`,
    sub-steps for the velocity bounds); only dx+ / dT is propagated (4 sensitivity columns,
    the full Jacobians carry 9). Interpreted; :class:`DisturbanceObserver` compiles it, the MPCs
    generate it into their C step (:mod:`wievle_ocp.controllers.native`).
    """
    substeps = rk4_substeps(params, dt, velocity_bounds(params))
    sens, _ = sensitivity_substep(params, 4, dt / substeps, ())
    x, thrust, d = ca.MX.sym("x", 8), ca.MX.sym("T", N_THRUST), ca.MX.sym("d", N_DISTURBANCE)
    x_next, S = propagated(sens, substeps, x, ca.MX.zeros(8, N_THRUST), thrust, d)
    return ca.Function("observer_step", [x, thrust, d], [x_next, S[4:8, :]])
