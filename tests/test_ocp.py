"""Minimum-time optimal control: constraints hold, lower bounds hold, nothing beats it."""

import math

import numpy as np
import pytest

from traydesign.controllers import pump_schedule
from traydesign.controllers.base import Sampled
from traydesign.scoreboard import (Candidate, ControllerModel, Loop, MinTimeRequest, Task, build_solving_plan,
                                   settle_time, solve_plan, wrap_loop)
from traydesign.controllers.shaping import MotionLimits, make_move, swing_period
from traydesign.controllers.shaping import Feedforward, GridMove
from traydesign.params import preset
from traydesign.planner.bounds import (equivalent_length, friction_surrogate, min_time_damping, min_time_transport,
                                       planned_transport, simulate_spherical, worst_case_pumping)
from traydesign.models import so3_exp
from traydesign.sim import simulate

SYSTEM = preset("paper")
LIMITS = MotionLimits()


@pytest.fixture(scope="module")
def transport_1m():
    return min_time_transport(equivalent_length(SYSTEM), 1.0, LIMITS.a_max, LIMITS.v_max, n=50)


def test_min_time_transport_respects_its_constraints(transport_1m):
    r = transport_1m
    assert r.success and r.info["max_violation"] < 1e-6
    assert np.max(np.linalg.norm(r.u[:, :2], axis=1)) <= 1.0 + 1e-6
    # re-simulated on a finer integration grid: still at rest on arrival, speed bound holds
    xs = simulate_spherical(r.info["length"], r.x[0], r.u, r.T / len(r.u), substeps=12)
    assert np.max(np.linalg.norm(xs[:, 9:11], axis=1)) <= 1.0 + 1e-6
    assert abs(xs[-1, 3] - 1.0) < 1e-4 and np.max(np.abs(xs[-1, [6, 7, 9, 10, 12, 13]])) < 1e-4
    # no faster than the swing-free bang-bang bound (2 sqrt(D / a) = 2 s for 1 m at v = 1)
    assert r.T >= 2.0 - 1e-6


@pytest.fixture(scope="module")
def plan_1m():
    return planned_transport(equivalent_length(SYSTEM), 1.0, 0.04, LIMITS.a_max, LIMITS.v_max, LIMITS.j_max,
                             n_free=50)


def test_planned_transport_is_on_the_grid_and_respects_every_limit(plan_1m, transport_1m):
    r, h = plan_1m, 0.04
    assert r.success and r.info["max_violation"] < 1e-6
    n = len(r.u)
    assert abs(r.T - n * h) < 1e-12 and np.allclose(np.diff(r.t), h)
    # the grid costs less than one interval over the jerk-bounded free-time optimum, which
    # costs more than the unbounded one
    assert r.info["T_free"] - 1e-6 <= r.T < r.info["T_free"] + h + 1e-9
    assert r.info["T_free"] > transport_1m.T
    du = np.diff(np.vstack([np.zeros(2), r.u[:, :2], np.zeros(2)]), axis=0)
    assert np.max(np.linalg.norm(du, axis=1)) <= LIMITS.j_max * h + 1e-6
    assert np.max(np.linalg.norm(r.u[:, :2], axis=1)) <= LIMITS.a_max + 1e-6
    xs = simulate_spherical(r.info["length"], r.x[0], r.u, h, substeps=12)
    assert np.max(np.linalg.norm(xs[:, 9:11], axis=1)) <= LIMITS.v_max + 1e-6
    assert abs(xs[-1, 3] - 1.0) < 1e-4 and np.max(np.abs(xs[-1, [6, 7, 9, 10, 12, 13]])) < 1e-4


def test_grid_move_is_played_exactly_by_the_feedforward(plan_1m):
    move = GridMove(plan_1m.u[:, 0], 0.04)
    assert abs(move.distance - 1.0) < 1e-6 and abs(move.velocity(move.duration)) < 1e-9
    ff = Feedforward(move, 0.04)
    assert abs(ff.duration - move.duration) < 1e-12
    for k in (0, 7, len(plan_1m.u) - 1):
        assert abs(ff(k * 0.04)[0] - plan_1m.u[k, 0]) < 1e-12
    # position is the exact double integral of the piecewise-constant input
    t = 0.5 * 0.04 + 10 * 0.04
    v10 = 0.04 * plan_1m.u[:10, 0].sum()
    assert abs(move.velocity(t) - (v10 + 0.02 * plan_1m.u[10, 0])) < 1e-12
    with pytest.raises(ValueError, match="accel"):
        GridMove([], 0.04)


def test_the_planned_move_leaves_the_true_tray_at_rest(plan_1m):
    """Planar swing of the compound tray + box = the point pendulum of its equivalent length,
    so the plan on the identified period arrives without swing on the full simulator."""
    task = Task(1.0, LIMITS)
    ctrl, info = build_solving_plan(Candidate.parse("mintime"), task, ControllerModel(SYSTEM))
    assert abs(info["t_arrival"] - plan_1m.T) < 1e-9
    outer, _ = wrap_loop(ctrl, Loop.IDEAL, task)
    res = simulate(SYSTEM, outer, duration=info["t_arrival"] + 1.0, target_world=task.target_world)
    after = res.t >= info["t_arrival"]
    assert np.max(res.relative_tray_speed()[after]) < 0.01
    assert abs(res.r[-1, 0] - 1.0) < 1e-3 and res.s_min > 0


def test_no_planned_move_beats_the_bound(transport_1m):
    period = swing_period(SYSTEM)
    for kind in ("plain", "zv", "zvd", "scurve"):
        assert make_move(kind, 1.0, LIMITS, period).duration > transport_1m.T
    assert solve_plan(MinTimeRequest(1.0, LIMITS, ControllerModel(SYSTEM).length, 0.04)).duration > transport_1m.T


def test_no_candidate_beats_the_bound_in_the_simulator(transport_1m):
    task = Task(1.0, LIMITS)
    for name in ("lqr", "ruckig-zv", "mintime+mpc"):
        ctrl, _ = build_solving_plan(Candidate.parse(name), task, ControllerModel(SYSTEM))
        outer, _ = wrap_loop(ctrl, Loop.IDEAL, task)
        res = simulate(SYSTEM, outer, duration=6.0, target_world=task.target_world)
        err = np.linalg.norm(res.r[:, :2] - task.target_world[:2], axis=1)
        ts = settle_time(res.t, res.relative_tray_speed(), err)
        assert ts is not None and ts >= transport_1m.T - 0.1  # 0.1 s: the 1 cm / 1 cm/s settle band


def test_min_time_damping_from_a_swing():
    th = math.radians(10)
    r = min_time_damping(equivalent_length(SYSTEM), (-math.sin(th), 0, -math.cos(th)), n=40)
    assert r.success and r.info["max_violation"] < 1e-6
    assert 0.2 < r.T < swing_period(SYSTEM)  # faster than waiting a period, not instantaneous
    assert np.max(np.linalg.norm(r.u[:, :2], axis=1)) <= 1.0 + 1e-6


def test_worst_case_pumping_beats_eq11_and_checks_in_the_simulator():
    s = SYSTEM
    ref = simulate(s, pump_schedule(0.5, 2.0), duration=6.0, stop_on_violation=True)
    n, T0 = 80, ref.t_fail
    tg = (np.arange(n) + 0.5) * T0 / n
    guess = ref.u[np.minimum((tg / 0.01).astype(int), len(ref.u) - 1)]
    r = worst_case_pumping(s, 0.5, guess, T0, n=n)
    assert r.success
    assert np.max(np.linalg.norm(r.u[:, :2], axis=1)) <= 0.5 + 1e-6
    assert r.T < ref.t_fail - 1.0  # much sooner than the eq. (11) heuristic (4.68 s)

    class Replay:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return r.u_at(t, hold=True)

    sim = simulate(s, Replay(), duration=r.T + 0.3, stop_on_violation=True)
    assert sim.t_fail is not None and abs(sim.t_fail - r.T) < 0.05


def test_friction_surrogate_is_n_c_times_s_star_on_the_pump_run():
    res = simulate(SYSTEM, Sampled(pump_schedule(0.5, 2.0), 0.04), duration=4.0)
    fs = friction_surrogate(SYSTEM)
    for k in range(0, len(res.t), 37):
        C = so3_exp(res.rotvec[k])
        m = float(fs(C, res.omega[k], C.T @ res.r_dot[k], res.u[k]))
        assert m / SYSTEM.n_contacts == pytest.approx(res.s_star[k], abs=1e-6)


def test_bad_inputs():
    with pytest.raises(ValueError, match="distance"):
        min_time_transport(0.3, -1.0)
    with pytest.raises(ValueError, match="a_max"):
        min_time_transport(0.3, 1.0, a_max=0.0)
    with pytest.raises(ValueError, match="^a "):
        worst_case_pumping(SYSTEM, a=-1)


def test_limited_memory_hessian_finds_the_same_minimum_time(transport_1m):
    """L-BFGS (what the bounds and the plans' free-time phase use) and the exact Hessian find the
    same T on the same problem."""
    quick = min_time_transport(equivalent_length(SYSTEM), 1.0, LIMITS.a_max, LIMITS.v_max, n=50,
                               hessian="limited-memory")
    assert quick.success and transport_1m.success
    assert abs(quick.T - transport_1m.T) <= 1e-6
    assert quick.info["max_violation"] <= 1e-6
