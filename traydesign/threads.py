"""One BLAS thread per process, for numpy's OpenBLAS and for CasADi's own.

CasADi bundles an OpenBLAS of its own (``casadi/libcasadi-tp-openblas.so.0``), the one MUMPS runs
its dense kernels on in every IPOPT solve; threadpoolctl does not see it (its name does not start
with ``libopenblas``).  :func:`casadi_single_threaded` sets it to one thread by ctypes, without
importing CasADi (the loader matches the library by name, so IPOPT's plugins, loaded later, link to
the same copy).  Every planner solve asks for it, so the same request takes the same iterates
wherever it is solved -- a command, a pool worker, a Dask worker: on two threads the
factorizations round differently and a grid attempt can end on another size -- and two workers of
a map do not fight over the two cores.  Measured on a scoreboard grid plan (1 m, 3 models) alone on
the two cores: 18.7 s wall and 16.7 s CPU on one thread against 12.0 s and 22.4 s on two; a single
plan on an idle machine is that much slower in wall time, a study's map of plans faster.
"""

from __future__ import annotations

import ctypes
import functools
import importlib.util
from pathlib import Path

#: CasADi's bundled OpenBLAS, by the name its plugins link to (the ``.so`` and ``.so.0.3`` beside
#: it are separate copies: loading one of those would give a second library)
OPENBLAS = "libcasadi-tp-openblas.so.0"


@functools.cache
def casadi_openblas() -> ctypes.CDLL | None:
    """CasADi's OpenBLAS, loaded (``None`` if CasADi or this library is not installed)."""
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        return None
    lib = Path(list(spec.submodule_search_locations)[0]) / OPENBLAS
    try:
        return ctypes.CDLL(str(lib)) if lib.is_file() else None
    except OSError:
        return None


@functools.cache
def casadi_single_threaded() -> None:
    """CasADi's OpenBLAS on one thread in this process; once per process (a forked worker inherits
    it), so never while another thread may be inside it."""
    lib = casadi_openblas()
    if lib is not None:
        lib.openblas_set_num_threads(1)


def casadi_blas_threads() -> int | None:
    """The threads CasADi's OpenBLAS uses now (``None`` if it is not installed)."""
    lib = casadi_openblas()
    return None if lib is None else int(lib.openblas_get_num_threads())
