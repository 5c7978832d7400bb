"""The simulated plant: fixed-step RK4 of the 6-DOF model plus the thrust lag.

One call of the plant Function advances one harness tick of ``n_sub`` RK4 sub-steps,
unrolled into a single CasADi SX graph: one Python -> CasADi call per tick, and CasADi's
common-subexpression elimination across the sub-steps. A command that reaches the
thrusters inside the tick (a computation delay, :mod:`wievle_ocp.compute`) switches the
thrust target at a sub-step given as an input, so one Function serves every delay.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from wievle_ocp.models.codegen import compiled
from wievle_ocp.models.dynamics import state_derivative
from wievle_ocp.models.integrators import rk4_step
from wievle_ocp.models.params import VehicleParams, load_params, preset_names


@lru_cache(maxsize=32)
def plant_step_function(params: VehicleParams, dt: float, n_sub: int, jit: bool = False
                        ) -> ca.Function:
    """Plant advance over one harness tick (cached per parameters and rates).

    Parameters
    ----------
    params : VehicleParams
    dt : float
        Tick [s].
    n_sub : int
        RK4 sub-steps per interval (step dt / n_sub; >= 2 ms keeps the stiff ``thesis``
        preset, time constants near 30 ms, well inside RK4's stability region).
    jit : bool
        Compile the Function to C with the system compiler, cached on disk
        (:func:`wievle_ocp.models.codegen.compiled`: about 1.4 s once per parameter set and rates
        for 10 sub-steps, then about 4 us per call instead of 25 us; ``wievle bench sim``
        compares them).

    Returns
    -------
    casadi.Function
        ``(x, T_act, T_old, T_new, k_switch, v_c) -> (x_next, T_act_next)``: 6-DOF
        state (12,), thrust the thrusters give now (4,), the thrust they are driven
        towards during the sub-steps before ``k_switch`` (4,) and from it on (4,), the
        switch sub-step (0 .. n_sub; 0: T_new over the whole tick), NED current (3,). The
        lag T_act_dot = (T_target - T_act) / tau is integrated with the body (tau =
        ``thrusters.lag_s``; 0 means T_act = T_target).
    """
    if n_sub < 1:
        raise ValueError(f"n_sub: must be >= 1, got {n_sub}")
    x = ca.SX.sym("x", 12)
    t_act = ca.SX.sym("T_act", 4)
    t_old = ca.SX.sym("T_old", 4)
    t_new = ca.SX.sym("T_new", 4)
    k_switch = ca.SX.sym("k_switch")
    v_c = ca.SX.sym("v_c", 3)
    t_target = ca.SX.sym("T_target", 4)
    tau = params.thrusters.lag_s
    h = dt / n_sub
    # sub-step i is driven by T_old while i < k_switch, by T_new from then on
    targets = [ca.if_else(i < k_switch, t_old, t_new) for i in range(n_sub)]
    if tau > 0.0:
        z = ca.SX.sym("z", 16)
        z_dot = ca.vertcat(state_derivative(params, z[0:12], z[12:16], v_c),
                           (t_target - z[12:16]) / tau)
        f = ca.Function("f", [z, t_target, v_c], [z_dot])
        state = ca.vertcat(x, t_act)
        for target in targets:
            state = rk4_step(lambda s, target=target: f(s, target, v_c), state, h)
        x_next, t_next = state[0:12], state[12:16]
    else:
        f = ca.Function("f", [x, t_target, v_c], [state_derivative(params, x, t_target, v_c)])
        x_next = x
        for target in targets:
            x_next = rk4_step(lambda s, target=target: f(s, target, v_c), x_next, h)
        t_next = targets[-1]
    function = ca.Function("plant_step", [x, t_act, t_old, t_new, k_switch, v_c],
                           [x_next, t_next], ["x", "T_act", "T_old", "T_new", "k_switch", "v_c"],
                           ["x_next", "T_act_next"])
    return compiled(function) if jit else function


def is_preset(params: VehicleParams) -> bool:
    """Whether ``params`` is a built-in preset as shipped (no overrides): a plant flown
    again and again, worth compiling once (``simulate(jit=None)``)."""
    return params in _presets()


@lru_cache(maxsize=1)
def _presets() -> tuple[VehicleParams, ...]:
    return tuple(load_params(name) for name in preset_names())


class PlantStepper:
    """Zero-copy evaluation of the plant Function on preallocated NumPy buffers.

    CasADi's ``Function.buffer`` binds the arrays once, avoiding the ~10 us per-argument
    conversion of an ordinary call: at 100 Hz control that is most of the harness's cost.

    Attributes
    ----------
    x : (12,) array
        Plant state, advanced in place by :meth:`step`.
    thrust_act : (4,) array
        Thrust the thrusters give [N], advanced in place.
    thrust_old, thrust_new : (4,) array
        Set before :meth:`step`: the thrust the thrusters are driven towards [N] before
        and from the sub-step ``switch`` on.
    switch : (1,) array
        The sub-step at which ``thrust_new`` takes over (0: the whole tick).
    current : (3,) array
        NED water velocity [m/s].
    """

    def __init__(self, params: VehicleParams, dt: float, n_sub: int, jit: bool = False
                 ) -> None:
        self.function = plant_step_function(params, dt, n_sub, jit)
        self.x = np.zeros(12)
        self.thrust_act = np.zeros(4)
        self.thrust_old = np.zeros(4)
        self.thrust_new = np.zeros(4)
        self.switch = np.zeros(1)
        self.current = np.zeros(3)
        self._x_next = np.zeros(12)
        self._thrust_next = np.zeros(4)
        buffer, self._evaluate = self.function.buffer()
        for i, arr in enumerate((self.x, self.thrust_act, self.thrust_old, self.thrust_new,
                                 self.switch, self.current)):
            buffer.set_arg(i, memoryview(arr))
        buffer.set_res(0, memoryview(self._x_next))
        buffer.set_res(1, memoryview(self._thrust_next))
        self._buffer = buffer  # keep the bindings alive

    def step(self) -> None:
        """Advance ``x`` and ``thrust_act`` by one tick."""
        self._evaluate()
        self.x[:] = self._x_next
        self.thrust_act[:] = self._thrust_next
