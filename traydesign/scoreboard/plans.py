"""The plans step: the planned moves a board needs, solved by the planners and handed on.

A ``mintime`` or ``fastest`` candidate plays a move a planner solves before the run
(:meth:`~traydesign.scoreboard.candidates.Move.planned`).  :func:`plan_request` says which one a
candidate needs for a task and a belief -- a :class:`MinTimeRequest` or a :class:`FastestRequest`,
frozen and hashable, so that a board solves each distinct plan once (:func:`board_requests`) --
and :func:`solve_plan` solves it (in any process: requests and plans pickle, so a study solves
them in parallel and hands each run the plan it needs).  Nothing is kept between calls.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from ..controllers.base import Controller
from ..controllers.shaping import GridMove, MotionLimits
from ..params import TraySystem
from ..planner.model import REST, TrayStart
from .candidates import FASTEST_ROBUST_OFFSET, Candidate, ControllerModel, MoveKind, Task, build


@dataclass(frozen=True)
class MinTimeRequest:
    """The minimum-time move of ``distance`` (m, +x) on the control grid of ``control_period``
    (s) under ``limits`` (v, a and the jerk bound) for the spherical pendulum of ``length`` (m:
    the belief's :attr:`~.candidates.ControllerModel.length`), from the pendulum's direction
    ``delta0`` and its rate ``delta_dot0`` (world frame; hanging still by default) with the pivot
    at rest, to the tray at rest on arrival.  The planner checks the numbers
    (:func:`traydesign.planner.bounds.planned_transport`)."""

    distance: float
    limits: MotionLimits
    length: float
    control_period: float
    delta0: tuple[float, float, float] = (0.0, 0.0, -1.0)
    delta_dot0: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class FastestRequest:
    """The fastest move of ``distance`` (m, +x) on the control grid of ``control_period`` (s)
    under ``limits`` that keeps the friction margin on the believed ``system`` and on the object
    displaced by ``robust_offset`` (m) ahead and behind its place, from ``start``."""

    system: TraySystem
    distance: float
    limits: MotionLimits
    control_period: float
    robust_offset: float = FASTEST_ROBUST_OFFSET
    start: TrayStart = REST


MoveRequest = MinTimeRequest | FastestRequest


@dataclass(frozen=True)
class NoPlan:
    """A robust non-sliding plan the planner did not accept: the one-line ``reason``.  The
    candidate that needed it has nothing to run and fails its scenario."""

    reason: str


def plan_request(candidate: Candidate, task: Task, model: ControllerModel) -> MoveRequest | None:
    """The plan ``candidate`` needs for ``task`` under the belief ``model`` (``None``: its move
    is not planned).  The minimum-time move is planned at the believed length, the robust one
    on the believed system (:attr:`~.candidates.ControllerModel.believed_system`), both from the
    measured start (:attr:`~.candidates.ControllerModel.start`; the minimum-time one from the
    direction of the believed tray's centre of mass at that start, and its rate); a calibrated
    candidate's on its calibrated belief (:meth:`~.candidates.Candidate.belief`)."""
    kind, model = candidate.move.kind, candidate.belief(model)
    start = model.start
    if kind is MoveKind.MINTIME:
        if start.at_rest:
            return MinTimeRequest(task.distance, task.limits, model.length, task.control_period)
        delta, rate = start.com_direction(model.believed_system)
        return MinTimeRequest(task.distance, task.limits, model.length, task.control_period,
                              tuple(float(v) for v in delta), tuple(float(v) for v in rate))
    if kind is MoveKind.FASTEST:
        return FastestRequest(model.believed_system, task.distance, task.limits, task.control_period, start=start)
    return None


def board_requests(candidates: Iterable[Candidate],
                   settings: Iterable[tuple[Task, ControllerModel]]) -> list[MoveRequest]:
    """Every distinct plan the ``candidates`` need over the ``(task, belief)`` ``settings``, each
    once, the slowest first (the robust ones, the longest moves first among each kind: a map of
    them then ends on short tasks, not on one long straggler)."""
    settings = list(settings)
    found = dict.fromkeys(r for c in candidates for task, model in settings
                          if (r := plan_request(c, task, model)) is not None)
    return sorted(found, key=lambda r: (not isinstance(r, FastestRequest), -r.distance))


def solve_plan(request: MoveRequest) -> GridMove | NoPlan:
    """Solve ``request`` (always; 2-4 s of IPOPT for a minimum-time move, 0.5-3 min for a robust
    one) as a :class:`~traydesign.controllers.shaping.GridMove` on its grid.  A robust plan the
    planner does not accept is a :class:`NoPlan`; a minimum-time plan that fails raises
    ``ValueError``."""
    if isinstance(request, MinTimeRequest):
        from ..planner.bounds import planned_transport

        lim = request.limits
        res = planned_transport(request.length, request.distance, request.control_period, lim.a_max, lim.v_max,
                                lim.j_max, delta0=np.array(request.delta0), delta_dot0=np.array(request.delta_dot0))
        if not res.success:
            raise ValueError(f"distance: no minimum-time plan for {request.distance} m ({res.status})")
        return GridMove(res.u[:, 0], request.control_period)
    if isinstance(request, FastestRequest):
        from ..planner import solve_grid_move

        try:
            return solve_grid_move(request.system, request.distance, request.limits, request.control_period,
                                   request.robust_offset, start=request.start)
        except ValueError as exc:
            return NoPlan(str(exc))
    raise ValueError(f"plan: not a plan request: {request!r}")


def plan_from(plans: Mapping[MoveRequest, GridMove | NoPlan], candidate: Candidate, task: Task,
              model: ControllerModel) -> GridMove | NoPlan | None:
    """The plan of ``plans`` (solved by :func:`solve_plan`) that ``candidate`` needs for ``task``
    under ``model``; ``None`` if it needs none, ``ValueError`` if it was not solved."""
    request = plan_request(candidate, task, model)
    if request is None:
        return None
    if request not in plans:
        raise ValueError(f"plan: the {candidate.name} candidate's plan was not solved ({request})")
    return plans[request]


def solve_candidate_plan(candidate: Candidate, task: Task, model: ControllerModel) -> GridMove | None:
    """Solve now the plan ``candidate`` needs for ``task`` under ``model`` (``None`` if it needs
    none); ``ValueError`` if the planner finds none."""
    request = plan_request(candidate, task, model)
    if request is None:
        return None
    plan = solve_plan(request)
    if isinstance(plan, NoPlan):
        raise ValueError(plan.reason)
    return plan


def build_solving_plan(candidate: Candidate, task: Task, model: ControllerModel,
                       mpc_options: dict | None = None) -> tuple[Controller, dict]:
    """:func:`~traydesign.scoreboard.candidates.build` with the candidate's plan solved now
    (:func:`solve_candidate_plan`; seconds for a minimum-time move, minutes for a robust one):
    for a single run.  A board solves its plans once instead (:func:`board_requests`)."""
    return build(candidate, task, model, mpc_options, plan=solve_candidate_plan(candidate, task, model))
