"""Tests for wievle_ocp.models.allocation (thesis allocation block, constrained allocator,
max_wrench)."""

from contextlib import AbstractContextManager
from types import SimpleNamespace
from unittest import mock

import numpy as np
import osqp
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from wievle_ocp.models.allocation import (
    AllocationResult,
    ConstrainedAllocator,
    max_wrench,
    torque2thrust_thesis,
)

S = np.sqrt(2.0) / 2.0
A_THESIS = np.array(
    [
        [0.5, 0.5, -0.5, -0.5],
        [0.5, -0.5, -0.5, 0.5],
        [S, S, S, S],
        [0.1, -0.1, 0.1, -0.1],
    ]
)
T_FWD = 53.2030
T_REV = -17.8487
THESIS_MIN = np.full(4, T_REV)
THESIS_MAX = np.full(4, T_FWD)
HOVER_TRIM = 41.0  # N per thruster (rho = 997)
HOVER_WRENCH = np.array([0.0, 0.0, 4 * S * HOVER_TRIM, 0.0])

# Asymmetric limits with thruster 3 (index 2) failed.
ASYM_MIN = np.array([-17.8487, -9.0, 0.0, -12.5])
ASYM_MAX = np.array([53.2030, 35.0, 0.0, 47.0])

LIMITS = {"thesis": (THESIS_MIN, THESIS_MAX), "asym_failed": (ASYM_MIN, ASYM_MAX)}
# One allocator per limit set, shared across examples (exercises the warm-started reuse).
ALLOCATORS = {name: ConstrainedAllocator(A_THESIS, lo, hi) for name, (lo, hi) in LIMITS.items()}

huge_wrenches = arrays(np.float64, 4, elements=st.floats(-500.0, 500.0))
box_fractions = arrays(np.float64, 4, elements=st.floats(0.01, 0.99))


# --- torque2thrust_thesis -------------------------------------------------------------------


def test_thesis_block_hover_gives_trim_on_every_thruster() -> None:
    t = torque2thrust_thesis(A_THESIS, HOVER_WRENCH, THESIS_MIN, THESIS_MAX)
    np.testing.assert_allclose(t, HOVER_TRIM, atol=1e-9)


def test_thesis_block_pure_yaw_drops_reverse_thrust_and_distorts_wrench() -> None:
    # A \ [0, 0, 0, 5] = [12.5, -12.5, 12.5, -12.5]: the negative pair is zeroed.
    t = torque2thrust_thesis(A_THESIS, [0.0, 0.0, 0.0, 5.0], THESIS_MIN, THESIS_MAX)
    np.testing.assert_allclose(t, [12.5, 0.0, 12.5, 0.0], atol=1e-9)
    achieved = A_THESIS @ t
    assert achieved[3] == pytest.approx(2.5)  # half the yaw moment
    assert achieved[2] == pytest.approx(25.0 * S)  # and a heave force nobody asked for


def test_thesis_block_saturates_at_t_max() -> None:
    t = torque2thrust_thesis(A_THESIS, [0.0, 0.0, 400.0, 0.0], THESIS_MIN, THESIS_MAX)
    np.testing.assert_array_equal(t, THESIS_MAX)


def test_thesis_block_singular_matrix_uses_least_squares() -> None:
    A_no_yaw = A_THESIS.copy()
    A_no_yaw[3] = 0.0
    t = torque2thrust_thesis(A_no_yaw, HOVER_WRENCH, THESIS_MIN, THESIS_MAX)
    np.testing.assert_allclose(t, HOVER_TRIM, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(tau=huge_wrenches)
def test_thesis_block_output_within_zero_and_t_max(tau: np.ndarray) -> None:
    t = torque2thrust_thesis(A_THESIS, tau, THESIS_MIN, THESIS_MAX)
    assert np.all(t >= 0.0)
    assert np.all(t <= THESIS_MAX)


# --- ConstrainedAllocator -------------------------------------------------------------------


@pytest.mark.parametrize("limits", sorted(LIMITS))
@settings(max_examples=200, deadline=None)
@given(tau=huge_wrenches)
def test_allocator_thrust_never_leaves_box(limits: str, tau: np.ndarray) -> None:
    lo, hi = LIMITS[limits]
    res = ALLOCATORS[limits].allocate(tau)
    assert np.all(res.thrust >= lo)
    assert np.all(res.thrust <= hi)
    np.testing.assert_allclose(res.wrench, A_THESIS @ res.thrust, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(res.error, res.wrench - res.requested)
    np.testing.assert_array_equal(res.requested, tau)


@pytest.mark.parametrize("limits", sorted(LIMITS))
@settings(max_examples=200, deadline=None)
@given(fractions=box_fractions)
def test_allocator_exact_when_attainable(limits: str, fractions: np.ndarray) -> None:
    lo, hi = LIMITS[limits]
    thrust = lo + fractions * (hi - lo)
    tau = A_THESIS @ thrust
    res = ALLOCATORS[limits].allocate(tau)
    np.testing.assert_allclose(res.wrench, tau, rtol=0, atol=1e-5)
    assert res.attainable
    assert res.status == "solved"
    # A_thesis is invertible, so the thrust is unique (thruster 3 is pinned at 0 when failed).
    np.testing.assert_allclose(res.thrust, thrust, rtol=0, atol=1e-4)


def test_allocator_has_no_effort_bias() -> None:
    # A fixed effort term ||T||^2 at 1e-6 alone would leave ~3e-4 N m of yaw error here.
    thrust = np.array([50.0, -15.0, 50.0, -15.0])
    res = ALLOCATORS["thesis"].allocate(A_THESIS @ thrust)
    np.testing.assert_allclose(res.wrench, A_THESIS @ thrust, rtol=0, atol=1e-9)
    np.testing.assert_allclose(res.thrust, thrust, rtol=0, atol=1e-9)


def test_allocator_hover_matches_thesis_block() -> None:
    res = ALLOCATORS["thesis"].allocate(HOVER_WRENCH)
    np.testing.assert_allclose(res.thrust, HOVER_TRIM, atol=1e-6)
    assert res.attainable


def test_allocator_pure_yaw_uses_reverse_thrust() -> None:
    res = ALLOCATORS["thesis"].allocate([0.0, 0.0, 0.0, 5.0])
    np.testing.assert_allclose(res.thrust, [12.5, -12.5, 12.5, -12.5], atol=1e-6)
    assert res.attainable


def test_allocator_singular_matrix_keeps_preferred_thrust_in_null_space() -> None:
    A_no_yaw = A_THESIS.copy()
    A_no_yaw[3] = 0.0
    pref = np.array([45.0, 40.0, 43.0, 38.0])
    alloc = ConstrainedAllocator(A_no_yaw, THESIS_MIN, THESIS_MAX, preferred_thrust=pref)
    tau = np.array([3.0, -2.0, 116.0, 0.0])
    res = alloc.allocate(tau)
    assert res.attainable
    np.testing.assert_allclose(res.wrench, tau, atol=1e-6)
    # [1, -1, 1, -1] (pure yaw) is invisible to A_no_yaw: that component stays as preferred.
    null = np.array([1.0, -1.0, 1.0, -1.0]) / 2.0
    assert res.thrust @ null == pytest.approx(pref @ null, abs=1e-6)


@pytest.mark.parametrize("limits", sorted(LIMITS))
def test_unattainable_wrench_is_reported(limits: str) -> None:
    tau = np.array([300.0, -250.0, 400.0, 60.0])
    res = ALLOCATORS[limits].allocate(tau)
    assert not res.attainable
    np.testing.assert_array_equal(res.error, res.wrench - res.requested)
    assert np.max(np.abs(res.error)) > 1.0


def test_heave_weighting_keeps_depth_when_surge_saturates() -> None:
    tau = np.array([200.0, 0.0, 116.0, 0.0])
    res = ALLOCATORS["thesis"].allocate(tau)
    assert not res.attainable
    assert res.wrench[0] < 30.0  # surge reduced from 200 N to what is available
    np.testing.assert_allclose(res.thrust[:2], T_FWD)  # thrusters 1 and 2 saturated
    assert abs(res.error[2]) < 1.5  # heave kept to ~1 %
    # Weighted-LS optimality with thrusters 3 and 4 free: heave err = surge err / (sqrt2 w_Z).
    assert res.error[2] == pytest.approx(res.error[0] / (np.sqrt(2.0) * 100.0), rel=1e-6)
    assert abs(res.wrench[1]) < 1e-6
    assert abs(res.wrench[3]) < 1e-6

    stiff = ConstrainedAllocator(
        A_THESIS, THESIS_MIN, THESIS_MAX, wrench_weights=(1.0, 1.0, 1000.0, 1.0)
    ).allocate(tau)
    assert abs(stiff.wrench[2] - 116.0) < 0.5

    even = ConstrainedAllocator(
        A_THESIS, THESIS_MIN, THESIS_MAX, wrench_weights=(1.0, 1.0, 1.0, 1.0)
    ).allocate(tau)
    assert even.wrench[2] < 116.0 - 50.0  # equal weights would sink the vehicle


@settings(max_examples=50, deadline=None)
@given(tau=huge_wrenches)
def test_set_limits_failed_thruster_outputs_zero(tau: np.ndarray) -> None:
    alloc = ConstrainedAllocator(A_THESIS, THESIS_MIN, THESIS_MAX)
    lo, hi = THESIS_MIN.copy(), THESIS_MAX.copy()
    lo[2] = hi[2] = 0.0  # thruster 3 failed
    alloc.set_limits(lo, hi)
    res = alloc.allocate(tau)
    assert res.thrust[2] == 0.0
    assert np.all(res.thrust >= lo)
    assert np.all(res.thrust <= hi)
    np.testing.assert_array_equal(alloc.t_min, lo)
    np.testing.assert_array_equal(alloc.t_max, hi)


def test_set_limits_back_to_healthy_restores_allocation() -> None:
    alloc = ConstrainedAllocator(A_THESIS, THESIS_MIN, THESIS_MAX)
    tau = A_THESIS @ np.array([30.0, 20.0, 10.0, 5.0])
    alloc.set_limits(ASYM_MIN, ASYM_MAX)
    assert alloc.allocate(tau).thrust[2] == 0.0
    alloc.set_limits(THESIS_MIN, THESIS_MAX)
    np.testing.assert_allclose(alloc.allocate(tau).thrust, [30.0, 20.0, 10.0, 5.0], atol=1e-6)


def _failing_solve(self: osqp.OSQP, raise_error: bool = False) -> SimpleNamespace:
    info = SimpleNamespace(status="maximum iterations reached")
    return SimpleNamespace(x=np.full(4, np.nan), y=np.full(4, np.nan), info=info)


def _osqp_fails() -> AbstractContextManager[object]:
    return mock.patch.object(osqp.OSQP, "solve", _failing_solve)


@pytest.mark.parametrize("limits", sorted(LIMITS))
@pytest.mark.parametrize(
    "tau", [[0.0, 0.0, 116.0, 0.0], [200.0, 0.0, 116.0, 0.0], [-80.0, 120.0, -300.0, 30.0]]
)
def test_fallback_when_osqp_fails(limits: str, tau: list[float]) -> None:
    lo, hi = LIMITS[limits]
    alloc = ConstrainedAllocator(A_THESIS, lo, hi)
    expected = alloc.allocate(tau)
    with _osqp_fails():
        res = alloc.allocate(tau)
    assert res.status == "lsq_linear fallback (osqp: maximum iterations reached)"
    assert np.all(res.thrust >= lo)
    assert np.all(res.thrust <= hi)
    np.testing.assert_allclose(res.wrench, expected.wrench, atol=1e-6)
    np.testing.assert_allclose(res.thrust, expected.thrust, atol=1e-6)  # A_thesis invertible
    assert res.attainable == expected.attainable


@settings(max_examples=150, deadline=None)
@given(
    A=arrays(np.float64, (4, 4), elements=st.floats(-2.0, 2.0)),
    lo=arrays(np.float64, 4, elements=st.floats(-30.0, 0.0)),
    hi=arrays(np.float64, 4, elements=st.floats(0.0, 60.0)),
    tau=arrays(np.float64, 4, elements=st.floats(-300.0, 300.0)),
)
def test_osqp_and_fallback_reach_the_same_optimum(
    A: np.ndarray, lo: np.ndarray, hi: np.ndarray, tau: np.ndarray
) -> None:
    # Two solver paths (OSQP vs. the BVLS fallback, both finished by the same exact
    # active-set step) on arbitrary geometry, incl. zero rows/columns and failed thrusters.
    weights = np.array([1.0, 1.0, 100.0, 1.0])
    alloc = ConstrainedAllocator(A, lo, hi, wrench_weights=tuple(weights))
    ours = alloc.allocate(tau)
    with _osqp_fails():
        ref = alloc.allocate(tau)
    assert ref.status.startswith("lsq_linear fallback")
    assert np.all((ours.thrust >= lo) & (ours.thrust <= hi))
    cost_ours = weights @ ours.error**2
    cost_ref = weights @ ref.error**2
    assert cost_ours == pytest.approx(cost_ref, rel=1e-6, abs=1e-6)
    assert ours.attainable == ref.attainable


def test_result_is_immutable() -> None:
    res = ALLOCATORS["thesis"].allocate(HOVER_WRENCH)
    assert isinstance(res, AllocationResult)
    with pytest.raises(ValueError, match="read-only"):
        res.thrust[0] = 0.0
    with pytest.raises(AttributeError):
        res.status = "x"  # type: ignore[misc]


# --- validation -----------------------------------------------------------------------------


def test_inverted_limits_rejected() -> None:
    lo, hi = THESIS_MIN.copy(), THESIS_MAX.copy()
    lo[2], hi[2] = 5.0, 1.0
    msg = r"inverted thrust limits: t_min\[2\] = 5.0 > t_max\[2\] = 1.0"
    with pytest.raises(ValueError, match=msg):
        ConstrainedAllocator(A_THESIS, lo, hi)
    with pytest.raises(ValueError, match=msg):
        ALLOCATORS["thesis"].set_limits(lo, hi)
    with pytest.raises(ValueError, match=msg):
        torque2thrust_thesis(A_THESIS, HOVER_WRENCH, lo, hi)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A": np.ones((3, 4))}, r"A must have shape \(4, 4\)"),
        ({"A": np.full((4, 4), np.nan)}, "A must be finite"),
        ({"t_min": np.zeros(3)}, r"t_min must have shape \(4,\)"),
        ({"t_max": [1.0, 1.0, np.inf, 1.0]}, "t_max must be finite"),
        ({"wrench_weights": (1.0, 1.0, 0.0, 1.0)}, "wrench_weights must be positive"),
        ({"wrench_weights": (1.0, 1.0)}, r"wrench_weights must have shape \(4,\)"),
        ({"effort_weight": 0.0}, "effort_weight must be positive"),
        ({"preferred_thrust": np.zeros(5)}, r"preferred_thrust must have shape \(4,\)"),
    ],
)
def test_constructor_validation(kwargs: dict, match: str) -> None:
    args = {"A": A_THESIS, "t_min": THESIS_MIN, "t_max": THESIS_MAX, **kwargs}
    A, t_min, t_max = args.pop("A"), args.pop("t_min"), args.pop("t_max")
    with pytest.raises(ValueError, match=match):
        ConstrainedAllocator(A, t_min, t_max, **args)


@pytest.mark.parametrize(
    ("tau", "match"),
    [
        ([0.0, 0.0, np.nan, 0.0], "tau must be finite"),
        ([0.0, 0.0, 116.0], r"tau must have shape \(4,\)"),
        (np.zeros((4, 1)), r"tau must have shape \(4,\)"),
    ],
)
def test_tau_validation(tau: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ALLOCATORS["thesis"].allocate(tau)
    with pytest.raises(ValueError, match=match):
        torque2thrust_thesis(A_THESIS, tau, THESIS_MIN, THESIS_MAX)


# --- max_wrench -----------------------------------------------------------------------------


def test_max_surge_at_hover_thesis_1026() -> None:
    # Thesis eqs. 30-31: rho = 1026, trim 42.4313 N -> 21.54 N of extra surge at hover.
    trim = 42.4313
    s = max_wrench(A_THESIS, THESIS_MIN - trim, THESIS_MAX - trim, [1.0, 0.0, 0.0, 0.0])
    assert s == pytest.approx(21.54, abs=0.01)


def test_max_surge_at_hover_rho_997() -> None:
    # Thrusters 1, 2 go to T_FWD while 3, 4 decrease equally: surge = 2 (T_FWD - trim).
    s = max_wrench(A_THESIS, THESIS_MIN - HOVER_TRIM, THESIS_MAX - HOVER_TRIM, [1.0, 0.0, 0.0, 0.0])
    assert s == pytest.approx(2.0 * (T_FWD - HOVER_TRIM), abs=1e-6)


def test_max_wrench_agrees_with_allocator_attainability() -> None:
    trim = np.full(4, HOVER_TRIM)
    direction = np.array([0.6, -0.8, 0.0, 0.0])
    s = max_wrench(A_THESIS, THESIS_MIN - trim, THESIS_MAX - trim, direction)
    assert s > 0.0
    base = A_THESIS @ trim
    assert ALLOCATORS["thesis"].allocate(base + (s - 1e-3) * direction).attainable
    assert not ALLOCATORS["thesis"].allocate(base + (s + 1e-2) * direction).attainable


def test_max_wrench_without_authority_is_zero() -> None:
    A_no_yaw = A_THESIS.copy()
    A_no_yaw[3] = 0.0
    assert max_wrench(A_no_yaw, THESIS_MIN, THESIS_MAX, [0.0, 0.0, 0.0, 1.0]) == 0.0


def test_max_wrench_validation() -> None:
    with pytest.raises(ValueError, match="direction must be nonzero"):
        max_wrench(A_THESIS, THESIS_MIN, THESIS_MAX, np.zeros(4))
    with pytest.raises(ValueError, match=r"direction must have shape \(4,\)"):
        max_wrench(A_THESIS, THESIS_MIN, THESIS_MAX, [1.0, 0.0])
    with pytest.raises(ValueError, match="no multiple of direction"):
        # A box excluding zero thrust whose wrenches never line up with pure yaw.
        max_wrench(A_THESIS, np.full(4, 1.0), np.full(4, 2.0), [0.0, 0.0, 0.0, 1.0])
