"""The scoreboard's non-sliding move: the robust plan on the base's control grid, along +x (world
frame), for the object at its place and displaced ahead and behind it (body frame x).

Whoever plays such a move asks :func:`solve_grid_move` for it and hands the answer on; nothing
here remembers a solved plan.
"""

from __future__ import annotations

import math

from ..params import TraySystem
from .model import DEFAULT_MARGIN, REST, TrayKind, TrayStart, displaced, offset_models, rest_margin, start_margin
from .transport import plan
from .request import PlanRequest

GRID_DIRECTIONS = 2  #: the scoreboard's plans: the object displaced along the move (where its offset is)
#: a grid plan whose object would not keep the margin at rest at the requested offset is made
#: robust to this fraction of the largest offset that does (room for the move's accelerations)
REACH_FRACTION = 0.8


def robust_reach(system: TraySystem, robust_offset: float, directions: int = GRID_DIRECTIONS,
                 margin: float = DEFAULT_MARGIN, tol: float = 1e-4, start: TrayStart = REST,
                 a_max: float = 1.0) -> float:
    """``robust_offset`` (m) if the object keeps ``margin`` at rest at every offset model of it
    (and, from a swinging ``start``, at the start under the best first input up to ``a_max``,
    :func:`~traydesign.planner.model.start_margin`), else :data:`REACH_FRACTION` of the largest
    offset that does (bisection to ``tol`` m, Clarabel; 0 if not even the nominal object keeps it)."""
    def keeps(m):  # at the start: unless proven short (a finite margin below it; -inf proves nothing)
        if not rest_margin(m) >= margin:
            return False
        s = math.inf if start.at_rest else start_margin(m, start, (1.0, 0.0), a_max)
        return not (math.isfinite(s) and s < margin)

    def ok(r):
        return all(keeps(displaced(system, dx, dy)) for dx, dy in offset_models(system, r, directions))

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
                    robust_offset: float = 0.05, margin: float = DEFAULT_MARGIN, start: TrayStart = REST):
    """The robust non-sliding plan along +x under ``limits`` (``v_max``, ``a_max``, ``j_max``)
    on the control grid from ``start`` (the hanging rest by default), for the object at its place
    and ``robust_offset`` ahead and behind it (:data:`GRID_DIRECTIONS`; less where the object would
    not keep the margin at rest or at the start there, :func:`robust_reach`), as a
    :class:`~traydesign.controllers.shaping.GridMove` with the offset it is robust to as
    ``robust_offset_m``; ``ValueError`` if it is not accepted."""
    from ..controllers.shaping import GridMove

    reach = robust_reach(system, robust_offset, GRID_DIRECTIONS, margin, start=start, a_max=limits.a_max)
    answer = plan(PlanRequest(system, distance, TrayKind.HANGING, (1.0, 0.0), limits.a_max, limits.j_max,
                              limits.v_max, margin, reach, directions=GRID_DIRECTIONS, period=control_period,
                              start=start))
    if not answer.accepted:
        raise ValueError(f"distance: no accepted non-sliding plan for {distance} m ({answer.status}: {answer.message})")
    move = GridMove(answer.accel, control_period)
    move.robust_offset_m = reach
    return move
