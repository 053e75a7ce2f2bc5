"""The MuJoCo engine against traydesign's rigid model and Coulomb friction (short runs)."""

import numpy as np
import pytest

from traydesign.controllers.base import Hold, Trapezoid
from traydesign.engine import SimResult, run
from traydesign.models import hanging_rotation, so3_exp, so3_log
from traydesign.params import GRAVITY, preset
from traydesign.sim_mujoco import (CREEP_TOLERANCE, NUMERICS, TIMESTEP, MujocoPlant, Numerics, creep_bound,
                                   model_xml, simulate_mujoco, slip_converged)

PAPER = preset("paper")


def test_hanging_at_rest_ropes_carry_the_weight():
    plant = MujocoPlant(PAPER, "hanging")
    res = run(plant, Hold(), 0.5, 0.01)
    ten = res.tensions[-1]
    assert ten.shape == (PAPER.n_ropes,) and (ten > 0).all()
    np.testing.assert_allclose(ten, ten.mean(), rtol=1e-3)  # symmetric load
    # the ropes' tension vectors (each along its rope, toward the pivot) sum to the total weight
    force = (ten[:, None] * plant.rope_directions()).sum(axis=0)
    weight = PAPER.combined_body.mass * GRAVITY
    np.testing.assert_allclose(force, [0.0, 0.0, weight], atol=2e-3 * weight)
    assert res.slip_max_m < 1e-5 and res.tray_tilt_deg_max < 0.01


@pytest.mark.parametrize("name", ["paper", "bottle"])
def test_small_swing_period_matches_linearised_model(name):
    system = preset(name)
    res = simulate_mujoco(system, Hold(), duration=4.0, dt=0.005, initial_rotvec=[0.03, 0.0, 0.0])
    y = res.C[:, 2, 1]  # tray normal's y component: the swing about x
    k = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tz = res.t[k] - y[k] / (y[k + 1] - y[k]) * (res.t[1] - res.t[0])
    period = float(np.mean(np.diff(tz)))
    assert len(tz) >= 3
    # 1 % would pass a rope 1 % too long; the declared stiff ropes give 6e-5
    assert period == pytest.approx(system.derived()["period_s"], rel=1e-3)


def test_recorded_pose_and_velocity_are_of_the_same_instant():
    # MuJoCo's semi-implicit Euler turns the tray by its new angular velocity (tray frame):
    # C[k+1] = C[k] exp(h omega[k+1]) holds to round-off only if each row's pose is of its own
    # time (mj_step alone leaves the poses of the state before the step)
    res = simulate_mujoco(PAPER, Hold(), duration=0.1, dt=TIMESTEP, initial_rotvec=[0.2, 0.1, 0.0])
    pred = np.array([C @ so3_exp(w * TIMESTEP) for C, w in zip(res.C[:-1], res.omega[1:])])
    np.testing.assert_allclose(res.C[1:], pred, rtol=0, atol=1e-12)


@pytest.mark.parametrize("margin", [0.05, -0.05])
def test_static_box_holds_below_mu_g_and_slides_above(margin):
    mu_g = PAPER.mu * GRAVITY
    a = mu_g * (1 - margin)  # margin > 0: below mu g
    res = simulate_mujoco(PAPER, Trapezoid(a, 1.0, 0.0), duration=1.0, dt=0.01, mode="static")
    if margin > 0:
        assert res.slip_max_m < CREEP_TOLERANCE / 100
    else:
        assert res.slip_max_m > CREEP_TOLERANCE


def test_sliding_box_relative_acceleration_is_coulomb():
    a = 1.3
    res = simulate_mujoco(PAPER, Trapezoid(a, 1.0, 0.0), duration=0.8, dt=0.01, mode="static")
    # the pivot's world trajectory is exact for the held input: a t^2 / 2
    np.testing.assert_allclose(res.r[:, 0], 0.5 * a * res.t**2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.r_dot[:, 0], a * res.t, rtol=0, atol=1e-12)
    sel = res.t > 0.2
    acc = 2 * np.polyfit(res.t[sel], res.obj_disp[sel, 0], 2)[0]
    # the box lags the tray: relative acceleration -(a - mu g) along the push, within 2 %
    assert acc == pytest.approx(-(a - PAPER.mu * GRAVITY), rel=0.02)
    assert abs(res.obj_disp[-1, 1]) < 1e-4 and res.yaw_max_rad < 1e-3


def test_slip_near_the_sliding_boundary_is_converged_in_the_step():
    # 10 % above mu g for 0.5 s, then braking at -a: a Coulomb block slides (a - mu g) T^2 / 2 and then
    # v^2 / (2 (a + mu g)) further before braking pulls it back; MuJoCo at its step and at half of it
    # agree by the validation's rule, and both are the closed form within 8 %
    mu_g = PAPER.mu * GRAVITY
    a, T = 1.1 * mu_g, 0.5
    v = (a - mu_g) * T
    coulomb = (a - mu_g) * T**2 / 2 + v**2 / (2 * (a + mu_g))
    slip = [simulate_mujoco(PAPER, Trapezoid(a, T, 0.0), duration=1.5, dt=0.01, mode="static", numerics=n).slip_max_m
            for n in (NUMERICS, NUMERICS.halved())]
    assert slip_converged(*slip)
    assert slip == pytest.approx([coulomb, coulomb], rel=0.08)


def test_convergence_rule_and_numerics_limits():
    assert slip_converged(1.19e-3, 1.0e-3) and not slip_converged(1.21e-3, 1.0e-3)  # 20 % of the finer one
    assert slip_converged(0.09e-3, 0.045e-3) and not slip_converged(0.11e-3, 0.055e-3)  # or 0.05 mm
    half = NUMERICS.halved()
    assert half.timestep == TIMESTEP / 2 and half.contact_solref == NUMERICS.contact_solref
    # the contact time constant resolved by several steps, and at least MuJoCo's two
    assert NUMERICS.contact_solref[0] >= 8 * NUMERICS.timestep and NUMERICS.rope_solref[0] >= 2 * NUMERICS.timestep
    with pytest.raises(ValueError, match="contact_solref"):
        Numerics(1e-3, (1.5e-3, 1.0))
    with pytest.raises(ValueError, match="timestep"):
        Numerics(0.0)
    assert f'timestep="{TIMESTEP!r}"' in model_xml(PAPER)
    assert creep_bound(PAPER) == pytest.approx(PAPER.mu * GRAVITY * NUMERICS.contact_solref[0] ** 2)


def test_an_offset_object_settles_at_its_hanging_equilibrium():
    # the object 3 cm off centre tilts the tray at rest: settled in that orientation, it stays there
    system = PAPER.with_(offset_x=0.03)
    rest = so3_log(hanging_rotation(system))
    assert np.linalg.norm(rest) > 0.01
    res = simulate_mujoco(system, Hold(), duration=1.0, dt=0.01, rest_rotvec=rest)
    np.testing.assert_allclose(res.C[0], hanging_rotation(system), atol=2e-4)
    assert np.max(np.linalg.norm(res.v_tray - res.r_dot, axis=1)) < 1e-3
    level = simulate_mujoco(system, Hold(), duration=1.0, dt=0.01)  # settled from level: it swings
    assert np.max(np.linalg.norm(level.v_tray - level.r_dot, axis=1)) > 10 * np.max(
        np.linalg.norm(res.v_tray - res.r_dot, axis=1))


def test_save_and_load_round_trip(tmp_path):
    res = simulate_mujoco(PAPER, Hold(), duration=0.05, dt=0.01, meta={"note": "x"})
    res.save(tmp_path / "r.npz")
    back = SimResult.load(tmp_path / "r.npz")
    for k in ("tensions", "C", "rotvec", "obj_disp", "obj_yaw"):
        np.testing.assert_array_equal(getattr(back, k), getattr(res, k))
    assert back.s_star is None and back.summary() == res.summary()
    assert back.meta["note"] == "x" and back.meta["engine"] == "mujoco"


def test_bad_input():
    with pytest.raises(ValueError, match="mode"):
        model_xml(PAPER, "point-mass")
    with pytest.raises(ValueError, match="dt must be a positive multiple"):
        simulate_mujoco(PAPER, Hold(), duration=1.0, dt=0.0011)
    with pytest.raises(ValueError, match="controller"):
        simulate_mujoco(PAPER, lambda_ctrl(), duration=0.1, dt=0.01)


def lambda_ctrl():
    class Bad:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.array([np.nan, 0.0, 0.0])

    return Bad()
