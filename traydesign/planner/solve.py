"""The solve strategy on the block NLP (:mod:`traydesign.planner.problem`).

1. Seed: a ZV-shaped trapezoid at the acceleration the static friction limit suggests (no
   solve; the facet path, Solver.FACETS, solves a spherical-pendulum minimum-time problem for it, 2-6 s).
2. The nominal free-time problem (with the jerk and speed bounds).
3. Robust: the free-time problem for every model, from the nominal optimum, else from the seed.
4. On a control grid: ``N = ceil(T_free / period)`` intervals of exactly ``period`` (the free-time
   optimum with the same bounds, robust if robust), then ``N + 1``, ... .  An attempt counts as
   infeasible only on IPOPT's infeasibility certificate; any other failure (an iteration cap,
   a failed restoration) leaves that ``N`` "not established", and the search goes on.  If the
   first size works, ``N - 1``, ``N - 2``, ... are tried from the found input until one is
   certified infeasible, :data:`GRID_DOWN_MISSES` in a row are not established, or
   :data:`GRID_DOWN` sizes were tried (the free-time optimum can be a local one above the grid's).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..params import TraySystem
from .model import TrayKind, force_guess, simulate_model, static_friction_limit
from .problem import TransportNLP

#: IPOPT options of the block NLP: adaptive barrier (the robust 4-direction problem: 60
#: iterations, 107 with the monotone default), tight tolerances, the initial point kept close to
#: the seed (its forces sit on their bounds where a contact is unloaded)
IPOPT = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
         "ipopt.constr_viol_tol": 1e-8, "ipopt.mu_init": 1e-3, "ipopt.mu_strategy": "adaptive",
         "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.acceptable_iter": 3}
GRID_TRIES = 6  #: grid sizes tried from the first estimate up
GRID_DOWN = 12  #: at most this many intervals below a first grid size that worked are tried
GRID_DOWN_MISSES = 2  #: consecutive sizes not established that end the walk down
GRID_ATTEMPT_ITER = 400  #: IPOPT iterations of one grid attempt (a cap ends it as "not established")
INFEASIBLE = "Infeasible_Problem_Detected"


class Solver(str, Enum):
    """Which NLP and strategy plans: ``blocks`` (this module: generator-form forces, block
    derivatives, certificate-based grid search) or ``facets`` (the pyramid's facet rows with
    CasADi's MX derivatives of the whole NLP and a spherical-pendulum seed: the earlier path,
    kept for side-by-side benchmarks)."""

    BLOCKS = "blocks"
    FACETS = "facets"


@dataclass(frozen=True)
class Attempt:
    """One IPOPT solve: what it was, its outcome and its cost (wall and CPU s)."""

    what: str
    n: int
    T: float
    status: str
    iterations: int
    wall_s: float
    cpu_s: float

    @property
    def ok(self) -> bool:
        return self.status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")

    @property
    def certified_infeasible(self) -> bool:
        return self.status == INFEASIBLE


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


def seed_move(system: TraySystem, tray: TrayKind, distance: float, a_max: float, v_max: float | None, n: int,
              direction: np.ndarray, margin: float) -> tuple[np.ndarray, float]:
    """Seed input (n,) and duration (s): bang-bang at the friction-limited acceleration for a static
    tray; for a hanging one the ZV-shaped trapezoid of :func:`traydesign.ocp.bang_bang_guess`
    (half the swing period between its two halves) at ``min(a_max, max(a_friction, a_max / 4))``,
    scaled to end exactly at ``distance``."""
    from ..ocp import bang_bang_guess, equivalent_length
    from ..params import GRAVITY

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


def _solve(what: str, models, tray, distance, d, n, a_max, j_max, v_max, margin, period, accel, T, max_iter):
    """Build the NLP, seed it with ``accel`` of duration ``T`` (states simulated on every model,
    forces from the contact SOCP) and solve; returns the solution dict (or None) and the attempt."""
    prob = TransportNLP(models, tray, distance, d, n, a_max, j_max, v_max, period, {**IPOPT, "ipopt.max_iter": max_iter})
    h = T / n
    d3 = np.array([d[0], d[1], 0.0])
    v = np.concatenate([[0.0], np.cumsum(accel) * h])
    static = tray == TrayKind.STATIC
    states = [None if static else simulate_model(m, accel, h, d3) for m in models]
    forces = [force_guess(m, tray.value, z, v, accel, d3) for m, z in zip(models, states)]
    x0 = prob.initial_point(accel, T, states, forces, margin)
    T_range = (0.25 * T, 4.0 * T) if period is None else (n * period, n * period)
    t0, c0 = time.perf_counter(), time.process_time()
    out, stats = prob.solve(x0, margin, T_range)
    sol = prob.unpack(out["x"])
    att = Attempt(what, n, sol["T"], str(stats.get("return_status", "")), int(stats.get("iter_count", -1)),
                  time.perf_counter() - t0, time.process_time() - c0)
    return sol, att


def solve(models: list[TraySystem], tray: TrayKind, distance: float, d: np.ndarray, n_free: int, a_max: float,
          j_max, v_max, margin: float, period: float | None, max_iter: int, max_nodes: int,
          seed_scale: float = 1.0) -> Outcome:
    """The strategy of the module doc for ``models`` (the nominal one first); ``seed_scale``
    multiplies the seed input (1; a perturbation for reliability checks)."""
    tray = TrayKind(tray)
    args = (tray, distance, d)
    accel0, T0 = seed_move(models[0], tray, distance, a_max, v_max, n_free, d, margin)
    accel0 = accel0 * seed_scale
    attempts: list[Attempt] = []
    sol, att = _solve("nominal", models[:1], *args, n_free, a_max, j_max, v_max, margin, None, accel0, T0, max_iter)
    attempts.append(att)
    if not att.ok:
        return Outcome(sol["accel"], sol["T"] / n_free, False, att.status, attempts)
    best = sol
    if len(models) > 1:
        rob, att = _solve("robust", models, *args, n_free, a_max, j_max, v_max, margin, None, sol["accel"], sol["T"],
                          max_iter)
        attempts.append(att)
        if not att.ok:  # from the slower, interior seed
            rob, att = _solve("robust from the seed", models, *args, n_free, a_max, j_max, v_max, margin, None,
                              accel0, T0, max_iter)
            attempts.append(att)
        if not att.ok:
            return Outcome(rob["accel"], rob["T"] / n_free, False, att.status, attempts)
        best = rob
    if period is None:
        return Outcome(best["accel"], best["T"] / n_free, True, attempts[-1].status, attempts)
    N0 = max(1, math.ceil(best["T"] / period - 1e-6))
    if N0 > max_nodes:
        raise ValueError(f"period: {period:g} s puts the {best['T']:.3f} s move on {N0} intervals, more than {max_nodes}")
    notes = []
    found = None
    for N in range(N0, min(N0 + GRID_TRIES, max_nodes + 1)):
        grid, att = _grid(models, args, N, a_max, j_max, v_max, margin, period, best["accel"], best["T"], max_iter)
        attempts.append(att)
        if att.ok:
            found = grid
            break
        notes.append(_grid_note(N, att))
    if found is None:
        return Outcome(grid["accel"], period, False, attempts[-1].status, attempts, notes)
    # the first grid size worked: the free-time optimum may be a local one above the grid's, so
    # shorter grids are tried from the found input until one fails
    if N == N0:
        found = _down(models, args, found, a_max, j_max, v_max, margin, period, max_iter, attempts, notes)
    return Outcome(found["accel"], period, True, "Solve_Succeeded", attempts, notes)


def _down(models, args, found, a_max, j_max, v_max, margin, period, max_iter, attempts, notes):
    """From a feasible grid input, shorter grids (at most :data:`GRID_DOWN` intervals fewer),
    each seeded with the shortest found so far; stops at a certified infeasible size or after
    :data:`GRID_DOWN_MISSES` sizes in a row that are not established."""
    start, misses = len(found["accel"]), 0
    N = start - 1
    while N >= 1 and start - N <= GRID_DOWN and misses < GRID_DOWN_MISSES:
        down, att = _grid(models, args, N, a_max, j_max, v_max, margin, period, found["accel"],
                          len(found["accel"]) * period, max_iter)
        attempts.append(att)
        if att.ok:
            found, misses = down, 0
        else:
            notes.append(_grid_note(N, att))
            if att.certified_infeasible:
                break
            misses += 1
        N -= 1
    return found


def _grid(models, args, N, a_max, j_max, v_max, margin, period, accel, T, max_iter):
    """One grid attempt on ``N`` intervals of ``period``, seeded with ``accel`` of duration ``T``
    stretched onto it."""
    ag = resample(accel, T, N) * (T / (N * period)) ** 2
    return _solve(f"grid {N}", models, *args, N, a_max, j_max, v_max, margin, period, ag, N * period,
                  min(max_iter, GRID_ATTEMPT_ITER))


def _grid_note(N: int, att: Attempt) -> str:
    return f"{N} intervals: " + ("infeasible (IPOPT's certificate)" if att.certified_infeasible
                                 else f"not established ({att.status})")
