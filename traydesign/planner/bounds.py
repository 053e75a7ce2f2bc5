"""Physical limits by optimal control (CasADi + IPOPT): what no controller can beat.

* :func:`min_time_transport` -- rest-to-rest pivot move over a distance with the tray at rest
  on arrival, ``||u|| <= a_max`` and ``||r_dot|| <= v_max``, on the nonlinear spherical
  pendulum (:func:`traydesign.models.spherical`).
* :func:`min_time_damping` -- from a swing state to rest at the target.
* :func:`worst_case_pumping` -- the input with ``||u|| <= a`` that makes the object slip
  soonest, on the 3D rigid-body pendulum, using the total-force friction cone of the object
  (:func:`friction_surrogate`) as a smooth stand-in for the SOCP margin ``s*``.

All OCPs are direct multiple shooting: ``n`` intervals of equal length ``T / n`` with the
input constant on each (the 25 Hz base is piecewise constant too) and ``substeps`` RK4 steps
per interval; the final time ``T`` is a decision variable.  Planar motion of a compound
pendulum about its pivot is exactly that of a point pendulum of length ``I / (m l_c)``
(:func:`equivalent_length`), so the spherical model with that length gives the bound with the
true parameters.

Frames: world, z up; the transport is along ``direction`` (default +x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from ..models import DELTA_HANGING, contact_demand, pendulum3d, rk4_step, spherical
from ..params import GRAVITY, TraySystem
from ..threads import casadi_single_threaded


@dataclass(frozen=True)
class OCPResult:
    """One optimal-control solution.

    ``T`` (s) the optimal final time; ``t`` (n+1,) node times; ``x`` (n+1, nx) states at the
    nodes; ``u`` (n, 3) world-frame input on each interval (m/s^2); ``success`` and
    ``status`` from IPOPT; ``info`` extra numbers (e.g. the constraint violation).
    """

    T: float
    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    success: bool
    status: str
    info: dict[str, Any] = field(default_factory=dict)

    def u_at(self, t: float, hold: bool = False) -> np.ndarray:
        """Input (3,) at time ``t`` (s): piecewise constant on ``[0, T)``; after ``T`` zero, or
        the last interval's input if ``hold``."""
        if t < 0 or (t >= self.T and not hold):
            return np.zeros(3)
        k = min(int(t / (self.T / len(self.u))), len(self.u) - 1)
        return self.u[k]


def equivalent_length(system: TraySystem, direction=(1.0, 0.0, 0.0)) -> float:
    """Length (m) of the point pendulum with the same planar swing as ``system``.

    For a swing driven along horizontal ``direction`` the rotation axis is ``z x direction``;
    ``l_eq = I_axis / (m |c|)`` with the combined inertia about that axis through the pivot.
    """
    body = system.combined_body
    d = np.asarray(direction, float)
    axis = np.cross([0.0, 0.0, 1.0], d / np.linalg.norm(d))
    return float(axis @ body.inertia_pivot @ axis / (body.mass * np.linalg.norm(body.c)))


def _ipopt_opts(max_iter: int, hessian: str = "exact") -> dict:
    # show_eval_warnings off: a failed solve is reported once, not as one CasADi warning per NaN iterate
    return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "show_eval_warnings": False, "ipopt.hessian_approximation": hessian,
            "ipopt.tol": 1e-9, "ipopt.constr_viol_tol": 1e-9}


def _solve(opti: ca.Opti, max_iter: int, hessian: str = "exact"):
    """Solve with IPOPT (``hessian``: ``"exact"`` or ``"limited-memory"``); on failure keep the
    last iterate (``opti.debug``) and report it."""
    casadi_single_threaded()
    opti.solver("ipopt", _ipopt_opts(max_iter, hessian))
    try:
        sol, ok = opti.solve(), True
    except RuntimeError:
        sol, ok = opti.debug, False
    stats = opti.stats()
    return sol, ok and bool(stats.get("success", False)), stats


def _rk4(f: ca.Function, nx: int, substeps: int) -> ca.Function:
    """``x_next = rk4(x, u, h)``: ``substeps`` RK4 steps of ``f`` over ``h`` with constant ``u``."""
    x, u, h = ca.SX.sym("x", nx), ca.SX.sym("u", 3), ca.SX.sym("h")
    dt = h / substeps
    xk = x
    for _ in range(substeps):
        xk = rk4_step(f, xk, u, dt)
    return ca.Function("rk4", [x, u, h], [xk], ["x", "u", "h"], ["x_next"])


def spherical_state(r=(0.0, 0.0, 0.0), delta=DELTA_HANGING, r_dot=(0.0, 0.0, 0.0),
                    delta_dot=(0.0, 0.0, 0.0)) -> np.ndarray:
    """Full 15-state ``[gamma, r, delta, r_dot, delta_dot]`` of the spherical model (gamma = 0)."""
    d = np.asarray(delta, float)
    return np.concatenate([np.zeros(3), np.asarray(r, float), d / np.linalg.norm(d), np.asarray(r_dot, float),
                           np.asarray(delta_dot, float)])


def simulate_spherical(length: float, x0: np.ndarray, u: np.ndarray, h: float, substeps: int = 4) -> np.ndarray:
    """Nodes (n+1, 15) of the spherical model under piecewise-constant ``u`` (n, 3) of step ``h``."""
    step = _rk4(spherical(length), 15, substeps)
    xs = [np.asarray(x0, float)]
    for uk in np.asarray(u, float):
        xs.append(np.asarray(step(xs[-1], uk, h)).ravel())
    return np.array(xs)


def _min_time_rest(length: float, x0: np.ndarray, r_target: np.ndarray, a_max: float, v_max: float,
                   n: int, substeps: int, T_guess: float, u_guess: np.ndarray | None, max_iter: int,
                   j_max: float | None = None, h: float | None = None,
                   x_guess: np.ndarray | None = None, hessian: str = "exact") -> OCPResult:
    """Rest-to-rest OCP.  ``T`` free (minimized) unless the interval ``h`` (s) is fixed, in which
    case ``T = n h`` and the input's squared increments are minimized instead (the smoothest
    feasible move on that grid).  ``j_max`` (m/s^3): the input changes by at most ``j_max``
    times the interval length between intervals, and from/to zero at the start/end (the mean
    jerk of a piecewise-constant input, as a ruckig move's is bounded).  ``hessian``: IPOPT's
    ``"exact"`` Hessian or its ``"limited-memory"`` (L-BFGS) approximation."""
    for name, val in (("length", length), ("a_max", a_max), ("v_max", v_max), ("T_guess", T_guess)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive, got {val}")
    if int(n) != n or n < 4:
        raise ValueError(f"n must be an integer >= 4, got {n}")
    step = _rk4(spherical(length), 15, substeps).map(n)
    opti = ca.Opti()
    X = opti.variable(15, n + 1)
    U = opti.variable(2, n)
    T = opti.variable() if h is None else n * h
    U3 = ca.vertcat(U, ca.DM.zeros(1, n))
    dU = ca.horzcat(U[:, :1], ca.diff(U, 1, 1), -U[:, -1:])
    opti.minimize(T if h is None else ca.sumsqr(dU))
    opti.subject_to(X[:, 1:] == step(X[:, :-1], U3, T / n))
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(ca.sum1(U**2) <= a_max**2)
    opti.subject_to(ca.sum1(X[9:11, :]**2) <= v_max**2)
    if j_max is not None:
        opti.subject_to(ca.sum1(dU**2) <= (j_max * T / n)**2)
    # rest on arrival: pivot at the target, tray hanging still below it (gamma free)
    xf = X[:, -1]
    opti.subject_to(xf[3:5] == r_target[:2])
    opti.subject_to(xf[6:8] == 0)
    opti.subject_to(xf[9:11] == 0)
    opti.subject_to(xf[12:14] == 0)
    if h is None:
        opti.subject_to(opti.bounded(0.1 * T_guess, T, 10 * T_guess))
        opti.set_initial(T, T_guess)
    # initial guess: given states, else a simulated (feasible, not at rest) input
    if u_guess is None:
        u_guess = np.zeros((n, 3))
    xg = simulate_spherical(length, x0, u_guess, T_guess / n, substeps) if x_guess is None else x_guess
    opti.set_initial(X, np.asarray(xg).T)
    opti.set_initial(U, np.asarray(u_guess)[:, :2].T)
    sol, ok, stats = _solve(opti, max_iter, hessian)
    Tn = float(sol.value(T)) if h is None else n * h
    x = np.asarray(sol.value(X)).T
    u = np.column_stack([np.asarray(sol.value(U)).T, np.zeros(n)])
    viol = _violation(length, x0, x, u, Tn / n, substeps, r_target, a_max, v_max, j_max)
    return OCPResult(Tn, np.linspace(0, Tn, n + 1), x, u, ok,
                     str(stats.get("return_status", "")), {"iterations": int(stats.get("iter_count", -1)),
                                                           "max_violation": viol, "n": n, "length": length})


def _violation(length, x0, x, u, h, substeps, r_target, a_max, v_max, j_max=None) -> float:
    """Largest constraint violation of a solution re-simulated from ``x0`` (input bound, speed
    bound, jerk bound if ``j_max``, terminal rest) -- independent of the NLP's own residual."""
    xs = simulate_spherical(length, x0, u, h, substeps)
    worst = max(0.0, float(np.max(np.linalg.norm(u[:, :2], axis=1)) - a_max),
                float(np.max(np.linalg.norm(xs[:, 9:11], axis=1)) - v_max))
    if j_max is not None:
        du = np.diff(np.vstack([np.zeros(2), u[:, :2], np.zeros(2)]), axis=0)
        worst = max(worst, float(np.max(np.linalg.norm(du, axis=1)) - j_max * h))
    xf = xs[-1]
    term = np.concatenate([xf[3:5] - r_target[:2], xf[6:8], xf[9:11], xf[12:14]])
    return max(worst, float(np.max(np.abs(term))))


def bang_bang_guess(distance: float, a_max: float, v_max: float, period: float, n: int,
                    T: float) -> np.ndarray:
    """A ZV-shaped trapezoid (n, 3) on the grid ``T / n``: the initial guess for the transport OCP."""
    t = (np.arange(n) + 0.5) * T / n
    v_peak = min(v_max, math.sqrt(distance * a_max))
    t_acc = v_peak / a_max
    t_cruise = max(0.0, distance / v_peak - t_acc)

    def trap(tt):
        return np.where(tt < 0, 0.0, np.where(tt < t_acc, a_max, np.where(
            tt < t_acc + t_cruise, 0.0, np.where(tt < 2 * t_acc + t_cruise, -a_max, 0.0))))

    ux = 0.5 * trap(t) + 0.5 * trap(t - period / 2)
    return np.column_stack([ux, np.zeros(n), np.zeros(n)])


def min_time_transport(length: float, distance: float, a_max: float = 1.0, v_max: float = 1.0,
                       delta0=DELTA_HANGING, delta_dot0=(0.0, 0.0, 0.0), n: int = 120, substeps: int = 3,
                       max_iter: int = 3000, hessian: str = "exact") -> OCPResult:
    """Minimum-time rest-to-rest transport of the pivot by ``distance`` (m) along +x.

    Starts at the origin with zero pivot velocity and the tray direction ``delta0`` /
    ``delta_dot0`` (a swing, if not hanging); ends with the pivot at ``(distance, 0)``, zero
    pivot velocity and the tray hanging still.  ``length``: pendulum length (m), e.g.
    :func:`equivalent_length` of the true system.  Returns the :class:`OCPResult`; the
    spherical 15-state in ``x``.

    ``hessian="limited-memory"`` (L-BFGS) finds the same ``T`` (to 1e-8 s at n = 120) 3-4x faster:
    the exact Hessian of the mapped RK4 costs ~16 ms an iteration, L-BFGS iterations ~5 ms and
    fewer of them.  The input is not unique at the optimum (the bang-bang move has flat
    directions), so where the input itself seeds another problem the exact one stays the default.
    """
    for name, val in (("distance", distance), ("length", length), ("a_max", a_max), ("v_max", v_max)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive, got {val}")
    x0 = spherical_state(delta=delta0, delta_dot=delta_dot0)
    period = 2 * math.pi * math.sqrt(length / GRAVITY)
    v_peak = min(v_max, math.sqrt(distance * a_max))
    T0 = distance / v_peak + v_peak / a_max + period / 2
    T0 *= 1.05
    return _min_time_rest(length, x0, np.array([distance, 0.0, 0.0]), a_max, v_max, n, substeps, T0,
                          bang_bang_guess(distance, a_max, v_max, period, n, T0), max_iter, hessian=hessian)


#: IPOPT iterations allowed to a grid attempt of :func:`planned_transport` that is not the last:
#: a feasible grid solved in 15-24 iterations from the stretched free solution (lengths 0.24-0.36 m,
#: 1 and 3 m, a_max 0.8-1.2), while an infeasible one took 176-750 iterations (up to 23 s) to be
#: declared so; past this the next, longer grid is tried instead
GRID_ATTEMPT_ITER = 40


def planned_transport(length: float, distance: float, period: float, a_max: float = 1.0, v_max: float = 1.0,
                      j_max: float | None = None, n_free: int = 80, substeps: int = 3, max_extra: int = 5,
                      max_iter: int = 3000, delta0=DELTA_HANGING, delta_dot0=(0.0, 0.0, 0.0)) -> OCPResult:
    """The fastest rest-to-rest transport that a base commanded every ``period`` s can play exactly.

    Two solves: the minimum time ``T*`` with a free final time on ``n_free`` intervals (under
    the jerk bound ``j_max`` too, if given), then the input on the control grid itself --
    ``N = ceil(T* / period)`` intervals of exactly ``period`` s -- the smoothest one (least
    squared input increments) that still ends at rest; ``N`` grows by one (at most
    ``max_extra`` times) if that grid problem fails (or is not solved within
    :data:`GRID_ATTEMPT_ITER` iterations, the last attempt excepted).  Same model and constraints as
    :func:`min_time_transport`, from the same start (``delta0``, ``delta_dot0``: the tray's
    direction and its rate, world frame; hanging still by default); ``length`` is the pendulum
    length the plan believes (m).
    Returns the grid solution (``T = N period``); ``info['T_free']`` holds ``T*``.
    """
    for name, val in (("distance", distance), ("length", length), ("period", period), ("a_max", a_max),
                      ("v_max", v_max)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive, got {val}")
    if j_max is not None and not (math.isfinite(j_max) and j_max > 0):
        raise ValueError(f"j_max must be positive, got {j_max}")
    # the free-time solves give T* and a seed; the grid problem's own optimum fixes the input
    free = min_time_transport(length, distance, a_max, v_max, delta0, delta_dot0, n=n_free, substeps=substeps,
                              max_iter=max_iter, hessian="limited-memory")
    x0, target = spherical_state(delta=delta0, delta_dot=delta_dot0), np.array([distance, 0.0, 0.0])
    if j_max is not None and free.success:  # re-solve with the jerk bound, seeded with the unbounded solution
        free = _min_time_rest(length, x0, target, a_max, v_max, n_free, substeps, free.T * 1.05, free.u, max_iter,
                              j_max=j_max, hessian="limited-memory")
    if not free.success:  # the grid size would come from a failed iterate
        raise ValueError(f"distance: no minimum-time transport over {distance} m ({free.status})")
    n = math.ceil(free.T / period - 1e-6)
    for extra in range(max_extra + 1):
        N = n + extra
        tg = (np.arange(N) + 0.5) * period * free.T / (N * period)  # the free solution, stretched
        ug = free.u[np.minimum((tg / (free.T / len(free.u))).astype(int), len(free.u) - 1)]
        ug = ug * (free.T / (N * period)) ** 2
        iters = max_iter if extra == max_extra else min(max_iter, GRID_ATTEMPT_ITER)
        res = _min_time_rest(length, x0, target, a_max, v_max, N, substeps, N * period, ug, iters,
                             j_max=j_max, h=period)
        if res.success:
            break
    res.info.update(T_free=free.T, free_success=free.success, extra_intervals=extra, period=period, j_max=j_max)
    return res


def min_time_damping(length: float, delta0, delta_dot0=(0.0, 0.0, 0.0), a_max: float = 1.0,
                     v_max: float = 1.0, n: int = 80, substeps: int = 3, max_iter: int = 3000) -> OCPResult:
    """Minimum time (s) from a swing state (pivot at rest at the target, the origin) to rest there."""
    x0 = spherical_state(delta=delta0, delta_dot=delta_dot0)
    period = 2 * math.pi * math.sqrt(length / GRAVITY)
    return _min_time_rest(length, x0, np.zeros(3), a_max, v_max, n, substeps, period, None, max_iter)


# --------------------------------------------------------------------------- worst-case pumping
def friction_surrogate(system: TraySystem, mode: str = "hanging") -> ca.Function:
    """Total-force friction cone of the object: ``mu F_z - ||F_xy||`` (N), smooth enough for IPOPT.

    ``F`` is the force part of the wrench the tray must apply to the object (body frame) from
    :func:`traydesign.models.contact_demand`.  Every contact's relaxed cone being satisfied
    implies this one (sum the cones), so it is an optimistic stand-in for ``n_c s*``; where
    the normal forces stay balanced the two change sign together.
    Inputs ``C``, ``omega``, ``v``, ``u`` as in ``contact_demand``; output ``margin``.
    """
    fn = contact_demand(system.tray_body, system.object_body, rigidly_held=(mode == "static"))
    C, w, v, u = ca.SX.sym("C", 3, 3), ca.SX.sym("omega", 3), ca.SX.sym("v", 3), ca.SX.sym("u", 3)
    F = fn(C, w, v, u)[2][3:6]
    margin = system.mu * F[2] - ca.sqrt(F[0]**2 + F[1]**2 + 1e-12)
    return ca.Function("friction_surrogate", [C, w, v, u], [margin], ["C", "omega", "v", "u"], ["margin"])


def _pendulum_state_fn(system: TraySystem) -> ca.Function:
    """Rigid-body pendulum as a flat ODE ``z = [vec(C) (9), omega (3), r_dot (3)]``, ``u`` (3)."""
    f3 = pendulum3d(system.combined_body)
    z, u = ca.SX.sym("z", 15), ca.SX.sym("u", 3)
    C, w, rd = ca.reshape(z[:9], 3, 3), z[9:12], z[12:15]
    w_dot, _ = f3(C, w, C.T @ rd, u)
    C_dot = C @ ca.skew(w)
    return ca.Function("pendulum_flat", [z, u], [ca.vertcat(ca.reshape(C_dot, 9, 1), w_dot, u)], ["z", "u"],
                       ["z_dot"])


def pumping_surrogate_series(system: TraySystem, z: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Surrogate margin (N) at nodes ``z`` (m, 15) with inputs ``u`` (m, 3)."""
    fs = friction_surrogate(system)
    out = []
    for zk, uk in zip(z, u):
        C = zk[:9].reshape(3, 3, order="F")
        out.append(float(fs(C, zk[9:12], C.T @ zk[12:15], uk)))
    return np.array(out)


def simulate_pendulum(system: TraySystem, u: np.ndarray, h: float, substeps: int = 4,
                      z0: np.ndarray | None = None) -> np.ndarray:
    """Nodes (n+1, 15) of the flat rigid-body pendulum under piecewise-constant ``u`` (n, 3)."""
    step = _rk4(_pendulum_state_fn(system), 15, substeps)
    z = np.concatenate([np.eye(3).ravel(order="F"), np.zeros(6)]) if z0 is None else np.asarray(z0, float)
    zs = [z]
    for uk in np.asarray(u, float):
        zs.append(np.asarray(step(zs[-1], uk, h)).ravel())
    return np.array(zs)


def worst_case_pumping(system: TraySystem, a: float = 0.5, u_guess: np.ndarray | None = None,
                       T_guess: float = 4.69, n: int = 160, substeps: int = 2, margin: float = 0.0,
                       max_iter: int = 3000) -> OCPResult:
    """Minimum time from rest until the surrogate friction margin reaches ``-margin`` (N).

    ``||u|| <= a`` horizontally (m/s^2).  The OCP is non-convex (pumping has many local
    optima); ``u_guess`` (n, 3) on the grid ``T_guess / n`` seeds it, e.g. the eq. (11)
    schedule.  The slip condition uses the input of the last interval at the final node.
    ``x`` of the result holds the flat pendulum state ``[vec(C), omega (body), r_dot]``.
    """
    if not (math.isfinite(a) and a > 0):
        raise ValueError(f"a must be positive, got {a}")
    f = _pendulum_state_fn(system)
    step = _rk4(f, 15, substeps).map(n)
    fs = friction_surrogate(system)
    opti = ca.Opti()
    Z = opti.variable(15, n + 1)
    U = opti.variable(2, n)
    T = opti.variable()
    U3 = ca.vertcat(U, ca.DM.zeros(1, n))
    opti.minimize(T)
    z0 = np.concatenate([np.eye(3).ravel(order="F"), np.zeros(6)])
    opti.subject_to(Z[:, 1:] == step(Z[:, :-1], U3, T / n))
    opti.subject_to(Z[:, 0] == z0)
    opti.subject_to(ca.sum1(U**2) <= a**2)
    Cf = ca.reshape(Z[:9, -1], 3, 3)
    opti.subject_to(fs(Cf, Z[9:12, -1], Cf.T @ Z[12:15, -1], U3[:, -1]) <= -margin)
    opti.subject_to(opti.bounded(0.05 * T_guess, T, 3 * T_guess))
    if u_guess is None:
        u_guess = np.zeros((n, 3))
    zg = simulate_pendulum(system, u_guess, T_guess / n, substeps)
    opti.set_initial(Z, zg.T)
    opti.set_initial(U, np.asarray(u_guess)[:, :2].T)
    opti.set_initial(T, T_guess)
    sol, ok, stats = _solve(opti, max_iter)
    Tn = float(sol.value(T))
    z = np.asarray(sol.value(Z)).T
    u = np.column_stack([np.asarray(sol.value(U)).T, np.zeros(n)])
    return OCPResult(Tn, np.linspace(0, Tn, n + 1), z, u, ok,
                     str(stats.get("return_status", "")), {"iterations": int(stats.get("iter_count", -1)), "n": n,
                                                           "a": a, "margin": margin})
