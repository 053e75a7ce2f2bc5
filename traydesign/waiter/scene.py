"""The waiter's scene: room, base, camera, servoing and serving parameters, and the people.

A scene is a TOML file; every key has a default (:data:`DEFAULT_SCENE_TOML` is the built-in
scene, the paper's demo of Sec. VII-B: two seated people, the second raising a hand while the
robot retreats from the first).  Tables and keys (SI units, world frame z up; yaw about z, rad)::

    duration = 50.0                  # s, simulated time of the demo
    [room]    size = [6.0, 5.0]      # x, y extent from the origin, m (home and people lie inside)
    [base]    home = [x, y, yaw]; pivot_offset = [x, y] (base frame, m; the end effector the tray
              hangs from); pivot_height (m above the floor); max_accel (m/s^2, on the planar
              velocity vector); max_angular_accel (rad/s^2); max_omega (rad/s); period (s, the
              base's 25 Hz; a whole number of the demo's 0.01 s simulator steps)
    [camera]  fx, fy, cx, cy (px, 640 x 480 image); offset = [x, y, z] (camera centre relative to
              the pivot, base frame, m; looks along the base's heading, optical axis level);
              depth_noise_std (m); min_pixels (smallest instance mask kept); min_hand_pixels
    [servo]   v_bar (m/s), k_omega (rad/s), serve_distance (m, median mask depth that starts
              SERVE), target_rule ("center": nearest the image centre), track_gate
    [serve]   wait (s in SERVE before RETREAT), hand_down_delay (s after arrival at which the
              served person lowers a hand)
    [retreat] speed (m/s), k_heading (1/s), position_tol (m), yaw_tol (rad)
    [[person]] id, position = [x, y], posture = "seated" | "standing",
              hand_up = [[t_start, t_end], ...] (s), lowers_hand = true (lowers it once served),
              facing (yaw, rad; default towards the base's home)

Unknown keys and bad values raise a one-line ``ValueError`` naming the field
(``person[1].hand_up: ...``).  Limits, checked when the scene is loaded, before any work: a
scene file of at most :data:`MAX_SCENE_BYTES` (1 MiB, a regular file), :data:`MAX_PEOPLE` people
with :data:`MAX_INTERVALS` hand-up intervals each, and for every numeric key a lower and an upper
bound with its reason (:data:`BOUNDS`: :data:`MAX_DURATION` s, a room of :data:`MAX_ROOM` m a
side, a focal length of 50 to 5,000 px, a base acceleration of 0.01 to 10 m/s^2, ...); integer
keys take integers only.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from ..params import check_table, parse_toml, read_text_file

#: limits that bound the work before it starts
MAX_PEOPLE = 16
MAX_INTERVALS = 64
MAX_DURATION = 1800.0  #: s
MAX_ROOM = 100.0  #: m
MAX_SCENE_BYTES = 1024 ** 2  #: the largest scene file read
IMAGE_WIDTH, IMAGE_HEIGHT = 640, 480  #: px, the camera's image (fixed: the RGB-D stream's size)
POSTURES = ("seated", "standing")
TARGET_RULES = ("center",)


@dataclass(frozen=True)
class Room:
    size: tuple[float, float] = (6.0, 5.0)


@dataclass(frozen=True)
class BaseConfig:
    home: tuple[float, float, float] = (0.8, 2.5, 0.0)
    pivot_offset: tuple[float, float] = (0.5, 0.0)
    pivot_height: float = 1.1
    max_accel: float = 1.0
    max_angular_accel: float = 1.0
    max_omega: float = 0.5
    period: float = 0.04


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole intrinsics of the 640 x 480 image (HFOV 2 atan(320 / 380) = 80 deg) and mounting."""

    fx: float = 380.0
    fy: float = 380.0
    cx: float = 319.5
    cy: float = 239.5
    offset: tuple[float, float, float] = (0.05, 0.0, 0.1)
    depth_noise_std: float = 0.005
    min_pixels: int = 200
    min_hand_pixels: int = 20
    width: int = IMAGE_WIDTH
    height: int = IMAGE_HEIGHT


@dataclass(frozen=True)
class ServoConfig:
    v_bar: float = 0.3
    k_omega: float = 0.5
    serve_distance: float = 0.8
    target_rule: str = "center"
    track_gate: float = 0.3


@dataclass(frozen=True)
class ServeConfig:
    wait: float = 6.0
    hand_down_delay: float = 1.0


@dataclass(frozen=True)
class RetreatConfig:
    speed: float = 0.3
    k_heading: float = 1.0
    position_tol: float = 0.05
    yaw_tol: float = 0.05


@dataclass(frozen=True)
class Person:
    id: str
    position: tuple[float, float]
    posture: str = "seated"
    hand_up: tuple[tuple[float, float], ...] = ()
    lowers_hand: bool = True
    facing: float | None = None

    def hand_is_up(self, t: float, lowered: tuple[float, ...] | list[float] = ()) -> bool:
        """Whether the hand is up at ``t`` (s); ``lowered``: times it was lowered after a serve
        (each ends the interval that holds it)."""
        for a, b in self.hand_up:
            if a <= t < b:
                return not any(a <= lo <= t for lo in lowered)
        return False

    def interval_start(self, t: float) -> float | None:
        """Start of the hand-up interval holding ``t``, or None."""
        for a, b in self.hand_up:
            if a <= t < b:
                return a
        return None


@dataclass(frozen=True)
class Scene:
    people: tuple[Person, ...]
    duration: float = 50.0
    room: Room = field(default_factory=Room)
    base: BaseConfig = field(default_factory=BaseConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    servo: ServoConfig = field(default_factory=ServoConfig)
    serve: ServeConfig = field(default_factory=ServeConfig)
    retreat: RetreatConfig = field(default_factory=RetreatConfig)


DEFAULT_SCENE_TOML = """\
# The paper's demo (Sec. VII-B): two seated people; the second raises a hand while the robot
# retreats from the first, and is followed from there.
duration = 50.0

[room]
size = [6.0, 5.0]

[base]
home = [0.8, 2.5, 0.0]

[[person]]
id = "guest-1"
position = [4.2, 1.8]
posture = "seated"
hand_up = [[2.0, 60.0]]

[[person]]
id = "guest-2"
position = [4.3, 3.3]
posture = "seated"
hand_up = [[18.0, 80.0]]
"""


# --- validation ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Bound:
    """The range ``[lo, hi]`` of a numeric scene key (``lo_open``: ``lo`` itself excluded) and why."""

    lo: float
    hi: float
    why: str
    lo_open: bool = False


TURNS = 2  #: angles (yaw, facing) within this many turns either way
MAX_HAND_TIME = 10 * MAX_DURATION  #: s, latest hand-up time
#: every numeric key of every table: its bounds and the reason for them (checked when a scene is loaded)
BOUNDS: dict[str, Bound] = {
    "duration": Bound(0.0, MAX_DURATION, "a demo of at most 30 min (180,000 simulator steps)", lo_open=True),
    "room.size": Bound(1.0, MAX_ROOM, "a room the base fits in, at most 100 m a side"),
    "base.home.xy": Bound(0.0, MAX_ROOM, "inside the room"),
    "angle": Bound(-TURNS * 2 * math.pi, TURNS * 2 * math.pi, "an angle (rad); two turns either way write any"),
    "base.pivot_offset": Bound(-2.0, 2.0, "the end effector within an arm's reach (2 m) of the base centre"),
    "base.pivot_height": Bound(0.1, 5.0, "the tray hangs between the floor and a 5 m ceiling"),
    "base.max_accel": Bound(0.01, 10.0, "a mobile base: from 1 cm/s^2 (slower never arrives) to about 1 g"),
    "base.max_angular_accel": Bound(0.01, 20.0, "from 0.01 rad/s^2 (slower never turns) to 20 rad/s^2"),
    "base.max_omega": Bound(0.01, 10.0, "from 0.01 rad/s (slower never turns) to 10 rad/s (about 1.6 turns/s)"),
    "base.period": Bound(0.01, 1.0, "from one 0.01 s simulator step to 1 s (a loop that slow cannot serve)"),
    "camera.fx": Bound(50.0, 5000.0, "a horizontal field of view from 7 to 162 deg on the 640 px image"),
    "camera.fy": Bound(50.0, 5000.0, "a vertical field of view from 5.5 to 157 deg on the 480 px image"),
    "camera.cx": Bound(0.0, IMAGE_WIDTH - 1.0, "the principal point lies on the 640 px image"),
    "camera.cy": Bound(0.0, IMAGE_HEIGHT - 1.0, "the principal point lies on the 480 px image"),
    "camera.offset": Bound(-1.0, 1.0, "the camera mounted within 1 m of the pivot"),
    "camera.depth_noise_std": Bound(0.0, 1.0, "a depth noise beyond 1 m is no measurement"),
    "camera.min_pixels": Bound(1, IMAGE_WIDTH * IMAGE_HEIGHT, "at most the whole 640 x 480 image"),
    "camera.min_hand_pixels": Bound(1, IMAGE_WIDTH * IMAGE_HEIGHT, "at most the whole 640 x 480 image"),
    "servo.v_bar": Bound(0.01, 2.0, "from 1 cm/s (slower never arrives) to 2 m/s, beyond a serving robot"),
    "servo.k_omega": Bound(0.01, 10.0, "the yaw rate at the image edge, from 0.01 to 10 rad/s"),
    "servo.serve_distance": Bound(0.1, 10.0, "the depth camera's range: 0.1 to 10 m"),
    "servo.track_gate": Bound(0.01, 2.0, "a jump of the target's normalised image offset (-1..1) between "
                              "frames, from 0.01 to the whole image"),
    "serve.wait": Bound(0.0, MAX_DURATION, "at most the longest demo", lo_open=True),
    "serve.hand_down_delay": Bound(0.0, MAX_DURATION, "at most the longest demo"),
    "retreat.speed": Bound(0.01, 2.0, "from 1 cm/s (slower never returns) to 2 m/s"),
    "retreat.k_heading": Bound(0.01, 20.0, "a heading gain from 0.01 to 20 1/s (beyond it one base period "
                               "overshoots)"),
    "retreat.position_tol": Bound(1e-3, 1.0, "from 1 mm to 1 m"),
    "retreat.yaw_tol": Bound(1e-3, math.pi, "from 1 mrad to half a turn"),
    "person.position": Bound(0.0, MAX_ROOM, "inside the room"),
    "person.hand_up": Bound(0.0, MAX_HAND_TIME, "times from the start to ten times the longest demo"),
}


def _num(name: str, v: Any, bound: str | None = None) -> float:
    """A finite number within ``BOUNDS[bound]`` (default: the key ``name`` itself)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (isinstance(v, int) or math.isfinite(v)):
        raise ValueError(f"{name}: must be a finite number, got {v!r}")
    b = BOUNDS[name if bound is None else bound]
    if v < b.lo or (b.lo_open and v == b.lo) or v > b.hi:
        lo = "(" if b.lo_open else "["
        got = f"{v:g}" if isinstance(v, float) else _short(v)
        raise ValueError(f"{name}: must be in {lo}{b.lo:g}, {b.hi:g}] ({b.why}), got {got}")
    return float(v)


def _vec(name: str, v: Any, n: int, bound: str | None = None) -> tuple[float, ...]:
    if not isinstance(v, list) or len(v) != n:
        raise ValueError(f"{name}: must be a list of {n} numbers, got {_short(v)}")
    return tuple(_num(f"{name}[{i}]", x, bound or name) for i, x in enumerate(v))


def _short(v: Any) -> str:
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def _int(name: str, v: Any) -> int:
    b = BOUNDS[name]
    if isinstance(v, bool) or not isinstance(v, int) or not b.lo <= v <= b.hi:
        raise ValueError(f"{name}: must be an integer in [{b.lo:g}, {b.hi:g}] ({b.why}), got {_short(v)}")
    return v


def _home(name: str, v: Any) -> tuple[float, float, float]:
    """``[x, y, yaw]``: a position in the room (m) and an angle (rad)."""
    if not isinstance(v, list) or len(v) != 3:
        raise ValueError(f"{name}: must be a list of 3 numbers, got {_short(v)}")
    return (*_vec(name, v[:2], 2, "base.home.xy"), _num(f"{name}[2]", v[2], "angle"))


#: per table: key -> parser(name, value)
_SCHEMA = {
    "room": {"size": lambda n, v: _vec(n, v, 2)},
    "base": {"home": _home, "pivot_offset": lambda n, v: _vec(n, v, 2), "pivot_height": _num, "max_accel": _num,
             "max_angular_accel": _num, "max_omega": _num, "period": _num},
    "camera": {"fx": _num, "fy": _num, "cx": _num, "cy": _num, "offset": lambda n, v: _vec(n, v, 3),
               "depth_noise_std": _num, "min_pixels": _int, "min_hand_pixels": _int},
    "servo": {"v_bar": _num, "k_omega": _num, "serve_distance": _num,
              "target_rule": lambda n, v: _choice(n, v, TARGET_RULES), "track_gate": _num},
    "serve": {"wait": _num, "hand_down_delay": _num},
    "retreat": {"speed": _num, "k_heading": _num, "position_tol": _num, "yaw_tol": _num},
}
_CLASSES = {"room": Room, "base": BaseConfig, "camera": CameraConfig, "servo": ServoConfig,
            "serve": ServeConfig, "retreat": RetreatConfig}


def _choice(name: str, v: Any, choices) -> str:
    if v not in choices:
        raise ValueError(f"{name}: must be one of {', '.join(choices)}, got {_short(v)}")
    return v


def _person(i: int, d: Any, seen: set) -> Person:
    n = f"person[{i}]"
    check_table(n, d, {f.name for f in fields(Person)})
    for k in ("id", "position"):
        if k not in d:
            raise ValueError(f"{n}.{k}: missing")
    pid = d["id"]
    if not isinstance(pid, str) or not pid.strip() or len(pid) > 64:
        raise ValueError(f"{n}.id: must be a non-empty string of at most 64 characters, got {_short(pid)}")
    if pid in seen:
        raise ValueError(f"{n}.id: duplicate id {pid!r}")
    seen.add(pid)
    pos = _vec(f"{n}.position", d["position"], 2, "person.position")
    posture = _choice(f"{n}.posture", d.get("posture", "seated"), POSTURES)
    raw = d.get("hand_up", [])
    if not isinstance(raw, list) or len(raw) > MAX_INTERVALS:
        raise ValueError(f"{n}.hand_up: must be a list of at most {MAX_INTERVALS} [t_start, t_end] pairs")
    iv = []
    for j, pair in enumerate(raw):
        a, b = _vec(f"{n}.hand_up[{j}]", pair, 2, "person.hand_up")
        if not 0 <= a < b:
            raise ValueError(f"{n}.hand_up[{j}]: need 0 <= t_start < t_end, got [{a:g}, {b:g}]")
        if iv and a < iv[-1][1]:
            raise ValueError(f"{n}.hand_up[{j}]: intervals must be sorted and not overlap")
        iv.append((a, b))
    lowers = d.get("lowers_hand", True)
    if not isinstance(lowers, bool):
        raise ValueError(f"{n}.lowers_hand: must be true or false, got {_short(lowers)}")
    facing = d.get("facing")
    facing = None if facing is None else _num(f"{n}.facing", facing, "angle")
    return Person(pid, pos, posture, tuple(iv), lowers, facing)


def from_dict(data: dict) -> Scene:
    """A :class:`Scene` from a nested mapping (as in the TOML file); ``ValueError`` on bad input."""
    if not isinstance(data, dict):
        raise ValueError("scene: must be a table")
    kwargs: dict[str, Any] = {}
    for key, val in data.items():
        if key == "duration":
            kwargs["duration"] = _num("duration", val)
        elif key == "person":
            if not isinstance(val, list) or len(val) > MAX_PEOPLE:
                raise ValueError(f"person: must be an array of at most {MAX_PEOPLE} [[person]] tables")
            seen: set = set()
            kwargs["people"] = tuple(_person(i, d, seen) for i, d in enumerate(val))
        elif key in _SCHEMA:
            sub = {k: _SCHEMA[key][k](f"{key}.{k}", v) for k, v in check_table(key, val, _SCHEMA[key]).items()}
            kwargs[key] = _CLASSES[key](**sub)
        else:
            raise ValueError(f"{key}: unknown key")
    kwargs.setdefault("people", ())
    scene = Scene(**kwargs)
    _check_geometry(scene)
    return scene


def _check_geometry(scene: Scene) -> None:
    w, h = scene.room.size
    x, y, _ = scene.base.home
    if not (0 <= x <= w and 0 <= y <= h):
        raise ValueError(f"base.home: ({x:g}, {y:g}) is outside the room [0, {w:g}] x [0, {h:g}]")
    for i, p in enumerate(scene.people):
        px, py = p.position
        if not (0 <= px <= w and 0 <= py <= h):
            raise ValueError(f"person[{i}].position: ({px:g}, {py:g}) is outside the room [0, {w:g}] x [0, {h:g}]")
        if math.hypot(px - x, py - y) < scene.servo.serve_distance + 0.5:
            raise ValueError(f"person[{i}].position: closer than serve_distance + 0.5 m to base.home")


def loads(text: str) -> Scene:
    return from_dict(parse_toml(text, "scene"))


def load(path: str | Path) -> Scene:
    """The scene in the TOML file ``path``; ``ValueError`` naming ``scene`` (and the field) if it
    is missing, not a regular file, too large or invalid."""
    text = read_text_file("scene", path, MAX_SCENE_BYTES)
    try:
        return loads(text)
    except ValueError as exc:
        msg = str(exc)
        raise ValueError(msg if msg.startswith("scene: ") else f"scene: {msg}") from None


def default_scene() -> Scene:
    return loads(DEFAULT_SCENE_TOML)


def with_duration(scene: Scene, duration: float | None) -> Scene:
    return scene if duration is None else replace(scene, duration=_num("duration", duration))


def to_dict(scene: Scene) -> dict:
    """The scene as a JSON-able mapping (the study's configuration)."""
    from dataclasses import asdict

    d = asdict(scene)
    d["person"] = [dict(p, hand_up=[list(x) for x in p["hand_up"]]) for p in d.pop("people")]
    for p in d["person"]:
        if p["facing"] is None:
            del p["facing"]
    d["camera"].pop("width"), d["camera"].pop("height")
    return json.loads(json.dumps(d))  # tuples -> lists, as TOML gives them
