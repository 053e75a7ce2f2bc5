"""Steady-state Kalman filter of the tray's swing, one horizontal world axis.

Model: the linearized spherical pendulum of :func:`traydesign.models.linearize_reduced` (the LQR's
model), the swing coordinate of one world axis ``(delta, delta_dot)`` with the pivot
acceleration ``u`` (m/s^2) as known input, written for the tray centre's horizontal offset from
the pivot ``e = L_t delta`` (m), ``L_t = coupling * l`` the tray centre's distance from the pivot::

    e_ddot = -omega^2 e - coupling u,        omega^2 = g / l

(``coupling = L_t / l``: 1 when the tray centre sits at the equivalent pendulum length; for a
rigid body the pivot acceleration enters the swing angle as ``u / l`` with ``l`` the equivalent
length of the swing period, so the model is exact to first order for a physical pendulum too).
The pivot acceleration is piecewise constant over a control period (a velocity-controlled base
ramps between commands), so the discretization is the exact zero-order hold
(:func:`transition`; closed form, also used by the code-generated step).

Measurement: ``y = e + b + n`` (motion-capture tray position minus the odometry pivot), ``n``
white with std ``sigma`` (m), ``b`` the tray centre's offset at rest (an object off the centre
tilts the hanging tray; a calibration error): a third state, a random walk of density
``q_bias`` (m^2/s), so the filter learns a constant offset instead of reading it as a swing
(a constant ``y`` gives a zero velocity estimate).  The filter's state per axis is
``[e, e_dot, b]``.  Process noise: a white acceleration of spectral density ``q`` (m^2/s^3) on
``e_ddot`` (the model's errors: swing-frequency mismatch, nonlinearity, an unmodelled input),
``q [[h^3/3, h^2/2], [h^2/2, h]]`` over a period ``h``, and ``q_bias h`` on ``b``.

Gain: the steady-state Kalman gain of the stabilizing solution of the discrete algebraic
Riccati equation of the predicted covariance, ``P = F P F^T - F P H^T (H P H^T + R)^-1 H P F^T
+ Q_d`` (scipy's ``solve_discrete_are`` on the dual problem), ``K = P H^T (H P H^T + R)^-1``,
and the filtered (a posteriori) covariance ``P_f = (I - K H) P``; ``F = diag(Phi, 1)``,
``H = [1, 0, 1]``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from ..models import linearize_reduced
from ..params import GRAVITY

#: indices of ``delta_x`` and ``delta_dot_x`` in the reduced linear model (STATE_NAMES order)
_SWING = (4, 8)
#: m^2/s, random-walk density of the rest offset ``b``: learned in about one swing period (the
#: filtered error's slowest mode, 0.9-1 s at the paper's tray, 1 mm noise, 25 Hz); a smaller
#: value lowers the noise only slightly (2.77 instead of 2.87 mm/s by the estimator rule at
#: 1e-9) but takes 10 s to learn an offset
Q_BIAS = 1e-7


def swing_model(omega: float, coupling: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Continuous model of one axis, state ``[e, e_dot]`` (m, m/s), input the pivot
    acceleration (m/s^2): ``A`` (2, 2), ``B`` (2, 1), from the reduced linearization of the
    spherical pendulum of length ``g / omega^2`` scaled by ``L_t = coupling * l``."""
    _positive("omega", omega)
    _positive("coupling", coupling)
    length = GRAVITY / omega**2
    A, B = linearize_reduced(length)
    idx = list(_SWING)
    scale = coupling * length  # e = L_t delta: A is unchanged by the scaling, B picks up L_t
    return A[np.ix_(idx, idx)], scale * B[idx, :1]


def transition(omega: float, h, coupling: float = 1.0, cos=math.cos, sin=math.sin):
    """Exact zero-order-hold discretization over ``h`` (s) of :func:`swing_model`:
    ``Phi = [[c, s / omega], [-omega s, c]]``, ``Gamma = -coupling [(1 - c) / omega^2, s / omega]``
    with ``c = cos(omega h)``, ``s = sin(omega h)``.  Returns ``(phi00, phi01, phi10, phi11, g0, g1)``;
    ``cos``/``sin`` may be symbolic (CasADi) so the code-generated step uses the same formulas."""
    c, s = cos(omega * h), sin(omega * h)
    return c, s / omega, -omega * s, c, -coupling * (1 - c) / omega**2, -coupling * s / omega


def transition_matrices(omega: float, h: float, coupling: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """:func:`transition` as arrays ``Phi`` (2, 2) and ``Gamma`` (2, 1)."""
    p00, p01, p10, p11, g0, g1 = transition(omega, h, coupling)
    return np.array([[p00, p01], [p10, p11]]), np.array([[g0], [g1]])


def process_noise(q: float, h: float, q_bias: float = Q_BIAS) -> np.ndarray:
    """Covariance (3, 3) over ``h`` (s) of a white acceleration of spectral density ``q``
    (m^2/s^3) integrated into ``[e, e_dot]`` (the pendulum's own motion over one period
    neglected) and of the offset's random walk of density ``q_bias`` (m^2/s)."""
    Q = np.zeros((3, 3))
    Q[:2, :2] = q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]])
    Q[2, 2] = q_bias * h
    return Q


@dataclass(frozen=True)
class KalmanDesign:
    """A steady-state Kalman filter of one axis at period ``h``, state ``[e, e_dot, b]``.

    ``F`` (3, 3), ``Gamma`` (3, 1): the discrete model; ``H`` (1, 3) = ``[1, 0, 1]``; ``Q`` (3, 3),
    ``R`` (1, 1): process and measurement noise covariances; ``P`` (3, 3) the predicted and
    ``P_filtered`` (3, 3) the filtered stationary error covariance (SI units of the states
    squared); ``K`` (3,) the gain (1, 1/s, 1).
    """

    omega: float
    coupling: float
    sigma: float
    q: float
    q_bias: float
    h: float
    F: np.ndarray
    Gamma: np.ndarray
    H: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    P_filtered: np.ndarray
    K: np.ndarray

    def riccati_residual(self) -> float:
        """Largest abs entry of the Riccati equation's residual at ``P`` (m^2 units)."""
        F, H, P = self.F, self.H, self.P
        S = H @ P @ H.T + self.R
        rhs = F @ P @ F.T - F @ P @ H.T @ np.linalg.solve(S, H @ P @ F.T) + self.Q
        return float(np.max(np.abs(rhs - P)))

    @property
    def error_dynamics(self) -> np.ndarray:
        """``(I - K H) F`` (3, 3): the filtered error's transition (Schur stable)."""
        return (np.eye(3) - np.outer(self.K, self.H)) @ self.F


def design_kalman(omega: float, sigma: float, q: float, h: float, coupling: float = 1.0,
                  q_bias: float = Q_BIAS) -> KalmanDesign:
    """The steady-state filter for swing frequency ``omega`` (rad/s), measurement noise
    ``sigma`` (m), process noise densities ``q`` (m^2/s^3) and ``q_bias`` (m^2/s), period ``h``
    (s); see the module docstring."""
    for name, val in (("omega", omega), ("coupling", coupling), ("sigma", sigma), ("q", q), ("h", h),
                      ("q_bias", q_bias)):
        _positive(name, val)
    Phi, Gamma = transition_matrices(omega, h, coupling)
    F = np.eye(3)
    F[:2, :2] = Phi
    H = np.array([[1.0, 0.0, 1.0]])
    Q, R = process_noise(q, h, q_bias), np.array([[sigma**2]])
    try:
        P = sla.solve_discrete_are(F.T, H.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(f"q: no stabilizing Riccati solution ({exc})") from None
    P = (P + P.T) / 2
    K = (P @ H.T / (H @ P @ H.T + R)).ravel()
    Pf = (np.eye(3) - np.outer(K, H)) @ P
    return KalmanDesign(float(omega), float(coupling), float(sigma), float(q), float(q_bias), float(h), F,
                        np.vstack([Gamma, [[0.0]]]), H, Q, R, P, (Pf + Pf.T) / 2, K)


def _positive(name: str, val) -> None:
    if not (isinstance(val, (int, float, np.floating)) and not isinstance(val, bool) and math.isfinite(val)
            and val > 0):
        raise ValueError(f"{name} must be a positive number, got {val!r}")
