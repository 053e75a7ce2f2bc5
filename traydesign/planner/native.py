"""Stage functions compiled to machine code once per machine (C from CasADi, the system's C
compiler), cached on disk by the hash of their source.

The planner's costliest stage functions -- the Jacobian and the Lagrangian Hessian of one RK4
interval of the pendulum -- take the system's parameters as inputs, so one compiled library
serves every system, distance and grid.  Without a compiler (or with ``TRAYDESIGN_NATIVE=0``)
CasADi's virtual machine evaluates the same functions (the same numbers, several times slower).
"""

from __future__ import annotations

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
