"""The planner's entry point: a :class:`~traydesign.planner.request.PlanRequest` in, a
:class:`FastestPlan` out -- checked before any solve, solved by the chosen strategy
(:class:`~traydesign.planner.model.Solver`), its friction margins evaluated at the plan's own
states and, if asked, accepted only after the replay on the full simulator
(:mod:`traydesign.planner.accept`).

Frames: ``direction`` and ``u_world`` are world-frame (z up); object offsets body-frame.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .. import __version__
from ..params import TraySystem, to_dict
from .accept import ReplayCheck, check
from .facets import solve as solve_facets
from .files import PLAN_FORMAT, PivotInput
from .model import (Solver, TrayKind, TrayStart, displaced, offset_models, planned_margins, simulate_model,
                    static_friction_limit, unit)
from .request import MAX_NODES, PlanRequest, feasibility, max_interval
from .solve import OUT_OF_BUDGET, Attempt, solve as solve_blocks

STATUSES = ("optimal", "infeasible", "solver_failed", "rejected")
NODES_PER_S = 20  #: intervals of the free-time solve per second of the estimated duration (at least 30)
#: the same for the block path's free-time solves of a robust grid plan, which only estimate where
#: the grid search starts (fewer evaluation points, usually a little below the finer estimate and
#: within a few intervals of the grid's answer; one above it is covered by the walk down from the
#: first size that works), at least one per :func:`~traydesign.planner.request.max_interval`.  Measured on the
#: scoreboard's ten plans in one session: 225 CPU s instead of 366 (the relaxed solves 1.7-7 s
#: instead of 4-18), every plan the same grid size, each with the size below certified infeasible
ESTIMATE_NODES_PER_S = 12


@dataclass(frozen=True)
class FastestPlan(PivotInput):
    """The answer to one :class:`~traydesign.planner.request.PlanRequest`.

    ``accel`` (n,) is the pivot acceleration along the unit ``direction`` (world xy, m/s^2) on
    intervals of ``interval`` s (``T = n interval``); ``offsets`` the object offsets planned for
    (body frame xy, m; the nominal ``(0, 0)`` first).  ``status`` (:data:`STATUSES`): optimal |
    infeasible | solver_failed | rejected (solved, but the replay on the full simulator let the
    object slide or the tray swing).  ``s_planned`` (models, 2 n): ``s*`` (N) at the plan's
    evaluation points, at the times ``t_nodes`` (s); ``checks``: the replay of every planned
    model (empty if not replayed); ``attempts``: the IPOPT solves; ``notes``: grid sizes passed
    over and why."""

    request: PlanRequest
    direction: tuple[float, float]
    offsets: list[tuple[float, float]]
    accel: np.ndarray
    interval: float
    status: str
    message: str = ""
    solve_s: float = math.nan
    iterations: int = 0
    t_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    s_planned: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    checks: tuple[ReplayCheck, ...] = ()
    attempts: list[Attempt] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def s_min_planned(self) -> float:
        return float(np.min(self.s_planned)) if self.s_planned.size else math.nan

    @property
    def s_min_simulated(self) -> float:
        return min((c.s_min for c in self.checks), default=math.nan)

    @property
    def accepted(self) -> bool:
        return self.status == "optimal" and bool(self.checks) and all(c.ok for c in self.checks)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` fields (SI units)."""
        r = self.request
        nominal = self.checks[0] if self.checks else None
        return {"t_min_s": self.T if self.status in ("optimal", "rejected") else None, "tray": r.tray.value,
                "distance_m": r.distance, "direction": list(self.direction), "a_max": r.a_max,
                "j_max": r.j_max, "v_max": r.v_max, "margin_N": r.margin,
                "robust_offsets_m": [list(o) for o in self.offsets], "s_min_planned": self.s_min_planned,
                "s_min_simulated": self.s_min_simulated,
                "swing_deg_at_arrival": None if nominal is None else nominal.swing_deg,
                "rest_speed_mps": max((c.rest_speed for c in self.checks), default=None),
                "peak_accel": float(np.max(np.abs(self.accel))) if self.accel.size else None,
                "status": self.status, "message": self.message, "solve_s": self.solve_s,
                "iterations": self.iterations, "intervals": int(len(self.accel)), "interval_s": self.interval,
                "accepted": self.accepted, "system": r.system.name, "solver": r.solver.value,
                "start": r.start.as_dict(), "notes": list(self.notes)}

    def to_json(self) -> dict[str, Any]:
        """The plan file's content (:mod:`traydesign.planner.files` reads it back)."""
        out = self.summary()
        out.update({"format": PLAN_FORMAT, "version": __version__, "system_params": to_dict(self.request.system),
                    "accel_mps2": self.accel.tolist(), "checks": [c.to_dict() for c in self.checks]})
        return out

    def save(self, path: str | Path) -> None:
        """The plan (input sequence and metadata) as JSON, written atomically."""
        from ..io import atomic_write_json

        atomic_write_json(Path(path), self.to_json())


def free_intervals(r: PlanRequest, estimate_only: bool) -> int:
    """Intervals of the free-time solves of ``r``: ``r.n`` if given, else :data:`NODES_PER_S` per
    second of a rough duration (at least 30), or :data:`ESTIMATE_NODES_PER_S` where those solves
    only estimate a robust grid plan's size (``estimate_only``; at least one interval per
    :func:`~traydesign.planner.request.max_interval`); an even count (a node at the middle of a
    bang-bang move), at most :data:`~traydesign.planner.request.MAX_NODES`."""
    if r.n:
        return int(r.n) + int(r.n) % 2
    if r.tray == TrayKind.STATIC:
        d = unit(r.direction)
        T_est = 2 * math.sqrt(r.distance / min(r.a_max, max(static_friction_limit(r.system, r.margin, d), 1e-3)))
    else:
        T_est = 2 * math.sqrt(r.distance / r.a_max) + 1.2
    if estimate_only:
        n = max(30, math.ceil(ESTIMATE_NODES_PER_S * T_est), math.ceil(T_est / max_interval(r.system, r.tray)))
    else:
        n = max(30, math.ceil(NODES_PER_S * T_est))
    n = min(MAX_NODES, n)
    return n + n % 2


def plan(request: PlanRequest) -> FastestPlan:
    """The minimum-time non-sliding rest-to-rest move for ``request``.

    Returns
    -------
    FastestPlan
        ``status`` 'optimal' (and ``accepted`` if every replay passed), 'infeasible',
        'solver_failed' or 'rejected'.  Bad arguments or a request found infeasible before any
        solve (e.g. an object that slides at rest) raise ``ValueError`` with one line.
    """
    r = request
    r.validate()
    d = unit(r.direction)
    offsets = offset_models(r.system, r.robust_offset, r.directions)
    models = [displaced(r.system, dx, dy) for dx, dy in offsets]
    reason = feasibility(r, models)
    if reason:
        raise ValueError(reason)
    t_start = time.perf_counter()
    n_free = free_intervals(r, estimate_only=r.solver == Solver.BLOCKS and r.period is not None and len(models) > 1)
    strategy = solve_blocks if r.solver == Solver.BLOCKS else solve_facets
    out = strategy(r, models, d, n_free)
    solve_s = time.perf_counter() - t_start
    base = FastestPlan(r, (float(d[0]), float(d[1])), offsets, out.accel, out.interval, "optimal", "", solve_s,
                       out.iterations, attempts=out.attempts, notes=out.notes)
    if not out.ok:
        kind = "infeasible" if "Infeasible" in out.status else "solver_failed"
        spent = out.status in (OUT_OF_BUDGET, "Maximum_CpuTime_Exceeded") and r.budget_s is not None
        why = f"not established within the CPU budget of {r.budget_s:g} s ({out.status})" if spent else \
            f"ipopt: {out.status}"
        return replace(base, status=kind, message=why)
    n, h = len(out.accel), out.interval
    solved = replace(base, t_nodes=np.concatenate([np.arange(n) * h, np.arange(1, n + 1) * h]),
                     s_planned=_planned_margins(models, r.tray, base.direction, out.accel, h, r.start))
    return accept_plan(solved, models) if r.accept else solved


def _planned_margins(models: list[TraySystem], tray: TrayKind, direction, accel: np.ndarray,
                     h: float, start: TrayStart) -> np.ndarray:
    """``s*`` (models, 2 n) of the contact SOCP at the plan's evaluation points on every model,
    each from ``start``."""
    d3 = np.array([*direction, 0.0])
    v = np.concatenate([[0.0], np.cumsum(accel) * h])
    rows = []
    for m in models:
        zs = None if tray == TrayKind.STATIC else simulate_model(m, accel, h, d3, start=start)
        rows.append(planned_margins(m, tray, zs, v, accel, d3)[0])
    return np.array(rows)


def accept_plan(plan: FastestPlan, models: list[TraySystem] | None = None) -> FastestPlan:
    """``plan`` with every planned model replayed on the full simulator (``checks``); its
    ``status`` 'rejected' if one lets the object slide or does not end at rest."""
    if models is None:
        models = [displaced(plan.request.system, dx, dy) for dx, dy in plan.offsets]
    checks = tuple(check(m, plan.u_world, plan.interval, plan.request.tray, start=plan.request.start)
                   for m in models)
    out = replace(plan, checks=checks)
    bad = next((c for c in checks if not c.ok), None)
    if plan.status == "optimal" and bad is not None:
        out = replace(out, status="rejected", message=(
            f"replay at offset {bad.offset_m[0]:+.3f}, {bad.offset_m[1]:+.3f} m: s_min = {bad.s_min:.4f} N, "
            f"tray speed after arrival {100 * bad.rest_speed:.2f} cm/s"))
    return out
