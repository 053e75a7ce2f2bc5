"""Stage functions compiled to machine code once per machine (C from CasADi, the system's C
compiler), cached on disk by the hash of their source.

The planner's costliest stage functions -- the Jacobian and the Lagrangian Hessian of one RK4
interval of the pendulum -- take the system's parameters as inputs, so one compiled library
serves every system, distance and grid.  Without a compiler (or with ``TRAYDESIGN_NATIVE=0``)
CasADi's virtual machine evaluates the same functions (the same numbers, several times slower).

Every IPOPT solve of the planner runs CasADi's own OpenBLAS (MUMPS's dense kernels) on one thread
(:func:`single_threaded`): the same request then takes the same iterates wherever it is solved (a
command, a pool worker, a Dask worker; on two threads the factorizations round differently and a
grid attempt can end on another size), and two workers of a map do not fight over the two cores.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

#: gcc flags.  Measured on the RK4 Hessian (26,586 instructions): CasADi's VM 48 ms per 96
#: intervals, -O0 9 ms (compiled in 1.3 s CPU), -O1 3 ms (33 s CPU); the linear algebra then
#: dominates an iteration, so -O0, for a first run that does not wait half a minute
FLAGS = ("-O0", "-fPIC", "-shared")


def cache_dir() -> Path:
    """Where compiled stage functions live: ``$TRAYDESIGN_CACHE`` or ``~/.cache/traydesign``."""
    root = os.environ.get("TRAYDESIGN_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "traydesign")
    return Path(root) / "planner"


def enabled() -> bool:
    return os.environ.get("TRAYDESIGN_NATIVE", "1") != "0" and shutil.which("gcc") is not None


def _source(fn: ca.Function, name: str) -> str:
    renamed = ca.Function(name, fn.sx_in(), fn.call(fn.sx_in()))
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(renamed)
    return cg.dump()


def native(fn: ca.Function, key: str) -> ca.Function:
    """``fn`` (an SX Function) as compiled code, or ``fn`` itself if compiling is off or fails.
    ``key`` names what ``fn`` is computed from (e.g. the serialized stage function it is a
    derivative of): the library is found by it without generating the source again."""
    if not enabled() or not fn.is_a("SXFunction"):
        return fn
    digest = hashlib.sha256(" ".join((key, fn.name(), *FLAGS, ca.__version__)).encode()).hexdigest()[:16]
    name = f"{fn.name()}_{digest}"
    folder = cache_dir()
    lib = folder / f"{name}.so"
    if not lib.is_file():
        try:
            folder.mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(_source(fn, name))
                out = Path(tmp) / f"{name}.so"
                subprocess.run(["gcc", *FLAGS, str(src), "-o", str(out), "-lm"], check=True,
                               capture_output=True, timeout=600)
                os.replace(out, lib)  # atomic: a concurrent process sees no half-written library
        except (OSError, subprocess.SubprocessError):
            return fn
    try:
        return ca.external(name, str(lib))
    except RuntimeError:
        return fn


#: CasADi's bundled OpenBLAS, the library MUMPS links to (beside ``casadi/__init__.py``)
OPENBLAS = "libcasadi-tp-openblas.so.0"


@functools.cache
def _openblas():
    lib = Path(ca.__file__).with_name(OPENBLAS)
    try:
        return ctypes.CDLL(str(lib)) if lib.is_file() else None
    except OSError:
        return None


def single_threaded() -> None:
    """CasADi's OpenBLAS on one thread in this process (nothing if this CasADi build has none).
    Measured on a scoreboard grid plan (1 m, 3 models), alone on the two cores: 18.7 s wall and
    16.7 s CPU on one thread against 12.0 s and 22.4 s on two -- and two plans at once, as a study
    solves them, share the cores instead of each spinning two threads."""
    lib = _openblas()
    if lib is not None:
        lib.openblas_set_num_threads(1)


def blas_threads() -> int | None:
    """The threads CasADi's OpenBLAS uses now (``None`` if this build has none)."""
    lib = _openblas()
    return None if lib is None else int(lib.openblas_get_num_threads())
