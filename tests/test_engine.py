"""The engine protocol: one loop (``engine.run``) for any plant, one result for both engines, and
the three swing angles of ``traydesign.models``."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign.controllers.base import Hold, Trapezoid
from traydesign.engine import Channel, PlantState, SimResult, StepOutput, run
from traydesign.models import (com_swing_rad, hanging_rotation, so3_exp, so3_exp_rows, so3_log, tray_line_swing_rad,
                               tray_tilt_rad)
from traydesign.params import preset
from traydesign.sim import Plant
from traydesign.sim_mujoco import MujocoPlant

PAPER = preset("paper")
COMMON = ("t", "u", "r", "r_dot", "rotvec", "omega", "r_tray", "v_tray", "tensions")


# --------------------------------------------------------------------------- a plant of our own
class Carried:
    """A tray held rigidly ``drop`` m below a pivot that moves exactly as ``u`` (held over each
    step) says; its margin is ``v_limit`` minus the pivot speed after a push (m/s; none while
    ``u = 0``), violated when negative; it observes the pivot's height."""

    engine, mode, keeps_matrices = "carried", "static", False
    observed = (Channel("height"),)
    stepped = (Channel("margin", (), math.nan),)

    def __init__(self, system, v_limit: float = math.inf, drop: float = 0.3):
        self.system, self.v_limit, self.c = system, v_limit, np.array([0.0, 0.0, -drop])
        self.prepared = None

    def prepare(self, dt, n_steps):
        if dt > 0.05:
            raise ValueError(f"dt: the carried tray wants at most 0.05 s, got {dt}")
        self.prepared = (dt, n_steps)

    def reset(self, initial_rotvec, initial_omega_body, rest_rotvec):
        self.r, self.r_dot = np.zeros(3), np.zeros(3)

    def observe(self):
        return PlantState(self.r, self.r_dot, np.eye(3), np.zeros(3), self.r + self.c, self.r_dot.copy(),
                          (float(self.r[2]),))

    def step(self, t, u_world, dt):
        self.r = self.r + self.r_dot * dt + 0.5 * u_world * dt * dt
        self.r_dot = self.r_dot + u_world * dt
        margin = self.v_limit - float(np.linalg.norm(self.r_dot))
        return StepOutput((None if not u_world.any() else margin,), margin < 0)

    def describe(self):
        return {"v_limit": self.v_limit}

    def fields(self, recorded):
        return {"s_star": recorded["margin"], "tensions": np.zeros((len(recorded["height"]), 0))}


def test_a_plant_of_our_own_runs_through_the_loop():
    a, t_acc, t_cruise = 1.0, 1.0, 0.5
    calls = []
    plant = Carried(PAPER, v_limit=10.0)
    res = run(plant, Trapezoid(a, t_acc, t_cruise), 3.0, 0.01, target_world=[1.5, 0.0, 0.0],
              progress=lambda k, n: calls.append((k, n)), meta={"note": "x"})
    assert plant.prepared == (0.01, 300) and calls == [(k + 1, 300) for k in range(300)]
    np.testing.assert_array_equal(res.t, np.arange(300) * 0.01)
    # the pivot of the held input: the trapezoid's closed form, and the tray rigidly below it
    t = res.t
    x = np.where(t <= 1, 0.5 * t**2, np.where(t <= 1.5, 0.5 + (t - 1), 1.0 + 0.5 - 0.5 * (2.5 - np.minimum(t, 2.5))**2))
    np.testing.assert_allclose(res.r[:, 0], x, atol=1e-9)
    np.testing.assert_allclose(res.r_tray - res.r, np.tile(plant.c, (300, 1)), atol=1e-15)
    assert res.pivot_error_final == pytest.approx(0.0, abs=1e-9) and res.tray_speed_final == pytest.approx(0, abs=1e-12)
    assert float(res.final["t"]) == pytest.approx(3.0) and res.final["r"][0] == pytest.approx(1.5, abs=1e-9)
    # the derived metrics of the one result type
    assert np.all(res.tray_tilt == 0) and res.tray_tilt_deg_max == 0.0 and np.all(res.rotvec == 0)
    assert res.settling_time(0.0) == 0.0 and res.rest_speed_after(2.5) == 0.0
    assert res.sample_at(2.5) == 250 and res.sample_at(99.0) == 299
    # the plant's channels: its margin (NaN where it gave none: at rest) and its metadata
    assert res.s_star[0] == pytest.approx(10.0 - 0.01) and np.isnan(res.s_star[120]) and np.isnan(res.s_star[-1])
    assert res.s_min == pytest.approx(9.0, abs=1e-9) and res.t_fail is None
    assert res.meta["engine"] == "carried" and res.meta["v_limit"] == 10.0 and res.meta["note"] == "x"
    assert res.slip is None and res.obj_disp is None and res.f_contact is None


def test_stop_on_violation_keeps_the_state_of_the_violating_step():
    plant = Carried(PAPER, v_limit=0.505)
    res = run(plant, Trapezoid(1.0, 1.0, 0.0), 2.0, 0.01, stop_on_violation=True)
    assert len(res.t) == 51 and res.t_fail == pytest.approx(0.5) and res.meta["stopped_on_violation"]
    assert float(res.final["t"]) == res.t[-1]
    np.testing.assert_array_equal(res.final["r"], res.r[-1])  # before that step moved it
    full = run(plant, Trapezoid(1.0, 1.0, 0.0), 2.0, 0.01)
    assert len(full.t) == 200 and not full.meta["stopped_on_violation"]
    np.testing.assert_array_equal(full.r[:51], res.r)


def test_the_loop_checks_its_inputs_for_any_plant():
    class Returns:
        def __init__(self, u):
            self.u = u

        def reset(self):
            pass

        def __call__(self, t, obs):
            return self.u

    for u, needle in ((np.array([np.nan, 0, 0]), "non-finite"), (np.zeros(2), "shape"), ("fast", "3 numbers")):
        with pytest.raises(ValueError, match=f"controller: .*{needle}"):
            run(Carried(PAPER), Returns(u), 0.1, 0.01)
    with pytest.raises(ValueError, match="^dt: the carried tray"):
        run(Carried(PAPER), Hold(), 1.0, 0.1)
    for kw, name in (({"duration": 0.0}, "duration"), ({"initial_rotvec": [1, 2]}, "initial_rotvec"),
                     ({"target_world": [0, 0, math.inf]}, "target_world")):
        with pytest.raises(ValueError, match=name):
            run(Carried(PAPER), Hold(), **{"duration": 1.0, **kw})


# --------------------------------------------------------------------------- both engines, one result
@pytest.fixture(scope="module")
def both():
    kw = dict(initial_rotvec=[0.03, 0.0, 0.0], target_world=[0.0, 0.0, 0.0])
    return {name: run(plant, Hold(), 0.5, 0.01, **kw)
            for name, plant in (("traydesign", Plant(PAPER)), ("mujoco", MujocoPlant(PAPER)))}


def test_both_engines_give_the_same_fields(both):
    rigid, mj = both["traydesign"], both["mujoco"]
    for k in COMMON:
        assert getattr(rigid, k).shape == getattr(mj, k).shape, k
    assert rigid.final.keys() == mj.final.keys()
    common_meta = {"engine", "system", "mode", "dt", "duration", "version", "wall_s", "steps", "target_world"}
    assert common_meta <= rigid.meta.keys() & mj.meta.keys()
    assert (rigid.meta["engine"], mj.meta["engine"]) == ("traydesign", "mujoco")
    # the engine's own quantities, None on the other one
    assert rigid.s_star is not None and rigid.f_contact is not None and rigid.obj_disp is None and rigid.slip is None
    assert mj.s_star is None and mj.s_min is None and mj.obj_disp is not None and mj.slip_max_m < 1e-5
    shared = {"pivot_error_final", "tray_speed_final", "steps", "wall_s", "swing_deg_max"}
    assert shared | {"s_min", "t_fail", "margin_established"} == rigid.summary().keys()
    assert shared | {"object_slip_max_m", "object_yaw_max_rad"} == mj.summary().keys()


def test_both_engines_swing_the_same_pendulum(both):
    rigid, mj = both["traydesign"], both["mujoco"]
    assert rigid.tray_tilt[0] == pytest.approx(0.03, abs=1e-9) and mj.tray_tilt[0] == pytest.approx(0.03, abs=1e-4)
    np.testing.assert_allclose(rigid.tray_tilt, mj.tray_tilt, atol=2e-3)
    np.testing.assert_allclose(rigid.r_tray, mj.r_tray, atol=1e-3)
    assert rigid.pivot_error_final == mj.pivot_error_final == 0.0


def test_orientation_matrices_and_rotation_vectors_agree(both):
    rigid, mj = both["traydesign"], both["mujoco"]
    np.testing.assert_array_equal(rigid.C, so3_exp_rows(rigid.rotvec))  # the rigid engine keeps rotvec
    np.testing.assert_array_equal(mj.rotvec, so3_log(mj.C))  # MuJoCo keeps its matrices
    np.testing.assert_allclose(rigid.C, so3_exp_rows(so3_log(rigid.C)), rtol=0, atol=1e-14)


def test_a_result_round_trips_through_its_file(both, tmp_path):
    for name, res in both.items():
        res.save(tmp_path / f"{name}.npz")
        back = SimResult.load(tmp_path / f"{name}.npz")
        for k in SimResult.ARRAYS:
            a, b = getattr(res, k), getattr(back, k)
            assert (a is None) == (b is None), k
            if a is not None:
                np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(back.C, res.C)
        assert back.summary() == res.summary()


def test_the_start_rest_orientation_then_the_turn_on_the_rigid_engine():
    system = PAPER.with_(offset_x=0.03)
    rest = so3_log(hanging_rotation(system))
    still = run(Plant(system), Hold(), 1.0, 0.01, rest_rotvec=rest)
    np.testing.assert_allclose(still.C[0], hanging_rotation(system), atol=1e-12)
    assert np.max(still.relative_tray_speed()) < 1e-6  # an equilibrium: nothing moves
    level = run(Plant(system), Hold(), 1.0, 0.01)
    assert np.max(level.relative_tray_speed()) > 1e-2  # started level, the offset object swings it
    turn = np.array([0.0, 0.1, 0.0])
    both = run(Plant(system), Hold(), 0.02, 0.01, rest_rotvec=rest, initial_rotvec=turn)
    np.testing.assert_allclose(both.C[0], so3_exp(turn) @ hanging_rotation(system), atol=1e-12)
    assert com_swing_rad(both.C[0], system.combined_body.c) == pytest.approx(0.1, abs=1e-9)


# --------------------------------------------------------------------------- the three swing angles
def test_tray_tilt_is_the_normals_angle_whatever_the_yaw():
    for theta in (0.0, 0.1, 1.0, 3.0):
        for yaw in (0.0, 0.7):
            C = so3_exp(np.array([0.0, 0.0, yaw])) @ so3_exp(np.array([theta, 0.0, 0.0]))
            assert tray_tilt_rad(C) == pytest.approx(theta, abs=1e-7)
    stack = np.stack([so3_exp(np.array([0.0, th, 0.0])) for th in (0.1, 0.2)])
    np.testing.assert_allclose(tray_tilt_rad(stack), [0.1, 0.2], atol=1e-12)


def test_com_swing_is_zero_at_the_hanging_equilibrium_where_the_tray_tilts():
    system = PAPER.with_(offset_x=0.03)
    C = hanging_rotation(system)
    assert com_swing_rad(C, system.combined_body.c) == pytest.approx(0.0, abs=1e-12)
    assert tray_tilt_rad(C) > 0.01  # the tray itself is not level there
    turned = so3_exp(np.array([0.0, 0.2, 0.0])) @ C
    assert com_swing_rad(turned, system.combined_body.c) == pytest.approx(0.2, abs=1e-12)


def test_tray_line_swing_of_a_point_at_angle_theta():
    for theta in (0.0, 0.3, 1.2):
        L = 0.7
        r_pivot = np.array([1.0, 2.0, 3.0])
        r_tray = r_pivot + L * np.array([math.sin(theta), 0.0, -math.cos(theta)])
        assert tray_line_swing_rad(r_tray, r_pivot) == pytest.approx(theta, abs=1e-12)
    assert math.isnan(tray_line_swing_rad(np.ones(3), np.ones(3)))


@settings(max_examples=100, deadline=None)
@given(d=st.lists(st.tuples(*[st.floats(-2.0, 2.0)] * 3).filter(lambda v: sum(x * x for x in v) > 1e-6),
                  min_size=1, max_size=8))
def test_one_sample_and_a_series_give_the_same_swing(d):
    """A sample alone (scalar arithmetic, as a controller calls it per step) and inside a series
    (vectorized) agree to round-off (amplified near zero swing by the arccos: ~1e-8 rad)."""
    d = np.array(d)
    series = tray_line_swing_rad(d, np.zeros_like(d))
    one = [tray_line_swing_rad(v, np.zeros(3)) for v in d]
    np.testing.assert_allclose(series, one, rtol=0, atol=1e-7)
    C = np.stack([so3_exp(v) for v in d])
    c = np.array([0.01, -0.02, -0.5])
    np.testing.assert_allclose(com_swing_rad(C, c), [com_swing_rad(M, c) for M in C], rtol=0, atol=1e-7)
