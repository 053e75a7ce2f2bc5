"""Plan files and state files, read back as bounded, checked input.

A plan file holds a plan's input sequence and metadata as JSON (written by
:meth:`traydesign.planner.transport.FastestPlan.save`).  A state file holds the tray's state a
plan starts from (:class:`~traydesign.planner.model.TrayStart`), as JSON::

    {"tilt_rotvec_rad": [0.0, 0.1745, 0.0], "omega_body_radps": [0.0, 0.0, 0.0]}

``tilt_rotvec_rad``: the turn about the pivot from the hanging rest (rotation vector, rad, world
frame); ``omega_body_radps``: the tray's angular velocity (rad/s, tray frame); either may be left
out (zero).  A plan file carries its start in the same form under ``start``.

Frames: ``direction`` is a horizontal unit vector in the world frame; ``accel_mps2`` the pivot
acceleration along it (m/s^2) on intervals of ``interval_s`` s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..params import TraySystem, from_dict
from .model import REST, TrayKind, TrayStart
from .request import MAX_ACCEL, MAX_DISTANCE, MAX_NODES, MAX_PERIOD, MAX_PLAN_S

PLAN_FORMAT = "traydesign-plan"  #: the ``format`` field of a plan file


class PivotInput:
    """What a plan's input is (a mixin of the plan classes): ``accel`` (n,) the pivot acceleration
    along the unit ``direction`` (world xy, m/s^2), constant on intervals of ``interval`` s."""

    accel: np.ndarray
    interval: float
    direction: tuple[float, float]

    @property
    def T(self) -> float:
        """Duration of the move (s)."""
        return len(self.accel) * self.interval

    @property
    def u_world(self) -> np.ndarray:
        """(n, 3) pivot acceleration, world frame, m/s^2."""
        return np.outer(self.accel, [*self.direction, 0.0])


@dataclass(frozen=True)
class SavedPlan(PivotInput):
    """A plan read back from :meth:`~traydesign.planner.transport.FastestPlan.save`: what a replay needs."""

    system: TraySystem
    tray: TrayKind
    direction: tuple[float, float]
    distance: float
    accel: np.ndarray
    interval: float
    meta: dict
    start: TrayStart = REST


#: largest state file read (a few numbers)
MAX_STATE_BYTES = 1 << 16
START_FIELDS = ("tilt_rotvec_rad", "omega_body_radps")  #: the fields of a start state, in files


def start_from_dict(data, source: str = "start") -> TrayStart:
    """The :class:`~traydesign.planner.model.TrayStart` of a state table (the fields of
    :data:`START_FIELDS`, each a list of 3 JSON numbers; a missing one is zero); ``ValueError``
    naming ``source`` and the field."""
    if not isinstance(data, dict):
        raise ValueError(f"{source}: must be a table of {', '.join(START_FIELDS)}")
    for key in data:
        if key not in START_FIELDS:
            raise ValueError(f"{source}: {key}: unknown key (known: {', '.join(START_FIELDS)})")
    vals = []
    for key in START_FIELDS:
        raw = data.get(key, [0.0, 0.0, 0.0])
        if not isinstance(raw, list) or len(raw) != 3:
            raise ValueError(f"{source}: {key}: must be a list of 3 numbers")
        vals.append(tuple(_number(source, f"{key}[{i}]", v) for i, v in enumerate(raw)))
    try:
        return TrayStart(*vals)
    except ValueError as exc:
        raise ValueError(f"{source}: {exc}") from None


def load_start(path: str | Path) -> TrayStart:
    """Read a state file (see the module doc): a regular UTF-8 file of at most
    :data:`MAX_STATE_BYTES`; ``ValueError`` naming the file and what is wrong."""
    from ..params import parse_json, read_text_file

    data = parse_json(read_text_file("state", path, MAX_STATE_BYTES), f"state: {path}")
    return start_from_dict(data, f"state: {path}")


#: largest plan file read (a 400-interval plan with its checks and system is ~40 KiB)
MAX_PLAN_BYTES = 1 << 20
#: m and m/s: how far a plan file's input may leave the pivot from its ``distance_m`` and from rest
PLAN_END_TOL = 1e-4


def _number(source, key: str, val) -> float:
    """``val`` as a float if it is a finite JSON number; else ``ValueError`` naming ``source``
    (e.g. ``plan: FILE``) and ``key``."""
    try:
        ok = not isinstance(val, bool) and isinstance(val, (int, float)) and math.isfinite(val)
    except OverflowError:  # an integer beyond any float
        ok = False
    if not ok:
        raise ValueError(f"{source}: {key} must be a finite number, got {json.dumps(val)[:40]}")
    return float(val)


def load_plan(path: str | Path) -> SavedPlan:
    """Read a plan file (``ValueError`` naming the file and what is wrong).

    The file must be a regular UTF-8 file of at most :data:`MAX_PLAN_BYTES`
    (:func:`traydesign.params.read_text_file`); every field has its JSON type (numbers are
    numbers, not strings or booleans), the input is within the planner's limits, and it is a
    rest-to-rest move: integrated over its intervals it stops the pivot and moves it by
    ``distance_m`` (both within :data:`PLAN_END_TOL`)."""
    from ..params import parse_json, read_text_file

    data = parse_json(read_text_file("plan", path, MAX_PLAN_BYTES), f"plan: {path}")
    if not isinstance(data, dict) or data.get("format") != PLAN_FORMAT:
        raise ValueError(f"plan: {path} is not a traydesign plan file")
    for key in ("accel_mps2", "interval_s", "system_params", "tray", "direction", "distance_m"):
        if key not in data:
            raise ValueError(f"plan: {path}: missing field {key}")
    raw, direction = data["accel_mps2"], data["direction"]
    if not isinstance(raw, list) or not raw:
        raise ValueError(f"plan: {path}: accel_mps2 must be a non-empty list of numbers")
    if len(raw) > MAX_NODES:
        raise ValueError(f"plan: {path}: accel_mps2 has {len(raw)} intervals, more than {MAX_NODES}")
    accel = np.array([_number(f"plan: {path}", f"accel_mps2[{i}]", a) for i, a in enumerate(raw)])
    interval = _number(f"plan: {path}", "interval_s", data["interval_s"])
    distance = _number(f"plan: {path}", "distance_m", data["distance_m"])
    if not isinstance(direction, list) or len(direction) != 2:
        raise ValueError(f"plan: {path}: direction must be a list of 2 numbers (a horizontal unit vector)")
    direction = tuple(_number(f"plan: {path}", f"direction[{i}]", v) for i, v in enumerate(direction))
    tray = data["tray"]
    names = [k.value for k in TrayKind]
    if not isinstance(tray, str) or tray not in names:
        raise ValueError(f"plan: {path}: tray must be one of {', '.join(names)}, got {json.dumps(tray)[:40]}")
    if not isinstance(data["system_params"], dict):
        raise ValueError(f"plan: {path}: system_params must be a table of the system's parameters")
    try:
        system = from_dict(data["system_params"])
    except (TypeError, ValueError) as exc:
        raise ValueError(f"plan: {path}: system_params: {str(exc).splitlines()[0]}") from None
    # bounded like a planned move, so a doctored file cannot ask for an endless replay
    if not 0 < interval <= MAX_PERIOD:
        raise ValueError(f"plan: {path}: interval_s must be in (0, {MAX_PERIOD:g}] s, got {interval!r}")
    if np.max(np.abs(accel)) > MAX_ACCEL or len(accel) * interval > MAX_PLAN_S:
        raise ValueError(f"plan: {path} has an input sequence beyond the limits (at most {MAX_NODES} intervals, "
                         f"|a| <= {MAX_ACCEL:g} m/s^2, {MAX_PLAN_S:g} s)")
    if not abs(math.hypot(*direction) - 1.0) < 1e-6:
        raise ValueError(f"plan: {path} has a bad direction {list(direction)} (expected a horizontal unit vector)")
    if not 0 < distance <= MAX_DISTANCE:
        raise ValueError(f"plan: {path} has a bad distance_m {distance!r} (expected (0, {MAX_DISTANCE:g}] m)")
    p_end, v_end = pivot_end(accel, interval)
    if abs(v_end) > PLAN_END_TOL:
        raise ValueError(f"plan: {path}: accel_mps2 does not return the pivot to rest (final speed {v_end:+.3g} m/s)")
    if abs(p_end - distance) > PLAN_END_TOL:
        raise ValueError(f"plan: {path}: accel_mps2 moves the pivot {p_end:.6g} m, not distance_m = {distance:g} m")
    start = REST if "start" not in data else start_from_dict(data["start"], f"plan: {path}: start")
    if tray == TrayKind.STATIC.value and not start.at_rest:
        raise ValueError(f"plan: {path}: start: a static tray does not swing; its plan starts at rest")
    return SavedPlan(system, TrayKind(tray), (direction[0], direction[1]), distance, accel, interval, data, start)


def pivot_end(accel: np.ndarray, interval: float) -> tuple[float, float]:
    """Position (m) and speed (m/s) along the move after the piecewise-constant input ``accel``
    (m/s^2) on intervals of ``interval`` s, from rest (exact for this input)."""
    a = np.asarray(accel, float)
    v = np.concatenate([[0.0], np.cumsum(a) * interval])
    return float(np.sum(v[:-1] * interval + 0.5 * a * interval ** 2)), float(v[-1])
