"""Hardware-like measurement (paper Sec. VII): what the controller sees on the real robot.

The tray is localized by motion capture with position noise; its velocity comes from
numerical differentiation of the measured positions, smoothed, or from a model-based filter.
The base (pivot) position and velocity come from odometry and are passed through unchanged.  :class:`Measured` is
meant to be called once per control period (inside
:class:`~traydesign.controllers.base.Sampled` or
:class:`~traydesign.controllers.base.VelocityCommandLoop`).

Estimators: :class:`Estimator` (per world axis, weights per control period ``h``), a finite
difference plus smoothing:

* ``ema``  -- exponential smoothing of the finite difference,
  ``v <- v + alpha ((p_k - p_{k-1}) / h - v)`` (time constant ``tau = h (1 - alpha) / alpha``,
  the code-generated step's ``alpha = h / (tau + h)``).  Smoothing the positions with the same
  filter before differencing gives the same velocity (linear filters commute).
* ``ema2`` -- two such smoothings in cascade (second order; equal to the trend of Brown's
  double exponential smoothing).
* ``holt`` -- Holt's second-order (level + trend) smoothing: the position is smoothed with
  the trend as predictor, ``l_k = alpha p_k + (1 - alpha)(l_{k-1} + h b_{k-1})``, and the
  velocity is the smoothed finite difference of the smoothed position,
  ``b_k = beta (l_k - l_{k-1}) / h + (1 - beta) b_{k-1}``.  With ``position='smoothed'`` the
  level ``l`` replaces the raw position too.

and ``kalman``, the model-based estimator (:class:`KalmanEstimator`): a steady-state Kalman
filter of the linearized swing (:mod:`traydesign.controllers.kalman`) per horizontal axis,
driven by the known pivot acceleration and the tray position relative to the odometry pivot,
with the tray's rest offset as a learned state; the vertical velocity follows from the rope
(the tray centre moves on a sphere about the pivot).  Every estimator has ``start`` and
``track`` (three world axes, the pivot's position, velocity and acceleration given), which
:class:`Measured` calls.

Each estimator is linear and time invariant at a fixed ``h`` (the Kalman filter with the pivot
at rest): :meth:`linear_form` gives its state-space matrices (built from the same ``update``
the time-domain wrapper runs), from which :meth:`noise_std` (stationary output noise for white
position noise) and :meth:`response` (gain and lag at a frequency) follow.

Choice (:func:`choose_estimator`, criterion :data:`ESTIMATOR_RULE`): the estimate's RMS error
when the tray swings with a relative-speed amplitude equal to the settle threshold (1 cm/s),
under the 1 mm noise -- noise and lag in one number, at the operating point where settling is
decided -- at the worst swing frequency of the band the true tray may have (rope length 0.8-1.2
times the model's, :data:`LENGTH_RATIOS`: the scoreboard's length scenarios and the declared
uncertainty).  At the identified frequency alone a model-based filter would score its own
model's motion, which it tracks with no lag at any gain, and the rule would pick one that
trusts the model entirely; the band scores every family by what it does when the model is
wrong.  No closed-loop or scoreboard number enters it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .base import Controller, Observation
from .kalman import Q_BIAS, KalmanDesign, design_kalman, transition

KINDS = ("ema", "ema2", "holt")
POSITIONS = ("raw", "smoothed")
#: true / model rope length over which the rule scores every estimator (swing frequency
#: ``omega / sqrt(ratio)``): the scoreboard's length scenarios and the declared uncertainty
LENGTH_RATIOS = (0.8, 0.9, 1.0, 1.1, 1.2)

ESTIMATOR_RULE = ("estimator = argmin over the families (ema, ema2, holt x raw/smoothed position, and the "
                  "steady-state Kalman filter of the linearized swing with the known pivot acceleration) and a "
                  "grid of their weights (Kalman: process noise q) of max over w in w0 / sqrt(0.8, 0.9, 1, 1.1, "
                  "1.2) of sqrt(sigma_v^2 + A^2 |G(j w) - 1|^2 / 2): sigma_v the stationary velocity noise from the "
                  "1 mm position noise, G the estimate-to-true velocity response at the swing frequency w (w0 the "
                  "identified period's, the band the rope lengths 0.8-1.2 times the model's, where the Kalman "
                  "filter's model is wrong), A = 1 cm/s (the settle threshold); the position output (raw or the "
                  "Holt level) by the same criterion with amplitude A / w; a tray measurement d periods late "
                  "delays every family's response by d (the Kalman filters are designed for it and predict over "
                  "it); the scoreboard's hardware loop has d = 0")


class _LinearAnalysis:
    """Frequency-domain numbers of a linear estimator with ``n_states`` and
    ``update(s, p, h) -> (s_next, p_hat, v_hat)`` (linear in ``(s, p)``)."""

    def linear_form(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``s+ = A s + B p``, ``[p_hat, v_hat] = C s + D p`` of one axis at sample time ``h``:
        ``A`` (n, n), ``B`` (n, 1), ``C`` (2, n), ``D`` (2, 1), from ``update``."""
        n = self.n_states
        cols = [self.update(e.reshape(n, 1), np.zeros(1), h) for e in np.eye(n)]
        A = np.column_stack([c[0].ravel() for c in cols])
        C = np.array([[c[1][0] for c in cols], [c[2][0] for c in cols]])
        sp, pp, vp = self.update(np.zeros((n, 1)), np.ones(1), h)
        return A, sp.reshape(n, 1), C, np.array([[pp[0]], [vp[0]]])

    def noise_std(self, sigma: float, h: float) -> tuple[float, float]:
        """Stationary std of the position and velocity estimates (m, m/s) for white position
        noise of std ``sigma`` (m), one axis (discrete Lyapunov equation)."""
        A, B, C, D = self.linear_form(h)
        X = sla.solve_discrete_lyapunov(A, sigma**2 * (B @ B.T))
        cov = C @ X @ C.T + sigma**2 * (D @ D.T)
        return float(math.sqrt(cov[0, 0])), float(math.sqrt(cov[1, 1]))

    def response(self, omega: float, h: float, latency: int = 0) -> tuple[complex, complex]:
        """Ratios estimate / true value at ``omega`` (rad/s) for the position and the velocity
        of a sinusoid sampled at ``h`` and measured ``latency`` samples late (complex; angle < 0
        is a lag)."""
        A, B, C, D = self.linear_form(h)
        z = np.exp(1j * omega * h)
        G = (C @ np.linalg.solve(z * np.eye(len(A)) - A, B) + D) * z ** (-int(latency))
        return complex(G[0, 0]), complex(G[1, 0] / (1j * omega))

    def tracking_error(self, sigma: float, h: float, omega: float, amplitude: float,
                       latency: int = 0) -> tuple[float, float]:
        """RMS error of the position and velocity estimates (m, m/s) for a sinusoidal swing of
        velocity amplitude ``amplitude`` (m/s) at ``omega`` (rad/s) plus white position noise
        ``sigma`` (m), measured ``latency`` samples late: ``sqrt(noise^2 + |G - 1|^2 amp^2 / 2)``."""
        return self.band_error(sigma, h, omega, amplitude, (1.0,), latency)

    def band_error(self, sigma: float, h: float, omega: float, amplitude: float,
                   ratios=LENGTH_RATIOS, latency: int = 0) -> tuple[float, float]:
        """The worst :meth:`tracking_error` (m, m/s) over the swing frequencies ``omega /
        sqrt(ratio)`` of the rope-length ``ratios`` (the rule's criterion)."""
        sp, sv = self.noise_std(sigma, h)
        ep = ev = 0.0
        for ratio in ratios:
            w = omega / math.sqrt(ratio)
            gp, gv = self.response(w, h, latency)
            ep = max(ep, math.sqrt(sp**2 + abs(gp - 1) ** 2 * (amplitude / w) ** 2 / 2))
            ev = max(ev, math.sqrt(sv**2 + abs(gv - 1) ** 2 * amplitude**2 / 2))
        return ep, ev

    def summary(self, sigma: float, h: float, omega: float, amplitude: float, latency: int = 0) -> dict:
        """Noise std, gain, lag (s, phase / omega) and RMS error of both outputs at ``omega``,
        and the rule's worst error over the length band, the measurement ``latency`` samples
        late (SI units)."""
        sp, sv = self.noise_std(sigma, h)
        gp, gv = self.response(omega, h, latency)
        ep, ev = self.tracking_error(sigma, h, omega, amplitude, latency)
        bp, bv = self.band_error(sigma, h, omega, amplitude, latency=latency)
        return {"estimator": self.label(), **self.as_dict(), **self._details(h),
                "velocity_noise": sv, "velocity_gain": abs(gv), "velocity_lag": float(-np.angle(gv) / omega),
                "velocity_error": ev, "velocity_error_band": bv, "position_noise": sp,
                "position_lag": float(-np.angle(gp) / omega), "position_error": ep, "position_error_band": bp}


@dataclass(frozen=True)
class Estimator(_LinearAnalysis):
    """Velocity (and position) estimator from sampled noisy positions, one per world axis.

    ``kind`` in :data:`KINDS`; ``alpha`` in (0, 1] the smoothing weight per sample (``ema``,
    ``ema2``: of the finite difference; ``holt``: of the position level); ``beta`` in (0, 1]
    (``holt`` only) the weight of the trend; ``position`` ``'raw'`` or ``'smoothed'``
    (``holt`` only: pass the level on instead of the raw position).
    """

    kind: str = "ema"
    alpha: float = 0.3
    beta: float | None = None
    position: str = "raw"

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind: unknown estimator {self.kind!r} (choose from {', '.join(KINDS)})")
        if not (isinstance(self.alpha, (int, float)) and 0 < self.alpha <= 1):
            raise ValueError(f"alpha must be in (0, 1], got {self.alpha}")
        if self.kind == "holt":
            if not (isinstance(self.beta, (int, float)) and 0 < self.beta <= 1):
                raise ValueError(f"beta must be in (0, 1] for a holt estimator, got {self.beta}")
        elif self.beta is not None:
            raise ValueError(f"beta is only used by the holt estimator, got {self.beta} for {self.kind!r}")
        if self.position not in POSITIONS:
            raise ValueError(f"position must be 'raw' or 'smoothed', got {self.position!r}")
        if self.position == "smoothed" and self.kind != "holt":
            raise ValueError("position: only the holt estimator has a smoothed position (level)")

    @property
    def n_states(self) -> int:
        """States per axis: ema ``[p_prev, v]``, ema2 ``[p_prev, v1, v2]``, holt ``[l, b]``."""
        return {"ema": 2, "ema2": 3, "holt": 2}[self.kind]

    def label(self) -> str:
        if self.kind == "holt":
            return f"holt(a={self.alpha:g}, b={self.beta:g}, {self.position} position)"
        return f"{self.kind}(a={self.alpha:g})"

    def tau(self, h: float) -> float:
        """EMA time constant (s) of ``alpha`` at the sample time ``h``: ``h (1 - alpha) / alpha``."""
        return h * (1 - self.alpha) / self.alpha

    def as_dict(self) -> dict:
        return {"kind": self.kind, "alpha": self.alpha, "beta": self.beta, "position": self.position}

    # -- time domain ----------------------------------------------------------------------
    def initial(self, p: np.ndarray) -> np.ndarray:
        """State (n_states, ...) after the first sample ``p`` (...): position stored, velocity 0."""
        p = np.asarray(p, float)
        s = np.zeros((self.n_states,) + p.shape)
        s[0] = p
        return s

    def update(self, s: np.ndarray, p: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One sample: state ``s`` (n_states, ...), new position ``p`` (...), time since the last
        sample ``h`` (s) -> ``(s_next, p_hat, v_hat)``.  Linear in ``(s, p)``."""
        p = np.asarray(p, float)
        a = self.alpha
        if self.kind == "ema":
            v = s[1] + a * ((p - s[0]) / h - s[1])
            return np.stack([p, v]), p, v
        if self.kind == "ema2":
            v1 = s[1] + a * ((p - s[0]) / h - s[1])
            v2 = s[2] + a * (v1 - s[2])
            return np.stack([p, v1, v2]), p, v2
        b = self.beta
        level = a * p + (1 - a) * (s[0] + h * s[1])
        trend = b * (level - s[0]) / h + (1 - b) * s[1]
        return np.stack([level, trend]), (level if self.position == "smoothed" else p), trend

    def _details(self, h: float) -> dict:
        return {"tau_s": self.tau(h)}

    # -- the loop's interface (three world axes) -----------------------------------------------
    def start(self, p: np.ndarray, pivot: np.ndarray, v_pivot: np.ndarray):
        """First sample of the tray position ``p`` (3,): ``(state, p_hat, v_hat)`` (velocity 0)."""
        return self.initial(p), np.asarray(p, float), np.zeros(3)

    def track(self, s: np.ndarray, p: np.ndarray, h: float, pivot: np.ndarray, v_pivot: np.ndarray,
              accel: np.ndarray):
        """One sample (3 world axes): :meth:`update`; the pivot and its acceleration are unused."""
        return self.update(s, p, h)


#: m, the tray centre must hang at least this far below the pivot for the Kalman estimator's
#: vertical velocity (the rope constraint); above it the vertical relative velocity is 0
VERTICAL_MIN = 1e-3


#: largest measurement latency (control periods) a Kalman estimator compensates
MAX_LATENCY = 25


@dataclass(frozen=True)
class KalmanEstimator(_LinearAnalysis):
    """Steady-state Kalman filter of the tray's swing (:mod:`traydesign.controllers.kalman`).

    ``omega`` (rad/s): the model's swing frequency; ``q`` (m^2/s^3): process-noise density of
    the swing acceleration; ``sigma`` (m): the measurement noise it is designed for; ``period``
    (s): the sample time the gain is designed at; ``coupling``: tray-centre distance over the
    equivalent pendulum length (1: the tray centre at that length); ``q_bias`` (m^2/s): the
    rest offset's random walk; ``latency`` (control periods): how old the tray measurement is
    when it arrives (the pivot's odometry is current).

    State per horizontal axis ``[e, e_dot, b, r_1..r_d, a_1..a_d]`` (m, m/s, m, m, m/s^2): the
    tray centre's swing offset from the pivot, its rate and the rest offset (world frame) at the
    time of the latest tray measurement, and, with a latency of ``d`` periods, the pivot
    positions and accelerations of the ``d`` samples since then (oldest first).  One sample,
    with ``h`` the time since the last one, ``r`` and ``a`` the pivot's position now and its
    acceleration over the last ``h`` (the velocity-controlled base holds it over the period),
    ``r_0 = r_1``, ``a_0 = a_1`` the oldest stored (``r``, ``a`` themselves when ``d = 0``)::

        [e, e_dot]^- = Phi(h) [e, e_dot] + Gamma(h) a_0,     b^- = b
        nu = (p - r_0) - e^- - b^-
        [e, e_dot, b] = [e, e_dot, b]^- + K nu
        forward: [e, e_dot] <- Phi(h) [e, e_dot] + Gamma(h) a_j for the d later accelerations

    (``Phi``, ``Gamma`` the exact zero-order hold over ``h``, the measurements taken as far apart
    as the samples; ``K`` the steady-state gain at ``period``), the tray position estimate
    ``r + e_f + b`` and its velocity ``v_pivot + e_dot_f`` from the forward prediction.  On
    three world axes (:meth:`track`) the filter runs on x and y; the vertical position is the
    measured one and the vertical velocity follows from the rope, the tray centre moving on a
    sphere about the pivot (:func:`vertical_rate`).
    """

    omega: float
    q: float
    sigma: float = 1e-3
    period: float = 0.04
    coupling: float = 1.0
    q_bias: float = Q_BIAS
    latency: int = 0

    kind = "kalman"
    position = "smoothed"

    def __post_init__(self):
        d = self.latency
        if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or not 0 <= d <= MAX_LATENCY:
            raise ValueError(f"latency must be an integer number of periods in 0..{MAX_LATENCY}, got {d!r}")
        object.__setattr__(self, "latency", int(d))
        object.__setattr__(self, "_design", design_kalman(self.omega, self.sigma, self.q, self.period,
                                                          self.coupling, self.q_bias))

    @property
    def n_states(self) -> int:
        """States per axis: ``3 + 2 latency``."""
        return 3 + 2 * self.latency

    @property
    def design(self) -> KalmanDesign:
        """The filter's :class:`~traydesign.controllers.kalman.KalmanDesign` (gain, covariances)."""
        return self._design

    @property
    def gain(self) -> np.ndarray:
        """Steady-state gain ``K`` (3,) of ``[e, e_dot, b]`` (1, 1/s, 1)."""
        return self._design.K

    def label(self) -> str:
        late = f", latency {self.latency}" if self.latency else ""
        return f"kalman(q={self.q:.3g} m^2/s^3, omega={self.omega:.4g} rad/s{late})"

    def as_dict(self) -> dict:
        return {"kind": self.kind, "omega": self.omega, "q": self.q, "sigma": self.sigma, "period": self.period,
                "coupling": self.coupling, "q_bias": self.q_bias, "latency": self.latency}

    def _details(self, h: float) -> dict:
        rho = float(np.max(np.abs(np.linalg.eigvals(self._design.error_dynamics))))
        return {"gain": self.gain.tolist(), "time_constant_s": -self.period / math.log(rho),
                "riccati_velocity_std": float(math.sqrt(self._design.P_filtered[1, 1]))}

    # -- time domain (per horizontal axis) -------------------------------------------------
    def initial(self, p: np.ndarray, pivot=0.0) -> np.ndarray:
        """State (n_states, ...) after the first sample ``p`` (...): offset from the pivot
        measured, rate and rest offset 0, the pivot history at ``pivot``, no acceleration."""
        p = np.asarray(p, float)
        s = np.zeros((self.n_states,) + p.shape)
        s[0] = p - pivot
        s[3:3 + self.latency] = pivot
        return s

    def update(self, s: np.ndarray, p: np.ndarray, h: float, pivot=0.0, v_pivot=0.0, accel=0.0):
        """One sample: state ``s`` (n_states, ...), tray measurement ``p`` (...), time since the
        last sample ``h`` (s), the pivot's position ``pivot`` and velocity ``v_pivot`` now and
        its acceleration ``accel`` over the last ``h`` (m, m/s, m/s^2; each broadcast to ``p``)
        -> ``(s_next, p_hat, v_hat)``.  Linear in ``(s, p)`` at a fixed pivot motion."""
        p = np.asarray(p, float)
        d = self.latency
        pivots = [s[3 + i] for i in range(d)] + [np.broadcast_to(pivot, p.shape)]
        accels = [s[3 + d + i] for i in range(d)] + [np.broadcast_to(accel, p.shape)]
        p00, p01, p10, p11, g0, g1 = transition(self.omega, h, self.coupling)
        e_pred = p00 * s[0] + p01 * s[1] + g0 * accels[0]
        r_pred = p10 * s[0] + p11 * s[1] + g1 * accels[0]
        nu = (p - pivots[0]) - e_pred - s[2]
        k0, k1, k2 = (float(k) for k in self.gain)
        e, rate, b = e_pred + k0 * nu, r_pred + k1 * nu, s[2] + k2 * nu
        e_f, rate_f = e, rate
        for a in accels[1:]:  # forward from the measurement's time to now
            e_f, rate_f = p00 * e_f + p01 * rate_f + g0 * a, p10 * e_f + p11 * rate_f + g1 * a
        return np.stack([e, rate, b, *pivots[1:], *accels[1:]]), pivot + e_f + b, v_pivot + rate_f

    # -- the loop's interface (three world axes) -----------------------------------------------
    def start(self, p: np.ndarray, pivot: np.ndarray, v_pivot: np.ndarray):
        """First sample (3 world axes): ``(state (n_states, 2), p_hat = p, v_hat = v_pivot)``."""
        p, pivot = np.asarray(p, float), np.asarray(pivot, float)
        return self.initial(p[:2], pivot[:2]), p, np.asarray(v_pivot, float).copy()

    def track(self, s: np.ndarray, p: np.ndarray, h: float, pivot: np.ndarray, v_pivot: np.ndarray,
              accel: np.ndarray):
        """One sample on three world axes (see the class docstring): ``(state (n_states, 2),
        p_hat (3,), v_hat (3,))``."""
        p, pivot, v_pivot = (np.asarray(a, float) for a in (p, pivot, v_pivot))
        s2, p_xy, v_xy = self.update(s, p[:2], h, pivot[:2], v_pivot[:2], np.asarray(accel, float)[:2])
        v_z = v_pivot[2] + vertical_rate(p_xy - pivot[:2], v_xy - v_pivot[:2], p[2] - pivot[2])
        return s2, np.array([*p_xy, p[2]]), np.array([*v_xy, v_z])


def vertical_rate(d_xy: np.ndarray, rate_xy: np.ndarray, d_z: float) -> float:
    """The tray centre's vertical velocity relative to the pivot (m/s) from the rope, the tray
    centre on a sphere about the pivot: ``-d_xy . rate_xy / d_z`` with ``d_xy`` (m) its
    horizontal offset from the pivot, ``rate_xy`` (m/s) its horizontal velocity relative to the
    pivot and ``d_z`` (m) its measured height relative to the pivot; 0 unless ``d_z <=
    -VERTICAL_MIN``."""
    if not d_z <= -VERTICAL_MIN:
        return 0.0
    return float(-np.dot(d_xy, rate_xy) / d_z)


#: The grid :func:`choose_estimator` searches (weights per control period).
WEIGHT_GRID = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 1.0)
#: The Kalman filter's process-noise densities :func:`choose_estimator` searches (m^2/s^3).
Q_GRID = tuple(float(10 ** (k / 4)) for k in range(-24, -11))


def candidate_estimators(grid=WEIGHT_GRID, omega: float | None = None, sigma: float = 1e-3, period: float = 0.04,
                         q_grid=Q_GRID, latency: int = 0) -> list:
    """Every estimator of the search: ema / ema2 over ``grid``, holt over ``grid`` x ``grid``
    with raw and smoothed position, and, given the model's swing frequency ``omega`` (rad/s), the
    Kalman filter for ``sigma`` (m) at ``period`` (s) and ``latency`` (periods) over ``q_grid``."""
    out = [Estimator("ema", a) for a in grid] + [Estimator("ema2", a) for a in grid]
    for a in grid:
        for b in grid:
            out += [Estimator("holt", a, b, "raw"), Estimator("holt", a, b, "smoothed")]
    if omega is not None:
        out += [KalmanEstimator(float(omega), q, float(sigma), float(period), latency=latency) for q in q_grid]
    return out


def choose_estimator(sigma: float, h: float, omega: float, amplitude: float, grid=WEIGHT_GRID, q_grid=Q_GRID,
                     latency: int = 0):
    """The estimator by :data:`ESTIMATOR_RULE`: lowest worst velocity RMS error over the length
    band, then the lower position error (among holt estimators with the same weights: the
    position output); every family scored with the tray measurement ``latency`` periods late
    (the Kalman filters designed for it).

    Returns ``(best, table)``: the estimator and, per family, the summary of its best member
    (``ema``, ``ema2``, ``holt``, ``kalman``) plus ``"current"`` for ``ema(0.3)``.
    """
    for name, val in (("sigma", sigma), ("h", h), ("omega", omega), ("amplitude", amplitude)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number, got {val}")
    best: dict[str, tuple] = {}
    if isinstance(latency, bool) or not isinstance(latency, (int, np.integer)) or not 0 <= latency <= MAX_LATENCY:
        raise ValueError(f"latency must be an integer number of periods in 0..{MAX_LATENCY}, got {latency!r}")
    for est in candidate_estimators(grid, omega, sigma, h, q_grid, latency):
        ep, ev = est.band_error(sigma, h, omega, amplitude, latency=latency)
        key = (ev, ep)
        if est.kind not in best or key < best[est.kind][0]:
            best[est.kind] = (key, est)
    winner = min(best.values(), key=lambda kv: kv[0])[1]
    table = {k: v[1].summary(sigma, h, omega, amplitude, latency) for k, v in best.items()}
    table["current"] = Estimator("ema", 0.3).summary(sigma, h, omega, amplitude, latency)
    return winner, table


def estimator_from(spec: dict):
    """An estimator from its :meth:`as_dict` fields (``kind`` ``'kalman'``: a
    :class:`KalmanEstimator`, else an :class:`Estimator`)."""
    if not isinstance(spec, dict):
        raise ValueError(f"estimator must be a dict of estimator fields, got {spec!r}")
    fields = dict(spec)
    try:
        if fields.get("kind") == "kalman":
            fields.pop("kind")
            return KalmanEstimator(**fields)
        return Estimator(**fields)
    except TypeError as exc:
        raise ValueError(f"estimator: bad fields {sorted(spec)} ({exc})") from None


class Measured:
    """Feeds ``inner`` a noisy, differentiated tray measurement.

    Parameters
    ----------
    inner : Controller
    noise_std : float
        Standard deviation of the tray-position noise, each world axis (m); default 1 mm.
    smoothing : float
        ``alpha`` of the default ``ema`` estimator (used when ``estimator`` is ``None``):
        ``v_hat <- alpha (p_k - p_{k-1}) / (t_k - t_{k-1}) + (1 - alpha) v_hat``.
    seed : int
        Seed of the noise generator; :meth:`reset` restarts the same noise sequence.
    estimator : Estimator or KalmanEstimator, optional
        The estimator (see the module docstring); overrides ``smoothing``.
    """

    def __init__(self, inner: Controller, noise_std: float = 1e-3, smoothing: float = 0.3, seed: int = 0,
                 estimator: "Estimator | KalmanEstimator | None" = None):
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be non-negative, got {noise_std}")
        if not (0 < smoothing <= 1):
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        self.inner, self.noise_std, self.seed = inner, float(noise_std), int(seed)
        self.estimator = Estimator("ema", float(smoothing)) if estimator is None else estimator
        self.smoothing = getattr(self.estimator, "alpha", None)
        self.name = getattr(inner, "name", "controller")
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._state = None
        self._t_prev = None
        self._v_prev = None
        self._out = None

    def measure(self, obs: Observation) -> Observation:
        """The observation with the tray position and velocity replaced by their estimates (the
        Kalman estimator's known input: the pivot acceleration over the last period from the
        odometry's velocities, which the velocity-controlled base realizes from the command)."""
        p = np.asarray(obs.r_tray_world, float) + self.noise_std * self._rng.standard_normal(3)
        pivot, v_pivot = np.asarray(obs.r_pivot_world, float), np.asarray(obs.v_pivot_world, float)
        est = self.estimator
        if self._state is None:
            self._state, p_hat, v_hat = est.start(p, pivot, v_pivot)
        elif obs.t > self._t_prev:
            h = obs.t - self._t_prev
            self._state, p_hat, v_hat = est.track(self._state, p, h, pivot, v_pivot, (v_pivot - self._v_prev) / h)
        else:  # same instant again: keep the estimate (a raw position is the new sample)
            p_hat, v_hat = (self._out[0] if est.position == "smoothed" else p), self._out[1]
        self._t_prev, self._v_prev, self._out = obs.t, v_pivot.copy(), (p_hat, v_hat)
        return Observation(obs.t, pivot, v_pivot, np.asarray(p_hat, float).copy(), np.asarray(v_hat, float).copy())

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        return self.inner(t, self.measure(obs))


class Delayed:
    """Feeds ``inner`` the tray measurement of ``periods`` calls ago (motion-capture latency).

    Meant to be called once per control period (inside the loop, outside :class:`Measured`):
    the tray position and velocity of the observation are replaced by those of the call
    ``periods`` earlier (the first calls repeat the first one); time and the pivot (odometry)
    stay current.  ``periods = 0`` passes the observation through.
    """

    def __init__(self, inner: Controller, periods: int = 0):
        if isinstance(periods, bool) or not isinstance(periods, (int, np.integer)) or periods < 0:
            raise ValueError(f"latency must be a non-negative number of periods, got {periods!r}")
        self.inner, self.periods = inner, int(periods)
        self.name = getattr(inner, "name", "controller")
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._queue: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        self._queue.append((obs.r_tray_world, obs.v_tray_world))
        if len(self._queue) > self.periods + 1:
            self._queue.pop(0)
        r_tray, v_tray = self._queue[0]
        return self.inner(t, Observation(obs.t, obs.r_pivot_world, obs.v_pivot_world, r_tray, v_tray))


def rest_offset(name: str, value, max_norm: float | None = None) -> tuple[float, float]:
    """``value`` as a horizontal offset ``(dx, dy)`` (m): two finite numbers, of norm at most
    ``max_norm`` if given; else ``ValueError`` naming ``name``."""
    try:
        vals = tuple(float(v) for v in np.asarray(value, float).reshape(-1))
    except (TypeError, ValueError):
        vals = ()
    if (len(vals) != 2 or not all(math.isfinite(v) for v in vals)
            or (max_norm is not None and math.hypot(*vals) > max_norm)):
        within = "" if max_norm is None else f" within {max_norm:g} m"
        raise ValueError(f"{name} must be two finite offsets (m){within}, got {value!r}")
    return vals


class RestOffset:
    """Feeds ``inner`` the tray position relative to its calibrated rest: ``r_tray`` minus
    ``offset_xy`` (m, world frame, horizontal).

    An object off the tray's centre tilts the hanging tray at rest (its combined CoM hangs below
    the pivot, the tray centre beside it), and a stabilizer that reads the tray centre would take
    that tilt for a swing and push against it.  ``offset_xy`` is the tray centre's horizontal
    offset from the pivot measured with the tray hanging at rest before the task (a calibration),
    so the stabilizer's rest is the tray's own.  Velocities and the pivot pass unchanged.
    """

    def __init__(self, inner: Controller, offset_xy):
        self.inner, self.offset = inner, np.array([*rest_offset("offset_xy", offset_xy), 0.0])
        self.name = getattr(inner, "name", "controller")

    def reset(self) -> None:
        self.inner.reset()

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        r_tray = np.asarray(obs.r_tray_world, float) - self.offset
        return self.inner(t, Observation(obs.t, obs.r_pivot_world, obs.v_pivot_world, r_tray, obs.v_tray_world))
