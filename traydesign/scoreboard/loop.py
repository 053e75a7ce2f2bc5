"""The loop a candidate runs in: an ideal 25 Hz zero-order hold, or the hardware-like loop
(noisy differentiated tray measurement and a velocity-controlled base), where the linear MPC
runs its near-rest schedule for the loop's noise (:func:`loop_mpc_options`); :class:`Timed`
records the compute time of every controller call."""

from __future__ import annotations

import math
import time
from enum import Enum
from functools import lru_cache

import numpy as np

from ..controllers.base import Controller, Observation, Sampled, VelocityCommandLoop
from ..controllers.measurement import Delayed, Estimator, Measured, choose_estimator
from ..controllers.mpc import QUIET_WEIGHTS, REST_SPEED, blend_amplitudes
from ..controllers.shaping import swing_period
from ..params import GRAVITY
from .candidates import Candidate, ControllerModel, StabilizerKind, Task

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


def near_rest_schedule(estimator: Estimator, noise_std: float, period: float, model: ControllerModel) -> dict:
    """The linear MPC's near-rest schedule for a loop that measures the tray with ``noise_std`` (m,
    each axis) through ``estimator`` at ``period`` (s): the MPC options ``quiet_q_diag`` =
    :data:`~traydesign.controllers.mpc.QUIET_WEIGHTS`, ``blend`` (rad) =
    :func:`~traydesign.controllers.mpc.blend_amplitudes` of the believed tray (its centre's distance
    from the pivot) at ``swing_omega`` = ``sqrt(g / length)`` (rad/s) of the believed length, the
    frequency the MPC's blend then measures the swing amplitude with.  Below ``blend[0]`` the MPC
    acts with the input ten times dearer, so the noise a settled tray is measured with is not fed
    back at full gain.  ``ValueError`` unless ``noise_std`` is positive and finite."""
    if isinstance(noise_std, bool) or not isinstance(noise_std, (int, float)) or not 0 < noise_std < math.inf:
        raise ValueError(f"noise_std must be a positive number (m), got {noise_std!r}")
    tray_distance = float(np.linalg.norm(model.system.tray_body.c))
    omega = math.sqrt(GRAVITY / model.length)
    return {"quiet_q_diag": QUIET_WEIGHTS, "swing_omega": omega,
            "blend": blend_amplitudes(estimator, float(noise_std), period, tray_distance, omega)}


def loop_mpc_options(candidate: Candidate, loop: Loop, estimator: Estimator | None, noise_std: float, period: float,
                     model: ControllerModel) -> dict:
    """The MPC options ``candidate``'s stabilizer takes from the ``loop`` it runs in: in the
    hardware loop the linear MPC's :func:`near_rest_schedule` for the loop's ``estimator`` and
    ``noise_std``, on the candidate's belief under ``model`` (:meth:`~.candidates.Candidate.belief`);
    nothing in the ideal loop (exact measurements), without an estimator or for any other
    stabilizer."""
    stab = candidate.stabilizer
    if loop is not Loop.HARDWARE or estimator is None or stab is None or stab.kind is not StabilizerKind.MPC:
        return {}
    return near_rest_schedule(estimator, noise_std, period, candidate.belief(model))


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
