"""The controller's hardware step as one pure CasADi ``Function`` (the thing that is code-generated).

A step runs once per base period (25 Hz on the robot).  It takes what the robot measures,
keeps everything it remembers in an explicit state vector, and returns the base velocity
command::

    (r_tray[3], r_pivot[3], yaw, dt, state[nx]) -> (v_world[3], v_base[3], state_next[nx], status)

What it does, in order (all world frame, z up, except ``v_base``):

1. Sanitize: measurements with NaN/inf or out of range (``|r| > POS_MAX``, ``|yaw| > YAW_MAX``,
   tray within ``L_MIN`` of the pivot) or a bad ``dt`` (NaN, ``<= 0`` or ``> DT_MAX``) select the
   *hold*: the velocity command ramps toward zero at the acceleration limit, the estimator and
   the integral are frozen, and the status is non-zero.  A corrupt state (non-finite or out of
   range) is re-initialized (status bit ``BAD_STATE``).  Every branch is a select
   (``if_else``), and invalid values are replaced before any arithmetic, so no NaN reaches the
   outputs.
2. Estimate (``StepOptions.estimator``), ``h`` the time since the stored previous positions.
   The pivot velocity is always the finite difference clamped to ``V_EST_MAX`` and exponentially
   smoothed with time constant ``tau`` (``alpha = h / (tau + h)``).  The tray: ``'ema'`` the same
   filter as the pivot; ``'holt'`` Holt's level + trend smoothing exactly as
   :meth:`traydesign.controllers.measurement.Estimator.update` (``position='smoothed'``):
   ``l = alpha p + (1 - alpha)(l_prev + h b_prev)``, ``b = beta (l - l_prev) / h + (1 - beta) b_prev``
   (``r_tray_prev`` holds ``l``, ``v_tray_hat`` holds ``b``), the level ``l`` is passed on as the
   tray position and ``b`` as its velocity.  The first valid step only stores the positions
   (status ``STARTUP``, command unchanged; holt: ``l = p``, ``b = 0`` as ``Estimator.initial``);
   the second seeds the ema with the raw difference (holt: runs the recursion from ``b = 0``).
   ``'kalman'``: the steady-state Kalman filter of
   :class:`traydesign.controllers.measurement.KalmanEstimator` (same formulas, its gain), on the
   tray centre's offset from the pivot per horizontal axis (state fields :data:`KALMAN_FIELDS`),
   its known input the commanded pivot acceleration over the time since the stored positions,
   ``(v_cmd - v_ref) / h`` (the velocity-controlled base ramps from the command in effect at the
   stored positions, ``v_ref``, to the last one sent); the tray position passed on is ``r_pivot
   + e + b`` (xy; z measured) and its velocity the pivot's plus ``e_dot`` (z from the rope).  A
   (re)start stores ``e = r_tray - r_pivot``, ``e_dot = b = 0`` as ``KalmanEstimator.initial``.
   A filter designed for a tray measurement ``d`` periods late keeps the pivot positions and
   commanded accelerations of the last ``d`` steps and predicts over them.
3. Control law: the reduced error state ``x' = [gamma, r - r_d, delta_xy, r_dot_xy,
   delta_dot_xy]`` of :class:`traydesign.controllers.lqr.LQRController` (same formulas: the
   measured unit vector from the pivot to the tray centre; the integral ``gamma`` of the pivot
   error, clamped to ``+-gamma_max``) goes into the law (``u = -K x'`` for the LQR).
4. Command: the acceleration is saturated to ``||u|| <= a_max``, integrated over ``dt`` into the
   velocity command, which is clamped to ``||v|| <= v_max`` (the same as
   :class:`traydesign.controllers.base.VelocityCommandLoop`).

A planned controller (:data:`PLANNED`: ``mintime+lqr``, ``mintime+mpc``, ``ruckig-zv+mpc``, ...,
the scoreboard's candidates with a move and a stabilizer) first plays its :class:`PlanSpec` --
the candidate's move in the scoreboard, as a table of velocity commands, one per period,
interpolated at the time into the move, along the direction from the first valid pivot
position to the target -- open loop from the first valid
step (status :data:`STATUS_PLAN`), if the target is the plan's distance away (within
:data:`PLAN_DISTANCE_TOL`; else :data:`STATUS_PLAN_SKIPPED` and the law alone).  The command
stays within ``a_max dt`` of the previous one; measurement dropouts do not stop the plan and
a bad dt counts as one nominal period.  The plan assumes the base starts at rest.  The law and its integral start when the plan
ends, as the scoreboard's schedule switches at arrival; the estimator runs throughout, so it
is warm at the hand-over.

A new controller plugs in by giving a :class:`LawSpec` (its law as a CasADi Function
``(x[10], z[nz]) -> (u[2], z_next[nz])``, ``z`` being the law's own memory, e.g. an MPC warm
start; an optional third output ``status`` holds the law's own status bits, e.g.
:data:`STATUS_QP_FAILED`, added to the step's status when the law's result is used).  The
built-in ``mpc`` is the controllers study's MPC, the law of its winner ``ruckig-zv+mpc``
(:mod:`traydesign.codegen.mpc_law`).
Controllers other than the built-in ones (:data:`BUILTIN`) are looked up as
``traydesign.controllers.<name>.codegen_law(system, a_max=..., period=..., **options)``
returning a :class:`LawSpec` or a dict of its fields without ``name`` (so the controller
module need not import this package: imports flow controllers -> codegen).  A law that is not SX-expandable (e.g. a solver call) makes the
step an MX Function; the LQR step is pure SX.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass, field, replace
from typing import Any

import casadi as ca
import numpy as np

from .. import limits as _limits
from ..controllers.kalman import transition
from ..controllers.lqr import GAMMA_MAX_DEFAULT, design_lqr
from ..controllers.measurement import VERTICAL_MIN, Estimator, KalmanEstimator, rest_offset
from ..controllers.shaping import Feedforward, GridMove, MotionLimits
from ..models import STATE_NAMES, model_length
from ..params import PRESETS, TraySystem
from ..scoreboard import (FASTEST_ROBUST_OFFSET, FIELD, NOISE_STD, Candidate, ControllerModel, MoveKind, Task,
                          hardware_estimator, near_rest_schedule, solve_candidate_plan)
from .law import (LAW_STATUS_CODES, STATUS_BAD_DT, STATUS_BAD_MEASUREMENT, STATUS_BAD_STATE, STATUS_CODES,
                  STATUS_OK, STATUS_PLAN, STATUS_PLAN_SKIPPED, STATUS_QP_FAILED, STATUS_QP_REINIT, STATUS_STARTUP,
                  LawSpec)
from .mpc_law import mpc_law

#: planned controllers (the scoreboard's candidates with a planned or shaped move and a
#: stabilizer: ``mintime+*``, ``fastest+mpc``, ``ruckig-zv+*``, ...): the move on the control grid,
#: then the law of their stabilizer
PLANNED = {c.name: c.stabilizer.name for c in FIELD if c.move.kind is not MoveKind.PLAIN and c.stabilizer is not None}
#: Built-in controllers (others are looked up as ``traydesign.controllers.<name>.codegen_law``).
BUILTIN = ("lqr", "lqr-noint", "mpc", *PLANNED)
DEFAULT_PLAN_DISTANCE = 1.0  #: m, the move a planned controller is generated for unless told
PLAN_DISTANCE_TOL = 0.01  #: m, the plan starts only if the target is this close to its distance away
PLAN_EPS = 1.0e-9  #: s, plan time within this of the plan's duration counts as the end

# --- validity bounds: a value outside is a bad measurement (or a corrupt state) -------------
POS_MAX = 1.0e4  #: m, largest accepted |component| of a measured position
YAW_MAX = 1.0e4  #: rad, largest accepted |yaw| (odometry yaw may be unwrapped)
DT_MAX = 1.0  #: s, longest accepted time since the last step (and longest finite-difference gap)
L_MIN = 1.0e-3  #: m, smallest accepted pivot-to-tray distance (the unit vector needs it)
REST_OFFSET_MAX = 0.5  #: m, largest calibrated rest offset of the tray centre (``StepOptions.tray_rest_xy``)
V_EST_MAX = 50.0  #: m/s, clamp of each component of a finite-difference velocity
STATE_BOUND = 1.0e6  #: largest |value| accepted in the integral / command / law-memory entries
A_EST_MAX = 100.0  #: m/s^2, clamp of each component of the commanded acceleration the Kalman filter predicts with


@dataclass(frozen=True)
class StateField:
    """One field of the step's state: ``name``, ``size`` (doubles), ``meaning`` (units, frame)
    and, for a common field, the ``bound`` a valid state keeps: ``b`` for ``|value_i| <= b``,
    ``(lo, hi)`` for a range (None: checked with its group, see :func:`_state_ok`)."""

    name: str
    size: int
    meaning: str
    bound: float | tuple[float, float] | None = None


#: Common state fields.  The state is these, then :data:`PLAN_FIELDS` (a planned controller),
#: :data:`KALMAN_FIELDS` (the Kalman estimator), then the law's memory ``z``
#: (:func:`state_layout`, the one place that orders them).
STATE_FIELDS = (
    StateField("phase", 1, "0: no stored position, 1: positions stored, 2: running (velocity estimate valid)",
               (0.0, 2.0)),
    StateField("target_set", 1, "1 once the target r_d is set (at init, or the first valid pivot position)",
               (0.0, 1.0)),
    StateField("target", 2, "target pivot position r_d, world xy, m", POS_MAX),
    StateField("r_tray_prev", 3, "tray centre at the last valid step, world, m", POS_MAX),
    StateField("r_pivot_prev", 3, "pivot at the last valid step, world, m", POS_MAX),
    StateField("v_tray_hat", 3, "smoothed tray velocity, world, m/s", V_EST_MAX),
    StateField("v_pivot_hat", 3, "smoothed pivot velocity, world, m/s", V_EST_MAX),
    StateField("gamma", 2, "integral of the pivot error r_xy - r_d, m s (clamped to +-gamma_max)", STATE_BOUND),
    StateField("v_cmd", 2, "velocity command sent at the last step, world xy, m/s", STATE_BOUND),
    StateField("t_gap", 1, "time accumulated over invalid steps since the stored positions, s", (0.0, DT_MAX)),
    StateField("yaw_prev", 1, "base yaw at the last valid step, rad", YAW_MAX),
)

#: State fields of a planned controller, between the common fields and the law memory.
PLAN_FIELDS = (
    StateField("plan_time", 1, "time into the planned move, s (0 before it starts; the law runs once it reaches "
                               "the plan's duration)"),
    StateField("plan_dir", 2, "unit direction of the move, world xy (start -> target; zero before it starts or if "
                              "it was skipped)"),
)

#: State fields of the Kalman tray estimator, after the common (and plan) fields.
#: ``kalman`` holds ``6 + 4 latency`` values: KalmanEstimator's state (n_states, 2) row by row.
KALMAN_FIELDS = (
    StateField("kalman", 6, "Kalman state [e_x, e_y, e_dot_x, e_dot_y, b_x, b_y] at the latest tray measurement: "
                            "the tray centre's swing offset from the pivot (m), its rate (m/s) and the rest offset "
                            "(m), world xy; with a latency of d periods then the d pivot positions (m) and the d "
                            "commanded accelerations (m/s^2) since that measurement, xy pairs, oldest first "
                            "(6 + 4 d values)"),
    StateField("v_ref", 2, "velocity command in effect at the stored positions (the pivot velocity then), world xy, "
                           "m/s"),
)

PIVOT_VELOCITY = ("measured", "command")
#: tray estimators of the step (see :class:`StepOptions`)
ESTIMATORS = ("ema", "holt", "kalman")


@dataclass(frozen=True)
class PlanSpec:
    """A planned move played before the law: ``velocity`` (N,) the base velocity command (m/s,
    along the move's direction) at the end of each of N control periods of ``period`` s (the
    last is 0: the move ends at rest; in between the command is interpolated linearly), for a
    move of ``distance`` (m).  ``parameters`` go to the manifest."""

    velocity: np.ndarray
    distance: float
    period: float
    parameters: dict = field(default_factory=dict)

    def __post_init__(self):
        v = np.asarray(self.velocity, float).ravel()
        if not v.size or not np.all(np.isfinite(v)):
            raise ValueError("plan: velocity must be a non-empty finite array")
        if not (math.isfinite(self.period) and self.period > 0):
            raise ValueError(f"plan: period must be positive, got {self.period}")
        if not (math.isfinite(self.distance) and self.distance > 2 * PLAN_DISTANCE_TOL):
            # a shorter plan would match targets at the start, where no direction is defined
            raise ValueError(f"distance must be more than {2 * PLAN_DISTANCE_TOL:g} m for a planned move, "
                             f"got {self.distance}")
        object.__setattr__(self, "velocity", v)

    @property
    def n(self) -> int:
        return int(self.velocity.size)

    @property
    def duration(self) -> float:
        return self.n * self.period


def plan_for(controller: str, system: TraySystem, options: "StepOptions", distance: float = DEFAULT_PLAN_DISTANCE,
             j_max: float | None = None, plan: GridMove | None = None) -> PlanSpec:
    """The plan of a :data:`PLANNED` controller: the scoreboard's move of its candidate -- the
    minimum-time move, the robust non-sliding one (``plan``: that move solved already, see
    :func:`traydesign.scoreboard.solve_plan`; else it is solved here), or the shaped ruckig move as
    its :class:`~traydesign.controllers.shaping.Feedforward` plays it -- for the nominal belief
    ``ControllerModel(system)`` over ``distance`` m, under the step's ``a_max``/``v_max`` and the
    jerk bound ``j_max`` (default that of :class:`~traydesign.controllers.shaping.MotionLimits`),
    on the step's period."""
    if controller not in PLANNED:
        raise ValueError(f"controller: {controller!r} has no planned move (planned: {', '.join(PLANNED)})")
    if not (isinstance(distance, (int, float)) and math.isfinite(distance) and distance > 2 * PLAN_DISTANCE_TOL):
        raise ValueError(f"distance must be more than {2 * PLAN_DISTANCE_TOL:g} m for a planned move, got {distance}")
    limits = MotionLimits(v_max=options.v_max, a_max=options.a_max,
                          **({} if j_max is None else {"j_max": j_max}))
    # the move takes at least distance / v_max: refuse a plan table too long before the solve
    n_min = distance / limits.v_max / options.period
    cap = _limits.PLAN_PERIODS
    if n_min > cap.value:
        raise ValueError(f"distance: {distance:g} m at v_max {limits.v_max:g} m/s takes at least {n_min:,.0f} periods "
                         f"of {options.period:g} s, above the limit of {cap.text()} ({cap.why})")
    candidate, task, model = Candidate.parse(controller), Task(float(distance), limits, options.period), ControllerModel(system)
    period, move_kind = model.period, candidate.move.kind
    if plan is None and candidate.move.planned:
        plan = solve_candidate_plan(candidate, task, model)
    move = candidate.move.make(task, model, plan)
    if move_kind is MoveKind.FASTEST:  # the scoreboard's robust non-sliding plan, same grid
        reach = getattr(move, "robust_offset_m", FASTEST_ROBUST_OFFSET)
        kind = (f"minimum-time non-sliding move robust to a {reach:.4g} m CoM offset along the move "
                "(traydesign.planner.solve_grid_move, IPOPT on the tray + object model with contact forces)")
    elif move_kind is MoveKind.MINTIME:
        kind = "minimum-time move (traydesign.planner.bounds.planned_transport, IPOPT on the spherical pendulum)"
    else:  # a shaped ruckig move, played period by period as the scoreboard's Feedforward plays it
        move = Feedforward(move, options.period)
        kind = (f"time-optimal ruckig move shaped by {move_kind.value.upper()} for the {period:.4g} s swing period "
                "(traydesign.controllers.shaping.make_move), its velocity at the end of each period")
    if candidate.move.replan:
        kind += ("; the scoreboard re-plans its rest from the measured state every few periods in Python "
                 "(traydesign.scoreboard.replan): that is not part of this step, which plays the plan as solved")
    v = move.velocity_at_ticks()
    v[-1] = 0.0  # rest-to-rest: the solver leaves ~1e-10 here
    return PlanSpec(v, float(distance), options.period, {
        "kind": kind,
        "distance_m": float(distance), "distance_tolerance_m": PLAN_DISTANCE_TOL, "n_periods": int(v.size), "duration_s": v.size * options.period,
        "swing_period_s": period, "v_max_mps": limits.v_max, "a_max_mps2": limits.a_max,
        "j_max_mps3": limits.j_max, "velocity_mps": v.tolist()})


@dataclass(frozen=True)
class StepOptions:
    """Parameters of the hardware loop around the law.

    ``period``: nominal base period (s; 0.04 = 25 Hz), used for the hold when ``dt`` is bad.
    ``a_max`` (m/s^2), ``v_max`` (m/s): command limits.  ``gamma_max``: anti-windup bound (m s).
    ``tau``: velocity smoothing time constant (s; 0 = raw finite difference).
    ``pivot_velocity``: ``'measured'`` (smoothed finite difference of the pivot) or
    ``'command'`` (the last velocity command: the base is velocity controlled) as ``r_dot``.
    ``estimator``: tray estimator, ``'ema'`` (finite difference smoothed with ``tau``, like the
    pivot) or ``'holt'`` (:class:`traydesign.controllers.measurement.Estimator` ``('holt',
    alpha, beta, 'smoothed')``: weights per sample ``alpha`` of the level, ``beta`` of the trend,
    both in (0, 1]; the level is the tray position); ``alpha``/``beta`` only with ``'holt'``.
    ``'kalman'``: the steady-state Kalman filter ``kalman`` (a
    :class:`traydesign.controllers.measurement.KalmanEstimator` designed at ``period``).
    ``estimator_source``: where the estimator came from (for the manifest; free text).
    ``tray_rest_xy``: the tray centre's horizontal offset from the pivot (m, world frame)
    measured with the tray hanging at rest, subtracted from every measured tray position, so the
    law's rest is the tray's own (an object off the centre tilts the tray at rest; see
    :class:`traydesign.controllers.measurement.RestOffset`); at most :data:`REST_OFFSET_MAX`.
    """

    period: float = 0.04
    a_max: float = 1.0
    v_max: float = 1.0
    gamma_max: float = GAMMA_MAX_DEFAULT
    tau: float = 0.02
    pivot_velocity: str = "measured"
    estimator: str = "ema"
    alpha: float | None = None
    beta: float | None = None
    estimator_source: str = "given"
    tray_rest_xy: tuple[float, float] = (0.0, 0.0)
    kalman: KalmanEstimator | None = None

    def __post_init__(self):
        for name in ("period", "a_max", "v_max", "gamma_max"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a positive number, got {val}")
        if self.period > DT_MAX:
            raise ValueError(f"period must be at most {DT_MAX} s, got {self.period}")
        if self.period < _limits.PERIOD_MIN.value:
            raise ValueError(f"period must be at least {_limits.PERIOD_MIN.text()} ({_limits.PERIOD_MIN.why}), "
                             f"got {self.period:g}")
        if not (math.isfinite(self.tau) and self.tau >= 0):
            raise ValueError(f"tau must be a non-negative number, got {self.tau}")
        object.__setattr__(self, "tray_rest_xy", rest_offset("tray_rest_xy", self.tray_rest_xy, REST_OFFSET_MAX))
        if self.pivot_velocity not in PIVOT_VELOCITY:
            raise ValueError(f"pivot_velocity: unknown source {self.pivot_velocity!r} "
                             f"(choose from {', '.join(PIVOT_VELOCITY)})")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator: unknown estimator {self.estimator!r} (choose from {', '.join(ESTIMATORS)})")
        if self.estimator == "holt":
            for name in ("alpha", "beta"):
                val = getattr(self, name)
                if not (isinstance(val, (int, float)) and not isinstance(val, bool) and math.isfinite(val)
                        and 0 < val <= 1):
                    raise ValueError(f"{name} must be in (0, 1] for the holt estimator, got {val}")
        else:
            for name in ("alpha", "beta"):
                if getattr(self, name) is not None:
                    raise ValueError(f"{name}: only the holt estimator takes {name} (ema uses tau)")
        if self.estimator == "kalman":
            if not isinstance(self.kalman, KalmanEstimator):
                raise ValueError("kalman: the kalman estimator needs a KalmanEstimator (kalman=...)")
            if abs(self.kalman.period - self.period) > 1e-12:
                raise ValueError(f"kalman: designed for a period of {self.kalman.period:g} s, the step runs at "
                                 f"{self.period:g} s")
        elif self.kalman is not None:
            raise ValueError("kalman: only the kalman estimator takes a KalmanEstimator")

    def tray_estimator(self) -> Estimator | None:
        """The :class:`~traydesign.controllers.measurement.Estimator` the step's holt estimator
        reproduces (``None`` for ``'ema'``, whose weight depends on ``h`` through ``tau``; the
        :class:`~traydesign.controllers.measurement.KalmanEstimator` for ``'kalman'``)."""
        if self.estimator == "kalman":
            return self.kalman
        if self.estimator != "holt":
            return None
        return Estimator("holt", float(self.alpha), float(self.beta), "smoothed")

    def kalman_text(self) -> str:
        """One paragraph on the Kalman tray estimator for the API header (plain text; empty
        unless ``estimator`` is ``'kalman'``)."""
        if self.estimator != "kalman":
            return ""
        kf = self.kalman
        k0, k1, k2 = kf.gain
        return (f"Tray: steady-state Kalman filter of the linearized swing per world axis x, y "
                f"(traydesign.controllers.measurement.KalmanEstimator): state [e, e_dot, b] (field kalman), e the "
                f"tray centre's offset from the pivot, b its rest offset; e_ddot = -omega^2 e - coupling u with "
                f"omega = {kf.omega:.6g} rad/s, coupling = {kf.coupling:g}, u the commanded pivot acceleration "
                f"(v_cmd - v_ref) / h; predict with the exact zero-order hold over h, correct with the innovation "
                f"nu = (r_tray - r_pivot) - e - b and the gain K = ({k0:.6g}, {k1:.6g}, {k2:.6g}) (designed for "
                f"{1e3 * kf.sigma:g} mm noise at {kf.period:g} s, process noise q = {kf.q:.3g} m^2/s^3).  The tray "
                "position used is r_pivot + e + b (z measured), its velocity the pivot's plus e_dot (z from the "
                "rope: the tray centre moves on a sphere about the pivot)."
                + (f"  The tray measurement is taken as {kf.latency} periods old: the filter runs at its time and "
                   "predicts forward over the stored pivot positions and commanded accelerations since."
                   if kf.latency else "") + f"  Source: {self.estimator_source}.")

    def estimator_dict(self) -> dict[str, Any]:
        """The tray estimator for the manifest (SI units)."""
        if self.estimator == "holt":
            return {"kind": "holt", "alpha": self.alpha, "beta": self.beta, "position": "smoothed (level)",
                    "source": self.estimator_source}
        if self.estimator == "kalman":
            kf = self.kalman
            return {**kf.as_dict(), "gain": kf.gain.tolist(), "position": "r_pivot + e + b (filtered)",
                    "input": "commanded pivot acceleration (v_cmd - v_ref) / h", "source": self.estimator_source}
        return {"kind": "ema", "tau_s": self.tau, "alpha": f"h / (tau + h) ({self.period / (self.tau + self.period):.6g}"
                f" at the period)", "position": "raw", "source": self.estimator_source}


def designs_noise(controller: str, estimator: str | None) -> bool:
    """Whether a step designs its tray estimator for a given noise: the estimator an ``mpc`` (or
    planned ``+mpc``) gets by default (``estimator`` None) or a ``kalman`` one."""
    return estimator == "kalman" or (estimator is None and PLANNED.get(controller, controller) == "mpc")


def default_options(controller: str, system: TraySystem, noise_std: float | None = None,
                    **overrides) -> StepOptions:
    """The default :class:`StepOptions` of ``controller`` (the CLI's defaults).

    ``mpc``: unless ``overrides`` name an ``estimator``, the tray estimator of the controllers
    study's hardware loop, :func:`traydesign.scoreboard.hardware_estimator` at the
    step's period for the system's preset (``'paper'`` when the system is not a preset), so the
    deployed MPC filters the tray as the scoreboard's MPC did.  Other controllers: ``ema``
    with ``tau`` = 0.02 s.  ``overrides`` are :class:`StepOptions` fields; ``estimator='kalman'``
    without a ``kalman`` takes :func:`rule_kalman` for the system at the period.

    ``noise_std`` (m): the tray-position noise (each axis) those two choices are designed for;
    default the scoreboard hardware loop's :data:`traydesign.scoreboard.NOISE_STD`.  A loop whose
    noise is only known to lie in a band is best served by the band's top (what the Monte Carlo's
    loops are designed for, :mod:`studies.robustness`).
    """
    bad = sorted(set(overrides) - set(StepOptions.__dataclass_fields__))
    if bad:
        raise ValueError(f"{bad[0]}: not a step option")
    rule = PLANNED.get(controller, controller) == "mpc" and overrides.get("estimator") is None
    if noise_std is not None:
        top = _limits.NOISE_STD
        if isinstance(noise_std, bool) or not isinstance(noise_std, (int, float)) or not 0 < noise_std <= top.value:
            raise ValueError(f"noise_std must be in (0, {top.text()}] ({top.why}), got {noise_std!r}")
        if not designs_noise(controller, overrides.get("estimator")):
            raise ValueError("noise_std: only for the estimator an mpc gets by default or for the kalman estimator")
        if overrides.get("kalman") is not None:
            raise ValueError("noise_std: a given kalman estimator carries its own noise (sigma)")
    noise = float(NOISE_STD if noise_std is None else noise_std)
    if rule:
        overrides.pop("estimator", None)
        period = overrides.get("period", StepOptions.period)
        name = system.name if system.name in PRESETS else "paper"
        est = hardware_estimator(noise, float(period), name)
        src = (f"traydesign.scoreboard.hardware_estimator(noise_std={noise:g}, period={period:g}, "
               f"preset_name={name!r}) = {est.label()}")
        if est.kind == "kalman":
            overrides.update(estimator="kalman", kalman=est, estimator_source=src)
        elif est.kind == "holt" and est.position == "smoothed":
            if overrides.get("alpha") is not None or overrides.get("beta") is not None:
                raise ValueError("alpha: give --estimator holt with alpha/beta, or neither (scoreboard's estimator)")
            overrides.update(estimator="holt", alpha=est.alpha, beta=est.beta, estimator_source=src)
        elif est.kind == "ema":  # same filter: alpha = h / (tau + h) at h = period
            overrides.update(estimator="ema", tau=est.tau(float(period)), estimator_source=src)
        else:
            raise ValueError(f"estimator: the hardware loop's estimator {est.label()} is not supported by codegen "
                             f"(choose --estimator ema|holt)")
    else:
        overrides = {k: v for k, v in overrides.items() if v is not None or k in ("alpha", "beta")}
        if overrides.get("estimator") == "kalman" and overrides.get("kalman") is None:
            overrides["kalman"] = rule_kalman(system, float(overrides.get("period", StepOptions.period)),
                                              noise_std=noise)
        overrides.setdefault("estimator_source", "default (ema, tau 0.02 s)" if "estimator" not in overrides
                             else "given")
    return StepOptions(**overrides)


def rule_kalman(system: TraySystem, period: float, latency: int = 0, noise_std: float | None = None) -> KalmanEstimator:
    """The Kalman estimator the estimator rule picks among its Kalman family for ``system``
    (its identified swing frequency), the tray-position noise ``noise_std`` (m; default the
    hardware loop's), ``period`` (s) and the tray measurement's ``latency`` (periods)."""
    from ..controllers.measurement import choose_estimator
    from ..controllers.mpc import REST_SPEED

    omega = 2 * math.pi / ControllerModel(system).period
    noise = NOISE_STD if noise_std is None else noise_std
    return choose_estimator(noise, float(period), omega, REST_SPEED, grid=(), latency=latency)[0]


def default_law_options(controller: str, system: TraySystem, options: StepOptions,
                        noise_std: float | None = None) -> dict:
    """The law options an ``mpc`` (or a planned ``+mpc``) step takes from the loop its
    ``options`` describe, as the scoreboard's and the Monte Carlo's MPC do in the hardware loop:
    the near-rest schedule (:func:`traydesign.scoreboard.near_rest_schedule`) for the step's tray
    estimator (the Kalman filter or Holt's of ``options``; ``ema``: exponential smoothing with
    ``alpha = h / (tau + h)`` at the period) and the tray-position noise ``noise_std`` (m; default
    the Kalman filter's design noise, else the hardware loop's
    :data:`traydesign.scoreboard.NOISE_STD`), on the nominal belief of ``system``.  ``{}`` for
    other controllers.  The CLI and :func:`traydesign.codegen.codegen` with default options add
    them; a caller passing its own options adds them (or not) itself."""
    if PLANNED.get(controller, controller) != "mpc":
        return {}
    est = options.tray_estimator()
    if est is None:  # ema: the weight per sample at the step's period
        est = Estimator("ema", options.period / (options.tau + options.period))
    noise = noise_std if noise_std is not None else (options.kalman.sigma if options.estimator == "kalman"
                                                     else NOISE_STD)
    return near_rest_schedule(est, noise, options.period, ControllerModel(system))


@dataclass(frozen=True)
class StepSpec:
    """A built step: the Functions to generate and what the manifest and bindings need.

    ``step``: ``(r_tray, r_pivot, yaw, dt, state) -> (v_world, v_base, state_next, status)``.
    ``init``: ``(target[2], has_target, v0[2]) -> state``: the state after
    ``traydesign_ctrl_init``.  ``layout``: field name -> (offset, size).
    """

    controller: str
    step: ca.Function
    init: ca.Function
    options: StepOptions
    law: LawSpec
    layout: dict[str, tuple[int, int]]
    nx: int
    plan: PlanSpec | None = None

    @property
    def is_sx(self) -> bool:
        return self.step.is_a("SXFunction")

    def field(self, state: np.ndarray, name: str) -> np.ndarray:
        """The slice of ``state`` (..., nx) holding field ``name``."""
        o, n = self.layout[name]
        return np.asarray(state)[..., o:o + n]


# --- the LQR law -----------------------------------------------------------------------------
def lqr_law(system: TraySystem, integral: bool = True, q=1.0, r=0.1, length: float | None = None,
            length_model: str = "configured") -> LawSpec:
    """``u = -K x'`` with the gain of :func:`traydesign.controllers.lqr.design_lqr` (paper eq. 12).

    ``length`` overrides the model length (m); else ``model_length(system, length_model)``, as
    :func:`traydesign.controllers.make_stabilizer` does.
    """
    ell = model_length(system, length_model) if length is None else float(length)
    if not (math.isfinite(ell) and ell > 0):
        raise ValueError(f"length must be positive, got {ell}")
    design = design_lqr(ell, q, r, integral)
    x = ca.SX.sym("x", 10)
    z = ca.SX.sym("z", 0)
    xs = x if integral else x[2:]
    u = -ca.DM(design.K) @ xs
    fn = ca.Function("lqr_law", [x, z], [u, z], ["x", "z"], ["u", "z_next"])
    name = "lqr" if integral else "lqr-noint"
    return LawSpec(name, fn, np.zeros(0), integral,
                   parameters={"length_m": ell, "length_model": length_model if length is None else "given",
                               "Q_diag": np.diag(design.Q).tolist(), "R_diag": np.diag(design.R).tolist()},
                   gains={"K": design.K.tolist(), "states": list(design.states),
                          "closed_loop_eigenvalues_real": design.eigenvalues.real.tolist(),
                          "closed_loop_eigenvalues_imag": design.eigenvalues.imag.tolist()},
                   heap="none", reentrant=True,
                   notes="pure SX: straight-line arithmetic, work arrays sized at generation time",
                   description="Control law (paper eq. 12): u = -K x with the LQR gain K of controller.json.")


def law_for(name: str, system: TraySystem, options: StepOptions, **law_options) -> LawSpec:
    """The :class:`LawSpec` of controller ``name`` (a :data:`PLANNED` one: its stabilizer's)."""
    name = PLANNED.get(name, name)
    if name == "mpc":
        return mpc_law(system, a_max=options.a_max, v_max=options.v_max, period=options.period, **law_options)
    if name in BUILTIN:
        return lqr_law(system, integral=(name == "lqr"), **law_options)
    if not name or not all(c.isalnum() or c in "-_" for c in name):
        raise ValueError(f"controller: invalid name {name!r}")
    modname = f"traydesign.controllers.{name.replace('-', '_')}"
    try:
        mod = importlib.import_module(modname)
    except ModuleNotFoundError as exc:
        if exc.name != modname:  # the module exists but one of its imports is missing
            raise
        mod = None
    build = getattr(mod, "codegen_law", None)
    if build is None:
        raise ValueError(f"controller: unknown controller {name!r} (built in: {', '.join(BUILTIN)}; "
                         f"others need {modname}.codegen_law)")
    spec = build(system, a_max=options.a_max, period=options.period, **law_options)
    if isinstance(spec, dict):  # lets a controller module provide a law without importing codegen
        try:
            spec = LawSpec(name=name, **spec)
        except TypeError as exc:
            raise ValueError(f"controller: {modname}.codegen_law returned a bad dict ({exc})") from None
    if not isinstance(spec, LawSpec):
        raise ValueError(f"controller: {modname}.codegen_law must return a LawSpec or a dict of its fields")
    return spec


# --- symbolic helpers (work for SX and MX) ---------------------------------------------------
def _all(conds):
    out = conds[0]
    for c in conds[1:]:
        out = ca.logic_and(out, c)
    return out


def _within(v, bound):
    """1 if every entry of ``v`` has ``|v_i| <= bound`` (0 for NaN/inf: comparisons fail)."""
    return _all([ca.fabs(v[i]) <= bound for i in range(v.shape[0])])


def _sel(c, a, b):
    """``a`` where ``c`` else ``b``; the unselected side may be NaN/inf without harm."""
    return ca.if_else(c, a, b)


def _clamp(v, lo, hi):
    return ca.fmin(ca.fmax(v, lo), hi)


def _sat_norm(v, limit):
    """Scale ``v`` so that ``||v|| <= limit`` (direction kept; exact identity inside)."""
    n = ca.sqrt(ca.sumsqr(v))
    return v * (limit / ca.fmax(n, limit))


def reduced_state_function(sym=ca.SX) -> ca.Function:
    """The error state ``x'`` the law multiplies, from positions and (estimated) velocities.

    Inputs ``r_tray``, ``r_pivot``, ``v_tray``, ``v_pivot``, ``r_dot`` (3 each, world; ``r_dot``
    is the pivot velocity used as the state's ``r_dot``), ``gamma`` (2), ``target`` (2).
    Output ``x`` (10) in :data:`STATE_NAMES` order.  Same formulas as
    :func:`traydesign.controllers.lqr.measured_state` and ``LQRController.state_vector``.
    """
    r_t, r_p, v_t, v_p, r_dot = (sym.sym(n, 3) for n in ("r_tray", "r_pivot", "v_tray", "v_pivot", "r_dot"))
    gamma, target = sym.sym("gamma", 2), sym.sym("target", 2)
    d = r_t - r_p
    L = ca.sqrt(ca.sumsqr(d))
    delta = d / L
    rel = v_t - v_p
    delta_dot = (rel - delta * ca.dot(delta, rel)) / L
    x = ca.vertcat(gamma, r_p[:2] - target, delta[:2], r_dot[:2], delta_dot[:2])
    return ca.Function("reduced_state", [r_t, r_p, v_t, v_p, r_dot, gamma, target], [x],
                       ["r_tray", "r_pivot", "v_tray", "v_pivot", "r_dot", "gamma", "target"], ["x"])


def state_layout(nz: int, plan: bool = False, kalman_latency: int | None = None) -> dict[str, tuple[int, int]]:
    """Field name -> (offset, size): the common fields, the plan's (``plan``), the Kalman
    estimator's (``kalman_latency`` not None: its latency in periods), then the law's ``nz``."""
    layout, off = {}, 0
    kalman = () if kalman_latency is None else KALMAN_FIELDS
    for fd in STATE_FIELDS + (PLAN_FIELDS if plan else ()) + kalman:
        n = fd.size + 4 * kalman_latency if fd.name == "kalman" else fd.size
        layout[fd.name] = (off, n)
        off += n
    layout["z"] = (off, nz)
    return layout


def _plan_velocity(plan: PlanSpec, t):
    """The plan's velocity command (m/s) at time ``t`` (s) into the move: linear between the
    grid points ``k period`` (exactly the table there), zero outside ``(0, duration)``.  A sum
    of selects, one non-zero term (no solver, no lookup: plain arithmetic in the C)."""
    v = np.concatenate([[0.0], plan.velocity])
    P = plan.period
    out = 0
    for k in range(plan.n):
        if v[k] == 0.0 and v[k + 1] == 0.0:
            continue
        inside = ca.logic_and(t >= k * P, t < (k + 1) * P)
        out = out + ca.if_else(inside, float(v[k]) + (t - k * P) * float((v[k + 1] - v[k]) / P), 0.0)
    return out


def _plan_state_ok(plan: PlanSpec, t, d):
    """The plan fields are consistent: not started (t = 0, no direction), playing (0 < t <
    duration, a unit direction) or over (t = duration, a unit direction or none if skipped)."""
    T = plan.duration
    n2 = ca.sumsqr(d)
    unit = ca.fabs(n2 - 1.0) <= 1e-9
    none = n2 == 0
    return _all([_within(d, 1.0), ca.logic_or(ca.logic_or(
        ca.logic_and(t == 0, none), _all([t > 0, t < T - PLAN_EPS, unit])),
        ca.logic_and(t == T, ca.logic_or(unit, none)))])


# --- the step, stage by stage -----------------------------------------------------------------
# Each stage is one idea of the module docstring's list; the values flow between them in small
# records of symbolic expressions (SX or MX).  The state is read and written through the layout
# (:func:`state_layout`), the only place that orders its fields.


@dataclass(frozen=True)
class _Measured:
    """The step's inputs after sanitizing (stage 1): invalid values replaced before any
    arithmetic.  ``r_tray`` is relative to the calibrated rest; ``dt`` is the nominal period
    where the given one is bad.  The flags say what was valid."""

    r_tray: Any
    r_pivot: Any
    yaw: Any
    dt: Any
    valid: Any
    meas_ok: Any
    dt_ok: Any


@dataclass(frozen=True)
class _Estimate:
    """The estimator's output (stage 2): ``h`` the time since the stored positions, whether they
    count (``have_prev``) and the estimate runs (``running``); the pivot velocity, the tray's
    velocity and position (``r_tray``, for the law) and the position stored as the next previous
    (``level``: holt's level, else the raw one); the Kalman state after a correction
    (``kalman_next``) and after a (re)start (``kalman_start``), None for other estimators."""

    h: Any
    have_prev: Any
    running: Any
    v_pivot: Any
    v_tray: Any
    level: Any
    r_tray: Any
    kalman_next: Any = None
    kalman_start: Any = None


@dataclass(frozen=True)
class _Planned:
    """The planned move at this step (stage 2b): whether the plan plays now (``playing``), is not
    over yet (``pending``) or was skipped on this step (``skip``); the next plan fields and the
    plan's rate-limited command ``v_plan``."""

    playing: Any
    pending: Any
    skip: Any
    time_next: Any
    direction: Any
    v_plan: Any


@dataclass(frozen=True)
class _LawOut:
    """The law's result (stage 3): acceleration ``u``, its memory ``z_next``, its own status
    bits (None if it has none), the integral it saw and whether its result is used."""

    u: Any
    z_next: Any
    status: Any
    gamma: Any
    used: Any


def _zero(n: int):
    return ca.DM.zeros(n, 1)


def _blank(layout: dict[str, tuple[int, int]], z0) -> dict[str, Any]:
    """The blank state, field by field: zeros, the law's initial memory ``z0``.  The state of
    init without target at rest, and what a corrupt state is replaced by."""
    return {name: z0 if name == "z" else 0.0 if n == 1 else _zero(n) for name, (_, n) in layout.items()}


def _pack(layout: dict[str, tuple[int, int]], values: dict[str, Any]):
    """The state vector of ``values`` (field name -> expression) in layout order."""
    if set(values) != set(layout):
        raise RuntimeError(f"state fields {sorted(set(values) ^ set(layout))} not in both the layout and the values")
    return ca.vertcat(*(values[name] for name in layout))


def _field_ok(value, bound):
    """1 if ``value`` is within ``bound``: ``b`` for ``|v_i| <= b``, ``(lo, hi)`` for a range."""
    if isinstance(bound, tuple):
        lo, hi = bound
        return _within(value - (lo + hi) / 2, (hi - lo) / 2)
    return _within(value, bound)


def _kalman_state_ok(ks, v_ref, lat: int) -> list:
    """Checks of the Kalman fields: offsets and pivot positions, rates, commanded accelerations."""
    return ([_within(ks[0:2], POS_MAX), _within(ks[2:4], V_EST_MAX), _within(ks[4:6 + 2 * lat], POS_MAX),
             _within(v_ref, STATE_BOUND)] + ([_within(ks[6 + 2 * lat:], A_EST_MAX)] if lat else []))


def _state_ok(f: dict[str, Any], nz: int, plan: PlanSpec | None, lat: int | None):
    """1 if the state is valid: every common field within its bound, then the law's memory, the
    plan's fields, the Kalman fields (``lat`` its latency; None: no Kalman estimator)."""
    checks = [_field_ok(f[fd.name], fd.bound) for fd in STATE_FIELDS]
    checks += [_within(f["z"], STATE_BOUND)] if nz else []
    checks += [_plan_state_ok(plan, f["plan_time"], f["plan_dir"])] if plan is not None else []
    checks += _kalman_state_ok(f["kalman"], f["v_ref"], lat) if lat is not None else []
    return _all(checks)


def _restore(f: dict[str, Any], state_ok, blank: dict[str, Any], opt: StepOptions, nz: int) -> dict[str, Any]:
    """The previous state as the step uses it: a corrupt state restarts from the blank one, but a
    finite command is kept (clamped to ``v_max``) for continuity; the integral clamped."""
    prev = {name: _sel(state_ok, f[name], blank[name]) for name in f if name not in ("v_cmd", "z")}
    prev["v_cmd"] = _sat_norm(_sel(_within(f["v_cmd"], STATE_BOUND), f["v_cmd"], _zero(2)), opt.v_max)
    prev["gamma"] = _clamp(prev["gamma"], -opt.gamma_max, opt.gamma_max)
    prev["z"] = _sel(state_ok, f["z"], blank["z"]) if nz else f["z"]
    return prev


def _measure(r_t, r_p, yaw, dt, prev: dict[str, Any], opt: StepOptions) -> _Measured:
    """Stage 1: validity of the measurement and dt; invalid values replaced by the stored ones."""
    r_tm = r_t  # the measured tray position relative to its calibrated rest (the law's rest is its own hang)
    if any(opt.tray_rest_xy):
        r_tm = r_t - ca.DM([float(opt.tray_rest_xy[0]), float(opt.tray_rest_xy[1]), 0.0])
    pos_ok = ca.logic_and(_within(r_tm, POS_MAX), _within(r_p, POS_MAX))
    yaw_ok = ca.fabs(yaw) <= YAW_MAX
    dt_ok = ca.logic_and(dt > 0, dt <= DT_MAX)
    # replace invalid inputs before any arithmetic: no NaN/inf beyond this point
    r_ts = _sel(pos_ok, r_tm, prev["r_tray_prev"])
    r_ps = _sel(pos_ok, r_p, prev["r_pivot_prev"])
    d_len = ca.sqrt(ca.sumsqr(r_ts - r_ps))
    geom_ok = d_len >= L_MIN
    meas_ok = _all([pos_ok, yaw_ok, geom_ok])
    valid = ca.logic_and(meas_ok, dt_ok)
    r_ts = _sel(geom_ok, r_ts, r_ps + ca.DM([0.0, 0.0, -1.0]))  # any safe geometry; unused if invalid
    yaw_s = _sel(yaw_ok, yaw, prev["yaw_prev"])
    dts = _sel(dt_ok, dt, opt.period)
    return _Measured(r_ts, r_ps, yaw_s, dts, valid, meas_ok, dt_ok)


def _estimate(m: _Measured, prev: dict[str, Any], opt: StepOptions, lat: int) -> _Estimate:
    """Stage 2: the finite-difference pivot velocity (ema) and the tray estimate of ``opt.estimator``."""
    h = prev["t_gap"] + m.dt  # time since the stored positions
    have_prev = ca.logic_and(prev["phase"] > 0.5, h <= DT_MAX)  # a too old position does not count
    running = ca.logic_and(have_prev, prev["phase"] > 1.5)
    vp_raw = _clamp((m.r_pivot - prev["r_pivot_prev"]) / h, -V_EST_MAX, V_EST_MAX)
    alpha = h / (opt.tau + h)
    vp_hat = prev["v_pivot_hat"]
    vp_new = _sel(running, vp_hat + alpha * (vp_raw - vp_hat), vp_raw)
    base = {"h": h, "have_prev": have_prev, "running": running, "v_pivot": vp_new}
    if opt.estimator == "holt":
        return _Estimate(**base, **_tray_holt(m, prev, opt, h, running))
    if opt.estimator == "kalman":
        return _Estimate(**base, **_tray_kalman(m, prev, opt.kalman, lat, h, running, vp_new))
    vt_hat = prev["v_tray_hat"]  # ema: the pivot's filter on the tray's finite difference
    vt_raw = _clamp((m.r_tray - prev["r_tray_prev"]) / h, -V_EST_MAX, V_EST_MAX)
    vt_new = _sel(running, vt_hat + alpha * (vt_raw - vt_hat), vt_raw)
    return _Estimate(**base, v_tray=vt_new, level=m.r_tray, r_tray=m.r_tray)


def _tray_holt(m: _Measured, prev: dict[str, Any], opt: StepOptions, h, running) -> dict[str, Any]:
    """Holt's level + trend of the tray, per axis (``Estimator.update(kind='holt', position='smoothed')``)."""
    a_l, b_t = float(opt.alpha), float(opt.beta)
    rt_prev = prev["r_tray_prev"]
    trend_prev = _sel(running, prev["v_tray_hat"], _zero(3))  # after the stored first sample: b = 0
    level = a_l * m.r_tray + (1 - a_l) * (rt_prev + h * trend_prev)
    trend = b_t * (level - rt_prev) / h + (1 - b_t) * trend_prev
    # bounds only keep the state valid at absurd inputs (never active in operation)
    level = _clamp(level, -POS_MAX, POS_MAX)
    vt_new = _clamp(trend, -V_EST_MAX, V_EST_MAX)
    # the level is the tray position (the raw one if the level sits on the pivot)
    r_tray_est = _sel(ca.sqrt(ca.sumsqr(level - m.r_pivot)) >= L_MIN, level, m.r_tray)
    return {"v_tray": vt_new, "level": level, "r_tray": r_tray_est}


def _tray_kalman(m: _Measured, prev: dict[str, Any], kf: KalmanEstimator, lat: int, h, running,
                 vp_new) -> dict[str, Any]:
    """``KalmanEstimator.update`` per horizontal axis, the vertical from the rope (its track)."""
    r_ts, r_ps = m.r_tray, m.r_pivot
    ks_in = prev["kalman"]
    e_prev, b_prev = ks_in[0:2], ks_in[4:6]
    rate_prev = _sel(running, ks_in[2:4], _zero(2))  # after the stored first sample: e_dot = 0
    accel = _clamp((prev["v_cmd"] - prev["v_ref"]) / h, -A_EST_MAX, A_EST_MAX)  # the commanded pivot acceleration
    # the pivot positions and accelerations since the (latency periods old) tray measurement
    pivots = [ks_in[6 + 2 * i:8 + 2 * i] for i in range(lat)] + [r_ps[:2]]
    accels = [ks_in[6 + 2 * lat + 2 * i:8 + 2 * lat + 2 * i] for i in range(lat)] + [accel]
    p00, p01, p10, p11, g0, g1 = transition(kf.omega, h, kf.coupling, ca.cos, ca.sin)
    e_pred = p00 * e_prev + p01 * rate_prev + g0 * accels[0]
    r_pred = p10 * e_prev + p11 * rate_prev + g1 * accels[0]
    nu = (r_ts[:2] - pivots[0]) - e_pred - b_prev
    k0, k1, k2 = (float(k) for k in kf.gain)
    # bounds only keep the state valid at absurd inputs (never active in operation)
    e_new = _clamp(e_pred + k0 * nu, -POS_MAX, POS_MAX)
    rate_new = _clamp(r_pred + k1 * nu, -V_EST_MAX, V_EST_MAX)
    b_new = _clamp(b_prev + k2 * nu, -POS_MAX, POS_MAX)
    e_f, rate_f = e_new, rate_new
    for a in accels[1:]:  # forward from the measurement's time to now
        e_f, rate_f = p00 * e_f + p01 * rate_f + g0 * a, p10 * e_f + p11 * rate_f + g1 * a
    e_f, rate_f = _clamp(e_f, -POS_MAX, POS_MAX), _clamp(rate_f, -V_EST_MAX, V_EST_MAX)
    d_z = r_ts[2] - r_ps[2]
    d_xy = e_f + b_new
    rate_z = _sel(d_z <= -VERTICAL_MIN, -ca.dot(d_xy, rate_f) / ca.fmin(d_z, -VERTICAL_MIN), 0.0)
    level = ca.vertcat(r_ps[:2] + d_xy, r_ts[2])
    vt_new = _clamp(ca.vertcat(vp_new[:2] + rate_f, vp_new[2] + rate_z), -V_EST_MAX, V_EST_MAX)
    r_tray_est = _sel(ca.sqrt(ca.sumsqr(level - r_ps)) >= L_MIN, level, r_ts)
    ks_new = ca.vertcat(e_new, rate_new, b_new, *pivots[1:], *accels[1:])
    # KalmanEstimator.initial: the measured offset, the pivot history at the pivot, no acceleration
    ks_start = ca.vertcat(r_ts[:2] - r_ps[:2], _zero(4), *([r_ps[:2]] * lat), _zero(2 * lat))
    return {"v_tray": vt_new, "level": level, "r_tray": r_tray_est, "kalman_next": ks_new, "kalman_start": ks_start}


def _play_plan(plan: PlanSpec, prev: dict[str, Any], m: _Measured, target, opt: StepOptions) -> _Planned:
    """Stage 2b: the plan's velocity command at the time into the move, along the start -> target
    direction, open loop from the first valid step and rate-limited to ``a_max dt`` (identity at
    the nominal period); the law and its integral start when the plan ends, as the scoreboard's
    Schedule switches at arrival."""
    T = plan.duration
    t_in, dir_in, v_in = prev["plan_time"], prev["plan_dir"], prev["v_cmd"]
    dir_set = ca.sumsqr(dir_in) > 0.5
    to_go = target - m.r_pivot[:2]
    dist = ca.sqrt(ca.sumsqr(to_go))
    starting = _all([t_in == 0, ca.logic_not(dir_set), m.valid])
    match = ca.fabs(dist - plan.distance) <= PLAN_DISTANCE_TOL
    start = ca.logic_and(starting, match)
    skip = ca.logic_and(starting, ca.logic_not(match))  # the plan is for another move: law only
    direction = _sel(dir_set, dir_in, _sel(start, to_go / ca.fmax(dist, PLAN_DISTANCE_TOL), _zero(2)))
    pending = ca.logic_and(t_in < T - PLAN_EPS, ca.logic_not(skip))
    # neither a bad measurement nor a bad dt stops a started plan: it needs no measurement,
    # and a bad dt counts as one nominal period (m.dt), as the hold and the estimator assume
    playing = ca.logic_and(pending, ca.logic_or(dir_set, start))
    t_next = t_in + m.dt
    n_time = _sel(playing, _sel(t_next >= T - PLAN_EPS, T, t_next), _sel(skip, T, t_in))
    v_goal = direction * _plan_velocity(plan, t_next)
    v_plan = _sat_norm(v_in + _sat_norm(v_goal - v_in, opt.a_max * m.dt), opt.v_max)
    return _Planned(playing, pending, skip, n_time, direction, v_plan)


def _apply_law(sym, law: LawSpec, opt: StepOptions, state_ok, prev: dict[str, Any], m: _Measured, est: _Estimate,
               target, planned: _Planned | None) -> _LawOut:
    """Stage 3: the reduced error state into the law, where its result is used (valid, warm,
    no plan pending); a solver only runs where needed."""
    e = m.r_pivot[:2] - target
    gamma_in = prev["gamma"]
    gamma_new = _clamp(gamma_in + est.h * e, -opt.gamma_max, opt.gamma_max) if law.uses_integral else _zero(2)
    if planned is not None and law.uses_integral:  # the integral starts with the law
        gamma_new = _sel(planned.pending, _zero(2), gamma_new)
    r_dot = est.v_pivot if opt.pivot_velocity == "measured" else ca.vertcat(prev["v_cmd"], 0.0)
    x = reduced_state_function(sym)(est.r_tray, m.r_pivot, est.v_tray, est.v_pivot, r_dot, gamma_new, target)
    used = (_all([m.valid, est.have_prev, ca.logic_not(planned.pending)]) if planned is not None
            else ca.logic_and(m.valid, est.have_prev))
    if law.has_mode:  # solve only where the result is used; a corrupt state sets the workspace up again
        mode = _sel(used, 1.0, 0.0) + _sel(state_ok, 0.0, 2.0)
        outs = law.function(_sel(used, x, ca.DM.zeros(10, 1)), prev["z"], mode)
    else:
        if law.solver:  # a solver runs on every path: give it x = 0 (cheap) where its result is unused
            x = _sel(used, x, ca.DM.zeros(10, 1))
        outs = law.function(x, prev["z"])
    return _LawOut(outs[0], outs[1], outs[2] if len(outs) == 3 else None, gamma_new, used)


def _command(opt: StepOptions, prev: dict[str, Any], m: _Measured, law_out: _LawOut, planned: _Planned | None):
    """Stage 4: the velocity command: the law's acceleration saturated and integrated, held
    (ramped toward zero) on a bad measurement or dt, unchanged at startup, the plan's while it
    plays."""
    v_in = prev["v_cmd"]
    u = _sat_norm(law_out.u, opt.a_max)
    v_ctrl = _sat_norm(v_in + m.dt * u, opt.v_max)
    v_hold = v_in - _sat_norm(v_in, opt.a_max * m.dt)  # toward zero within the acceleration limit
    v_out = _sel(law_out.used, v_ctrl, _sel(m.valid, v_in, v_hold))  # startup: zero acceleration
    return v_out if planned is None else _sel(planned.playing, planned.v_plan, v_out)


def _next_state(opt: StepOptions, prev: dict[str, Any], m: _Measured, est: _Estimate, target, law_out: _LawOut,
                v_out, planned: _Planned | None) -> dict[str, Any]:
    """The next state, field by field: what a valid step with a new estimate stores, what an
    invalid one keeps (a gap longer than ``DT_MAX`` or a bad dt restarts the estimator)."""
    valid, h = m.valid, est.h
    compute = ca.logic_and(valid, est.have_prev)  # the estimator has a new estimate
    n_phase = _sel(valid, _sel(est.have_prev, 2.0, 1.0), _sel(m.dt_ok, prev["phase"], 0.0))
    # holt and kalman: a (re)start stores b = 0 (l = p, the measured offset), as their initial()
    vt_restart = _sel(valid, _zero(3), prev["v_tray_hat"]) if opt.estimator in ("holt", "kalman") else prev["v_tray_hat"]
    nxt = {
        "phase": _sel(ca.logic_and(ca.logic_not(valid), h > DT_MAX), 0.0, n_phase),
        "target_set": _sel(valid, 1.0, prev["target_set"]),
        "target": _sel(valid, target, prev["target"]),
        "r_tray_prev": _sel(compute, est.level, _sel(valid, m.r_tray, prev["r_tray_prev"])),
        "r_pivot_prev": _sel(valid, m.r_pivot, prev["r_pivot_prev"]),
        "v_tray_hat": _sel(compute, est.v_tray, vt_restart),
        "v_pivot_hat": _sel(compute, est.v_pivot, prev["v_pivot_hat"]),
        "gamma": _sel(compute, law_out.gamma, prev["gamma"]),
        "v_cmd": v_out,
        "t_gap": _sel(valid, 0.0, _sel(ca.logic_and(m.dt_ok, h <= DT_MAX), h, 0.0)),
        "yaw_prev": _sel(m.meas_ok, m.yaw, prev["yaw_prev"]),
        "z": _sel(law_out.used, law_out.z_next, prev["z"]) if prev["z"].numel() else prev["z"],
    }
    if planned is not None:
        nxt.update(plan_time=planned.time_next, plan_dir=planned.direction)
    if est.kalman_next is not None:  # a (re)start stores the measured offset with e_dot = b = 0, and the command in effect
        nxt.update(kalman=_sel(compute, est.kalman_next, _sel(valid, est.kalman_start, prev["kalman"])),
                   v_ref=_sel(valid, prev["v_cmd"], prev["v_ref"]))
    return nxt


def _status(state_ok, m: _Measured, est: _Estimate, law_out: _LawOut, planned: _Planned | None):
    """The status bits of the step (:data:`STATUS_CODES`, the law's, the plan's)."""
    status = (_sel(ca.logic_and(m.valid, ca.logic_not(est.have_prev)), STATUS_STARTUP, 0)
              + _sel(m.meas_ok, 0, STATUS_BAD_MEASUREMENT) + _sel(m.dt_ok, 0, STATUS_BAD_DT)
              + _sel(state_ok, 0, STATUS_BAD_STATE))
    if law_out.status is not None:  # the law's QP_FAILED counts only when its result is used
        failed = ca.fmod(ca.floor(law_out.status / STATUS_QP_FAILED), 2) * STATUS_QP_FAILED
        status = status + _sel(law_out.used, failed, 0) + (law_out.status - failed)
    if planned is not None:
        status = status + _sel(planned.playing, STATUS_PLAN, 0) + _sel(planned.skip, STATUS_PLAN_SKIPPED, 0)
    return status


def _step_function(prefix: str, inputs: list, yaw, v_out, state_next, status) -> ca.Function:
    """``(r_tray, r_pivot, yaw, dt, state) -> (v_world, v_base, state_next, status)``: the command
    in the world frame and rotated by the (sanitized) yaw into the base frame."""
    c, sn = ca.cos(yaw), ca.sin(yaw)
    v_world = ca.vertcat(v_out, 0.0)
    v_base = ca.vertcat(c * v_out[0] + sn * v_out[1], -sn * v_out[0] + c * v_out[1], 0.0)
    return ca.Function(f"{prefix}_step", inputs, [v_world, v_base, state_next, status],
                       ["r_tray", "r_pivot", "yaw", "dt", "state"], ["v_world", "v_base", "state_next", "status"])


def _init_function(sym, prefix: str, opt: StepOptions, layout: dict[str, tuple[int, int]],
                   blank: dict[str, Any]) -> ca.Function:
    """``(target[2], has_target, v0[2]) -> state``: the state ``traydesign_ctrl_init`` writes, the
    blank one with the target (if given and valid) and the base's current command (clamped)."""
    tg, has_t, v0 = sym.sym("target", 2), sym.sym("has_target"), sym.sym("v0", 2)
    has = ca.logic_and(has_t > 0.5, _within(tg, POS_MAX))
    v0s = _sat_norm(_sel(_within(v0, STATE_BOUND), v0, _zero(2)), opt.v_max)
    s0 = _pack(layout, {**blank, "target_set": _sel(has, 1.0, 0.0), "target": _sel(has, tg, _zero(2)), "v_cmd": v0s})
    return ca.Function(f"{prefix}_init", [tg, has_t, v0], [s0], ["target", "has_target", "v0"], ["state"])


def _build(sym, law: LawSpec, opt: StepOptions, prefix: str, plan: PlanSpec | None = None):
    """Build (step, init) with symbols of type ``sym`` (SX or MX), stage by stage."""
    nz = int(np.size(law.z0))
    lat = opt.kalman.latency if opt.estimator == "kalman" else None
    layout = state_layout(nz, plan is not None, lat)
    nx = sum(n for _, n in layout.values())
    r_t, r_p = sym.sym("r_tray", 3), sym.sym("r_pivot", 3)
    yaw, dt = sym.sym("yaw"), sym.sym("dt")
    s = sym.sym("state", nx)
    f = {k: s[o:o + n] for k, (o, n) in layout.items()}
    blank = _blank(layout, ca.DM(np.asarray(law.z0, float).reshape(-1, 1)) if nz else sym(0, 1))
    state_ok = _state_ok(f, nz, plan, lat)
    prev = _restore(f, state_ok, blank, opt, nz)
    m = _measure(r_t, r_p, yaw, dt, prev, opt)
    est = _estimate(m, prev, opt, lat or 0)
    target = _sel(prev["target_set"] > 0.5, prev["target"], m.r_pivot[:2])
    planned = None if plan is None else _play_plan(plan, prev, m, target, opt)
    law_out = _apply_law(sym, law, opt, state_ok, prev, m, est, target, planned)
    v_out = _command(opt, prev, m, law_out, planned)
    state_next = _pack(layout, _next_state(opt, prev, m, est, target, law_out, v_out, planned))
    step = _step_function(prefix, [r_t, r_p, yaw, dt, s], m.yaw, v_out, state_next,
                          _status(state_ok, m, est, law_out, planned))
    return step, _init_function(sym, prefix, opt, layout, blank), layout, nx


def build_step(controller: str, system: TraySystem, options: StepOptions | None = None,
               prefix: str = "traydesign_gen", law: LawSpec | None = None, plan: PlanSpec | None = None,
               distance: float | None = None, **law_options) -> StepSpec:
    """Build the step and init Functions of ``controller`` for ``system``.

    ``law_options`` go to the law builder (for the LQR: ``q``, ``r``, ``length``,
    ``length_model``); ``law`` gives the :class:`LawSpec` directly instead.  A :data:`PLANNED`
    controller plays ``plan`` first (default :func:`plan_for` over ``distance`` m, default
    :data:`DEFAULT_PLAN_DISTANCE`); ``distance`` is refused for the others.  The step is SX
    when the law expands to SX (the LQR), else MX.
    """
    options = options or StepOptions()
    if distance is not None and (controller not in PLANNED or plan is not None):
        raise ValueError(f"distance: only planned controllers ({', '.join(PLANNED)}) without a given plan "
                         "take a distance")
    if controller in PLANNED and plan is None:
        plan = plan_for(controller, system, options, DEFAULT_PLAN_DISTANCE if distance is None else distance)
    if plan is not None and abs(plan.period - options.period) > 1e-12:
        raise ValueError(f"plan: made for a period of {plan.period} s, the step runs at {options.period} s")
    if law is None:
        law = law_for(controller, system, options, **law_options)
    fn = law.function
    if (fn.n_in() not in (2, 3) or fn.n_out() not in (2, 3) or fn.size1_in(0) != 10 or fn.size1_out(0) != 2
            or (fn.n_out() == 3 and fn.numel_out(2) != 1)):
        raise ValueError(f"controller: law of {controller!r} must map (x[10], z[nz][, mode]) -> (u[2], z_next[nz][, status])")
    law_sx = law
    if not fn.is_a("SXFunction"):
        try:
            law_sx = replace(law, function=fn.expand())
        except RuntimeError:  # not expandable (e.g. a solver call): the step stays MX
            law_sx = None
    if law_sx is not None:
        step, init, layout, nx = _build(ca.SX, law_sx, options, prefix, plan)
    else:
        step, init, layout, nx = _build(ca.MX, law, options, prefix, plan)
    return StepSpec(controller, step, init, options, law, layout, nx, plan)


def state_names(spec: StepSpec) -> list[str]:
    """One name per state entry, e.g. ``r_tray_prev[2]``."""
    out = []
    for name, (o, n) in spec.layout.items():
        out += [name] if n == 1 else [f"{name}[{i}]" for i in range(n)]
    return out


__all__ = ["BUILTIN", "ESTIMATORS", "KALMAN_FIELDS", "rule_kalman", "LAW_STATUS_CODES", "PLANNED", "PLAN_FIELDS",
           "STATUS_PLAN",
           "STATUS_PLAN_SKIPPED", "STATUS_QP_REINIT", "default_options",
           "LawSpec", "PlanSpec", "plan_for", "StepOptions", "StepSpec", "build_step", "lqr_law",
           "law_for", "reduced_state_function", "state_layout", "state_names", "STATUS_CODES", "STATUS_QP_FAILED",
           "STATE_FIELDS", "STATE_NAMES", "STATUS_OK"]
