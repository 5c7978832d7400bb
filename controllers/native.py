"""The MPC step as C code: generate it, compile it once (cached on disk) and call it.

Every MPC of :mod:`wievle_ocp.controllers.linear_mpc` and :mod:`wievle_ocp.controllers.nmpc` runs
its whole step
(disturbance observer, reference governor, constraints, QP, fallback chain, thrust bounds
with health) in one C function, ``wievle_ctrl_step`` of ``controllers/native/wievle_ctrl.c``.
A controller describes its problem as a :class:`NativeProblem` (sizes, weights, the QP's
constant data, the CasADi Functions of its prediction); :func:`source_files` turns that into
C sources:

- ``wv_data.h`` / ``wv_data.c``: the problem's constants;
- ``wv_model.c`` / ``wv_model.h``: the CasADi Functions (``casadi.CodeGenerator``);
- the QP solver: ``osqp/`` for the nonlinear MPCs' sparse QP, OSQP's own embedded code
  generation (mode 2: vectors and matrix values are updated in place, the sparsity is
  fixed), set up on the problem's initial data; ``daqp/`` for the linear MPC's condensed
  QP, the dense active-set solver DAQP (vendored C, ``controllers/native/daqp``);
- ``wievle_ctrl.c`` / ``wievle_ctrl.h``: the step, hand-written, shared by every controller.

The Python controllers call the compiled library through :class:`NativeStep` (ctypes), and
``wievle export`` (:mod:`controllers.export`) writes the same sources with a Makefile and
an example program: the vehicle runs the computation the simulations ran.

The library is cached in :func:`wievle_ocp.models.codegen.cache_dir` under a hash of everything that
goes into it (the sources other than OSQP's, the OSQP problem data and settings, the CasADi
and OSQP versions, the compiler and its flags), so only the first construction on a
machine pays the OSQP code generation and the compile.
"""

from __future__ import annotations

import _ctypes
import ctypes
import hashlib
import os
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
#: -O2 (`wievle bench mpc --runs 3`, alternating, session 8), with bit-identical thrusts on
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
GLUE_FILES = ("wievle_ctrl.c", "wievle_ctrl.h")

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
    _sources: dict[str, str] = field(default_factory=dict, compare=False, repr=False)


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


def _glue_files() -> dict[str, str]:
    folder = resources.files("wievle_ocp.controllers") / "native"
    return {name: (folder / name).read_text() for name in GLUE_FILES}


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


def source_files(problem: NativeProblem) -> dict[str, str]:
    """The controller's own C sources (all but OSQP's), by file name; built once."""
    if not problem._sources:
        problem._sources.update({**_glue_files(), **_data_files(problem),
                                 **_model_files(problem)})
    return problem._sources


def write_osqp(problem: NativeProblem, folder: Path) -> None:
    """OSQP's embedded code (mode 2) for the problem's QP into ``folder``."""
    qp = problem.qp
    solver = osqp.OSQP()
    solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **qp.settings())
    solver.codegen(str(folder), parameters="matrices", prefix=OSQP_PREFIX, force_rewrite=True)
    for extra in ("emosqp.c", "setup.py", "bindings.cpp", "CMakeLists.txt", "Makefile"):
        (folder / extra).unlink(missing_ok=True)   # the Python-extension build and demo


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


def write_sources(problem: NativeProblem, folder: Path) -> None:
    """Every source of the controller (its own and its QP solver's) into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for name, text in source_files(problem).items():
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
    if problem.qp is not None:
        h.update(problem.qp.digest())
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
                _run([cc, *flags, *includes, "-c", str(source), "-o", str(partial)],
                     source.relative_to(folder))
                os.replace(partial, obj)
            return obj

        with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
            objects = list(pool.map(compile_one, jobs))
        target = folder / library.name
        _run([cc, "-shared", "-pthread", *map(str, objects), "-o", str(target), "-lm"],
             Path(library.name))
        os.replace(target, library)
    return library


def compile_jobs(folder: Path, step_flags: tuple[str, ...] = ()
                 ) -> list[tuple[Path, list[Path], tuple[str, ...]]]:
    """(source, headers it includes, flags) of every C file of a folder written by
    :func:`write_sources` (the Makefile of ``wievle export`` compiles the same);
    ``step_flags`` are added to the step's own files."""
    own_headers = sorted(folder.glob("wv*.h")) + [folder / "wievle_ctrl.h"]
    osqp_dir, daqp_dir = folder / "osqp", folder / "daqp"
    if osqp_dir.is_dir():
        solver_headers = sorted((osqp_dir / "inc").rglob("*.h")) + [
            osqp_dir / "osqp_configure.h"]
        own_headers += sorted(osqp_dir.glob("*workspace.h"))
        solver_sources = osqp_sources(osqp_dir)
    else:
        solver_headers = sorted((daqp_dir / "include").glob("*.h"))
        solver_sources = sorted((daqp_dir / "src").glob("*.c"))
    solver_quiet = OSQP_QUIET if osqp_dir.is_dir() else ()
    jobs = [(folder / "wv_model.c", [], (*MODEL_CFLAGS, *WARNINGS, *MODEL_QUIET))]
    jobs += [(source, solver_headers, (*CFLAGS, *WARNINGS, *solver_quiet))
             for source in solver_sources]
    jobs += [(folder / name, own_headers + solver_headers, (*CFLAGS, *WARNINGS, *step_flags))
             for name in ("wievle_ctrl.c", "wv_data.c")]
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


def _run(command: list[str], what: Path) -> None:
    """Run a compile or link of ``what``: its errors raise, its warnings are warned."""
    done = subprocess.run(command, capture_output=True, text=True)
    if done.returncode != 0:
        raise NativeBuildError(f"{' '.join(command[:2])} ... {what} failed:\n"
                               f"{done.stderr[-2000:]}")
    if done.stderr.strip():
        warnings.warn(f"{what}: {done.stderr.strip()[-4000:]}", CompilerWarning, stacklevel=2)


_D = ctypes.POINTER(ctypes.c_double)
_I = ctypes.POINTER(ctypes.c_int)


class NativeStep:
    """One instance of the compiled controller (``wievle_ctrl_*``), called through ctypes.

    The OSQP workspace of the library is static, so each instance loads its own copy of the
    library file (a unique name, unlinked once loaded).

    Parameters
    ----------
    problem : NativeProblem
    test_hooks : bool
        Load the build with :data:`TEST_HOOKS` (:meth:`fail_next_update`).
    """

    def __init__(self, problem: NativeProblem, test_hooks: bool = False) -> None:
        library = build_library(problem, test_hooks)
        fd, private = tempfile.mkstemp(suffix=".so", dir=library.parent)
        os.close(fd)
        try:
            shutil.copyfile(library, private)
            self._lib = ctypes.CDLL(private)
        finally:
            os.unlink(private)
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
            _ctypes.dlclose(self._lib._handle)   # each instance maps its own copy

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
