"""``wievle export``: the C project builds alone and computes the Python controller's thrusts.

The oracle is the Python controller in a closed-loop run of the harness: the states and
references it was called with are fed, line by line, to the exported example program
built with ``make`` in a temporary directory, and every thrust must agree to 1e-6 N,
through injected solver failures (fallback steps) and with a dead thruster. Two exports
link into one program (each under its own prefix), and the CMake build is the Makefile's.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from wievle_ocp.cli import main
from wievle_ocp.controllers.horizon import HorizonController
from wievle_ocp.controllers.native import CFLAGS, compile_jobs, library_path, object_path
from wievle_ocp.export import ExportRequest, build_controller, export
from wievle_ocp.results import SimResult
from wievle_ocp.scenario import load_scenario
from wievle_ocp.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("make") is None, reason="needs make")

TOL_N = 1e-6
FAILED_CALLS = {25, 26, 27}   # a fallback-shifted streak in the middle of the approach
DEAD = np.array([1.0, 1.0, 1.0, 0.0])


class Recorder:
    """Passes the harness's calls to a controller and keeps (t, x_hat, reference, thrust)."""

    def __init__(self, inner: HorizonController) -> None:
        self.inner = inner
        self.name, self.dt = inner.name, inner.dt
        self.lines: list[np.ndarray] = []
        self.thrust: list[np.ndarray] = []
        self.statuses: list[str] = []

    def reset(self, x0: np.ndarray) -> None:
        self.inner.reset(x0)

    def step(self, t: float, x_hat: np.ndarray, reference: np.ndarray) -> np.ndarray:
        thrust = self.inner.step(t, x_hat, reference)
        self.lines.append(np.r_[t, x_hat, reference])
        self.thrust.append(thrust)
        self.statuses.append(self.inner.last_status)
        return thrust


def build(request: ExportRequest, folder: Path, full: bool, *make_args: str) -> Path:
    """Export and ``make`` (with ``make_args``). Unless ``full``, the objects the Python
    controller's library was linked from (the same text, flags and compiler:
    controllers/native.py) are put where make expects them, so make compiles only the
    step's own files (their public names are under the export's prefix, not the Python
    build's) and the example program, and links."""
    export(request, folder)
    prefix = request.c_prefix()
    if not full:
        for source, headers, flags in compile_jobs(folder, prefix=prefix):
            cached = object_path(source, headers, flags)
            if cached.is_file():
                shutil.copyfile(cached, source.with_suffix(".o"))
                source.with_suffix(".o").touch()
    subprocess.run(["make", "-j2", "-C", str(folder), *make_args], check=True,
                   capture_output=True)
    return folder / f"{prefix}_ctrl_example"


def run_example(program: Path, lines: np.ndarray, *args: str) -> np.ndarray:
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in lines) + "\n"
    done = subprocess.run([str(program), *args], input=text, capture_output=True, text=True,
                          check=True)
    return np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])


def fly(request: ExportRequest, health: np.ndarray | None = None
        ) -> tuple[Recorder, SimResult]:
    """The Python controller of the export in the request's scenario (injected failures)."""
    ctrl = build_controller(request)
    if health is not None:
        ctrl.set_health(health)
    ctrl.inject_failures(FAILED_CALLS)
    recorder = Recorder(ctrl)
    return recorder, simulate(load_scenario(request.scenario), recorder)


# Every MPC on pose-fig35 and on mpc-corridor (its walls and blocks).
CASES = [(controller, scenario) for scenario in ("pose-fig35", "mpc-corridor")
         for controller in ("nmpc-rt", "nmpc", "nmpc-6dof-rt", "mpc-linear")]


@pytest.mark.parametrize(("controller", "scenario"), CASES)
def test_the_export_returns_the_python_controllers_thrusts(controller, scenario, tmp_path):
    request = ExportRequest(controller, scenario=scenario)
    recorder, result = fly(request)
    # two cases build from nothing (the generated model code of a controller compiles in
    # a second or two); the others reuse the objects the Python library was linked from
    program = build(request, tmp_path / "export",
                    full=scenario == "pose-fig35" and controller in ("mpc-linear", "nmpc-rt"))
    out = run_example(program, np.array(recorder.lines), "--fail",
                      ",".join(map(str, sorted(FAILED_CALLS))))
    python = np.array(recorder.thrust)
    assert out.shape == (len(python), 5)
    status = out[:, 0].astype(int)
    # the same steps fell back in both: the injected failures and any failed QP
    python_fallback = np.array([s.startswith("fallback") for s in recorder.statuses])
    np.testing.assert_array_equal(status == 1, python_fallback)
    assert FAILED_CALLS <= set(np.flatnonzero(python_fallback))
    np.testing.assert_allclose(out[:, 1:], python, rtol=0.0, atol=TOL_N)
    # and the controller does its job through the failures: thrust within the limits,
    # the target reached (the thesis pose tolerances), the hull clear of the walls
    t = build_controller(request).params.thrusters
    assert python.min() >= t.t_rev_n - TOL_N and python.max() <= t.t_fwd_n + TOL_N
    x, ref = result.x[-1], result.reference[-1]
    assert np.linalg.norm(x[0:3] - ref[0:3]) < 0.05
    assert abs(np.degrees(np.arctan2(np.sin(x[5] - ref[3]), np.cos(x[5] - ref[3])))) < 1.0
    sc = load_scenario(scenario)
    assert sc.environment.clearance(result.x[:, 0:2], sc.vehicle_params().hull.radius_m
                                    ).min() >= 0.0


@pytest.mark.parametrize(("controller", "threads"), [("nmpc-6dof-rt", 3), ("nmpc", 2)])
def test_the_thrusts_do_not_depend_on_the_stage_threads(controller, threads, tmp_path):
    """The shooting map's stages shared among another number of threads than the Python
    controller's (nmpc-6dof-rt: 2, split 10 / 10 here 6 / 7 / 7; nmpc: 1, here 2, through
    every SQP iteration and fallback) give its thrusts (controllers/native/wievle_ctrl.c)."""
    request = ExportRequest(controller, scenario="pose-fig35")
    recorder, _ = fly(request)
    flags = " ".join((*CFLAGS, f"-DWV_STAGE_THREADS={threads}"))
    program = build(request, tmp_path / "export", True, f"CFLAGS={flags}")
    out = run_example(program, np.array(recorder.lines), "--fail",
                      ",".join(map(str, sorted(FAILED_CALLS))))
    np.testing.assert_allclose(out[:, 1:], np.array(recorder.thrust), rtol=0.0, atol=TOL_N)


@pytest.mark.parametrize("controller", ["nmpc-rt", "mpc-linear"])
def test_the_export_with_a_dead_thruster(controller, tmp_path):
    request = ExportRequest(controller, scenario="pose-fig35")
    recorder, _ = fly(request, health=DEAD)
    program = build(request, tmp_path / "export", full=False)
    out = run_example(program, np.array(recorder.lines), "--health", *map(str, DEAD),
                      "--fail", ",".join(map(str, sorted(FAILED_CALLS))))
    python = np.array(recorder.thrust)
    np.testing.assert_allclose(out[:, 1:], python, rtol=0.0, atol=TOL_N)
    assert np.all(out[:, 4] == 0.0)          # the dead thruster is never asked for thrust


def test_bad_input_is_refused_and_leaves_the_controller_usable(tmp_path):
    request = ExportRequest("nmpc-rt", scenario="pose-fig35")
    lines = np.array(fly(request)[0].lines[:40])
    program = build(request, tmp_path / "export", full=False)
    bad_state, bad_yaw = lines[10].copy(), lines[20].copy()
    bad_state[5] = np.nan                    # theta
    bad_yaw[16] = 90.0                       # a yaw reference in degrees
    with_bad = np.insert(lines, [10, 20], [bad_state, bad_yaw], axis=0)
    out_bad = run_example(program, with_bad)
    out_good = run_example(program, lines)
    assert out_bad[10, 0] == -1 and out_bad[21, 0] == -2
    # the refused lines changed nothing: every other output is the run without them
    np.testing.assert_array_equal(np.delete(out_bad, [10, 21], axis=0), out_good)
    # what they answered is the hover trim, inside the bounds
    np.testing.assert_allclose(out_bad[10, 1:], out_bad[21, 1:])
    # the same lines as CSV with a header (timeseries.csv's form) give the same answers
    csv = "t,x,y,z,phi,theta,psi,u,v,w,p,q,r,ref_1,ref_2,ref_3,ref_4\n" + "\n".join(
        ",".join(repr(float(v)) for v in row) for row in with_bad) + "\n"
    done = subprocess.run([str(program)], input=csv, capture_output=True, text=True,
                          check=True)
    np.testing.assert_array_equal(
        np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()]),
        out_bad)
    # an empty field is an error, not a shifted column
    broken = csv.splitlines()
    broken[3] = broken[3].replace(",", ",,", 1)
    done = subprocess.run([str(program)], input="\n".join(broken) + "\n", capture_output=True,
                          text=True)
    assert done.returncode == 2 and "line 4: expected 17 numbers" in done.stderr
    # a first state that is not usable: the run starts on the first good one
    out_late = run_example(program, np.vstack([bad_state, lines]))
    assert out_late[0, 0] == -1
    np.testing.assert_array_equal(out_late[1:], out_good)


def test_a_fresh_process_reuses_the_compiled_library(tmp_path):
    """The second construction, in another process, loads the cached library: the cache's
    files are exactly those the first one left, the same files (inode and size: a rebuild
    replaces a file by a new one), only their modification times moved (each use is
    recorded for ``wievle cache``)."""
    code = ("from dataclasses import replace\n"
            "from wievle_ocp.controllers.linear_mpc import LinearMPC\n"
            "from wievle_ocp.controllers.mpc_config import load_mpc_config\n"
            "from wievle_ocp.models.params import load_params\n"
            "p = load_params('physical')\n"
            "c = LinearMPC(p, replace(load_mpc_config('physical'), horizon=7))\n"
            "print(c._native.library)\n")
    env = {"WIEVLE_CACHE_DIR": str(tmp_path / "cache"), "PATH": "/usr/bin:/bin",
           "HOME": str(tmp_path)}

    def construct() -> tuple[str, dict[str, int]]:
        done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                              text=True, check=True)
        files = {str(p.relative_to(tmp_path)): (p.stat().st_ino, p.stat().st_size)
                 for p in (tmp_path / "cache").rglob("*") if p.is_file()}
        return done.stdout.strip(), files

    first_library, first_files = construct()
    second_library, second_files = construct()
    assert second_library == first_library
    assert Path(first_library).name in {Path(f).name for f in first_files}
    assert second_files == first_files


def test_the_library_key_follows_the_problem():
    a = build_controller(ExportRequest("mpc-linear", scenario="pose-fig35"))
    b = build_controller(ExportRequest("mpc-linear", scenario="mpc-corridor"))
    assert library_path(a.problem) != library_path(b.problem)   # walls: another QP


TWO_CONTROLLERS_C = r"""/* Two exports in one program: lines of 17 numbers (as the example reads
   them) -> "status T1 T2 T3 T4" of nmpc_rt, then of mpc_linear, stepped alternately. */
#include <stdio.h>
#include <stdlib.h>

#include "mpc_linear_ctrl.h"
#include "nmpc_rt_ctrl.h"

int main(void) {
  nmpc_rt_ctrl *a = nmpc_rt_ctrl_new();
  mpc_linear_ctrl *b = mpc_linear_ctrl_new();
  if (a == NULL || b == NULL) return 1;
  double v[17], T[4];
  int started = 0;
  for (;;) {
    for (int i = 0; i < 17; ++i)
      if (scanf("%lf", &v[i]) != 1) goto done;
    if (!started) {
      nmpc_rt_ctrl_reset(a, v + 1);
      mpc_linear_ctrl_reset(b, v + 1);
      started = 1;
    }
    int status = nmpc_rt_ctrl_step(a, v[0], v + 1, v + 13, T);
    printf("%d %.17g %.17g %.17g %.17g ", status, T[0], T[1], T[2], T[3]);
    status = mpc_linear_ctrl_step(b, v[0], v + 1, v + 13, T);
    printf("%d %.17g %.17g %.17g %.17g\n", status, T[0], T[1], T[2], T[3]);
  }
done:
  nmpc_rt_ctrl_free(a);
  mpc_linear_ctrl_free(b);
  return 0;
}
"""


def _global_symbols(library: Path) -> list[str]:
    done = subprocess.run(["nm", "-g", "--defined-only", str(library)], capture_output=True,
                          text=True, check=True)
    return [line.split()[-1] for line in done.stdout.splitlines() if len(line.split()) == 3]


@pytest.mark.skipif(shutil.which("nm") is None, reason="needs nm")
def test_two_exports_link_into_one_program_and_give_their_python_thrusts(tmp_path):
    """The exports of nmpc-rt and mpc-linear (default prefixes nmpc_rt, mpc_linear), linked
    into one C program and stepped alternately on the same states and references (a
    closed-loop run of nmpc-rt), each give what its Python controller gives on them. Each
    library's global symbols are its API's alone, all under its prefix (OSQP, DAQP, CasADi
    and the step's own are local: otherwise the link would fail on the two wv_data.c)."""
    scenario = "pose-fig35"
    lines = np.array(fly(ExportRequest("nmpc-rt", scenario=scenario))[0].lines[:120])
    python = []
    for controller in ("nmpc-rt", "mpc-linear"):
        ctrl = build_controller(ExportRequest(controller, scenario=scenario))
        ctrl.reset(lines[0, 1:13])
        python.append(np.array([ctrl.step(row[0], row[1:13], row[13:17]) for row in lines]))
    libraries = []
    for controller, prefix in (("nmpc-rt", "nmpc_rt"), ("mpc-linear", "mpc_linear")):
        folder = tmp_path / prefix
        build(ExportRequest(controller, scenario=scenario), folder, full=False)
        library = folder / f"lib{prefix}_ctrl.a"
        symbols = _global_symbols(library)
        assert f"{prefix}_ctrl_step" in symbols
        assert all(name.startswith(f"{prefix}_ctrl_") for name in symbols), symbols
        libraries.append(library)
    (tmp_path / "two.c").write_text(TWO_CONTROLLERS_C)
    program = tmp_path / "two"
    subprocess.run(["cc", *CFLAGS, "-Wall", "-Wextra", "-Werror", f"-I{tmp_path / 'nmpc_rt'}",
                    f"-I{tmp_path / 'mpc_linear'}", str(tmp_path / "two.c"),
                    *map(str, libraries), "-lm", "-o", str(program)], check=True)
    text = "\n".join(" ".join(repr(float(v)) for v in row) for row in lines) + "\n"
    done = subprocess.run([str(program)], input=text, capture_output=True, text=True,
                          check=True)
    out = np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])
    assert out.shape == (len(lines), 10)
    for i, thrust in enumerate(python):
        np.testing.assert_allclose(out[:, 5 * i + 1:5 * i + 5], thrust, rtol=0.0, atol=TOL_N)


@pytest.mark.parametrize("controller", ["nmpc-6dof-rt", "mpc-linear"])
def test_the_steps_own_files_build_as_pedantic_c99_without_a_warning(controller, tmp_path):
    """The step's own files (the hand-written step and its constants; not the vendored
    solver nor CasADi's generated code) compile with -std=c99 -pedantic -Werror besides
    the export's -Wall -Wextra."""
    request = ExportRequest(controller, scenario="mpc-corridor")
    folder = tmp_path / "export"
    export(request, folder)
    prefix = request.c_prefix()
    step = [f"{prefix}_ctrl.o", "wv_data.o"] + (
        ["wv_daqp.o"] if controller == "mpc-linear" else ["wv_osqp.o", "wv_stages.o"])
    done = subprocess.run(["make", "-C", str(folder), "STEP_FLAGS=-pedantic -Werror", *step],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert "-pedantic -Werror" in done.stdout and "warning" not in done.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="needs cmake")
def test_the_cmake_build_is_the_makefiles(tmp_path):
    """The CMakeLists.txt of an export builds the same library (API symbols only) and an
    example program that prints what the Makefile's prints, to the last digit."""
    request = ExportRequest("mpc-linear", scenario="mpc-corridor", prefix="fallback")
    lines = np.array(fly(request)[0].lines[:60])
    made = build(request, tmp_path / "export", full=False)
    source, binary = tmp_path / "export", tmp_path / "cmake-build"
    for command in (["cmake", "-S", str(source), "-B", str(binary)],
                    ["cmake", "--build", str(binary), "-j", "2"]):
        subprocess.run(command, check=True, capture_output=True)
    symbols = _global_symbols(binary / "libfallback_ctrl.a")
    assert symbols and all(name.startswith("fallback_ctrl_") for name in symbols)
    np.testing.assert_array_equal(run_example(binary / "fallback_ctrl_example", lines),
                                  run_example(made, lines))


def test_a_prefix_that_is_not_a_c_identifier_is_one_clear_error(tmp_path, capsys):
    code = main(["export", "nmpc-rt", "--prefix", "2nd-ctrl", "--out", str(tmp_path / "x")])
    err = capsys.readouterr().err
    assert code == 2 and not (tmp_path / "x").exists()
    assert err.strip().splitlines() == [
        "wievle: error: --prefix: prefix '2nd-ctrl' is not a C identifier (letters, digits, "
        "_; not starting with a digit)"]
