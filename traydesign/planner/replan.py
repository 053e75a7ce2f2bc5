"""Shrinking-horizon re-planning: the rest of a planned move solved again from a measured state.

A planned move (:func:`traydesign.planner.bounds.planned_transport` or the friction-constrained
planner's grid plan) is ``N`` intervals of ``period`` s along +x (world).  During the move,
:meth:`ShrinkingHorizon.solve` re-solves intervals ``j .. N - 1`` from the state at node ``j``
(measured, or predicted from a measurement): the input closest to the current plan (least squared
change of each interval's acceleration) under the same acceleration, speed and jerk bounds that
brings the pivot to the target and the tray to rest in the plane of the move at the same end time
``N period``.  So the re-plan of an undisturbed plan is that plan, whichever planner made it, and a
re-plan changes the plan only as much as the state asks.  The model is the spherical pendulum of
the believed length (:func:`traydesign.models.spherical`, paper Sec. IV, driven along the move):
the measurement closes the loop the plan left open, so a disturbance during the move is corrected
while there is time.  The re-plan has no friction rows: a friction-constrained plan keeps its
margin only as far as the change is small (the scoreboard's runs measure it).

The NLP is built once per plan (one interval's RK4 of the model as a ``casadi.Function``, mapped
over the ``N`` intervals; IPOPT with exact derivatives; 1-2 s of CPU here for the paper's 1 m
move), the current plan its parameter; a re-plan at ``j`` is one solve of it with the inputs of
the elapsed intervals and the state at node ``j`` fixed by their bounds and the elapsed intervals'
dynamics and jerk rows switched off by theirs.  The solve's deadline is a number of IPOPT
iterations (:attr:`ReplanSettings.max_iter`: deterministic, so a study gives the same numbers on
any machine) and optionally CPU seconds (:attr:`ReplanSettings.deadline_s`, for a real loop); a
solve that misses it, or fails, leaves the current plan in force (the caller keeps it).

Frames: positions along world +x (m); the pendulum direction ``delta`` (unit vector from the
pivot to the centre of mass) and its rate in the world frame (z up).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..models import rk4_step, spherical
from ..threads import casadi_single_threaded

SUBSTEPS = 3  #: RK4 steps per interval (as the minimum-time grid plan)
OK_STATUSES = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class ReplanSettings:
    """How often and how long the rest of a move is re-planned.

    ``every``: control periods between re-plans (the first at ``every``); ``max_iter``: IPOPT
    iterations a re-plan may take (its deadline; past it the current plan stays); ``deadline_s``:
    CPU seconds a re-plan may take besides (``None``: only the iteration cap; set it for a real
    loop, where a late plan is worse than none); ``min_remaining``: no re-plan with fewer intervals
    left (the stabilizer takes over at arrival anyway)."""

    every: int = 5
    max_iter: int = 40
    deadline_s: float | None = None
    min_remaining: int = 5

    def __post_init__(self):
        for name in ("every", "max_iter", "min_remaining"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 10_000:
                raise ValueError(f"{name} must be an integer in 1..10000, got {v!r}")
        d = self.deadline_s
        if d is not None and not (isinstance(d, (int, float)) and math.isfinite(d) and d > 0):
            raise ValueError(f"deadline_s must be a positive number of seconds, got {d!r}")

    def as_dict(self) -> dict:
        return {"every": self.every, "max_iter": self.max_iter, "deadline_s": self.deadline_s,
                "min_remaining": self.min_remaining}


@dataclass(frozen=True)
class SwingState:
    """A measured state: pivot position ``p`` (m) and speed ``v`` (m/s) along +x (world), the unit
    direction ``delta`` (3,) from the pivot to the centre of mass and its rate ``delta_dot`` (3,
    1/s), world frame."""

    p: float
    v: float
    delta: tuple[float, float, float]
    delta_dot: tuple[float, float, float]

    def vector(self) -> np.ndarray:
        """``[p, v, delta (3), delta_dot (3)]`` (8,): the re-planner's state."""
        return np.array([self.p, self.v, *self.delta, *self.delta_dot], float)

    @staticmethod
    def of(vector) -> "SwingState":
        """The state of an 8-vector of :meth:`vector`'s layout (e.g. one :meth:`ShrinkingHorizon.predict` gives)."""
        v = [float(x) for x in np.asarray(vector, float).ravel()]
        return SwingState(v[0], v[1], (v[2], v[3], v[4]), (v[5], v[6], v[7]))


@dataclass(frozen=True)
class Replan:
    """One re-plan at interval ``at``: the new input for intervals ``at .. N - 1`` (m/s^2 along
    +x; ``None`` if it missed its deadline or failed: the current plan stays), IPOPT's status,
    its iterations and the CPU time it took (s)."""

    at: int
    accel: np.ndarray | None
    status: str
    iterations: int
    cpu_s: float

    @property
    def ok(self) -> bool:
        return self.accel is not None


def interval_fn(length: float, h: float) -> ca.Function:
    """``s_next = F(s, a)``: :data:`SUBSTEPS` RK4 steps over ``h`` s of the spherical pendulum of
    ``length`` m (:func:`traydesign.models.spherical`) driven along x by the pivot acceleration
    ``a`` (m/s^2), on the part of its state a move along x touches: ``s = [p, v, delta (3),
    delta_dot (3)]`` (pivot position and speed along x; the pendulum's direction and its rate)."""
    f15 = spherical(float(length))
    s, a = ca.SX.sym("s", 8), ca.SX.sym("a")
    pick = [3, 9, 6, 7, 8, 12, 13, 14]  # r_x, r_dot_x, delta, delta_dot of the 15-state

    def f(x, u):
        full = ca.vertcat(ca.SX.zeros(3), x[0], 0, 0, x[2:5], x[1], 0, 0, x[5:8])
        return f15(full, ca.vertcat(u, 0, 0))[pick]

    x = s
    for _ in range(SUBSTEPS):
        x = rk4_step(f, x, a, h / SUBSTEPS)
    return ca.Function("replan_interval", [s, a], [x])


class ShrinkingHorizon:
    """The re-planner of one planned move of ``n`` intervals of ``period`` s over ``distance`` m
    (+x) for the pendulum of ``length`` m under ``a_max`` (m/s^2), ``v_max`` (m/s) and ``j_max``
    (m/s^3, or ``None``), within ``settings``.  Built once (1-2 s of CPU for 50-60 intervals);
    each :meth:`solve` is one IPOPT run."""

    def __init__(self, length: float, distance: float, period: float, n: int, a_max: float,
                 v_max: float | None = None, j_max: float | None = None,
                 settings: ReplanSettings = ReplanSettings()):
        for name, val in (("length", length), ("distance", distance), ("period", period), ("a_max", a_max)):
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be positive, got {val!r}")
        if isinstance(n, bool) or int(n) != n or not 2 <= n <= 2000:
            raise ValueError(f"n must be an integer in 2..2000, got {n!r}")
        self.length, self.distance, self.period, self.n = float(length), float(distance), float(period), int(n)
        self.settings = settings
        n = self.n
        self._step = interval_fn(self.length, self.period)
        F = self._step.map(n)
        X = ca.SX.sym("X", 8, n + 1)
        U = ca.SX.sym("U", 1, n)
        U_plan = ca.SX.sym("U_plan", 1, n)  # the current plan: the NLP's parameter
        dU = ca.horzcat(U[:, :1], ca.diff(U, 1, 1), -U[:, -1:])  # from rest, increments, to rest
        g = [ca.vec(X[:, 1:] - F(X[:, :-1], U))]
        self._jerk = j_max is not None
        if self._jerk:
            g.append(ca.vec(dU))
        x = ca.vertcat(ca.vec(X), ca.vec(U))
        nlp = {"x": x, "p": ca.vec(U_plan), "f": ca.sumsqr(U - U_plan), "g": ca.vertcat(*g)}
        opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-8,
                "ipopt.constr_viol_tol": 1e-8, "ipopt.max_iter": settings.max_iter, "show_eval_warnings": False}
        if settings.deadline_s is not None:
            opts["ipopt.max_cpu_time"] = float(settings.deadline_s)
        casadi_single_threaded()
        self.solver = ca.nlpsol("replan", "ipopt", nlp, opts)
        self.n_x, self.n_g = x.shape[0], nlp["g"].shape[0]
        inf = np.inf
        lbx, ubx = np.full(self.n_x, -inf), np.full(self.n_x, inf)
        Xi = np.arange(8 * (n + 1)).reshape(n + 1, 8)  # column-major vec: node k's state at 8 k .. 8 k + 7
        Ui = 8 * (n + 1) + np.arange(n)
        lbx[Ui], ubx[Ui] = -a_max, a_max
        if v_max is not None:
            lbx[Xi[:, 1]], ubx[Xi[:, 1]] = -v_max, v_max
        # on arrival: the pivot at the target and still, the tray hanging still in the plane of the move
        last = Xi[-1]
        lbx[last[[0, 1, 2, 5]]] = ubx[last[[0, 1, 2, 5]]] = [self.distance, 0.0, 0.0, 0.0]
        lbg, ubg = np.zeros(self.n_g), np.zeros(self.n_g)
        if self._jerk:
            lim = j_max * self.period
            lbg[8 * n:], ubg[8 * n:] = -lim, lim
        self._Xi, self._Ui, self._bounds = Xi, Ui, (lbx, ubx, lbg, ubg)

    def predict(self, state: SwingState, accel: np.ndarray) -> np.ndarray:
        """The states (len(accel) + 1, 8) the model predicts from ``state`` under ``accel``."""
        xs = [state.vector()]
        for a in np.asarray(accel, float):
            xs.append(np.asarray(self._step(xs[-1], a)).ravel())
        return np.array(xs)

    def solve(self, at: int, state: SwingState, accel: np.ndarray, warm: bool = True) -> Replan:
        """Re-plan intervals ``at .. n - 1`` from ``state`` (the state at node ``at``, measured or
        predicted) given the current plan ``accel`` (n,; the part before ``at`` is what is played),
        as close to it as the state allows; warm-started from it (its rest and the states it
        predicts from ``state``); ``warm=False`` starts from a zero input and the state held (a
        cold start, to compare)."""
        n = self.n
        if isinstance(at, bool) or int(at) != at or not 1 <= at < n:
            raise ValueError(f"at must be an interval in 1..{n - 1}, got {at!r}")
        accel = np.asarray(accel, float)
        if accel.shape != (n,):
            raise ValueError(f"accel must have {n} values, got shape {accel.shape}")
        lbx, ubx, lbg, ubg = (b.copy() for b in self._bounds)
        Xi, Ui = self._Xi, self._Ui
        guess = np.zeros(self.n_x)
        tail = self.predict(state, accel[at:]) if warm else np.tile(state.vector(), (n - at + 1, 1))
        guess[Xi[at:].ravel()] = tail.ravel()
        guess[Xi[:at].ravel()] = np.tile(tail[0], at)  # unused: fixed below, rows switched off
        guess[Ui] = accel if warm else np.concatenate([accel[:at], np.zeros(n - at)])
        fixed = np.concatenate([Xi[:at + 1].ravel(), Ui[:at]])
        lbx[fixed] = ubx[fixed] = guess[fixed]
        lbg[:8 * at], ubg[:8 * at] = -np.inf, np.inf  # the elapsed intervals' dynamics
        if self._jerk:
            lbg[8 * n:8 * n + at], ubg[8 * n:8 * n + at] = -np.inf, np.inf  # their input increments
        c0 = time.process_time()
        out = self.solver(x0=np.clip(guess, lbx, ubx), p=accel, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
        cpu = time.process_time() - c0
        stats = self.solver.stats()
        status = str(stats.get("return_status", ""))
        iters = int(stats.get("iter_count", -1))
        if status not in OK_STATUSES:
            return Replan(at, None, status, iters, cpu)
        x = np.asarray(out["x"]).ravel()
        return Replan(at, x[Ui[at:]].copy(), status, iters, cpu)
