"""The prediction model the MPCs and the disturbance observer share: RK4 shooting map.

One shooting interval of dt is ``substeps`` explicit RK4 steps of the fully submerged
CasADi model (:func:`wievle_ocp.models.dynamics.state_derivative`, no current) with a constant
external NED force and yaw moment d (:mod:`wievle_ocp.controllers.disturbance`; zero without the
observer). The thesis preset is stiff (quadratic drag 70.5 |v| v N on 2.27 kg; yaw drag
4.76 |r| r N m on 0.051 kg m^2), so the sub-steps are chosen from the largest damping rate
at the prediction's velocity bounds (:func:`rk4_substeps`).

The Jacobians are propagated sub-step by sub-step (:func:`sensitivity_substep`) rather than
differentiated through the interval's unrolled expression. The derivative is the same (to
rounding, ``tests/test_fast_paths.py``), but the generated C holds one sub-step's code,
called once per sub-step. Unrolled, the 6-DOF interval's Jacobian was 3 MB of straight-line
code: it ran from outside the instruction cache, at 5.7 ms per 20 stages, and took GCC
35-46 s. Now it is 0.19 MB, runs in 1.5 ms (both through ``casadi.external``; about 1.0 ms
inside the MPC's C step) and compiles in 1.6 s. The 4-DOF map went from 0.55 to 0.36 ms in
the same measurement, and from 19 s to 0.5 s of GCC (docs/mpc.md, "Measured").

The maps are built once per process for each vehicle and rate, like the velocity bounds;
the MPCs run them as generated C (:mod:`wievle_ocp.controllers.native`).
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from wievle_ocp.models.authority import attainable_wrench
from wievle_ocp.models.dynamics import state_derivative
from wievle_ocp.models.integrators import rk4_step
from wievle_ocp.models.params import VehicleParams
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim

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
    """The shooting map F at N stages at once, alone and with its Jacobians (interpreted:
    the nonlinear MPC generates them into its C step, :mod:`wievle_ocp.controllers.native`).

    F is ``substeps`` RK4 steps of dt / substeps (:func:`rk4_substep`), and its Jacobians
    are propagated through the same sub-steps (:func:`sensitivity_substep`): the generated
    C is a loop calling one sub-step's code, not the interval's expression unrolled (module
    docstring).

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
    n = _n_states(dof)
    h = dt / substeps
    step = rk4_substep(params, dof, h)
    sens, free = sensitivity_substep(params, dof, h, tuple(range(n)))
    x, thrust, d = ca.MX.sym("x", n), ca.MX.sym("T", N_THRUST), ca.MX.sym("d", N_DISTURBANCE)
    value = x
    for _ in range(substeps):
        value = step(value, thrust, d)
    F = ca.Function("F", [x, thrust, d], [value])
    # A state nothing depends on (a position) keeps its unit column in dF/dx.
    unit = np.eye(n)
    S = ca.horzcat(unit[:, list(free)], np.zeros((n, N_THRUST)))
    x_end, S = propagated(sens, substeps, x, S, thrust, d)
    columns = iter(ca.horzsplit(S[:, :len(free)]))
    A = ca.horzcat(*[next(columns) if i in free else ca.MX(unit[:, i]) for i in range(n)])
    B = S[:, len(free):]
    F_jac = ca.Function("F_jac", [x, thrust, d], [x_end, A, B, x_end - A @ x - B @ thrust])
    return renamed(F.map(N, "serial"), "wv_F_val"), renamed(F_jac.map(N, "serial"), "wv_F_jac")


def propagated(sens: ca.Function, substeps: int, x: ca.MX, S: ca.MX, thrust: ca.MX,
               d: ca.MX) -> tuple[ca.MX, ca.MX]:
    """The state and sensitivities after ``substeps`` calls of a sub-step Function of
    :func:`sensitivity_substep` from (x, S) under constant T and d."""
    for _ in range(substeps):
        x, S = sens(x, S, thrust, d)
    return x, S


def renamed(function: ca.Function, name: str) -> ca.Function:
    """The same Function under another name (the C symbol it is generated as)."""
    args = function.mx_in()
    out = function.call(args)
    return ca.Function(name, args, out, function.name_in(), function.name_out())


def _n_states(dof: int) -> int:
    return 12 if dof == 6 else 8


def _derivative(params: VehicleParams, dof: int) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX]:
    """x (n,), T (4,), d (4,) and x_dot of the fully submerged model (no current) under the
    disturbance d (module docstring); n = 8 for ``dof`` 4, 12 for 6."""
    x = ca.SX.sym("x", _n_states(dof))
    thrust = ca.SX.sym("T", N_THRUST)
    d = ca.SX.sym("d", N_DISTURBANCE)
    x_dot = state_derivative(params, x, thrust, ca.DM.zeros(3), dof, with_surface=False,
                             external_ned=external_wrench(d))
    return x, thrust, d, x_dot


@lru_cache(maxsize=32)
def rk4_substep(params: VehicleParams, dof: int, h: float) -> ca.Function:
    """One RK4 step of h [s] of the prediction model: (x (n,), T (4,), d (4,)) -> x+."""
    x, thrust, d, x_dot = _derivative(params, dof)
    f = ca.Function("f", [x, thrust, d], [x_dot])
    return ca.Function("rk4_substep", [x, thrust, d],
                       [rk4_step(lambda s: f(s, thrust, d), x, h)], {"cse": True})


@lru_cache(maxsize=32)
def sensitivity_substep(params: VehicleParams, dof: int, h: float, wrt: tuple[int, ...]
                        ) -> tuple[ca.Function, tuple[int, ...]]:
    """One RK4 step of h [s] with the forward sensitivities of its end state.

    Returns the Function ``rk4_sensitivity``: (x (n,), S (n, k + 4), T (4,), d (4,)) ->
    (x+, S+), and the k states of ``wrt`` it differentiates with respect to: those the
    derivative depends on (a position does not, so its column of dx/dx0 stays a unit
    column). S = d x / d (x0[free], T); S+ = d x+ / d (x0[free], T).

    S+ is RK4 applied to the variational equation S_dot = f_x S + f_T [0 I] alongside x,
    which is the exact derivative of the RK4 step: differentiating the stages of an
    explicit Runge-Kutta method gives the same method on the variational equation
    (internal numerical differentiation, Bock 1981; Hairer, Norsett & Wanner 1993,
    sec. II.14). Forming f_x once per stage and multiplying its sparse rows into S costs
    about as many operations as differentiating the sub-step by AD, but as one sub-step's
    code it stays in the instruction cache when called for every sub-step (docs/mpc.md).
    """
    x, thrust, d, x_dot = _derivative(params, dof)
    free = tuple(i for i in wrt if ca.depends_on(x_dot, x[i]))
    n, k = x.numel(), len(free)
    S = ca.SX.sym("S", n, k + N_THRUST)
    f_x = ca.jacobian(x_dot, x)
    f_T = ca.jacobian(x_dot, thrust)
    thrust_seed = ca.horzcat(ca.SX.zeros(N_THRUST, k), ca.SX.eye(N_THRUST))
    augmented = ca.vertcat(x, ca.vec(S))
    f_aug = ca.Function("f_aug", [augmented, thrust, d], [ca.vertcat(
        x_dot, ca.vec(f_x @ S + f_T @ thrust_seed))])
    end = rk4_step(lambda a: f_aug(a, thrust, d), augmented, h)
    return ca.Function("rk4_sensitivity", [x, S, thrust, d],
                       [end[:n], ca.reshape(end[n:], n, k + N_THRUST)], {"cse": True}), free
