"""The model-based tray estimator: the steady-state Kalman filter of the linearized swing.

Checks: the gain solves the discrete Riccati equation (residual, and python-control's dlqe as
an independent solver), the closed-form discretization is the exponential of the model taken
from the LQR's linearization, the estimate converges on a noiseless linear simulation with a
known input, its stationary error variance matches the Riccati covariance on a long noisy run,
a constant offset is learned (no velocity), the loop wrapper runs it on three axes with the
odometry's acceleration, and the estimator rule scores it on the same band as every family.
"""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
import scipy.linalg as sla

from traydesign.controllers.base import Observation
from traydesign.controllers.kalman import design_kalman, process_noise, swing_model, transition_matrices
from traydesign.controllers.measurement import (LENGTH_RATIOS, Estimator, KalmanEstimator, Measured,
                                                choose_estimator, estimator_from)
from traydesign.models import linearize_reduced
from traydesign.params import GRAVITY

H = 0.04
OMEGA = 2 * math.pi / 1.0965  # the paper tray's identified swing
SIGMA = 1e-3


def test_swing_model_is_the_lqr_linearization_of_one_axis():
    length = GRAVITY / OMEGA**2
    A, B = swing_model(OMEGA, coupling=1.2)
    Af, Bf = linearize_reduced(length)
    np.testing.assert_allclose(A, [[0, 1], [-OMEGA**2, 0]], atol=1e-12)
    assert B[1, 0] == pytest.approx(1.2 * length * Bf[8, 0]) == pytest.approx(-1.2)
    assert Af[8, 4] == pytest.approx(-OMEGA**2)


@pytest.mark.parametrize("h", [0.005, 0.04, 0.3])
def test_closed_form_transition_is_the_zero_order_hold(h):
    A, B = swing_model(OMEGA, coupling=0.9)
    M = sla.expm(np.block([[A, B], [np.zeros((1, 3))]]) * h)
    Phi, Gamma = transition_matrices(OMEGA, h, coupling=0.9)
    np.testing.assert_allclose(Phi, M[:2, :2], atol=1e-12)
    np.testing.assert_allclose(Gamma, M[:2, 2:], atol=1e-12)


@pytest.mark.parametrize("q", [1e-6, 5.6e-5, 1e-3])
def test_gain_solves_the_riccati_equation(q):
    d = design_kalman(OMEGA, SIGMA, q, H)
    scale = np.max(np.abs(d.P))
    assert d.riccati_residual() <= 1e-9 * scale
    assert np.max(np.abs(np.linalg.eigvals(d.error_dynamics))) < 1
    # python-control's dlqe on the same model (noise input matrix I): same gain and covariance
    L, P, _ = control.dlqe(d.F, np.eye(3), d.H, d.Q, d.R)
    np.testing.assert_allclose(np.asarray(P), d.P, rtol=1e-7, atol=1e-12 * scale)
    # dlqe's L is the predictor gain F K of the a priori form
    np.testing.assert_allclose(np.asarray(L).ravel(), d.F @ d.K, rtol=1e-6)
    assert np.all(np.linalg.eigvalsh(d.P_filtered) > 0)


def test_estimate_converges_on_a_noiseless_linear_simulation_with_known_input():
    """The true swing (exact ZOH of the model) under a random piecewise-constant pivot
    acceleration, from a 5 cm offset and 0.2 m/s rate the filter does not know, with a 1 cm rest
    offset: the estimation error decays geometrically to round-off."""
    est = KalmanEstimator(OMEGA, 5.6e-5, SIGMA, H)
    Phi, Gamma = transition_matrices(OMEGA, H)
    rng = np.random.default_rng(3)
    x, b, pivot = np.array([0.05, 0.2]), 0.01, 0.0
    s = est.initial(np.array([0.0]))
    errs = []
    for k in range(1500):
        a = rng.uniform(-1, 1)
        x = Phi @ x + Gamma.ravel() * a
        pivot += 0.001 * k % 0.3
        s, p_hat, v_hat = est.update(s, np.array([pivot + x[0] + b]), H, pivot, 0.0, a)
        errs.append(max(abs(s[0, 0] - x[0]), abs(s[1, 0] - x[1]), abs(s[2, 0] - b)))
    rho = np.max(np.abs(np.linalg.eigvals(est.design.error_dynamics)))
    assert errs[0] > 1e-3
    assert errs[-1] <= 1e-12
    # geometric: after 200 samples within the slowest mode's bound (with a margin for transients)
    assert errs[200] <= 50 * rho**200 * errs[0]


def test_stationary_error_matches_the_riccati_covariance():
    """A long run of the model with the process noise the filter assumes: the filtered error's
    sample covariance is P_filtered within the sampling error (independent blocks of samples)."""
    q = 5.6e-5
    est = KalmanEstimator(OMEGA, q, SIGMA, H)
    d = est.design
    F, Q = d.F, process_noise(q, H, est.q_bias)
    rng = np.random.default_rng(11)
    n, burn = 120_000, 2000
    W = rng.multivariate_normal(np.zeros(3), Q, n)
    V = rng.normal(0, SIGMA, n)
    x = np.zeros(3)
    s = est.initial(np.array([0.0]))
    err = np.zeros((n, 3))
    for k in range(n):
        x = F @ x + W[k]
        s, _, _ = est.update(s, np.array([x[0] + x[2] + V[k]]), H)
        err[k] = s[:, 0] - x
    e = err[burn:]
    cov = e.T @ e / len(e)
    # standard error of a variance from ~m independent blocks (correlation time < 1 s = 25 samples)
    m = len(e) / 100
    for i in (0, 1):
        assert abs(cov[i, i] / d.P_filtered[i, i] - 1) <= 4 * math.sqrt(2 / m), (i, cov[i, i], d.P_filtered[i, i])
    # the error is unbiased
    assert np.all(np.abs(e.mean(axis=0)[:2]) <= 4 * np.sqrt(np.diag(d.P_filtered)[:2] * 100 / len(e)))


def test_constant_offset_gives_no_velocity():
    est = KalmanEstimator(OMEGA, 5.6e-5, SIGMA, H)
    A, B, C, D = est.linear_form(H)
    G0 = C @ np.linalg.solve(np.eye(3) - A, B) + D  # DC gain of (p_hat, v_hat) per unit position
    assert G0[0, 0] == pytest.approx(1.0, abs=1e-9) and abs(G0[1, 0]) <= 1e-9
    s = est.initial(np.array([0.0]))
    for _ in range(600):
        s, p_hat, v_hat = est.update(s, np.array([0.03]), H)
    assert abs(v_hat[0]) < 1e-6 and s[2, 0] == pytest.approx(0.03, abs=1e-5)


def test_free_swing_of_the_model_has_no_lag_and_a_mismatched_one_some():
    est = KalmanEstimator(OMEGA, 5.6e-5, SIGMA, H)
    _, gv = est.response(OMEGA, H)
    assert abs(gv - 1) <= 1e-9
    _, gv_fast = est.response(OMEGA / math.sqrt(0.8), H)
    assert abs(gv_fast - 1) > 1e-3


class Echo:
    """A controller returning the observation it gets (to read what :class:`Measured` passes on)."""

    def reset(self):
        pass

    def __call__(self, t, obs):
        return obs


def rigid_swing_through(loop, steps: int):
    """A noiseless rigid swing of the linear model (tray centre 0.3 m from the pivot, on the
    sphere) while the pivot accelerates along a smooth path, observed through ``loop`` once per
    period: ``(last output, true tray position, true tray velocity)`` at the last sample."""
    Phi, Gamma = transition_matrices(OMEGA, H)
    x = np.array([[0.03, 0.1], [-0.02, 0.05]])  # per axis [e, e_dot]
    r, v = np.zeros(3), np.zeros(3)
    for k in range(steps):
        e = x[:, 0]
        ez = -math.sqrt(0.3**2 - e @ e)
        rel = np.array([*x[:, 1], -(e @ x[:, 1]) / ez])
        p_true, v_true = r + np.array([*e, ez]), v + rel
        obs = loop(k * H, Observation(k * H, r.copy(), v.copy(), p_true, v_true))
        a = np.array([math.sin(0.7 * k * H), math.cos(0.3 * k * H), 0.0]) * 0.5
        for i in range(2):
            x[i] = Phi @ x[i] + Gamma.ravel() * a[i]
        r, v = r + v * H + a * H**2 / 2, v + a * H
    return obs, p_true, v_true


def test_measured_runs_the_filter_on_three_axes_with_the_odometry_acceleration():
    """The loop wrapper on a noiseless rigid swing of the linear model while the pivot
    accelerates: x and y estimates converge to the truth, z is the measured position, and the
    vertical velocity keeps the tray on the sphere about the pivot (d . v_rel = 0)."""
    est = KalmanEstimator(OMEGA, 5.6e-5, SIGMA, H)
    obs, p_true, v_true = rigid_swing_through(Measured(Echo(), noise_std=0.0, estimator=est), 400)
    assert np.abs(obs.v_tray_world - v_true).max() < 1e-9
    assert np.abs(obs.r_tray_world - p_true).max() < 1e-9
    d = obs.r_tray_world - obs.r_pivot_world
    assert abs(d @ (obs.v_tray_world - obs.v_pivot_world)) < 1e-9


def test_the_rule_scores_every_family_on_the_length_band():
    best, table = choose_estimator(SIGMA, H, OMEGA, 0.01)
    assert set(table) == {"ema", "ema2", "holt", "kalman", "current"}
    for name, row in table.items():
        if name == "current":
            continue
        est = estimator_from({k: row[k] for k in row if k in ("kind", "alpha", "beta", "position", "omega", "q",
                                                               "sigma", "period", "coupling", "q_bias", "latency")})
        ep, ev = est.band_error(SIGMA, H, OMEGA, 0.01)
        assert ev == pytest.approx(row["velocity_error_band"], rel=1e-12)
        # the band's worst is at least the error at the model's own frequency
        assert ev >= row["velocity_error"] - 1e-15
    winner = min((r["velocity_error_band"], k) for k, r in table.items() if k != "current")[1]
    assert best.kind == winner
    assert best.band_error(SIGMA, H, OMEGA, 0.01)[1] == pytest.approx(table[winner]["velocity_error_band"])
    assert LENGTH_RATIOS[0] < 1 < LENGTH_RATIOS[-1]


def test_at_the_model_frequency_alone_a_kalman_filter_would_trust_its_model_entirely():
    """Why the rule scores a band: at the identified frequency the filter's error only falls as
    the process noise goes to zero (its own model's motion has no lag at any gain)."""
    errs = [KalmanEstimator(OMEGA, q, SIGMA, H).tracking_error(SIGMA, H, OMEGA, 0.01)[1] for q in (1e-4, 1e-5, 1e-6)]
    assert errs[0] > errs[1] > errs[2]
    band = [KalmanEstimator(OMEGA, q, SIGMA, H).band_error(SIGMA, H, OMEGA, 0.01)[1] for q in (1e-4, 1e-5, 1e-6)]
    assert band[2] > band[0]


def test_bad_kalman_parameters_are_value_errors():
    for kw in ({"omega": -1.0, "q": 1e-5}, {"omega": OMEGA, "q": 0.0}, {"omega": OMEGA, "q": 1e-5, "sigma": math.nan}):
        with pytest.raises(ValueError):
            KalmanEstimator(**kw)
    with pytest.raises(ValueError, match="estimator: bad fields"):
        estimator_from({"kind": "kalman", "omega": OMEGA})
    assert estimator_from({"kind": "holt", "alpha": 0.4, "beta": 0.35}) == Estimator("holt", 0.4, 0.35)


@pytest.mark.parametrize("latency", [1, 3])
def test_latency_compensation_recovers_the_current_state(latency):
    """The tray measurement arrives ``latency`` samples late (the pivot's odometry is current):
    the filter designed for that latency converges to the current swing state on a noiseless
    linear simulation with a known input; the one designed for no latency keeps an error of
    the swing's motion over the delay."""
    comp = KalmanEstimator(OMEGA, 1e-4, SIGMA, H, latency=latency)
    naive = KalmanEstimator(OMEGA, 1e-4, SIGMA, H)
    assert comp.n_states == 3 + 2 * latency
    Phi, Gamma = transition_matrices(OMEGA, H)
    rng = np.random.default_rng(5)
    x, b, pivot = np.array([0.04, -0.1]), -0.02, 0.0
    queue = []
    s_c, s_n = comp.initial(np.array([x[0] + b]), pivot), naive.initial(np.array([x[0] + b]))
    err_c = err_n = 0.0
    for k in range(1200):
        a = rng.uniform(-1, 1)
        x = Phi @ x + Gamma.ravel() * a
        pivot += 0.02 * math.sin(0.1 * k)
        queue.append(pivot + x[0] + b)
        y = np.array([queue[max(0, len(queue) - 1 - latency)]])
        s_c, p_c, v_c = comp.update(s_c, y, H, pivot, 0.0, a)
        s_n, p_n, v_n = naive.update(s_n, y, H, pivot, 0.0, a)
        if k > 1000:
            err_c = max(err_c, abs(v_c[0] - x[1]), abs(p_c[0] - (pivot + x[0] + b)))
            err_n = max(err_n, abs(v_n[0] - x[1]))
    assert err_c <= 1e-10
    assert err_n > 1e-2


def test_latency_compensated_response_is_one_at_the_model_frequency():
    for d in (0, 1, 2):
        est = KalmanEstimator(OMEGA, 1e-4, SIGMA, H, latency=d)
        gp, gv = est.response(OMEGA, H, latency=d)
        assert abs(gv - 1) <= 1e-9 and abs(gp - 1) <= 1e-9
        # read without its latency, the same filter leads by d samples
        _, g0 = est.response(OMEGA, H)
        assert np.angle(g0) == pytest.approx(OMEGA * H * d, abs=1e-9)
    best, table = choose_estimator(SIGMA, H, OMEGA, 0.01, latency=2)
    assert best.kind == "kalman" and best.latency == 2
    assert table["kalman"]["velocity_error_band"] < table["holt"]["velocity_error_band"]
    with pytest.raises(ValueError, match="latency"):
        choose_estimator(SIGMA, H, OMEGA, 0.01, latency=-1)
    with pytest.raises(ValueError, match="latency"):
        KalmanEstimator(OMEGA, 1e-4, latency=1.5)


def test_measured_with_delayed_tray_and_a_compensating_filter_tracks_the_current_swing():
    """In the loop (:class:`Delayed` outside :class:`Measured`, as the hardware loop's latency)
    the latency-2 filter on three axes recovers the current tray velocity of a noiseless linear
    swing while the pivot accelerates."""
    from traydesign.controllers.measurement import Delayed

    est = KalmanEstimator(OMEGA, 1e-4, SIGMA, H, latency=2)
    obs, p_true, v_true = rigid_swing_through(Delayed(Measured(Echo(), noise_std=0.0, estimator=est), 2), 500)
    assert np.abs(obs.v_tray_world[:2] - v_true[:2]).max() < 1e-9
    assert np.abs(obs.r_tray_world[:2] - p_true[:2]).max() < 1e-9
