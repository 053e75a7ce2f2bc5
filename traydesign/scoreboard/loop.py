"""The loop a candidate runs in: an ideal 25 Hz zero-order hold, or the hardware-like loop
(noisy differentiated tray measurement and a velocity-controlled base); :class:`Timed` records
the compute time of every controller call."""

from __future__ import annotations

import math
import time
from enum import Enum
from functools import lru_cache

import numpy as np

from ..controllers.base import Controller, Observation, Sampled, VelocityCommandLoop
from ..controllers.measurement import Delayed, Estimator, Measured, choose_estimator
from ..controllers.mpc import REST_SPEED
from ..controllers.shaping import swing_period
from .candidates import Task

NOISE_STD = 1e-3  #: m, tray-position noise of the hardware-like loop (each axis)


class Loop(Enum):
    """``ideal``: zero-order hold with exact measurements; ``hardware``: the hardware-like loop."""

    IDEAL = "ideal"
    HARDWARE = "hardware"


@lru_cache(maxsize=8)
def hardware_estimator(noise_std: float = NOISE_STD, period: float = 0.04, preset_name: str = "paper") -> Estimator:
    """The tray-velocity estimator of the hardware-like loop, chosen by
    :data:`~traydesign.controllers.measurement.ESTIMATOR_RULE` for ``noise_std`` (m), the control
    ``period`` (s) and the identified swing frequency of the preset (at the settle speed)."""
    from ..params import preset

    omega = 2 * math.pi / swing_period(preset(preset_name), (1.0, 0.0, 0.0))
    return choose_estimator(noise_std, period, omega, REST_SPEED)[0]


class Timed:
    """Wraps a controller and keeps the wall time (s) of each call in :attr:`samples`."""

    def __init__(self, inner: Controller):
        self.inner = inner
        self.name = getattr(inner, "name", "controller")
        self.samples: list[float] = []

    def reset(self) -> None:
        self.inner.reset()
        self.samples = []

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        t0 = time.perf_counter()
        u = self.inner(t, obs)
        self.samples.append(time.perf_counter() - t0)
        return u

    @property
    def median_us(self) -> float:
        return float(np.median(self.samples) * 1e6) if self.samples else math.nan


def wrap_loop(ctrl: Controller, loop: Loop, task: Task, seed: int = 0, noise_std: float = NOISE_STD,
              smoothing: float = 0.3, estimator: Estimator | None = None,
              latency: int = 0) -> tuple[Controller, Timed]:
    """Put ``ctrl`` in its ``loop``; returns the outer controller and the :class:`Timed` layer.

    :attr:`Loop.IDEAL`: zero-order hold at the control period with exact measurements.
    :attr:`Loop.HARDWARE`: the base is velocity-controlled at the control period
    (:class:`~traydesign.controllers.base.VelocityCommandLoop`, clamped to the task's a/v
    limits) and the tray is measured with ``noise_std`` (m) position noise, its velocity by
    finite differences plus smoothing: ``estimator`` (e.g. :func:`hardware_estimator`), or an
    exponential smoothing of weight ``smoothing`` if ``None`` (:class:`Measured`, seeded);
    ``latency``: the tray measurement arrives that many control periods late (:class:`Delayed`).
    """
    if not isinstance(loop, Loop):
        raise ValueError(f"loop: expected a Loop ({', '.join(m.value for m in Loop)}), got {loop!r}")
    timed = Timed(ctrl)
    if loop is Loop.IDEAL:
        return Sampled(timed, task.control_period), timed
    meas = Measured(timed, noise_std=noise_std, smoothing=smoothing, seed=seed, estimator=estimator)
    if latency:
        meas = Delayed(meas, latency)
    return VelocityCommandLoop(meas, task.control_period, task.limits.a_max, task.limits.v_max), timed
