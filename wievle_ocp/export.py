"""``wievle export``: an MPC as a self-contained C project for the vehicle's computer.

The directory holds the sources the Python controller compiles and calls
(:mod:`wievle_ocp.controllers.native`: the step, its constants, the generated shooting map and
observer, the QP solver), one public header (``<prefix>_ctrl.h``), a Makefile and a
``CMakeLists.txt``, an example program and a README with the API.
It builds with a C compiler and ``make`` (or CMake) alone: no Python, no CasADi at run
time.

Every public name carries the export's prefix (``--prefix``, by default the controller's
name with ``_`` for ``-``: ``nmpc_rt_ctrl_new``, ``NMPC_RT_CTRL_SOLVED``); the library
``lib<prefix>_ctrl.a`` is one object whose only global symbols are those of the API
(``ld -r``, then ``objcopy --keep-global-symbols=exports.txt``): the solvers', CasADi's
and the step's own symbols are local to it, so two exports link into one program.

``<prefix>_ctrl_example`` reads lines of 17 numbers, ``t x y z phi theta psi u v w p q r
ref_x ref_y ref_z ref_yaw`` (the first 17 columns of ``timeseries.csv``, yaw in radians;
commas or spaces; a header line is skipped), resets the controller on the first state,
calls the step for each line and prints ``status T1 T2 T3 T4``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from wievle_ocp.atomic import atomic_directory
from wievle_ocp.controllers import TuningFiles, make_controller
from wievle_ocp.controllers.horizon import HorizonController
from wievle_ocp.controllers.native import (
    CFLAGS,
    MODEL_CFLAGS,
    MODEL_QUIET,
    OSQP_QUIET,
    WARNINGS,
    NativeBuildError,
    NativeProblem,
    cache_key,
    check_prefix,
    step_sources,
    with_prefix,
    write_sources,
)
from wievle_ocp.models.environment import Environment
from wievle_ocp.models.params import load_params
from wievle_ocp.models.validation import InputError
from wievle_ocp.scenario import load_scenario

#: Controllers that export (every MPC; the PID cascades and the LQR have no C step).
EXPORTABLE = ("nmpc", "nmpc-rt", "nmpc-6dof", "nmpc-6dof-rt", "mpc-linear")


class ExportError(InputError):
    """A controller that cannot be exported."""


@dataclass(frozen=True)
class ExportRequest:
    """What to export.

    Attributes
    ----------
    controller : str
        One of :data:`EXPORTABLE`.
    preset : str or None
        Vehicle preset name or parameter TOML (default: the scenario's, else ``physical``).
    scenario : str or None
        Built-in scenario name or TOML: its preset, ``[constraints]`` and ``[controller]``
        model and tuning files.
    prefix : str or None
        The C identifier the public names start with (None: :func:`default_prefix`).
    """

    controller: str
    preset: str | None = None
    scenario: str | None = None
    prefix: str | None = None

    def c_prefix(self) -> str:
        """The prefix of the export's public names, checked to be a C identifier."""
        prefix = default_prefix(self.controller) if self.prefix is None else self.prefix
        try:
            return check_prefix(prefix)
        except ValueError as exc:
            raise ExportError(f"--prefix: {exc}") from None


def default_prefix(controller: str) -> str:
    """The default prefix: the controller's name, ``-`` as ``_`` (``nmpc-rt``: ``nmpc_rt``)."""
    return controller.replace("-", "_")


def build_controller(request: ExportRequest) -> HorizonController:
    """The Python controller the export is the C of (as ``wievle sim`` would build it)."""
    if request.controller not in EXPORTABLE:
        raise ExportError(f"controller: {request.controller!r} has no C step; exportable: "
                          f"{', '.join(EXPORTABLE)}")
    if request.scenario is None:
        params = load_params(request.preset or "physical")
        ctrl = make_controller(request.controller, params, "pose", 0.1, Environment())
    else:
        scenario = load_scenario(request.scenario)
        if request.preset is not None:
            scenario = scenario.with_preset(request.preset)
        params = scenario.controller_params() if scenario.mismatched \
            else scenario.vehicle_params()
        ctrl = make_controller(request.controller, params, "pose", 1.0 / scenario.controller_hz,
                               scenario.environment,
                               TuningFiles(scenario.controller_mpc, scenario.controller_gains))
    assert isinstance(ctrl, HorizonController)
    return ctrl


def export(request: ExportRequest, out: Path) -> HorizonController:
    """Write the C project of the requested controller into ``out`` (whole or not at all).

    Returns the Python controller it was generated from.
    """
    prefix = request.c_prefix()
    ctrl = build_controller(request)
    problem = ctrl.problem
    with atomic_directory(out) as staging:
        write_sources(problem, staging, prefix)
        header = (staging / with_prefix("wievle_ctrl.h", prefix)).read_text()
        (staging / "exports.txt").write_text("\n".join(public_symbols(header, prefix)) + "\n")
        (staging / f"{prefix}_ctrl_example.c").write_text(with_prefix(EXAMPLE_C, prefix))
        build = _Build(prefix, problem.qp is not None,
                       tuple(path.name for path in step_sources(staging, prefix)))
        (staging / "Makefile").write_text(build.makefile())
        (staging / "CMakeLists.txt").write_text(build.cmake())
        (staging / "README.md").write_text(_readme(ctrl, request, problem, prefix))
        (staging / "controller.json").write_text(json.dumps(_summary(ctrl, request, problem),
                                                            indent=2) + "\n")
    return ctrl


def public_symbols(header: str, prefix: str) -> list[str]:
    """The functions the public header declares (``<prefix>_ctrl_*``): the library's only
    global symbols."""
    return sorted(set(re.findall(r"\b(" + prefix + r"_ctrl_\w+)\s*\(", header)))


def _summary(ctrl: HorizonController, request: ExportRequest, problem: NativeProblem
             ) -> dict[str, object]:
    cfg = ctrl.config
    env = getattr(ctrl, "env", Environment())
    return {"controller": ctrl.name, "vehicle": ctrl.params.name, "scenario": request.scenario,
            "prefix": request.c_prefix(),
            "horizon": cfg.horizon, "dt_s": cfg.dt_s, "dof": getattr(ctrl, "dof", 4),
            "thrust_limits_n": [ctrl.params.thrusters.t_rev_n, ctrl.params.thrusters.t_fwd_n],
            "depth_min_m": problem.defines["WV_DEPTH_MIN"], "depth_max_m": env.depth_max_m,
            "walls": len(env.walls), "blocks": len(env.boxes),
            "disturbance_time_s": cfg.disturbance_time_s,
            "time_budget_ms": cfg.time_budget_ms, "cache_key": cache_key(problem)}


@dataclass(frozen=True)
class _Build:
    """The export's build, written as a Makefile and as a CMakeLists.txt (the same
    compiles, flags and link steps: controllers/native.py, compile_jobs)."""

    prefix: str
    osqp: bool
    step: tuple[str, ...]   # the step's own C files

    @property
    def includes(self) -> list[str]:
        return ["osqp/inc/public", "osqp/inc/private", "osqp"] if self.osqp else [
            "daqp/include"]

    @property
    def qp_glob(self) -> list[str]:
        return ["osqp/src/*.c", "osqp/*workspace.c"] if self.osqp else ["daqp/src/*.c"]

    @property
    def qp_quiet(self) -> tuple[str, ...]:
        return OSQP_QUIET if self.osqp else ()

    @property
    def qp_warnings(self) -> str:
        """What :attr:`qp_quiet` switches off, for the build files' comments."""
        return ("OSQP's: unused parameters\n# (error.c), unused functions (csc_utils.c, kkt.c), "
                "empty bodies (error.c), && within ||\n# (auxil.c), missing field "
                "initialisers (osqp/wv_workspace.c);" if self.osqp else "DAQP's: none;")

    def makefile(self) -> str:
        p = self.prefix
        includes = " ".join(["-I.", *(f"-I{i}" for i in self.includes)])
        qp_src = " ".join(f"$(wildcard {g})" for g in self.qp_glob)
        return f"""# Builds lib{p}_ctrl.a and the example program (generated by wievle export).
# The flags are those of the simulation's build: no -ffast-math, no -march, no FMA
# contraction (-std=c99), so the vehicle computes what the simulation computed.
CC ?= cc
LD ?= ld
OBJCOPY ?= objcopy
CFLAGS ?= {" ".join(CFLAGS)}
MODEL_CFLAGS ?= {" ".join(MODEL_CFLAGS)}
WARNINGS = {" ".join(WARNINGS)}
# The vendored and generated sources' own warnings at $(WARNINGS), off for those files
# only, so that what the compiler prints is news: {self.qp_warnings}
# CasADi's wv_model.c: unused parameters (iw, w, mem of every function).
QP_QUIET = {" ".join(self.qp_quiet)}
MODEL_QUIET = {" ".join(MODEL_QUIET)}
# More flags for the step's own files, e.g. STEP_FLAGS="-pedantic -Werror".
STEP_FLAGS ?=
INCLUDES = {includes}
STEP_SRC = {" ".join(self.step)}
QP_SRC = {qp_src}
OBJ = $(STEP_SRC:.c=.o) wv_model.o $(QP_SRC:.c=.o)

all: lib{p}_ctrl.a {p}_ctrl_example

$(STEP_SRC:.c=.o): %.o: %.c
\t$(CC) $(CFLAGS) $(WARNINGS) $(STEP_FLAGS) $(INCLUDES) -c $< -o $@

wv_model.o: wv_model.c
\t$(CC) $(MODEL_CFLAGS) $(WARNINGS) $(MODEL_QUIET) $(INCLUDES) -c $< -o $@

$(QP_SRC:.c=.o): %.o: %.c
\t$(CC) $(CFLAGS) $(WARNINGS) $(QP_QUIET) $(INCLUDES) -c $< -o $@

# One object whose only global symbols are the API's (exports.txt): the solvers' and the
# step's own are local to it, so two exports link into one program.
{p}_ctrl_all.o: $(OBJ) exports.txt
\t$(LD) -r -o {p}_ctrl_joined.o $(OBJ)
\t$(OBJCOPY) --keep-global-symbols=exports.txt {p}_ctrl_joined.o $@
\trm -f {p}_ctrl_joined.o

lib{p}_ctrl.a: {p}_ctrl_all.o
\trm -f $@
\tar rcs $@ $^

{p}_ctrl_example.o: {p}_ctrl_example.c {p}_ctrl.h
\t$(CC) $(CFLAGS) $(WARNINGS) -I. -c $< -o $@

{p}_ctrl_example: {p}_ctrl_example.o lib{p}_ctrl.a
\t$(CC) -pthread -o $@ $^ -lm

clean:
\trm -f $(OBJ) {p}_ctrl_all.o {p}_ctrl_example.o lib{p}_ctrl.a {p}_ctrl_example

.PHONY: all clean
"""

    def cmake(self) -> str:
        p = self.prefix
        globs = " ".join(f"${{CMAKE_CURRENT_SOURCE_DIR}}/{g}" for g in self.qp_glob)
        includes = " ".join(f"${{CMAKE_CURRENT_SOURCE_DIR}}/{i}" for i in ["", *self.includes])
        return f"""# Builds lib{p}_ctrl.a and the example program (generated by wievle export): the
# compiles, flags and link steps of the Makefile beside it. Use from a parent project with
# add_subdirectory() and target_link_libraries(your_program {p}_ctrl).
cmake_minimum_required(VERSION 3.13)
project({p}_ctrl C)
find_package(Threads REQUIRED)

# no -ffast-math, no -march, no FMA contraction (-std=c99): the simulation's flags
set(WV_CFLAGS {" ".join(CFLAGS)})
set(WV_MODEL_CFLAGS {" ".join(MODEL_CFLAGS)})
set(WV_WARNINGS {" ".join(WARNINGS)})
# the vendored and generated sources' own warnings, off for those files only: {self.qp_warnings}
# CasADi's wv_model.c: unused parameters (iw, w, mem of every function).
set(WV_QP_QUIET {" ".join(self.qp_quiet)})
set(WV_MODEL_QUIET {" ".join(MODEL_QUIET)})
set(WV_STEP_FLAGS "" CACHE STRING "more flags for the step's own files (-pedantic -Werror)")
separate_arguments(WV_STEP_FLAGS_LIST UNIX_COMMAND "${{WV_STEP_FLAGS}}")
set(WV_INCLUDES {includes})

file(GLOB WV_QP_SRC {globs})
add_library({p}_ctrl_step OBJECT {" ".join(self.step)})
target_compile_options({p}_ctrl_step PRIVATE ${{WV_CFLAGS}} ${{WV_WARNINGS}}
                       ${{WV_STEP_FLAGS_LIST}})
add_library({p}_ctrl_model OBJECT wv_model.c)
target_compile_options({p}_ctrl_model PRIVATE ${{WV_MODEL_CFLAGS}} ${{WV_WARNINGS}}
                       ${{WV_MODEL_QUIET}})
add_library({p}_ctrl_qp OBJECT ${{WV_QP_SRC}})
target_compile_options({p}_ctrl_qp PRIVATE ${{WV_CFLAGS}} ${{WV_WARNINGS}} ${{WV_QP_QUIET}})
foreach(part step model qp)
  target_include_directories({p}_ctrl_${{part}} PRIVATE ${{WV_INCLUDES}})
endforeach()

# One object whose only global symbols are the API's (exports.txt): the solvers' and the
# step's own are local to it, so two exports link into one program.
set(WV_OBJECTS $<TARGET_OBJECTS:{p}_ctrl_step> $<TARGET_OBJECTS:{p}_ctrl_model>
               $<TARGET_OBJECTS:{p}_ctrl_qp>)
add_custom_command(
  OUTPUT {p}_ctrl_all.o
  COMMAND ${{CMAKE_LINKER}} -r -o {p}_ctrl_joined.o ${{WV_OBJECTS}}
  COMMAND ${{CMAKE_OBJCOPY}} --keep-global-symbols=${{CMAKE_CURRENT_SOURCE_DIR}}/exports.txt
          {p}_ctrl_joined.o {p}_ctrl_all.o
  DEPENDS {p}_ctrl_step {p}_ctrl_model {p}_ctrl_qp ${{WV_OBJECTS}}
          ${{CMAKE_CURRENT_SOURCE_DIR}}/exports.txt
  COMMAND_EXPAND_LISTS VERBATIM)
add_library({p}_ctrl STATIC ${{CMAKE_CURRENT_BINARY_DIR}}/{p}_ctrl_all.o)
set_target_properties({p}_ctrl PROPERTIES LINKER_LANGUAGE C)
target_include_directories({p}_ctrl INTERFACE ${{CMAKE_CURRENT_SOURCE_DIR}})
target_link_libraries({p}_ctrl INTERFACE Threads::Threads m)

add_executable({p}_ctrl_example {p}_ctrl_example.c)
target_compile_options({p}_ctrl_example PRIVATE ${{WV_CFLAGS}} ${{WV_WARNINGS}})
target_link_libraries({p}_ctrl_example {p}_ctrl)
"""


def _readme(ctrl: HorizonController, request: ExportRequest, problem: NativeProblem,
            prefix: str) -> str:
    s = _summary(ctrl, request, problem)
    walls = (f"{s['walls']} wall(s), {s['blocks']} block(s)" if s["walls"] or s["blocks"]
             else "no walls")
    source = f"scenario `{request.scenario}`" if request.scenario else "no scenario"
    solver = ("`osqp/`: OSQP's embedded code generation" if problem.qp is not None else
              "`daqp/`: DAQP, the dense active-set solver, MIT licence")
    threads = problem.defines.get("WV_STAGE_THREADS_DEFAULT")
    threads_note = "" if threads is None else (
        f"\nThe shooting map's stages are evaluated in {threads} thread(s) (the simulation's\n"
        f"choice for this model); for a board with N cores, `make CFLAGS=\"{' '.join(CFLAGS)}\n"
        f"-DWV_STAGE_THREADS=N\"` shares them among N (the thrusts are the same for any N).\n")
    p, P = prefix, prefix.upper()
    return f"""# `{ctrl.name}` for the `{ctrl.params.name}` vehicle, as C

Exported by `wievle export {ctrl.name} --prefix {p}` (wievle-ocp) from {source}. The Python
controller of wievle-ocp calls these same sources (compiled library
`wvctrl_{s['cache_key']}.so`, with the names under the prefix `wievle`), so a simulation
and this build compute the same thrusts.

What it is: {ctrl.name}, horizon {s['horizon']} steps of {s['dt_s']} s ({s['dof']}-DOF
prediction), thrust per thruster in [{s['thrust_limits_n'][0]:g}, {s['thrust_limits_n'][1]:g}] N
x health, depth >= {s['depth_min_m']:g} m (soft), {walls}, disturbance observer time constant
{s['disturbance_time_s']:g} s (0: off), time budget {s['time_budget_ms']:g} ms (0: none).

## Build

    make            # lib{p}_ctrl.a and {p}_ctrl_example; CC=... to cross-compile
    cmake -S . -B build && cmake --build build      # the same with CMake

Needs a C99 compiler with POSIX threads, `make` (or CMake 3.13), an `ld` that links
relocatably (`ld -r`) and `objcopy` (GNU binutils or LLVM's; `LD=...`, `OBJCOPY=...` for a
cross toolchain's); nothing else (the QP solver is in {solver}).

Every compile has `{" ".join(WARNINGS)}`; the vendored and generated
sources' own warnings are off for those files only (`QP_QUIET`, `MODEL_QUIET`: the
Makefile lists them), so what the compiler prints is news. `make STEP_FLAGS="-pedantic
-Werror"` (CMake: `-DWV_STEP_FLAGS=...`) adds flags to the step's own files.
{threads_note}
## API (`{p}_ctrl.h`)

```c
{p}_ctrl *{p}_ctrl_new(void);        /* NULL when out of memory */
int  {p}_ctrl_reset({p}_ctrl *c, const double x0[12]);  /* -1: x0 not finite */
int  {p}_ctrl_set_health({p}_ctrl *c, const double health[4]);
int  {p}_ctrl_step({p}_ctrl *c, double t, const double x[12], const double ref[4],
                   double T[4]);
void {p}_ctrl_free({p}_ctrl *c);
```

- `x`: the 6-DOF state estimate `[x y z phi theta psi u v w p q r]` (NED position [m],
  Euler angles [rad], body velocities [m/s, rad/s]); `ref`: `[x, y, z, yaw]` (m, rad);
  `T`: the four thrusts [N] to hand to the output layer (newtons -> ESC PWM).
- Call `{p}_ctrl_step` every {s['dt_s']} s. It returns 0 ({P}_CTRL_SOLVED) on a solved
  step, 1 ({P}_CTRL_FALLBACK) on a fallback (the previous plan shifted by one step, or the
  hover trim once it is used up), and a negative code on bad input (-1 NaN/infinite state
  or time, -2 NaN reference or |yaw| > 2 pi: degrees passed as radians?): then `T` is the
  hover trim within the bounds and the controller's state is unchanged, so the next good
  call carries on.
- `{p}_ctrl_set_health`: thruster health 0..1; the bounds become [T_REV, T_FWD] x health
  (a dead thruster: 0).
- `{p}_ctrl_overrun`, `{p}_ctrl_info`, `{p}_ctrl_plan`, `{p}_ctrl_disturbance`
  (see the header) give a missed-deadline answer, the status, the plan and the
  disturbance estimate.

Every public name starts with `{p}_` or `{P}_` (`wievle export --prefix NAME` chooses it);
`lib{p}_ctrl.a` defines no other global symbol (`exports.txt` lists them), so it links
beside another export, for example a fallback controller beside the main one.

## Example

    ./{p}_ctrl_example < timeseries.csv          # status T1 T2 T3 T4 per line
    ./{p}_ctrl_example --health 1 1 1 0 < states.txt

The first 17 columns of `timeseries.csv` (`wievle sim`) are the time, the true state and
the reference, logged at the plant's log rate: a replay, not the run itself (the
controller ran every {s['dt_s']} s, on the estimate when an estimator was in the loop).

## Deploying on a companion computer

Build on (or cross-compile for) the board, link `lib{p}_ctrl.a` into the program that
reads the navigation estimate and writes the thrusts, and call the step at the rate above;
one controller is called from one thread at a time. Each `{p}_ctrl_new` makes a controller
of its own (all of its state, the QP solver's memory included, is in it): several may
run in one program. The step allocates no memory and starts no threads: the solver's
memory and the stage threads are set up once by `{p}_ctrl_new`.
Measure the step on the board first (`wievle bench mpc` numbers
are for the development machine; docs/compute.md gives the slowdown to expect) and set
`time_budget_ms` in the MPC settings below the period if a late solve must fall back.
"""


EXAMPLE_C = r"""/* wievle_ctrl_example: lines of 17 numbers on stdin
 *   t x y z phi theta psi u v w p q r ref_x ref_y ref_z ref_yaw
 * (commas or spaces; a first line that does not start with a number is a header) ->
 * one line "status T1 T2 T3 T4" per input line on stdout.
 *
 * Options: --health h1 h2 h3 h4   thruster health before the first step
 *          --fail K1,K2,...       treat these solves (0-based count of the accepted lines,
 *                                 as the Python controller counts its calls) as failed
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "wievle_ctrl.h"

/* The first 17 fields of a line: numbers separated by one comma or by blanks (an empty
   field, ",,", is an error, not a skipped column). */
static int parse_line(const char *line, double v[17]) {
  const char *p = line;
  for (int i = 0; i < 17; ++i) {
    while (*p == ' ' || *p == '\t') ++p;
    if (i > 0 && *p == ',') {
      ++p;
      while (*p == ' ' || *p == '\t') ++p;
    }
    char *end;
    v[i] = strtod(p, &end);
    if (end == p) return 0;
    p = end;
  }
  return 1;
}

static int finite_state(const double x[12]) {
  for (int i = 0; i < 12; ++i)
    if (!(x[i] - x[i] == 0.0)) return 0;   /* NaN or infinite */
  return 1;
}

static int in_list(const char *list, long k) {
  if (list == NULL) return 0;
  const char *p = list;
  while (*p) {
    char *end;
    long v = strtol(p, &end, 10);
    if (end == p) return 0;
    if (v == k) return 1;
    p = (*end == ',') ? end + 1 : end;
  }
  return 0;
}

int main(int argc, char **argv) {
  double health[4] = {1.0, 1.0, 1.0, 1.0};
  int set_health = 0;
  const char *fail = NULL;
  for (int i = 1; i < argc; ++i) {
    if (strcmp(argv[i], "--health") == 0 && i + 4 < argc) {
      for (int j = 0; j < 4; ++j) health[j] = atof(argv[++i]);
      set_health = 1;
    } else if (strcmp(argv[i], "--fail") == 0 && i + 1 < argc) {
      fail = argv[++i];
    } else {
      fprintf(stderr, "usage: %s [--health h1 h2 h3 h4] [--fail K1,K2,...] < lines\n", argv[0]);
      return 2;
    }
  }
  wievle_ctrl *c = wievle_ctrl_new();
  if (c == NULL) { fprintf(stderr, "wievle_ctrl_new failed\n"); return 1; }
  if (set_health && wievle_ctrl_set_health(c, health) != 0) {
    fprintf(stderr, "--health: not finite\n");
    return 2;
  }
  char line[65536];
  long k = 0, lineno = 0;   /* k: good calls so far (the --fail indices) */
  int started = 0;
  while (fgets(line, sizeof line, stdin)) {
    ++lineno;
    double v[17], T[4];
    if (!parse_line(line, v)) {
      if (lineno == 1) continue;   /* a header */
      fprintf(stderr, "line %ld: expected 17 numbers\n", lineno);
      return 2;
    }
    if (!started && finite_state(v + 1)) {   /* start on the first usable state */
      wievle_ctrl_reset(c, v + 1);
      started = 1;
    }
    int status = wievle_ctrl_step_ex(c, v[0], v + 1, v + 13, in_list(fail, k), T);
    printf("%d %.17g %.17g %.17g %.17g\n", status, T[0], T[1], T[2], T[3]);
    if (status >= 0) ++k;
  }
  wievle_ctrl_free(c);
  return 0;
}
"""


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle export`` on the CLI's subparsers."""
    p = sub.add_parser("export", help="write an MPC as a self-contained C project")
    p.add_argument("controller", choices=EXPORTABLE, help="the MPC to export")
    p.add_argument("--preset", help="vehicle preset name or parameter TOML (default: the "
                   "scenario's, else physical)")
    p.add_argument("--scenario", help="built-in scenario name or TOML: preset, [constraints] "
                   "and [controller] tuning")
    p.add_argument("--prefix", metavar="NAME",
                   help="C identifier the public names start with (NAME_ctrl_new, "
                   "NAME_CTRL_SOLVED, libNAME_ctrl.a; default: the controller's name with _ "
                   "for -)")
    p.add_argument("--out", required=True, help="output folder")
    p.set_defaults(func=_cmd_export)


def _cmd_export(args: argparse.Namespace) -> int:
    try:
        request = ExportRequest(args.controller, args.preset, args.scenario, args.prefix)
        ctrl = export(request, Path(args.out))
    except NativeBuildError as exc:
        print(f"wievle export: error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}/: {ctrl.name} for the {ctrl.params.name!r} vehicle "
          f"(horizon {ctrl.config.horizon}, dt {ctrl.dt} s) as {request.c_prefix()}_ctrl.h; "
          f"build with `make -C {args.out}`")
    return 0
