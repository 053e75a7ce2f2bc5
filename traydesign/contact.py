"""Friction-margin problem of the paper (eq. 10): the contact forces with the largest margin.

Given the wrench ``w_object`` the tray must apply to the object and, for a hanging tray, the
wrench ``w_total`` the ropes must apply to tray + object (both body frame, from
:func:`traydesign.models.contact_demand`), find contact forces ``f_ci`` (force of the tray on
the object, body frame, N) and rope tensions ``f_ai >= 0`` (N) maximizing ``s`` with::

    sum_i G(r_ci) f_ci = w_object                    (object Newton-Euler)
    sum_i f_ai d_ai    = force part of w_total       (ropes; d_ai unit vector anchor -> pivot)
    mu n^T f_ci - ||(1 - n n^T) f_ci|| >= s           (relaxed Coulomb cone, n = body z)

The ropes all pass through the pivot, so their torque about it vanishes, and the combined
3D-pendulum model makes the torque part of ``w_total`` zero (to round-off): only its force
rows are constraints.  A rigidly held (static) tray has no rope rows: the holder supplies any
wrench.

Two independent implementations that must agree:

* :class:`ClarabelContact` (fast path), Clarabel's own API.  The equalities are eliminated once
  per system: ``f = W^+ w_object + N_c z_c`` and ``f_a = D^+ f_total + N_a z_a`` with orthonormal
  null-space bases ``N_c``, ``N_a``, so the per-step problem has only cone constraints in
  ``y = [z_c, z_a, s]``; its matrix is fixed and only ``b`` (linear in the demanded wrenches)
  changes per step.  The wrench is then reproduced to round-off, not to the solver tolerance.
* :class:`CvxpyContact` (reference), the problem as written above in CVXPY with parameters,
  solved by Clarabel with its default settings.

``cone="pyramid"`` swaps each cone for an inscribed ``facets``-sided friction pyramid (an LP):
an inner approximation, so its ``s*`` is never above the cone's.

A solve never raises, prints or hangs on a numerical failure: it returns status
``solver_error`` with a one-line message (iterations and time are capped).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .params import skew

FEASIBLE, INFEASIBLE, SOLVER_ERROR = "feasible", "infeasible", "solver_error"
ROPES_INFEASIBLE = "rope tensions cannot be non-negative"
NONFINITE = "non-finite wrench demand"
#: caps that keep a pathological solve from hanging (the problem needs ~6-10 iterations)
MAX_ITER = 100
TIME_LIMIT_S = 5.0


@dataclass(frozen=True)
class ContactGeometry:
    """Where the forces act, body frame (m): contacts (n_c, 3), anchors (n_a, 3) or ``None``
    for a rigidly held tray; friction ``mu``; friction model ``cone`` ('soc' or 'pyramid')
    with ``facets`` sides for the pyramid."""

    contacts_body: np.ndarray
    anchors_body: np.ndarray | None
    mu: float
    cone: str = "soc"
    facets: int = 8

    def __post_init__(self):
        if self.cone not in ("soc", "pyramid"):
            raise ValueError(f"cone must be 'soc' or 'pyramid', got {self.cone!r}")
        if isinstance(self.facets, bool) or int(self.facets) != self.facets or self.facets < 3:
            raise ValueError(f"facets must be an integer >= 3, got {self.facets}")
        if not (math.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu must be non-negative, got {self.mu}")
        pts = np.asarray(self.contacts_body, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3:
            raise ValueError(f"contacts_body must have shape (n_c >= 3, 3), got {pts.shape}")
        if self.anchors_body is not None:
            a = np.asarray(self.anchors_body, dtype=float)
            if a.ndim != 2 or a.shape[1] != 3 or len(a) < 3:
                raise ValueError(f"anchors_body must have shape (n_a >= 3, 3), got {a.shape}")

    @property
    def n_c(self) -> int:
        return len(self.contacts_body)

    @property
    def n_a(self) -> int:
        return 0 if self.anchors_body is None else len(self.anchors_body)

    @property
    def n_forces(self) -> int:
        """Length of the stacked force vector ``[f_c (3 n_c), f_a (n_a)]``."""
        return 3 * self.n_c + self.n_a

    @property
    def contact_map(self) -> np.ndarray:
        """``W`` (6, 3 n_c) with ``W f = sum_i G(r_ci) f_ci``, ``f`` stacked per contact."""
        return np.hstack([np.vstack([skew(p), np.eye(3)]) for p in self.contacts_body])

    @property
    def rope_directions(self) -> np.ndarray:
        """Unit vectors from each anchor toward the pivot, shape (3, n_a), body frame."""
        a = np.asarray(self.anchors_body)
        return (-a / np.linalg.norm(a, axis=1, keepdims=True)).T

    def cone_rows(self) -> tuple[np.ndarray, list[tuple[str, int]]]:
        """Every inequality as ``slack = L x in K`` for ``x = [f_c, f_a, s]``.

        Returns ``L`` (m, 3 n_c + n_a + 1) and the cones in row order: ``('nonneg', n_a)`` for
        the tensions, then per contact ``('soc', 3)`` with rows ``(mu f_z - s, f_x, f_y)``, or
        one ``('nonneg', facets n_c)`` block ``cos(pi/k) (mu f_z - s) - d_j . f_xy`` for the
        inscribed pyramid (facet normals ``d_j`` at angles ``2 pi j / k``).
        """
        nc, na, mu = self.n_c, self.n_a, self.mu
        n = 3 * nc + na + 1
        rows, cones = [], []
        if na:
            L = np.zeros((na, n))
            L[:, 3 * nc: 3 * nc + na] = np.eye(na)
            rows.append(L)
            cones.append(("nonneg", na))
        if self.cone == "soc":
            for i in range(nc):
                L = np.zeros((3, n))
                L[0, 3 * i + 2], L[0, -1] = mu, -1.0
                L[1, 3 * i], L[2, 3 * i + 1] = 1.0, 1.0
                rows.append(L)
                cones.append(("soc", 3))
        else:
            k = int(self.facets)
            cth = math.cos(math.pi / k)
            ang = 2 * math.pi * np.arange(k) / k
            for i in range(nc):
                L = np.zeros((k, n))
                L[:, 3 * i] = -np.cos(ang)
                L[:, 3 * i + 1] = -np.sin(ang)
                L[:, 3 * i + 2] = cth * mu
                L[:, -1] = -cth
                rows.append(L)
            cones.append(("nonneg", k * nc))
        return np.vstack(rows), cones


@dataclass
class ContactResult:
    """One solve: ``s_star`` (N), ``f_contact`` (n_c, 3, body, N), ``tensions`` (n_a, N),
    ``status`` (feasible / infeasible / solver_error) and the solver's ``message``.

    ``s_star`` is ``-inf`` when the ropes cannot carry the demand (no tension solution at all)
    and ``nan`` on a solver error; forces are then ``nan``.
    """

    s_star: float
    f_contact: np.ndarray
    tensions: np.ndarray
    status: str
    message: str = ""


def _status(s: float) -> str:
    return FEASIBLE if s >= 0 else INFEASIBLE


class _ContactSolver:
    """Shared front end: :meth:`solve` wraps the allocation-light :meth:`solve_raw`."""

    geom: ContactGeometry

    def solve_raw(self, w_object: np.ndarray, w_total: np.ndarray | None = None
                  ) -> tuple[float, np.ndarray | None, str, str]:
        """``(s_star, x, status, message)`` with ``x = [f_c (3 n_c), f_a (n_a)]`` or ``None``."""
        raise NotImplementedError

    def solve(self, w_object: np.ndarray, w_total: np.ndarray | None = None) -> ContactResult:
        """Margin for the demanded wrenches (body frame, shape (6,) each; ``w_total`` is
        ignored for a rigidly held tray)."""
        g = self.geom
        s, x, status, msg = self.solve_raw(w_object, w_total)
        if x is None:
            return ContactResult(s, np.full((g.n_c, 3), np.nan), np.full(g.n_a, np.nan), status, msg)
        return ContactResult(s, x[: 3 * g.n_c].reshape(g.n_c, 3), x[3 * g.n_c:], status, msg)

    def _check_total(self, w_total):
        if self.geom.n_a and w_total is None:
            raise ValueError("w_total: required for a hanging tray (the ropes carry it)")


class ClarabelContact(_ContactSolver):
    """Fast path: Clarabel's Python API on the equality-free reduced problem (see module doc).

    Variables ``y = [z_c (null(W)), z_a (null(D)), s]``; minimize ``-s`` subject to
    ``b(w) - A y in K`` with ``A`` fixed and ``b = H [w_object; f_total]``; the forces are
    recovered as ``x = X_p w + X_N y``.  Tolerances are Clarabel's defaults (``tol``, as the
    CVXPY path uses); iterative refinement is off (this small, well-scaled problem does not
    need it, and it costs a third of the solve: ``s*`` stays within ~3e-9 N of a 1e-12
    solve).  A solve that does not end ``Solved`` or with an infeasibility certificate is
    retried once with refinement on.
    """

    def __init__(self, geom: ContactGeometry, tol: float = 1e-8):
        import clarabel

        self.geom = geom
        nc, na = geom.n_c, geom.n_a
        W = geom.contact_map
        if np.linalg.matrix_rank(W) < 6:
            raise ValueError("contacts_body: the contacts cannot resist every wrench (need 3 non-collinear)")
        # x = X_p w + X_N y, w = [w_object (6), f_total (3)], y = [z_c, z_a, s]
        blocks_p, blocks_n = [np.linalg.pinv(W)], [sla.null_space(W)]
        if na:
            D = geom.rope_directions
            if np.linalg.matrix_rank(D) < 3:
                raise ValueError("anchors_body: the ropes must span 3D (need 3 non-coplanar directions)")
            blocks_p.append(np.linalg.pinv(D))
            blocks_n.append(sla.null_space(D))
        Xp = sla.block_diag(*blocks_p)                         # (3 nc + na, 6 or 9)
        Xn = sla.block_diag(*blocks_n)                         # (3 nc + na, k_c + k_a)
        L, cones = geom.cone_rows()
        Lf, Ls = L[:, :-1], L[:, -1:]
        # slack = L x = Lf (Xp w + Xn z) + Ls s = b - A y  =>  b = (Lf Xp) w,  A = -[Lf Xn, Ls]
        A = -np.hstack([Lf @ Xn, Ls])
        A[np.abs(A) < 1e-15] = 0.0
        ny, nw = A.shape[1], Xp.shape[1]
        self._nw = nw
        self._H = Lf @ Xp                                      # (m, nw)
        # one work vector v = [w (nw), y (ny)]: b = H v[:nw] and x = M v with M = [Xp, Xn, 0]
        self._v = np.zeros(nw + ny)
        self._v_w, self._v_y = self._v[:nw], self._v[nw:]
        self._M = np.hstack([Xp, Xn, np.zeros((Xp.shape[0], 1))])
        self._A = sp.csc_matrix(A)
        self._b = np.zeros(A.shape[0])
        self._q = np.zeros(ny)
        self._q[-1] = -1.0
        self._P = sp.csc_matrix((ny, ny))
        self._cones = [clarabel.NonnegativeConeT(d) if kind == "nonneg" else clarabel.SecondOrderConeT(d)
                       for kind, d in cones]
        self._clarabel = clarabel
        self.tol = tol
        self._solver = self._make(fast=True)
        self._robust = None  # built on first need
        S = clarabel.SolverStatus
        self._solved, self._almost, self._primal_infeasible = S.Solved, S.AlmostSolved, S.PrimalInfeasible
        self._infeasible = {S.PrimalInfeasible, S.AlmostPrimalInfeasible}

    def _make(self, fast: bool):
        st = self._clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False  # required for in-place data updates
        st.input_sparse_dropzeros = False
        st.max_iter = MAX_ITER if fast else 2 * MAX_ITER
        st.time_limit = TIME_LIMIT_S
        st.max_threads = 1
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = self.tol
        st.iterative_refinement_enable = not fast
        return self._clarabel.DefaultSolver(self._P, self._q, self._A, self._b, self._cones, st)

    def _run(self, solver):
        try:
            solver.update(b=self._b)
            return solver.solve()
        except BaseException as exc:  # a Rust panic surfaces as a BaseException subclass
            if isinstance(exc, (KeyboardInterrupt, SystemExit, GeneratorExit)):
                raise
            return exc

    def solve_raw(self, w_object, w_total=None):
        v, b = self._v, self._b
        v[:6] = w_object
        if self._nw == 9:
            if w_total is None:
                self._check_total(w_total)
            v[6:9] = w_total[3:6]
        self._H.dot(self._v_w, out=b)
        if not math.isfinite(b.dot(b)):  # NaN/inf demand: Clarabel would only fail slowly
            return math.nan, None, SOLVER_ERROR, NONFINITE
        try:
            self._solver.update(b=b)
            sol = self._solver.solve()
            st = sol.status
        except BaseException as exc:  # a Rust panic surfaces as a BaseException subclass
            if isinstance(exc, (KeyboardInterrupt, SystemExit, GeneratorExit)):
                raise
            st = None
        # retry anything short of a clean answer or an exact infeasibility certificate
        if st != self._solved and st != self._primal_infeasible:
            sol = self._run(self._robust_solver())
            if isinstance(sol, BaseException):
                text = str(sol).splitlines()
                return math.nan, None, SOLVER_ERROR, f"clarabel raised {type(sol).__name__}: {text[0] if text else ''}"
            st = sol.status
        if st == self._solved or st == self._almost:
            self._v_y[:] = sol.x
            s = float(self._v_y[-1])
            msg = "" if st == self._solved else "almost solved (reduced accuracy)"
            return s, self._M.dot(v), (FEASIBLE if s >= 0 else INFEASIBLE), msg
        if st in self._infeasible:  # only the ropes can make it infeasible
            return -math.inf, None, INFEASIBLE, ROPES_INFEASIBLE
        return math.nan, None, SOLVER_ERROR, f"clarabel: {st}"

    def _robust_solver(self):
        if self._robust is None:
            self._robust = self._make(fast=False)
        return self._robust


class CvxpyContact(_ContactSolver):
    """Reference path: the same problem written in CVXPY with parameters, solved by Clarabel
    (CVXPY's default Clarabel settings)."""

    def __init__(self, geom: ContactGeometry):
        import cvxpy as cp

        self.geom = geom
        nc, na = geom.n_c, geom.n_a
        self._w_obj = cp.Parameter(6)
        self._f_tot = cp.Parameter(3)
        f = cp.Variable((nc, 3))
        s = cp.Variable()
        cons = [geom.contact_map @ cp.reshape(f, (3 * nc,), order="C") == self._w_obj]
        t = None
        if na:
            t = cp.Variable(na)
            cons += [geom.rope_directions @ t == self._f_tot, t >= 0]
        if geom.cone == "soc":
            cons += [cp.SOC(geom.mu * f[i, 2] - s, f[i, :2]) for i in range(nc)]
        else:
            k = int(geom.facets)
            ang = 2 * math.pi * np.arange(k) / k
            D = np.column_stack([np.cos(ang), np.sin(ang)])
            cth = math.cos(math.pi / k)
            cons += [D @ f[i, :2] <= cth * (geom.mu * f[i, 2] - s) for i in range(nc)]
        self._f, self._s, self._t = f, s, t
        self._prob = cp.Problem(cp.Maximize(s), cons)
        self._cp = cp

    def solve_raw(self, w_object, w_total=None):
        cp = self._cp
        self._check_total(w_total)
        w_obj = np.asarray(w_object, dtype=float)
        f_tot = np.zeros(3) if w_total is None else np.asarray(w_total[3:6], dtype=float)
        if not (np.isfinite(w_obj).all() and np.isfinite(f_tot).all()):
            return math.nan, None, SOLVER_ERROR, NONFINITE
        self._w_obj.value = w_obj
        self._f_tot.value = f_tot
        try:
            with warnings.catch_warnings():  # 'inaccurate' warnings become the status below
                warnings.simplefilter("ignore")
                self._prob.solve(solver=cp.CLARABEL, max_iter=MAX_ITER, time_limit=TIME_LIMIT_S)
        except Exception as exc:  # cvxpy.error.SolverError and friends: report, never raise
            text = str(exc).splitlines()
            return math.nan, None, SOLVER_ERROR, f"cvxpy: {text[0] if text else type(exc).__name__}"
        status = self._prob.status
        if status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            s = float(self._s.value)
            parts = [np.asarray(self._f.value).ravel()]
            if self._t is not None:
                parts.append(np.asarray(self._t.value))
            msg = "" if status == cp.OPTIMAL else "optimal_inaccurate"
            return s, np.concatenate(parts), _status(s), msg
        if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return -math.inf, None, INFEASIBLE, ROPES_INFEASIBLE
        return math.nan, None, SOLVER_ERROR, f"cvxpy: {status}"


SOLVERS = {"clarabel": ClarabelContact, "cvxpy": CvxpyContact}


def make_solver(geom: ContactGeometry, solver: str = "clarabel"):
    """The contact solver named ``solver`` ('clarabel' fast path or 'cvxpy' reference)."""
    if solver not in SOLVERS:
        raise ValueError(f"solver: unknown solver {solver!r} (choose from {', '.join(SOLVERS)})")
    return SOLVERS[solver](geom)
