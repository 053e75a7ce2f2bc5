"""What the friction-constrained planner is asked: :class:`PlanRequest`, its limits and the checks
made before any solve (bad arguments, a move no grid of :data:`MAX_NODES` intervals resolves, an
object that slides at rest).

Frames: the move's ``direction`` is a horizontal unit vector in the world frame (z up); object
offsets are in the tray's body frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import GRAVITY, TraySystem
from .model import (DEFAULT_MARGIN, REST, Barrier, Ordering, RestRows, RobustStart, Solver, TrayKind, TrayStart,
                    rest_margin, start_margin, unit)

MAX_DISTANCE = 20.0  #: m, longest accepted move (the problem grows with it)
MAX_NODES = 400  #: largest number of intervals
MAX_ACCEL = 100.0  #: m/s^2, largest accepted a_max (and input of a loaded plan)
MAX_PLAN_S = 600.0  #: s, longest plan a file may hold
MAX_PERIOD = 1.0  #: s, longest control period a plan is put on
MAX_ROBUST_OFFSET = 0.15  #: m
ROBUST_DIRECTIONS = (2, 4, 8)  #: offset models around the nominal one (2: along body x only)
#: m/s, largest amplitude of the CoM's swing across the move in a start state (half the speed a
#: plan's replay counts as at rest, :data:`traydesign.planner.accept.REST_SPEED`)
MAX_ACROSS_SPEED = 0.005
#: the longest shooting interval of a hanging-tray plan, as a fraction of the swing period
#: (RK4 on half of it, a swing phase of 0.63 rad a step, and friction checked at both ends)
INTERVAL_PER_SWING = 0.2


@dataclass(frozen=True)
class Strategy:
    """How the block path solves a request (:mod:`traydesign.planner.solve`): today's choices by
    default; each field's other value is the earlier path, kept so that ``traydesign bench`` can
    run the two side by side.  Every choice solves the same problem.

    Attributes
    ----------
    quick_infeasible : bool
        Grid attempts with IPOPT's heuristic for problems expected to be infeasible
        (``expect_infeasible_problem``, :data:`traydesign.planner.solve.GRID_QUICK`): it enters
        the restoration phase as soon as the constraint violation stalls, so a grid size that is
        infeasible gets its certificate in fewer iterations (default; ``False``: IPOPT's plain
        options on every attempt).
    rest_rows : RestRows
        How the block NLP writes the exact rest rows of the models displaced along the move:
        divided differences (default) or each model's own.
    elastic_down : bool
        On the grid search's way down, each size's elastic form first (its largest margin: a
        margin below the required one certifies the size too short; default), or only the size's
        own problem, certified by IPOPT's infeasibility detection (``False``).
    ordering : Ordering
        The ordering MUMPS factorizes IPOPT's KKT systems with: approximate minimum degree
        (default) or MUMPS's own choice.
    pushed_start : bool
        The robust free-time solve's first attempt starts from a point pushed
        :data:`~traydesign.planner.solve.PUSHED` from its bounds (default), or as close to them
        as every other solve (``False``).
    robust_start : RobustStart
        The robust free-time solve starts from the seed, with no nominal solve before it
        (default), or from the nominal free-time optimum.
    elastic_nominal : bool
        The elastic solves on the grid search's way down hold the nominal model beside the models
        displaced along the move (``True``), or only those (default; a relaxation either way).
    free_time_barrier : Barrier
        How IPOPT updates its barrier parameter on the free-time solves, nominal and robust:
        monotone (default) or adaptive, as on every other solve.
    free_time_mu_init : float
        IPOPT's initial barrier parameter (``mu_init``) on the free-time solves whose optimum is
        the plan, nominal and robust: 1e-2 (default), or 1e-3 as on every other solve (the
        earlier path).  A positive finite number.  A grid request's free-time solves, which only
        estimate where its search starts, keep 1e-3: from 1e-2 they took 40, 47 and 52 iterations
        instead of 32, 40 and 39 on the bench's three grid plans, and the grid attempts from the
        10-degree start's estimate 111 and 93 instead of 45 and 54.
    """

    quick_infeasible: bool = True
    rest_rows: RestRows = RestRows.DIVIDED
    elastic_down: bool = True
    ordering: Ordering = Ordering.AMD
    pushed_start: bool = True
    robust_start: RobustStart = RobustStart.SEED
    elastic_nominal: bool = False
    free_time_barrier: Barrier = Barrier.MONOTONE
    free_time_mu_init: float = 1e-2

    @classmethod
    def earlier(cls) -> Strategy:
        """Every choice the earlier path made."""
        return cls(quick_infeasible=False, rest_rows=RestRows.PER_MODEL, elastic_down=False, ordering=Ordering.AUTO,
                   pushed_start=False, robust_start=RobustStart.NOMINAL, elastic_nominal=True,
                   free_time_barrier=Barrier.ADAPTIVE, free_time_mu_init=1e-3)

    def validate(self) -> None:
        """``ValueError`` with one line naming the field if a choice is not of its type."""
        for name in ("quick_infeasible", "elastic_down", "pushed_start", "elastic_nominal"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"strategy.{name} must be True or False, got {getattr(self, name)!r}")
        for name, kind in (("rest_rows", RestRows), ("ordering", Ordering), ("robust_start", RobustStart),
                           ("free_time_barrier", Barrier)):
            if not isinstance(getattr(self, name), kind):
                article = "an" if kind.__name__[0] in "AEIOU" else "a"
                raise ValueError(f"strategy.{name} must be {article} {kind.__name__} "
                                 f"({', '.join(k.value for k in kind)}), got {getattr(self, name)!r}")
        mu = self.free_time_mu_init
        if isinstance(mu, bool) or not isinstance(mu, (int, float)) or not math.isfinite(mu) or mu <= 0:
            raise ValueError(f"strategy.free_time_mu_init must be a positive finite number, got {mu!r}")


@dataclass(frozen=True)
class PlanRequest:
    """One request for the minimum-time non-sliding rest-to-rest move (see :mod:`traydesign.planner`).

    Attributes
    ----------
    system : TraySystem
        What the plan believes (the nominal object position).
    distance : float
        m, along the horizontal unit ``direction`` (world xy).
    tray : TrayKind
    direction : tuple of 2 floats
        Horizontal direction of the move (world frame; normalized by the planner).
    a_max, j_max, v_max : float
        Bounds on the pivot acceleration (m/s^2), its change per interval over the interval
        length (m/s^3) and the pivot speed (m/s); ``None``: unbounded.
    margin : float
        Required friction margin ``s_req`` of every contact (N).
    robust_offset : float
        ``R`` (m): plan for the object at the nominal position and displaced by ``R`` in
        ``directions`` (2, 4 or 8) directions at once.
    n : int, optional
        Intervals of the free-time solve (default: about 20 per second of the move, at least 30;
        12 for a robust plan on a control grid on the block path, where that solve only estimates
        the grid's size; an odd count is made even).
    period : float, optional
        Put the plan on a control grid of this interval (s): the smoothest feasible input on
        ``N`` intervals of exactly ``period``, ``N`` up from the free-time optimum's.
    accept : bool
        Replay every planned model on the full simulator and reject the plan if it fails.
    max_iter : int
        IPOPT iterations per solve.
    solver : Solver
        The block NLP (default) or the facet NLP with MX derivatives (the earlier path).
    seed_scale : float
        The seed input is scaled by this (1; a perturbation for reliability checks).
    budget_s : float, optional
        CPU seconds (this process) all the request's solves may take together; a solve cut off
        by it leaves the plan not established (``solver_failed``), never infeasible.  ``None``:
        unbounded.
    strategy : Strategy
        How the block path solves it (today's choices by default).
    start : TrayStart
        The tray's state when the move starts, relative to its hanging rest (a measured swing;
        default the rest), the pivot at rest.  Its swing must lie in the plane of the move
        (:data:`MAX_ACROSS_SPEED`): a straight-line move cannot stop a swing across it
        (:meth:`~traydesign.planner.model.TrayStart.along` takes that part out).
    """

    system: TraySystem
    distance: float
    tray: TrayKind = TrayKind.HANGING
    direction: tuple[float, float] = (1.0, 0.0)
    a_max: float = 1.0
    j_max: float | None = None
    v_max: float | None = None
    margin: float = DEFAULT_MARGIN
    robust_offset: float = 0.0
    directions: int = 4
    n: int | None = None
    period: float | None = None
    accept: bool = True
    max_iter: int = 3000
    solver: Solver = Solver.BLOCKS
    seed_scale: float = 1.0
    budget_s: float | None = None
    start: TrayStart = REST
    strategy: Strategy = Strategy()

    def validate(self) -> None:
        """``ValueError`` with one line naming the field if the request is malformed or asks for
        more than the limits allow (before any solve)."""
        if not isinstance(self.tray, TrayKind):
            raise ValueError(f"tray must be a TrayKind ({', '.join(k.value for k in TrayKind)}), got {self.tray!r}")
        if not isinstance(self.strategy, Strategy):
            raise ValueError(f"strategy must be a Strategy, got {self.strategy!r}")
        self.strategy.validate()
        if not isinstance(self.solver, Solver):
            raise ValueError(f"solver must be a Solver ({', '.join(s.value for s in Solver)}), got {self.solver!r}")
        for name, val, hi in (("distance", self.distance, MAX_DISTANCE), ("a_max", self.a_max, MAX_ACCEL)):
            if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and 0 < val <= hi):
                raise ValueError(f"{name} must be a number in (0, {hi:g}], got {val!r}")
        period = self.period
        for name, val in (("j_max", self.j_max), ("v_max", self.v_max), ("period", period),
                          ("budget_s", self.budget_s)):
            if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be positive, got {val!r}")
        if period is not None and period > MAX_PERIOD:
            raise ValueError(f"period must be at most {MAX_PERIOD:g} s, got {period!r}")
        if period is not None and 2 * math.sqrt(self.distance / self.a_max) / period > MAX_NODES:
            # no move beats bang-bang at a_max: refused before the free-time solve, not after it
            raise ValueError(f"period: {period:g} s puts even a bang-bang move "
                             f"({2 * math.sqrt(self.distance / self.a_max):.3f} s) on more than {MAX_NODES} intervals")
        margin, offset = self.margin, self.robust_offset
        if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a non-negative number (N), got {margin!r}")
        if not (isinstance(offset, (int, float)) and 0 <= offset <= MAX_ROBUST_OFFSET):
            raise ValueError(f"robust_offset must be in [0, {MAX_ROBUST_OFFSET:g}] m, got {offset!r}")
        if self.tray == TrayKind.STATIC and offset:
            raise ValueError("robust_offset: a static tray does not tilt; plan it nominally")
        if self.directions not in ROBUST_DIRECTIONS:
            raise ValueError(f"directions must be one of {ROBUST_DIRECTIONS}, got {self.directions!r}")
        n = self.n
        if n is not None and (isinstance(n, bool) or int(n) != n or not 8 <= n <= MAX_NODES):
            raise ValueError(f"n must be an integer in [8, {MAX_NODES}], got {n!r}")
        reach_move(self.system, self.tray, self.distance, self.a_max, self.v_max, n)
        unit(self.direction)
        self._check_start()

    def _check_start(self) -> None:
        start = self.start
        if not isinstance(start, TrayStart):
            raise ValueError(f"start must be a TrayStart, got {start!r}")
        if start.at_rest:
            return
        if self.tray == TrayKind.STATIC:
            raise ValueError("start: a static tray does not swing; plan it from rest")
        if self.solver != Solver.BLOCKS:
            raise ValueError(f"start: the {self.solver.value} solver plans from rest only (use {Solver.BLOCKS.value})")
        across = start.across_speed(self.system, self.direction)
        if across > MAX_ACROSS_SPEED:
            raise ValueError(f"start: the tray swings across the move (CoM speed amplitude {across:.3f} m/s, more than "
                             f"{MAX_ACROSS_SPEED:g}); a straight-line move cannot stop it (plan from its swing along "
                             "the move: TrayStart.along)")


def bang_bang_time(distance: float, a_max: float, v_max: float | None = None) -> float:
    """Lower bound (s) on any rest-to-rest move over ``distance`` (m) with ``|a| <= a_max``
    (m/s^2) and ``|v| <= v_max`` (m/s): the bang-bang move, or the trapezoid at ``v_max``."""
    if v_max is not None and v_max < math.sqrt(distance * a_max):
        return distance / v_max + v_max / a_max
    return 2.0 * math.sqrt(distance / a_max)


def max_interval(system: TraySystem, tray: TrayKind) -> float:
    """Longest shooting interval (s) the OCP resolves: :data:`INTERVAL_PER_SWING` of the swing
    period of the equivalent point pendulum (a static tray has no swing: :data:`MAX_PLAN_S`)."""
    if tray == TrayKind.STATIC:
        return MAX_PLAN_S
    from .bounds import equivalent_length

    return INTERVAL_PER_SWING * 2 * math.pi * math.sqrt(equivalent_length(system) / GRAVITY)


def reach_move(system: TraySystem, tray: TrayKind, distance: float, a_max: float, v_max: float | None,
               n: int | None = None) -> None:
    """``ValueError`` (before any solve) if even the bang-bang lower bound on the move's duration
    needs more than ``n`` (default :data:`MAX_NODES`) intervals of :func:`max_interval`, or is
    longer than :data:`MAX_PLAN_S`."""
    T_lb = bang_bang_time(distance, a_max, v_max)
    cap = min(MAX_PLAN_S, (n or MAX_NODES) * max_interval(system, tray))
    if T_lb > cap:
        speed = "" if v_max is None else f" and {v_max:g} m/s"
        key = "a_max" if v_max is None or v_max >= math.sqrt(distance * a_max) else "v_max"
        limit = (f"the longest plan, {MAX_PLAN_S:g} s" if cap == MAX_PLAN_S else
                 f"{n or MAX_NODES} intervals of at most {max_interval(system, tray):.3f} s ({cap:.1f} s)")
        raise ValueError(f"{key}: at {a_max:g} m/s^2{speed} the {distance:g} m move takes at least {T_lb:.1f} s "
                         f"(bang-bang), more than {limit}")


def feasibility(request: PlanRequest, models: list[TraySystem]) -> str | None:
    """A one-line reason the request cannot have a plan, found without solving, or ``None``: on
    some model the object has less than the required margin at rest (where the plan ends), or,
    from a swinging ``start``, at the start whatever the first input
    (:func:`~traydesign.planner.model.start_margin`)."""
    r = request
    for m in models:
        where = "" if (m.obj.offset_x, m.obj.offset_y) == (r.system.obj.offset_x, r.system.obj.offset_y) else \
            f" (object at offset {m.obj.offset_x:+.3f}, {m.obj.offset_y:+.3f} m)"
        s = rest_margin(m, r.tray)
        if not s >= r.margin:
            what = "slides at rest" if s < 0 else "has less margin at rest than required"
            return f"margin: the object {what}{where}: s* = {s:.4f} N < {r.margin:g} N (mu = {m.mu:g})"
        s = math.inf if r.start.at_rest else start_margin(m, r.start, r.direction, r.a_max)
        if math.isfinite(s) and s < r.margin:  # a proof (-inf is none: the NLP decides)
            what = "slides" if s < 0 else "has less margin than required"
            return (f"start: the object {what} at the start{where} whatever the first input: s* <= {s:.4f} N "
                    f"< {r.margin:g} N (mu = {m.mu:g})")
    return None
