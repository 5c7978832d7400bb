"""Compile CasADi Functions to C once, cached on disk, for cheap per-step evaluation.

:func:`compiled` generates the C code of a Function (``casadi.CodeGenerator``), compiles
it with the system C compiler into a shared library named by a hash of that code (and of
the CasADi version and the compiler command), and loads it with ``casadi.external``. A
later call with the same Function, in this process or another, finds the library and
only loads it (about 40 ms for the MPC's shooting map, most of it generating the code to
hash). Measured on a 2-core machine, the 4-DOF shooting map with its Jacobians over the
N = 20 stages of the ``physical`` MPC takes 1.05 ms interpreted and 0.11 ms compiled; the
6-DOF one 4.6 ms and 0.75 ms, but its first compilation takes about 45 s and 1.6 GB of
memory (GCC's register allocation on a 100 000-instruction straight-line function).
The compiled code performs the same floating-point operations in the same order (no
``-ffast-math``, no ``-march``), so results agree with the interpreted Function to the
last bit in the tests.

Cache directory: ``$WIEVLE_CACHE_DIR``, default ``~/.cache/wievle-ocp``. Compiler:
``$CC``, default ``cc``. Without a working compiler :func:`compiled` warns and returns the
Function unchanged (interpreted).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np

from wievle_ocp.models.compile_cache import mark_used

#: Optimisation flags. -O2 ran the 4-DOF shooting map no faster than -O1 (0.11 ms both)
#: and compiled slower; -march=native would allow fused multiply-adds (other rounding)
#: and tie a shared cache to one CPU; -ffast-math would reorder the arithmetic.
CFLAGS = ("-O1", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Directory of the compiled libraries: ``$WIEVLE_CACHE_DIR`` or ~/.cache/wievle-ocp."""
    env = os.environ.get("WIEVLE_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "wievle-ocp"


def _compiler() -> str | None:
    return shutil.which(os.environ.get("CC", "cc"))


def compiled(function: ca.Function) -> ca.Function:
    """The Function as a compiled shared library (built once, cached on disk).

    Parameters
    ----------
    function : casadi.Function
        Any Function CasADi can generate C code for (SX, MX of SX, ``map``).

    Returns
    -------
    casadi.Function
        ``casadi.external`` of the cached library, with the same name, inputs and outputs;
        ``function`` itself (with a warning) when no compiler is found or compiling fails.
    """
    name = function.name()
    generator = ca.CodeGenerator(f"{name}.c")
    generator.add(function)
    code = generator.dump()
    compiler = _compiler()
    if compiler is None:
        warnings.warn(f"no C compiler ($CC or cc): {name} stays interpreted", stacklevel=2)
        return function
    key = hashlib.sha256("\0".join([code, ca.__version__, compiler, *CFLAGS]).encode())
    library = cache_dir() / f"{name}_{key.hexdigest()[:20]}.so"
    if library.is_file():
        mark_used(library)
    else:
        try:
            _build(compiler, code, library)
        except (OSError, subprocess.CalledProcessError) as exc:
            detail = getattr(exc, "stderr", "") or exc
            warnings.warn(f"compiling {name} failed ({detail}): it stays interpreted",
                          stacklevel=2)
            return function
    return ca.external(name, str(library))


def _build(compiler: str, code: str, library: Path) -> None:
    """Compile ``code`` into ``library``; atomic, so concurrent processes may race."""
    library.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=library.parent) as tmp:
        source = Path(tmp) / "f.c"
        source.write_text(code)
        target = Path(tmp) / library.name
        subprocess.run([compiler, *CFLAGS, str(source), "-o", str(target), "-lm"],
                       check=True, capture_output=True, text=True)
        os.replace(target, library)


class Evaluator:
    """Zero-copy evaluation of a Function on preallocated NumPy arrays.

    ``casadi.Function.buffer`` binds the arrays once, avoiding the per-argument
    conversions of an ordinary call (about 10 us each for the small Functions here).
    An input or output of size (r, c) is an array of shape (r,) when c == 1, else of
    shape (c, r): C order of that shape is CasADi's column-major (r, c) layout, so row j
    of the array is column j of the CasADi matrix.

    Parameters
    ----------
    function : casadi.Function
        With dense inputs and outputs (the buffers hold every entry).

    Attributes
    ----------
    args : list of arrays
        Inputs: write into them (``args[i][:] = ...``), then call.
    res : list of arrays
        Outputs, overwritten by each call.
    """

    def __init__(self, function: ca.Function) -> None:
        sparse = [f"input {i}" for i in range(function.n_in())
                  if not function.sparsity_in(i).is_dense()]
        sparse += [f"output {i}" for i in range(function.n_out())
                   if not function.sparsity_out(i).is_dense()]
        if sparse:
            raise ValueError(f"{function.name()}: {', '.join(sparse)} not dense (densify it)")
        self.function = function
        self.args = [_layout(function.size_in(i)) for i in range(function.n_in())]
        self.res = [_layout(function.size_out(i)) for i in range(function.n_out())]
        buffer, self._evaluate = function.buffer()
        for i, arr in enumerate(self.args):
            buffer.set_arg(i, memoryview(arr))
        for i, arr in enumerate(self.res):
            buffer.set_res(i, memoryview(arr))
        self._buffer = buffer  # keep the bindings alive

    def __call__(self) -> None:
        """Evaluate: ``res`` from the current ``args``."""
        self._evaluate()


def _layout(size: tuple[int, int]) -> np.ndarray:
    rows, cols = size
    return np.zeros(rows if cols == 1 else (cols, rows))
