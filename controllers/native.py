"""The MPC step as C code: generate it, compile it once (cached on disk) and call it.

Every MPC of :mod:`wievle_ocp.controllers.linear_mpc` and :mod:`wievle_ocp.controllers.nmpc`
runs its whole step (disturbance observer, reference governor, constraints, QP, fallback
chain, thrust bounds with health) in one C function, ``wievle_ctrl_step``. A controller
describes its problem as a :class:`NativeProblem` (sizes, weights, the QP's constant data,
the CasADi Functions of its prediction); :func:`source_files` turns that into C sources:

- the step, hand-written, shared by every controller (``controllers/native``):
  ``wievle_ctrl.h`` (the API), ``wievle_ctrl.c`` (the API, observer, reference governor,
  fallback chain and thrust bounds: what every MPC shares), ``wv_step.h`` (the workspace
  and the interface of the QP solver's part) and one solver's part: ``wv_osqp.c`` (the
  nonlinear MPCs' SQP on the sparse QP) with ``wv_stages.c`` / ``wv_stages.h`` (the
  shooting map's stages and their threads), or ``wv_daqp.c`` (the linear MPC's condensed
  QP);
- ``wv_data.h`` / ``wv_data.c``: the problem's constants;
- ``wv_model.c`` / ``wv_model.h``: the CasADi Functions (``casadi.CodeGenerator``);
- the QP solver: ``osqp/`` for the nonlinear MPCs' sparse QP, OSQP's own embedded code
  generation (mode 2: vectors and matrix values are updated in place, the sparsity is
  fixed), set up on the problem's initial data; ``daqp/`` for the linear MPC's condensed
  QP, the dense active-set solver DAQP (vendored C, ``controllers/native/daqp``).

All of a controller's state is in the workspace ``wievle_ctrl_new`` allocates: no static
variable of the step outlives a call (the one exception, the process's fork count of the
stage threads, is a fact of the process: ``wv_stages.c``). OSQP's code generation writes
its solver's memory as static definitions; :func:`instance_workspace` turns them, by a
mechanical transform of the generated text, into a struct type and a function that
allocates one instance and fills it with the generated values (pointers into the
workspace rebased into the instance; the constant tables stay ``static const``). This was
chosen over a deep copy of the static workspace at run time: the copy would need to know
OSQP's private struct layout to re-point every pointer, whereas the transform reads only
the generated initialisers, keeps OSQP's numerics bit-identical (the same values, the
same code) and leaves no static solver memory to copy from; an unexpected form (another
OSQP version) is an error at generation, not a wrong pointer at run time. So two
controllers, of one problem or of two, share nothing but read-only data, and the Python
controllers of one problem share one load of the library.

Every compile has :data:`WARNINGS` (``-Wall -Wextra -Werror=implicit-function-declaration``,
the export's Makefile and CMake file too), and what the compiler prints is passed to
:func:`warnings.warn` (:class:`CompilerWarning`), once per compiled file. The step's own
files compile without a warning (also with ``-std=c99 -pedantic -Werror``). The vendored
and generated sources keep their own warnings, switched off for those files only, so that
a new one is seen (GCC 12):

- OSQP 1.1.3's embedded sources (:data:`OSQP_QUIET`): ``-Wunused-parameter`` (error.c:
  the message helpers without printing), ``-Wunused-function`` (csc_utils.c, kkt.c:
  helpers of the non-embedded build), ``-Wempty-body`` (error.c), ``-Wparentheses``
  (auxil.c: ``&&`` within ``||``), ``-Wmissing-field-initializers`` (the generated
  workspace: OSQPCscMatrix ``owned``, qdldl_solver ``adj``);
- CasADi's generated ``wv_model.c`` (:data:`MODEL_QUIET`): ``-Wunused-parameter`` (the
  ``iw``, ``w`` and ``mem`` arguments of every function);
- DAQP: none.

The public names are written under the prefix ``wievle`` (:data:`DEFAULT_PREFIX`); an
export chooses another (:func:`with_prefix`: ``nmpc_rt_ctrl_new``, ``NMPC_RT_CTRL_SOLVED``)
and localises every other symbol at link time (:mod:`wievle_ocp.export`).

The Python controllers call the compiled library through :class:`NativeStep` (ctypes), and
``wievle export`` (:mod:`wievle_ocp.export`) writes the same sources with a Makefile, a
CMakeLists.txt and an example program: the vehicle runs the computation the simulations
ran. A build with :data:`TEST_HOOKS` adds the step's test hooks (tests only).

The library is cached in :func:`wievle_ocp.models.codegen.cache_dir` under a hash of
everything that goes into it (the sources other than OSQP's, the OSQP problem data and
settings, the CasADi and OSQP versions, the compiler and its flags), so only the first
construction on a machine pays the OSQP code generation and the compile.
"""

from __future__ import annotations

import ctypes
import hashlib
import inspect
import os
import re
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np
import osqp
import scipy.sparse as sp

from wievle_ocp.models.codegen import cache_dir
from wievle_ocp.models.compile_cache import mark_used

#: -O3 for the step and OSQP: its QPs took 0.211-0.223 ms in nmpc-rt against 0.231-0.243 at
#: -O2 (`wievle bench mpc --runs 3`, alternating), with bit-identical thrusts on
#: every built-in MPC scenario (-std=c99 keeps GCC from contracting into FMAs, and nothing
#: reassociates without -ffast-math). The CasADi maps at -O1
# (:data:`wievle_ocp.models.codegen.CFLAGS`):
#: on the sub-step loop of the shooting map -O2 and -O3 were within the run-to-run spread
#: (4-DOF 0.23 / 0.24 / 0.23 ms, 6-DOF 1.54 / 1.46 / 1.47 ms per 20 stages).
#: No -ffast-math, no -march: the export must compute what the simulation computed.
CFLAGS = ("-O3", "-fPIC", "-std=c99", "-pthread")
MODEL_CFLAGS = ("-O1", "-fPIC", "-std=c99")
#: Warnings of every compile (the Makefile and CMake file of ``wievle export`` too); what a
#: compile prints is passed on to :func:`warnings.warn`.
WARNINGS = ("-Wall", "-Wextra", "-Werror=implicit-function-declaration")
#: The vendored and generated sources' own warnings at :data:`WARNINGS` (GCC 12, OSQP 1.1.3,
#: CasADi's code generator), switched off for those sources only (module docstring).
OSQP_QUIET = ("-Wno-unused-parameter", "-Wno-unused-function", "-Wno-empty-body",
              "-Wno-parentheses", "-Wno-missing-field-initializers")
MODEL_QUIET = ("-Wno-unused-parameter",)
OSQP_PREFIX = "wv_"
#: The step's own files (``controllers/native``): the common part, and each QP solver's.
STEP_COMMON = ("wievle_ctrl.c", "wievle_ctrl.h", "wv_step.h")
STEP_OSQP = ("wv_osqp.c", "wv_stages.c", "wv_stages.h")
STEP_DAQP = ("wv_daqp.c",)
#: The prefix of the public names (``wievle_ctrl_new``, ``WIEVLE_CTRL_SOLVED``, ...) as
#: written in ``controllers/native``: the toolkit's own builds keep it, an export replaces
#: it (:func:`with_prefix`).
DEFAULT_PREFIX = "wievle"
_C_IDENTIFIER = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")

#: Statuses of ``enum wievle_ctrl_status`` (wievle_ctrl.h), by value.
STATUS_NAMES = ("ok", "rt", "maxiter", "fallback-shifted", "fallback-hover",
                "overrun-shifted", "overrun-hover", "bad-input")


class NativeBuildError(RuntimeError):
    """The controller's C code did not compile (the compiler's message is attached)."""


class CompilerWarning(UserWarning):
    """The compiler warned on a source of a controller's C step (its message attached)."""


@dataclass(frozen=True)
class OSQPProblem:
    """The QP OSQP is set up with: 1/2 z'Pz + q'z, l <= A z <= u (P upper triangular).

    The values are the initial data; every step updates q, l, u and the values of P and A
    (same sparsity).
    """

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray  # noqa: E741 (OSQP's name)
    u: np.ndarray
    eps: float
    max_iter: int
    scaling: int = 10

    def settings(self) -> dict[str, object]:
        """OSQP settings: tolerance, iteration limit and Ruiz scaling iterations of the
        controller, warm starts, no polishing, the adaptive-rho interval fixed (OSQP's
        default 0 picks one from the setup time when profiling is on)."""
        return {"eps_abs": self.eps, "eps_rel": self.eps, "max_iter": self.max_iter,
                "polishing": False, "verbose": False, "warm_starting": True,
                "check_termination": 10, "adaptive_rho_interval": 50,
                "scaling": self.scaling}

    def digest(self) -> bytes:
        """Bytes that identify the problem and settings (for the cache key)."""
        parts = [self.P.indptr, self.P.indices, self.P.data, self.q, self.A.indptr,
                 self.A.indices, self.A.data, self.l, self.u]
        return b"".join(np.ascontiguousarray(p).tobytes() for p in parts) + repr(
            sorted(self.settings().items())).encode()


@dataclass(frozen=True)
class ModelCode:
    """The CasADi Functions of a controller's C step, built only when their C is not cached.

    The generated C is cached under ``key``, which names what determines it (vehicle,
    rates, sizes, the CasADi version and the source of the modules that build the
    expressions); the Functions are built only when it is not there.

    Attributes
    ----------
    key : str
    build : callable
        () -> tuple of Functions, generated into wv_model.c under their names
        (``wv_obs``, ``wv_F_val``, ``wv_F_jac``).
    """

    key: str
    build: Callable[[], tuple[ca.Function, ...]] = field(compare=False)


def model_key(*parts: object) -> str:
    """A :class:`ModelCode` key from the parts that determine the Functions (reprs), the
    CasADi version and the source of ``models/`` and the controllers' prediction code."""
    h = hashlib.sha256(ca.__version__.encode())
    for part in parts:
        h.update(repr(part).encode() + b"\0")
    here = Path(__file__).parent
    for source in [*sorted((here.parent / "models").glob("*.py")),
                   *(here / name for name in ("prediction.py", "disturbance.py", "horizon.py",
                                              "nmpc.py", "linear_mpc.py", "native.py"))]:
        h.update(source.read_bytes())
    return h.hexdigest()[:24]


@dataclass(frozen=True)
class NativeProblem:
    """What ``wievle_ctrl.c`` needs of one controller.

    Attributes
    ----------
    defines : dict
        ``#define`` constants of wv_data.h: ints (sizes, flags) and floats.
    arrays : dict
        name -> ("double" or "int", values): the constant arrays of wv_data.c.
    model : ModelCode
        The CasADi Functions of wv_model.c.
    qp : OSQPProblem or None
        The sparse QP OSQP is generated for; None for the condensed QP on DAQP (the linear
        MPC: its data are all in ``arrays``).
    description : str
        One line for the generated files' headers.
    """

    defines: dict[str, int | float]
    arrays: dict[str, tuple[str, np.ndarray]]
    model: ModelCode
    qp: OSQPProblem | None
    description: str = ""
    _sources: dict[str, dict[str, str]] = field(default_factory=dict, compare=False,
                                                 repr=False)


Data = tuple[dict[str, int | float], dict[str, tuple[str, np.ndarray]]]


def merge_data(*parts: Data) -> Data:
    """The defines and arrays of several parts of a problem; a name given twice is an error
    (one name for two meanings once made the rate weight the offset of the rate rows)."""
    defines: dict[str, int | float] = {}
    arrays: dict[str, tuple[str, np.ndarray]] = {}
    for part_defines, part_arrays in parts:
        for merged, part in ((defines, part_defines), (arrays, part_arrays)):
            twice = merged.keys() & part.keys()
            if twice:
                raise ValueError(f"C constants defined twice: {sorted(twice)}")
            merged.update(part)
    return defines, arrays


def _c_number(value: float) -> str:
    v = float(value)
    if np.isnan(v):
        raise ValueError("a NaN constant cannot go into the C controller")
    if np.isinf(v):
        return "INFINITY" if v > 0 else "(-INFINITY)"
    return repr(v)


def _data_files(problem: NativeProblem) -> dict[str, str]:
    header = [f"/* Constants of the controller: {problem.description}.", " * Generated by "
              "wievle-ocp (controllers/native.py); do not edit. */",
              "#ifndef WV_DATA_H", "#define WV_DATA_H", "#include <math.h>", ""]
    for name, value in problem.defines.items():
        if isinstance(value, bool | int | np.integer):
            header.append(f"#define {name} {int(value)}")
        else:
            header.append(f"#define {name} ((double){_c_number(value)})")
    header.append("")
    body = ['#include "wv_data.h"', ""]
    for name, (ctype, values) in problem.arrays.items():
        flat = np.asarray(values).ravel()
        if flat.size == 0:      # C has no empty arrays: one unused entry
            flat = np.zeros(1)
        header.append(f"extern const {ctype} {name}[{flat.size}];")
        text = (", ".join(str(int(v)) for v in flat) if ctype == "int"
                else ", ".join(_c_number(v) for v in flat))
        body.append(f"const {ctype} {name}[{flat.size}] = {{{text}}};")
    header += ["", "#endif", ""]
    return {"wv_data.h": "\n".join(header), "wv_data.c": "\n".join(body) + "\n"}


def _model_files(problem: NativeProblem) -> dict[str, str]:
    """wv_model.c / .h: from the cache, else generated from the Functions (and cached)."""
    names = ("wv_model.c", "wv_model.h")
    folder = cache_dir() / "model-src" / problem.model.key
    if all((folder / name).is_file() for name in names):
        mark_used(folder / names[0])
        return {name: (folder / name).read_text() for name in names}
    generator = ca.CodeGenerator("wv_model.c", {"with_header": True})
    for function in problem.model.build():
        generator.add(function)
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder) as tmp:
        generator.generate(tmp + os.sep)
        files = {name: (Path(tmp) / name).read_text() for name in names}
        for name in names:   # each file atomic: a concurrent process writes the same text
            os.replace(Path(tmp) / name, folder / name)
    return files


def check_prefix(prefix: str) -> str:
    """``prefix`` if it is a C identifier (the start of the step's public names)."""
    if not _C_IDENTIFIER.fullmatch(prefix):
        raise ValueError(f"prefix {prefix!r} is not a C identifier (letters, digits, _; "
                         "not starting with a digit)")
    return prefix


def with_prefix(text: str, prefix: str) -> str:
    """The step's text (or a file name of ``controllers/native``) with its public names
    under ``prefix``: ``wievle_ctrl...`` becomes ``<prefix>_ctrl...`` and ``WIEVLE_...``
    ``<PREFIX>_...`` (the header's guard too)."""
    text = re.sub(r"\b" + DEFAULT_PREFIX + "_ctrl", prefix + "_ctrl", text)
    return re.sub(r"\b" + DEFAULT_PREFIX.upper() + "_", prefix.upper() + "_", text)


def _glue_files(osqp_step: bool, prefix: str) -> dict[str, str]:
    folder = resources.files("wievle_ocp.controllers") / "native"
    names = STEP_COMMON + (STEP_OSQP if osqp_step else STEP_DAQP)
    return {with_prefix(name, prefix): with_prefix((folder / name).read_text(), prefix)
            for name in names}


@lru_cache(maxsize=1)
def daqp_files() -> dict[str, str]:
    """The vendored DAQP solver (``controllers/native/daqp``) by path inside its folder."""
    root = resources.files("wievle_ocp.controllers") / "native" / "daqp"
    files = {name: (root / name).read_text() for name in ("LICENSE", "README.md")}
    for sub, suffix in (("src", ".c"), ("include", ".h")):
        for entry in sorted((root / sub).iterdir(), key=lambda e: e.name):
            if entry.name.endswith(suffix):
                files[f"{sub}/{entry.name}"] = entry.read_text()
    return files


def source_files(problem: NativeProblem, prefix: str = DEFAULT_PREFIX) -> dict[str, str]:
    """The controller's own C sources (all but its QP solver's), by file name, with the
    public names under ``prefix``; built once."""
    if prefix not in problem._sources:
        problem._sources[prefix] = {**_glue_files(problem.qp is not None, check_prefix(prefix)),
                                    **_data_files(problem), **_model_files(problem)}
    return problem._sources[prefix]


def write_osqp(problem: NativeProblem, folder: Path) -> None:
    """OSQP's embedded code (mode 2) for the problem's QP into ``folder``, its workspace as
    memory per controller (:func:`instance_workspace`)."""
    qp = problem.qp
    solver = osqp.OSQP()
    solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **qp.settings())
    solver.codegen(str(folder), parameters="matrices", prefix=OSQP_PREFIX, force_rewrite=True)
    for extra in ("emosqp.c", "setup.py", "bindings.cpp", "CMakeLists.txt", "Makefile"):
        (folder / extra).unlink(missing_ok=True)   # the Python-extension build and demo
    workspace = folder / f"{OSQP_PREFIX}workspace.c"
    source, header = instance_workspace(workspace.read_text())
    workspace.write_text(source)
    workspace.with_suffix(".h").write_text(header)


_DEFINITION = re.compile(r"^(?P<type>\w+)\s+(?P<name>\w+)(?:\[(?P<size>\d+)\])?\s*"
                         r"(?:=\s*\{(?P<init>.*?)\n\})?;", re.S | re.M)


def instance_workspace(text: str) -> tuple[str, str]:
    """OSQP's generated workspace as a memory per controller: (source, header).

    OSQP's code generation writes the solver's memory as static definitions (plain C
    initialisers: arrays of numbers, structs of numbers and of pointers into the
    workspace). Each becomes a member of one struct, ``wv_osqp_memory``, which
    ``wv_osqp_new`` allocates and fills with the generated values: arrays from ``static
    const`` tables of them, structs as compound literals whose pointers into the workspace
    are rebased into the instance. The values, and so OSQP's numerics, are the generated
    ones; what differs is where they live. Raises ValueError on text of another form
    (another OSQP version).
    """
    head, marker, body = text.partition("/* Define the settings structure */")
    definitions = list(_DEFINITION.finditer(body))
    leftover = re.sub(r"/\*.*?\*/", "", _DEFINITION.sub("", body), flags=re.S).strip()
    names = {d["name"] for d in definitions}
    if not marker or leftover or not all(n.startswith(OSQP_PREFIX) for n in names):
        raise ValueError("OSQP's generated workspace has an unexpected form "
                         f"(osqp {osqp.__version__}): {leftover[:80]!r}")
    member = {n: n[len(OSQP_PREFIX):] for n in names}
    inside = re.compile(r"\b(" + "|".join(sorted(names, key=len, reverse=True)) + r")\b")
    fields, tables, init = [], [], []
    for d in definitions:
        ctype, name, size, values = d["type"], d["name"], d["size"], d["init"]
        fields.append(f"  {ctype} {member[name]}{f'[{size}]' if size else ''};")
        if values is None:
            continue            # zero (calloc), as a static definition without initialiser
        if size and inside.search(values):
            raise ValueError(f"OSQP's generated workspace: array {name} points into it")
        if size:
            tables.append(f"static const {ctype} {name}_init[{size}] = {{{values}\n}};")
            init.append(f"  memcpy(m->{member[name]}, {name}_init, sizeof m->{member[name]});")
        else:
            rebased = inside.sub(lambda k: "m->" + member[k[1]], values)
            init.append(f"  m->{member[name]} = ({ctype}){{{rebased}\n  }};")
    includes = [line for line in head.splitlines() if line.startswith("#include")]
    p = OSQP_PREFIX
    source = "\n".join([
        f"/* OSQP's generated workspace (osqp {osqp.__version__} code generation) as memory",
        " * per controller; made from OSQP's file by controllers/native.py"
        " (instance_workspace). */",
        "#include <stdlib.h>", "#include <string.h>", "", *includes,
        f'#include "{p}workspace.h"', "", f"struct {p}osqp_memory {{", *fields, "};", "",
        *tables, "", f"{p}osqp_memory *{p}osqp_new(void) {{",
        f"  {p}osqp_memory *m = ({p}osqp_memory *)calloc(1, sizeof *m);",
        "  if (m == NULL) return NULL;", *init, "  return m;", "}", "",
        f"OSQPSolver *{p}osqp_solver({p}osqp_memory *m) {{ return &m->solver; }}", "",
        f"void {p}osqp_free({p}osqp_memory *m) {{ free(m); }}", ""])
    guard = f"{p.upper()}WORKSPACE_H"
    header = "\n".join([
        "/* OSQP's memory for one controller (its generated workspace as an instance). */",
        f"#ifndef {guard}", f"#define {guard}", "", '#include "osqp_api_types.h"', "",
        f"typedef struct {p}osqp_memory {p}osqp_memory;", "",
        "/* A new memory holding OSQP's set-up problem; NULL when out of memory. */",
        f"{p}osqp_memory *{p}osqp_new(void);",
        f"OSQPSolver *{p}osqp_solver({p}osqp_memory *m);",
        f"void {p}osqp_free({p}osqp_memory *m);", "", f"#endif /* {guard} */", ""])
    return source, header


def osqp_sources(osqp_dir: Path) -> list[Path]:
    """The C files of an OSQP folder written by :func:`write_osqp`."""
    return sorted((osqp_dir / "src").glob("*.c")) + sorted(osqp_dir.glob("*workspace.c"))


def osqp_includes(osqp_dir: Path) -> list[str]:
    """Include flags of an OSQP folder."""
    return [f"-I{osqp_dir / 'inc' / 'public'}", f"-I{osqp_dir / 'inc' / 'private'}",
            f"-I{osqp_dir}"]


def compiler() -> str:
    """The C compiler: ``$CC`` or ``cc``."""
    cc = shutil.which(os.environ.get("CC", "cc"))
    if cc is None:
        raise NativeBuildError("no C compiler ($CC or cc): the MPCs run as compiled C")
    return cc


@lru_cache(maxsize=8)
def _compiler_id(cc: str) -> str:
    """The compiler's path and version (cache keys: an upgraded compiler rebuilds)."""
    done = subprocess.run([cc, "--version"], capture_output=True, text=True)
    return cc + "\0" + done.stdout


def write_sources(problem: NativeProblem, folder: Path, prefix: str = DEFAULT_PREFIX) -> None:
    """Every source of the controller (its own, public names under ``prefix``, and its QP
    solver's) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in source_files(problem, prefix).items():
        (folder / name).write_text(text)
    if problem.qp is not None:
        write_osqp(problem, folder / "osqp")
        return
    for name, text in daqp_files().items():
        path = folder / "daqp" / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def solver_includes(folder: Path) -> list[str]:
    """Include flags of the QP solver in a folder written by :func:`write_sources`."""
    if (folder / "osqp").is_dir():
        return osqp_includes(folder / "osqp")
    return [f"-I{folder / 'daqp' / 'include'}"]


def cache_key(problem: NativeProblem) -> str:
    """Hash of everything the compiled library depends on."""
    h = hashlib.sha256()
    for name, text in sorted(source_files(problem).items()):
        h.update(name.encode() + b"\0" + text.encode() + b"\0")
    if problem.qp is not None:   # OSQP's code: its problem, version and the workspace's form
        h.update(problem.qp.digest() + inspect.getsource(instance_workspace).encode())
    else:
        for name, text in daqp_files().items():
            h.update(name.encode() + b"\0" + text.encode() + b"\0")
    h.update("\0".join([ca.__version__, osqp.__version__, _compiler_id(compiler()), *CFLAGS,
                        *MODEL_CFLAGS, *WARNINGS, *OSQP_QUIET, *MODEL_QUIET]).encode())
    return h.hexdigest()[:24]


#: The step's flag of the test hooks (``wievle_ctrl_test_*``), never in a normal build.
TEST_HOOKS = "-DWV_TEST_HOOKS"


def library_path(problem: NativeProblem, test_hooks: bool = False) -> Path:
    """Where the problem's compiled library is cached (``test_hooks``: the build with
    :data:`TEST_HOOKS`)."""
    return cache_dir() / f"wvctrl_{cache_key(problem)}{'_hooks' if test_hooks else ''}.so"


def build_library(problem: NativeProblem, test_hooks: bool = False) -> Path:
    """The compiled library of the problem, from the cache or built now (atomic).

    Object files are cached too, by the text they are compiled from: OSQP's sources are the
    same for every controller and the shooting map the same for every controller of one
    vehicle and horizon, so a new weight or wall costs only the step's own files.
    ``test_hooks``: the step's own files with :data:`TEST_HOOKS`.
    """
    library = library_path(problem, test_hooks)
    if library.is_file():
        mark_used(library)
        return library
    library.parent.mkdir(parents=True, exist_ok=True)
    cc = compiler()
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        folder = Path(tmp)
        write_sources(problem, folder)
        includes = [f"-I{folder}", *solver_includes(folder)]
        jobs = compile_jobs(folder, (TEST_HOOKS,) if test_hooks else ())

        def compile_one(job: tuple[Path, list[Path], tuple[str, ...]]) -> Path:
            source, headers, flags = job
            obj = object_path(source, headers, flags)
            if obj.is_file():
                mark_used(obj)
            else:
                obj.parent.mkdir(parents=True, exist_ok=True)
                partial = folder / obj.name
                run_compiler([cc, *flags, *includes, "-c", str(source), "-o", str(partial)],
                             source.relative_to(folder), folder)
                os.replace(partial, obj)
            return obj

        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            objects = list(pool.map(compile_one, jobs))
        target = folder / library.name
        run_compiler([cc, "-shared", "-pthread", *map(str, objects), "-o", str(target), "-lm"],
                     Path(library.name), folder)
        os.replace(target, library)
    return library


def step_sources(folder: Path, prefix: str = DEFAULT_PREFIX) -> list[Path]:
    """The step's own C files (hand-written and the constants) in a folder written by
    :func:`write_sources` with ``prefix``."""
    names = [with_prefix(name, prefix) for name in STEP_COMMON + STEP_OSQP + STEP_DAQP]
    return [folder / name for name in [*names, "wv_data.c"]
            if name.endswith(".c") and (folder / name).is_file()]


def compile_jobs(folder: Path, step_flags: tuple[str, ...] = (), prefix: str = DEFAULT_PREFIX
                 ) -> list[tuple[Path, list[Path], tuple[str, ...]]]:
    """(source, headers it includes, flags) of every C file of a folder written by
    :func:`write_sources` with ``prefix`` (the Makefile of ``wievle export`` compiles the
    same); ``step_flags`` are added to the step's own files."""
    own_headers = sorted(folder.glob("wv*.h")) + [folder / with_prefix("wievle_ctrl.h", prefix)]
    osqp_dir, daqp_dir = folder / "osqp", folder / "daqp"
    if osqp_dir.is_dir():
        solver_headers = sorted((osqp_dir / "inc").rglob("*.h")) + [
            osqp_dir / "osqp_configure.h", *sorted(osqp_dir.glob("*workspace.h"))]
        solver_sources = osqp_sources(osqp_dir)
    else:
        solver_headers = sorted((daqp_dir / "include").glob("*.h"))
        solver_sources = sorted((daqp_dir / "src").glob("*.c"))
    solver_quiet = OSQP_QUIET if osqp_dir.is_dir() else ()
    jobs = [(folder / "wv_model.c", [], (*MODEL_CFLAGS, *WARNINGS, *MODEL_QUIET))]
    jobs += [(source, solver_headers, (*CFLAGS, *WARNINGS, *solver_quiet))
             for source in solver_sources]
    jobs += [(source, own_headers + solver_headers, (*CFLAGS, *WARNINGS, *step_flags))
             for source in step_sources(folder, prefix)]
    return jobs


def object_path(source: Path, headers: list[Path], flags: tuple[str, ...]) -> Path:
    """Where the object of ``source`` (compiled with ``flags``, including ``headers``) is
    cached: named by a hash of those texts and the compiler."""
    key = hashlib.sha256("\0".join([_compiler_id(compiler()), *flags, _text(source),
                                     *map(_text, headers)]).encode()).hexdigest()[:24]
    return cache_dir() / "objects" / f"{source.stem}_{key}.o"


def _text(path: Path) -> str:
    """A source's text for a cache key, without the generation time OSQP writes into it."""
    return "\n".join(line for line in path.read_text().splitlines()
                     if "autogenerated by OSQP on" not in line)


def run_compiler(command: list[str], what: Path, folder: Path | None = None) -> None:
    """Run a compile or link of ``what``: its errors raise :class:`NativeBuildError`, what
    it prints on success goes to :func:`warnings.warn` as a :class:`CompilerWarning`
    (paths in ``folder``, the build's temporary one, relative to it)."""
    done = subprocess.run(command, capture_output=True, text=True)
    if folder is not None:
        done.stderr = done.stderr.replace(f"{folder}{os.sep}", "")
    if done.returncode != 0:
        raise NativeBuildError(f"{' '.join(command[:2])} ... {what} failed:\n"
                               f"{done.stderr[-2000:]}")
    if done.stderr.strip():
        warnings.warn(f"{what}: {done.stderr.strip()[-4000:]}", CompilerWarning, stacklevel=2)


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class NativeStep:
    """One instance of the compiled controller (``wievle_ctrl_*``), called through ctypes.

    Every instance's state is in its own workspace (``wievle_ctrl_new``), so the instances
    of one problem share one load of the library.

    Parameters
    ----------
    problem : NativeProblem
    test_hooks : bool
        Load the build with :data:`TEST_HOOKS` (:meth:`fail_next_update`).
    """

    def __init__(self, problem: NativeProblem, test_hooks: bool = False) -> None:
        library = build_library(problem, test_hooks)
        self._lib = ctypes.CDLL(str(library))
        self.library = library
        lib = self._lib
        lib.wievle_ctrl_new.restype = ctypes.c_void_p
        lib.wievle_ctrl_free.argtypes = [ctypes.c_void_p]
        lib.wievle_ctrl_reset.argtypes = [ctypes.c_void_p, _D]
        lib.wievle_ctrl_reset.restype = ctypes.c_int
        lib.wievle_ctrl_set_health.argtypes = [ctypes.c_void_p, _D]
        lib.wievle_ctrl_step_ex.argtypes = [ctypes.c_void_p, ctypes.c_double, _D, _D,
                                            ctypes.c_int, _D]
        lib.wievle_ctrl_overrun.argtypes = [ctypes.c_void_p, _D]
        lib.wievle_ctrl_info.argtypes = [ctypes.c_void_p, _I, _I, _I, _D]
        lib.wievle_ctrl_timing.argtypes = [ctypes.c_void_p, _D, _D]
        lib.wievle_ctrl_plan.argtypes = [ctypes.c_void_p, _D, _I]
        lib.wievle_ctrl_disturbance.argtypes = [ctypes.c_void_p, _D]
        if test_hooks:
            lib.wievle_ctrl_test_fail_next_update.argtypes = [ctypes.c_void_p]
            if problem.qp is not None:
                lib.wievle_ctrl_test_threads_fail.argtypes = [ctypes.c_int]
        self.horizon = int(lib.wievle_ctrl_horizon())
        handle = lib.wievle_ctrl_new()
        if not handle:
            raise NativeBuildError("wievle_ctrl_new failed (out of memory)")
        self._handle = ctypes.c_void_p(handle)
        self._x = np.zeros(12)
        self._ref = np.zeros(4)
        self._T = np.zeros(4)
        self._vec4 = np.zeros(4)
        self._plan = np.zeros((self.horizon, 4))
        self._ints = (ctypes.c_int(), ctypes.c_int(), ctypes.c_int())
        self._ms = ctypes.c_double()
        self._p = {name: arr.ctypes.data_as(_D) for name, arr in
                   (("x", self._x), ("ref", self._ref), ("T", self._T), ("v4", self._vec4),
                    ("plan", self._plan))}

    def __del__(self) -> None:
        handle = getattr(self, "_handle", None)
        if handle is not None and handle.value:
            self._lib.wievle_ctrl_free(handle)
            self._handle = None

    def reset(self, x0: np.ndarray) -> int:
        """``wievle_ctrl_reset``; returns its code."""
        self._x[:] = x0
        return int(self._lib.wievle_ctrl_reset(self._handle, self._p["x"]))

    def set_health(self, health: np.ndarray) -> int:
        """``wievle_ctrl_set_health``; returns its code."""
        self._vec4[:] = health
        return int(self._lib.wievle_ctrl_set_health(self._handle, self._p["v4"]))

    def step(self, t: float, x: np.ndarray, reference: np.ndarray, force_fail: bool
             ) -> tuple[int, np.ndarray]:
        """``wievle_ctrl_step_ex``: (return code, thrust [N] (4,), a new array)."""
        self._x[:] = x
        self._ref[:] = reference
        code = self._lib.wievle_ctrl_step_ex(self._handle, t, self._p["x"], self._p["ref"],
                                             int(force_fail), self._p["T"])
        return int(code), self._T.copy()

    def overrun(self) -> np.ndarray:
        """``wievle_ctrl_overrun``: the thrust [N] (4,)."""
        self._lib.wievle_ctrl_overrun(self._handle, self._p["T"])
        return self._T.copy()

    def info(self) -> tuple[str, int, int, float]:
        """(status name, iterations, QP iterations, solve time [ms]) of the last call."""
        s, i, q = self._ints
        self._lib.wievle_ctrl_info(self._handle, ctypes.byref(s), ctypes.byref(i),
                                   ctypes.byref(q), ctypes.byref(self._ms))
        return STATUS_NAMES[s.value], i.value, q.value, self._ms.value

    def timing(self) -> tuple[float, float]:
        """(model evaluations, QP solves) of the last step [ms]."""
        model, qp = ctypes.c_double(), ctypes.c_double()
        self._lib.wievle_ctrl_timing(self._handle, ctypes.byref(model), ctypes.byref(qp))
        return model.value, qp.value

    def plan(self) -> tuple[np.ndarray | None, int]:
        """(plan (N, 4) [N] or None when the hover trim is in effect, index applied)."""
        index = ctypes.c_int()
        if not self._lib.wievle_ctrl_plan(self._handle, self._p["plan"], ctypes.byref(index)):
            return None, 0
        return self._plan.copy(), index.value

    def disturbance(self) -> np.ndarray:
        """The disturbance estimate [X, Y, Z (N, NED), N (N m)]."""
        self._lib.wievle_ctrl_disturbance(self._handle, self._p["v4"])
        return self._vec4.copy()

    def fail_next_update(self) -> None:
        """Test hook: OSQP's next update of the matrix values fails (a library built with
        ``test_hooks``; the nonlinear MPCs' OSQP step only)."""
        self._lib.wievle_ctrl_test_fail_next_update(self._handle)

    def fail_thread_starts(self, fail: bool) -> None:
        """Test hook: the stage threads of the controllers made next from this library
        (``NativeStep`` of the same problem with ``test_hooks``) fail to start, as
        ``pthread_create`` can (the nonlinear MPCs' step only)."""
        self._lib.wievle_ctrl_test_threads_fail(int(fail))
