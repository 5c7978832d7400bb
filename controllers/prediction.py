"""The prediction model the MPCs and the disturbance observer share: RK4 shooting map.

One shooting interval of dt is ``substeps`` explicit RK4 steps of the fully submerged
CasADi model (:func:`models.dynamics.state_derivative`, no current) with a constant
external NED force and yaw moment d (:mod:`controllers.disturbance`; zero without the
observer). The thesis preset is stiff (quadratic drag 70.5 |v| v N on 2.27 kg; yaw drag
4.76 |r| r N m on 0.051 kg m^2), so the sub-steps are chosen from the largest damping rate
at the prediction's velocity bounds (:func:`rk4_substeps`).

The maps are built once per process for each vehicle and rate, like the velocity bounds;
the MPCs run them as generated C (:mod:`controllers.native`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from models.authority import attainable_wrench
from models.dynamics import state_derivative
from models.integrators import rk4_step
from models.params import VehicleParams
from models.trim import HOVER_DEPTH_M, trim

N_THRUST = 4
N_DISTURBANCE = 4
RK4_STABLE_H_LAMBDA = 2.0


def external_wrench(d: ca.SX) -> ca.SX:
    """The 6-vector [X, Y, Z, 0, 0, N] (NED force and moment) of a 4-DOF disturbance d."""
    return ca.vertcat(d[0], d[1], d[2], 0, 0, d[3])


def velocity_bounds(params: VehicleParams) -> np.ndarray:
    """Bounds on [u, v, w, r] [m/s, rad/s]: twice the steady speeds the thrusters hold."""
    return np.array(_velocity_bounds(params))


@lru_cache(maxsize=32)
def _velocity_bounds(params: VehicleParams) -> tuple[float, float, float, float]:
    speeds = attainable_wrench(params, trim(params, HOVER_DEPTH_M).require()).steady_speed
    v_max = 2.0 * max(speeds["surge"], speeds["sway"], speeds["heave_down"], speeds["heave_up"])
    return v_max, v_max, v_max, 2.0 * speeds["yaw_nm"]


def rk4_substeps(params: VehicleParams, dt: float, nu_max: np.ndarray) -> int:
    """Sub-steps M per interval so that RK4 stays stable at the velocity bounds.

    lambda_max is the largest damping rate d(drag)/d(velocity) / inertia on any axis:
    (2 k_F v_max + d_lin) / m for translation (quadratic drag's slope is 2 k |v|) and
    (2 k_M r_max + d_lin) / I_zz for yaw; M = ceil(dt lambda_max / 2).
    """
    M = params.M
    lin = params.drag.linear_damping
    k_f = params.force_drag_gain * (2.0 * nu_max[0] if params.drag.law == "quadratic" else 1.0)
    rates = [(k_f + lin[i]) / M[i, i] for i in range(3)]
    rates.append((2.0 * params.moment_drag_gain * nu_max[3] + lin[5]) / M[5, 5])
    return max(1, math.ceil(dt * max(rates) / RK4_STABLE_H_LAMBDA))


@lru_cache(maxsize=32)
def shooting_map(params: VehicleParams, dof: int, dt: float, substeps: int, N: int
                 ) -> tuple[ca.Function, ca.Function]:
    """The shooting map F (:func:`shooting_expression`) at N stages at once, alone and with
    its Jacobians (interpreted: the nonlinear MPC generates them into its C step,
    :mod:`controllers.native`).

    Returns
    -------
    F_val : casadi.Function
        ``wv_F_val``: (X (n, N), T (4, N), d (4, N)) -> F (n, N); the MPCs pass the same d
        at every stage.
    F_jac : casadi.Function
        ``wv_F_jac``: (X, T, d) -> (F, dF/dx (n, n N), dF/dT (n, 4 N), F_0 (n, N)),
        Jacobians horizontally concatenated; F_0 = F - dF/dx x - dF/dT T is the constant
        of the linearisation F(x + dx, T + dT) ~ F_0 + dF/dx (x + dx) + dF/dT (T + dT).
    """
    x, thrust, d, x_next = shooting_expression(params, dof, dt, substeps)
    # Reverse-mode AD (ad_weight 1): n adjoint sweeps for the n outputs instead of n + 4
    # forward ones; the generated Jacobian map is 27 % (4-DOF) and 18 % (6-DOF) shorter
    # on the thesis preset (CasADi instruction counts).
    F = ca.Function("F", [x, thrust, d], [x_next],
                    {"cse": True, "ad_weight": 1.0, "ad_weight_sp": 1.0})
    jac = F.factory("F_sens", ["i0", "i1", "i2"], ["o0", "jac:o0:i0", "jac:o0:i1"])
    value, A, B = jac(x, thrust, d)
    A, B = ca.densify(A), ca.densify(B)
    F_jac = ca.Function("F_jac", [x, thrust, d], [value, A, B, value - A @ x - B @ thrust],
                        {"cse": True})
    return renamed(F.map(N, "serial"), "wv_F_val"), renamed(F_jac.map(N, "serial"), "wv_F_jac")


def renamed(function: ca.Function, name: str) -> ca.Function:
    """The same Function under another name (the C symbol it is generated as)."""
    args = function.mx_in()
    out = function.call(args)
    return ca.Function(name, args, out, function.name_in(), function.name_out())


def shooting_expression(params: VehicleParams, dof: int, dt: float, substeps: int
                        ) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """One shooting interval, symbolic: x (n,), T (4,), d (4,) and the expression F(x, T, d).

    F is ``substeps`` RK4 steps of the fully submerged model (no current) under the
    disturbance d (module docstring); n = 8 for ``dof`` 4, 12 for 6.
    """
    n = 12 if dof == 6 else 8
    x = ca.SX.sym("x", n)
    thrust = ca.SX.sym("T", N_THRUST)
    d = ca.SX.sym("d", N_DISTURBANCE)
    f = ca.Function("f", [x, thrust, d], [state_derivative(
        params, x, thrust, ca.DM.zeros(3), dof, with_surface=False,
        external_ned=external_wrench(d))])
    x_next = x
    for _ in range(substeps):
        x_next = rk4_step(lambda s: f(s, thrust, d), x_next, dt / substeps)
    return x, thrust, d, x_next
