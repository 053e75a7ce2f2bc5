"""The planners: what no controller can beat and the fastest move that never lets the object slide.

* :mod:`.bounds` -- minimum-time bounds on the spherical pendulum (rest-to-rest transport, on
  the control grid, damping a swing) and worst-case pumping (CasADi + IPOPT).
* The friction-constrained minimum-time planner: a :class:`~.request.PlanRequest` in
  (:mod:`.request`, with the checks made before any solve), :func:`~.transport.plan`, a
  :class:`~.transport.FastestPlan` out (:mod:`.transport`).  Its pieces: the tray models and their
  evaluation (:mod:`.model`), a block-structured NLP for IPOPT (:mod:`.blocks`), the transport
  NLP in generator form (:mod:`.problem`), the solve strategy (:mod:`.solve`), the earlier facet
  NLP kept to compare (:mod:`.facets`), the compiled stage functions' cache (:mod:`.native`),
  the acceptance replay on the full simulator (:mod:`.accept`), plan and state files (:mod:`.files`) and
  the scoreboard's robust move on the control grid (:mod:`.grid`).

The names below are the package's public interface.
"""

from .accept import PlanPlayer, ReplayCheck, check, judge, replay
from .files import SavedPlan, load_plan, load_start, pivot_end
from .grid import robust_reach, solve_grid_move
from .model import DEFAULT_MARGIN, REST, Barrier, Ordering, RestRows, RobustStart, Solver, TrayKind, TrayStart
from .transport import FastestPlan, plan
from .request import PlanRequest, Strategy

__all__ = ["DEFAULT_MARGIN", "REST", "Barrier", "FastestPlan", "Ordering", "PlanPlayer", "PlanRequest", "ReplayCheck",
           "RestRows", "RobustStart", "SavedPlan", "Solver", "Strategy", "TrayKind", "TrayStart", "check", "judge",
           "load_plan", "load_start", "pivot_end", "plan", "replay", "robust_reach", "solve_grid_move"]
