"""The simulator: SO(3) integration, the three modes against closed forms, the loop itself,
the two contact paths in the loop, storage, bad inputs, and the simulate/bench commands."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from traydesign import bench
from traydesign.cli import main
from traydesign.controllers import paper_schedule, pump_schedule
from traydesign.controllers.base import Hold, Trapezoid
from traydesign.engine import SimResult, run
from traydesign.models import pendulum_energy, so3_exp, so3_log
from traydesign.params import GRAVITY, preset
from traydesign.sim import Plant, lie_euler_step, simulate

PAPER = preset("paper")


# --------------------------------------------------------------------------- SO(3)
@settings(max_examples=200, deadline=None)
@given(phi=st.tuples(*[st.floats(-4.0, 4.0)] * 3), scale=st.sampled_from([1.0, 1e-3, 1e-6, 1e-9, 0.0]))
def test_so3_exp_matches_scipy_and_is_a_rotation(phi, scale):
    v = np.array(phi) * scale
    R = so3_exp(v)
    np.testing.assert_allclose(R, Rotation.from_rotvec(v).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-14)


def test_so3_exp_of_a_diverged_state_is_nan_not_an_exception():
    assert np.isnan(so3_exp(np.array([np.inf, 0.0, 0.0]))).all()
    assert np.isnan(so3_exp(np.array([np.nan, 0.0, 0.0]))).all()


def test_so3_log_inverts_exp():
    rng = np.random.default_rng(0)
    v = rng.uniform(-1, 1, (50, 3)) * 1.8  # norms below pi: the principal branch
    np.testing.assert_allclose(so3_log(np.array([so3_exp(x) for x in v])), v, atol=1e-12)


def test_so3_drift_after_1e5_lie_euler_steps():
    """The integrator loop of simulate (lie_euler_step with the 3D pendulum's omega_dot) keeps C
    on SO(3): ||C^T C - 1|| < 1e-9 after 10^5 steps of a driven tray swinging in 3D (it ends up
    whirling at tens of rad/s: many large rotations per second)."""
    plant = Plant(PAPER, "hanging")
    r, rd, C, w = np.zeros(3), np.zeros(3), so3_exp(np.array([0.4, -0.3, 0.0])), np.array([0.5, 0.8, 0.3])
    dt = 0.01
    for k in range(100_000):
        u = np.array([math.sin(0.7 * k * dt), math.cos(0.3 * k * dt), 0.0])
        w_dot = plant.eval_demand(C, w, rd, u)[0:3]
        r, rd, C, w = lie_euler_step(r, rd, C, w, u, w_dot, dt)
    assert np.linalg.norm(C.T @ C - np.eye(3)) < 1e-9
    assert np.linalg.det(C) == pytest.approx(1.0, abs=1e-9)
    assert np.all(np.isfinite(w)) and np.max(np.abs(w)) > 5.0


def test_lie_euler_step_is_semi_implicit_and_pure():
    r, rd, C, w = np.array([1.0, 2, 3]), np.array([0.1, 0, 0]), np.eye(3), np.array([0, 0, 0.5])
    u, wd, dt = np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), 0.1
    copies = [a.copy() for a in (r, rd, C, w)]
    r1, rd1, C1, w1 = lie_euler_step(r, rd, C, w, u, wd, dt)
    for a, b in zip((r, rd, C, w), copies):
        np.testing.assert_array_equal(a, b)  # inputs untouched
    np.testing.assert_allclose(rd1, [0.2, 0, 0])
    np.testing.assert_allclose(r1, [1.02, 2, 3])  # uses the updated velocity
    np.testing.assert_allclose(w1, [0, 0, 0.6])
    np.testing.assert_allclose(C1, so3_exp(dt * w1))  # uses the updated angular velocity
    r2, rd2, C2, w2 = lie_euler_step(r, rd, C, w, u, wd, dt, rotate=False)
    assert C2 is C and w2 is w


# --------------------------------------------------------------------------- the loop
def test_simulate_is_the_documented_loop():
    """simulate == observe, demand, contact, lie_euler_step, step by step (exactly)."""
    plant = Plant(PAPER, "hanging")
    ctrl = Trapezoid(1.5, 0.3, 0.1)
    res = run(plant, ctrl, 0.8, 0.01, initial_omega_body=[0.1, -0.2, 0.05])
    r, rd, C, w = np.zeros(3), np.zeros(3), np.eye(3), np.array([0.1, -0.2, 0.05])
    for k in range(80):
        t = k * 0.01
        assert res.t[k] == t
        np.testing.assert_array_equal(res.r[k], r)
        np.testing.assert_array_equal(res.omega[k], w)
        np.testing.assert_allclose(res.rotvec[k], so3_log(C), atol=1e-15)
        np.testing.assert_allclose(res.r_tray[k], r + C @ plant.c_tray, atol=1e-15)
        np.testing.assert_allclose(res.v_tray[k], rd + C @ np.cross(w, plant.c_tray), atol=1e-15)
        u = ctrl.accel_at(t) * np.array([1.0, 0, 0])
        np.testing.assert_array_equal(res.u[k], u)
        out = plant.eval_demand(C, w, rd, u).copy()
        np.testing.assert_allclose(out, np.concatenate(plant.demand(C, w, C.T @ rd, u)), atol=1e-12)
        wd, w_obj, w_tot = out[0:3], out[6:12], out[12:18]
        c = plant.contact.solve(w_obj, w_tot)
        assert res.s_star[k] == c.s_star
        np.testing.assert_array_equal(res.f_contact[k], c.f_contact)
        np.testing.assert_array_equal(res.tensions[k], c.tensions)
        r, rd, C, w = lie_euler_step(r, rd, C, w, u, wd, 0.01)
    np.testing.assert_array_equal(res.final["r"], r)
    np.testing.assert_array_equal(res.final["C"], C)


def test_static_tray_closed_form_along_the_profile():
    """Static tray, trapezoid a = 1: s* = (mu m g - m a)/n_c while accelerating or braking,
    mu m g / n_c cruising and at rest; C stays the identity."""
    s = preset("paper", tray="static")
    res = simulate(s, Trapezoid(1.0, 2.0, 2.0), duration=8.0, mode="static")
    m, mu = s.obj.mass, s.mu
    a = np.linalg.norm(res.u, axis=1)
    expect = (mu * m * GRAVITY - m * a) / 4
    np.testing.assert_allclose(res.s_star, expect, atol=1e-6)
    assert res.s_star[0] == pytest.approx(-0.002375, abs=1e-6)
    assert res.t_fail == 0.0 and res.s_min == pytest.approx(-0.002375, abs=1e-6)
    np.testing.assert_array_equal(res.rotvec, 0.0)
    np.testing.assert_array_equal(res.omega, 0.0)
    assert res.tensions.shape == (800, 0)
    assert res.pivot_error_final is None
    np.testing.assert_allclose(res.final["r"], [8.0, 0, 0], atol=1e-9)  # 1 * 2 * (2 + 2) m


def test_hanging_tray_at_rest_stays_at_rest():
    res = simulate(PAPER, Hold(), duration=2.0)
    np.testing.assert_allclose(res.s_star, PAPER.mu * PAPER.obj.mass * GRAVITY / 4, atol=1e-6)
    np.testing.assert_array_equal(res.r, 0.0)
    assert np.max(np.abs(res.omega)) < 1e-12
    assert res.tray_speed_final < 1e-12 and res.t_fail is None


def test_point_mass_mode_never_shears():
    ctrl, target, _ = paper_schedule(PAPER, 3.0, "none")
    res = simulate(PAPER, ctrl, duration=8.0, mode="point-mass", target_world=target)
    assert np.max(np.abs(res.f_contact[..., :2])) < 1e-6
    np.testing.assert_allclose(res.s_star, PAPER.mu * res.f_contact[..., 2].sum(axis=1) / 4, atol=1e-7)
    assert res.t_fail is None
    assert np.max(np.abs(res.rotvec)) > 0.1  # it does swing


def test_free_swing_energy_error_is_first_order_and_does_not_drift():
    """Fixed pivot, released at 0.4 rad, 30 s: the semi-implicit scheme's energy error is a
    bounded oscillation that halves with dt (first order), with no secular drift."""
    E = pendulum_energy(PAPER.combined_body)
    e_rest = float(E(np.eye(3), np.zeros(3)))
    ptp = {}
    for dt in (0.01, 0.005):
        res = simulate(PAPER, Hold(), duration=30.0, dt=dt, initial_rotvec=[0.4, 0.0, 0.0])
        swing = np.array([float(E(so3_exp(x), w)) for x, w in zip(res.rotvec, res.omega)]) - e_rest
        tenth = len(swing) // 10
        assert swing[-tenth:].mean() == pytest.approx(swing[:tenth].mean(), rel=3e-3)
        ptp[dt] = np.ptp(swing) / swing[0]
    assert ptp[0.01] < 0.07
    assert ptp[0.01] / ptp[0.005] == pytest.approx(2.0, rel=0.1)


def test_fast_and_cvxpy_paths_give_the_same_run():
    """Both paths in the loop (a pumped, swinging tray with an offset object): s* within 1e-6."""
    s = PAPER.with_(offset_x=0.03)
    runs = [simulate(s, pump_schedule(0.5, 1.0), duration=3.0, solver=sol) for sol in ("clarabel", "cvxpy")]
    np.testing.assert_array_equal(runs[0].r, runs[1].r)  # the contact does not feed back
    np.testing.assert_allclose(runs[0].s_star, runs[1].s_star, atol=1e-6, rtol=0)
    assert runs[0].meta["solver"] == "clarabel" and runs[1].meta["solver"] == "cvxpy"


def test_pump_failure_and_stop_on_violation():
    """Sec. VI-C: a = 0.5 for 2 s, then eq. (11): the first violation near t = 4.69 s (paper)."""
    res = simulate(PAPER, pump_schedule(0.5, 2.0), duration=10.0, stop_on_violation=True)
    assert res.t_fail == pytest.approx(4.69, abs=0.05)
    assert res.t[-1] == res.t_fail and res.s_star[-1] < 0 and np.all(res.s_star[:-1] >= 0)
    assert res.meta["stopped_on_violation"] and res.meta["steps"] == len(res.t)
    assert float(res.final["t"]) == res.t_fail
    assert np.max(np.linalg.norm(res.u, axis=1)) == pytest.approx(0.5)


def test_controller_gets_copies_of_the_state():
    class Vandal:
        def reset(self):
            pass

        def __call__(self, t, obs):
            for a in (obs.r_pivot_world, obs.v_pivot_world, obs.r_tray_world, obs.v_tray_world):
                a[:] = 99.0
            return np.array([1.0, 0.0, 0.0])

    a = simulate(PAPER, Vandal(), duration=0.5)
    b = simulate(PAPER, Trapezoid(1.0, 1.0, 0.0), duration=0.5)
    for k in ("r", "r_dot", "r_tray", "v_tray", "s_star"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))


# --------------------------------------------------------------------------- storage
@pytest.mark.parametrize("mode", ["hanging", "static"])
def test_save_load_round_trip(tmp_path, mode):
    ctrl, target, t_stab = paper_schedule(PAPER, 1.0, "lqr" if mode == "hanging" else "none")
    res = simulate(PAPER, ctrl, duration=9.0, mode=mode, target_world=target, meta={"t_stabilize": t_stab})
    path = tmp_path / "run.npz"
    res.save(path)
    back = SimResult.load(path)
    assert res.obj_disp is None and back.obj_disp is None and back.obj_yaw is None
    for k in ("t", "u", "r", "r_dot", "rotvec", "omega", "r_tray", "v_tray", "tensions", "s_star", "f_contact"):
        a, b = getattr(res, k), getattr(back, k)
        assert a.shape == b.shape and a.dtype == b.dtype, k
        np.testing.assert_array_equal(a, b)
    assert back.final.keys() == res.final.keys()
    for k in res.final:
        np.testing.assert_array_equal(back.final[k], res.final[k])
    assert back.meta == json.loads(json.dumps(res.meta))
    assert back.system == PAPER
    assert back.summary() == res.summary()
    assert back.settling_time(t_stab) == res.settling_time(t_stab)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, field", [
    ({"duration": 0}, "duration"), ({"duration": -1.0}, "duration"), ({"duration": math.nan}, "duration"),
    ({"duration": "long"}, "duration"), ({"dt": 0.0}, "dt"), ({"dt": -0.01}, "dt"), ({"dt": 20.0}, "dt"),
    ({"mode": "floating"}, "mode"), ({"solver": "gurobi"}, "solver"), ({"initial_rotvec": [0.1, 0.2]}, "initial_rotvec"),
    ({"initial_omega_body": [0, 0, math.inf]}, "initial_omega_body"), ({"target_world": "here"}, "target_world"),
])
def test_bad_inputs_raise_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        simulate(PAPER, Hold(), **kwargs)


@pytest.mark.parametrize("out", [np.zeros(2), np.array([np.nan, 0, 0]), "fast"])
def test_bad_controller_output(out):
    class Bad:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return out

    with pytest.raises(ValueError, match="controller"):
        simulate(PAPER, Bad(), duration=0.1)


def test_plant_pickles_by_rebuilding():
    import pickle

    plant = Plant(PAPER.with_(offset_x=0.02), "static", "cvxpy", cone="pyramid", facets=6)
    back = pickle.loads(pickle.dumps(plant))
    assert (back.system, back.mode, back.solver_name) == (plant.system, "static", "cvxpy")
    assert (back.geometry.cone, back.geometry.facets) == ("pyramid", 6)
    args = (np.eye(3), np.zeros(3), np.array([0.3, 0, 0]), np.array([0.5, 0.2, 0]))
    np.testing.assert_array_equal(back.eval_demand(*args), plant.eval_demand(*args))


@pytest.mark.parametrize("kwargs, field", [({"cone": "cube"}, "cone"), ({"cone": "pyramid", "facets": 2}, "facets")])
def test_bad_friction_model_raises_value_error_naming_the_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        Plant(PAPER, **kwargs)


# --------------------------------------------------------------------------- CLI
def test_cli_simulate_json_defaults(capsys):
    assert main(["simulate", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("s_min", "t_fail", "pivot_error_final", "tray_speed_final", "steps", "wall_s"):
        assert key in out
    assert out["steps"] == 1600 and out["t_fail"] is None and out["stabilize"] == "lqr"
    assert out["s_min"] > 0 and out["pivot_error_final"] < 0.01 and out["t_stabilize"] == 8.0


def test_cli_simulate_variants(capsys, tmp_path):
    assert main(["simulate", "--pump", "--stop-on-violation", "--json"]) == 0
    pump = json.loads(capsys.readouterr().out)
    assert pump["t_fail"] == pytest.approx(4.69, abs=0.05) and pump["accel"] == 0.5
    assert pump["pivot_error_final"] is None and pump["steps"] < 1600
    assert main(["simulate", "--tray", "static", "--duration", "3", "--json"]) == 0
    static = json.loads(capsys.readouterr().out)
    assert static["s_min"] == pytest.approx(-0.002375, abs=1e-6) and static["t_fail"] == 0.0
    assert main(["simulate", "--preset", "cup", "--tray", "static", "--duration", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["mu"] == 0.34  # Table I, static tray
    save = tmp_path / "r.npz"
    assert main(["simulate", "--point-mass", "--accel", "2", "--height", "0.2", "--length", "0.5", "--mu", "0.3",
                 "--stabilize", "lqr-noint", "--duration", "9",
                 "--dt", "0.02", "--save", str(save)]) == 0
    text = capsys.readouterr().out
    assert "point-mass" in text and "lqr-noint" in text and "saved" in text
    back = SimResult.load(save)
    assert back.system.obj.height == 0.2 and back.system.length == 0.5 and back.system.mu == 0.3
    assert back.meta["mode"] == "point-mass" and len(back.t) == 450


@pytest.mark.parametrize("argv", [
    ["--dt", "0"], ["--dt", "-0.01"], ["--duration", "0"], ["--preset", "nope"], ["--solver", "gurobi"],
    ["--mu", "-0.1"], ["--offset-x", "0.3"], ["--offset-y", "0.19"], ["--stabilize", "pid"], ["--dt", "30"],
    ["--pump", "--stabilize", "lqr"], ["--tray", "static", "--point-mass"], ["--accel", "-1"],
])
def test_cli_simulate_bad_input_one_line_exit_2(capsys, argv):
    extra = [] if "--duration" in argv else ["--duration", "0.5"]  # short, should it run at all
    code = _exit_code(["simulate", *argv, *extra])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "error" in err


def _exit_code(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse type errors exit from the parser
        return exc.code


def test_bench_sections_registry_and_cli(capsys):
    names = [n for n, _ in bench.SECTIONS]
    assert names[:4] == ["environment", "step", "contact", "nominal"]
    assert _exit_code(["bench", "--sections", "environment,nominal", "--repeats", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["sections"] == ["environment", "nominal"]
    assert out["nominal_steps"] == 1600 and out["nominal_sim_s"] > 0 and "speedup" not in out
    assert _exit_code(["bench", "--sections", "warp"]) == 2
    assert "unknown section" in capsys.readouterr().err
    with pytest.raises(ValueError, match="repeats_fast"):
        bench.BenchConfig(repeats_fast=0)
