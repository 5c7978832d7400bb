"""The C step itself (``controllers/native/``): its failure paths, through the test hooks.

The hooks exist only in a build with ``-DWV_TEST_HOOKS`` (:data:`TEST_HOOKS`); the oracle
is the same problem's library without them, fed the same calls.
"""

from __future__ import annotations

import ctypes
import gc
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp.controllers.native import (
    CFLAGS,
    WARNINGS,
    CompilerWarning,
    NativeBuildError,
    NativeProblem,
    NativeStep,
    compiler,
    run_compiler,
)
from wievle_ocp.export import ExportRequest, build_controller
from wievle_ocp.models.trim import HOVER_DEPTH_M

TOL_N = 1e-6
AHEAD = np.array([2.0, 1.0, HOVER_DEPTH_M + 0.5, 0.4])


def _at(x: float, y: float, yaw: float) -> np.ndarray:
    """At rest at (x, y) [m], hover depth, heading yaw [rad]."""
    return np.r_[x, y, HOVER_DEPTH_M, 0.0, 0.0, yaw, np.zeros(6)]


def _run(step: NativeStep, x0: np.ndarray, calls: int) -> None:
    step.reset(x0)
    for k in range(calls):
        step.step(0.1 * k, x0, AHEAD, False)


@pytest.mark.parametrize(("controller", "scenario"),
                         [("nmpc-rt", "pose-fig35"), ("mpc-linear", "mpc-corridor")])
def test_a_refused_matrix_update_is_sent_again(controller, scenario):
    """After the solver refused an update of its matrices, the next QP with those same
    matrices must send them again: the record of what the solver holds follows what it
    holds. Here the update of the first step after a reset is refused (the hook), the
    controller reset again and the step repeated: it must plan what a controller with the
    same history and no refusal plans (its solver holds the earlier run's matrices; a
    record updated before the update made the repeated step solve with those, off by
    newtons). mpc-linear: its rows turn with the heading in the corridor (walls), so the
    other heading of the earlier run gave DAQP other rows."""
    problem = build_controller(ExportRequest(controller, scenario=scenario)).problem
    hooked, plain = NativeStep(problem, test_hooks=True), NativeStep(problem)
    assert not hasattr(ctypes.CDLL(str(plain.library)), "wievle_ctrl_test_fail_next_update")
    start, earlier = _at(0.5, 0.2, 0.1), _at(-1.0, 0.6, 1.0)
    for step in (hooked, plain):
        _run(step, earlier, 3)   # the solver now holds matrices of another state
    hooked.reset(start)
    hooked.fail_next_update()
    code, _ = hooked.step(0.0, start, AHEAD, False)
    assert code == 1 and hooked.info()[0] == "fallback-hover"
    plain.reset(start)
    plain.step(0.0, start, AHEAD, False)
    for step in (hooked, plain):
        step.reset(start)
    (code, thrust), (plain_code, plain_thrust) = (
        step.step(0.0, start, AHEAD, False) for step in (hooked, plain))
    assert code == plain_code == 0
    np.testing.assert_allclose(thrust, plain_thrust, rtol=0.0, atol=TOL_N)
    np.testing.assert_allclose(hooked.plan()[0], plain.plan()[0], rtol=0.0, atol=TOL_N)


@pytest.mark.parametrize("controller", ["nmpc-rt", "nmpc-6dof-rt", "mpc-linear"])
def test_two_controllers_of_one_problem_share_nothing(controller):
    """Two controllers of the same problem in one process (one load of the library),
    stepped alternately on different runs, each give what one controller alone gives on
    its run: bit for bit (the same code on the same data; any state shared between them,
    as OSQP's generated workspace once was, would mix the runs)."""
    problem = build_controller(ExportRequest(controller, scenario="pose-fig35")).problem
    starts = (_at(0.5, 0.2, 0.1), _at(-1.0, 0.6, 1.0))
    alone = []
    for x0 in starts:   # each run by a new controller, alone (the others are gone)
        step = NativeStep(problem)
        step.reset(x0)
        alone.append([step.step(0.1 * k, x0, AHEAD, False)[1] for k in range(8)])
        del step
    first, second = NativeStep(problem), NativeStep(problem)
    for step, x0 in zip((first, second), starts, strict=True):
        step.reset(x0)
    together: list[list[np.ndarray]] = [[], []]
    for k in range(8):
        for i, (step, x0) in enumerate(zip((first, second), starts, strict=True)):
            together[i].append(step.step(0.1 * k, x0, AHEAD, False)[1])
    np.testing.assert_array_equal(np.array(together), np.array(alone))




@pytest.mark.parametrize("controller", ["nmpc", "mpc-linear"])
def test_two_controllers_step_at_once_in_two_threads(controller):
    """Two controllers of one problem, each stepped by its own thread at the same time
    (ctypes lets go of the GIL in the call): each gives what it gives alone. Every buffer
    of a step is its controller's; a buffer shared between them, as the step's static
    scratch arrays once were, would be written by both at once (nmpc: a full SQP, some
    milliseconds a step, so the two steps overlap)."""
    problem = build_controller(ExportRequest(controller, scenario="mpc-corridor")).problem
    starts = (_at(0.5, 0.2, 0.1), _at(-1.0, 0.6, 1.0))
    steps = [NativeStep(problem) for _ in starts]
    barrier = threading.Barrier(len(steps))

    def run(i: int) -> list[np.ndarray]:
        steps[i].reset(starts[i])
        barrier.wait()
        return [steps[i].step(0.1 * k, starts[i], AHEAD, False)[1] for k in range(12)]

    alone = [run_alone(problem, x0) for x0 in starts]
    with ThreadPoolExecutor(max_workers=len(steps)) as pool:
        together = list(pool.map(run, range(len(steps))))
    np.testing.assert_array_equal(np.array(together), np.array(alone))


def run_alone(problem: NativeProblem, x0: np.ndarray) -> list[np.ndarray]:
    """The thrusts of 12 steps from x0 of a new controller of the problem, alone."""
    step = NativeStep(problem)
    step.reset(x0)
    return [step.step(0.1 * k, x0, AHEAD, False)[1] for k in range(12)]


def _threads() -> int:
    """Threads of this process (Linux)."""
    return len(os.listdir("/proc/self/task"))


@pytest.mark.skipif(not os.path.isdir("/proc/self/task"), reason="needs Linux's /proc")
def test_stage_threads_that_cannot_start_leave_their_stages_to_the_step():
    """The 6-DOF MPC's step shares the shooting map's stages with a thread its controller
    starts. When the thread cannot start (pthread_create failing, here by the hook), the
    controller is still made and its step evaluates those stages itself: the same thrusts
    as a controller with its thread (a start assumed to have succeeded would leave the step
    waiting for a thread that never runs)."""
    problem = build_controller(ExportRequest("nmpc-6dof-rt", scenario="pose-fig35")).problem
    assert problem.defines["WV_STAGE_THREADS_DEFAULT"] == 2
    gc.collect()
    gc.disable()   # no other controller's threads end while they are counted
    try:
        before = _threads()
        threaded = NativeStep(problem, test_hooks=True)
        assert _threads() == before + 1
        threaded.fail_thread_starts(True)
        alone = NativeStep(problem, test_hooks=True)
        threaded.fail_thread_starts(False)
        assert _threads() == before + 1
    finally:
        gc.enable()
    x0 = _at(0.5, 0.2, 0.1)
    thrusts = []
    for step in (threaded, alone):
        step.reset(x0)
        thrusts.append([step.step(0.1 * k, x0, AHEAD, False)[1] for k in range(5)])
    np.testing.assert_array_equal(thrusts[0], thrusts[1])


def test_the_compilers_warnings_are_shown_and_an_undeclared_call_is_an_error(tmp_path):
    """Every compile of the step has WARNINGS: a warning reaches warnings.warn (it is not
    discarded with the compiler's output), and a call to an undeclared function, which a
    C99 compiler before GCC 14 accepts with a warning, fails the build."""
    warned, undeclared = tmp_path / "warned.c", tmp_path / "undeclared.c"
    warned.write_text("int f(int a) { int unused; return a; }\n")
    undeclared.write_text("int f(void) { return g(); }\n")
    flags = [compiler(), *CFLAGS, *WARNINGS, "-c", "-o", str(tmp_path / "x.o")]
    with pytest.warns(CompilerWarning, match=r"(?s)warned\.c: .*unused variable"):
        run_compiler([*flags, str(warned)], Path("warned.c"))
    with pytest.raises(NativeBuildError, match="implicit declaration of function"):
        run_compiler([*flags, str(undeclared)], Path("undeclared.c"))
