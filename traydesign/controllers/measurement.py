"""Hardware-like measurement (paper Sec. VII): what the controller sees on the real robot.

The tray is localized by motion capture with position noise; its velocity comes from
numerical differentiation of the measured positions, smoothed by an exponential filter.  The
base (pivot) position and velocity come from odometry and are passed through unchanged.
The wrapper is meant to be called once per control period (inside
:class:`~traydesign.controllers.base.Sampled` or
:class:`~traydesign.controllers.base.VelocityCommandLoop`).
"""

from __future__ import annotations

import math

import numpy as np

from .base import Controller, Observation


class Measured:
    """Feeds ``inner`` a noisy, differentiated tray measurement.

    Parameters
    ----------
    inner : Controller
    noise_std : float
        Standard deviation of the tray-position noise, each world axis (m); default 1 mm.
    smoothing : float
        Exponential-filter weight ``alpha`` in ``(0, 1]`` of the new finite difference:
        ``v_hat <- alpha (p_k - p_{k-1}) / (t_k - t_{k-1}) + (1 - alpha) v_hat``.
    seed : int
        Seed of the noise generator; :meth:`reset` restarts the same noise sequence.
    """

    def __init__(self, inner: Controller, noise_std: float = 1e-3, smoothing: float = 0.3, seed: int = 0):
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be non-negative, got {noise_std}")
        if not (0 < smoothing <= 1):
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        self.inner, self.noise_std, self.smoothing, self.seed = inner, float(noise_std), float(smoothing), int(seed)
        self.name = getattr(inner, "name", "controller")
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._p_prev = None
        self._t_prev = None
        self._v_hat = np.zeros(3)

    def measure(self, obs: Observation) -> Observation:
        """The observation with the tray position and velocity replaced by their estimates."""
        p = np.asarray(obs.r_tray_world, float) + self.noise_std * self._rng.standard_normal(3)
        if self._p_prev is not None and obs.t > self._t_prev:
            v_fd = (p - self._p_prev) / (obs.t - self._t_prev)
            self._v_hat = self.smoothing * v_fd + (1 - self.smoothing) * self._v_hat
        self._p_prev, self._t_prev = p, obs.t
        return Observation(obs.t, np.asarray(obs.r_pivot_world, float), np.asarray(obs.v_pivot_world, float), p,
                           self._v_hat.copy())

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        return self.inner(t, self.measure(obs))
