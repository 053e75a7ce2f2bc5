"""Controllers: the protocol, open-loop inputs, and stabilizers (one module per design).

:func:`make_stabilizer` is the one registry of stabilizer names; :func:`paper_schedule` builds
the paper's nominal experiment (profile, wait, stabilizer); :func:`hardware_schedule` the
Sec. VII-A motion profiles on the velocity-controlled base at 25 Hz.
"""

from __future__ import annotations

import math

import numpy as np

from ..models import model_length
from ..params import TraySystem
from .base import EnergyPump, Hold, Schedule, Trapezoid, VelocityCommandLoop
from .lqr import LQRController, LQRDesign, design_lqr, make_lqr

STABILIZERS = ("none", "lqr", "lqr-noint")

#: Sec. VII-A base motion profiles: (accel m/s^2, t_acc s, t_cruise s); both end at rest at t = 4 s.
HARDWARE_PROFILES = {"slow": (0.5, 2.0, 0.0), "fast": (1.0, 1.0, 2.0)}
ROBOT_PERIOD = 0.04  #: the base accepts commands at 25 Hz


def make_stabilizer(name: str, system: TraySystem, a_max: float = 1.0, length: float | None = None,
                    length_model: str = "configured", **kwargs):
    """The stabilizer called ``name`` for ``system``; ``length`` overrides the model length."""
    if name not in STABILIZERS:
        raise ValueError(f"stabilize: unknown stabilizer {name!r} (choose from {', '.join(STABILIZERS)})")
    if name == "none":
        return Hold()
    ell = model_length(system, length_model) if length is None else length
    return make_lqr(ell, integral=(name == "lqr"), a_max=a_max, **kwargs)


def paper_schedule(system: TraySystem, accel: float = 1.0, stabilize: str = "lqr", t_acc: float = 2.0,
                   t_cruise: float = 2.0, wait: float = 2.0, **stab_kwargs):
    """Trapezoidal move along +x, then ``wait`` seconds, then the stabilizer.

    Returns ``(controller, target_world, t_stabilize)``: the schedule, the planned final pivot
    position (world, m) and the stabilizer's switch-on time (s).
    """
    profile = Trapezoid(accel, t_acc, t_cruise)
    t_stab = profile.duration + wait
    stab = make_stabilizer(stabilize, system, **stab_kwargs)
    target = np.array([profile.distance, 0.0, 0.0])
    return Schedule([(0.0, profile), (t_stab, stab)]), target, t_stab


def pump_schedule(accel: float = 0.5, t_push: float = 2.0):
    """The failure case of Sec. VI-C: ``accel`` along +x for ``t_push``, then eq. (11)."""
    return Schedule([(0.0, Trapezoid(accel, t_push, 0.0)), (t_push, EnergyPump(accel))])


def hardware_schedule(system: TraySystem, profile: str = "slow", stabilize: str = "lqr", wait: float = 1.0,
                      period: float = ROBOT_PERIOD, v_max: float = math.inf, **stab_kwargs):
    """A Sec. VII-A motion profile along +x on the velocity-controlled base.

    The profile, then (``wait`` s after the base stops) the stabilizer, run every ``period`` s
    (25 Hz) inside :class:`~traydesign.controllers.base.VelocityCommandLoop`: the acceleration
    is integrated into a velocity command that the base tracks.  Returns ``(controller,
    target_world, t_stabilize)`` as :func:`paper_schedule`.
    """
    if profile not in HARDWARE_PROFILES:
        raise ValueError(f"profile: unknown profile {profile!r} (choose from {', '.join(HARDWARE_PROFILES)})")
    accel, t_acc, t_cruise = HARDWARE_PROFILES[profile]
    prof = Trapezoid(accel, t_acc, t_cruise)
    t_stab = prof.duration + wait
    stab = make_stabilizer(stabilize, system, **stab_kwargs)
    loop = VelocityCommandLoop(Schedule([(0.0, prof), (t_stab, stab)]), period=period, v_max=v_max)
    return loop, np.array([prof.distance, 0.0, 0.0]), t_stab


__all__ = ["STABILIZERS", "HARDWARE_PROFILES", "ROBOT_PERIOD", "LQRController", "LQRDesign", "design_lqr",
           "make_lqr", "make_stabilizer", "paper_schedule", "pump_schedule", "hardware_schedule"]
