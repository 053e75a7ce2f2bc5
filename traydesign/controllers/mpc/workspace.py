"""A persistent daqp workspace for one condensed QP, hot-started from step to step.

The MPC's QP (:class:`~.qp.CondensedQP`) keeps its Hessian ``H`` and constraint matrix ``A``
for ever; only the gradient ``g = G p + g0`` and the upper bounds ``b = b0 + Bx p`` of the
general rows move with the MPC state ``p``.  So daqp's set-up (the Cholesky factor of ``H``
and ``M = A R^-1``, the expensive part of a solve from scratch) is done once per instance,
and each step only updates the gradient and the bounds (daqp's ``update_ldp`` with
``UPDATE_v | UPDATE_d``) and solves *hot*, from the active set of the previous step, which
along a closed loop is usually the final one or close to it.

If the hot solve does not end optimal, the same QP is solved *cold* (empty active set, as a
solve from scratch would start).  If that fails too the point of the cold solve is returned
as it is (what CasADi's ``daqp`` conic returns with ``error_on_fail`` off: the caller decides,
e.g. by a certificate or a finite check) and the next solve starts cold.

An optional *iteration budget* bounds the daqp iterations of one call (hot solve and cold
retry together), so a step's solve time is bounded: a solve that reaches it stops, is
reported not optimal (*truncated*), and keeps its working set, so the next call continues from
there on its own data.  Along a closed loop only a cold first solve needs many iterations
(100-200 on an aggressive start of the scoreboard's MPC, then 1-10 per step), so a budget of
a few dozen spreads it over two to four calls.  A non-finite
parameter is never handed to daqp (it would poison the factors and the active set): the
result is NaN and the workspace is left as it was.

Settings are daqp's defaults of the version bundled with CasADi (``pivot_tol`` 1e-6,
``iter_limit`` 1000, no proximal regularization), so the answers equal CasADi's
``daqp`` conic on the same QP (to ~1e-11 on the MPC's states; tested).
"""

from __future__ import annotations

import daqp
import numpy as np

from .qp import DAQP_ITER_LIMIT, CondensedQP, iter_budget_check

#: daqp exit flags: an optimal solve (``EXIT_OPTIMAL``), the iteration limit (``EXIT_ITERLIMIT``)
EXIT_OPTIMAL, EXIT_ITERLIMIT = 1, -4
#: daqp's infinity (bounds beyond it are treated as absent)
DAQP_INF = 1e30
#: the defaults of the daqp version bundled with CasADi (``daqp_default_settings``)
SETTINGS = {"primal_tol": 1e-6, "dual_tol": 1e-12, "zero_tol": 1e-11, "pivot_tol": 1e-6, "progress_tol": 1e-14,
            "cycle_tol": 10, "iter_limit": DAQP_ITER_LIMIT, "eps_prox": 0.0, "eta_prox": 1e-6, "rho_soft": 1e-3}


class QPWorkspace:
    """daqp workspace of ``qp``, set up once (see the module docstring).

    Parameters
    ----------
    qp : CondensedQP
        The QP ``min 0.5 z'Hz + (G p + g0)'z  s.t.  A z <= b0 + Bx p,  lbx <= z <= ubx``.
    iter_budget : int or None
        daqp iterations per call (hot solve and cold retry together); ``None``: daqp's own
        limit (1000) for each solve.

    Attributes
    ----------
    hot, cold, failed, truncated : int
        Solves that ended optimal from the previous active set, that needed the cold retry,
        that failed both, and that stopped at the iteration budget (counts since construction).
    stopped : bool
        Whether the last solve stopped at the iteration budget.
    """

    def __init__(self, qp: CondensedQP, iter_budget: int | None = None):
        self.qp = qp
        self.iter_budget = iter_budget_check(iter_budget)
        self._limit = SETTINGS["iter_limit"] if iter_budget is None else int(iter_budget)
        self.nz, self.na = qp.H.shape[0], qp.A.shape[0]
        self._G, self._g0 = np.ascontiguousarray(qp.G), np.ascontiguousarray(qp.g0)
        self._Bx, self._b0 = np.ascontiguousarray(qp.Bx), np.ascontiguousarray(qp.b0)
        clip = lambda v: np.clip(np.asarray(v, float), -DAQP_INF, DAQP_INF)  # noqa: E731
        self._bu = np.ascontiguousarray(np.concatenate([clip(qp.ubx), clip(qp.b0)]))
        self._bl = np.ascontiguousarray(np.concatenate([clip(qp.lbx), np.full(self.na, -DAQP_INF)]))
        self._cold_sense = np.zeros(self.nz + self.na, dtype=np.int32)
        self.model = daqp.Model()
        self.model.settings = dict(SETTINGS)
        # copies: daqp keeps the arrays it is given, and one design's QP serves many controllers
        flag, _ = self.model.setup(np.array(qp.H, order="C"), self._g0.copy(), np.array(qp.A, order="C"),
                                   self._bu.copy(), self._bl.copy(), self._cold_sense.copy())
        if flag < 0:
            raise ValueError(f"qp: daqp set-up failed (exit flag {flag}); is H positive definite?")
        self.hot = self.cold = self.failed = self.truncated = 0
        self._start_cold = True
        self._limit_now = SETTINGS["iter_limit"]
        self.stopped = False

    def __reduce__(self):
        # daqp's workspace does not pickle: a copy is set up afresh from the QP (and starts cold)
        return (QPWorkspace, (self.qp, self.iter_budget))

    def _set_limit(self, n: int) -> None:
        if n != self._limit_now:  # a settings write costs a round trip: only on a change
            self.model.settings = {**SETTINGS, "iter_limit": int(n)}
            self._limit_now = n

    def reset(self) -> None:
        """Start the next solve cold (e.g. after a controller reset)."""
        self._start_cold = True

    def solve(self, p: np.ndarray) -> tuple[np.ndarray, bool]:
        """Solve at the parameter ``p`` (the MPC state, with ``u_ref`` appended in filter mode):
        the decision vector ``z`` (nz,) and whether the solve ended optimal."""
        p = np.asarray(p, float)
        self.stopped = False
        if not np.all(np.isfinite(p)):
            return np.full(self.nz, np.nan), False
        f = self._G @ p + self._g0
        self._bu[self.nz:] = np.minimum(self._b0 + self._Bx @ p, DAQP_INF)
        m = self.model
        left = self._limit
        if not self._start_cold:
            self._set_limit(left)
            m.update(f=f, bupper=self._bu)
            z, _, flag, info = m.solve()
            if flag == EXIT_OPTIMAL:
                self.hot += 1
                self._start_cold = bool(np.any(self._bu[self.nz:] >= DAQP_INF))
                return z, True
            if flag == EXIT_ITERLIMIT and self.iter_budget is not None:
                return self._truncated(z)
            if self.iter_budget is not None:
                left -= int(info["iterations"])
            if left < 1:  # no budget left for the cold retry: the next call starts cold
                self.failed += 1
                self._start_cold = True
                return z, False
        self._set_limit(left)
        m.update(f=f, bupper=self._bu, sense=self._cold_sense)
        z, _, flag, _ = m.solve()
        ok = flag == EXIT_OPTIMAL
        if not ok and flag == EXIT_ITERLIMIT and self.iter_budget is not None:
            return self._truncated(z)
        # a bound at daqp's infinity marks its row as absent in the working set, and a hot start
        # would keep it absent (and claim optimal) at the next, ordinary state: start that one cold
        self._start_cold = not ok or bool(np.any(self._bu[self.nz:] >= DAQP_INF))
        if ok:
            self.cold += 1
        else:
            self.failed += 1
        return z, ok

    def _truncated(self, z: np.ndarray) -> tuple[np.ndarray, bool]:
        # the working set is kept: the next call continues from it (unless a row is absent)
        self.truncated += 1
        self.stopped = True
        self._start_cold = bool(np.any(self._bu[self.nz:] >= DAQP_INF))
        return z, False
