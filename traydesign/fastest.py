"""The fastest rest-to-rest transport that never lets the object slide (CasADi + IPOPT).

Minimum-time pivot move over ``distance`` (m) along a horizontal unit ``direction`` (world
frame) on the model the simulator uses: the combined tray + object 3D rigid-body pendulum
(:func:`traydesign.models.pendulum3d`) with the friction-margin problem of
:mod:`traydesign.contact` written out as constraints at every evaluation point:

* decision variables per model and evaluation point: the contact force of every contact point
  ``f_ci`` (body frame, N) and the rope tensions ``f_aj`` (N);
* equalities: the object's Newton-Euler wrench ``sum_i G(r_ci) f_ci = w_object`` and the rope
  balance ``sum_j f_aj d_aj = f_total`` (:func:`traydesign.models.contact_demand`);
* inequalities: the friction cone with a required margin ``mu f_z - ||f_xy|| >= s_req`` for
  every contact, imposed through the inscribed :data:`FACETS`-sided pyramid with a vertex along
  the move (linear in the forces, so never above the cone's margin, and exact for tangential
  forces along or across the move; IPOPT drifts along the wrench-free internal forces with a
  smoothed norm, and the squared cone degenerates where a contact is unloaded), ``f_aj >= 0``, ``|a| <= a_max``, optional ``|v| <= v_max`` and a jerk bound
  (the input changes by at most ``j_max h`` per interval, from and to zero);
* the tray at rest relative to the pivot at ``T``: every model's combined CoM straight below
  the pivot and its horizontal angular velocity zero, the pivot at the target and stopped.

The input is the pivot acceleration ``a(t) d`` along the straight line (m/s^2), constant on
each of ``n`` intervals of ``h = T / n`` (or of a fixed control ``period``), and the OCP is
direct multiple shooting with RK4.  The friction constraints hold at both ends of every
interval (the state at its start and at its end, with that interval's input): the demand
jumps with the input.

A static tray (rigidly held: the holder supplies any wrench) is the same problem without the
pendulum: the object's cone is then a bound on ``a`` alone and the answer has the closed form
``T = 2 sqrt(D / a_eff)``, ``a_eff = min(a_max, a_friction)`` (no jerk or speed bound),
:func:`static_friction_limit` (bisection on the contact SOCP) gives ``a_friction``.

Robust plans (``robust_offset = R``): one input for the nominal model and the object displaced
by ``R`` in each of ``directions`` horizontal directions (body frame), every model with its own
state (starting from its own hanging equilibrium: an offset object tilts the tray at rest),
contact forces and constraints.  The nominal problem is solved first and seeds the robust one.

Two NLPs solve this (:class:`~traydesign.planner.solve.Solver`): the default block NLP of
:mod:`traydesign.planner` (the forces in the pyramid's generator form, every constraint a
stage-sized SX function with its own derivatives, the grid searched one interval at a time and an
attempt infeasible only on IPOPT's certificate), and the facet NLP below (the pyramid's facet
rows, CasADi's MX derivatives of the whole NLP, a spherical-pendulum seed), kept to compare.

A plan is accepted only after :func:`replay` on the full simulator (:func:`traydesign.sim.simulate`,
``dt = 0.01`` s, the input averaged over each step) keeps ``s* >= 0`` at every step for every
planned model and the tray ends at rest relative to the pivot (< 1 cm/s).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from . import __version__
from .models import contact_demand
from .params import TraySystem, from_dict, to_dict
from .planner.solve import Solver, resample as _resample, solve as solve_blocks
from .planner.model import (DEFAULT_MARGIN, TrayKind, displaced, force_guess as _force_guess,  # noqa: F401
                            geometry as _geometry, hanging_rotation, offset_models, planned_margins, rest_margin,
                            simulate_model as _simulate_model, static_closed_form, static_friction_limit,
                            step_fn as _step_fn, unit as _unit)

TRAYS = tuple(k.value for k in TrayKind)  #: the tray kinds by name (plan files, the API)
REST_SPEED = 0.01  #: m/s, tray CoM speed relative to the pivot that counts as at rest
ACCEPT_DT = 0.01  #: s, simulator step of the acceptance replay
TAIL_S = 1.0  #: s, simulated after arrival to check the tray stays at rest
MAX_DISTANCE = 20.0  #: m, longest accepted move (the problem grows with it)
MAX_NODES = 400  #: largest number of intervals
MAX_ACCEL = 100.0  #: m/s^2, largest accepted a_max (and input of a loaded plan)
MAX_PLAN_S = 600.0  #: s, longest plan a file may hold
MAX_PERIOD = 1.0  #: s, longest control period a plan is put on
MAX_ROBUST_OFFSET = 0.15  #: m
ROBUST_DIRECTIONS = (2, 4, 8)  #: offset models around the nominal one (2: along body x only)
FACETS = 8  #: sides of the inscribed friction pyramid the OCP imposes the cone margin through
GRID_DIRECTIONS = 2  #: the scoreboard's plans: the object displaced along the move (where its offset is)
GRID_STEP = 3  #: intervals added per retry of a robust grid plan
GRID_MAX_ITER = 120  #: IPOPT iterations per grid attempt (feasible ones took 17-83; proving infeasibility up to 400)
FORCE_WEIGHT = 1e-6  #: s/N^2 (or (m/s^2)^2/N^2 on a fixed grid), weight of the mean squared force
STATUSES = ("optimal", "infeasible", "solver_failed", "rejected")


def _constraint_fn(system: TraySystem, tray: str, direction_angle: float = 0.0) -> ca.Function:
    """At one evaluation point: ``(z (12), r_dot (3, world), u (3, world), f, s_req) ->
    (eq, cone, tension)``: the wrench residuals (6 object + 3 rope force rows, N m / N), the
    pyramid rows ``cos(pi/k) (mu f_z - s_req) - n_j . f_xy`` (k n_c, N; facet normals ``n_j``
    at ``direction_angle + pi/k + 2 pi j / k``, body frame) and the tensions (n_a, N)."""
    geom = _geometry(system, tray)
    nc, na = geom.n_c, geom.n_a
    static = tray == "static"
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


# --------------------------------------------------------------------------- the plan
@dataclass
class FastestPlan:
    """One plan: ``accel`` (n,) pivot acceleration along ``direction`` (m/s^2) on intervals of
    ``interval`` s (``T = n interval``), the request it answers, the solver's outcome and, once
    replayed, the simulated check.  ``status``: optimal | infeasible | solver_failed | rejected
    (solved, but the replay on the full simulator let the object slide or the tray swing)."""

    system: TraySystem
    tray: str
    distance: float
    direction: tuple[float, float]
    a_max: float
    j_max: float | None
    v_max: float | None
    margin: float
    robust_offset: float
    offsets: list[tuple[float, float]]
    accel: np.ndarray
    interval: float
    status: str
    message: str = ""
    solve_s: float = math.nan
    iterations: int = 0
    t_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0))
    s_planned: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))  #: (models, 2 n) s* at the plan's states
    checks: list[dict] = field(default_factory=list)  #: per replayed model: offset, s_min, rest speed, swing
    solver: Solver = Solver.BLOCKS
    attempts: list = field(default_factory=list)  #: the IPOPT solves (:class:`traydesign.planner.solve.Attempt`)
    notes: list = field(default_factory=list)  #: grid sizes passed over and why

    @property
    def T(self) -> float:
        return len(self.accel) * self.interval

    @property
    def u_world(self) -> np.ndarray:
        """(n, 3) pivot acceleration, world frame, m/s^2."""
        d = np.array([*self.direction, 0.0])
        return np.outer(self.accel, d)

    @property
    def s_min_planned(self) -> float:
        return float(np.min(self.s_planned)) if self.s_planned.size else math.nan

    @property
    def s_min_simulated(self) -> float:
        return min((c["s_min"] for c in self.checks), default=math.nan)

    @property
    def accepted(self) -> bool:
        return self.status == "optimal" and bool(self.checks) and all(c["ok"] for c in self.checks)

    def summary(self) -> dict[str, Any]:
        """The ``--json`` fields (SI units)."""
        nominal = self.checks[0] if self.checks else {}
        return {"t_min_s": self.T if self.status in ("optimal", "rejected") else None, "tray": self.tray,
                "distance_m": self.distance, "direction": list(self.direction), "a_max": self.a_max,
                "j_max": self.j_max, "v_max": self.v_max, "margin_N": self.margin,
                "robust_offsets_m": [list(o) for o in self.offsets], "s_min_planned": self.s_min_planned,
                "s_min_simulated": self.s_min_simulated, "swing_deg_at_arrival": nominal.get("swing_deg"),
                "rest_speed_mps": max((c["rest_speed"] for c in self.checks), default=None),
                "peak_accel": float(np.max(np.abs(self.accel))) if self.accel.size else None,
                "status": self.status, "message": self.message, "solve_s": self.solve_s,
                "iterations": self.iterations, "intervals": int(len(self.accel)), "interval_s": self.interval,
                "accepted": self.accepted, "system": self.system.name, "solver": Solver(self.solver).value,
                "notes": list(self.notes)}

    def to_json(self) -> dict[str, Any]:
        out = self.summary()
        out.update({"format": "traydesign-plan", "version": __version__, "system_params": to_dict(self.system),
                    "accel_mps2": self.accel.tolist(), "checks": self.checks})
        return out

    def save(self, path: str | Path) -> None:
        """The plan (input sequence and metadata) as JSON, written atomically."""
        from .io import atomic_write_json

        atomic_write_json(Path(path), self.to_json())


@dataclass(frozen=True)
class SavedPlan:
    """A plan read back from :meth:`FastestPlan.save`: what a replay needs."""

    system: TraySystem
    tray: str
    direction: tuple[float, float]
    distance: float
    accel: np.ndarray
    interval: float
    meta: dict

    @property
    def T(self) -> float:
        return len(self.accel) * self.interval

    @property
    def u_world(self) -> np.ndarray:
        return np.outer(self.accel, [*self.direction, 0.0])


#: largest plan file read (a 400-interval plan with its checks and system is ~40 KiB)
MAX_PLAN_BYTES = 1 << 20
#: m and m/s: how far a plan file's input may leave the pivot from its ``distance_m`` and from rest
PLAN_END_TOL = 1e-4


def _number(path, key: str, val) -> float:
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        raise ValueError(f"plan: {path}: {key} must be a finite number, got {json.dumps(val)[:40]}")
    return float(val)


def load_plan(path: str | Path) -> SavedPlan:
    """Read a plan file (``ValueError`` naming the file and what is wrong).

    The file must be a regular UTF-8 file of at most :data:`MAX_PLAN_BYTES`
    (:func:`traydesign.params.read_text_file`); every field has its JSON type (numbers are
    numbers, not strings or booleans), the input is within the planner's limits, and it is a
    rest-to-rest move: integrated over its intervals it stops the pivot and moves it by
    ``distance_m`` (both within :data:`PLAN_END_TOL`)."""
    from .params import parse_json, read_text_file

    data = parse_json(read_text_file("plan", path, MAX_PLAN_BYTES), f"plan: {path}")
    if not isinstance(data, dict) or data.get("format") != "traydesign-plan":
        raise ValueError(f"plan: {path} is not a traydesign plan file")
    for key in ("accel_mps2", "interval_s", "system_params", "tray", "direction", "distance_m"):
        if key not in data:
            raise ValueError(f"plan: {path}: missing field {key}")
    raw, direction = data["accel_mps2"], data["direction"]
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"plan: {path}: accel_mps2 must be a non-empty list of numbers")
    if len(raw) > MAX_NODES:
        raise ValueError(f"plan: {path}: accel_mps2 has {len(raw)} intervals, more than {MAX_NODES}")
    accel = np.array([_number(path, f"accel_mps2[{i}]", a) for i, a in enumerate(raw)])
    interval = _number(path, "interval_s", data["interval_s"])
    distance = _number(path, "distance_m", data["distance_m"])
    if not isinstance(direction, list) or len(direction) != 2:
        raise ValueError(f"plan: {path}: direction must be a list of 2 numbers (a horizontal unit vector)")
    direction = tuple(_number(path, f"direction[{i}]", v) for i, v in enumerate(direction))
    tray = data["tray"]
    if not isinstance(tray, str) or tray not in TRAYS:
        raise ValueError(f"plan: {path}: tray must be one of {', '.join(TRAYS)}, got {json.dumps(tray)[:40]}")
    if not isinstance(data["system_params"], dict):
        raise ValueError(f"plan: {path}: system_params must be a table of the system's parameters")
    try:
        system = from_dict(data["system_params"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"plan: {path}: system_params: {str(exc).splitlines()[0]}") from None
    # bounded like a planned move, so a doctored file cannot ask for an endless replay
    if not 0 < interval <= MAX_PERIOD:
        raise ValueError(f"plan: {path}: interval_s must be in (0, {MAX_PERIOD:g}] s, got {interval!r}")
    if np.max(np.abs(accel)) > MAX_ACCEL or len(accel) * interval > MAX_PLAN_S:
        raise ValueError(f"plan: {path} has an input sequence beyond the limits (at most {MAX_NODES} intervals, "
                         f"|a| <= {MAX_ACCEL:g} m/s^2, {MAX_PLAN_S:g} s)")
    if not abs(math.hypot(*direction) - 1.0) < 1e-6:
        raise ValueError(f"plan: {path} has a bad direction {list(direction)} (expected a horizontal unit vector)")
    if not 0 < distance <= MAX_DISTANCE:
        raise ValueError(f"plan: {path} has a bad distance_m {distance!r} (expected (0, {MAX_DISTANCE:g}] m)")
    p_end, v_end = pivot_end(accel, interval)
    if abs(v_end) > PLAN_END_TOL:
        raise ValueError(f"plan: {path}: accel_mps2 does not return the pivot to rest (final speed {v_end:+.3g} m/s)")
    if abs(p_end - distance) > PLAN_END_TOL:
        raise ValueError(f"plan: {path}: accel_mps2 moves the pivot {p_end:.6g} m, not distance_m = {distance:g} m")
    return SavedPlan(system, tray, (direction[0], direction[1]), distance, accel, interval, data)


def pivot_end(accel: np.ndarray, interval: float) -> tuple[float, float]:
    """Position (m) and speed (m/s) along the move after the piecewise-constant input ``accel``
    (m/s^2) on intervals of ``interval`` s, from rest (exact for this input)."""
    a = np.asarray(accel, float)
    v = np.concatenate([[0.0], np.cumsum(a) * interval])
    return float(np.sum(v[:-1] * interval + 0.5 * a * interval ** 2)), float(v[-1])


# --------------------------------------------------------------------------- replay
class PlanPlayer:
    """Controller playing a piecewise-constant input ``u_world`` (n, 3) of step ``interval`` s:
    each call at ``t`` returns the input's mean over ``[t, t + dt]``, so the pivot velocity at
    every simulator step equals the plan's exactly (sampling would leave the pivot moving when
    ``interval`` is not a multiple of ``dt``).  Zero after the plan."""

    name = "plan"

    def __init__(self, u_world: np.ndarray, interval: float, dt: float):
        self.u = np.asarray(u_world, float)
        self.h, self.dt = float(interval), float(dt)
        self.knots = np.arange(len(self.u) + 1) * self.h
        self.vel = np.vstack([np.zeros(3), np.cumsum(self.u, axis=0) * self.h])  # velocity at the knots
        self.duration = len(self.u) * self.h

    def reset(self) -> None:
        pass

    def velocity(self, t: float) -> np.ndarray:
        t = min(max(t, 0.0), self.duration)
        return np.array([np.interp(t, self.knots, self.vel[:, i]) for i in range(3)])

    def __call__(self, t: float, obs=None) -> np.ndarray:
        return (self.velocity(t + self.dt) - self.velocity(t)) / self.dt


def replay(system: TraySystem, u_world: np.ndarray, interval: float, tray: str = "hanging",
           dt: float = ACCEPT_DT, tail: float = TAIL_S, stabilizer=None, duration: float | None = None,
           target_world: np.ndarray | None = None, **sim_kwargs):
    """Play the plan open loop on the full simulator from the tray's own hanging equilibrium
    (then ``stabilizer``, a controller switched on at the plan's end, if given).  Returns the
    :class:`~traydesign.sim.SimResult`."""
    from .controllers.base import Schedule
    from .sim import simulate, so3_log

    player = PlanPlayer(u_world, interval, dt)
    ctrl = player if stabilizer is None else Schedule([(0.0, player), (player.duration, stabilizer)])
    dur = duration if duration is not None else math.ceil((player.duration + tail) / dt - 1e-9) * dt
    rv = None if tray == "static" else so3_log(hanging_rotation(system))
    return simulate(system, ctrl, duration=dur, dt=dt, mode=tray, initial_rotvec=rv, target_world=target_world,
                    **sim_kwargs)


def swing_deg(system: TraySystem, rotvec: np.ndarray) -> float:
    """Angle (deg) between the combined CoM direction at orientation ``rotvec`` and the vertical."""
    from .sim import so3_exp

    c = so3_exp(np.asarray(rotvec, float)) @ system.combined_body.c
    return float(np.degrees(math.acos(max(-1.0, min(1.0, -c[2] / np.linalg.norm(c))))))


def check(system: TraySystem, u_world: np.ndarray, interval: float, tray: str = "hanging",
          dt: float = ACCEPT_DT, tail: float = TAIL_S) -> tuple[dict, Any]:
    """Replay and judge one model: ``s_min`` over every step, the largest speed of the tray
    relative to the pivot after arrival and the swing at arrival; ``ok`` if ``s* >= 0``
    throughout and that speed is below :data:`REST_SPEED`."""
    res = replay(system, u_world, interval, tray, dt, tail)
    T = len(u_world) * interval
    k = min(int(math.ceil(T / dt - 1e-9)), len(res.t) - 1)
    rest = float(np.max(res.relative_tray_speed()[k:]))
    sw = 0.0 if tray == "static" else swing_deg(system, res.rotvec[k])
    s_min = res.s_min
    ok = bool(np.isfinite(s_min) and s_min >= 0 and rest < REST_SPEED)
    return {"offset_m": [system.obj.offset_x, system.obj.offset_y], "s_min": s_min, "rest_speed": rest,
            "swing_deg": sw, "ok": ok}, res


# --------------------------------------------------------------------------- the OCP
def _validate(system, tray, distance, a_max, j_max, v_max, margin, robust_offset, directions, n, period):
    if tray not in TRAYS:
        raise ValueError(f"tray must be one of {', '.join(TRAYS)}, got {tray!r}")
    for name, val, hi in (("distance", distance, MAX_DISTANCE), ("a_max", a_max, MAX_ACCEL)):
        if isinstance(val, bool) or not (isinstance(val, (int, float)) and math.isfinite(val) and 0 < val <= hi):
            raise ValueError(f"{name} must be a number in (0, {hi:g}], got {val!r}")
    for name, val in (("j_max", j_max), ("v_max", v_max), ("period", period)):
        if val is not None and not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be positive, got {val!r}")
    if period is not None and period > MAX_PERIOD:
        raise ValueError(f"period must be at most {MAX_PERIOD:g} s, got {period!r}")
    if period is not None and 2 * math.sqrt(distance / a_max) / period > MAX_NODES:
        # no move beats bang-bang at a_max: refused before the free-time solve, not after it
        raise ValueError(f"period: {period:g} s puts even a bang-bang move ({2 * math.sqrt(distance / a_max):.3f} s) "
                         f"on more than {MAX_NODES} intervals")
    if not (isinstance(margin, (int, float)) and math.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be a non-negative number (N), got {margin!r}")
    if not (isinstance(robust_offset, (int, float)) and 0 <= robust_offset <= MAX_ROBUST_OFFSET):
        raise ValueError(f"robust_offset must be in [0, {MAX_ROBUST_OFFSET:g}] m, got {robust_offset!r}")
    if tray == "static" and robust_offset:
        raise ValueError("robust_offset: a static tray does not tilt; plan it nominally")
    if directions not in ROBUST_DIRECTIONS:
        raise ValueError(f"directions must be one of {ROBUST_DIRECTIONS}, got {directions!r}")
    if n is not None and (isinstance(n, bool) or int(n) != n or not 8 <= n <= MAX_NODES):
        raise ValueError(f"n must be an integer in [8, {MAX_NODES}], got {n!r}")
    reach_move(system, tray, distance, a_max, v_max, n)


#: the longest shooting interval of a hanging-tray plan, as a fraction of the swing period
#: (RK4 on half of it, a swing phase of 0.63 rad a step, and friction checked at both ends)
INTERVAL_PER_SWING = 0.2


def bang_bang_time(distance: float, a_max: float, v_max: float | None = None) -> float:
    """Lower bound (s) on any rest-to-rest move over ``distance`` (m) with ``|a| <= a_max``
    (m/s^2) and ``|v| <= v_max`` (m/s): the bang-bang move, or the trapezoid at ``v_max``."""
    if v_max is not None and v_max < math.sqrt(distance * a_max):
        return distance / v_max + v_max / a_max
    return 2.0 * math.sqrt(distance / a_max)


def max_interval(system: TraySystem, tray: str) -> float:
    """Longest shooting interval (s) the OCP resolves: :data:`INTERVAL_PER_SWING` of the swing
    period of the equivalent point pendulum (a static tray has no swing: :data:`MAX_PLAN_S`)."""
    if tray == "static":
        return MAX_PLAN_S
    from .ocp import equivalent_length
    from .params import GRAVITY

    return INTERVAL_PER_SWING * 2 * math.pi * math.sqrt(equivalent_length(system) / GRAVITY)


def reach_move(system: TraySystem, tray: str, distance: float, a_max: float, v_max: float | None,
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


def feasibility(system: TraySystem, tray: str, margin: float, models: list[TraySystem]) -> str | None:
    """A one-line reason the request cannot have a plan, found without solving, or ``None``."""
    for m in models:
        s = rest_margin(m, tray)
        if not s >= margin:
            where = "" if (m.obj.offset_x, m.obj.offset_y) == (system.obj.offset_x, system.obj.offset_y) else \
                f" (object at offset {m.obj.offset_x:+.3f}, {m.obj.offset_y:+.3f} m)"
            what = "slides at rest" if s < 0 else "has less margin at rest than required"
            return f"margin: the object {what}{where}: s* = {s:.4f} N < {margin:g} N (mu = {m.mu:g})"
    return None


#: consecutive iterates within IPOPT's acceptable tolerances (1e-6) that end a solve (IPOPT: 15).
#: Robust problems can reach the optimal time early and then stall on the dual (dual infeasibility
#: stuck at 1e-2..1e2, the Hessian regularized by 1e7-1e9 at several factorizations an iteration),
#: the mark of degenerate active constraints -- likely contacts unloaded to the margin, at the
#: pyramid's apex where all its facets are active.  One robust 3 m plan: 42 iterations, 88 s;
#: stopped after 3 acceptable iterates: 28 iterations, 24 s, the same minimum time (4.036 s)
ACCEPTABLE_ITER = 3


def _ipopt(max_iter: int) -> dict:
    return {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.max_iter": max_iter,
            "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8, "ipopt.mu_init": 1e-3,
            "ipopt.bound_push": 1e-6, "ipopt.bound_frac": 1e-6, "ipopt.acceptable_iter": ACCEPTABLE_ITER}


class _Problem:
    """The multiple-shooting NLP for a list of models sharing the input (see module doc)."""

    def __init__(self, models: list[TraySystem], tray: str, distance: float, direction: np.ndarray, n: int,
                 a_max: float, j_max, v_max, margin: float, period: float | None, substeps: int = 2):
        self.models, self.tray, self.n = models, tray, n
        self.static = tray == "static"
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
            geom = _geometry(m, tray)
            nf = 3 * geom.n_c + geom.n_a
            cons = _constraint_fn(m, tray, math.atan2(direction[1], direction[0])).map(2 * n)
            F = opti.variable(nf, 2 * n)
            if self.static:
                Z_eval = ca.DM.zeros(12, 2 * n)
                Z = None
            else:
                Z = opti.variable(12, n + 1)
                step = _step_fn(m, substeps).map(n)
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
            zs = _simulate_model(m, accel, h, d3) if not self.static else None
            if Z is not None:
                opti.set_initial(Z, zs.T)
            opti.set_initial(F, _force_guess(m, self.tray, zs, v, accel, d3).T)

    def solve(self, max_iter: int):
        self.opti.solver("ipopt", _ipopt(max_iter))
        try:
            sol, ok = self.opti.solve(), True
        except RuntimeError:
            sol, ok = self.opti.debug, False
        stats = self.opti.stats()
        return sol, ok and bool(stats.get("success", False)), stats


def _initial_move(system, tray, distance, a_max, v_max, j_max, n, direction, margin):
    """Seed input (n,) and duration: the existing minimum-time move (spherical pendulum,
    :func:`traydesign.ocp.min_time_transport`) for a hanging tray, at the acceleration the static
    friction limit allows if that is lower; a bang-bang move for a static tray."""
    a_fric = static_friction_limit(system, margin, direction)
    if tray == "static":
        a = min(a_max, max(0.8 * a_fric, 1e-3))
        T = 2 * math.sqrt(distance / a)
        t = (np.arange(n) + 0.5) * T / n
        return np.where(t < T / 2, a, -a), T
    from .ocp import equivalent_length, min_time_transport

    a = min(a_max, max(a_fric, 0.25 * a_max))
    res = min_time_transport(equivalent_length(system, (*direction, 0.0)), distance, a, v_max or 1e3, n=n)
    return res.u[:, 0] if res.success else _bang(distance, a, n), res.T if res.success else 2.4 * math.sqrt(distance / a)


def _bang(distance, a, n):
    T = 2 * math.sqrt(distance / a)
    t = (np.arange(n) + 0.5) * T / n
    return np.where(t < T / 2, a, -a) * (2 * math.sqrt(distance / a) / T) ** 2


def _run(models, tray, distance, d, n, a_max, j_max, v_max, margin, period, accel0, T0, max_iter):
    prob = _Problem(models, tray, distance, d, n, a_max, j_max, v_max, margin, period)
    prob.guess(accel0, T0 if period is None else n * period, d, distance)
    t0 = time.perf_counter()
    sol, ok, stats = prob.solve(max_iter)
    wall = time.perf_counter() - t0
    accel = np.asarray(sol.value(prob.A), float).ravel()
    T = float(sol.value(prob.T)) if period is None else n * period
    return accel, T, ok, str(stats.get("return_status", "")), int(stats.get("iter_count", -1)), wall


def _robust_free(models, tray, distance, d, n, a_max, bounds, margin, nominal, initial, max_iter):
    """The free-time robust problem, seeded with the nominal optimum, else with the initial move:
    the nominal optimum rides the nominal model's friction bounds, which the displaced models then
    violate, and from there IPOPT sometimes stalls (Error_In_Step_Computation) where the slower,
    interior initial move converges -- and the other way round.  Returns :func:`_run`'s tuple, its
    iteration count the sum of both attempts."""
    j_max, v_max = bounds
    res = _run(models, tray, distance, d, n, a_max, j_max, v_max, margin, None, *nominal, max_iter)
    if res[2]:
        return res
    again = _run(models, tray, distance, d, n, a_max, j_max, v_max, margin, None, *initial, max_iter)
    return again[:4] + (res[4] + again[4],) + again[5:]


def plan_fastest(system: TraySystem, distance: float, tray: str = "hanging", direction=(1.0, 0.0),
                 a_max: float = 1.0, j_max: float | None = None, v_max: float | None = None,
                 margin: float = DEFAULT_MARGIN, robust_offset: float = 0.0, directions: int = 4,
                 n: int | None = None, period: float | None = None, accept: bool = True,
                 max_iter: int = 3000, solver: Solver = Solver.BLOCKS) -> FastestPlan:
    """:func:`plan` of the :class:`PlanRequest` with these fields (see there)."""
    return plan(PlanRequest(system, distance, TrayKind(tray) if tray in TRAYS else tray, tuple(direction), a_max,
                            j_max, v_max, margin, robust_offset, directions, n, period, accept, max_iter,
                            Solver(solver)))


@dataclass(frozen=True)
class PlanRequest:
    """One request for the minimum-time non-sliding rest-to-rest move (see the module doc).

    Attributes
    ----------
    system : TraySystem
        What the plan believes (the nominal object position).
    distance : float
        m, along the horizontal unit ``direction`` (world xy).
    tray : TrayKind
    a_max, j_max, v_max : float
        Bounds on the pivot acceleration (m/s^2), its change per interval over the interval
        length (m/s^3) and the pivot speed (m/s); ``None``: unbounded.
    margin : float
        Required friction margin ``s_req`` of every contact (N).
    robust_offset : float
        ``R`` (m): plan for the object at the nominal position and displaced by ``R`` in
        ``directions`` (2, 4 or 8) directions at once.
    n : int, optional
        Intervals of the free-time solve (default: about 20 per second of the move, at least 30).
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
    """

    system: TraySystem
    distance: float
    tray: TrayKind = TrayKind.HANGING
    direction: tuple = (1.0, 0.0)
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
    system, distance, tray, direction, a_max, j_max, v_max = (r.system, r.distance, r.tray, r.direction, r.a_max,
                                                                r.j_max, r.v_max)
    margin, robust_offset, directions, n, period, accept, max_iter = (r.margin, r.robust_offset, r.directions, r.n,
                                                                       r.period, r.accept, r.max_iter)
    if isinstance(tray, TrayKind):
        tray = tray.value
    _validate(system, tray, distance, a_max, j_max, v_max, margin, robust_offset, directions, n, period)
    d = _unit(direction)
    offsets = offset_models(system, robust_offset, directions)
    models = [displaced(system, dx, dy) for dx, dy in offsets]
    reason = feasibility(system, tray, margin, models)
    if reason:
        raise ValueError(reason)
    t_start = time.perf_counter()
    if tray == "static":
        T_est = 2 * math.sqrt(distance / min(a_max, max(static_friction_limit(system, margin, d), 1e-3)))
    else:
        T_est = 2 * math.sqrt(distance / a_max) + 1.2
    n_free = int(n or min(MAX_NODES, max(30, math.ceil(20 * T_est))))
    n_free += n_free % 2  # an even count puts a node at the middle of a bang-bang move
    if Solver(r.solver) == Solver.BLOCKS:
        out = solve_blocks(models, tray, distance, d, n_free, a_max, j_max, v_max, margin, period, max_iter, MAX_NODES,
                           r.seed_scale)
        accel, h, ok, iters = out.accel, out.interval, out.ok, out.iterations
        status = out.status
        solve_s = time.perf_counter() - t_start
        return _finish(system, tray, distance, d, a_max, j_max, v_max, margin, robust_offset, offsets, models,
                       accel, h, ok, status, solve_s, iters, accept, out)
    accel0, T0 = _initial_move(system, tray, distance, a_max, v_max, j_max, n_free, d, margin)
    if len(accel0) != n_free:
        accel0 = _resample(accel0, T0, n_free)
    iters = 0
    # the nominal problem first: it seeds the robust one (and the grid one)
    accel, T, ok, status, it, _ = _run(models[:1], tray, distance, d, n_free, a_max, j_max, v_max, margin, None,
                                       accel0, T0, max_iter)
    iters, T_nominal = iters + it, T
    if ok and len(models) > 1:
        # the robust free-time optimum; for a grid plan without the jerk and speed bounds (the
        # free-time problem with them is the hard one for IPOPT): it tells where the grid search starts
        bounds = (j_max, v_max) if period is None else (None, None)
        res = _robust_free(models, tray, distance, d, n_free, a_max, bounds, margin, (accel, T), (accel0, T0),
                           max_iter)
        iters += res[4]
        if period is None:
            accel, T, ok, status = res[:4]
        elif res[2]:
            accel, T = res[0], res[1]
    h = T / n_free
    if ok and period is not None:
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
            ag = _resample(accel, T, N + extra) * (T / ((N + extra) * period)) ** 2
            res = _run(models, tray, distance, d, N + extra, a_max, j_max, v_max, margin, period, ag,
                       (N + extra) * period, min(max_iter, GRID_MAX_ITER))
            iters += res[4]
            if res[2]:
                break
        accel, _, ok, status, _, _ = res
        h = period
    solve_s = time.perf_counter() - t_start
    return _finish(system, tray, distance, d, a_max, j_max, v_max, margin, robust_offset, offsets, models,
                   accel, h, ok, status, solve_s, iters, accept, None)


def _finish(system, tray, distance, d, a_max, j_max, v_max, margin, robust_offset, offsets, models, accel, h, ok,
            status, solve_s, iters, accept, outcome) -> FastestPlan:
    attempts = [] if outcome is None else outcome.attempts
    notes = [] if outcome is None else outcome.notes
    solver = Solver.FACETS if outcome is None else Solver.BLOCKS
    if not ok:
        kind = "infeasible" if "Infeasible" in status else "solver_failed"
        return FastestPlan(system, tray, distance, (float(d[0]), float(d[1])), a_max, j_max, v_max, margin,
                           robust_offset, offsets, accel, h, kind, f"ipopt: {status}", solve_s, iters,
                           solver=solver, attempts=attempts, notes=notes)
    plan = FastestPlan(system, tray, distance, (float(d[0]), float(d[1])), a_max, j_max, v_max, margin,
                       robust_offset, offsets, accel, h, "optimal", "", solve_s, iters, solver=solver,
                       attempts=attempts, notes=notes)
    _fill_planned(plan, models)
    if accept:
        accept_plan(plan, models)
    return plan


def _fill_planned(plan: FastestPlan, models: list[TraySystem]) -> None:
    d3 = np.array([*plan.direction, 0.0])
    h, accel = plan.interval, plan.accel
    v = np.concatenate([[0.0], np.cumsum(accel) * h])
    rows = []
    for m in models:
        zs = None if plan.tray == "static" else _simulate_model(m, accel, h, d3)
        rows.append(planned_margins(m, plan.tray, zs, v, accel, d3)[0])
    plan.s_planned = np.array(rows)
    n = len(accel)
    plan.t_nodes = np.concatenate([np.arange(n) * h, np.arange(1, n + 1) * h])


def accept_plan(plan: FastestPlan, models: list[TraySystem] | None = None) -> FastestPlan:
    """Replay every planned model on the full simulator; ``status`` becomes 'rejected' if one
    lets the object slide or does not end at rest."""
    if models is None:
        models = [displaced(plan.system, dx, dy) for dx, dy in plan.offsets]
    plan.checks = [check(m, plan.u_world, plan.interval, plan.tray)[0] for m in models]
    if plan.status == "optimal" and not all(c["ok"] for c in plan.checks):
        bad = next(c for c in plan.checks if not c["ok"])
        plan.status = "rejected"
        plan.message = (f"replay at offset {bad['offset_m'][0]:+.3f}, {bad['offset_m'][1]:+.3f} m: s_min = "
                        f"{bad['s_min']:.4f} N, tray speed after arrival {100 * bad['rest_speed']:.2f} cm/s")
    return plan


# --------------------------------------------------------------------------- the scoreboard's move
#: grid plans solved in this process (a study solves them once, in parallel, see :func:`remember_move`)
_MOVES: dict[tuple, Any] = {}


def move_key(system: TraySystem, distance: float, limits, control_period: float, robust_offset: float,
             margin: float = DEFAULT_MARGIN) -> tuple:
    return (system, round(float(distance), 12), limits, round(float(control_period), 12),
            round(float(robust_offset), 12), round(float(margin), 12))


#: a grid plan whose object would not keep the margin at rest at the requested offset is made
#: robust to this fraction of the largest offset that does (room for the move's accelerations)
REACH_FRACTION = 0.8


def robust_reach(system: TraySystem, robust_offset: float, directions: int = GRID_DIRECTIONS,
                 margin: float = DEFAULT_MARGIN, tol: float = 1e-4) -> float:
    """``robust_offset`` (m) if the object keeps ``margin`` at rest at every offset model of it,
    else :data:`REACH_FRACTION` of the largest offset that does (bisection to ``tol`` m on the
    rest margin, Clarabel; 0 if not even the nominal object keeps it)."""
    def ok(r):
        return all(rest_margin(displaced(system, dx, dy)) >= margin for dx, dy in offset_models(system, r, directions))

    if ok(robust_offset):
        return float(robust_offset)
    if not ok(0.0):
        return 0.0
    lo, hi = 0.0, float(robust_offset)
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return REACH_FRACTION * lo


def solve_grid_move(system: TraySystem, distance: float, limits, control_period: float = 0.04,
                    robust_offset: float = 0.05, margin: float = DEFAULT_MARGIN):
    """The robust non-sliding plan along +x under ``limits`` (``v_max``, ``a_max``, ``j_max``)
    on the control grid, for the object at its place and ``robust_offset`` ahead and behind it
    (:data:`GRID_DIRECTIONS`; less where the object would not keep the margin at rest there,
    :func:`robust_reach`), as a :class:`~traydesign.controllers.shaping.GridMove` with the offset
    it is robust to as ``robust_offset_m``; ``ValueError`` if it is not accepted."""
    from .controllers.shaping import GridMove

    reach = robust_reach(system, robust_offset, GRID_DIRECTIONS, margin)
    plan = plan_fastest(system, distance, "hanging", (1.0, 0.0), limits.a_max, limits.j_max, limits.v_max, margin,
                        reach, directions=GRID_DIRECTIONS, period=control_period)
    if not plan.accepted:
        raise ValueError(f"distance: no accepted non-sliding plan for {distance} m ({plan.status}: {plan.message})")
    move = GridMove(plan.accel, control_period)
    move.robust_offset_m = reach
    return move


def remember_move(move, *key_args) -> None:
    _MOVES[move_key(*key_args)] = move


def grid_move(system: TraySystem, distance: float, limits, control_period: float = 0.04,
              robust_offset: float = 0.05, margin: float = DEFAULT_MARGIN):
    """:func:`solve_grid_move`, solved once per process and argument set."""
    key = move_key(system, distance, limits, control_period, robust_offset, margin)
    if key not in _MOVES:
        _MOVES[key] = solve_grid_move(system, distance, limits, control_period, robust_offset, margin)
    return _MOVES[key]

