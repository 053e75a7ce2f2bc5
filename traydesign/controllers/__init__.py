"""Controllers: the protocol, open-loop inputs, and stabilizers (one module per design).

:func:`make_stabilizer` is the one registry of stabilizer names; :func:`paper_schedule` builds
the paper's nominal experiment (profile, wait, stabilizer).
"""

from __future__ import annotations

import numpy as np

from ..models import model_length
from ..params import TraySystem
from .base import EnergyPump, Hold, Schedule, Trapezoid
from .lqr import make_lqr

STABILIZERS = ("none", "lqr", "lqr-noint")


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
