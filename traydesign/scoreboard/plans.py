"""The plans step: the planned moves a board needs, solved by the planners and handed on.

A ``mintime`` or ``fastest`` candidate plays a move a planner solves before the run
(:meth:`~traydesign.scoreboard.candidates.Move.planned`).  :func:`plan_request` says which one a
candidate needs for a task and a belief -- a :class:`MinTimeRequest` or a :class:`FastestRequest`,
frozen and hashable, so that a board solves each distinct plan once (:func:`board_requests`) --
and :func:`solve_plan` solves it (in any process: requests and plans pickle, so a study solves
them in parallel and hands each run the plan it needs).  Nothing is kept between calls, unless
the caller hands a :class:`PlanStore`: a folder of solved plans, one file per request, that the
studies of one report (or of one user's repeated runs) share, so that a plan two studies need is
solved once.
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import hashlib
import json
import os
import warnings
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..controllers.base import Controller
from ..controllers.shaping import GridMove, MotionLimits
from ..io import atomic_write_json, read_regular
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


# --------------------------------------------------------------------------- a folder of solved plans
#: bytes one stored plan may take: a grid plan of the planner's longest (400 intervals) is ~10 kB
STORED_PLAN_MAX_BYTES = 1_000_000
#: what a stored plan file says it is (a file without it is not one of the store's)
STORED_PLAN_FORMAT = "traydesign solved plan 1"


def request_key(request: MoveRequest) -> str:
    """SHA-256 (hex) of the values of ``request``: a canonical JSON of its fields (nested
    dataclasses by type and fields, enums by value, arrays by shape and values, floats exactly
    as hex), so two equal requests share one key wherever they were built."""
    blob = json.dumps(_canonical(request), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _canonical(obj):
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {"type": type(obj).__qualname__,
                "fields": {f.name: _canonical(getattr(obj, f.name)) for f in dataclasses.fields(obj)}}
    if isinstance(obj, enum.Enum):
        return _canonical(obj.value)
    if isinstance(obj, np.ndarray):
        return {"shape": list(obj.shape), "values": [_canonical(v) for v in obj.ravel().tolist()]}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, (bool, str, type(None))):
        return obj
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj).hex()
    raise TypeError(f"plan request: cannot key a {type(obj).__name__}")


@dataclass(frozen=True)
class PlanStore:
    """Solved plans kept in ``folder``: one JSON file per request (:func:`request_key`) under
    ``folder/<code[:16]>/``, where ``code`` is a hash of what the solve depends on (the report's
    :func:`~traydesign.report.cache.plan_code_hash`: the source, the package's version and the
    solver's), so a plan is reused only by the same request on the same code.  A plan is written
    once it is solved (atomically, beside nothing but the store's own files); a file that is
    missing, unreadable or not a stored plan is a miss, solved again and rewritten.  Plans solve
    deterministically, so a stored plan is the plan a new solve would give."""

    folder: Path
    code: str

    def __post_init__(self):
        if not isinstance(self.code, str) or not _is_code_folder(self.code[:16]):
            raise ValueError("plans: the code hash must be at least 16 hex digits")
        object.__setattr__(self, "folder", Path(self.folder))

    @property
    def here(self) -> Path:
        """The folder of this code's plans."""
        return self.folder / self.code[:16]

    def path(self, request: MoveRequest) -> Path:
        return self._file(request_key(request))

    def _file(self, key: str) -> Path:
        return self.here / f"{key[:32]}.json"

    def get(self, request: MoveRequest) -> GridMove | NoPlan | None:
        """The stored plan of ``request``, or ``None`` (not stored, or not readable as one)."""
        key = request_key(request)  # a request it cannot key is an error, before anything is solved
        try:
            doc = json.loads(read_regular("plans", self._file(key), STORED_PLAN_MAX_BYTES))
            if doc.get("format") != STORED_PLAN_FORMAT or doc.get("key") != key:
                return None
            plan = NoPlan(str(doc["no_plan"])) if "no_plan" in doc else _grid_move(doc)
        except (ValueError, TypeError, KeyError, AttributeError, OverflowError, RecursionError):
            return None
        with contextlib.suppress(OSError):
            os.utime(self.here)  # used: survives pruning
        return plan

    def put(self, request: MoveRequest, plan: GridMove | NoPlan) -> bool:
        """Keep ``plan``, solved for ``request``; ``False`` (and a warning naming the file) if the
        store cannot: what is there is not a regular file (never replaced), or the folder refuses
        the write.  The caller has its plan either way."""
        key = request_key(request)
        doc = {"format": STORED_PLAN_FORMAT, "key": key}
        if isinstance(plan, NoPlan):
            doc["no_plan"] = plan.reason
        else:
            reach = getattr(plan, "robust_offset_m", None)
            doc |= {"accel": [float(a).hex() for a in plan.accel], "step": float(plan.step).hex(),
                    "robust_offset_m": None if reach is None else float(reach).hex(),
                    "duration_s": plan.duration}
        try:
            atomic_write_json(self._file(key), doc)
        except (ValueError, OSError) as exc:
            warnings.warn(f"plans: {exc}; this plan is not kept", stacklevel=2)
            return False
        return True

    def put_all(self, plans: Mapping[MoveRequest, GridMove | NoPlan]) -> None:
        """Keep every plan of ``plans`` (request -> plan)."""
        for request, plan in plans.items():
            self.put(request, plan)

    def prune(self, keep: int = 3) -> None:
        """Keep the plans of this code and of the ``keep - 1`` other codes used most recently (a
        folder's time is that of its last plan read or written); remove the other code folders."""
        import shutil

        if not self.folder.is_dir():
            return
        used = {}
        for d in self.folder.iterdir():
            with contextlib.suppress(OSError):  # (a folder another build removes meanwhile)
                if d != self.here and d.is_dir() and not d.is_symlink() and _is_code_folder(d.name):
                    used[d] = d.stat().st_mtime
        for d in sorted(used, key=used.get, reverse=True)[max(keep - 1, 0):]:
            shutil.rmtree(d, ignore_errors=True)


def _grid_move(doc: dict) -> GridMove:
    """The plan of a stored plan's ``doc`` (floats as hex: exact)."""
    move = GridMove(np.array([float.fromhex(v) for v in doc["accel"]]), float.fromhex(doc["step"]))
    if doc.get("robust_offset_m") is not None:
        move.robust_offset_m = float.fromhex(doc["robust_offset_m"])
    return move


def _is_code_folder(name: str) -> bool:
    return len(name) == 16 and all(c in "0123456789abcdef" for c in name)


def stored_and_missing(requests: Iterable[MoveRequest], store: PlanStore | None
                       ) -> tuple[dict[MoveRequest, GridMove | NoPlan], list[MoveRequest]]:
    """The plans of ``requests`` that ``store`` holds, and the requests it does not (all of them
    without a store), in their order."""
    found, missing = {}, []
    for r in requests:
        plan = None if store is None else store.get(r)
        if plan is None:
            missing.append(r)
        else:
            found[r] = plan
    return found, missing


def solve_plans(requests: Iterable[MoveRequest], solve_all: Callable[[list[MoveRequest]], list],
                store: PlanStore | None = None) -> dict[MoveRequest, GridMove | NoPlan]:
    """Every plan of ``requests`` (in their order): from ``store`` where it holds one, the others
    by ``solve_all(missing requests) -> plans`` (e.g. :func:`solve_plan` mapped over a pool), each
    then kept in the store."""
    requests = list(requests)
    found, missing = stored_and_missing(requests, store)
    solved = dict(zip(missing, solve_all(missing))) if missing else {}
    if store is not None:
        store.put_all(solved)
    return {r: found[r] if r in found else solved[r] for r in requests}
