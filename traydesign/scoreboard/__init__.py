"""The scoreboard: the transport controllers the ``controllers`` and ``robustness`` studies compare,
on equal terms, and the rules that judge them.

* :mod:`.candidates` -- the :class:`Task`, the belief a candidate designs on
  (:class:`ControllerModel`), the typed candidates (a :class:`Move` and a :class:`Stabilizer`;
  :meth:`Candidate.parse` reads a name such as ``ruckig-zv+mpc``) and :func:`build`;
* :mod:`.loop` -- the ideal and the hardware-like loop around a candidate (:func:`wrap_loop`) and the
  MPC options a noisy loop asks for (:func:`loop_mpc_options`, the near-rest schedule);
* :mod:`.replan` -- a planned move that re-plans its rest from the measured state while it runs;
* :mod:`.plans` -- the planned moves a board needs, solved by the planners and handed to
  :func:`build` (:func:`plan_request`, :func:`solve_plan`);
* :mod:`.scenarios` -- the scenarios as data (:data:`KINDS`, :func:`scenario`);
* :mod:`.rules` -- :func:`settle_time`, the pass rule :func:`qualifies` and the winner rule
  :func:`pick_winner`.

Layer: above the planners (the plans step calls them), below the studies and the report.
"""

from .candidates import (CALIBRATED_LENGTH_STEP, CANDIDATES, FASTEST_ROBUST_OFFSET, FIELD, NAMES, REPLAN_CANDIDATES,
                         Candidate, ControllerModel, Move, MoveKind, Stabilizer, StabilizerKind, Task, build)
from .loop import NOISE_STD, Loop, Timed, hardware_estimator, loop_mpc_options, near_rest_schedule, wrap_loop
from .plans import (FastestRequest, MinTimeRequest, MoveRequest, NoPlan, PlanStore, board_requests, build_solving_plan,
                    plan_from, plan_request, request_key, solve_candidate_plan, solve_plan, solve_plans,
                    stored_and_missing)
from .rules import (RULE, SETTLE_HOLD, SETTLE_POSITION, SETTLE_SPEED, infeasible_scenarios, is_accurate, is_safe,
                    pick_winner, qualifies, settle_time)
from .scenarios import (KIND_NAMES, KINDS, Scenario, ScenarioKind, calibrated_start, scenario, scenario_kind,
                        scenario_name, tray_rest_distance)

__all__ = ["CALIBRATED_LENGTH_STEP", "CANDIDATES", "FASTEST_ROBUST_OFFSET", "FIELD", "KINDS", "KIND_NAMES", "NAMES",
           "REPLAN_CANDIDATES", "NOISE_STD", "RULE", "SETTLE_HOLD", "SETTLE_POSITION", "SETTLE_SPEED", "Candidate",
           "ControllerModel", "FastestRequest", "Loop", "MinTimeRequest", "Move", "MoveKind", "MoveRequest",
           "NoPlan", "PlanStore", "Scenario", "ScenarioKind", "Stabilizer", "StabilizerKind", "Task", "Timed",
           "board_requests", "build", "build_solving_plan", "calibrated_start", "hardware_estimator",
           "infeasible_scenarios", "is_accurate", "is_safe", "loop_mpc_options", "near_rest_schedule", "pick_winner",
           "plan_from", "plan_request", "qualifies", "request_key", "scenario", "scenario_kind", "scenario_name",
           "settle_time", "solve_candidate_plan", "solve_plan", "solve_plans", "stored_and_missing",
           "tray_rest_distance", "wrap_loop"]
