"""The integral-augmented LQR (paper Sec. IV): design, the linear closed loop, the control law."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign.controllers import hardware_schedule, make_stabilizer, paper_schedule
from traydesign.controllers.base import Observation, Schedule
from traydesign.controllers.lqr import GAMMA_MAX_DEFAULT, NOINT_INDEX, LQRController, design_lqr, make_lqr, \
    measured_state
from traydesign.models import STATE_NAMES, linearize_reduced
from traydesign.params import preset
from traydesign.sim import simulate


def obs(t=0.0, r=(0, 0, 0), v=(0, 0, 0), rt=(0, 0, -0.3), vt=(0, 0, 0)):
    return Observation(t, np.array(r, float), np.array(v, float), np.array(rt, float), np.array(vt, float))


# --------------------------------------------------------------------------- design
@pytest.mark.parametrize("integral", [True, False])
@pytest.mark.parametrize("length", [0.2, 0.3, 0.6])
def test_closed_loop_hurwitz(integral, length):
    d = design_lqr(length, integral=integral)
    n = 10 if integral else 8
    assert d.K.shape == (2, n) and d.A.shape == (n, n) and d.B.shape == (n, 2)
    eig = np.linalg.eigvals(d.A - d.B @ d.K)
    assert np.max(eig.real) < 0
    assert d.is_hurwitz
    # the reported eigenvalues are those of A - B K
    np.testing.assert_allclose(np.sort_complex(eig), np.sort_complex(d.eigenvalues), atol=1e-8)


@pytest.mark.parametrize("integral", [True, False])
@pytest.mark.parametrize("q,r", [(1.0, 0.1), (np.arange(1, 11.0), np.array([[0.3, 0.05], [0.05, 0.2]]))])
def test_gain_matches_direct_care(integral, q, r):
    """K equals R^-1 B'^T P with P from scipy's CARE solver on A', B' built here."""
    A, B = linearize_reduced(0.3)
    idx = list(range(10)) if integral else NOINT_INDEX
    A, B = A[np.ix_(idx, idx)], B[idx]
    n = len(idx)
    Q = q * np.eye(n) if np.ndim(q) == 0 else np.diag(np.asarray(q)[:n])
    R = r * np.eye(2) if np.ndim(r) == 0 else r
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K_ref = np.linalg.solve(R, B.T @ P)
    d = design_lqr(0.3, Q, R, integral=integral)
    np.testing.assert_allclose(d.K, K_ref, rtol=0, atol=1e-9)
    np.testing.assert_allclose(d.P, P, rtol=0, atol=1e-9)


def test_design_defaults_and_names():
    d = design_lqr(0.3)
    np.testing.assert_array_equal(d.Q, np.eye(10))
    np.testing.assert_array_equal(d.R, 0.1 * np.eye(2))
    assert d.states == tuple(STATE_NAMES)
    d8 = design_lqr(0.3, integral=False)
    assert d8.states == tuple(STATE_NAMES[2:])
    info = d.as_dict()
    assert info["Q_diag"] == [1.0] * 10 and info["R_diag"] == [0.1, 0.1] and len(info["eigenvalues_real"]) == 10
    # x/y decoupled: the x input does not see any y state
    assert np.all(d.K[0, 1::2] == 0) and np.all(d.K[1, 0::2] == 0)


@pytest.mark.parametrize("kwargs,field", [({"length": -1.0}, "length"), ({"length": 0.3, "q": -1.0}, "q"),
                                          ({"length": 0.3, "r": 0.0}, "r"), ({"length": 0.3, "q": np.eye(3)}, "q")])
def test_design_bad_input(kwargs, field):
    with pytest.raises(ValueError, match=field):
        design_lqr(**kwargs)


def test_controller_bad_input():
    d = design_lqr(0.3)
    for kw, field in (({"a_max": 0.0}, "a_max"), ({"gamma_max": -1.0}, "gamma_max"),
                      ({"target_world": [1.0]}, "target_world")):
        with pytest.raises(ValueError, match=field):
            LQRController(d, **kw)


# --------------------------------------------------------------------------- linear closed loop
def _linear_run(design, bias_u=np.zeros(2), bias_delta=np.zeros(2), T=40.0, dt=0.01):
    """Exact-discretized reduced linear model under ``u = -K x_meas + bias``: the pivot starts
    0.2 m from the target; returns the final state (n,)."""
    A, B, K = design.A, design.B, design.K
    n = A.shape[0]
    o = 2 if design.integral else 0  # offset of r_xy in the state
    # measured state: delta carries an unknown bias; input carries an unknown bias
    meas_bias = np.zeros(n)
    meas_bias[o + 2:o + 4] = bias_delta
    Acl = A - B @ K
    w = B @ bias_u - B @ K @ meas_bias  # constant forcing
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = Acl * dt, w * dt
    Phi = scipy.linalg.expm(M)
    x = np.zeros(n)
    x[o] = 0.2
    z = np.append(x, 1.0)
    for _ in range(int(round(T / dt))):
        z = Phi @ z
    x_ss = -np.linalg.solve(Acl, w)  # analytic steady state, a second path
    return z[:n], x_ss, o


@pytest.mark.parametrize("bias", [{"bias_u": np.array([0.3, -0.2])}, {"bias_delta": np.array([0.05, 0.02])}])
def test_integral_removes_steady_state_error(bias):
    with_g, ss_g, o = _linear_run(design_lqr(0.3, integral=True), **bias)
    without, ss_n, o8 = _linear_run(design_lqr(0.3, integral=False), **bias)
    # the simulated runs have converged to the analytic steady states
    np.testing.assert_allclose(with_g, ss_g, atol=1e-6)
    np.testing.assert_allclose(without, ss_n, atol=1e-6)
    assert np.linalg.norm(with_g[o:o + 2]) < 1e-6  # gamma: no pivot error
    assert np.linalg.norm(without[o8:o8 + 2]) > 1e-2  # 8 states: a steady offset remains
    if "bias_u" in bias:  # u = -K_r e = -b at rest, so e = K_r^-1 b (K_r diagonal)
        K = design_lqr(0.3, integral=False).K
        np.testing.assert_allclose(without[0:2], np.linalg.solve(K[:, 0:2], bias["bias_u"]), atol=1e-6)


# --------------------------------------------------------------------------- control law
@settings(max_examples=200, deadline=None)
@given(a_max=st.floats(0.05, 5.0), r=st.lists(st.floats(-5, 5), min_size=3, max_size=3),
       v=st.lists(st.floats(-5, 5), min_size=3, max_size=3), tilt=st.lists(st.floats(-0.25, 0.25), min_size=2,
                                                                             max_size=2),
       vt=st.lists(st.floats(-5, 5), min_size=3, max_size=3), integral=st.booleans())
def test_saturation(a_max, r, v, tilt, vt, integral):
    ctrl = make_lqr(0.3, integral=integral, a_max=a_max, target_world=[0.0, 0.0, 0.0])
    rt = np.array(r) + np.array([tilt[0], tilt[1], -0.3])
    u = ctrl(0.0, obs(0.0, r, v, rt, vt))
    assert u.shape == (3,) and u[2] == 0.0
    assert np.linalg.norm(u) <= a_max * (1 + 1e-12)
    u2 = ctrl(0.1, obs(0.1, r, v, rt, vt))
    assert np.linalg.norm(u2) <= a_max * (1 + 1e-12)


def test_control_law_matches_gain():
    """Below saturation u' = -K (x' - x'_d) with x' from the measured tray centre."""
    d = design_lqr(0.3)
    ctrl = LQRController(d, a_max=100.0, target_world=[1.0, 2.0, 0.0])
    o = obs(0.0, r=(1.01, 1.98, 0.5), v=(0.02, -0.01, 0), rt=(1.03, 1.99, 0.2), vt=(0.05, 0.0, 0.0))
    delta, ddot = measured_state(o)
    np.testing.assert_allclose(np.linalg.norm(delta), 1.0)
    np.testing.assert_allclose(delta @ ddot, 0.0, atol=1e-15)
    x = np.concatenate([[0, 0], [0.01, -0.02], delta[:2], [0.02, -0.01], ddot[:2]])
    np.testing.assert_allclose(ctrl(0.0, o)[:2], -d.K @ x)


def test_integral_starts_at_zero_and_clamps():
    ctrl = make_lqr(0.3, target_world=[0.0, 0.0, 0.0])
    far = obs(r=(2.0, -3.0, 0.0), rt=(2.0, -3.0, -0.3))
    for k in range(300):  # 3 s at 2 m and -3 m error: unclamped |gamma| would be 6 and 9 m s
        ctrl(k * 0.01, Observation(k * 0.01, far.r_pivot_world, far.v_pivot_world, far.r_tray_world,
                                   far.v_tray_world))
    np.testing.assert_allclose(ctrl.gamma, [GAMMA_MAX_DEFAULT, -GAMMA_MAX_DEFAULT])
    # a schedule resets it at each switch-on
    sched = Schedule([(0.0, ctrl), (1.0, make_lqr(0.3)), (2.0, ctrl)])
    sched.reset()
    sched(0.0, far)
    assert np.all(ctrl.gamma == 0)
    sched(0.5, Observation(0.5, far.r_pivot_world, far.v_pivot_world, far.r_tray_world, far.v_tray_world))
    np.testing.assert_allclose(ctrl.gamma, [1.0, -1.0])  # 0.5 s at (2, -3) m, clamped
    sched(1.0, far)
    sched(2.0, far)
    assert np.all(ctrl.gamma == 0)
    # without a fixed target the pivot position at switch-on is held: no error, no integral
    hold = make_lqr(0.3)
    sched = Schedule([(0.0, hold)])
    sched.reset()
    for t in (0.0, 0.5, 1.0):
        sched(t, Observation(t, far.r_pivot_world, far.v_pivot_world, far.r_tray_world, far.v_tray_world))
    assert np.all(hold.gamma == 0) and np.allclose(hold.target, [2.0, -3.0])


def test_noint_ignores_integral():
    ctrl = make_lqr(0.3, integral=False, target_world=[0.0, 0.0, 0.0])
    for k in range(10):
        ctrl(k * 0.1, obs(k * 0.1, r=(0.5, 0, 0), rt=(0.5, 0, -0.3)))
    assert np.all(ctrl.gamma == 0) and ctrl.state_vector(obs(1.0, r=(0.5, 0, 0), rt=(0.5, 0, -0.3))).shape == (8,)


# --------------------------------------------------------------------------- in the simulator
def test_plugs_into_simulator_and_damps_swing():
    """A 10 degree initial swing about x: the LQR brings the tray near rest; without it, not."""
    system = preset("paper")
    tilt = np.array([np.deg2rad(10.0), 0.0, 0.0])
    runs = {}
    for name in ("lqr", "none"):
        ctrl = make_stabilizer(name, system)
        runs[name] = simulate(system, ctrl, duration=6.0, initial_rotvec=tilt, target_world=np.zeros(3))
    lqr, free = runs["lqr"], runs["none"]
    assert lqr.relative_tray_speed()[-50:].max() < 0.01
    assert free.relative_tray_speed()[-120:].max() > 0.3
    assert np.all(np.linalg.norm(lqr.u, axis=1) <= 1.0 + 1e-12)
    assert lqr.pivot_error_final < 0.01


def test_paper_offset_case_settles_inside_clamp():
    """The 5 cm offset with gamma: small final error and |gamma| well inside the clamp."""
    system = preset("paper").with_(offset_x=0.05)
    ctrl, target, t_stab = paper_schedule(system, 1.0, "lqr")
    res = simulate(system, ctrl, duration=16.0, target_world=target)
    lqr = ctrl.segments[-1][1]
    assert res.pivot_error_final < 0.01
    assert np.max(np.abs(lqr.gamma)) < 0.5 * GAMMA_MAX_DEFAULT


def test_hardware_schedule_velocity_loop():
    """25 Hz velocity loop: the slow profile reaches 1 m/s and comes back to rest by t = 4 s."""
    system = preset("cup")
    ctrl, target, t_stab = hardware_schedule(system, "slow", "none")
    res = simulate(system, ctrl, duration=5.0, mode="static", target_world=target)
    assert t_stab == 5.0
    np.testing.assert_allclose(res.r_dot[200, 0], 1.0, atol=1e-9)
    np.testing.assert_allclose(res.final["r_dot"], 0.0, atol=1e-9)
    np.testing.assert_allclose(res.final["r"][0], target[0], atol=0.03)
    with pytest.raises(ValueError, match="profile"):
        hardware_schedule(system, "medium")
