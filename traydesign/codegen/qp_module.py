"""The MPC's QPs as a C module with persistent, hot-started daqp workspaces (``traydesign_qp.c``).

The step of a solver-based law calls its QP ``k`` through a CasADi ``external``
``traydesign_qp<k>: (f[nz], bu[na], mode) -> (z[nz], info)``: ``f`` the gradient and ``bu``
the upper bounds of the general rows at this step (computed in the CasADi step, so Python
and C compute them identically), ``mode`` a sum of :data:`MODE_SOLVE` (solve; else the call
only returns the last solution) and :data:`MODE_REINIT` (set the workspace up again first:
the step was handed a corrupt state).  The module (:func:`qp_source`) holds the constant QP
data (``H``, ``A``, the variable bounds) as static arrays, one daqp workspace per QP and a
static arena region per QP for daqp's allocations (``malloc``/``free`` of daqp's objects are
renamed to it, see :mod:`.emit`).  Per solve:

1. write ``f`` and ``bu`` into the problem, ``update_ldp(UPDATE_v | UPDATE_d)``, and solve
   *hot* (``daqp_solve`` starts from the active set the previous solve ended with);
2. if that is not optimal: *cold* retry (``deactivate_constraints``, ``reset_daqp_workspace``,
   solve from the empty active set, as a solve from scratch);
3. if that fails too the point is returned (the law's certificate decides on the fallback)
   and the workspace is set up again before the next solve.

With an iteration budget (the MPC's ``iter_budget``) the hot solve and the cold retry share at
most that many daqp iterations per call; a solve that reaches it stops (``info`` bit
:data:`INFO_STOPPED`, the law uses its fallback) and keeps its working set, so the next call
continues from there: the real-time bound of the step, as :class:`traydesign.controllers.mpc.QPWorkspace`
does in Python.

Non-finite data never reach daqp: the call returns NaN (the certificate fails) and the
workspace is set up again (``info`` bit :data:`INFO_REINIT`).  ``traydesign_qp_setup_all``
sets every workspace up (``traydesign_ctrl_init`` calls it; a first solve without it sets up
lazily).

The same source is compiled into a small shared library for the Python evaluation of the step
(:func:`qp_library`, cached by the sha256 of its sources), so the Python reference and the
deployed C run the same solver code on the same data.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from . import templates

QP_SOURCE = "traydesign_qp.c"  #: the module's file name (its head is the template of that name + ``.in``)
QP_PROBLEM = "traydesign_qp_problem.c.in"  #: template of one QP's data, workspace and entry point
QP_SETUP = "traydesign_qp_setup.c.in"  #: template of the module's end: every workspace set up
MODE_SOLVE = 1  #: mode bit: solve (else only return the last solution)
MODE_REINIT = 2  #: mode bit: set the workspace up again before anything else
INFO_COLD = 1  #: info bit: the hot start was not optimal, the cold retry ran
INFO_FAILED = 2  #: info bit: the cold retry was not optimal either
INFO_REINIT = 4  #: info bit: the workspace was set up again in this call
INFO_STOPPED = 8  #: info bit: the solve stopped at the iteration budget (the next call continues it)
#: compiler flags of both the emitted folder and the Python-side library (bit-for-bit equal)
CFLAGS = ("-O2", "-std=c99", "-fPIC", "-fno-fast-math", "-ffp-contract=off")


def _arr(values) -> str:
    vals = np.asarray(values, float).ravel()
    out, line = [], []
    for v in vals:
        line.append("INFINITY" if v == np.inf else "-INFINITY" if v == -np.inf else repr(float(v)))
        if len(line) == 6:
            out.append(", ".join(line))
            line = []
    if line:
        out.append(", ".join(line))
    return "{\n  " + ",\n  ".join(out or ["0.0"]) + "}"


def arena_bytes(n: int, n_rows: int) -> int:
    """Bytes of one QP's arena region: daqp's workspace for ``n`` variables and ``n_rows``
    general rows (``M`` n x (n + rows), ``R^-1``, LDL factors of the working set, bounds,
    scalings and iterates of the n + rows constraints), 16-byte aligned blocks, 25 % margin."""
    m = n + n_rows
    doubles = n * m + n * n + (n + 3) ** 2 + 8 * m + 16 * n + 64
    ints = 2 * m + 2 * n + 64
    raw = 8 * doubles + 4 * ints + 64 * 16
    return int(math.ceil(raw * 1.25 / 4096) * 4096)


def _rows(n: int) -> str:
    return ", ".join(str(i) for i in range(n))


def qp_source(qps, iter_budget: int | None = None) -> str:
    """C source of the module for the condensed QPs ``qps`` (primary first); ``iter_budget``
    the daqp iterations per call of each QP (``None``: daqp's own limit per solve)."""
    from ..controllers.mpc.qp import DAQP_ITER_LIMIT, iter_budget_check

    iter_budget = iter_budget_check(iter_budget)
    arena = max(arena_bytes(q.H.shape[0], q.A.shape[0]) for q in qps)
    parts = [templates.render(QP_SOURCE + templates.SUFFIX, {"arena": int(arena)})]
    for k, q in enumerate(qps):
        parts.append(templates.render(QP_PROBLEM, {
            "k": k, "nz": q.H.shape[0], "na": q.A.shape[0], "H": _arr(q.H), "A": _arr(q.A), "lbx": _arr(q.lbx),
            "ubx": _arr(q.ubx), "b0": _arr(q.b0), "g0": _arr(q.g0), "rows_nz": _rows(q.H.shape[0]),
            "rows_na": _rows(q.A.shape[0]), "budgeted": int(iter_budget is not None),
            "limit": int(DAQP_ITER_LIMIT if iter_budget is None else iter_budget)}))
    parts.append(templates.render(QP_SETUP, {
        "setup_calls": "".join(f"  rc |= qp{k}_setup(1);\n" for k in range(len(qps))), "n_qps": len(qps)}))
    return "".join(parts)


def _cache_dir() -> Path:
    base = os.environ.get("TRAYDESIGN_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME")
                                                                or os.path.expanduser("~/.cache"), "traydesign")
    return Path(base) / "qp"


def qp_library(source: str) -> Path:
    """The shared library of ``source`` (plus the arena and daqp's renamed objects), built once
    and cached under ``$TRAYDESIGN_CACHE/qp`` (default ``~/.cache/traydesign/qp``) by the sha256
    of everything that goes into it.  ``ValueError`` if gcc is missing or fails."""
    from . import daqp_bundle

    objs = daqp_bundle.daqp_objects()
    alloc = templates.render(daqp_bundle.DAQP_ALLOC + templates.SUFFIX, {"arena_bytes": arena_bytes_from(source)})
    h = hashlib.sha256(source.encode() + alloc.encode() + " ".join(CFLAGS).encode())
    for name in sorted(objs):
        h.update(objs[name])
    d = _cache_dir() / h.hexdigest()[:24]
    lib = d / "libtraydesign_qp.so"
    if lib.is_file():
        return lib
    try:
        d.mkdir(parents=True, exist_ok=True)
    except OSError:  # no writable home: a per-user folder in the temporary directory
        d = Path(tempfile.gettempdir()) / f"traydesign-{os.getuid()}" / "qp" / h.hexdigest()[:24]
        lib = d / "libtraydesign_qp.so"
        if lib.is_file():
            return lib
        d.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="traydesign-qp-", dir=d) as tmp:
        t = Path(tmp)
        for name, text in daqp_bundle.daqp_headers().items():
            (t / name).parent.mkdir(parents=True, exist_ok=True)
            (t / name).write_text(text)
        paths = []
        for name, blob in objs.items():
            p = t / Path(name).name
            p.write_bytes(blob)
            paths.append(str(p))
        (t / QP_SOURCE).write_text(source)
        (t / daqp_bundle.DAQP_ALLOC).write_text(alloc)
        out = t / lib.name
        cmd = ["gcc", *CFLAGS, "-I.", "-shared", "-Wl,-Bsymbolic", "-o", str(out), QP_SOURCE,
               daqp_bundle.DAQP_ALLOC, *paths, "-lm"]
        try:
            p = subprocess.run(cmd, cwd=t, capture_output=True, text=True)
        except FileNotFoundError:
            raise ValueError("build: gcc not found (needed to evaluate the MPC step in Python)") from None
        if p.returncode != 0:
            raise ValueError(f"build: gcc failed on the QP module: {(p.stderr.splitlines() or ['?'])[0]}")
        os.replace(out, lib)  # atomic: concurrent builders end with one complete file
    return lib


def arena_bytes_from(source: str) -> int:
    for line in source.splitlines():
        if line.startswith("#define ARENA_BYTES "):
            return int(line.split()[2])
    raise ValueError("qp module: no ARENA_BYTES")


class QPModule:
    """The QP module of a law's condensed QPs: its C ``source``, the shared library built from
    it, one CasADi ``external`` per QP (:attr:`functions`) and :meth:`setup_all`."""

    def __init__(self, qps, iter_budget: int | None = None):
        self.qps = list(qps)
        self.iter_budget = iter_budget
        self.source = qp_source(self.qps, iter_budget)
        self.arena_bytes = arena_bytes_from(self.source)
        self.library = qp_library(self.source)
        self.functions = [ca.external(f"traydesign_qp{k}", str(self.library)) for k in range(len(self.qps))]
        self._lib = ctypes.CDLL(str(self.library))  # the same handle CasADi opened: same workspaces
        self._lib.traydesign_qp_setup_all.restype = ctypes.c_int

    def setup_all(self) -> None:
        """Set every workspace up again (what ``traydesign_ctrl_init`` does in C)."""
        if self._lib.traydesign_qp_setup_all() != 0:
            raise RuntimeError("traydesign_qp_setup_all failed")


__all__ = ["INFO_COLD", "INFO_FAILED", "INFO_REINIT", "INFO_STOPPED", "MODE_REINIT", "MODE_SOLVE", "QPModule",
           "arena_bytes", "qp_library", "qp_source"]
