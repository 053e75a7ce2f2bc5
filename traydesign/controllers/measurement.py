"""Hardware-like measurement (paper Sec. VII): what the controller sees on the real robot.

The tray is localized by motion capture with position noise; its velocity comes from
numerical differentiation of the measured positions, smoothed.  The base (pivot) position
and velocity come from odometry and are passed through unchanged.  :class:`Measured` is
meant to be called once per control period (inside
:class:`~traydesign.controllers.base.Sampled` or
:class:`~traydesign.controllers.base.VelocityCommandLoop`).

Estimators (:class:`Estimator`, per world axis, weights per control period ``h``), all a
finite difference plus smoothing:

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

Each estimator is linear and time invariant at a fixed ``h``: :meth:`Estimator.linear_form`
gives its state-space matrices (built from the same :meth:`Estimator.update` the time-domain
wrapper runs), from which :meth:`Estimator.noise_std` (stationary output noise for white
position noise) and :meth:`Estimator.response` (gain and lag at a frequency) follow.

Choice (:func:`choose_estimator`, criterion :data:`ESTIMATOR_RULE`): the estimate's RMS error
when the tray swings at the identified swing frequency with a relative-speed amplitude equal to
the settle threshold (1 cm/s), under the 1 mm noise -- noise and lag in one number, at the
operating point where settling is decided.  No closed-loop or scoreboard number enters it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from .base import Controller, Observation

KINDS = ("ema", "ema2", "holt")
POSITIONS = ("raw", "smoothed")

ESTIMATOR_RULE = ("estimator = argmin over the families (ema, ema2, holt x raw/smoothed position) and a grid of "
                  "their weights of sqrt(sigma_v^2 + A^2 |G(j w) - 1|^2 / 2): sigma_v the stationary velocity "
                  "noise from the 1 mm position noise, G the estimate-to-true velocity response at the swing "
                  "frequency w (identified period), A = 1 cm/s (the settle threshold); the position output "
                  "(raw or the Holt level) by the same criterion with amplitude A / w")


@dataclass(frozen=True)
class Estimator:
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

    # -- linear analysis --------------------------------------------------------------------
    def linear_form(self, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``s+ = A s + B p``, ``[p_hat, v_hat] = C s + D p`` of one axis at sample time ``h``:
        ``A`` (n, n), ``B`` (n, 1), ``C`` (2, n), ``D`` (2, 1), from :meth:`update`."""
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

    def response(self, omega: float, h: float) -> tuple[complex, complex]:
        """Ratios estimate / true value at ``omega`` (rad/s) for the position and the velocity
        of a sinusoid sampled at ``h`` (complex; angle < 0 is a lag)."""
        A, B, C, D = self.linear_form(h)
        z = np.exp(1j * omega * h)
        G = C @ np.linalg.solve(z * np.eye(len(A)) - A, B) + D
        return complex(G[0, 0]), complex(G[1, 0] / (1j * omega))

    def tracking_error(self, sigma: float, h: float, omega: float, amplitude: float) -> tuple[float, float]:
        """RMS error of the position and velocity estimates (m, m/s) for a sinusoidal swing of
        velocity amplitude ``amplitude`` (m/s) at ``omega`` (rad/s) plus white position noise
        ``sigma`` (m): ``sqrt(noise^2 + |G - 1|^2 amp^2 / 2)``."""
        sp, sv = self.noise_std(sigma, h)
        gp, gv = self.response(omega, h)
        ap = amplitude / omega
        return (math.sqrt(sp**2 + abs(gp - 1) ** 2 * ap**2 / 2), math.sqrt(sv**2 + abs(gv - 1) ** 2 * amplitude**2 / 2))

    def summary(self, sigma: float, h: float, omega: float, amplitude: float) -> dict:
        """Noise std, gain, lag (s, phase / omega) and RMS error of both outputs (SI units)."""
        sp, sv = self.noise_std(sigma, h)
        gp, gv = self.response(omega, h)
        ep, ev = self.tracking_error(sigma, h, omega, amplitude)
        return {"estimator": self.label(), **self.as_dict(), "tau_s": self.tau(h),
                "velocity_noise": sv, "velocity_gain": abs(gv), "velocity_lag": -np.angle(gv) / omega,
                "velocity_error": ev, "position_noise": sp, "position_lag": -np.angle(gp) / omega,
                "position_error": ep}


#: The grid :func:`choose_estimator` searches (weights per control period).
WEIGHT_GRID = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7, 0.8, 1.0)


def candidate_estimators(grid=WEIGHT_GRID) -> list[Estimator]:
    """Every estimator of the search: ema / ema2 over ``grid``, holt over ``grid`` x ``grid``
    with raw and smoothed position."""
    out = [Estimator("ema", a) for a in grid] + [Estimator("ema2", a) for a in grid]
    for a in grid:
        for b in grid:
            out += [Estimator("holt", a, b, "raw"), Estimator("holt", a, b, "smoothed")]
    return out


def choose_estimator(sigma: float, h: float, omega: float, amplitude: float, grid=WEIGHT_GRID):
    """The estimator by :data:`ESTIMATOR_RULE`: lowest velocity RMS error, then (among holt
    estimators with the same weights) the position output with the lower position error.

    Returns ``(best, table)``: the :class:`Estimator` and, per family, the summary of its best
    member (``ema``, ``ema2``, ``holt``) plus ``"current"`` for ``ema(0.3)``.
    """
    for name, val in (("sigma", sigma), ("h", h), ("omega", omega), ("amplitude", amplitude)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number, got {val}")
    best: dict[str, tuple] = {}
    for est in candidate_estimators(grid):
        ep, ev = est.tracking_error(sigma, h, omega, amplitude)
        key = (ev, ep)
        if est.kind not in best or key < best[est.kind][0]:
            best[est.kind] = (key, est)
    winner = min(best.values(), key=lambda kv: kv[0])[1]
    table = {k: v[1].summary(sigma, h, omega, amplitude) for k, v in best.items()}
    table["current"] = Estimator("ema", 0.3).summary(sigma, h, omega, amplitude)
    return winner, table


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
    estimator : Estimator, optional
        The estimator (see the module docstring); overrides ``smoothing``.
    """

    def __init__(self, inner: Controller, noise_std: float = 1e-3, smoothing: float = 0.3, seed: int = 0,
                 estimator: Estimator | None = None):
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be non-negative, got {noise_std}")
        if not (0 < smoothing <= 1):
            raise ValueError(f"smoothing must be in (0, 1], got {smoothing}")
        self.inner, self.noise_std, self.seed = inner, float(noise_std), int(seed)
        self.estimator = Estimator("ema", float(smoothing)) if estimator is None else estimator
        self.smoothing = self.estimator.alpha
        self.name = getattr(inner, "name", "controller")
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._state = None
        self._t_prev = None

    def measure(self, obs: Observation) -> Observation:
        """The observation with the tray position and velocity replaced by their estimates."""
        p = np.asarray(obs.r_tray_world, float) + self.noise_std * self._rng.standard_normal(3)
        if self._state is None:
            self._state, p_hat, v_hat = self.estimator.initial(p), p, np.zeros(3)
        elif obs.t > self._t_prev:
            self._state, p_hat, v_hat = self.estimator.update(self._state, p, obs.t - self._t_prev)
        else:  # same instant again: keep the estimate
            p_hat, v_hat = (self._state[0] if self.estimator.position == "smoothed" else p), self._velocity()
        self._t_prev = obs.t
        return Observation(obs.t, np.asarray(obs.r_pivot_world, float), np.asarray(obs.v_pivot_world, float),
                           np.asarray(p_hat, float).copy(), np.asarray(v_hat, float).copy())

    def _velocity(self) -> np.ndarray:
        return self._state[-1] if self.estimator.kind != "holt" else self._state[1]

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
