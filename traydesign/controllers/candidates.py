"""Registry of the transport controllers the ``controllers`` study compares.

Every candidate solves the same task -- move the pivot from the origin by ``distance`` along
+x under the same :class:`~traydesign.controllers.shaping.MotionLimits` and leave the tray at
rest there -- and runs on the base's control grid (25 Hz):

* ``ruckig``                     plain time-optimal ruckig move, open loop;
* ``ruckig-zv``, ``ruckig-zvd``  the move shaped with ZV / ZVD impulses at the identified swing period;
* ``ruckig-scurve``              the period-matched S-curve (move averaged over one period);
* ``lqr``, ``lqr-noint``, ``mpc``, ``mpc-nl``  the plain ruckig move, then the stabilizer at
  arrival: the paper's integral LQR, the LQR without the integral, the constrained linear MPC
  with this project's tuned weights (:data:`~.mpc.FAST_WEIGHTS`, friction surrogate on), and
  the same MPC on the nonlinear spherical model (:class:`~.mpc.NonlinearMPC`, SQP, no
  friction surrogate);
* ``ruckig-zv+lqr``, ``ruckig-zvd+lqr``, ``ruckig-zv+mpc``  the shaped move, then the integral
  LQR / the MPC at arrival;
* ``fastest+mpc``                the fastest move that keeps the friction margin on the believed tray
  and on the object displaced by :data:`FASTEST_ROBUST_OFFSET` ahead and behind
  (:func:`traydesign.fastest.grid_move`, contact forces in the OCP, on the control grid, same
  v/a/j limits), then the MPC (friction surrogate on) at arrival;
* ``mintime``, ``mintime+lqr``, ``mintime+mpc``  the minimum-time move planned on the
  candidate's model on the control grid (:func:`~.shaping.planned_move`: IPOPT on the spherical
  pendulum of the believed length, same v/a/j limits, tray at rest on arrival), open loop or
  with the integral LQR / the MPC switched on at arrival.  The plan is computed before the
  move (about 2-3 s of IPOPT) and assumes the tray starts at rest.

A candidate only sees a :class:`ControllerModel` -- what the designer believes about the tray
(possibly wrong), and the tray's rest as a calibration at rest measured it (an object off the
centre tilts the hanging tray; the stabilizers take that hang as their rest) -- never the
simulated system.  :func:`wrap_loop` adds the loop: an ideal
25 Hz zero-order hold, or the hardware-like loop (noisy differentiated tray measurement and a
velocity-controlled base).  :class:`Timed` records the compute time of every controller call.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from ..params import GRAVITY, TraySystem
from . import make_stabilizer
from .base import Controller, Observation, Sampled, Schedule, VelocityCommandLoop
from .measurement import Delayed, Estimator, Measured, RestOffset, choose_estimator, rest_offset
from .mpc import (FAST_WEIGHTS, REST_SPEED, TUNED_SLACK_WEIGHT, LinearMPC, MPCConfig, NonlinearMPC,
                  default_blocks, shear_model)
from .shaping import Feedforward, MotionLimits, make_move, swing_period

#: candidate -> (move kind of :func:`~.shaping.make_move`, stabilizer switched on at arrival or None)
PARTS: dict[str, tuple[str, str | None]] = {
    "lqr": ("plain", "lqr"), "lqr-noint": ("plain", "lqr-noint"), "mpc": ("plain", "mpc"),
    "mpc-nl": ("plain", "mpc-nl"),
    "ruckig": ("plain", None), "ruckig-zv": ("zv", None), "ruckig-zvd": ("zvd", None),
    "ruckig-scurve": ("scurve", None), "ruckig-zv+lqr": ("zv", "lqr"), "ruckig-zvd+lqr": ("zvd", "lqr"),
    "ruckig-zv+mpc": ("zv", "mpc"),
    "mintime": ("mintime", None), "mintime+lqr": ("mintime", "lqr"), "mintime+mpc": ("mintime", "mpc"),
    "fastest+mpc": ("fastest", "mpc"),
}
#: CoM offset (m) the ``fastest*`` plans are robust to (the object ahead and behind its place)
FASTEST_ROBUST_OFFSET = 0.05
#: the scoreboard's default field; the ``fastest*`` family is opt-in (``traydesign study controllers
#: --opt-in fastest+mpc``): each of its plans is a robust contact-force OCP of 0.5-3 min
CANDIDATES = tuple(c for c, (move, _) in PARTS.items() if move != "fastest")
FASTEST_CANDIDATES = tuple(c for c, (move, _) in PARTS.items() if move == "fastest")
MPC_CANDIDATES = ("mpc", "mpc-nl")
#: the linear MPC's real-time shape (``traydesign bench --sections codegen-mpc`` measures it): the
#: soft speed and friction rows only at the input blocks' ends (576 QP rows instead of 1,088,
#: so a daqp iteration, which scans every row, costs about half; the scoreboard's results are
#: the same to 1e-6), and at most 40 daqp iterations per step.  A cold first solve needs 100-200
#: iterations on an aggressive start (then 1-20 a step at 25 Hz), so it is spread over 2-4 steps,
#: the LQR fallback commanding meanwhile, and no step's solve runs away
MPC_STATE_STEPS = "blocks"
MPC_ITER_BUDGET = 40
LOOPS = ("ideal", "hardware")
NOISE_STD = 1e-3  #: m, tray-position noise of the hardware-like loop (each axis)


@dataclass(frozen=True)
class Task:
    """Rest-to-rest pivot move of ``distance`` (m) along +x under ``limits``, on a control
    grid of ``control_period`` (s)."""

    distance: float
    limits: MotionLimits = field(default_factory=MotionLimits)
    control_period: float = 0.04

    def __post_init__(self):
        if not (isinstance(self.distance, (int, float)) and math.isfinite(self.distance) and self.distance > 0):
            raise ValueError(f"distance must be a positive number, got {self.distance}")
        if not (self.control_period > 0):
            raise ValueError(f"control_period must be positive, got {self.control_period}")

    @property
    def target_world(self) -> np.ndarray:
        return np.array([self.distance, 0.0, 0.0])


@dataclass(frozen=True)
class ControllerModel:
    """What a candidate believes: the tray ``system`` (its period is identified from it), a
    ``length_scale`` applied to every model length (1.2 = the model is 20 % too long), and
    ``tray_rest_xy`` (m, world frame): the tray centre's horizontal offset from the pivot
    measured with the tray hanging at rest before the task, which the stabilizers take as their
    rest (:class:`~.measurement.RestOffset`; nonzero when the object sits off the centre)."""

    system: TraySystem
    length_scale: float = 1.0
    tray_rest_xy: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        if not (math.isfinite(self.length_scale) and self.length_scale > 0):
            raise ValueError(f"length_scale must be positive, got {self.length_scale}")
        object.__setattr__(self, "tray_rest_xy", rest_offset("tray_rest_xy", self.tray_rest_xy))

    @property
    def period(self) -> float:
        """Believed swing period (s) for a move along x: the identified period scaled by
        ``sqrt(length_scale)`` (the period of a pendulum of the scaled length)."""
        return swing_period(self.system, (1.0, 0.0, 0.0)) * math.sqrt(self.length_scale)

    @property
    def length(self) -> float:
        """Believed equivalent pendulum length (m): ``g (T / 2 pi)^2`` of :attr:`period`."""
        return GRAVITY * (self.period / (2 * math.pi)) ** 2


@lru_cache(maxsize=8)
def hardware_estimator(noise_std: float = NOISE_STD, period: float = 0.04, preset_name: str = "paper") -> Estimator:
    """The tray-velocity estimator of the hardware-like loop, chosen by
    :data:`~traydesign.controllers.measurement.ESTIMATOR_RULE` for ``noise_std`` (m), the control
    ``period`` (s) and the identified swing frequency of the preset (at the settle speed)."""
    from ..params import preset

    omega = 2 * math.pi / swing_period(preset(preset_name), (1.0, 0.0, 0.0))
    return choose_estimator(noise_std, period, omega, REST_SPEED)[0]


class Timed:
    """Wraps a controller and keeps the wall time (s) of each call in :attr:`samples`."""

    def __init__(self, inner: Controller):
        self.inner = inner
        self.name = getattr(inner, "name", "controller")
        self.samples: list[float] = []

    def reset(self) -> None:
        self.inner.reset()
        self.samples = []

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        t0 = time.perf_counter()
        u = self.inner(t, obs)
        self.samples.append(time.perf_counter() - t0)
        return u

    @property
    def median_us(self) -> float:
        return float(np.median(self.samples) * 1e6) if self.samples else math.nan


def mpc_config(name: str, task: Task, model: ControllerModel, mpc_options: dict | None = None) -> MPCConfig:
    """The :class:`~.mpc.MPCConfig` of MPC candidate ``name`` (``mpc``, ``mpc-nl``) for ``task``
    under the belief ``model``; ``mpc_options`` override fields (``friction``: bool)."""
    if name not in MPC_CANDIDATES:
        raise ValueError(f"candidate: {name!r} is not an MPC candidate (choose from {', '.join(MPC_CANDIDATES)})")
    opts = {"horizon": 2.0, "friction": name != "mpc-nl", "s_min": 0.0, "q_diag": FAST_WEIGHTS, "r": 0.1,
            "slack_weight": TUNED_SLACK_WEIGHT}
    if name == "mpc":
        opts |= {"iter_budget": MPC_ITER_BUDGET, "state_steps": MPC_STATE_STEPS}
    opts.update(mpc_options or {})
    friction = shear_model(model.system) if opts.pop("friction") else None
    n_steps = int(round(opts["horizon"] / task.control_period))
    opts.setdefault("blocks", default_blocks(n_steps))
    return MPCConfig(length=model.length, dt=task.control_period, a_max=task.limits.a_max,
                     v_max=task.limits.v_max, friction=friction, **opts)


def _stabilizer(name: str, task: Task, model: ControllerModel, mpc_options: dict | None):
    if name in ("lqr", "lqr-noint"):
        return make_stabilizer(name, model.system, a_max=task.limits.a_max, length=model.length,
                               target_world=task.target_world)
    cfg = mpc_config(name, task, model, mpc_options)
    if name == "mpc-nl":
        return NonlinearMPC(cfg, target_world=task.target_world, solver="sqp")
    return LinearMPC(cfg, target_world=task.target_world, name=name)


def build(name: str, task: Task, model: ControllerModel, mpc_options: dict | None = None) -> tuple[Controller, dict]:
    """The candidate ``name`` for ``task`` under the belief ``model`` (no loop wrapper).

    Returns ``(controller, info)`` with ``info``: ``move`` (kind), ``t_arrival`` (s, end of
    the planned move on the control grid), ``stabilizer`` (name or ``None``), ``period``
    (the believed swing period, s) and ``length`` (the believed model length, m).
    """
    if name not in PARTS:
        raise ValueError(f"candidate: unknown candidate {name!r} (choose from {', '.join(PARTS)})")
    move_kind, stab = PARTS[name]
    P = task.control_period
    if move_kind == "fastest":
        from ..fastest import grid_move

        move = grid_move(believed_system(model), task.distance, task.limits, P, FASTEST_ROBUST_OFFSET)
    else:
        move = make_move(move_kind, task.distance, task.limits, model.period, P)
    ff = Feedforward(move, P, name=move_kind if move_kind in ("mintime", "fastest") else f"ruckig-{move_kind}")
    info = {"move": move_kind, "t_arrival": ff.duration, "stabilizer": stab, "period": model.period,
            "length": model.length}
    if stab is None:
        return ff, info
    stabilizer = _stabilizer(stab, task, model, mpc_options)
    if any(model.tray_rest_xy):
        stabilizer = RestOffset(stabilizer, model.tray_rest_xy)
    ctrl = Schedule([(0.0, ff), (ff.duration, stabilizer)])
    ctrl.name = name
    return ctrl, info


def believed_system(model: ControllerModel) -> TraySystem:
    """The tray a planner on the full model believes: the model's system with its rope length
    scaled by ``length_scale``."""
    return model.system if model.length_scale == 1 else model.system.with_(length=model.system.length * model.length_scale)


def wrap_loop(ctrl: Controller, loop: str, task: Task, seed: int = 0, noise_std: float = NOISE_STD,
              smoothing: float = 0.3, estimator: Estimator | None = None,
              latency: int = 0) -> tuple[Controller, Timed]:
    """Put ``ctrl`` in its loop; returns the outer controller and the :class:`Timed` layer.

    ``ideal``: zero-order hold at the control period with exact measurements.
    ``hardware``: the base is velocity-controlled at the control period
    (:class:`~traydesign.controllers.base.VelocityCommandLoop`, clamped to the task's a/v
    limits) and the tray is measured with ``noise_std`` (m) position noise, its velocity by
    finite differences plus smoothing: ``estimator`` (e.g. :func:`hardware_estimator`), or an
    exponential smoothing of weight ``smoothing`` if ``None`` (:class:`Measured`, seeded);
    ``latency``: the tray measurement arrives that many control periods late (:class:`Delayed`).
    """
    if loop not in LOOPS:
        raise ValueError(f"loop: unknown loop {loop!r} (choose from {', '.join(LOOPS)})")
    timed = Timed(ctrl)
    if loop == "ideal":
        return Sampled(timed, task.control_period), timed
    meas = Measured(timed, noise_std=noise_std, smoothing=smoothing, seed=seed, estimator=estimator)
    if latency:
        meas = Delayed(meas, latency)
    return VelocityCommandLoop(meas, task.control_period, task.limits.a_max, task.limits.v_max), timed
