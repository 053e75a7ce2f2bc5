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

Two independent implementations: :class:`ClarabelContact` (Clarabel's own API, the matrix
built once per system, only ``b`` updated per step) and :class:`CvxpyContact` (CVXPY with
parameters, solved by Clarabel).  ``cone="pyramid"`` swaps each cone for an inscribed
``facets``-sided friction pyramid (an LP).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .params import skew

FEASIBLE, INFEASIBLE, SOLVER_ERROR = "feasible", "infeasible", "solver_error"


@dataclass(frozen=True)
class ContactGeometry:
    """Where the forces act, body frame (m): contacts (n_c, 3), anchors (n_a, 3) or ``None``
    for a rigidly held tray; friction ``mu``; friction model ``cone`` ('soc' or 'pyramid')."""

    contacts_body: np.ndarray
    anchors_body: np.ndarray | None
    mu: float
    cone: str = "soc"
    facets: int = 8

    def __post_init__(self):
        if self.cone not in ("soc", "pyramid"):
            raise ValueError(f"cone must be 'soc' or 'pyramid', got {self.cone!r}")
        if self.cone == "pyramid" and self.facets < 3:
            raise ValueError(f"facets must be >= 3, got {self.facets}")

    @property
    def n_c(self) -> int:
        return len(self.contacts_body)

    @property
    def n_a(self) -> int:
        return 0 if self.anchors_body is None else len(self.anchors_body)

    @property
    def contact_map(self) -> np.ndarray:
        """``W`` (6, 3 n_c) with ``W f = sum_i G(r_ci) f_ci``, ``f`` stacked per contact."""
        return np.hstack([np.vstack([skew(p), np.eye(3)]) for p in self.contacts_body])

    @property
    def rope_directions(self) -> np.ndarray:
        """Unit vectors from each anchor toward the pivot, shape (3, n_a), body frame."""
        a = np.asarray(self.anchors_body)
        return (-a / np.linalg.norm(a, axis=1, keepdims=True)).T


@dataclass
class ContactResult:
    """One solve: ``s_star`` (N), ``f_contact`` (n_c, 3, body, N), ``tensions`` (n_a, N),
    ``status`` (feasible / infeasible / solver_error) and the solver's ``message``."""

    s_star: float
    f_contact: np.ndarray
    tensions: np.ndarray
    status: str
    message: str = ""


def _status(s: float) -> str:
    return FEASIBLE if s >= 0 else INFEASIBLE


class ClarabelContact:
    """Fast path: Clarabel's Python API, structure built once, ``b`` updated each solve.

    Variables ``x = [f_c (3 n_c), f_a (n_a), s]``; minimize ``-s``.
    """

    def __init__(self, geom: ContactGeometry, tol: float = 1e-9):
        import clarabel

        self.geom = geom
        nc, na = geom.n_c, geom.n_a
        n = 3 * nc + na + 1
        self._nx = n
        i_s = n - 1
        rows, cones = [], []
        # object Newton-Euler (6) and rope forces (3): equalities
        eq = np.zeros((6, n))
        eq[:, : 3 * nc] = geom.contact_map
        rows.append(eq)
        n_eq = 6
        if na:
            rope = np.zeros((3, n))
            rope[:, 3 * nc: 3 * nc + na] = geom.rope_directions
            rows.append(rope)
            n_eq += 3
        cones.append(clarabel.ZeroConeT(n_eq))
        self._n_eq = n_eq
        if na:  # tensions >= 0:  0 - (-f_a) in R+
            nn = np.zeros((na, n))
            nn[:, 3 * nc: 3 * nc + na] = -np.eye(na)
            rows.append(nn)
            cones.append(clarabel.NonnegativeConeT(na))
        mu = geom.mu
        if geom.cone == "soc":
            for i in range(nc):  # (mu f_z - s, f_x, f_y) in SOC
                blk = np.zeros((3, n))
                blk[0, 3 * i + 2], blk[0, i_s] = -mu, 1.0
                blk[1, 3 * i], blk[2, 3 * i + 1] = -1.0, -1.0
                rows.append(blk)
                cones.append(clarabel.SecondOrderConeT(3))
        else:  # inscribed pyramid: d_j . f_xy <= cos(pi/k) (mu f_z - s)
            k = geom.facets
            cth = math.cos(math.pi / k)
            ang = 2 * math.pi * np.arange(k) / k
            blk_all = []
            for i in range(nc):
                blk = np.zeros((k, n))
                blk[:, 3 * i] = np.cos(ang)
                blk[:, 3 * i + 1] = np.sin(ang)
                blk[:, 3 * i + 2] = -cth * mu
                blk[:, i_s] = cth
                blk_all.append(blk)
            rows.append(np.vstack(blk_all))
            cones.append(clarabel.NonnegativeConeT(k * nc))
        A = sp.csc_matrix(np.vstack(rows))
        self._b = np.zeros(A.shape[0])
        q = np.zeros(n)
        q[i_s] = -1.0
        P = sp.csc_matrix((n, n))
        st = clarabel.DefaultSettings()
        st.verbose = False
        st.presolve_enable = False  # required for in-place data updates
        st.input_sparse_dropzeros = False
        st.tol_gap_abs = st.tol_gap_rel = st.tol_feas = tol
        st.max_iter = 100
        self._clarabel = clarabel
        self._solver = clarabel.DefaultSolver(P, q, A, self._b, cones, st)
        self._ok = {clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved}
        self._infeasible = {clarabel.SolverStatus.PrimalInfeasible, clarabel.SolverStatus.AlmostPrimalInfeasible}

    def solve(self, w_object: np.ndarray, w_total: np.ndarray | None = None) -> ContactResult:
        """Margin for the demanded wrenches (body frame, shape (6,) each)."""
        g = self.geom
        b = self._b
        b[:6] = w_object
        if g.n_a:
            b[6:9] = w_total[3:6]
        self._solver.update(b=b)
        sol = self._solver.solve()
        nc, na = g.n_c, g.n_a
        x = np.asarray(sol.x)
        if sol.status in self._ok:
            s = float(x[-1])
            return ContactResult(s, x[: 3 * nc].reshape(nc, 3), x[3 * nc: 3 * nc + na], _status(s))
        nan_f = np.full((nc, 3), np.nan)
        if sol.status in self._infeasible:  # only the ropes can make it infeasible
            return ContactResult(-math.inf, nan_f, np.full(na, np.nan), INFEASIBLE,
                                 "rope tensions cannot be non-negative")
        return ContactResult(math.nan, nan_f, np.full(na, np.nan), SOLVER_ERROR, str(sol.status))


class CvxpyContact:
    """Reference path: the same problem written in CVXPY with parameters, solved by Clarabel."""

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
            k = geom.facets
            ang = 2 * math.pi * np.arange(k) / k
            D = np.column_stack([np.cos(ang), np.sin(ang)])
            cth = math.cos(math.pi / k)
            cons += [D @ f[i, :2] <= cth * (geom.mu * f[i, 2] - s) for i in range(nc)]
        self._f, self._s, self._t = f, s, t
        self._prob = cp.Problem(cp.Maximize(s), cons)
        self._cp = cp

    def solve(self, w_object: np.ndarray, w_total: np.ndarray | None = None) -> ContactResult:
        cp = self._cp
        g = self.geom
        self._w_obj.value = np.asarray(w_object, dtype=float)
        self._f_tot.value = np.zeros(3) if w_total is None else np.asarray(w_total[3:6], dtype=float)
        try:
            self._prob.solve(solver=cp.CLARABEL)
        except cp.error.SolverError as exc:
            return ContactResult(math.nan, np.full((g.n_c, 3), np.nan), np.full(g.n_a, np.nan),
                                 SOLVER_ERROR, str(exc).splitlines()[0])
        if self._prob.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
            s = float(self._s.value)
            t = np.asarray(self._t.value) if self._t is not None else np.zeros(0)
            return ContactResult(s, np.asarray(self._f.value), t, _status(s))
        if self._prob.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
            return ContactResult(-math.inf, np.full((g.n_c, 3), np.nan), np.full(g.n_a, np.nan), INFEASIBLE,
                                 "rope tensions cannot be non-negative")
        return ContactResult(math.nan, np.full((g.n_c, 3), np.nan), np.full(g.n_a, np.nan), SOLVER_ERROR,
                             str(self._prob.status))


SOLVERS = {"clarabel": ClarabelContact, "cvxpy": CvxpyContact}


def make_solver(geom: ContactGeometry, solver: str = "clarabel"):
    """The contact solver named ``solver`` ('clarabel' fast path or 'cvxpy' reference)."""
    if solver not in SOLVERS:
        raise ValueError(f"solver: unknown solver {solver!r} (choose from {', '.join(SOLVERS)})")
    return SOLVERS[solver](geom)
