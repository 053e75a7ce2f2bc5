"""The facet NLP: the earlier path of the friction-constrained planner (``Solver.FACETS``), kept to
compare with the block NLP (:mod:`traydesign.planner.problem`, :mod:`traydesign.planner.solve`).

The same problem written with ``casadi.Opti``: the friction cone's margin through the facet rows
of its inscribed :data:`~traydesign.planner.problem.FACETS`-sided pyramid (a vertex along the
move; linear in the forces, so never above the cone's margin, and exact for tangential forces
along or across the move -- IPOPT drifts along the wrench-free internal forces with a smoothed
norm, and the squared cone degenerates where a contact is unloaded), CasADi's MX derivatives of
the whole NLP, equalities for the rest on arrival, and a seed from the spherical pendulum's
minimum-time move (:func:`traydesign.planner.bounds.min_time_transport`).

Strategy: the nominal free-time problem, then the robust one (from the nominal optimum, else
from the seed), then on a control grid ``N`` up from the larger of the two estimates from below
in steps of :data:`GRID_STEP` (robust) or 1, each attempt at most :data:`GRID_MAX_ITER` IPOPT
iterations.

Frames: body frame for the contact forces and the pendulum state, world frame (z up) for the pivot.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..models import contact_demand, hanging_rotation
from ..params import TraySystem
from ..threads import casadi_single_threaded
from .model import TrayKind, force_guess, geometry, simulate_model, static_friction_limit, step_fn
from .problem import FACETS, FORCE_WEIGHT
from .request import MAX_NODES, PlanRequest
from .solve import OUT_OF_BUDGET, Attempt, Budget, Outcome, resample, seed_move, stretched

GRID_STEP = 3  #: intervals added per retry of a robust grid plan
GRID_MAX_ITER = 120  #: IPOPT iterations per grid attempt (feasible ones took 17-83; proving infeasibility up to 400)


def _constraint_fn(system: TraySystem, tray: TrayKind, direction_angle: float = 0.0) -> ca.Function:
    """At one evaluation point: ``(z (12), r_dot (3, world), u (3, world), f, s_req) ->
    (eq, cone, tension)``: the wrench residuals (6 object + 3 rope force rows, N m / N), the
    pyramid rows ``cos(pi/k) (mu f_z - s_req) - n_j . f_xy`` (k n_c, N; facet normals ``n_j``
    at ``direction_angle + pi/k + 2 pi j / k``, body frame) and the tensions (n_a, N)."""
    geom = geometry(system, tray)
    nc, na = geom.n_c, geom.n_a
    static = tray == TrayKind.STATIC
    fn = contact_demand(system.tray_body, system.object_body, rigidly_held=static)
    z, rd, u = ca.SX.sym("z", 12), ca.SX.sym("r_dot", 3), ca.SX.sym("u", 3)
    f, s_req = ca.SX.sym("f", 3 * nc + na), ca.SX.sym("s_req")
    C = ca.SX.eye(3) if static else ca.reshape(z[:9], 3, 3)
    w = ca.SX.zeros(3) if static else z[9:12]
    _, _, w_obj, w_tot = fn(C, w, C.T @ rd, u)
    fc = f[:3 * nc]
    eq = [ca.DM(geom.contact_map) @ fc - w_obj]
    if na:
        eq.append(ca.DM(geom.rope_directions) @ f[3 * nc:] - w_tot[3:6])
    # the cone through its inscribed FACETS-sided pyramid with a vertex along the move: linear in
    # the forces (a smoothed norm makes IPOPT drift along the wrench-free internal forces), never
    # above the cone's margin, and exact for tangential forces along the move or across it
    k = FACETS
    ang = direction_angle + math.pi / k + 2 * math.pi * np.arange(k) / k
    cth = math.cos(math.pi / k)
    cone = ca.vertcat(*[cth * (system.mu * fc[3 * i + 2] - s_req) - math.cos(a) * fc[3 * i]
                        - math.sin(a) * fc[3 * i + 1] for i in range(nc) for a in ang])
    ten = f[3 * nc:] if na else ca.SX.zeros(0)
    return ca.Function("friction_constraints", [z, rd, u, f, s_req], [ca.vertcat(*eq), cone, ten],
                       ["z", "r_dot", "u", "f", "s_req"], ["eq", "cone", "tension"])



#: consecutive iterates within IPOPT's acceptable tolerances (1e-6) that end a solve (IPOPT: 15).
#: Robust problems can reach the optimal time early and then stall on the dual (dual infeasibility
#: stuck at 1e-2..1e2, the Hessian regularized by 1e7-1e9 at several factorizations an iteration),
#: the mark of degenerate active constraints -- likely contacts unloaded to the margin, at the
#: pyramid's apex where all its facets are active.  One robust 3 m plan: 42 iterations, 88 s;
#: stopped after 3 acceptable iterates: 28 iterations, 24 s, the same minimum time (4.036 s)
ACCEPTABLE_ITER = 3


def _ipopt(max_iter: int, budget: Budget | None = None) -> dict:
    return {**(budget or Budget(None)).options(), "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8, "ipopt.mu_init": 1e-3,
            "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.acceptable_iter": ACCEPTABLE_ITER}


class _Problem:
    """The multiple-shooting NLP for a list of models sharing the input (see module doc)."""

    def __init__(self, models: list[TraySystem], tray: TrayKind, distance: float, direction: np.ndarray, n: int,
                 a_max: float, j_max, v_max, margin: float, period: float | None, substeps: int = 2):
        self.models, self.tray, self.n = models, tray, n
        self.static = tray == TrayKind.STATIC
        opti = self.opti = ca.Opti()
        d3 = ca.DM([direction[0], direction[1], 0.0])
        A = self.A = opti.variable(1, n)                                # acceleration along d
        S = self.S = opti.variable(2, n + 1)                            # [position, speed] along d
        self.T = opti.variable() if period is None else n * period
        h = self.T / n
        U3 = d3 @ A                                                     # (3, n) world
        opti.subject_to(S[:, 0] == 0)
        opti.subject_to(S[0, 1:] == S[0, :-1] + h * S[1, :-1] + 0.5 * h ** 2 * A)
        opti.subject_to(S[1, 1:] == S[1, :-1] + h * A)
        opti.subject_to(S[:, -1] == ca.DM([distance, 0.0]))
        opti.subject_to(opti.bounded(-a_max, A, a_max))
        dA = ca.horzcat(A[:, :1], ca.diff(A, 1, 1), -A[:, -1:])
        if j_max is not None:
            opti.subject_to(opti.bounded(-j_max * h, dA, j_max * h))
        if v_max is not None:
            opti.subject_to(opti.bounded(-v_max, S[1, :], v_max))
        # evaluation points: the state at the start (k) and at the end (k+1) of interval k, with u_k
        RD = d3 @ S[1, :]
        RD_eval = ca.horzcat(RD[:, :-1], RD[:, 1:])
        U_eval = ca.horzcat(U3, U3)
        self.Z, self.F = [], []
        seen = []
        for m in models:
            # the mirror image of an earlier model across the line of the move swings exactly like
            # it along the move: its rest conditions would repeat that model's (dependent constraints)
            off = np.array([m.obj.offset_x, m.obj.offset_y])
            along = float(off @ direction)
            mirror = along * np.asarray(direction) * 2 - off
            rest = not any(np.allclose(mirror, o, atol=1e-12) for o in seen)
            seen.append(off)
            geom = geometry(m, tray)
            nf = 3 * geom.n_c + geom.n_a
            cons = _constraint_fn(m, tray, math.atan2(direction[1], direction[0])).map(2 * n)
            F = opti.variable(nf, 2 * n)
            if self.static:
                Z_eval = ca.DM.zeros(12, 2 * n)
                Z = None
            else:
                Z = opti.variable(12, n + 1)
                step = step_fn(m, substeps).map(n)
                opti.subject_to(Z[:, 1:] == step(Z[:, :-1], U3, h))
                Ceq = hanging_rotation(m)
                opti.subject_to(Z[:, 0] == np.concatenate([Ceq.ravel(order="F"), np.zeros(3)]))
                Cf = ca.reshape(Z[:9, -1], 3, 3)
                Z_eval = ca.horzcat(Z[:, :-1], Z[:, 1:])
            if Z is not None and rest:
                c = ca.DM(m.combined_body.c)
                # at rest in the plane of the move: the combined CoM below the pivot along d and no
                # swing rate about z x d.  (Across the move the straight-line input cannot steer the
                # swing, so constraining it too would make the constraints dependent; the replay
                # checks that it stays at rest.)
                opti.subject_to(ca.dot(d3, Cf @ c) == 0)
                opti.subject_to(ca.dot(ca.DM([-direction[1], direction[0], 0.0]), Cf @ Z[9:12, -1]) == 0)
            eq, cone, ten = cons(Z_eval, RD_eval, U_eval, F, margin)
            opti.subject_to(ca.vec(eq) == 0)
            opti.subject_to(ca.vec(cone) >= 0)
            if geom.n_a:
                opti.subject_to(ca.vec(ten) >= 0)
            self.Z.append(Z)
            self.F.append(F)
        # a tiny weight on the squared forces picks one force distribution: the internal
        # (wrench-free) forces are otherwise a flat direction along which IPOPT drifts
        reg = FORCE_WEIGHT * sum(ca.sumsqr(F) for F in self.F)
        if period is None:
            opti.minimize(self.T + reg)
        else:  # fixed grid: the smoothest feasible input
            opti.minimize(ca.sumsqr(dA) + reg)
        self.period = period

    def guess(self, accel: np.ndarray, T: float, direction: np.ndarray, distance: float) -> None:
        """Initial values from an input on this grid: its states (simulated on each model) and,
        at every evaluation point, the forces of the contact SOCP (largest margin)."""
        opti, n = self.opti, self.n
        accel = np.asarray(accel, float)
        h = T / n
        if self.period is None:
            opti.set_initial(self.T, T)
            opti.subject_to(opti.bounded(0.25 * T, self.T, 4.0 * T))
        opti.set_initial(self.A, accel.reshape(1, n))
        v = np.concatenate([[0.0], np.cumsum(accel) * h])
        p = np.concatenate([[0.0], np.cumsum(v[:-1] * h + 0.5 * accel * h * h)])
        opti.set_initial(self.S, np.vstack([p, v]))
        d3 = np.array([direction[0], direction[1], 0.0])
        for m, Z, F in zip(self.models, self.Z, self.F):
            zs = simulate_model(m, accel, h, d3) if not self.static else None
            if Z is not None:
                opti.set_initial(Z, zs.T)
            opti.set_initial(F, force_guess(m, self.tray, zs, v, accel, d3).T)

    def solve(self, max_iter: int, budget: Budget):
        casadi_single_threaded()
        self.opti.solver("ipopt", _ipopt(max_iter, budget))
        try:
            sol, ok = self.opti.solve(), True
        except RuntimeError:
            sol, ok = self.opti.debug, False
        stats = self.opti.stats()
        return sol, ok and bool(stats.get("success", False)), stats


def _initial_move(system, tray, distance, a_max, v_max, j_max, n, direction, margin):
    """Seed input (n,) and duration: the existing minimum-time move (spherical pendulum,
    :func:`traydesign.planner.bounds.min_time_transport`) for a hanging tray, at the acceleration the static
    friction limit allows if that is lower; a bang-bang move for a static tray."""
    if tray == TrayKind.STATIC:
        return seed_move(system, tray, distance, a_max, v_max, n, direction, margin)
    a_fric = static_friction_limit(system, margin, direction)
    from .bounds import equivalent_length, min_time_transport

    a = min(a_max, max(a_fric, 0.25 * a_max))
    res = min_time_transport(equivalent_length(system, (*direction, 0.0)), distance, a, v_max or 1e3, n=n)
    if res.success:
        return res.u[:, 0], res.T
    return _bang(distance, a, n), 2.4 * math.sqrt(distance / a)


def _bang(distance, a, n):
    T = 2 * math.sqrt(distance / a)
    t = (np.arange(n) + 0.5) * T / n
    return np.where(t < T / 2, a, -a) * (2 * math.sqrt(distance / a) / T) ** 2


@dataclass(frozen=True)
class Solved:
    """One solve of the facet NLP: the input ``accel`` (n,) of duration ``T`` (s), whether IPOPT
    succeeded, and the :class:`~traydesign.planner.solve.Attempt`."""

    accel: np.ndarray
    T: float
    ok: bool
    attempt: Attempt


def _run(what, models, tray, distance, d, n, a_max, j_max, v_max, margin, period, accel0, T0, max_iter,
         budget: Budget | None = None) -> Solved:
    budget = budget or Budget(None)
    if budget.left() <= 0:
        return Solved(np.asarray(accel0, float), T0, False, Attempt(what, n, T0, OUT_OF_BUDGET, 0, 0.0, 0.0))
    prob = _Problem(models, tray, distance, d, n, a_max, j_max, v_max, margin, period)
    prob.guess(accel0, T0 if period is None else n * period, d, distance)
    t0, c0 = time.perf_counter(), time.process_time()
    sol, ok, stats = prob.solve(max_iter, budget)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    accel = np.asarray(sol.value(prob.A), float).ravel()
    T = float(sol.value(prob.T)) if period is None else n * period
    att = Attempt(what, n, T, str(stats.get("return_status", "")), int(stats.get("iter_count", -1)), wall, cpu)
    return Solved(accel, T, ok, att)


def _robust_free(models, tray, distance, d, n, a_max, bounds, margin, nominal, initial, max_iter,
                 budget: Budget | None = None) -> list[Solved]:
    """The free-time robust problem, seeded with the nominal optimum, else with the initial move:
    the nominal optimum rides the nominal model's friction bounds, which the displaced models then
    violate, and from there IPOPT sometimes stalls (Error_In_Step_Computation) where the slower,
    interior initial move converges -- and the other way round.  Returns the solves made (the
    last one is the answer)."""
    j_max, v_max = bounds
    extra = () if budget is None else (budget,)  # (unbounded: _run's default)
    res = _run("robust", models, tray, distance, d, n, a_max, j_max, v_max, margin, None, *nominal, max_iter, *extra)
    if res.ok:
        return [res]
    return [res, _run("robust from the seed", models, tray, distance, d, n, a_max, j_max, v_max, margin, None,
                      *initial, max_iter, *extra)]


def solve(request: PlanRequest, models: list[TraySystem], d: np.ndarray, n_free: int) -> Outcome:
    """The strategy of the module doc for ``request`` on ``models`` (the nominal one first), with the
    arguments of :func:`traydesign.planner.solve.solve` (``request.seed_scale`` is not used: the
    seed is a solve)."""
    tray, distance, a_max, j_max, v_max = request.tray, request.distance, request.a_max, request.j_max, request.v_max
    margin, period, max_iter = request.margin, request.period, request.max_iter
    bud = () if request.budget_s is None else (Budget(request.budget_s),)  # (unbounded: _run's default)
    system = models[0]
    accel0, T0 = _initial_move(system, tray, distance, a_max, v_max, j_max, n_free, d, margin)
    if len(accel0) != n_free:
        accel0 = resample(accel0, T0, n_free)
    # the nominal problem first: it seeds the robust one (and the grid one)
    res = _run("nominal", models[:1], tray, distance, d, n_free, a_max, j_max, v_max, margin, None, accel0, T0,
               max_iter, *bud)
    attempts = [res.attempt]
    accel, T, ok, status = res.accel, res.T, res.ok, res.attempt.status
    T_nominal = T
    if ok and len(models) > 1:
        # the robust free-time optimum; for a grid plan without the jerk and speed bounds (the
        # free-time problem with them is the hard one for IPOPT): it tells where the grid search starts
        bounds = (j_max, v_max) if period is None else (None, None)
        runs = _robust_free(models, tray, distance, d, n_free, a_max, bounds, margin, (accel, T), (accel0, T0),
                            max_iter, *bud)
        attempts += [r.attempt for r in runs]
        rob = runs[-1]
        if period is None:
            accel, T, ok, status = rob.accel, rob.T, rob.ok, rob.attempt.status
        elif rob.ok:
            accel, T = rob.accel, rob.T
    if not ok or period is None:
        return Outcome(accel, T / n_free, ok, status, attempts)
    # on the grid: the smoothest feasible input on N intervals of exactly `period`, N up from
    # the larger of two estimates from below: the free-time optimum (for a robust plan without
    # the jerk and speed bounds; it seeds every attempt) and the nominal one with them (each
    # attempt below the answer is a costly failure; at 3 m the speed bound is what binds)
    T_low = max(T, T_nominal)
    N = max(1, math.ceil(T_low / period - 1e-6))
    if N > MAX_NODES:
        raise ValueError(f"period: {period:g} s puts the {T_low:.3f} s move on {N} intervals, more than {MAX_NODES}")
    for extra in range(0, 5 * GRID_STEP, GRID_STEP if len(models) > 1 else 1):
        if N + extra > MAX_NODES:
            break
        ag = stretched(accel, T, N + extra, period)
        res = _run(f"grid {N + extra}", models, tray, distance, d, N + extra, a_max, j_max, v_max, margin, period, ag,
                   (N + extra) * period, min(max_iter, GRID_MAX_ITER), *bud)
        attempts.append(res.attempt)
        if res.ok:
            break
    return Outcome(res.accel, period, res.ok, res.attempt.status, attempts)
