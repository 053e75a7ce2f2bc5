"""A planned move that re-plans its rest from the measured state while it runs.

:class:`Replanning` plays a solved :class:`~traydesign.controllers.shaping.GridMove` like
:class:`~traydesign.controllers.shaping.Feedforward` and, every
:attr:`~traydesign.planner.replan.ReplanSettings.every` control periods, hands the state the loop
measures (predicted over the periods the solve takes) to a
:class:`~traydesign.planner.replan.ShrinkingHorizon` built for that plan on the candidate's
belief; a re-plan that comes back in time replaces the rest of the input, one that misses its
deadline (or fails) leaves the current plan in force.  The arrival time stays the
plan's, so the stabilizer switches on where it would have.  It lives here, above the planners:
the controllers below are handed plans and never call a planner.

The state a re-plan starts from (world frame): the pivot's position and speed along +x where the
plan has put it, and, measured, the direction from the pivot to the tray's centre less its
calibrated rest offset (what the belief's :attr:`~.candidates.ControllerModel.tray_rest_xy`
says) and that direction's rate, from the observation's tray velocity (the loop's estimate in the
hardware loop).
"""

from __future__ import annotations


import numpy as np

from ..controllers.base import Observation
from ..controllers.shaping import GridMove
from ..planner.files import pivot_end
from ..planner.replan import Replan, ReplanSettings, ShrinkingHorizon, SwingState

#: the re-planning of the ``*-replan`` moves: every 5 periods (0.2 s at 25 Hz), each taking effect 5
#: periods after its measurement; the deadline is 20 IPOPT iterations (about 10 ms each here on the
#: paper's 1 m move, so about those 5 periods; an iteration count keeps a study's numbers the same
#: on every machine); none taking effect in the last 5 intervals
REPLAN = ReplanSettings(every=5, max_iter=20, min_remaining=5)


def measured_state(obs: Observation, rest_xy: tuple[float, float] = (0.0, 0.0)) -> SwingState:
    """The :class:`~traydesign.planner.replan.SwingState` of an observation: pivot position and
    speed along +x, and the unit direction from the pivot to the tray's centre (its horizontal
    rest offset ``rest_xy`` (m, world) taken out) with its rate (world frame)."""
    rel = np.asarray(obs.r_tray_world, float) - np.asarray(obs.r_pivot_world, float)
    rel = rel - np.array([rest_xy[0], rest_xy[1], 0.0])
    v_rel = np.asarray(obs.v_tray_world, float) - np.asarray(obs.v_pivot_world, float)
    r = float(np.linalg.norm(rel))
    d = rel / r
    rate = (v_rel - (v_rel @ d) * d) / r
    return SwingState(float(obs.r_pivot_world[0]), float(obs.v_pivot_world[0]), tuple(d), tuple(rate))


class Replanning:
    """Plays ``move`` (a :class:`GridMove` on the control grid of ``period`` s, along +x) and
    re-plans its rest with ``replanner`` (built for it) every ``k = replanner.settings.every``
    periods: at period ``j`` it takes the measured state, predicts it ``k`` periods on under the
    current plan, and solves from there; the answer takes effect at ``j + k`` (the solve runs
    while those periods are played, so its deadline is ``k`` periods).  :attr:`log` holds the
    run's re-plans (:class:`~traydesign.planner.replan.Replan`, ``at`` where each takes effect);
    :attr:`duration` is the plan's."""

    def __init__(self, move: GridMove, replanner: ShrinkingHorizon, period: float,
                 rest_xy: tuple[float, float] = (0.0, 0.0), name: str = "replan"):
        if abs(move.step - period) > 1e-12 or len(move.accel) != replanner.n:
            raise ValueError(f"plan: the re-planner is built for {replanner.n} intervals of {replanner.period:g} s, "
                             f"the plan has {len(move.accel)} of {move.step:g} s")
        self.move, self.replanner, self.period, self.rest_xy, self.name = move, replanner, float(period), rest_xy, name
        self.duration = len(move.accel) * self.period
        self.reset()

    def reset(self) -> None:
        self.accel = self.move.accel.copy()
        self.log: list[Replan] = []
        self._pending: Replan | None = None
        self._asked: set[int] = set()

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        j = int(round(t / self.period))  # the period (the loop calls once a period, on its grid)
        n, s = len(self.accel), self.replanner.settings
        if j >= n:
            return np.zeros(3)
        if self._pending is not None and j >= self._pending.at:
            if self._pending.ok:
                self.accel[self._pending.at:] = self._pending.accel
            self._pending = None
        k = s.every
        if j > 0 and j % k == 0 and n - (j + k) >= s.min_remaining and j not in self._asked:
            self._asked.add(j)
            ahead = self.replanner.predict(self.state_at(j, obs), self.accel[j:j + k])[-1]
            self._pending = self.replanner.solve(j + k, SwingState.of(ahead), self.accel)
            self.log.append(self._pending)
        return np.array([self.accel[j], 0.0, 0.0])

    def state_at(self, j: int, obs: Observation) -> SwingState:
        """The state a re-plan at period ``j`` starts from: the tray's swing as measured
        (:func:`measured_state`) and the pivot where the plan has put it (the exact integral of
        the input played so far): the base follows its commands, and the re-plan corrects the
        swing, not the base (a measured pivot would carry the base's own tracking error, or a
        simulator's integration of it, into the plan's end)."""
        p, v = pivot_end(self.accel[:j], self.period)
        swing = measured_state(obs, self.rest_xy)
        return SwingState(p, v, swing.delta, swing.delta_dot)

    def summary(self, timings: bool = True) -> dict:
        """The run's re-plans: how many, how many kept the plan (missed the deadline or failed),
        their IPOPT iterations and (``timings``) CPU seconds, median and worst."""
        its = [r.iterations for r in self.log]
        out = {"replans": len(self.log), "fallbacks": sum(not r.ok for r in self.log),
               "iterations_median": float(np.median(its)) if its else None, "iterations_max": max(its, default=None),
               "settings": self.replanner.settings.as_dict()}
        if timings:
            cpu = [r.cpu_s for r in self.log]
            out |= {"cpu_s_median": float(np.median(cpu)) if cpu else None, "cpu_s_max": max(cpu, default=None)}
        return out
