"""A block-structured NLP for IPOPT: constraints as stage-sized SX functions mapped over stages,
with the Jacobian and the Hessian of the Lagrangian assembled from the blocks' own derivatives.

An optimal-control NLP is a few small functions repeated over the stages: the dynamics of one
interval, the contact equations at one evaluation point.  CasADi's MX derivatives of the whole
NLP colour the global Jacobian and sweep the whole graph once per colour; here every block's
Jacobian and Hessian are SX expressions of its own few inputs, evaluated once per stage through
``Function.map`` and scattered into the global sparse matrices by one constant sparse product.
The objective is quadratic (``c . x + x' Q x / 2``), which covers minimum time and the smoothest
input on a grid, each with a force regularisation.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..threads import casadi_single_threaded
from .native import native


@dataclass(frozen=True)
class Block:
    """``count`` copies of ``fn``: copy ``k`` reads the global variables ``index[k]`` (``index``
    (count, n_in) ints) and, if ``fn`` has a second input, the constants ``params[k]`` (not
    differentiated).  ``compiled``: its derivatives are worth compiling (:mod:`.native`; only
    for functions with no system constants inside, so one library serves every problem)."""

    fn: ca.Function
    index: np.ndarray
    params: np.ndarray | None = None
    compiled: bool = False

    @property
    def rows(self) -> int:
        return int(self.fn.size1_out(0))

    @property
    def count(self) -> int:
        return int(self.index.shape[0])


#: derivative functions built in this process, by the serialized stage function (a function
#: cache: building the RK4 Hessian and loading its library take ~0.5 s)
_DERIVATIVES: dict[tuple[str, bool], tuple] = {}


def _derivatives(fn: ca.Function, compiled: bool = False):
    """The block's Jacobian and Lagrangian-Hessian nonzeros as functions ``(x[, p]) -> nz`` and
    ``(x, lam[, p]) -> nz``, with their triplets (memoized by the function's serialization)."""
    key = (fn.serialize(), compiled)
    if key not in _DERIVATIVES:
        _DERIVATIVES[key] = _build_derivatives(fn, compiled)
    return _DERIVATIVES[key]


def _build_derivatives(fn: ca.Function, compiled: bool):
    n_in, rows = fn.size1_in(0), fn.size1_out(0)
    x, lam = ca.SX.sym("x", n_in), ca.SX.sym("lam", rows)
    p = [ca.SX.sym("p", fn.size1_in(1))] if fn.n_in() > 1 else []
    g = fn(x, *p)
    J = ca.jacobian(g, x)
    H = ca.hessian(ca.dot(lam, g), x)[0]
    jr, jc = J.sparsity().get_triplet()
    hr, hc = H.sparsity().get_triplet()
    jf = ca.Function(f"{fn.name()}_jac", [x, *p], [ca.vertcat(*J.nonzeros()) if J.nnz() else ca.SX(0, 1)])
    hf = ca.Function(f"{fn.name()}_hess", [x, lam, *p], [ca.vertcat(*H.nonzeros()) if H.nnz() else ca.SX(0, 1)])
    if compiled:
        import hashlib

        key = hashlib.sha256(fn.serialize().encode()).hexdigest()
        jf, hf = native(jf, key), native(hf, key)
    return jf, np.array(jr, int), np.array(jc, int), hf, np.array(hr, int), np.array(hc, int)


def _assembly(nrow: int, ncol: int, rows: np.ndarray, cols: np.ndarray, upper: bool):
    """The global sparsity of the entries ``(rows, cols)`` (duplicates summed; only ``row <= col``,
    the upper triangle, if ``upper``) and the constant 0/1 matrix taking the entries to its nonzeros."""
    n_src = len(rows)
    src = np.arange(n_src)
    if upper:
        keep = rows <= cols
        rows, cols, src = rows[keep], cols[keep], src[keep]
    keys = cols.astype(np.int64) * nrow + rows
    uniq, inv = np.unique(keys, return_inverse=True)
    sp = ca.Sparsity.triplet(nrow, ncol, (uniq % nrow).tolist(), (uniq // nrow).tolist())
    A = ca.DM(ca.Sparsity.triplet(len(uniq), n_src, inv.tolist(), src.tolist()), 1.0)
    return sp, A


class BlockNLP:
    """Variables ``x`` (n_x,), constraints ``g`` = the blocks' outputs stacked (block by block,
    copy by copy), objective ``c . x + x' Q x / 2`` (``Q`` symmetric, scipy-free: given as
    triplets).  :meth:`solver` builds the IPOPT solver with the assembled derivatives."""

    def __init__(self, n_x: int):
        self.n_x = n_x
        self.blocks: list[Block] = []
        self.c = np.zeros(n_x)
        self.q_rows: list[np.ndarray] = []
        self.q_cols: list[np.ndarray] = []
        self.q_vals: list[np.ndarray] = []

    def add(self, fn: ca.Function, index, params=None, compiled: bool = False) -> slice:
        """Add a block (``params`` (count, n_p) constants if ``fn`` takes them); returns the rows
        of ``g`` it fills."""
        index = np.atleast_2d(np.asarray(index, int))
        if index.shape[1] != fn.size1_in(0):
            raise ValueError(f"{fn.name()}: index has {index.shape[1]} columns, the function {fn.size1_in(0)} inputs")
        if (params is None) != (fn.n_in() == 1):
            raise ValueError(f"{fn.name()}: params are given if and only if the function takes them")
        if params is not None:
            params = np.broadcast_to(np.asarray(params, float), (index.shape[0], fn.size1_in(1)))
        start = self.n_g
        self.blocks.append(Block(fn, index, params, compiled))
        return slice(start, self.n_g)

    @property
    def n_g(self) -> int:
        return sum(b.rows * b.count for b in self.blocks)

    def add_quadratic(self, rows, cols, vals) -> None:
        """Add ``sum_k vals_k x[rows_k] x[cols_k]`` (each pair once; symmetric pairs added both ways)."""
        r, c, v = (np.asarray(a).ravel() for a in (rows, cols, vals))
        self.q_rows += [r, c]
        self.q_cols += [c, r]
        self.q_vals += [v, v]

    def _Q(self) -> ca.DM:
        if not self.q_rows:
            return ca.DM(self.n_x, self.n_x)
        r, c, v = (np.concatenate(a) for a in (self.q_rows, self.q_cols, self.q_vals))
        keys = c.astype(np.int64) * self.n_x + r
        uniq, inv = np.unique(keys, return_inverse=True)
        vals = np.bincount(inv, weights=v, minlength=len(uniq))
        sp = ca.Sparsity.triplet(self.n_x, self.n_x, (uniq % self.n_x).tolist(), (uniq // self.n_x).tolist())
        return ca.DM(sp, vals)

    def functions(self):
        """``(nlp dict, jac_g, hess_lag)`` as CasADi objects (MX, the blocks mapped inside)."""
        x = ca.MX.sym("x", self.n_x)
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", self.n_g)
        p = ca.MX.sym("p", 0)
        g_parts, j_parts, h_parts = [], [], []
        j_rows, j_cols, h_rows, h_cols = [], [], [], []
        row0 = 0
        for b in self.blocks:
            jf, jr, jc, hf, hr, hc = _derivatives(b.fn, b.compiled)
            X = ca.reshape(x[b.index.ravel().tolist()], b.index.shape[1], b.count)
            L = ca.reshape(lam_g[row0:row0 + b.rows * b.count], b.rows, b.count)
            Pm = [] if b.params is None else [ca.DM(np.ascontiguousarray(b.params.T))]
            g_parts.append(ca.vec(b.fn.map(b.count)(X, *Pm)))
            j_parts.append(ca.vec(jf.map(b.count)(X, *Pm)))
            stage_rows = row0 + b.rows * np.arange(b.count)[:, None]
            j_rows.append((stage_rows + jr[None, :]).ravel())
            j_cols.append(b.index[:, jc].ravel())
            if len(hr):
                h_parts.append(ca.vec(hf.map(b.count)(X, L, *Pm)))
                h_rows.append(b.index[:, hr].ravel())
                h_cols.append(b.index[:, hc].ravel())
            row0 += b.rows * b.count
        g = ca.vertcat(*g_parts)
        Q = self._Q()
        f = ca.dot(ca.DM(self.c), x) + 0.5 * ca.bilin(Q, x, x)
        jsp, JA = _assembly(self.n_g, self.n_x, np.concatenate(j_rows), np.concatenate(j_cols), upper=False)
        J = ca.MX(jsp, ca.mtimes(JA, ca.vertcat(*j_parts)))
        Ql = ca.triu(Q)
        qr, qc = Ql.sparsity().get_triplet()
        rows = np.concatenate(h_rows + [np.array(qr, int)])
        cols = np.concatenate(h_cols + [np.array(qc, int)])
        # the blocks' Hessians are full (both halves): the global upper triangle (what CasADi's IPOPT
        # interface takes) keeps one of each pair
        hsp, HA = _assembly(self.n_x, self.n_x, rows, cols, upper=True)
        hnz = ca.vertcat(*h_parts, lam_f * ca.DM(Ql.nonzeros()))
        H = ca.MX(hsp, ca.mtimes(HA, hnz))
        nlp = {"x": x, "f": f, "g": g}
        jac_g = ca.Function("jac_g", [x, p], [g, J], ["x", "p"], ["g", "jac_g_x"])
        hess = ca.Function("hess_lag", [x, p, lam_f, lam_g], [H], ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
        return nlp, jac_g, hess

    def solver(self, options: dict) -> ca.Function:
        """An IPOPT ``nlpsol`` on the assembled derivatives."""
        casadi_single_threaded()
        nlp, jac_g, hess = self.functions()
        return ca.nlpsol("transport", "ipopt", nlp, {**options, "jac_g": jac_g, "hess_lag": hess})
