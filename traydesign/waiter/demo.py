"""The waiter end to end: scene, camera, state machine and base around the tray simulator.

:func:`run_demo` runs :func:`traydesign.sim.simulate` (the full tray + object model, the
friction-margin SOCP ``s*`` at every step) with a :class:`WaiterController` as its controller:
every base period it renders the camera, runs the detector and the state machine, and turns
the state's command (servoing in FOLLOW, the stabilizer in SERVE, the go-home law in RETREAT,
rest at HOME) into the base's limited velocity change; every simulator step it returns the
pivot acceleration that the base's motion -- turning included -- gives the end effector.

The stabilizer in SERVE is a generated controller step (:mod:`traydesign.codegen`): by default
the compiled C library of :data:`DEFAULT_CONTROLLER`, the law of the controllers study's winner,
or the same step evaluated in Python (``law="python"``).  At arrival it is initialized with the
pivot's stopping point at the base's acceleration limit as its target and the pivot's velocity
as the current command.

World frame: the room's, z up; the simulator's frame is the world shifted so that its origin is
the pivot at the home pose (at ``pivot_height``).
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..controllers.base import Observation
from ..engine import SimResult
from ..models import tray_line_swing_rad
from ..params import TraySystem
from ..sim import simulate
from .base import Base, go_home, rot
from .camera import Detector, Frame, SyntheticDetector, camera_pose, render
from .fsm import FOLLOW, HOME, RETREAT, SERVE, STATES, WaiterFSM
from .scene import Scene

#: the stabilizer by default: the law of the controllers study's winner (ruckig-zv+mpc), without
#: its move (the waiter stops by servoing, not by a planned transport)
DEFAULT_CONTROLLER = "mpc"
LAWS = ("compiled", "python")
DT_SIM = 0.01  #: s, simulator step (the base period must be a whole number of steps)
AT_HOME_SPEED = 0.02  #: m/s and rad/s: the base counts as stopped below this


def make_evaluator(controller: str, system: TraySystem, law: str = "compiled", period: float = 0.04,
                   build_dir: str | Path | None = None):
    """The generated step of ``controller`` (any name :func:`traydesign.codegen.build_step` takes:
    :data:`traydesign.codegen.BUILTIN` and modules ``traydesign.controllers.NAME`` with
    ``codegen_law``) for ``system``: ``law="compiled"`` emits and builds the C library (into
    ``build_dir``; by default a temporary folder, removed once the library is loaded) and binds
    it, ``"python"`` evaluates the same CasADi step in Python."""
    from ..codegen import PythonStep, build_step, default_law_options, default_options
    from ..codegen import emit

    if law not in LAWS:
        raise ValueError(f"law: must be one of {', '.join(LAWS)}, got {law!r}")
    if not isinstance(controller, str) or not controller:
        raise ValueError(f"controller: must be a controller name, got {controller!r}")
    options = default_options(controller, system, period=period)
    spec = build_step(controller, system, options, **default_law_options(controller, system, options))
    if law == "python":
        return PythonStep(spec)
    # only the shared library the binding loads (`make` in the folder builds the example and bench)
    if build_dir is not None:
        emit.generate(spec, system, build_dir)
        return emit.load(emit.build(build_dir, (emit.LIBRARY,)))
    with tempfile.TemporaryDirectory(prefix="traydesign-waiter-") as tmp:  # the loaded library outlives its file
        emit.generate(spec, system, tmp)
        return emit.load(emit.build(tmp, (emit.LIBRARY,)))


def _swing_deg(obs: Observation) -> float:
    """The swing the waiter sees at ``obs``: :func:`traydesign.models.tray_line_swing_rad` in degrees."""
    return math.degrees(tray_line_swing_rad(obs.r_tray_world, obs.r_pivot_world))


TICK_FIELDS = ("t", "state", "base_x", "base_y", "yaw", "v_cmd_x", "v_cmd_y", "omega_cmd", "alpha_x",
               "distance", "swing_deg", "target", "status")


class WaiterController:
    """The waiter as a simulator controller (``reset()``, ``__call__(t, obs)``); see the module
    docstring.  ``ticks`` (one row per base period, :data:`TICK_FIELDS`), ``yaw`` (one per
    simulator step), ``serves`` and ``fsm.transitions`` hold what happened."""

    def __init__(self, scene: Scene, evaluator, detector: Detector | None = None, seed: int = 0):
        self.scene, self.ev, self.seed = scene, evaluator, int(seed)
        cam = scene.camera
        self.detector = detector or SyntheticDetector(cam.min_pixels, cam.min_hand_pixels)
        self.base = Base(scene.base)
        hx, hy, hyaw = scene.base.home
        self.origin = np.array([*(np.array([hx, hy]) + rot(hyaw) @ self.base.d), scene.base.pivot_height])
        self.fsm = WaiterFSM(scene.servo, scene.serve.wait)
        self.reset()

    def reset(self) -> None:
        self.base.reset()
        self.fsm.reset()
        self.rng = np.random.default_rng(self.seed)
        self._next, self._t_prev, self._t_tick = -math.inf, None, None
        self.state_vec = None
        self.lowered_at: list[list[float]] = [[] for _ in self.scene.people]
        self.ticks: list[tuple] = []
        self.yaw: list[float] = []
        self.serves: list[dict[str, Any]] = []
        self._t_follow: float | None = None

    def frame_at(self, t: float, pivot_world: np.ndarray, yaw: float, rng=None) -> Frame:
        return frame_at(self.scene, self.lowered_at, t, pivot_world, yaw, rng)

    # -- the controller protocol ---------------------------------------------------------------
    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        if self._t_prev is not None:
            self.base.advance(t - self._t_prev)
        self._t_prev = t
        vp = np.asarray(obs.v_pivot_world, float)
        if t >= self._next - 1e-9:
            self._tick(t, obs, vp)
            self._next = t + self.scene.base.period
        self.yaw.append(self.base.yaw)
        return self.base.pivot_acceleration(vp[:2])

    def _tick(self, t: float, obs: Observation, vp: np.ndarray) -> None:
        sc, base = self.scene, self.base
        pivot_w = self.origin + obs.r_pivot_world
        base_xy = base.position(pivot_w[:2])
        dets, frame = [], None
        if self.fsm.state != SERVE:
            frame = self.frame_at(t, pivot_w, base.yaw, self.rng)
            dets = self.detector.detect(frame)
        v_b = base.velocity(vp)
        v_home, w_home, there = go_home(base_xy, base.yaw, sc.base.home, sc.retreat)
        stopped = float(np.linalg.norm(v_b)) < AT_HOME_SPEED and abs(base.omega) < AT_HOME_SPEED
        before = self.fsm.state
        dec = self.fsm.update(t, dets, there and stopped)
        if dec.state == FOLLOW and before != FOLLOW:
            self._t_follow = t
        status, target = 0, -1
        if dec.state == SERVE and before != SERVE:
            target = self._arrive(t, obs, vp, frame, dec)
        if dec.state == SERVE:
            dt = sc.base.period if self._t_tick is None or before != SERVE else t - self._t_tick
            vw, _, self.state_vec, status = self.ev.step(obs.r_tray_world, obs.r_pivot_world, base.yaw, dt,
                                                         self.state_vec)
            lim = sc.base.max_angular_accel * sc.base.period  # the yaw rate this period ends with
            w_end = base.omega - float(np.clip(base.omega, -lim, lim))
            cmd_v, cmd_w = base.pivot_velocity_for(vw[:2], w_end), 0.0
        elif dec.state == FOLLOW:
            c = dec.command
            cmd_v, cmd_w = np.array([c.v, 0.0]), c.yaw_rate
        elif dec.state == RETREAT:
            cmd_v, cmd_w = np.array([v_home, 0.0]), w_home
        else:
            cmd_v, cmd_w = np.zeros(2), 0.0
        if before == SERVE and dec.state != SERVE:
            self.serves[-1].update(t_done=t, swing_deg_at_done=_swing_deg(obs))
        base.command(cmd_v, cmd_w, vp)
        if dec.target is not None and frame is not None:
            target = _person_under(frame, dec.target.mask)
        c = dec.command
        self.ticks.append((t, STATES.index(dec.state), *base_xy, base.yaw, *cmd_v, cmd_w,
                           math.nan if c is None else c.alpha_x, math.nan if c is None else c.distance,
                           _swing_deg(obs), target, status))
        self._t_tick = t

    def _arrive(self, t, obs, vp, frame, dec) -> int:
        """Entering SERVE: who is served, and the stabilizer's init (target: the pivot's stopping
        point at the base's acceleration limit, in the simulator's frame)."""
        who = _person_under(frame, dec.target.mask) if frame is not None else -1
        if who >= 0 and self.scene.people[who].lowers_hand:
            self.lowered_at[who].append(t + self.scene.serve.hand_down_delay)
        v = vp[:2]
        stop = obs.r_pivot_world[:2] + v * float(np.linalg.norm(v)) / (2.0 * self.scene.base.max_accel)
        self.state_vec = self.ev.init(stop, v)
        p = self.scene.people[who] if who >= 0 else None
        self.serves.append({"person": p.id if p else None, "person_index": who,
                            "t_hand_up": p.interval_start(t) if p else None, "t_follow": self._t_follow,
                            "t_arrive": t, "t_done": None, "distance_at_serve_m": dec.command.distance,
                            "swing_deg_at_arrive": _swing_deg(obs),
                            "swing_deg_at_done": None, "s_min": None})
        return who


def hands_up(scene: Scene, lowered_at, t: float) -> list[bool]:
    """Whose hand is up at ``t`` (s); ``lowered_at[i]``: when person i lowered it after serves (s)."""
    return [p.hand_is_up(t, lo) for p, lo in zip(scene.people, lowered_at)]


def frame_at(scene: Scene, lowered_at, t: float, pivot_world: np.ndarray, yaw: float, rng=None) -> Frame:
    """The camera's frame at ``t`` with the pivot at ``pivot_world`` (3, world, m) and base ``yaw``."""
    pose = camera_pose(scene.camera, pivot_world, yaw)
    return render(scene.camera, pose, scene.people, hands_up(scene, lowered_at, t), scene.base.home[:2], rng, t)


def _person_under(frame: Frame, mask: np.ndarray) -> int:
    """The person (renderer's ground truth) most of ``mask`` belongs to, -1 if none."""
    lab = frame.labels[mask]
    lab = lab[lab >= 0]
    return int(np.bincount(lab).argmax()) if lab.size else -1


@dataclass
class DemoResult:
    """One demo run: the simulator's result (100 Hz), the base-period ``ticks`` (arrays named by
    :data:`TICK_FIELDS`), the base's ``yaw`` per simulator step, ``serves``, ``transitions``,
    the scene and ``meta`` (controller, law, seed, wall time)."""

    sim: SimResult
    ticks: dict[str, np.ndarray]
    yaw: np.ndarray
    serves: list[dict[str, Any]]
    transitions: list[tuple[float, str]]
    scene: Scene
    origin: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def base_xy(self) -> np.ndarray:
        """Base centre per simulator step (N, 2, world, m)."""
        d = np.asarray(self.scene.base.pivot_offset, float)
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        p = self.sim.r[:, :2] + self.origin[:2]
        return p - np.column_stack([c * d[0] - s * d[1], s * d[0] + c * d[1]])

    @property
    def swing_deg(self) -> np.ndarray:
        """Tray swing per simulator step (:func:`traydesign.models.tray_line_swing_rad`), deg."""
        return np.degrees(tray_line_swing_rad(self.sim.r_tray, self.sim.r))

    def frame(self, k: int) -> Frame:
        """The camera's frame (without depth noise) at simulator step ``k``."""
        return frame_at(self.scene, self.meta["lowered_at"], float(self.sim.t[k]), self.sim.r[k] + self.origin,
                        float(self.yaw[k]))

    def summary(self) -> dict[str, Any]:
        """The ``--json`` object of ``traydesign demo waiter``."""
        xy = self.base_xy
        serves = [{k: v for k, v in s.items() if k != "person_index"} for s in self.serves]
        return {"serves": serves, "transitions": [[t, s] for t, s in self.transitions],
                "s_min": self.sim.s_min, "final_state": self.transitions[-1][1],
                "path_length_m": float(np.linalg.norm(np.diff(xy, axis=0), axis=1).sum()),
                "wall_s": self.meta.get("wall_s"), "controller": self.meta.get("controller"),
                "law": self.meta.get("law"), "duration_s": self.scene.duration, "seed": self.meta.get("seed"),
                "solver_errors": self.sim.meta.get("solver_errors")}


def run_demo(scene: Scene, system: TraySystem, controller: str = DEFAULT_CONTROLLER, law: str = "compiled",
             seed: int = 0, evaluator=None, detector: Detector | None = None, dt: float = DT_SIM,
             progress: Callable[[int, int], None] | None = None, build_dir: str | Path | None = None) -> DemoResult:
    """Run the waiter in ``scene`` carrying ``system``'s tray for ``scene.duration`` s.

    ``evaluator`` (a bound step, e.g. from :func:`make_evaluator`) skips generating one for
    ``controller``/``law``; ``seed`` seeds the camera's depth noise.
    """
    period = scene.base.period
    steps = period / dt
    if abs(steps - round(steps)) > 1e-9 or round(steps) < 1:
        raise ValueError(f"base.period: must be a whole number of simulator steps of {dt:g} s, got {period:g}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: must be a non-negative integer, got {seed!r}")
    t0 = time.perf_counter()
    if evaluator is None:
        evaluator = make_evaluator(controller, system, law, period, build_dir)
    ctrl = WaiterController(scene, evaluator, detector, seed)
    sim = simulate(system, ctrl, duration=scene.duration, dt=dt, progress=progress)
    ticks = np.array(ctrl.ticks, float).reshape(-1, len(TICK_FIELDS))
    res = DemoResult(sim, {k: ticks[:, i] for i, k in enumerate(TICK_FIELDS)}, np.array(ctrl.yaw), ctrl.serves,
                     list(ctrl.fsm.transitions), scene, ctrl.origin,
                     {"controller": controller, "law": getattr(evaluator, "kind", law), "seed": seed,
                     "lowered_at": [list(x) for x in ctrl.lowered_at]})
    for s in res.serves:  # the friction margin from setting off toward the person to the end of SERVE
        t_a = s["t_follow"] if s["t_follow"] is not None else s["t_arrive"]
        t_b = s["t_done"] if s["t_done"] is not None else math.inf
        sel = (sim.t >= t_a - 1e-9) & (sim.t <= t_b + 1e-9)
        s["s_min"] = float(np.min(sim.s_star[sel])) if sel.any() else None
    res.meta["wall_s"] = time.perf_counter() - t0
    return res


__all__ = ["DEFAULT_CONTROLLER", "LAWS", "DemoResult", "WaiterController", "make_evaluator", "run_demo",
           "HOME", "FOLLOW", "SERVE", "RETREAT"]
