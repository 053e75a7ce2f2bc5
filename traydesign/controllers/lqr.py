"""Integral-augmented LQR swing attenuation (paper Sec. IV).

Designed on the reduced linearization ``A'``, ``B'`` of the spherical pendulum (state
``[gamma_xy, r_xy, delta_xy, r_dot_xy, delta_dot_xy]``, input ``u_xy``) with python-control;
without the integral (absement) term the design drops ``gamma`` (8 states).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from ..models import STATE_NAMES, linearize_reduced
from .base import Observation, saturate

NOINT_INDEX = list(range(2, 10))  #: the 8 states kept without the integral term

#: Anti-windup bound on each component of the integrated pivot error (m s).  It only acts when
#: the pivot is held far from its target for long (e.g. during saturation); the 5 cm-offset
#: case settles with |gamma| around 0.2 m s, well inside it.
GAMMA_MAX_DEFAULT = 1.0


@dataclass(frozen=True)
class LQRDesign:
    """An LQR design: gain ``K`` (2 x n), the model ``A`` (n x n), ``B`` (n x 2), the weights,
    the closed-loop eigenvalues, and which state names ``K`` multiplies."""

    K: np.ndarray
    A: np.ndarray
    B: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    eigenvalues: np.ndarray
    length: float
    integral: bool
    states: tuple[str, ...]

    def as_dict(self) -> dict:
        return {"K": self.K.tolist(), "Q_diag": np.diag(self.Q).tolist(), "R_diag": np.diag(self.R).tolist(),
                "length_m": self.length, "integral": self.integral, "states": list(self.states),
                "eigenvalues_real": self.eigenvalues.real.tolist(), "eigenvalues_imag": self.eigenvalues.imag.tolist()}


def design_lqr(length: float, q: float | np.ndarray = 1.0, r: float | np.ndarray = 0.1,
               integral: bool = True) -> LQRDesign:
    """LQR on the reduced spherical-pendulum model of length ``length`` (m).

    ``q``, ``r``: scalars (times identity, paper: Q = 1, R = 0.1 1) or full weight matrices.
    """
    A, B = linearize_reduced(length)
    idx = list(range(10)) if integral else NOINT_INDEX
    A, B = A[np.ix_(idx, idx)], B[idx]
    n = len(idx)
    Q = np.asarray(q, float) * np.eye(n) if np.ndim(q) == 0 else np.asarray(q, float)
    R = np.asarray(r, float) * np.eye(2) if np.ndim(r) == 0 else np.asarray(r, float)
    if Q.shape != (n, n):
        raise ValueError(f"Q must be {n}x{n}, got {Q.shape}")
    if R.shape != (2, 2):
        raise ValueError(f"R must be 2x2, got {R.shape}")
    K, _, eig = control.lqr(A, B, Q, R)
    return LQRDesign(np.asarray(K), A, B, Q, R, np.asarray(eig), float(length), integral,
                     tuple(STATE_NAMES[i] for i in idx))


def measured_state(obs: Observation) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector ``delta`` from pivot toward the tray centre and its rate (world frame).

    ``delta_dot = (1 - delta delta^T)(v_tray - v_pivot) / ||r_tray - r_pivot||``.
    """
    d = np.asarray(obs.r_tray_world) - np.asarray(obs.r_pivot_world)
    L = float(np.linalg.norm(d))
    delta = d / L
    rel = np.asarray(obs.v_tray_world) - np.asarray(obs.v_pivot_world)
    return delta, (rel - delta * (delta @ rel)) / L


class LQRController:
    """``u' = -K (x' - x'_d)``, saturated to ``||u|| <= a_max`` (paper eq. 12).

    The target ``r_d`` is ``target_world`` if given, else the pivot position at the first call
    after :meth:`reset` (the stabilizer's switch-on).  The integral of ``r - r_d`` starts at zero
    at reset and each component is clamped to ``+-gamma_max`` (anti-windup).
    """

    def __init__(self, design: LQRDesign, a_max: float = 1.0, gamma_max: float = GAMMA_MAX_DEFAULT,
                 target_world: np.ndarray | None = None):
        if not (a_max > 0):
            raise ValueError(f"a_max must be positive, got {a_max}")
        if not (gamma_max > 0):
            raise ValueError(f"gamma_max must be positive, got {gamma_max}")
        self.design, self.a_max, self.gamma_max = design, a_max, gamma_max
        self.name = "lqr" if design.integral else "lqr-noint"
        self._fixed_target = None if target_world is None else np.asarray(target_world, float)[:2]
        self.reset()

    def reset(self) -> None:
        self.gamma = np.zeros(2)
        self.target = self._fixed_target
        self._t_prev = None

    def state_vector(self, obs: Observation) -> np.ndarray:
        """The reduced error state ``x' - x'_d`` the gain multiplies (updates the integral)."""
        r = np.asarray(obs.r_pivot_world)[:2]
        if self.target is None:
            self.target = r.copy()
        e = r - self.target
        if self._t_prev is not None:
            self.gamma = np.clip(self.gamma + (obs.t - self._t_prev) * e, -self.gamma_max, self.gamma_max)
        self._t_prev = obs.t
        delta, delta_dot = measured_state(obs)
        x = np.concatenate([self.gamma, e, delta[:2], np.asarray(obs.v_pivot_world)[:2], delta_dot[:2]])
        return x if self.design.integral else x[2:]

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        u_xy = -self.design.K @ self.state_vector(obs)
        return saturate(np.array([u_xy[0], u_xy[1], 0.0]), self.a_max)


def make_lqr(length: float, integral: bool = True, a_max: float = 1.0, q=1.0, r=0.1,
             gamma_max: float = GAMMA_MAX_DEFAULT, target_world=None) -> LQRController:
    """Design and wrap an LQR in one call."""
    if not (math.isfinite(length) and length > 0):
        raise ValueError(f"length must be positive, got {length}")
    return LQRController(design_lqr(length, q, r, integral), a_max, gamma_max, target_world)
