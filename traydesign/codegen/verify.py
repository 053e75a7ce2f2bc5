"""Cross-checks of the compiled step against the Python (CasADi) evaluation, and the recorded log.

* :func:`random_cases`: random valid measurements and states (every phase of the estimator).
* :func:`compare`: compiled vs Python on those cases, max abs error of every output.
* :func:`nominal_closed_loop`: the paper's nominal scenario with a step in the loop (trapezoid
  profile along +x, wait, then the step at the base rate), optionally with a motion-capture
  dropout; it gives the log that ``input_log.csv`` records.
* :func:`replay`: the Python step over a log (what the C example does).
* :func:`record_log`: the closed-loop log of a folder and the Python commands on it.
"""

from __future__ import annotations

import math

import numpy as np

from ..controllers.base import Observation, Schedule, Trapezoid
from ..params import TraySystem
from ..engine import SimResult, run
from ..sim import Plant
from . import step as stepmod
from .binding import PythonStep, StepController
from .emit import RecordedLog


#: daqp iterations a random case may need (the extreme ones need 160-400 from an unrelated
#: working set): a law with an iteration budget sees each random case this many iterations'
#: worth of calls in a row (:func:`repeats_for`)
CASE_ITERATIONS = 400
#: dropout recorded in the example log: tray position reads NaN for these times (s)
LOG_DROPOUT = (9.0, 9.2)
#: planned controllers: a second dropout while the plan plays (s)
PLAN_DROPOUT = (0.8, 0.9)


def repeats_for(spec: stepmod.StepSpec) -> int:
    """Consecutive calls per random case for ``spec``: 1, or for a law whose QP solve has an
    iteration budget enough calls for a solve from an unrelated working set to finish (the
    budget stops it, the next call on the same input continues it), so the cases verify the
    QP's answers and not only the fallback."""
    budget = (spec.law.parameters or {}).get("iter_budget") if spec.law.solver else None
    return 1 if not budget else int(math.ceil(CASE_ITERATIONS / budget))


def distinct_cases(n: int, repeats: int) -> int:
    """Distinct random cases among ``n`` rows when each is held for ``repeats`` calls."""
    return -(-int(n) // int(repeats))


def random_cases(spec: stepmod.StepSpec, n: int, seed: int = 0, repeats: int = 1) -> dict[str, np.ndarray]:
    """``n`` random valid inputs and states: arrays ``r_tray`` (n, 3), ``r_pivot`` (n, 3),
    ``yaw`` (n,), ``dt`` (n,), ``state`` (n, nx); with ``repeats`` > 1 each distinct case
    ``repeats`` times in a row (``ceil(n / repeats)`` distinct cases, ``n`` rows).

    Pivots within 5 m of the origin, trays 0.1-0.6 m below them tilted up to 0.5 rad, dt in
    [0.005, 0.2] s, yaw in [-pi, pi]; states with random phase 0/1/2, set or unset target,
    velocity estimates up to 2 m/s, integrals up to the clamp (and 20 % beyond, to exercise
    it), commands up to 1.2 v_max (clamped on entry), small gaps; a planned controller's
    plan not started, anywhere in it, or over (some skipped); a Kalman estimator's state near the
    tray's offset from the pivot (rest offsets ~1 cm, rates up to 2 m/s), its pivot history
    within a few cm of the pivot and accelerations up to 2 m/s^2, and the previous command near
    the current one.
    """
    if int(repeats) != repeats or repeats < 1:
        raise ValueError(f"repeats must be a positive integer, got {repeats}")
    if repeats > 1:
        cases = random_cases(spec, distinct_cases(n, repeats), seed)
        return {k: np.repeat(v, int(repeats), axis=0)[:n] for k, v in cases.items()}
    rng = np.random.default_rng(seed)
    o = spec.options
    rp = rng.uniform(-5, 5, (n, 3))
    length = rng.uniform(0.1, 0.6, n)
    tilt, az = rng.uniform(0, 0.5, n), rng.uniform(-math.pi, math.pi, n)
    dirn = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)], axis=1)
    rt = rp + length[:, None] * dirn
    yaw = rng.uniform(-math.pi, math.pi, n)
    dt = rng.uniform(0.005, 0.2, n)
    S = np.zeros((n, spec.nx))

    def put(name, val):
        off, size = spec.layout[name]
        S[:, off:off + size] = np.asarray(val).reshape(n, size)

    put("phase", rng.integers(0, 3, n))
    put("target_set", rng.integers(0, 2, n))
    put("target", rp[:, :2] + rng.normal(0, 0.2, (n, 2)))
    # the previous positions: a small motion back in time
    put("r_tray_prev", rt - rng.normal(0, 0.05, (n, 3)))
    put("r_pivot_prev", rp - rng.normal(0, 0.03, (n, 3)))
    put("v_tray_hat", rng.normal(0, 0.7, (n, 3)).clip(-2, 2))
    put("v_pivot_hat", rng.normal(0, 0.4, (n, 3)).clip(-2, 2))
    put("gamma", rng.uniform(-1.2, 1.2, (n, 2)) * o.gamma_max)
    put("v_cmd", rng.uniform(-1.2, 1.2, (n, 2)) * o.v_max / math.sqrt(2))
    put("t_gap", np.where(rng.random(n) < 0.2, rng.uniform(0, 0.5, n), 0.0))
    put("yaw_prev", rng.uniform(-math.pi, math.pi, n))
    if "plan_time" in spec.layout:  # not started (20 %), playing (60 %) or over (20 %, 1 in 4 skipped)
        T = spec.plan.duration
        kind = rng.random(n)
        ang = rng.uniform(-math.pi, math.pi, n)
        unit = np.stack([np.cos(ang), np.sin(ang)], axis=1)
        t_plan = np.where(kind < 0.2, 0.0, np.where(kind < 0.8, rng.uniform(0.0, T, n), T))
        none = (kind < 0.2) | (kind > 0.95)
        put("plan_time", np.where((kind >= 0.2) & (kind < 0.8) & (t_plan == 0.0), T / 2, t_plan))
        put("plan_dir", np.where(none[:, None], 0.0, unit))
    if "kalman" in spec.layout:  # swing offsets and rates as the tray hangs, small rest offsets
        lat = spec.options.kalman.latency  # and the pivot's recent positions and accelerations
        d = rt[:, :2] - rp[:, :2]
        b = rng.normal(0, 0.01, (n, 2))
        hist = [rp[:, :2] - rng.normal(0, 0.03, (n, 2)) for _ in range(lat)]
        hist += [rng.normal(0, 0.5, (n, 2)).clip(-2, 2) for _ in range(lat)]
        put("kalman", np.hstack([d - b + rng.normal(0, 0.005, (n, 2)), rng.normal(0, 0.5, (n, 2)).clip(-2, 2), b,
                                 *hist]))
        put("v_ref", S[:, spec.layout["v_cmd"][0]:spec.layout["v_cmd"][0] + 2] + rng.normal(0, 0.04, (n, 2)))
    nz = spec.layout["z"][1]
    if nz:
        put("z", np.tile(np.asarray(spec.law.z0, float), (n, 1)) + rng.normal(0, 0.01, (n, nz)))
    return {"r_tray": rt, "r_pivot": rp, "yaw": yaw, "dt": dt, "state": S}


def compare(compiled, spec: stepmod.StepSpec, cases: dict[str, np.ndarray], raw: bool = False) -> dict:
    """Max abs difference of each output, compiled (API, or the raw generated function if
    ``raw``) vs the Python evaluation (vectorized with ``Function.map``).  Both start from
    their init (a solver-based law's QP workspaces set up fresh) and see the cases in the same
    order, so hot starts follow the same path."""
    python = PythonStep(spec)
    python.init()
    compiled.init()
    py = python.step_many(cases["r_tray"], cases["r_pivot"], cases["yaw"], cases["dt"], cases["state"])
    call = compiled.step_raw if raw else compiled.step
    n = len(cases["dt"])
    c = [np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, spec.nx)), np.zeros(n, dtype=int)]
    for i in range(n):
        out = call(cases["r_tray"][i], cases["r_pivot"][i], cases["yaw"][i], cases["dt"][i], cases["state"][i])
        for k in range(4):
            c[k][i] = out[k]
    errs = {name: float(np.max(np.abs(a - b))) for name, a, b in
            zip(("v_world", "v_base", "state_next"), c[:3], py[:3])}
    errs["status_mismatches"] = int(np.sum(c[3] != py[3]))
    errs["max_abs_err"] = max(errs["v_world"], errs["v_base"], errs["state_next"])
    errs["n"] = n
    errs["status_counts"] = {int(k): int(v) for k, v in zip(*np.unique(py[3], return_counts=True))}
    return errs


class Dropout:
    """Motion-capture dropout: ``r_tray`` reads NaN for steps with ``t0 <= t < t1``."""

    def __init__(self, t0: float, t1: float):
        self.t0, self.t1 = t0, t1

    def __call__(self, t: float, obs: Observation):
        rt = np.asarray(obs.r_tray_world, float).copy()
        if self.t0 - 1e-9 <= t < self.t1 - 1e-9:
            rt[:] = np.nan
        return rt, np.asarray(obs.r_pivot_world, float)


def nominal_closed_loop(system: TraySystem, evaluator, duration: float = 12.0, dt: float = 0.01,
                        accel: float = 1.0, t_acc: float = 2.0, t_cruise: float = 2.0, wait: float = 2.0,
                        yaw: float = 0.0, dropout: tuple[float, float] | None = None,
                        plant: Plant | None = None) -> tuple[SimResult, StepController]:
    """The paper's nominal run with ``evaluator`` (Python or compiled step) in the loop.

    Trapezoid along +x (``accel``, ``t_acc``, ``t_cruise``), ``wait`` s, then the step every
    base period inside :class:`StepController`.  Returns the result and the controller (its
    ``log`` holds the step inputs/outputs).
    """
    prof = Trapezoid(accel, t_acc, t_cruise)
    t_stab = prof.duration + wait
    ctrl = StepController(evaluator, yaw=yaw,
                          measure=None if dropout is None else Dropout(*dropout))
    sched = Schedule([(0.0, prof), (t_stab, ctrl)])
    res = run(Plant(system) if plant is None else plant, sched, duration, dt,
              target_world=np.array([prof.distance, 0.0, 0.0]), meta={"t_stabilize": t_stab})
    return res, ctrl


def planned_closed_loop(system: TraySystem, evaluator, distance: float, duration: float = 12.0, dt: float = 0.01,
                        yaw: float = 0.0, dropout: tuple[float, float] | None = None,
                        plan_dropout: tuple[float, float] | None = None,
                        plant: Plant | None = None) -> tuple[SimResult, StepController]:
    """A planned controller's task: the step in the loop from ``t = 0`` with the target
    ``distance`` m along +x (it plays its planned move, then its law).  ``dropout`` and
    ``plan_dropout``: motion-capture dropouts (s), e.g. one during the plan.  Returns the
    result and the controller, as :func:`nominal_closed_loop`."""
    target = np.array([distance, 0.0, 0.0])
    drops = [Dropout(*d) for d in (dropout, plan_dropout) if d is not None]

    def measure(t, obs):
        for d in drops:
            rt, rp = d(t, obs)
            if np.isnan(rt).any():
                return rt, rp
        return rt, rp

    ctrl = StepController(evaluator, yaw=yaw, target_world=target, measure=measure if drops else None)
    res = run(Plant(system) if plant is None else plant, ctrl, duration, dt, target_world=target,
              meta={"t_stabilize": 0.0})
    return res, ctrl


def log_array(ctrl: StepController) -> np.ndarray:
    """The controller's step inputs as a log (N, 9): t, r_tray, r_pivot, yaw, dt."""
    return np.array([[e["t"], *e["r_tray"], *e["r_pivot"], e["yaw"], e["dt"]] for e in ctrl.log])


def replay(evaluator, log: np.ndarray, target_xy=None, v0_xy=None):
    """Run ``evaluator`` over a log from a fresh init (as the C example does):
    ``(v_world (N, 3), v_base (N, 3), status (N,), states (N, nx))``."""
    state = evaluator.init(target_xy, v0_xy)
    n = len(log)
    vw, vb, st = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, dtype=int)
    states = np.zeros((n, len(state)))
    for i, row in enumerate(np.asarray(log, float)):
        vw[i], vb[i], state, st[i] = evaluator.step(row[1:4], row[4:7], row[7], row[8], state)
        states[i] = state
    return vw, vb, st, states


def record_log(spec: stepmod.StepSpec, system: TraySystem, duration: float = 12.0,
               dropout: tuple[float, float] = LOG_DROPOUT,
               plan_dropout: tuple[float, float] = PLAN_DROPOUT) -> RecordedLog:
    """The log a generated folder replays: the Python step in the nominal closed loop
    (:func:`nominal_closed_loop`; a planned controller: its task from rest,
    :func:`planned_closed_loop`, with a second dropout ``plan_dropout`` during the plan) over
    ``duration`` s with a motion-capture ``dropout`` (s), and the Python step's commands
    replayed over it from init."""
    py = PythonStep(spec)
    if spec.plan is None:
        _, ctrl = nominal_closed_loop(system, py, duration=duration, dropout=dropout)
        target = None
    else:
        _, ctrl = planned_closed_loop(system, py, spec.plan.distance, duration=duration, dropout=dropout,
                                      plan_dropout=plan_dropout)
        target = ctrl.target
    log = log_array(ctrl)
    vw, vb, st, _ = replay(py, log, target)
    return RecordedLog(log, target, vw, vb, st)
