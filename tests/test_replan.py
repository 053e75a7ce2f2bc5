"""Shrinking-horizon re-planning: the re-plan of an undisturbed plan is the plan (two formulations
of one OCP), a disturbance the model knows is corrected, a re-plan past its deadline leaves the
plan in force, and the scoreboard's re-planning move plays it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from traydesign.controllers.base import Observation, Schedule
from traydesign.controllers.shaping import GridMove, MotionLimits
from traydesign.planner.bounds import planned_transport
from traydesign.planner.replan import ReplanSettings, ShrinkingHorizon, SwingState
from traydesign.scoreboard import Candidate, ControllerModel, Task, build
from traydesign.scoreboard.replan import Replanning, measured_state
from traydesign.params import preset

LENGTH, PERIOD, LIM = 0.3, 0.04, MotionLimits(1.0, 1.0, 5.0)
REST = SwingState(0.0, 0.0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def board_plan():
    """The scoreboard's 1 m minimum-time plan for the paper's tray (its model's length)."""
    model = ControllerModel(preset("paper"))
    return GridMove(planned_transport(model.length, 1.0, PERIOD, 1.0, 1.0, 5.0).u[:, 0], PERIOD)


@pytest.fixture(scope="module")
def grid_plan():
    res = planned_transport(LENGTH, 0.5, PERIOD, LIM.a_max, LIM.v_max, LIM.j_max)
    assert res.success
    return res.u[:, 0].copy()


def _horizon(accel, **kw):
    return ShrinkingHorizon(LENGTH, 0.5, PERIOD, len(accel), LIM.a_max, LIM.v_max, LIM.j_max, ReplanSettings(**kw))


def test_the_replan_of_an_undisturbed_plan_is_the_plan(grid_plan):
    """The grid plan (15-state spherical model, 2-D input) and the re-plan from its own predicted
    state (8-state, input along the move) solve one OCP: the tail of an optimum is optimal."""
    sh = _horizon(grid_plan, max_iter=200)
    for j in (5, 20):
        state = sh.predict(REST, grid_plan[:j])[-1]
        rp = sh.solve(j, SwingState(state[0], state[1], tuple(state[2:5]), tuple(state[5:8])), grid_plan)
        assert rp.ok, rp.status
        assert np.max(np.abs(rp.accel - grid_plan[j:])) < 1e-4, np.max(np.abs(rp.accel - grid_plan[j:]))


def test_the_replan_of_any_feasible_plan_is_that_plan(grid_plan):
    """The re-plan stays as close to the current plan as the state allows: a plan that is not the
    smoothest (a re-plan after a kick) re-plans to itself from its own predicted state."""
    sh = _horizon(grid_plan, max_iter=200)
    s5 = sh.predict(REST, grid_plan[:5])[-1]
    s5[5] += 0.2  # a kick at interval 5
    first = sh.solve(5, SwingState.of(s5), grid_plan)
    assert first.ok
    plan = grid_plan.copy()
    plan[5:] = first.accel
    assert np.max(np.abs(plan - grid_plan)) > 0.05  # really another plan
    s12 = sh.predict(SwingState.of(s5), plan[5:12])[-1]
    again = sh.solve(12, SwingState.of(s12), plan)
    assert again.ok and np.max(np.abs(again.accel - plan[12:])) < 1e-4


def test_a_disturbance_is_corrected_by_replanning(grid_plan):
    """The model is the truth here: a kick to the swing at interval 5 stays without re-planning and
    is gone at arrival with it."""
    sh = _horizon(grid_plan, max_iter=200)
    final = {}
    for replan in (False, True):
        a = grid_plan.copy()
        s = sh.predict(REST, a[:5])[-1]
        s[5] += 0.3  # delta_dot x: the tray pushed along the move, 0.3 rad/s of swing
        for j in range(5, len(a)):
            if replan and j % 5 == 0 and len(a) - j >= 5:
                rp = sh.solve(j, SwingState.of(s), a)
                assert rp.ok, (j, rp.status)
                a[j:] = rp.accel
            s = sh.predict(SwingState.of(s), a[j:j + 1])[-1]
        w0 = math.sqrt(9.81 / LENGTH)
        final[replan] = math.hypot(s[2], s[5] / w0)
        assert abs(s[0] - 0.5) < 1e-6 or not replan
    assert final[False] > 0.02 and final[True] < 1e-4, final


def test_a_replan_past_its_deadline_keeps_the_plan(grid_plan):
    sh = _horizon(grid_plan, max_iter=1)
    kicked = SwingState(0.01, 0.1, (0.05, 0.0, -math.sqrt(1 - 0.05 ** 2)), (0.2, 0.0, 0.0))
    rp = sh.solve(5, kicked, grid_plan)
    assert not rp.ok and rp.accel is None and rp.status == "Maximum_Iterations_Exceeded" and rp.iterations == 1
    move = GridMove(grid_plan, PERIOD)
    player = Replanning(move, sh, PERIOD)
    obs = Observation(0.2, np.array([0.01, 0, 0]), np.array([0.1, 0, 0]), np.array([0.02, 0, -0.3]), np.zeros(3))
    for t in np.arange(0, 0.24, PERIOD):
        player(float(t), obs)
    assert len(player.log) == 1 and np.array_equal(player.accel, grid_plan)
    assert player.summary()["fallbacks"] == 1


def test_settings_and_calls_are_checked(grid_plan):
    for bad in ({"every": 0}, {"max_iter": 2.5}, {"deadline_s": -1.0}, {"min_remaining": True}):
        with pytest.raises(ValueError):
            ReplanSettings(**bad)
    sh = _horizon(grid_plan)
    with pytest.raises(ValueError, match="at must be an interval"):
        sh.solve(0, REST, grid_plan)
    with pytest.raises(ValueError, match="accel must have"):
        sh.solve(3, REST, grid_plan[:-1])
    with pytest.raises(ValueError, match="plan: the re-planner is built for"):
        Replanning(GridMove(grid_plan[:-2], PERIOD), sh, PERIOD)


def test_the_measured_state_takes_the_calibrated_rest_out():
    obs = Observation(0.0, np.array([0.2, 0, 0]), np.array([0.1, 0, 0]), np.array([0.23, 0.0, -0.3]),
                      np.array([0.1, 0, 0]))
    st = measured_state(obs, (0.03, 0.0))
    assert st.p == 0.2 and st.v == 0.1
    assert st.delta == pytest.approx((0.0, 0.0, -1.0)) and st.delta_dot == pytest.approx((0.0, 0.0, 0.0))


def test_the_generated_step_plays_the_first_plan_and_says_the_replanning_is_not_in_it(board_plan):
    from traydesign.codegen.step import PLANNED, default_options, plan_for

    assert PLANNED["mintime-replan+mpc"] == PLANNED["fastest-replan+mpc"] == "mpc"
    system = preset("paper")
    opts = default_options("mintime-replan+mpc", system)
    spec = plan_for("mintime-replan+mpc", system, opts, 1.0, plan=board_plan)
    np.testing.assert_allclose(spec.velocity[:-1], board_plan.velocity_at_ticks()[:-1])
    assert "not part of this step" in spec.parameters["kind"]
    assert "not part" not in plan_for("mintime+mpc", system, opts, 1.0, plan=board_plan).parameters["kind"]


def test_the_scoreboard_replans_on_the_grid_of_either_loop_late_by_its_period(board_plan):
    """The scoreboard builds the re-planning move (the stabilizer switches on at the plan's end), and
    in the ideal and the hardware-like loop alike a re-plan is asked every 5 periods and takes effect
    5 periods after its measurement."""
    from traydesign.scoreboard import Loop, wrap_loop
    from traydesign.sim import simulate

    system = preset("paper")
    task = Task(1.0, LIM, PERIOD)
    n = len(board_plan.accel)
    ctrl, info = build(Candidate.parse("mintime-replan+mpc"), task, ControllerModel(system), plan=board_plan)
    assert isinstance(ctrl, Schedule) and ctrl.segments[1][0] == pytest.approx(n * PERIOD)
    move = info["replanning"]
    assert isinstance(move, Replanning) and ctrl.segments[0][1] is move and move.duration == pytest.approx(info["t_arrival"])
    for loop in (Loop.IDEAL, Loop.HARDWARE):
        outer, _ = wrap_loop(ctrl, loop, task, seed=0)
        simulate(system, outer, duration=info["t_arrival"], dt=0.01, target_world=task.target_world)
        assert [r.at for r in move.log] == list(range(10, n - 5 + 1, 5)), loop
