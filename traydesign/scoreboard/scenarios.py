"""The scoreboard's scenarios: what the true tray is, what the candidates believe, how the run
starts and in which loop (:data:`KINDS`), each at a task distance (``nominal-1m``).

* ``nominal``         the paper's tray and 10 cm box, ideal 25 Hz loop;
* ``offset-5cm``      the object 5 cm off the tray centre along x (unmodelled: the candidates
  believe the nominal system);
* ``length-20pct`` / ``length+20pct``  every model length of the candidates 20 % short / long;
* ``height-30cm``     a 0.30 m tall box (known to the candidates);
* ``disturbed-10deg`` the tray starts swinging: tilted 10 degrees about y, at rest (the loop
  measures that start: the planned moves plan from it);
* ``hardware``        the hardware-like loop (:attr:`~.loop.Loop.HARDWARE`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..models import hanging_rotation
from ..params import TraySystem
from ..planner.model import REST, TrayStart
from .candidates import ControllerModel, Task
from .loop import Loop


@dataclass(frozen=True)
class ScenarioKind:
    """A scenario without its distance: the true system is the base with ``changes``
    (:meth:`~traydesign.params.TraySystem.with_` fields and values); the candidates believe it
    if ``modelled`` (else the base), with every model length scaled by ``length_scale``; the
    tray starts tilted by ``tilt_deg`` (degrees, about world y) from its hanging rest; the
    candidates run in ``loop``."""

    name: str
    changes: tuple[tuple[str, float], ...] = ()
    modelled: bool = True
    length_scale: float = 1.0
    tilt_deg: float = 0.0
    loop: Loop = Loop.IDEAL


KINDS: tuple[ScenarioKind, ...] = (
    ScenarioKind("nominal"),
    ScenarioKind("offset-5cm", changes=(("offset_x", 0.05),), modelled=False),
    ScenarioKind("length-20pct", length_scale=0.8),
    ScenarioKind("length+20pct", length_scale=1.2),
    ScenarioKind("height-30cm", changes=(("height", 0.30),)),
    ScenarioKind("disturbed-10deg", tilt_deg=10.0),
    ScenarioKind("hardware", loop=Loop.HARDWARE),
)
KIND_NAMES = tuple(k.name for k in KINDS)


def scenario_kind(name: str) -> ScenarioKind:
    """The scenario kind called ``name`` (one of :data:`KIND_NAMES`); ``ValueError`` otherwise."""
    for k in KINDS:
        if k.name == name:
            return k
    raise ValueError(f"kinds: unknown scenario {name!r} (choose from {', '.join(KIND_NAMES)})")


def scenario_name(kind: str, distance: float) -> str:
    """``nominal-1m``: the kind's name and the distance (m)."""
    return f"{kind}-{distance:g}m"


@dataclass(frozen=True)
class Scenario:
    """One scenario: its ``kind``, the ``task``, the true ``system`` the run simulates, the
    candidates' belief ``model``, the initial tray rotation vector ``rotvec`` (rad, world frame;
    ``None``: level) and the simulated ``duration`` (s)."""

    kind: ScenarioKind
    task: Task
    system: TraySystem
    model: ControllerModel
    rotvec: np.ndarray | None
    duration: float

    @property
    def name(self) -> str:
        return scenario_name(self.kind.name, self.task.distance)

    @property
    def loop(self) -> Loop:
        return self.kind.loop


def calibrated_start(system: TraySystem, tilt_rotvec=None) -> tuple[np.ndarray | None, tuple[float, float]]:
    """Where a run on the true ``system`` starts and what a calibration at rest measured first:
    the initial tray rotation vector (rad; ``None`` if level) -- the hanging equilibrium (an
    object off the centre tilts the tray at rest), tilted further by ``tilt_rotvec`` (a
    disturbance, world frame) -- and the tray centre's horizontal offset from the pivot at that
    rest (m, world frame: the candidates' ``ControllerModel.tray_rest_xy``)."""
    rest = Rotation.from_matrix(hanging_rotation(system))
    start = rest if tilt_rotvec is None else Rotation.from_rotvec(np.asarray(tilt_rotvec, float)) * rest
    rotvec = start.as_rotvec()
    rest_xy = (rest.as_matrix() @ np.asarray(system.tray_body.c, float))[:2]
    clean = tuple(float(v) if abs(v) > 1e-12 else 0.0 for v in rest_xy)  # a centred object: exactly level
    return (rotvec if np.any(np.abs(rotvec) > 1e-15) else None), clean


def tray_rest_distance(system: TraySystem) -> float:
    """The tray centre's distance (m) from the pivot with the true ``system`` hanging at rest, as
    a calibration at rest measures it (the candidates' ``ControllerModel.tray_rest_distance``):
    the rope length plus half the tray's thickness, whatever the tilt an object off the centre
    gives the tray."""
    return float(np.linalg.norm(hanging_rotation(system) @ np.asarray(system.tray_body.c, float)))


def scenario(kind: ScenarioKind, task: Task, base: TraySystem, duration: float) -> Scenario:
    """``kind`` on the ``base`` system for ``task``, simulated for ``duration`` s: the run starts
    at the true tray's hanging rest tilted by the kind's disturbance; the candidates' model
    carries the rest as a calibration measured it (the tray centre's offset and distance from the
    pivot) and the disturbance as the loop measures it at the start (exactly: the scenarios' loops
    see the true state)."""
    true = base.with_(**dict(kind.changes))
    believed = true if kind.modelled else base
    tilt = math.radians(kind.tilt_deg)
    tilt_rotvec = None if tilt == 0 else np.array([0.0, tilt, 0.0])
    rotvec, rest_xy = calibrated_start(true, tilt_rotvec)
    start = REST if tilt_rotvec is None else TrayStart(tuple(tilt_rotvec))
    model = ControllerModel(believed, kind.length_scale, rest_xy, start, tray_rest_distance(true))
    return Scenario(kind, task, true, model, rotvec, duration)
