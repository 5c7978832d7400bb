"""The per-step fast paths compute what the plain versions compute.

Compiled CasADi Functions (:mod:`wievle_ocp.models.codegen`) against the interpreted ones, and the
scalar output layer against NumPy's ``interp``.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wievle_ocp.controllers.disturbance import observer_function
from wievle_ocp.controllers.mpc_config import load_mpc_config
from wievle_ocp.controllers.nmpc import NonlinearMPC
from wievle_ocp.controllers.prediction import (
    external_wrench,
    rk4_substeps,
    shooting_map,
    velocity_bounds,
)
from wievle_ocp.models import load_params
from wievle_ocp.models.codegen import Evaluator, compiled
from wievle_ocp.models.dynamics import state_derivative
from wievle_ocp.models.integrators import rk4_step
from wievle_ocp.models.output_layer import OutputLayer, ThrustCurve, interp_scalar
from wievle_ocp.models.trim import HOVER_DEPTH_M, trim


def unrolled_interval(params, dof: int, dt: float, substeps: int):
    """The plain shooting interval: ``substeps`` RK4 steps written out as one expression."""
    n = 12 if dof == 6 else 8
    x, thrust, d = ca.SX.sym("x", n), ca.SX.sym("T", 4), ca.SX.sym("d", 4)
    f = ca.Function("f", [x, thrust, d], [state_derivative(
        params, x, thrust, ca.DM.zeros(3), dof, with_surface=False,
        external_ned=external_wrench(d))])
    x_next = x
    for _ in range(substeps):
        x_next = rk4_step(lambda s: f(s, thrust, d), x_next, dt / substeps)
    return x, thrust, d, x_next


@pytest.mark.parametrize("preset", ["thesis", "physical"])
@pytest.mark.parametrize("dof", [4, 6])
def test_the_propagated_sensitivities_are_the_derivatives_of_the_unrolled_interval(preset, dof):
    """The shooting map's Jacobians, propagated sub-step by sub-step through the RK4
    variational equation, equal CasADi's AD of the interval written out as one expression
    (a different computation of the same derivative: they differ by rounding only)."""
    params = load_params(preset)
    dt = 0.1
    substeps = rk4_substeps(params, dt, velocity_bounds(params))
    x, thrust, d, x_next = unrolled_interval(params, dof, dt, substeps)
    A, B = ca.jacobian(x_next, x), ca.jacobian(x_next, thrust)
    plain = ca.Function("plain", [x, thrust, d], [x_next, A, B, x_next - A @ x - B @ thrust])
    N = 3
    F_val, F_jac = shooting_map(params, dof, dt, substeps, N)
    n = x.numel()
    rng = np.random.default_rng(5)
    X = 0.3 * rng.normal(size=(n, N))
    X[2] += 5.0
    T = rng.uniform(-15.0, 40.0, (4, N))
    D = rng.normal(size=(4, N))
    value, dx, dT, const = (np.asarray(a) for a in F_jac(X, T, D))
    np.testing.assert_array_equal(np.asarray(F_val(X, T, D)), value)
    for k in range(N):
        want = [np.asarray(a) for a in plain(X[:, k], T[:, k], D[:, k])]
        got = [value[:, [k]], dx[:, k * n:(k + 1) * n], dT[:, 4 * k:4 * k + 4],
               const[:, [k]]]
        for g, w in zip(got, want, strict=True):
            np.testing.assert_allclose(g, w, rtol=1e-12, atol=1e-12)
    if dof == 4:   # the observer propagates only d x+ / d T
        observed = [np.asarray(a) for a in observer_function(params, dt)(X[:, 0], T[:, 0],
                                                                         D[:, 0])]
        want = [np.asarray(a) for a in plain(X[:, 0], T[:, 0], D[:, 0])]
        np.testing.assert_allclose(observed[0], want[0], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(observed[1], want[2][4:8], rtol=1e-12, atol=1e-12)


def test_a_compiled_casadi_function_equals_the_interpreted_one():
    params = load_params("physical")
    dt = 0.1
    substeps = rk4_substeps(params, dt, velocity_bounds(params))
    x, thrust, d, x_next = unrolled_interval(params, 4, dt, substeps)
    interpreted = ca.Function("F", [x, thrust, d], [x_next, ca.jacobian(x_next, thrust)])
    fast = compiled(interpreted)
    rng = np.random.default_rng(3)
    for _ in range(5):
        args = (np.r_[rng.normal(size=2), 5.0, rng.normal(size=5) * 0.3],
                rng.uniform(-15.0, 40.0, 4), rng.normal(size=4))
        for a, b in zip(interpreted(*args), fast(*args), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_the_mpc_c_step_evaluates_the_interpreted_shooting_map():
    """The shooting map inside the MPC's compiled step (controllers/native.py) is the
    interpreted CasADi map, to the last bit (same operations, no fast-math)."""
    params = load_params("physical")
    ctrl = NonlinearMPC(params, real_time=True)
    _, interpreted = shooting_map(params, 4, ctrl.dt, ctrl.substeps, ctrl.layout.N)
    in_library = ca.external("wv_F_jac", str(ctrl._native.library))
    rng = np.random.default_rng(4)
    N = ctrl.layout.N
    args = (np.r_[rng.normal(size=(2, N)), np.full((1, N), 5.0), 0.3 * rng.normal(size=(5, N))],
            rng.uniform(-15.0, 40.0, (4, N)), rng.normal(size=(4, N)))
    for a, b in zip(interpreted(*args), in_library(*args), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def _steps(ctrl: NonlinearMPC, x: np.ndarray, reference: np.ndarray, count: int,
           queue: object = None) -> list[np.ndarray]:
    thrusts = [ctrl.step(0.1 * k, x, reference) for k in range(1, count + 1)]
    if queue is not None:
        queue.put(thrusts)
    return thrusts


def test_a_forked_child_runs_the_parents_threaded_mpc():
    """fork() keeps only the calling thread: a 6-DOF MPC whose stage threads started (and
    ran) in the parent must step in the child without them (no hang) and give the
    parent's thrusts (studies fork worker processes)."""
    params = load_params("thesis")
    ctrl = NonlinearMPC(params, replace(load_mpc_config("thesis"), dof=6), real_time=True)
    x = trim(params, HOVER_DEPTH_M).require().x
    reference = np.array([1.0, 1.0, HOVER_DEPTH_M + 0.5, 0.3])
    ctrl.reset(x)
    _steps(ctrl, x, reference, 2)
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_steps, args=(ctrl, x, reference, 3, queue))
    child.start()
    try:
        in_child = queue.get(timeout=60.0)
    finally:
        child.join(timeout=10.0)
        if child.is_alive():
            child.kill()
    in_parent = _steps(ctrl, x, reference, 3)
    np.testing.assert_array_equal(np.array(in_child), np.array(in_parent))


def test_compiled_falls_back_to_the_interpreted_function_without_a_compiler(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    x = ca.SX.sym("x", 2)
    f = ca.Function("fallback_probe", [x], [ca.sin(x)])
    with pytest.warns(UserWarning, match="stays interpreted"):
        assert compiled(f) is f


def test_the_evaluator_uses_casadi_column_major_layout_and_rejects_sparse_outputs():
    x = ca.SX.sym("x", 3, 2)
    y = ca.SX.sym("y", 2)
    ev = Evaluator(ca.Function("layout_probe", [x, y], [x @ y, 2.0 * x]))
    X = np.arange(6.0).reshape(3, 2)
    ev.args[0][:] = X.T          # row j = column j of the (3, 2) matrix
    ev.args[1][:] = [1.0, -2.0]
    ev()
    np.testing.assert_array_equal(ev.res[0], X @ [1.0, -2.0])
    np.testing.assert_array_equal(ev.res[1].T, 2.0 * X)
    with pytest.raises(ValueError, match="not dense"):
        Evaluator(ca.Function("sparse_probe", [y], [ca.jacobian(ca.sin(y), y)]))


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-120.0, 120.0, allow_nan=False), min_size=4, max_size=4))
def test_the_scalar_output_layer_equals_the_array_methods(command):
    params = load_params("physical")
    t = params.thrusters
    for layer in (OutputLayer(params),
                  OutputLayer(params, esc_map=ThrustCurve.linear(t.t_fwd_n, t.t_rev_n))):
        layer.set_health(2, 0.5)
        sample = layer.apply(np.array(command))
        cmd = np.clip(command, layer.t_min, layer.t_max)
        pwm = layer.esc_map.pwm(cmd)
        np.testing.assert_array_equal(sample.thrust_cmd_n, cmd)
        np.testing.assert_array_equal(sample.pwm_us, pwm)
        np.testing.assert_array_equal(sample.thrust_target_n,
                                      layer.curve.thrust(pwm) * layer.health)


def test_interp_scalar_is_numpy_interp_at_knots_ends_and_nan():
    curve = ThrustCurve.t200("16v")
    xp, fp = curve.pwm_us.tolist(), curve.thrust_n.tolist()
    points = [*xp, xp[0] - 1.0, xp[-1] + 1.0, *np.linspace(xp[0], xp[-1], 997).tolist()]
    for p in points:
        assert interp_scalar(p, xp, fp) == np.interp(p, xp, fp)
    assert np.isnan(interp_scalar(float("nan"), xp, fp))
