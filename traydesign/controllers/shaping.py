"""Planned point-to-point pivot moves: ruckig time-optimal moves and anti-swing shaping.

* :func:`ruckig_move` -- the time-optimal (jerk-limited) move under v/a/j limits.
* :class:`Shaper` -- Singer & Seering input shapers (ZV, ZVD) for an undamped mode of a
  given period; :class:`ShapedMove` convolves a move with one.  Impulse amplitudes are
  positive and sum to one, so the shaped command is a convex combination of delayed copies
  of the base move and respects the same v/a/j limits as the base move.
* :class:`MovingAverageMove` -- the period-matched S-curve: the base move averaged over one
  swing period (a box filter, whose transfer function vanishes at the swing frequency).  Its
  acceleration is ``(v_b(t) - v_b(t - T)) / T`` (<= a_max) and its jerk at most ``2 a_max / T``.
* :class:`GridMove` -- a move whose acceleration is constant on each interval of the base's
  control grid: how a planner's solved move (e.g. the minimum-time move on the pendulum model)
  is handed in to be played.  Nothing here plans: the planners solve, the scoreboard hands on.
* :func:`swing_period` -- the period of the compound pendulum, identified from the
  linearized 3D rigid-body model (not ``2 pi sqrt(l / g)``).
* :class:`Feedforward` -- plays a move as the pivot acceleration on the base's control grid:
  each call returns the mean acceleration over the next control period, so the velocity at
  every tick equals the planned one exactly (and a velocity-controlled base integrating it
  gets the planned velocity).

All moves are 1D along a world-frame unit ``direction`` from the origin; units SI.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ..models import hanging_rotation, pendulum3d
from ..params import TraySystem
from .base import Observation


@dataclass(frozen=True)
class MotionLimits:
    """Pivot limits shared by every candidate: speed (m/s), acceleration (m/s^2), jerk (m/s^3)."""

    v_max: float = 1.0
    a_max: float = 1.0
    j_max: float = 5.0

    def __post_init__(self):
        for name in ("v_max", "a_max", "j_max"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be a positive number, got {val}")


# --------------------------------------------------------------------------- moves
class _Move:
    """A 1D move along +x: subclasses give ``state(t) -> (p, v, a)``; the parts follow."""

    def position(self, t: float) -> float:
        return self.state(t)[0]

    def velocity(self, t: float) -> float:
        return self.state(t)[1]

    def acceleration(self, t: float) -> float:
        return self.state(t)[2]


class RuckigMove(_Move):
    """Time-optimal rest-to-rest move of ``distance`` (m) under ``limits`` (ruckig, 1 DOF)."""

    def __init__(self, distance: float, limits: MotionLimits):
        import ruckig

        if not (math.isfinite(distance) and distance > 0):
            raise ValueError(f"distance must be positive, got {distance}")
        inp = ruckig.InputParameter(1)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
        inp.target_position, inp.target_velocity, inp.target_acceleration = [float(distance)], [0.0], [0.0]
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [limits.v_max], [limits.a_max], [limits.j_max]
        traj = ruckig.Trajectory(1)
        result = ruckig.Ruckig(1).calculate(inp, traj)
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            raise ValueError(f"ruckig: no trajectory for distance {distance} ({result})")
        self._traj = traj
        self.distance = float(distance)
        self.limits = limits
        self.duration = float(traj.duration)

    def state(self, t: float) -> tuple[float, float, float]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at ``t`` (s); rest outside the move."""
        if t <= 0:
            return 0.0, 0.0, 0.0
        if t >= self.duration:
            return self.distance, 0.0, 0.0
        p, v, a = self._traj.at_time(t)
        return float(p[0]), float(v[0]), float(a[0])


def ruckig_move(distance: float, limits: MotionLimits = MotionLimits()) -> RuckigMove:
    """The plain time-optimal move (see :class:`RuckigMove`)."""
    return RuckigMove(distance, limits)


@dataclass(frozen=True)
class Shaper:
    """Impulse sequence: ``delays`` (s, first 0) and positive ``amplitudes`` summing to one."""

    delays: tuple[float, ...]
    amplitudes: tuple[float, ...]
    name: str = "shaper"

    def __post_init__(self):
        if len(self.delays) != len(self.amplitudes) or not self.delays:
            raise ValueError("shaper: delays and amplitudes must have the same non-zero length")
        if abs(sum(self.amplitudes) - 1.0) > 1e-12 or min(self.amplitudes) <= 0:
            raise ValueError("shaper: amplitudes must be positive and sum to 1")

    @classmethod
    def zv(cls, period: float) -> "Shaper":
        """Zero-vibration shaper of an undamped mode: 1/2, 1/2 at 0 and T/2."""
        _check_period(period)
        return cls((0.0, period / 2), (0.5, 0.5), "zv")

    @classmethod
    def zvd(cls, period: float) -> "Shaper":
        """Zero-vibration-and-derivative shaper: 1/4, 1/2, 1/4 at 0, T/2, T."""
        _check_period(period)
        return cls((0.0, period / 2, period), (0.25, 0.5, 0.25), "zvd")

    def rounded(self, step: float) -> "Shaper":
        """The same shaper with its half-period rounded to a multiple of ``step`` (s); ZVD's
        delays stay multiples of the rounded half-period (exact ZVD of a nearby period)."""
        _check_period(step)
        half = self.delays[1]
        h = max(step, round(half / step) * step)
        return Shaper(tuple(round(d / half) * h for d in self.delays), self.amplitudes, self.name)

    def on_grid(self, step: float) -> "Shaper":
        """Delays on multiples of ``step`` (s): each impulse is split between the two grid points
        around its delay, in proportion to its distance from each (linear interpolation of a
        fractional delay).  Amplitudes stay positive and sum to one; the residual at the design
        frequency is ``O((omega step)^2)`` instead of the ``O(omega step)`` of plain rounding."""
        _check_period(step)
        weights: dict[int, float] = {}
        for a, d in zip(self.amplitudes, self.delays):
            k = math.floor(d / step + 1e-9)
            f = d / step - k
            if f < 1e-9:
                weights[k] = weights.get(k, 0.0) + a
                continue
            weights[k] = weights.get(k, 0.0) + a * (1 - f)
            weights[k + 1] = weights.get(k + 1, 0.0) + a * f
        ks = sorted(k for k, w in weights.items() if w > 1e-15)
        amps = np.array([weights[k] for k in ks])
        return Shaper(tuple(k * step for k in ks), tuple(amps / amps.sum()), self.name)

    @property
    def duration(self) -> float:
        return self.delays[-1]

    def residual(self, omega: float) -> float:
        """Residual vibration ratio ``|sum A_i exp(-j omega t_i)|`` at ``omega`` (rad/s)."""
        return float(abs(sum(a * np.exp(-1j * omega * d) for a, d in zip(self.amplitudes, self.delays))))


def _check_period(T: float) -> None:
    if not (isinstance(T, (int, float)) and math.isfinite(T) and T > 0):
        raise ValueError(f"period must be positive, got {T}")


class GridMove(_Move):
    """A move whose acceleration is constant on each interval of a grid of ``step`` s:
    ``accel`` (N,) m/s^2, from rest at the origin; e.g. a planner's solved move."""

    def __init__(self, accel, step: float):
        _check_period(step)
        self.accel = np.asarray(accel, float).ravel()
        if not self.accel.size or not np.all(np.isfinite(self.accel)):
            raise ValueError("accel must be a non-empty finite array")
        self.step = float(step)
        h = self.step
        self._v = np.concatenate([[0.0], np.cumsum(self.accel) * h])  # velocity at each grid point
        self._p = np.concatenate([[0.0], np.cumsum(self._v[:-1] * h + 0.5 * self.accel * h * h)])
        self.duration = len(self.accel) * h
        self.distance = float(self._p[-1])

    def velocity_at_ticks(self) -> np.ndarray:
        """Velocity (N,) m/s at the end of each interval: what a velocity-controlled base is
        commanded, period by period, to play the move."""
        return self._v[1:].copy()

    def state(self, t: float) -> tuple[float, float, float]:
        """Position (m), velocity (m/s), acceleration (m/s^2) at ``t`` (s); constant velocity
        (the final one, zero for a rest-to-rest plan) after the move."""
        if t <= 0:
            return 0.0, 0.0, 0.0
        k = int(math.floor(t / self.step + 1e-9))
        if k >= len(self.accel):
            return self.distance + self._v[-1] * (t - self.duration), float(self._v[-1]), 0.0
        tau, a = t - k * self.step, self.accel[k]
        return float(self._p[k] + self._v[k] * tau + 0.5 * a * tau * tau), float(self._v[k] + a * tau), float(a)


class ShapedMove(_Move):
    """``base`` convolved with ``shaper``: ``p(t) = sum_i A_i p_b(t - t_i)``."""

    def __init__(self, base, shaper: Shaper):
        self.base, self.shaper = base, shaper
        self.distance = base.distance
        self.duration = base.duration + shaper.duration

    def state(self, t: float) -> tuple[float, float, float]:
        out = np.zeros(3)
        for a, d in zip(self.shaper.amplitudes, self.shaper.delays):
            out += a * np.array(self.base.state(t - d))
        return float(out[0]), float(out[1]), float(out[2])


class MovingAverageMove:
    """Period-matched S-curve: ``base`` averaged over a window of ``window`` seconds.

    ``v(t) = (p_b(t) - p_b(t - w)) / w`` and ``a(t) = (v_b(t) - v_b(t - w)) / w``.
    """

    def __init__(self, base, window: float):
        _check_period(window)
        self.base, self.window = base, float(window)
        self.distance = base.distance
        self.duration = base.duration + self.window

    def velocity(self, t: float) -> float:
        return (self.base.position(t) - self.base.position(t - self.window)) / self.window

    def acceleration(self, t: float) -> float:
        return (self.base.velocity(t) - self.base.velocity(t - self.window)) / self.window

    def position(self, t: float, n: int = 200) -> float:
        """Mean of ``p_b`` over ``[t - w, t]`` (Simpson's rule; for plots and checks)."""
        tau = np.linspace(t - self.window, t, 2 * (n // 2) + 1)
        p = np.array([self.base.position(x) for x in tau])
        h = tau[1] - tau[0]
        return float(h / 3 * (p[0] + p[-1] + 4 * p[1:-1:2].sum() + 2 * p[2:-1:2].sum()) / self.window)

    def state(self, t: float) -> tuple[float, float, float]:
        return self.position(t), self.velocity(t), self.acceleration(t)


# --------------------------------------------------------------------------- period
@lru_cache(maxsize=64)
def _swing_jacobian_fn(body) -> ca.Function:
    """``d omega_dot / d phi`` at rest, for ``C = C_eq (1 + phi^x)``: shape (3, 3)."""
    f = pendulum3d(body)
    phi, Ceq = ca.SX.sym("phi", 3), ca.SX.sym("C_eq", 3, 3)
    w_dot, _ = f(Ceq @ (ca.SX.eye(3) + ca.skew(phi)), ca.SX.zeros(3), ca.SX.zeros(3), ca.SX.zeros(3))
    J = ca.substitute(ca.jacobian(w_dot, phi), phi, ca.SX.zeros(3))
    return ca.Function("swing_jacobian", [Ceq], [J], ["C_eq"], ["J"])


def swing_modes(system: TraySystem) -> tuple[np.ndarray, np.ndarray]:
    """Swing frequencies (rad/s, ascending, 2) and their rotation axes in the world frame (3, 2),
    from the linearized rigid-body pendulum at its hanging equilibrium."""
    Ceq = hanging_rotation(system)
    J = np.array(_swing_jacobian_fn(system.combined_body)(Ceq))
    lam, vec = np.linalg.eig(J)
    lam, vec = lam.real, vec.real
    keep = np.argsort(lam)[:2]  # the two swing modes (lam = -omega^2); the third is yaw (0)
    w = np.sqrt(-lam[keep])
    axes = Ceq @ vec[:, keep]
    order = np.argsort(w)
    return w[order], axes[:, order] / np.linalg.norm(axes[:, order], axis=0)


def swing_period(system: TraySystem, direction=(1.0, 0.0, 0.0)) -> float:
    """Period (s) of the swing a move along horizontal ``direction`` excites (rotation about
    ``z x direction``), from :func:`swing_modes`."""
    d = np.asarray(direction, float)
    axis = np.cross([0.0, 0.0, 1.0], d / np.linalg.norm(d))
    w, axes = swing_modes(system)
    k = int(np.argmax(np.abs(axis @ axes)))
    return float(2 * math.pi / w[k])


# --------------------------------------------------------------------------- controller
class Feedforward:
    """Plays ``move`` along ``direction`` as the pivot acceleration on a grid of ``period`` s.

    A call at ``t`` returns ``(v(t + P) - v(t)) / P`` times ``direction``: the mean acceleration
    over the coming period.  Zero after the move.  Ignores the measurement.
    """

    def __init__(self, move, period: float = 0.04, direction=(1.0, 0.0, 0.0), name: str = "feedforward"):
        _check_period(period)
        self.move, self.period, self.name = move, float(period), name
        d = np.asarray(direction, float)
        self.direction = d / np.linalg.norm(d)

    @property
    def duration(self) -> float:
        """The move's duration rounded up to the control grid (s)."""
        return math.ceil(self.move.duration / self.period - 1e-9) * self.period

    def reset(self) -> None:
        pass

    def velocity_at_ticks(self) -> np.ndarray:
        """The pivot velocity (N,) m/s along the move at the end of each period of
        :attr:`duration`: what a velocity-controlled base is commanded, period by period, to
        play it as this controller does (its mean acceleration per period)."""
        n = int(round(self.duration / self.period))
        return np.array([self.move.velocity((k + 1) * self.period) for k in range(n)])

    def __call__(self, t: float, obs: Observation | None = None) -> np.ndarray:
        a = (self.move.velocity(t + self.period) - self.move.velocity(t)) / self.period
        return a * self.direction


#: the moves :func:`make_move` makes: the ruckig move, plain or shaped
MOVE_KINDS = ("plain", "zv", "zvd", "scurve")


def make_move(kind: str, distance: float, limits: MotionLimits, period: float | None = None,
              control_period: float = 0.04, grid: str = "split"):
    """Move of ``kind`` in ``plain``, ``zv``, ``zvd``, ``scurve``; ``period`` the swing period (s)
    the shaping targets.  Shaper delays go on the control grid: ``grid='split'``
    (:meth:`Shaper.on_grid`) or ``'round'`` (:meth:`Shaper.rounded`); the S-curve window is
    rounded to the grid.  (A planned move is a planner's :class:`GridMove`.)"""
    if grid not in ("split", "round"):
        raise ValueError(f"grid must be 'split' or 'round', got {grid!r}")
    if kind not in MOVE_KINDS:
        raise ValueError(f"move: unknown kind {kind!r} (choose from {', '.join(MOVE_KINDS)})")
    base = ruckig_move(distance, limits)
    if kind == "plain":
        return base
    if period is None:
        raise ValueError(f"period is required for a {kind!r} move")
    if kind == "scurve":
        return MovingAverageMove(base, max(control_period, round(period / control_period) * control_period))
    sh = Shaper.zv(period) if kind == "zv" else Shaper.zvd(period)
    return ShapedMove(base, sh.on_grid(control_period) if grid == "split" else sh.rounded(control_period))
