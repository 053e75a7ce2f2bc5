"""The solve strategy on the block NLP (:mod:`traydesign.planner.problem`).

1. Seed: a ZV-shaped trapezoid at the acceleration the static friction limit suggests (no
   solve; the facet path, Solver.FACETS, solves a spherical-pendulum minimum-time problem for it, 2-6 s).
2. The free-time problem (with the jerk and speed bounds) from the seed, under IPOPT's monotone
   barrier (:class:`~traydesign.planner.model.Barrier`) from ``mu_init`` 1e-2
   (``Strategy.free_time_mu_init``; a grid request's estimate, step 3, from 1e-3): for one
   model (no robust offset) the nominal problem; else, robust, every model at once with no
   nominal solve before it
   (``Strategy.robust_start``), by working sets: the models displaced along the move first,
   every other model checked at that optimum and added only if it misses a row
   (:func:`_working`; 8 directions at 3 m: 3 of 9 models solved, 18 s instead of 540 s).  Its
   first solve starts pushed inside its bounds (:data:`PUSHED`) and takes at most
   :data:`ROBUST_FIRST_CPU_S` of CPU, else the whole problem from the seed near its bounds,
   uncapped, under the adaptive barrier.  The earlier path solved the nominal problem first and
   started the robust one from its optimum under the adaptive barrier from 1e-3.  From there the
   robust rows start violated by about the object's inertial force (1 N: the nominal move slides
   the displaced objects), IPOPT crawled through tens of iterations of steps cut to 1e-3, and
   where its adaptive barrier then stopped depended on the seed's last digits.  On the bench's
   sweep of 20 requests (each path in one run), re-solved from seeds scaled by 1 +- 1e-6:
   today all 20 take iteration counts within 11 % of their own, a median of 3.0 CPU s a request;
   the monotone barrier from 1e-3, 19 of 20 (8 directions at 3.5 m: its restoration failed from
   one seed, and the fallback took 118 iterations instead of 44), 3.6 s; the earlier path 18 of
   20 (one 63 % off), 5.1 s.
3. On a control grid: ``N = ceil(T_free / period)`` intervals of exactly ``period``, with
   ``T_free`` the robust free-time optimum of the problem with the rest band on every model (a
   relaxation, so a lower estimate; the exact free-time problem has local optima well above the
   grid's answer), then ``N + 1``, ... ; every size by working sets too.  An attempt counts as infeasible only on IPOPT's
   infeasibility certificate; any other failure (an iteration cap, a failed restoration, the
   budget) leaves that ``N`` "not established", and the search goes on.  Unless the size below
   the first that works is certified infeasible, ``N - 1``, ``N - 2``, ... are tried from the
   found input (a size not established from the stretched estimate again, now from a feasible
   neighbour) until one is certified infeasible, :data:`GRID_DOWN_MISSES` in a row are not
   established, or :data:`GRID_DOWN` sizes were tried.  Grid attempts carry
   :data:`GRID_QUICK` (``Strategy.quick_infeasible``; not the elastic solves, which are
   feasible problems).  On the way down (``Strategy.elastic_down``) each size is first
   solved in its elastic form on the models displaced along the move (:func:`_largest_margin`:
   the largest margin that grid keeps, a relaxation of the size's problem; without the nominal
   model, ``Strategy.elastic_nominal``, the 3 m plan's certificate of 113 intervals took 2.6 s
   of CPU instead of 4.0 s, 48 iterations instead of 50): a converged largest margin below
   the required one certifies the size infeasible (:data:`MARGIN_BELOW`; IPOPT's certificate of
   the elastic problem says the move does not fit that grid whatever the margin; both local
   verdicts, as every certificate here), the size's own problem is solved only if it reaches the
   margin (from the elastic optimum; also from an optimum IPOPT accepted only at its acceptable
   level), and an elastic solve that is not established leaves the size not established.  On the
   scoreboard's ten plans (both ways side by side, one process and one thread each): 242 -> 222
   CPU s, every plan the same; the three certificates on the way down took 50, 26 and 39
   iterations instead of 79, 84 and 124 (the other plans end on a certificate on the way up;
   one size, capped at 150 iterations from the stretched estimate on the way up, capped again on
   the way down either way).  ``traydesign bench --sections grid`` (one run): 1.28x faster on the
   3 m plan, 0.88x and 0.96x on the two 1 m plans (as many iterations, one more NLP built).

Every solve gets what is left of the request's CPU budget (``PlanRequest.budget_s``) as IPOPT's
``max_cpu_time``; one cut off by it is not established (status :data:`OUT_OF_BUDGET` if the
budget was spent before it started).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from ..params import TraySystem
from .model import (MUMPS_PIVOT_ORDER, Barrier, RobustStart, TrayKind, TrayStart, force_guess, simulate_model,
                    static_friction_limit)
from .problem import ELASTIC_FLOOR, REST_TOL, TransportNLP, banded, pyramid_margins, rest_residual, simulate_states
from .request import MAX_NODES, PlanRequest, Strategy

#: IPOPT options of the block NLP: adaptive barrier from ``mu_init`` 1e-3 (on the grid; the
#: free-time solves take the strategy's barrier, monotone by default, and those whose optimum is
#: the plan, not a grid request's estimate, its ``mu_init``, 1e-2 by default), tight tolerances,
#: the initial
#: point kept close to the seed (its forces sit on their bounds where a contact is unloaded)
IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
         "ipopt.constr_viol_tol": 1e-8, "ipopt.mu_init": 1e-3, "ipopt.mu_strategy": "adaptive",
         "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.acceptable_iter": 3}
#: IPOPT options added on the grid attempts (:attr:`Strategy.quick_infeasible`): most of them
#: are infeasible (the search starts below the answer and proves the size below it) and IPOPT's
#: heuristic reaches the certificate sooner.  Measured on the ten scoreboard plans (one thread,
#: the same session, with a 400-iteration cap and no retry from a neighbour): CPU 455 s -> 389 s;
#: certificates in 26 instead of 52 iterations (1 m), 61 instead of 112 (3 m), 25 instead of 125;
#: every plan the same duration but one (a 105-interval attempt that converged in 262 iterations
#: without it stopped at the cap with it; the retry of :func:`_down` now finds that size)
GRID_QUICK = {"ipopt.expect_infeasible_problem": "yes"}
#: IPOPT options of the robust free-time solve's first attempt (:attr:`Strategy.pushed_start`;
#: measured when it started from the nominal optimum): its initial point pushed 1e-2 from its
#: bounds instead of 1e-6.
#: From the point near its bounds IPOPT crawled for tens of iterations, its steps cut to 1e-4-1e-2 by
#: the fraction to the boundary.  Measured side by side (one process each, one thread): on the
#: scoreboard's ten plans these solves took 431 iterations instead of 712 and the plans 137 CPU s
#: instead of 150, every plan on the same grid; on the bench's 20-request sweep 20 / 20 accepted
#: either way, 152 CPU s instead of 163, T the same to 2.4e-6 s; 30 iterations instead of 59 (5 cm,
#: 4 directions), 39 instead of 107 (8 directions, 3 m).  The other solves keep 1e-6: pushed too,
#: the grid certificates took longer (the ten plans 169 CPU s)
PUSHED = {"ipopt.bound_push": 1e-2, "ipopt.bound_frac": 1e-2}
GRID_TRIES = 6  #: grid sizes tried from the first estimate up
GRID_DOWN = 12  #: at most this many intervals below a first grid size that worked are tried
GRID_DOWN_MISSES = 2  #: consecutive sizes not established that end the walk down
#: IPOPT iterations of one grid attempt (a cap ends it as "not established").  On the scoreboard's
#: ten plans feasible attempts took 15-72 iterations, a few 167-262 from the stretched estimate
#: (40-85 CPU s), and certificates 25-124; a capped size is tried again from a feasible neighbour
GRID_ATTEMPT_ITER = 150
#: CPU s of the robust solve's first attempt before the seed is tried uncapped (from the nominal
#: optimum, 8 directions at 3 m: Error_In_Step_Computation after 112 iterations and 514 s wall,
#: 4.6 s an iteration of Hessian regularisation; from the seed 62 iterations, 23 s)
ROBUST_FIRST_CPU_S = 60.0
#: IPOPT iterations of the robust solve's first attempt before the seed is tried uncapped (from the
#: nominal optimum they converge in 20-140; with models whose rest rows nearly repeat the nominal
#: one's, e.g. offsets of 1.4 mm, one stalled for 506 iterations where the unperturbed seed took 13)
ROBUST_FIRST_ITER = 200
INFEASIBLE = "Infeasible_Problem_Detected"
#: not IPOPT's: the elastic solve converged to a largest margin below the required one (by more
#: than :data:`ELASTIC_GAP`): the grid is certified too short, with the margin it does keep
MARGIN_BELOW = "Margin_Below_Required"
ELASTIC_GAP = 1e-6  #: N: how far below the required margin an elastic optimum must stay to certify
OUT_OF_BUDGET = "Budget_Exhausted"  #: not IPOPT's: the request's CPU budget was spent before the solve
OK_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
CHECK_TOL = 1e-8  #: N, m, rad/s: how far a model left out of a working set may miss a row (IPOPT's constr_viol_tol)


@dataclass(frozen=True)
class Attempt:
    """One IPOPT solve: what it was, its outcome and its cost (wall and CPU s); an elastic solve's
    ``margin``, the largest margin (N) it found (``None`` for the others)."""

    what: str
    n: int
    T: float
    status: str
    iterations: int
    wall_s: float
    cpu_s: float
    margin: float | None = None

    @property
    def ok(self) -> bool:
        return self.status in OK_STATUSES

    @property
    def certified_infeasible(self) -> bool:
        return self.status in (INFEASIBLE, MARGIN_BELOW)


@dataclass
class Outcome:
    """The strategy's answer: the input ``accel`` (n,) on intervals of ``interval`` s, whether it
    is optimal, the reason if not, and every attempt."""

    accel: np.ndarray
    interval: float
    ok: bool
    status: str
    attempts: list[Attempt] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def iterations(self) -> int:
        return sum(a.iterations for a in self.attempts)


@dataclass(frozen=True)
class Budget:
    """``cpu_s`` CPU seconds of this process from ``start`` (``time.process_time()``); ``None``:
    unbounded."""

    cpu_s: float | None
    start: float = field(default_factory=time.process_time)

    def left(self, cap: float | None = None) -> float:
        """CPU s left (``inf`` if unbounded), at most ``cap``."""
        left = math.inf if self.cpu_s is None else self.cpu_s - (time.process_time() - self.start)
        return min(left, math.inf if cap is None else cap)

    def options(self, cap: float | None = None) -> dict:
        """IPOPT's ``max_cpu_time`` for a solve started now (none if unbounded)."""
        left = self.left(cap)
        return {} if math.isinf(left) else {"ipopt.max_cpu_time": max(left, 1e-3)}


@dataclass(frozen=True)
class Move:
    """What every solve of one request shares: the tray, the move (``distance`` m along the unit
    ``d``, world xy), its bounds, the required margin (N), the budget, the tray's start and how
    the NLP is written; ``on_grid``: the request is on a control grid (its free-time solves only
    estimate where the grid search starts)."""

    tray: TrayKind
    distance: float
    d: np.ndarray
    a_max: float
    j_max: float | None
    v_max: float | None
    margin: float
    budget: Budget
    start: TrayStart
    strategy: Strategy = Strategy()
    on_grid: bool = False


def seed_move(system: TraySystem, tray: TrayKind, distance: float, a_max: float, v_max: float | None, n: int,
              direction: np.ndarray, margin: float) -> tuple[np.ndarray, float]:
    """Seed input (n,) and duration (s): bang-bang at the friction-limited acceleration for a static
    tray; for a hanging one the ZV-shaped trapezoid of :func:`traydesign.planner.bounds.bang_bang_guess`
    (half the swing period between its two halves) at ``min(a_max, max(a_friction, a_max / 4))``,
    scaled to end exactly at ``distance``."""
    from ..params import GRAVITY
    from .bounds import bang_bang_guess, equivalent_length

    a_fric = static_friction_limit(system, margin, direction)
    if tray == TrayKind.STATIC:
        a = min(a_max, max(0.8 * a_fric, 1e-3))
        T = 2 * math.sqrt(distance / a)
        t = (np.arange(n) + 0.5) * T / n
        return np.where(t < T / 2, a, -a), T
    a = min(a_max, max(a_fric, 0.25 * a_max))
    period = 2 * math.pi * math.sqrt(equivalent_length(system, (*direction, 0.0)) / GRAVITY)
    v_peak = min(v_max or math.inf, math.sqrt(distance * a))
    T = 1.05 * (distance / v_peak + v_peak / a + period / 2)
    accel = bang_bang_guess(distance, a, v_peak, period, n, T)[:, 0]
    p_end = float(np.sum(np.concatenate([[0.0], np.cumsum(accel)[:-1]]) * (T / n) ** 2 + 0.5 * accel * (T / n) ** 2))
    return accel * distance / p_end, T


def resample(accel: np.ndarray, T: float, n: int) -> np.ndarray:
    """The input of duration ``T`` on ``n`` equal intervals (mean over each new interval)."""
    old = np.concatenate([[0.0], np.cumsum(accel) * T / len(accel)])
    knots = np.linspace(0, T, len(accel) + 1)
    new = np.interp(np.linspace(0, T, n + 1), knots, old)
    return np.diff(new) / (T / n)


def stretched(accel: np.ndarray, T: float, n: int, period: float) -> np.ndarray:
    """The input of duration ``T`` stretched onto ``n`` intervals of ``period`` s: resampled
    (:func:`resample`) and scaled by ``(T / (n period))^2``, so it still covers the distance."""
    return resample(accel, T, n) * (T / (n * period)) ** 2


def _solve(what: str, mv: Move, models: list[TraySystem], n: int, period: float | None, accel: np.ndarray,
           T: float, max_iter: int, cap_s: float | None = None, relaxed_rest: bool = False, elastic: bool = False,
           pushed: bool = False):
    """Build the NLP, seed it with ``accel`` of duration ``T`` (states simulated on every model,
    forces from the contact SOCP) and solve it within the budget (at most ``cap_s`` CPU s; with
    :data:`GRID_QUICK` on a grid, ``period`` given, if the request asks for it); returns the
    solution dict and the attempt.  ``elastic``: the grid problem's elastic form (the largest
    margin, see :mod:`~traydesign.planner.problem`), whose attempt says :data:`MARGIN_BELOW` if
    that margin stays below the required one.  ``pushed``: the initial point pushed
    :data:`PUSHED` from its bounds."""
    if mv.budget.left(cap_s) <= 0:
        return {"T": T, "accel": np.asarray(accel, float), "states": []}, Attempt(what, n, T, OUT_OF_BUDGET, 0, 0.0, 0.0)
    t0, c0 = time.perf_counter(), time.process_time()
    how = mv.strategy
    quick = period is not None and how.quick_infeasible and not elastic
    opts = {**IPOPT, **(GRID_QUICK if quick else {}), **(PUSHED if pushed and how.pushed_start else {}),
            "ipopt.mumps_pivot_order": MUMPS_PIVOT_ORDER[how.ordering], "ipopt.max_iter": max_iter,
            **({"ipopt.mu_strategy": how.free_time_barrier.value} if period is None else {}),
            **({"ipopt.mu_init": how.free_time_mu_init} if period is None and not mv.on_grid else {}),
            **mv.budget.options(cap_s)}
    prob = TransportNLP(models, mv.tray, mv.distance, mv.d, n, mv.a_max, mv.j_max, mv.v_max, period, opts,
                        relaxed_rest=relaxed_rest, start=mv.start, rest_rows=how.rest_rows, elastic=elastic)
    h = T / n
    d3 = np.array([mv.d[0], mv.d[1], 0.0])
    v = np.concatenate([[0.0], np.cumsum(accel) * h])
    static = mv.tray == TrayKind.STATIC
    states = [None if static else simulate_model(m, accel, h, d3, start=mv.start) for m in models]
    forces = [force_guess(m, mv.tray, z, v, accel, d3) for m, z in zip(models, states)]
    x0 = prob.initial_point(accel, T, states, forces, mv.margin)
    T_range = (0.25 * T, 4.0 * T) if period is None else (n * period, n * period)
    out, stats = prob.solve(x0, mv.margin, T_range)
    sol = prob.unpack(out["x"])
    status = str(stats.get("return_status", ""))
    if elastic and status == "Solve_Succeeded" and sol["s_req"] < mv.margin - ELASTIC_GAP:
        status = MARGIN_BELOW  # converged: an acceptable-level point may still violate rows by 1e-2
    att = Attempt(what, n, sol["T"], status, int(stats.get("iter_count", -1)), time.perf_counter() - t0,
                  time.process_time() - c0, sol["s_req"] if elastic else None)
    return sol, att


def along(models: list[TraySystem], d: np.ndarray) -> list[int]:
    """Indices of the nominal model (first) and of the offset models with exact rest rows
    (displaced along the unit ``d`` from it by more than
    :data:`~traydesign.planner.problem.NEAR_OFFSET`; body frame = world frame at rest, xy): the
    first working set of a robust solve."""
    return [0] + [i for i, m in enumerate(models[1:], 1) if not banded(m, models[0], d)]


def satisfied(m: TraySystem, nominal: TraySystem, mv: Move, accel: np.ndarray, h: float, relaxed_rest: bool) -> bool:
    """Whether the input ``accel`` (n,) on intervals of ``h`` s meets every row the NLP would have
    for model ``m``: the required margin at every evaluation point (the pyramid's LP) and the rest
    on arrival (its band if ``m`` is off the line of the move or ``relaxed_rest``, else to
    :data:`CHECK_TOL`)."""
    zs = simulate_states(m, mv.tray, accel, h, mv.d, mv.start)  # once, for both kinds of row
    if np.min(pyramid_margins(m, mv.tray, accel, h, mv.d, zs)) < mv.margin - CHECK_TOL:
        return False
    if zs is None:  # a static tray: no rest rows
        return True
    tol = (REST_TOL if relaxed_rest or banded(m, nominal, mv.d) else 0.0) + CHECK_TOL
    return bool(np.all(rest_residual(m, zs[-1], mv.d) <= tol))


def _working(what: str, mv: Move, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False,
             pushed=False):
    """One problem on ``models`` solved by working sets: the nominal model and those displaced
    along the move first (:func:`along`); every other model is checked at that optimum
    (:func:`satisfied`), those that fail are added and the problem is solved again from there.
    An optimum of a working set that every other model satisfies is a KKT point of the whole
    problem (the other rows' multipliers zero); a working set certified infeasible certifies the
    whole problem (it is a relaxation of it).  Each solve at most ``cap_s`` CPU s and ``max_iter``
    iterations.  Returns the last solution, the attempts and how many models were only checked."""
    attempts, work = [], along(models, mv.d)
    while True:
        label = what if len(work) == len(models) else f"{what} on {len(work)} of {len(models)} models"
        sol, att = _solve(label, mv, [models[i] for i in work], n, period, accel, T, max_iter, cap_s, relaxed_rest,
                          pushed=pushed)
        attempts.append(att)
        rest = [i for i in range(len(models)) if i not in work]
        if not att.ok or not rest:
            return sol, attempts, 0
        h = sol["T"] / n
        missing = [i for i in rest if not satisfied(models[i], models[0], mv, sol["accel"], h, relaxed_rest)]
        if not missing:
            return sol, attempts, len(rest)
        work, accel, T = sorted(work + missing), sol["accel"], sol["T"]


def _robust(mv: Move, models, n, first, seed, max_iter, relaxed_rest):
    """The robust free-time problem on ``models`` from ``first`` ``(accel, T)`` (the seed or the
    nominal optimum, :class:`~traydesign.planner.model.RobustStart`) by working sets
    (:func:`_working`, each solve at most :data:`ROBUST_FIRST_ITER` iterations and
    :data:`ROBUST_FIRST_CPU_S` or half the budget left, and started :data:`PUSHED` inside its
    bounds if the strategy says so), else from the ``seed`` as close to its bounds as the other
    solves, uncapped and under the adaptive barrier (another path, not the first one again), by
    working sets too.  Returns the last solution, the attempts and notes."""
    tag = ", rest relaxed" if relaxed_rest else ""
    cap = min(ROBUST_FIRST_CPU_S, 0.5 * mv.budget.left())
    sol, attempts, checked = _working("robust" + tag, mv, models, n, None, *first, min(max_iter, ROBUST_FIRST_ITER),
                                      cap, relaxed_rest, pushed=True)
    if not attempts[-1].ok:
        again = replace(mv, strategy=replace(mv.strategy, free_time_barrier=Barrier.ADAPTIVE))
        sol, more, checked = _working(f"robust from the seed{tag}", again, models, n, None, *seed, max_iter, None,
                                      relaxed_rest)
        attempts += more
    notes = [f"{checked} of {len(models)} models met every row at the optimum of the others"] if checked else []
    return sol, attempts, notes


def solve(request: PlanRequest, models: list[TraySystem], d: np.ndarray, n_free: int) -> Outcome:
    """The strategy of the module doc for ``request`` on ``models`` (the nominal one first, each
    with its object offset), along the unit ``d`` (world xy), starting on ``n_free`` intervals;
    ``request.seed_scale`` multiplies the seed input (1; a perturbation for reliability checks)."""
    r = request
    mv = Move(r.tray, r.distance, d, r.a_max, r.j_max, r.v_max, r.margin, Budget(r.budget_s), r.start,
              r.strategy, on_grid=r.period is not None)
    period, max_iter = r.period, r.max_iter
    accel0, T0 = seed_move(models[0], r.tray, r.distance, r.a_max, r.v_max, n_free, d, r.margin)
    accel0 = accel0 * r.seed_scale
    robust = len(models) > 1
    attempts: list[Attempt] = []
    first = (accel0, T0)
    if not robust or r.strategy.robust_start == RobustStart.NOMINAL:
        sol, att = _solve("nominal", mv, models[:1], n_free, None, accel0, T0, max_iter)
        attempts.append(att)
        if not att.ok:
            return Outcome(sol["accel"], sol["T"] / n_free, False, att.status, attempts)
        best, first = sol, (sol["accel"], sol["T"])
    notes: list[str] = []
    if robust:
        # on a grid the free-time optimum only says where the search starts: the relaxed problem's
        best, atts, notes = _robust(mv, models, n_free, first, (accel0, T0), max_iter,
                                    relaxed_rest=period is not None)
        attempts += atts
        if not atts[-1].ok:
            return Outcome(best["accel"], best["T"] / n_free, False, atts[-1].status, attempts, notes)
    if period is None:
        return Outcome(best["accel"], best["T"] / n_free, True, attempts[-1].status, attempts, notes)
    N0 = max(1, math.ceil(best["T"] / period - 1e-6))
    if N0 > MAX_NODES:
        raise ValueError(f"period: {period:g} s puts the {best['T']:.3f} s move on {N0} intervals, "
                         f"more than {MAX_NODES}")
    found, below, certified = None, None, set()
    for N in range(N0, min(N0 + GRID_TRIES, MAX_NODES + 1)):
        grid, atts = _grid(mv, models, N, period, best["accel"], best["T"], max_iter)
        attempts += atts
        att = atts[-1]
        if att.ok:
            found = grid
            break
        notes.append(_grid_note(N, att))
        below = att
        if att.certified_infeasible:
            certified.add(N)
    if found is None:
        return Outcome(grid["accel"], period, False, attempts[-1].status, attempts, notes)
    # unless the size below the found one is certified infeasible, shorter grids are tried from the
    # found input until one is: the free-time optimum may be a local one above the grid's, and an
    # attempt from the stretched estimate that was not established often converges from a
    # feasible neighbour
    if below is None or not below.certified_infeasible:
        found = _down(mv, models, found, period, max_iter, attempts, notes, certified)
    return Outcome(found["accel"], period, True, "Solve_Succeeded", attempts, notes)


def _down(mv: Move, models, found, period, max_iter, attempts, notes, certified=frozenset()):
    """From a feasible grid input, shorter grids (at most :data:`GRID_DOWN` intervals fewer),
    each seeded with the shortest found so far; stops at a certified infeasible size (one of the
    ``certified`` sizes is not tried again), after :data:`GRID_DOWN_MISSES` sizes in a row that
    are not established, or when the budget is spent.  A size's note is its last verdict."""
    start, misses = len(found["accel"]), 0
    N = start - 1
    while N >= 1 and N not in certified and start - N <= GRID_DOWN and misses < GRID_DOWN_MISSES:
        notes[:] = [note for note in notes if not note.startswith(_grid_label(N))]
        size = _size if mv.strategy.elastic_down else _grid  # the earlier path: the size's own problem only
        down, atts = size(mv, models, N, period, found["accel"], len(found["accel"]) * period, max_iter)
        attempts += atts
        att = atts[-1]
        if att.ok:
            found, misses = down, 0
        else:
            notes.append(_grid_note(N, att))
            if att.certified_infeasible or att.status == OUT_OF_BUDGET:
                break
            misses += 1
        N -= 1
    return found


def _grid(mv: Move, models, N, period, accel, T, max_iter):
    """One grid size: ``N`` intervals of ``period``, seeded with ``accel`` of duration ``T``
    stretched onto it, by working sets; returns the solution and the attempts."""
    sol, attempts, _ = _working(f"grid {N}", mv, models, N, period, stretched(accel, T, N, period), N * period,
                                min(max_iter, GRID_ATTEMPT_ITER))
    return sol, attempts


def _size(mv: Move, models, N, period, accel, T, max_iter):
    """Grid size ``N`` by its elastic form first (:func:`_largest_margin`), then, if that keeps
    the required margin, its own problem from the elastic optimum (:func:`_grid`); returns the
    last solution and the attempts."""
    seed, att = _largest_margin(mv, models, N, period, accel, T, max_iter)
    if not att.ok:
        return seed, [att]
    sol, atts = _grid(mv, models, N, period, seed["accel"], N * period, max_iter)
    return sol, [att, *atts]


def _largest_margin(mv: Move, models, N, period, accel, T, max_iter):
    """The elastic form of grid size ``N`` on the models displaced along the move (:func:`along`
    less the nominal model, unless the strategy keeps it or none is displaced; fewer models than
    the size's problem, so a relaxation of it: a largest margin below the required one certifies
    the whole problem), seeded like :func:`_grid`; returns its solution and attempt."""
    work = along(models, mv.d)
    if len(work) > 1 and not mv.strategy.elastic_nominal:
        work = work[1:]
    return _solve(f"grid {N}, largest margin", mv, [models[i] for i in work], N, period,
                  stretched(accel, T, N, period), N * period, min(max_iter, GRID_ATTEMPT_ITER), elastic=True)


def _grid_label(N: int) -> str:
    """How a grid size's note starts (one note per size: its last verdict)."""
    return f"{N} intervals: "


def _grid_note(N: int, att: Attempt) -> str:
    if att.status == MARGIN_BELOW:
        most = "at most" if att.margin <= ELASTIC_FLOOR + ELASTIC_GAP else "is"
        return _grid_label(N) + f"infeasible (its largest margin {most} {att.margin:.6g} N, an elastic solve)"
    return _grid_label(N) + ("infeasible (IPOPT's certificate)" if att.certified_infeasible
                             else f"not established ({att.status})")
