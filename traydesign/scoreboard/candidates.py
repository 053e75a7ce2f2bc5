"""The scoreboard's candidates: a move, then (optionally) a stabilizer switched on at arrival.

Every candidate solves the same :class:`Task` -- move the pivot from the origin by ``distance``
along +x under the same :class:`~traydesign.controllers.shaping.MotionLimits` and leave the tray
at rest there -- and runs on the base's control grid (25 Hz).  A candidate is a
:class:`Candidate`: a :class:`Move` and a :class:`Stabilizer` (or none), each a small frozen
object of one kind.  Its name (``ruckig-zv+mpc``; what configs, the command line and the report
say) is derived from the two, and :meth:`Candidate.parse` reads one back.

Moves (:class:`MoveKind`):

* ``plain`` (``ruckig``)          the time-optimal ruckig move;
* ``zv``, ``zvd`` (``ruckig-zv``, ``ruckig-zvd``)  the move shaped with ZV / ZVD impulses at
  the identified swing period;
* ``scurve`` (``ruckig-scurve``)  the period-matched S-curve (move averaged over one period);
* ``mintime``                     the minimum-time move planned on the candidate's model on the
  control grid (IPOPT on the spherical pendulum of the believed length, same v/a/j limits,
  tray at rest on arrival) from the tray's measured state at the start;
* ``fastest``                     the fastest move that keeps the friction margin on the
  believed tray and on the object displaced by :data:`FASTEST_ROBUST_OFFSET` ahead and behind
  (contact forces in the OCP, on the control grid, same v/a/j limits), from the measured start;
* ``fastest-cal``                 the ``fastest`` plan at the rope length a calibration at rest
  measured (:meth:`ControllerModel.calibrated`: the tray centre's distance from the pivot, to the
  nearest :data:`CALIBRATED_LENGTH_STEP`), its stabilizer designed on that length too: the
  length the candidate is told is replaced by the one the loop measures;
* ``mintime-replan``, ``fastest-replan``  the same plans, re-planned while they run: every few
  periods the rest of the move is solved again from the measured state
  (:class:`~traydesign.scoreboard.replan.Replanning`, the shrinking horizon of
  :mod:`traydesign.planner.replan` on the believed length; a re-plan that misses its deadline
  leaves the plan in force).

The two planned moves are solved by the planners (:mod:`traydesign.scoreboard.plans`) from the
start the belief carries (:attr:`ControllerModel.start`) and handed to :func:`build` as
``plan``; the others are made here and do not look at the start.

Stabilizers (:class:`StabilizerKind`): ``lqr`` the paper's integral LQR, ``lqr-noint`` the LQR
without the integral, ``mpc`` the constrained linear MPC with this project's tuned weights
(:data:`~traydesign.controllers.mpc.FAST_WEIGHTS`, friction surrogate on; in a noisy loop with its
near-rest schedule, :func:`~traydesign.scoreboard.loop.loop_mpc_options`), ``mpc-nl`` the same
MPC on the nonlinear spherical model (:class:`~traydesign.controllers.mpc.NonlinearMPC`, SQP, no
friction surrogate).  A plain move with a stabilizer is named by the stabilizer alone (``lqr``).

A candidate only sees a :class:`ControllerModel` -- what the designer believes about the tray
(possibly wrong), and the tray's rest as a calibration at rest measured it (an object off the
centre tilts the hanging tray; the stabilizers take that hang as their rest) -- never the
simulated system.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np

from ..controllers import make_stabilizer
from ..controllers.base import Controller, Schedule
from ..controllers.measurement import RestOffset, rest_offset
from ..controllers.mpc import (FAST_WEIGHTS, TUNED_SLACK_WEIGHT, LinearMPC, MPCConfig, NonlinearMPC, default_blocks,
                               shear_model)
from ..controllers.shaping import Feedforward, GridMove, MotionLimits, make_move, swing_period
from ..params import GRAVITY, TraySystem
from ..planner.model import REST, TrayStart

#: CoM offset (m) the ``fastest`` plans are robust to (the object ahead and behind its place)
FASTEST_ROBUST_OFFSET = 0.05
#: m, the calibrated candidates plan at the measured rope length rounded to this step: a table of
#: plans, one a centimetre (a Monte Carlo over a rope 0.8-1.2 times 0.3 m needs 13), the residual
#: length error at most half a step (1.7 % of 0.3 m; the stabilizer damps what it leaves)
CALIBRATED_LENGTH_STEP = 0.01
#: the linear MPC's real-time shape (``traydesign bench --sections codegen-mpc`` measures it): the
#: soft speed and friction rows only at the input blocks' ends (576 QP rows instead of 1,088,
#: so a daqp iteration, which scans every row, costs about half; the scoreboard's results are
#: the same to 1e-6), and at most 40 daqp iterations per step.  A cold first solve needs 100-200
#: iterations on an aggressive start (then 1-20 a step at 25 Hz), so it is spread over 2-4 steps,
#: the LQR fallback commanding meanwhile, and no step's solve runs away
MPC_STATE_STEPS = "blocks"
MPC_ITER_BUDGET = 40
#: a handed-in plan must end this close (m) to the task's distance
PLAN_FIT_TOL = 1e-3


@dataclass(frozen=True)
class Task:
    """Rest-to-rest pivot move of ``distance`` (m) along +x (world) under ``limits``, on a
    control grid of ``control_period`` (s)."""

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
        """The pivot's target (3,) m, world frame."""
        return np.array([self.distance, 0.0, 0.0])


@dataclass(frozen=True)
class ControllerModel:
    """What a candidate believes: the tray ``system`` (its period is identified from it), a
    ``length_scale`` applied to every model length (1.2 = the model is 20 % too long), and
    ``tray_rest_xy`` (m, world frame): the tray centre's horizontal offset from the pivot
    measured with the tray hanging at rest before the task, which the stabilizers take as their
    rest (:class:`~traydesign.controllers.measurement.RestOffset`; nonzero when the object sits
    off the centre); and ``start``, the tray's state at the task's start as the loop measured it
    (:class:`~traydesign.planner.model.TrayStart`, relative to that rest), from which the planned
    moves are planned (the others ignore it); ``tray_rest_distance`` (m), the tray centre's
    distance from the pivot that calibration measured (``None``: not measured), from which the
    calibrated candidates take the rope length (:meth:`calibrated`)."""

    system: TraySystem
    length_scale: float = 1.0
    tray_rest_xy: tuple[float, float] = (0.0, 0.0)
    start: TrayStart = REST
    tray_rest_distance: float | None = None

    def __post_init__(self):
        if not (math.isfinite(self.length_scale) and self.length_scale > 0):
            raise ValueError(f"length_scale must be positive, got {self.length_scale}")
        if not isinstance(self.start, TrayStart):
            raise ValueError(f"start must be a TrayStart, got {self.start!r}")
        object.__setattr__(self, "tray_rest_xy", rest_offset("tray_rest_xy", self.tray_rest_xy))
        d = self.tray_rest_distance
        if d is not None:
            if isinstance(d, bool) or not isinstance(d, (int, float)) or not math.isfinite(d) or d <= 0:
                raise ValueError(f"tray_rest_distance must be a positive distance (m) or None, got {d!r}")
            object.__setattr__(self, "tray_rest_distance", float(d))

    @property
    def period(self) -> float:
        """Believed swing period (s) for a move along x: the identified period scaled by
        ``sqrt(length_scale)`` (the period of a pendulum of the scaled length)."""
        return swing_period(self.system, (1.0, 0.0, 0.0)) * math.sqrt(self.length_scale)

    @property
    def length(self) -> float:
        """Believed equivalent pendulum length (m): ``g (T / 2 pi)^2`` of :attr:`period`."""
        return GRAVITY * (self.period / (2 * math.pi)) ** 2

    @property
    def believed_system(self) -> TraySystem:
        """The tray a planner on the full model believes: the system with its rope length scaled
        by ``length_scale``."""
        if self.length_scale == 1:
            return self.system
        return self.system.with_(length=self.system.length * self.length_scale)

    @property
    def measured_length(self) -> float | None:
        """The rope length (m) the calibration at rest measured, ``None`` if it measured no
        distance: the tray centre hangs :attr:`tray_rest_distance` from the pivot, the rope length
        plus half the (known) tray thickness below the rope's end, whatever the tilt."""
        if self.tray_rest_distance is None:
            return None
        return self.tray_rest_distance - self.system.tray.thickness / 2

    def calibrated(self) -> "ControllerModel":
        """The belief with the measured rope length (:attr:`measured_length`) rounded to
        :data:`CALIBRATED_LENGTH_STEP` in place of the believed one (``length_scale`` 1: the
        measurement replaces what the candidate was told); itself if nothing was measured.
        ``ValueError`` if the measurement leaves no rope."""
        measured = self.measured_length
        if measured is None:
            return self
        length = round(round(measured / CALIBRATED_LENGTH_STEP) * CALIBRATED_LENGTH_STEP, 9)
        if length <= 0:
            raise ValueError(f"tray_rest_distance: {self.tray_rest_distance:g} m leaves no rope below the pivot")
        system = self.system if length == self.system.length else self.system.with_(length=length)
        return ControllerModel(system, 1.0, self.tray_rest_xy, self.start, self.tray_rest_distance)


# --------------------------------------------------------------------------- parts
class MoveKind(Enum):
    """How a candidate's move is made (see the module docstring)."""

    PLAIN = "plain"
    ZV = "zv"
    ZVD = "zvd"
    SCURVE = "scurve"
    MINTIME = "mintime"
    FASTEST = "fastest"


class StabilizerKind(Enum):
    """The stabilizer a candidate switches on at arrival (see the module docstring)."""

    LQR = "lqr"
    LQR_NOINT = "lqr-noint"
    MPC = "mpc"
    MPC_NL = "mpc-nl"


@dataclass(frozen=True)
class Move:
    """A candidate's move of one :class:`MoveKind`; a planned one re-planned while it runs if
    ``replan``."""

    kind: MoveKind
    replan: bool = False
    calibrated: bool = False

    def __post_init__(self):
        if self.replan and not self.planned:
            raise ValueError(f"move: only a planned move re-plans, not {self.kind.value!r}")
        if self.calibrated and not self.planned:
            raise ValueError(f"move: only a planned move is planned on the calibrated length, not {self.kind.value!r}")

    @property
    def planned(self) -> bool:
        """True if a planner solves it (the plan is handed to :func:`build`)."""
        return self.kind in (MoveKind.MINTIME, MoveKind.FASTEST)

    @property
    def name(self) -> str:
        """Its part of a candidate's name: ``ruckig``, ``ruckig-zv``, ..., ``mintime``, ``fastest``,
        ``fastest-cal``, ``mintime-replan``, ``fastest-replan``."""
        if self.planned:
            return self.kind.value + ("-cal" if self.calibrated else "") + ("-replan" if self.replan else "")
        return "ruckig" if self.kind is MoveKind.PLAIN else f"ruckig-{self.kind.value}"

    def make(self, task: Task, model: ControllerModel, plan: GridMove | None = None):
        """The move for ``task`` under the belief ``model``: the handed-in ``plan`` (a solved
        :class:`~traydesign.controllers.shaping.GridMove` on the task's grid and distance) for a
        planned move, else the (shaped) ruckig move at the believed swing period."""
        if not self.planned:
            if plan is not None:
                raise ValueError(f"plan: the {self.name} move is not planned and takes no plan")
            return make_move(self.kind.value, task.distance, task.limits, model.period, task.control_period)
        if plan is None:
            raise ValueError(f"plan: the {self.name} move is solved by a planner; pass its plan "
                             "(traydesign.scoreboard.solve_plan)")
        if not isinstance(plan, GridMove):
            raise ValueError(f"plan: expected a solved GridMove for the {self.name} move, got {plan!r}")
        if abs(plan.step - task.control_period) > 1e-12 or abs(plan.distance - task.distance) > PLAN_FIT_TOL:
            raise ValueError(f"plan: a plan of {plan.distance:g} m on a {plan.step:g} s grid does not fit the task "
                             f"({task.distance:g} m on a {task.control_period:g} s grid)")
        return plan


@dataclass(frozen=True)
class Stabilizer:
    """A candidate's stabilizer of one :class:`StabilizerKind`."""

    kind: StabilizerKind

    @property
    def name(self) -> str:
        return self.kind.value

    @property
    def is_mpc(self) -> bool:
        return self.kind in (StabilizerKind.MPC, StabilizerKind.MPC_NL)

    def mpc_config(self, task: Task, model: ControllerModel, mpc_options: dict | None = None) -> MPCConfig:
        """The :class:`~traydesign.controllers.mpc.MPCConfig` of this MPC stabilizer for ``task``
        under the belief ``model``; ``mpc_options`` override fields (``friction``: bool)."""
        if not self.is_mpc:
            raise ValueError(f"stabilizer: {self.name!r} is not an MPC")
        opts = {"horizon": 2.0, "friction": self.kind is not StabilizerKind.MPC_NL, "s_min": 0.0,
                "q_diag": FAST_WEIGHTS, "r": 0.1, "slack_weight": TUNED_SLACK_WEIGHT}
        if self.kind is StabilizerKind.MPC:
            opts |= {"iter_budget": MPC_ITER_BUDGET, "state_steps": MPC_STATE_STEPS}
        opts.update(mpc_options or {})
        friction = shear_model(model.system) if opts.pop("friction") else None
        n_steps = int(round(opts["horizon"] / task.control_period))
        opts.setdefault("blocks", default_blocks(n_steps))
        return MPCConfig(length=model.length, dt=task.control_period, a_max=task.limits.a_max,
                         v_max=task.limits.v_max, friction=friction, **opts)

    def make(self, task: Task, model: ControllerModel, mpc_options: dict | None = None) -> Controller:
        """The stabilizer for ``task`` under the belief ``model``, taking the model's measured
        rest (``tray_rest_xy``) as its rest."""
        if self.is_mpc:
            cfg = self.mpc_config(task, model, mpc_options)
            if self.kind is StabilizerKind.MPC_NL:
                stab = NonlinearMPC(cfg, target_world=task.target_world, solver="sqp")
            else:
                stab = LinearMPC(cfg, target_world=task.target_world, name=self.name)
        else:
            stab = make_stabilizer(self.name, model.system, a_max=task.limits.a_max, length=model.length,
                                   target_world=task.target_world)
        return RestOffset(stab, model.tray_rest_xy) if any(model.tray_rest_xy) else stab


@dataclass(frozen=True)
class Candidate:
    """A :class:`Move`, then the :class:`Stabilizer` switched on at arrival (``None``: open loop)."""

    move: Move
    stabilizer: Stabilizer | None = None

    @property
    def name(self) -> str:
        """The name configs, the command line and the report use (``ruckig-zv+mpc``)."""
        if self.stabilizer is None:
            return self.move.name
        if self.move.kind is MoveKind.PLAIN:
            return self.stabilizer.name
        return f"{self.move.name}+{self.stabilizer.name}"

    def belief(self, model: ControllerModel) -> ControllerModel:
        """What this candidate designs on under the belief ``model``: the calibrated belief
        (:meth:`ControllerModel.calibrated`) for a calibrated move, else ``model``."""
        return model.calibrated() if self.move.calibrated else model

    @staticmethod
    def parse(name: str) -> "Candidate":
        """The candidate called ``name`` (one of :data:`NAMES`); ``ValueError`` otherwise."""
        found = _BY_NAME.get(name) if isinstance(name, str) else None
        if found is None:
            raise ValueError(f"candidate: unknown candidate {name!r} (choose from {', '.join(NAMES)})")
        return found


def _field(*pairs: tuple[MoveKind | Move, StabilizerKind | None]) -> tuple[Candidate, ...]:
    return tuple(Candidate(m if isinstance(m, Move) else Move(m), None if s is None else Stabilizer(s))
                 for m, s in pairs)


_M, _S = MoveKind, StabilizerKind
#: every candidate, in the scoreboard's order
FIELD: tuple[Candidate, ...] = _field(
    (_M.PLAIN, _S.LQR), (_M.PLAIN, _S.LQR_NOINT), (_M.PLAIN, _S.MPC), (_M.PLAIN, _S.MPC_NL),
    (_M.PLAIN, None), (_M.ZV, None), (_M.ZVD, None), (_M.SCURVE, None),
    (_M.ZV, _S.LQR), (_M.ZVD, _S.LQR), (_M.ZV, _S.MPC),
    (_M.MINTIME, None), (_M.MINTIME, _S.LQR), (_M.MINTIME, _S.MPC),
    (_M.FASTEST, _S.MPC), (Move(_M.FASTEST, calibrated=True), _S.MPC),
    (Move(_M.MINTIME, replan=True), _S.MPC), (Move(_M.FASTEST, replan=True), _S.MPC))
_BY_NAME = {c.name: c for c in FIELD}
NAMES = tuple(_BY_NAME)  #: every candidate's name
#: the candidates a scoreboard or a Monte Carlo may run (the ``fastest`` family among them: each of
#: its plans is a robust contact-force OCP of 20-90 s here, solved once per belief, start and distance)
CANDIDATES = NAMES
#: the re-planning candidates (a re-planner of each plan is built for every run, 1-2 s)
REPLAN_CANDIDATES = tuple(c.name for c in FIELD if c.move.replan)


def build(candidate: Candidate, task: Task, model: ControllerModel, mpc_options: dict | None = None, *,
          plan: GridMove | None = None) -> tuple[Controller, dict]:
    """``candidate`` for ``task`` under the belief ``model`` (no loop wrapper; see
    :func:`~traydesign.scoreboard.loop.wrap_loop`).  ``plan``: the solved move of a planned
    candidate (:func:`~traydesign.scoreboard.plans.solve_plan`), ``None`` for the others;
    ``mpc_options`` override the MPC's settings.

    Returns ``(controller, info)`` with ``info``: ``move`` (kind), ``t_arrival`` (s, end of
    the move on the control grid), ``stabilizer`` (name or ``None``), ``period`` (the believed
    swing period, s) and ``length`` (the believed model length, m); for a re-planning move also
    ``replanning``, its :class:`~traydesign.scoreboard.replan.Replanning` (whose log a run fills).
    """
    if not isinstance(candidate, Candidate):
        raise TypeError(f"candidate: expected a Candidate (Candidate.parse(name)), got {candidate!r}")
    model = candidate.belief(model)
    P = task.control_period
    move = candidate.move.make(task, model, plan)
    if candidate.move.replan:
        from ..planner.replan import ShrinkingHorizon
        from .replan import REPLAN, Replanning

        lim = task.limits
        replanner = ShrinkingHorizon(model.length, task.distance, P, len(move.accel), lim.a_max, lim.v_max, lim.j_max,
                                     REPLAN)
        ff = Replanning(move, replanner, P, model.tray_rest_xy, name=candidate.move.name)
    else:
        ff = Feedforward(move, P, name=candidate.move.name)
    stab = candidate.stabilizer
    info = {"move": candidate.move.kind.value, "t_arrival": ff.duration, "stabilizer": None if stab is None else stab.name,
            "period": model.period, "length": model.length}
    if candidate.move.replan:
        info["replanning"] = ff
    if stab is None:
        return ff, info
    ctrl = Schedule([(0.0, ff), (ff.duration, stab.make(task, model, mpc_options))])
    ctrl.name = candidate.name
    return ctrl, info
