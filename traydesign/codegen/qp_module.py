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


_HEAD = r"""/* traydesign_qp.c -- the MPC's condensed QP(s) on persistent, hot-started daqp workspaces.
 *
 * Called by the generated step as traydesign_qp<k>(f[nz], bu[na], mode) -> (z[nz], info).
 * Per solve: the gradient f and the bounds bu are written into the problem,
 * update_ldp(UPDATE_v | UPDATE_d) refreshes daqp's LDP, and daqp_solve starts from the active
 * set of the previous solve (hot start); if that is not optimal, a cold retry from the empty
 * active set; if that fails too, the point is returned (the step's certificate then selects
 * its fallback) and the workspace is set up again before the next solve.  mode: 1 solve,
 * 2 set up again first (the step was given a corrupt state).  info: 1 cold retry ran, 2 the
 * retry failed, 4 the workspace was set up again in this call, 8 the solve stopped at the
 * iteration budget (BUDGETED: LIMIT daqp iterations per call; the working set is kept and the
 * next call continues from it).  Non-finite data never reach
 * daqp.  The constant data (H, A, bounds) are below; daqp's allocations (made at set-up only)
 * come from one static region per QP (traydesign_daqp_alloc.c).  No heap, no lock: one thread
 * at a time.
 */
#include <math.h>
#include <stddef.h>
#include <string.h>

#include "daqp/api.h"
#include "daqp/auxiliary.h"
#include "daqp/daqp.h"
#include "daqp/utils.h"

typedef long long int casadi_int; /* as traydesign_gen.c (casadi_int = long long int) */

void traydesign_daqp_arena_use(unsigned char *base, size_t size);
int traydesign_qp_setup_all(void);

#define ARENA_BYTES %(arena)d
"""

_QP = r"""
/* ---- QP %(k)d: %(nz)d variables, %(na)d general rows ------------------------------------ */
#define NZ%(k)d %(nz)d
#define NA%(k)d %(na)d
#define BUDGETED%(k)d %(budgeted)d /* 1: at most LIMIT daqp iterations per call (hot and cold together) */
#define LIMIT%(k)d %(limit)d
static const double qp%(k)d_H[NZ%(k)d * NZ%(k)d] = %(H)s;
static const double qp%(k)d_A[NA%(k)d * NZ%(k)d] = %(A)s; /* row major */
static const double qp%(k)d_lbx[NZ%(k)d] = %(lbx)s;
static const double qp%(k)d_ubx[NZ%(k)d] = %(ubx)s;
static const double qp%(k)d_bu0[NA%(k)d] = %(b0)s; /* bounds at the zero state (first set-up) */
static const double qp%(k)d_g0[NZ%(k)d] = %(g0)s;
static double qp%(k)d_Hw[NZ%(k)d * NZ%(k)d], qp%(k)d_Aw[NA%(k)d * NZ%(k)d]; /* daqp takes non-const data */
static double qp%(k)d_f[NZ%(k)d], qp%(k)d_bu[NZ%(k)d + NA%(k)d], qp%(k)d_bl[NZ%(k)d + NA%(k)d];
static double qp%(k)d_x[NZ%(k)d], qp%(k)d_lam[NZ%(k)d + NA%(k)d];
static int qp%(k)d_sense[NZ%(k)d + NA%(k)d];
static DAQPProblem qp%(k)d_prob;
static DAQPWorkspace qp%(k)d_work;
static DAQPResult qp%(k)d_res;
static int qp%(k)d_ready = 0;
static union { long double ld; double d; unsigned char b[ARENA_BYTES]; } qp%(k)d_arena;

/* (Re)build the workspace: daqp's blocks are carved from this QP's arena region, which starts
 * empty (the previous blocks are dropped with it).  defaults: load the gradient and bounds of
 * the zero state first (else the ones written by the caller are used, so that a set-up followed
 * by a solve is exactly a solve from scratch). */
static int qp%(k)d_setup(int defaults) {
  int i;
  double t = 0.0;
  free_daqp_workspace(&qp%(k)d_work); /* frees only what did not come from the arena (nothing) */
  free_daqp_ldp(&qp%(k)d_work);
  memset(&qp%(k)d_work, 0, sizeof qp%(k)d_work);
  traydesign_daqp_arena_use(qp%(k)d_arena.b, ARENA_BYTES);
  memcpy(qp%(k)d_Hw, qp%(k)d_H, sizeof qp%(k)d_H);
  memcpy(qp%(k)d_Aw, qp%(k)d_A, sizeof qp%(k)d_A);
  for (i = 0; i < NZ%(k)d; i++) {
    qp%(k)d_bl[i] = qp%(k)d_lbx[i];
    qp%(k)d_bu[i] = qp%(k)d_ubx[i];
  }
  for (i = 0; i < NA%(k)d; i++) qp%(k)d_bl[NZ%(k)d + i] = -INFINITY; /* as CasADi passes an absent bound */
  if (defaults) {
    memcpy(qp%(k)d_f, qp%(k)d_g0, sizeof qp%(k)d_g0);
    memcpy(qp%(k)d_bu + NZ%(k)d, qp%(k)d_bu0, sizeof qp%(k)d_bu0);
  }
  memset(qp%(k)d_sense, 0, sizeof qp%(k)d_sense);
  qp%(k)d_prob.n = NZ%(k)d;
  qp%(k)d_prob.m = NZ%(k)d + NA%(k)d;
  qp%(k)d_prob.ms = NZ%(k)d;
  qp%(k)d_prob.H = qp%(k)d_Hw;
  qp%(k)d_prob.f = qp%(k)d_f;
  qp%(k)d_prob.A = qp%(k)d_Aw;
  qp%(k)d_prob.bupper = qp%(k)d_bu;
  qp%(k)d_prob.blower = qp%(k)d_bl;
  qp%(k)d_prob.sense = qp%(k)d_sense;
  qp%(k)d_res.x = qp%(k)d_x;
  qp%(k)d_res.lam = qp%(k)d_lam;
  qp%(k)d_ready = setup_daqp(&qp%(k)d_prob, &qp%(k)d_work, &t) >= 0;
  traydesign_daqp_arena_use(NULL, 0);
  return qp%(k)d_ready ? 0 : -1;
}

int traydesign_qp%(k)d(const double **arg, double **res, casadi_int *iw, double *w, int mem) {
  const double *f = arg[0], *bu = arg[1];
  int mode = arg[2] ? (int)arg[2][0] : 0, info = 0, i, finite = 1;
  /* set up again: asked to, or after a failure (a first set-up is not reported as a re-init) */
  int again = (mode & 2) || !qp%(k)d_ready;
  (void)iw; (void)w; (void)mem;
  if (again && ((mode & 2) || qp%(k)d_work.qp != NULL)) info |= 4;
  if (mode & 1) {
    for (i = 0; i < NZ%(k)d; i++) finite &= isfinite(f[i]) != 0;
    for (i = 0; i < NA%(k)d; i++) finite &= isfinite(bu[i]) != 0;
  }
  if (!(mode & 1) || !finite) {
    if (again || !finite) qp%(k)d_setup(1);
    if (!finite) { /* never handed to daqp: the certificate fails on NaN */
      for (i = 0; i < NZ%(k)d; i++) qp%(k)d_x[i] = NAN;
      info |= 2;
    }
  } else {
    int left = LIMIT%(k)d; /* this call's iterations: the budget, or daqp's own limit per solve */
    memcpy(qp%(k)d_f, f, sizeof qp%(k)d_f);
    memcpy(qp%(k)d_bu + NZ%(k)d, bu, sizeof(double) * NA%(k)d);
    if (again) { /* a solve from scratch: set up with this step's data, cold */
      if (qp%(k)d_setup(0) == 0) {
        qp%(k)d_work.settings->iter_limit = left;
        daqp_solve(&qp%(k)d_res, &qp%(k)d_work);
        if (BUDGETED%(k)d && qp%(k)d_res.exitflag == EXIT_ITERLIMIT) info |= 8; /* continued next call */
        else if (qp%(k)d_res.exitflag != EXIT_OPTIMAL) info |= 1 | 2;
      } else {
        for (i = 0; i < NZ%(k)d; i++) qp%(k)d_x[i] = NAN;
        info |= 2;
      }
    } else {
      qp%(k)d_work.settings->iter_limit = left;
      update_ldp(UPDATE_v | UPDATE_d, &qp%(k)d_work);
      daqp_solve(&qp%(k)d_res, &qp%(k)d_work); /* hot: from the previous active set */
      if (BUDGETED%(k)d && qp%(k)d_res.exitflag == EXIT_ITERLIMIT) {
        info |= 8; /* the working set is kept: the next call continues from it */
      } else if (qp%(k)d_res.exitflag != EXIT_OPTIMAL) { /* cold retry from the empty active set */
        info |= 1;
        if (BUDGETED%(k)d) left -= qp%(k)d_res.iter;
        if (left < 1) {
          info |= 2;
        } else {
          deactivate_constraints(&qp%(k)d_work);
          reset_daqp_workspace(&qp%(k)d_work);
          qp%(k)d_work.settings->iter_limit = left;
          daqp_solve(&qp%(k)d_res, &qp%(k)d_work);
          if (BUDGETED%(k)d && qp%(k)d_res.exitflag == EXIT_ITERLIMIT) info |= 8;
          else if (qp%(k)d_res.exitflag != EXIT_OPTIMAL) info |= 2;
        }
      }
    }
    if (info & 2) qp%(k)d_ready = 0; /* set up again before the next solve */
  }
  if (res[0]) memcpy(res[0], qp%(k)d_x, sizeof qp%(k)d_x);
  if (res[1]) res[1][0] = (double)info;
  return 0;
}

/* CasADi external interface (Python side): (f[nz], bu[na], mode) -> (z[nz], info), dense */
static const casadi_int qp%(k)d_sp_f[] = {NZ%(k)d, 1, 0, NZ%(k)d, %(rows_nz)s};
static const casadi_int qp%(k)d_sp_b[] = {NA%(k)d, 1, 0, NA%(k)d, %(rows_na)s};
static const casadi_int qp%(k)d_sp_s[] = {1, 1, 0, 1, 0};
int traydesign_qp%(k)d_n_in(void) { return 3; }
int traydesign_qp%(k)d_n_out(void) { return 2; }
const casadi_int *traydesign_qp%(k)d_sparsity_in(casadi_int i) {
  return i == 0 ? qp%(k)d_sp_f : i == 1 ? qp%(k)d_sp_b : qp%(k)d_sp_s;
}
const casadi_int *traydesign_qp%(k)d_sparsity_out(casadi_int i) { return i == 0 ? qp%(k)d_sp_f : qp%(k)d_sp_s; }
int traydesign_qp%(k)d_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w) {
  *sz_arg = 3; *sz_res = 2; *sz_iw = 0; *sz_w = 0;
  return 0;
}
"""


def _rows(n: int) -> str:
    return ", ".join(str(i) for i in range(n))


def qp_source(qps, iter_budget: int | None = None) -> str:
    """C source of the module for the condensed QPs ``qps`` (primary first); ``iter_budget``
    the daqp iterations per call of each QP (``None``: daqp's own limit per solve)."""
    from ..controllers.mpc.qp import DAQP_ITER_LIMIT, iter_budget_check

    iter_budget = iter_budget_check(iter_budget)
    arena = max(arena_bytes(q.H.shape[0], q.A.shape[0]) for q in qps)
    parts = [_HEAD % {"arena": arena}]
    for k, q in enumerate(qps):
        parts.append(_QP % {"k": k, "nz": q.H.shape[0], "na": q.A.shape[0], "H": _arr(q.H), "A": _arr(q.A),
                            "lbx": _arr(q.lbx), "ubx": _arr(q.ubx), "b0": _arr(q.b0), "g0": _arr(q.g0),
                            "rows_nz": _rows(q.H.shape[0]), "rows_na": _rows(q.A.shape[0]),
                            "budgeted": int(iter_budget is not None),
                            "limit": DAQP_ITER_LIMIT if iter_budget is None else iter_budget})
    calls = "".join(f"  rc |= qp{k}_setup(1);\n" for k in range(len(qps)))
    parts.append("\n/* every workspace set up from the constant data (traydesign_ctrl_init) */\n"
                 "int traydesign_qp_setup_all(void) {\n  int rc = 0;\n" + calls + "  return rc;\n}\n\n"
                 "unsigned long traydesign_qp_count(void) { return " + f"{len(qps)}UL; }}\n")
    return "".join(parts)


def _cache_dir() -> Path:
    base = os.environ.get("TRAYDESIGN_CACHE") or os.path.join(os.environ.get("XDG_CACHE_HOME")
                                                                or os.path.expanduser("~/.cache"), "traydesign")
    return Path(base) / "qp"


def qp_library(source: str) -> Path:
    """The shared library of ``source`` (plus the arena and daqp's renamed objects), built once
    and cached under ``$TRAYDESIGN_CACHE/qp`` (default ``~/.cache/traydesign/qp``) by the sha256
    of everything that goes into it.  ``ValueError`` if gcc is missing or fails."""
    from . import daqp_bundle, templates

    objs = daqp_bundle.daqp_objects()
    alloc = templates.DAQP_ALLOC.substitute(arena_bytes=arena_bytes_from(source))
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
        (t / "traydesign_qp.c").write_text(source)
        (t / daqp_bundle.DAQP_ALLOC).write_text(alloc)
        out = t / lib.name
        cmd = ["gcc", *CFLAGS, "-I.", "-shared", "-Wl,-Bsymbolic", "-o", str(out), "traydesign_qp.c",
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
