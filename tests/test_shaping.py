"""ruckig moves and input shaping: residual swing, limits, identified period."""

import math

import numpy as np
import pytest
import scipy.linalg as sla
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign.controllers.shaping import (Feedforward, MotionLimits, Shaper, make_move, ruckig_move,
                                            swing_period)
from traydesign.models import linearize_reduced
from traydesign.planner.bounds import equivalent_length
from traydesign.params import GRAVITY, preset

P = 0.04
LIMITS = MotionLimits(v_max=1.0, a_max=1.0, j_max=5.0)


def residual_swing_deg(ff: Feedforward, length: float) -> float:
    """Swing amplitude (deg) left after ``ff`` on the linear pendulum, exact ZOH at P."""
    A, B = linearize_reduced(length)
    M = sla.expm(np.block([[A, B], [np.zeros((2, 12))]]) * P)
    Ad, Bd = M[:10, :10], M[:10, 10:]
    x = np.zeros(10)
    for k in range(int(round(ff.duration / P)) + 1):
        x = Ad @ x + Bd @ ff(k * P)[:2]
    w = math.sqrt(GRAVITY / length)
    assert abs(x[2] - ff.move.distance) < 1e-9 and abs(x[6]) < 1e-9  # arrived at rest
    return math.degrees(math.hypot(x[4], x[8] / w))


@pytest.mark.parametrize("distance", [1.0, 3.0])
def test_shaped_moves_leave_under_a_tenth_of_a_degree(distance):
    system = preset("paper")
    period, length = swing_period(system), equivalent_length(system)
    plain = residual_swing_deg(Feedforward(make_move("plain", distance, LIMITS), P), length)
    for kind in ("zv", "zvd"):
        shaped = residual_swing_deg(Feedforward(make_move(kind, distance, LIMITS, period, P), P), length)
        assert shaped < 0.1
        assert shaped < plain / 20
    if distance == 3.0:  # the unshaped move does swing: the test can tell shaping from none
        assert plain > 1.0


def test_plain_rounding_is_worse_than_split_delays():
    system = preset("paper")
    period, length = swing_period(system), equivalent_length(system)
    split = residual_swing_deg(Feedforward(make_move("zv", 3.0, LIMITS, period, P, grid="split"), P), length)
    rounded = residual_swing_deg(Feedforward(make_move("zv", 3.0, LIMITS, period, P, grid="round"), P), length)
    assert split < rounded


@pytest.mark.parametrize("kind", ["plain", "zv", "zvd", "scurve"])
def test_moves_respect_limits_and_arrive(kind):
    mv = make_move(kind, 2.0, LIMITS, swing_period(preset("paper")), P)
    t = np.linspace(-0.1, mv.duration + 0.1, 3001)
    v = np.array([mv.velocity(x) for x in t])
    a = np.array([mv.acceleration(x) for x in t])
    assert np.max(np.abs(v)) <= LIMITS.v_max + 1e-9
    assert np.max(np.abs(a)) <= LIMITS.a_max + 1e-9
    jerk = np.abs(np.diff(a)) / np.diff(t)
    assert np.max(jerk) <= LIMITS.j_max * 1.01
    assert abs(mv.position(mv.duration + 0.05) - 2.0) < 1e-6 and abs(v[-1]) < 1e-12


def test_feedforward_velocity_matches_plan_at_ticks():
    mv = make_move("zvd", 1.0, LIMITS, 1.1, P)
    ff = Feedforward(mv, P)
    v = 0.0
    for k in range(int(round(ff.duration / P)) + 1):
        assert abs(v - mv.velocity(k * P)) < 1e-12
        v += P * ff(k * P)[0]


def test_identified_period_matches_two_other_paths():
    s = preset("paper")
    assert swing_period(s) == pytest.approx(s.derived()["period_s"], rel=1e-9)
    off = s.with_(offset_x=0.05)  # asymmetric: the x-swing axis is y, not derived()'s x
    T = swing_period(off, (1.0, 0.0, 0.0))
    assert T == pytest.approx(2 * math.pi * math.sqrt(equivalent_length(off) / GRAVITY), rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(period=st.floats(0.5, 3.0), kind=st.sampled_from(["zv", "zvd"]))
def test_grid_shaper_properties(period, kind):
    sh = getattr(Shaper, kind)(period)
    assert sh.residual(2 * math.pi / period) < 1e-12
    g = sh.on_grid(P)
    assert min(g.amplitudes) > 0 and abs(sum(g.amplitudes) - 1) < 1e-12
    assert all(abs(d / P - round(d / P)) < 1e-9 for d in g.delays)
    assert g.residual(2 * math.pi / period) < 0.02


def test_bad_inputs():
    with pytest.raises(ValueError, match="a_max"):
        MotionLimits(a_max=0)
    with pytest.raises(ValueError, match="distance"):
        ruckig_move(-1.0, LIMITS)
    with pytest.raises(ValueError, match="period"):
        Shaper.zv(0.0)
    with pytest.raises(ValueError, match="kind"):
        make_move("zvdd", 1.0, LIMITS, 1.0)


def test_shaping_plans_nothing():
    """A planned move is a planner's solved :class:`GridMove` handed in; ``make_move`` makes only the
    ruckig move, plain or shaped (and says which)."""
    from traydesign.controllers.shaping import MOVE_KINDS

    assert MOVE_KINDS == ("plain", "zv", "zvd", "scurve")
    with pytest.raises(ValueError, match="move: unknown kind 'mintime' \\(choose from plain, zv, zvd, scurve\\)"):
        make_move("mintime", 1.0, LIMITS, 1.1)
