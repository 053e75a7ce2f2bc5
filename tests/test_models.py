"""Symbolic models: linearization, 3D vs 2D agreement, free-swing energy, Newton-Euler."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp
from scipy.spatial.transform import Rotation

from traydesign import models as M
from traydesign import params as P

G = 9.81


def analytic_reduced(length):
    """A', B' by hand: integrators chained, delta_ddot_xy = -(g/l) delta_xy - u_xy / l."""
    A = np.zeros((10, 10))
    B = np.zeros((10, 2))
    I2 = np.eye(2)
    A[0:2, 2:4] = I2  # gamma_dot = r
    A[2:4, 6:8] = I2  # r_dot
    A[4:6, 8:10] = I2  # delta_dot
    A[8:10, 4:6] = -G / length * I2
    B[6:8] = I2
    B[8:10] = -I2 / length
    return A, B


@pytest.mark.parametrize("length", [0.1, 0.2, 0.3, 0.6, 1.7])
def test_linearization_matches_analytic(length):
    A, B = M.linearize_reduced(length)
    Aa, Ba = analytic_reduced(length)
    np.testing.assert_allclose(A, Aa, atol=1e-12, rtol=0)
    np.testing.assert_allclose(B, Ba, atol=1e-12, rtol=0)


@pytest.mark.parametrize("length", [0.2, 0.3, 0.5])
def test_controllability_reduced_full_rank_full_model_not(length):
    A, B = M.linearize_reduced(length)
    assert M.controllability_rank(A, B) == 10
    Af, Bf = M.linearize(length)
    assert M.controllability_rank(Af, Bf) < 15  # delta_z is not controllable


def test_state_names_reduced_order():
    assert M.STATE_NAMES == ["gamma_x", "gamma_y", "r_x", "r_y", "delta_x", "delta_y",
                             "r_dot_x", "r_dot_y", "delta_dot_x", "delta_dot_y"]


def test_model_length_choices():
    s = P.preset("paper")
    assert M.model_length(s) == 0.3
    assert abs(M.model_length(s, "com") - 0.27525) < 1e-12
    with pytest.raises(ValueError, match="model_length"):
        M.model_length(s, "median")


def _point_mass_system():
    s = P.preset("paper")
    tray, obj = s.point_mass_bodies()
    return tray + obj


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_point_mass_3d_model_agrees_with_2d_model(seed):
    rng = np.random.default_rng(seed)
    body = _point_mass_system()
    c = body.c
    ell = float(np.linalg.norm(c))
    C = Rotation.random(random_state=seed).as_matrix()
    w = rng.normal(size=3)
    w -= c * (c @ w) / (c @ c)  # the spherical pendulum has no spin about the rope axis
    u = rng.normal(scale=3.0, size=3)
    w_dot, _ = M.evaluate(M.pendulum3d(body), C, w, np.zeros(3), u)
    cw = np.cross(w, c)
    delta = C @ c / ell
    delta_dot = C @ cw / ell
    delta_ddot_3d = C @ (np.cross(w_dot, c) + np.cross(w, cw)) / ell
    x = np.zeros(15)
    x[6:9], x[12:15] = delta, delta_dot
    (x_dot,) = M.evaluate(M.spherical(ell), x, u)
    np.testing.assert_allclose(x_dot[12:15], delta_ddot_3d, atol=1e-10)
    np.testing.assert_allclose(x_dot[9:12], u, atol=1e-15)
    assert abs(c @ w_dot) < 1e-9  # least squares: no spin acceleration about the rope axis


def test_point_mass_inertia_is_singular_but_handled():
    body = _point_mass_system()
    assert np.linalg.matrix_rank(body.inertia_pivot) == 2
    w_dot, _ = M.evaluate(M.pendulum3d(body), np.eye(3), np.zeros(3), np.zeros(3), [1.0, 0.0, 0.0])
    assert np.all(np.isfinite(w_dot))
    # pivot pushed +x: the bob lags, rotating about +y
    assert w_dot[1] > 0 and abs(w_dot[1] - 1.0 / 0.3) < 1e-9


def test_free_swing_conserves_energy():
    s = P.preset("paper").with_(offset_x=0.03, offset_y=0.01)
    body = s.combined_body
    f = M.pendulum3d(body)
    energy = M.pendulum_energy(body)

    def rhs(_t, y):
        C = y[:9].reshape(3, 3)
        w = y[9:]
        w_dot, _ = M.evaluate(f, C, w, np.zeros(3), np.zeros(3))
        return np.r_[(C @ P.skew(w)).ravel(), w_dot]

    C0 = Rotation.from_rotvec([0.35, -0.2, 0.1]).as_matrix()
    y0 = np.r_[C0.ravel(), [0.3, -0.5, 0.8]]
    sol = solve_ivp(rhs, (0.0, 20.0), y0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=False)
    assert sol.success
    E = np.array([float(energy(y[:9].reshape(3, 3), y[9:])) for y in sol.y.T])
    # energy above the resting minimum, so the ratio measures the swing, not an offset
    E_rest = -body.mass * G * np.linalg.norm(body.c)  # minimum: CoM straight below the pivot
    E_swing = E[0] - E_rest
    assert E_swing > 0.05
    assert np.max(np.abs(E - E[0])) / E_swing < 1e-4
    # the orientation stays a rotation
    C_end = sol.y[:9, -1].reshape(3, 3)
    np.testing.assert_allclose(C_end.T @ C_end, np.eye(3), atol=1e-7)


def test_newton_euler_static_body_needs_weight_support():
    s = P.preset("paper")
    (w,) = M.evaluate(M.newton_euler(s.object_body), np.eye(3), np.zeros(6), np.zeros(6))
    np.testing.assert_allclose(w[3:], [0, 0, 0.5 * G], atol=1e-12)
    np.testing.assert_allclose(w[:3], np.cross(s.object_body.c, [0, 0, 0.5 * G]), atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_contact_demand_total_wrench_has_no_torque_about_pivot(seed):
    """Ropes through the pivot exert no torque: the combined model must demand none."""
    rng = np.random.default_rng(seed)
    s = P.preset("paper").with_(offset_x=0.04, height=0.25)
    C = Rotation.random(random_state=seed).as_matrix()
    fn = M.contact_demand(s.tray_body, s.object_body)
    _, v_dot, w_obj, w_tot = M.evaluate(fn, C, rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
    assert np.max(np.abs(w_tot[:3])) < 1e-10
    assert np.all(np.isfinite(w_obj))


def test_spherical_rejects_bad_length():
    with pytest.raises(ValueError, match="length"):
        M.spherical(0.0)
