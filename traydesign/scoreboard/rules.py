"""The scoreboard's rules: when a run has settled, when a scenario passes, who wins.

A run's metrics are a mapping with (at least) ``task_time`` (s, :func:`settle_time`; ``None``:
never settled), ``s_min`` (N, the smallest friction margin; ``None``: not run) and
``final_pivot_error`` (m); the winner rule also reads ``ratio_to_bound`` (task time over the
scenario's minimum-time bound).  :data:`RULE` says it in words.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..controllers.mpc import REST_POSITION, REST_SPEED

SETTLE_SPEED = REST_SPEED  #: m/s (0.01), tray CoM speed relative to the pivot
SETTLE_POSITION = REST_POSITION  #: m (0.01), horizontal pivot distance from the target
SETTLE_HOLD = 1.0  #: s, the settled condition must hold at least this long before the run ends
RULE = ("A scenario passes if the candidate settles (tray CoM speed relative to the pivot < 1 cm/s and pivot "
        "within 1 cm of the target from task_time to the end of the run, task_time at least 1 s before the "
        "end), keeps s_min >= 0 (required only in scenarios where some candidate keeps it) and ends with the "
        "pivot < 1 cm from the target.  Winner: the candidate passing every scenario with the lowest "
        "worst-case task_time / bound (ties: lower nominal ratio); if none passes all, the fewest failed "
        "scenarios, then the lowest worst-case ratio over the scenarios it passes.")

Metrics = Mapping[str, Any]


def settle_time(t: np.ndarray, rel_speed: np.ndarray, pivot_error: np.ndarray,
                hold: float = SETTLE_HOLD) -> float | None:
    """First time (s) from which ``rel_speed < SETTLE_SPEED`` (m/s) and ``pivot_error <
    SETTLE_POSITION`` (m) hold to the end of the run at times ``t`` (s); ``None`` if they do not
    hold for the last ``hold`` s."""
    ok = (rel_speed < SETTLE_SPEED) & (pivot_error < SETTLE_POSITION)
    bad = np.nonzero(~ok)[0]
    ts = float(t[0]) if not bad.size else (float(t[bad[-1] + 1]) if bad[-1] + 1 < len(t) else None)
    if ts is None or ts > t[-1] - hold + 1e-9:
        return None
    return ts


def is_safe(metrics: Metrics) -> bool:
    """The object never slid: ``s_min >= 0``."""
    return metrics["s_min"] is not None and metrics["s_min"] >= 0


def is_accurate(metrics: Metrics) -> bool:
    """The pivot ended within ``SETTLE_POSITION`` (1 cm) of the target."""
    return metrics["final_pivot_error"] is not None and metrics["final_pivot_error"] < SETTLE_POSITION


def qualifies(metrics: Metrics, need_safe: bool = True) -> bool:
    """The pass rule: one scenario passes if the run settled, kept ``s_min >= 0`` (if
    ``need_safe``) and ended less than 1 cm from the target."""
    return metrics["task_time"] is not None and (is_safe(metrics) or not need_safe) and is_accurate(metrics)


def infeasible_scenarios(results: Mapping[str, Mapping[str, Metrics]], scenarios: Sequence[str]) -> list[str]:
    """Scenarios in which no candidate keeps ``s_min >= 0`` (``results[candidate][scenario]``)."""
    return [s for s in scenarios if not any(is_safe(results[c][s]) for c in results)]


def pick_winner(results: Mapping[str, Mapping[str, Metrics]], scenarios: Sequence[str]) -> str:
    """The winner rule (:data:`RULE`) over ``results[candidate][scenario]``: the fewest failed
    scenarios (s_min waived where no candidate keeps it), then the lowest worst ratio to the
    bound over the passed ones, then the lowest nominal ratio."""
    unsafe_all = set(infeasible_scenarios(results, scenarios))

    def key(cand):
        res = results[cand]
        ok = {s: qualifies(res[s], s not in unsafe_all) for s in scenarios}
        ratios = [res[s]["ratio_to_bound"] for s in scenarios if ok[s]]
        nominal = [res[s]["ratio_to_bound"] for s in scenarios if s.startswith("nominal") and ok[s]]
        return (sum(not v for v in ok.values()), max(ratios) if ratios else math.inf,
                max(nominal) if nominal else math.inf)

    return min(results, key=key)
