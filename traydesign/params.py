"""Physical parameters of the hanging tray and its object.

Frames and conventions
----------------------
Body frame: origin at the pivot (the point where the ropes meet, fixed to the end
effector), axes aligned with the world frame when the tray hangs at rest
(``C = 1``), z up.  The tray's top surface lies in the plane ``z = -length``.
World frame: z up, gravity ``g = [0, 0, -9.81]`` m/s^2.  All quantities SI.

The spatial mass matrix of a body about the pivot is (paper, Sec. III-A)::

    M = [[I,     h^x ],
         [-h^x,  m 1 ]],     h = m c,

with ``I`` the inertia about the pivot (parallel-axis theorem applied to the
inertia about the CoM).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import limits

GRAVITY = 9.81
G_WORLD = np.array([0.0, 0.0, -GRAVITY])  #: gravity, world frame, m/s^2


def skew(v) -> np.ndarray:
    """Skew-symmetric matrix ``v^x`` with ``v^x b = v x b``; ``v`` shape (3,)."""
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _check_finite(name: str, value) -> None:
    if isinstance(value, (bool, str)) or value is None:
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")


# --------------------------------------------------------------------------- bodies
@dataclass(frozen=True)
class RigidBody:
    """Inertial properties of one rigid body, in the body frame at the pivot.

    Attributes
    ----------
    mass : float
        kg.
    com_body : tuple of 3 floats
        Centre of mass in the body frame, m.
    inertia_com : tuple of 3x3 floats
        Inertia about the CoM, body axes, kg m^2.
    """

    mass: float
    com_body: tuple[float, float, float]
    inertia_com: tuple[tuple[float, ...], ...]

    @property
    def c(self) -> np.ndarray:
        """CoM, body frame, shape (3,), m."""
        return np.array(self.com_body, dtype=float)

    @property
    def h(self) -> np.ndarray:
        """First moment of mass ``m c``, body frame, shape (3,), kg m."""
        return self.mass * self.c

    @property
    def inertia_pivot(self) -> np.ndarray:
        """Inertia about the pivot (parallel-axis theorem), shape (3, 3), kg m^2."""
        c = self.c
        return np.array(self.inertia_com) + self.mass * (c @ c * np.eye(3) - np.outer(c, c))

    @property
    def spatial_mass_matrix(self) -> np.ndarray:
        """6x6 spatial mass matrix about the pivot, ``[[I, h^x], [-h^x, m 1]]``."""
        hx = skew(self.h)
        return np.block([[self.inertia_pivot, hx], [-hx, self.mass * np.eye(3)]])

    def __add__(self, other: "RigidBody") -> "RigidBody":
        """The combined body of two rigidly joined bodies (spatial mass matrices add)."""
        m = self.mass + other.mass
        c = (self.h + other.h) / m
        ic = self.inertia_pivot + other.inertia_pivot - m * (c @ c * np.eye(3) - np.outer(c, c))
        return RigidBody(m, tuple(c), tuple(map(tuple, ic)))


def box(mass: float, size: tuple[float, float, float], center_body) -> RigidBody:
    """Uniform box with side lengths ``size`` (x, y, z) and centre ``center_body``."""
    a, b, c = size
    diag = mass / 12.0 * np.array([b**2 + c**2, a**2 + c**2, a**2 + b**2])
    return RigidBody(mass, tuple(map(float, center_body)), tuple(map(tuple, np.diag(diag))))


def cylinder(mass: float, radius: float, height: float, center_body) -> RigidBody:
    """Uniform solid cylinder, axis along body z; a thin disk is a short cylinder."""
    ixx = mass * (3 * radius**2 + height**2) / 12.0
    izz = mass * radius**2 / 2.0
    return RigidBody(mass, tuple(map(float, center_body)), tuple(map(tuple, np.diag([ixx, ixx, izz]))))


def point_mass(mass: float, position_body) -> RigidBody:
    """A point mass at ``position_body``: zero inertia about its CoM."""
    return RigidBody(mass, tuple(map(float, position_body)), tuple(map(tuple, np.zeros((3, 3)))))


# --------------------------------------------------------------------------- system
@dataclass(frozen=True)
class Tray:
    """The tray: a uniform disk (a short cylinder). SI units."""

    radius: float = 0.20
    thickness: float = 0.001
    mass: float = 0.5


@dataclass(frozen=True)
class TrayObject:
    """The transported object, resting on the tray's top surface.

    ``shape`` is ``"box"`` (sides ``size_x`` x ``size_y`` x ``height``, 4 contacts at the
    base vertices) or ``"cylinder"`` (``radius`` x ``height``, ``n_contacts`` points evenly
    spaced on the base rim).  ``offset_x``/``offset_y`` place the base centre relative to the
    tray centre, body frame, m.
    """

    shape: str = "box"
    mass: float = 0.5
    height: float = 0.10
    size_x: float = 0.10
    size_y: float = 0.10
    radius: float = 0.05
    n_contacts: int = 4
    offset_x: float = 0.0
    offset_y: float = 0.0

    def __post_init__(self) -> None:
        # what the shape does not use stays at its default, so that equal objects compare equal
        # and a configuration file round-trips without keys that would be ignored
        for shape, keys in SHAPE_ONLY_KEYS.items():
            if shape != self.shape and isinstance(self.shape, str) and self.shape in SHAPE_ONLY_KEYS:
                for k in keys:
                    object.__setattr__(self, k, _OBJECT_DEFAULTS[k])


#: keys of ``[object]`` that only one shape uses
SHAPE_ONLY_KEYS = {"box": ("size_x", "size_y"), "cylinder": ("radius", "n_contacts")}
_OBJECT_DEFAULTS = {"size_x": 0.10, "size_y": 0.10, "radius": 0.05, "n_contacts": 4}


@dataclass(frozen=True)
class TraySystem:
    """Tray + object + ropes: everything the models and the simulator need.

    Attributes
    ----------
    name : str
        Label (the preset name for presets).
    tray, obj : Tray, TrayObject
    length : float
        Pendulum length: pivot down to the tray's top surface at rest, m.
    mu : float
        Object-tray friction coefficient.
    n_ropes : int
        Ropes, anchored evenly on the tray rim (top surface), meeting at the pivot.
    note : str
        Free text kept with the configuration (e.g. where a value was assumed).
    """

    name: str = "custom"
    tray: Tray = field(default_factory=Tray)
    obj: TrayObject = field(default_factory=TrayObject)
    length: float = 0.30
    mu: float = 0.1
    n_ropes: int = 4
    note: str = ""

    def __post_init__(self) -> None:
        validate(self)

    # -- bodies ---------------------------------------------------------------
    @property
    def tray_body(self) -> RigidBody:
        """The tray disk, centre ``thickness/2`` below the top surface."""
        t = self.tray
        return cylinder(t.mass, t.radius, t.thickness, (0.0, 0.0, -self.length - t.thickness / 2))

    @property
    def object_body(self) -> RigidBody:
        """The object, its base on the tray's top surface at the configured offset."""
        o = self.obj
        center = (o.offset_x, o.offset_y, -self.length + o.height / 2)
        if o.shape == "box":
            return box(o.mass, (o.size_x, o.size_y, o.height), center)
        return cylinder(o.mass, o.radius, o.height, center)

    @property
    def combined_body(self) -> RigidBody:
        return self.tray_body + self.object_body

    def point_mass_bodies(self) -> tuple[RigidBody, RigidBody]:
        """Tray and object as point masses at the centre of the tray's top surface."""
        p = (0.0, 0.0, -self.length)
        return point_mass(self.tray.mass, p), point_mass(self.obj.mass, p)

    # -- geometry -------------------------------------------------------------
    @property
    def contact_points_body(self) -> np.ndarray:
        """Object-tray contact points, body frame, shape (n_c, 3), m."""
        o = self.obj
        z = -self.length
        if o.shape == "box":
            hx, hy = o.size_x / 2, o.size_y / 2
            pts = [(sx * hx, sy * hy) for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))]
        else:
            ang = 2 * np.pi * np.arange(o.n_contacts) / o.n_contacts
            pts = list(zip(o.radius * np.cos(ang), o.radius * np.sin(ang)))
        return np.array([(x + o.offset_x, y + o.offset_y, z) for x, y in pts])

    @property
    def anchor_points_body(self) -> np.ndarray:
        """Rope anchors on the tray rim (top surface), body frame, shape (n_a, 3), m."""
        ang = 2 * np.pi * np.arange(self.n_ropes) / self.n_ropes + np.pi / self.n_ropes
        r = self.tray.radius
        return np.column_stack([r * np.cos(ang), r * np.sin(ang), np.full(self.n_ropes, -self.length)])

    @property
    def n_contacts(self) -> int:
        return len(self.contact_points_body)

    # -- derived summary --------------------------------------------------------
    def derived(self) -> dict[str, Any]:
        """Derived properties for display: masses, combined CoM, small-swing period."""
        comb = self.combined_body
        ell_c = float(np.linalg.norm(comb.c))
        # compound pendulum, small swing about x: omega_n^2 = m g l_c / I_xx(pivot)
        ixx = comb.inertia_pivot[0, 0]
        wn = math.sqrt(comb.mass * GRAVITY * ell_c / ixx)
        return {
            "name": self.name,
            "tray_mass_kg": self.tray.mass,
            "object_mass_kg": self.obj.mass,
            "combined_mass_kg": comb.mass,
            "combined_com_body_m": [float(x) for x in comb.c],
            "length_m": self.length,
            "length_to_combined_com_m": ell_c,
            "natural_frequency_rad_s": wn,
            "period_s": 2 * math.pi / wn,
            "simple_pendulum_period_s": 2 * math.pi * math.sqrt(self.length / GRAVITY),
            "mu": self.mu,
            "n_ropes": self.n_ropes,
            "n_contacts": self.n_contacts,
        }

    def swing_period(self) -> float:
        """The shortest small-swing period (s): of the compound pendulum and of the simple one of
        length ``l`` (the point-mass limit); what a time step has to resolve."""
        d = self.derived()
        return min(d["period_s"], d["simple_pendulum_period_s"])

    def with_(self, **changes) -> "TraySystem":
        """A copy with top-level or nested changes: ``height=...``, ``offset_x=...``, ``mu=...``.

        Keys of :class:`Tray` may be given as ``tray_<field>`` (``tray_mass=0.3``); keys of
        :class:`TrayObject` directly, or as ``obj_<field>``.
        """
        top, tray_kw, obj_kw = {}, {}, {}
        obj_fields = {f.name for f in fields(TrayObject)}
        tray_fields = {f.name for f in fields(Tray)}
        for key, val in changes.items():
            if key.startswith("tray_") and key[5:] in tray_fields:
                tray_kw[key[5:]] = val
            elif key.startswith("obj_") and key[4:] in obj_fields:
                obj_kw[key[4:]] = val
            elif key in {f.name for f in fields(TraySystem)}:
                top[key] = val
            elif key in obj_fields:
                obj_kw[key] = val
            else:
                raise ValueError(f"unknown parameter {key!r}")
        return replace(self, tray=replace(self.tray, **tray_kw), obj=replace(self.obj, **obj_kw), **top)


def validate(system: TraySystem) -> None:
    """Raise ``ValueError`` naming the first bad field of ``system``.

    Every number must lie in its range of :data:`traydesign.limits.PARAM_RANGES` (and the counts
    below :data:`~traydesign.limits.ROPES` / :data:`~traydesign.limits.CONTACTS`), so that a
    configuration that loads is one the models and the friction problem can handle.
    """
    t, o = system.tray, system.obj
    if not isinstance(system.name, str) or not isinstance(system.note, str):
        raise ValueError(f"{'name' if not isinstance(system.name, str) else 'note'} must be text")
    for name, val, kind in (("length", system.length, "length"), ("tray.radius", t.radius, "size"),
                            ("tray.thickness", t.thickness, "size"), ("tray.mass", t.mass, "mass"),
                            ("object.mass", o.mass, "mass"), ("object.height", o.height, "size")):
        limits.check_param(name, val, kind)
    limits.check_param("mu", system.mu, "mu", positive=False)
    for name, val in (("object.offset_x", o.offset_x), ("object.offset_y", o.offset_y)):
        _check_finite(name, val)
    if o.shape not in ("box", "cylinder"):
        raise ValueError(f"object.shape must be 'box' or 'cylinder', got {o.shape!r}")
    if o.shape == "box":
        limits.check_param("object.size_x", o.size_x, "size")
        limits.check_param("object.size_y", o.size_y, "size")
        corners = np.array([[sx * o.size_x / 2 + o.offset_x, sy * o.size_y / 2 + o.offset_y]
                            for sx in (-1, 1) for sy in (-1, 1)])
        reach = float(np.max(np.linalg.norm(corners, axis=1)))
    else:
        limits.check_param("object.radius", o.radius, "size")
        _check_count("object.n_contacts", o.n_contacts, limits.CONTACTS)
        reach = math.hypot(o.offset_x, o.offset_y) + o.radius
    if reach > t.radius:
        raise ValueError(f"object.offset: the object's base reaches {reach:.4f} m from the tray centre, "
                         f"beyond tray.radius {t.radius} m")
    _check_count("n_ropes", system.n_ropes, limits.ROPES)


def _check_count(name: str, value, limit: limits.Limit) -> None:
    """An integer field: an ``int`` (not ``3.0``: every use indexes or sizes arrays with it) in
    ``[3, limit]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= 3 (written without a decimal point), got {value!r}")
    limits.check_count(name, int(value), limit, minimum=3)


# --------------------------------------------------------------------------- presets
# Table I of the paper: measured friction per (object, tray type).
FRICTION_TABLE = {"cup": {"static": 0.34, "hanging": 0.26}, "bottle": {"static": 0.22, "hanging": 0.19}}

_HARDWARE_NOTE = ("Sec. VII object; the paper gives no base diameter or tray geometry: assumed a {d:.0f} cm "
                  "base diameter, 8 contacts on its rim, and the Sec. VI tray (0.20 m disk, 0.5 kg, l = 0.30 m).")


def _presets() -> dict[str, TraySystem]:
    paper = TraySystem(name="paper", note="Sec. VI-A simulations: 0.2 m disk, 10 cm box, mu = 0.1, l = 0.3 m")
    cup = TraySystem(name="cup", obj=TrayObject(shape="cylinder", mass=0.239, height=0.08, radius=0.04,
                                                n_contacts=8),
                     mu=FRICTION_TABLE["cup"]["hanging"], note=_HARDWARE_NOTE.format(d=8))
    bottle = TraySystem(name="bottle", obj=TrayObject(shape="cylinder", mass=0.514, height=0.19, radius=0.035,
                                                      n_contacts=8),
                        mu=FRICTION_TABLE["bottle"]["hanging"], note=_HARDWARE_NOTE.format(d=7))
    return {s.name: s for s in (paper, cup, bottle)}


PRESETS = _presets()


def preset(name: str, tray: str = "hanging") -> TraySystem:
    """A named configuration; ``tray`` picks Table I's friction for the hardware presets."""
    if name not in PRESETS:
        raise ValueError(f"preset: unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    if tray not in ("hanging", "static"):
        raise ValueError(f"tray must be 'hanging' or 'static', got {tray!r}")
    system = PRESETS[name]
    if name in FRICTION_TABLE:
        system = replace(system, mu=FRICTION_TABLE[name][tray])
    return system


# --------------------------------------------------------------------------- TOML
def check_table(name: str, raw: Any, known) -> dict:
    """``raw`` if it is a table (a dict) whose keys are all in ``known``; else the one-line
    ``ValueError`` that names the table (``name: must be a table``) or the key
    (``name.key: unknown key``).  Every input file's tables go through it."""
    if not isinstance(raw, dict):
        raise ValueError(f"{name}: must be a table")
    for key in raw:
        if key not in known:
            raise ValueError(f"{name}.{key}: unknown key")
    return raw


def to_dict(system: TraySystem) -> dict[str, Any]:
    d = asdict(system)
    d["object"] = d.pop("obj")
    return d


def from_dict(data: dict[str, Any], strict: bool = False) -> TraySystem:
    """Build a system from a nested mapping (as in the TOML file); unknown keys are errors.

    ``strict`` (a file a user wrote): keys of ``[object]`` that the shape does not use
    (:data:`SHAPE_ONLY_KEYS`) are errors too, since they would be silently ignored.
    """
    data = dict(data)
    sections = {"tray": Tray, "object": TrayObject}
    kwargs: dict[str, Any] = {}
    for sec, cls in sections.items():
        raw = check_table(sec, data.pop(sec, {}), {f.name for f in fields(cls)})
        if sec == "object" and strict:  # a key of the other shape would be silently ignored
            shape = raw.get("shape", TrayObject.shape)
            for other, keys in SHAPE_ONLY_KEYS.items():
                bad = [k for k in keys if k in raw]
                if bad and other != shape and isinstance(shape, str) and shape in SHAPE_ONLY_KEYS:
                    raise ValueError(f"object.{bad[0]}: only a {other} has {bad[0]} (this object is a {shape})")
        kwargs["obj" if sec == "object" else sec] = cls(**raw)
    top = {f.name for f in fields(TraySystem)} - {"tray", "obj"}
    for key in data:
        if key not in top:
            raise ValueError(f"{key}: unknown key")
    return TraySystem(**data, **kwargs)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    return repr(v)


def dumps_toml(system: TraySystem) -> str:
    """TOML text of ``system``; ``loads_toml(dumps_toml(s)) == s``."""
    d = to_dict(system)
    for shape, keys in SHAPE_ONLY_KEYS.items():  # what the object's shape does not use
        if shape != system.obj.shape:
            for k in keys:
                d["object"].pop(k)
    lines = [f"{k} = {_toml_value(v)}" for k, v in d.items() if not isinstance(v, dict)]
    for sec in ("tray", "object"):
        lines += ["", f"[{sec}]"] + [f"{k} = {_toml_value(v)}" for k, v in d[sec].items()]
    return "\n".join(lines) + "\n"


def _parse(kind: str, loads: Callable[[str], Any], decode_error: type[Exception],
           describe: Callable[[Any], str], text: str, source: str) -> Any:
    """``loads(text)`` with every way it can fail as one ``ValueError`` naming ``source``."""
    try:
        return loads(text)
    except decode_error as exc:
        raise ValueError(f"{source}: malformed {kind}: {describe(exc)}") from None
    except RecursionError:  # the parsers recurse once per level: a few hundred brackets exhaust the stack
        raise ValueError(f"{source}: malformed {kind}: nested too deeply") from None
    except ValueError as exc:  # e.g. an integer of more than 4,300 digits
        raise ValueError(f"{source}: malformed {kind}: {str(exc).split(':')[0]}") from None


def parse_toml(text: str, source: str) -> dict[str, Any]:
    """The table of TOML ``text``; ``ValueError`` naming ``source`` if it is malformed, nested
    too deeply for the parser or holds an integer too long to convert."""
    return _parse("TOML", tomllib.loads, tomllib.TOMLDecodeError, lambda e: str(e).splitlines()[0], text, source)


def parse_json(text: str, source: str) -> Any:
    """The value of JSON ``text``; ``ValueError`` naming ``source`` if it is malformed, nested too
    deeply for the parser or holds an integer too long to convert (as :func:`parse_toml`)."""
    import json

    return _parse("JSON", json.loads, json.JSONDecodeError, lambda e: f"{e.msg} at line {e.lineno}", text, source)


def loads_toml(text: str, source: str = "config") -> TraySystem:
    """A system from TOML text; ``source`` names it in errors."""
    return from_dict(parse_toml(text, source), strict=True)


#: largest configuration file read (a real one is a few hundred bytes)
MAX_CONFIG_BYTES = 1 << 20


def read_text_file(name: str, path: str | Path, max_bytes: int = MAX_CONFIG_BYTES) -> str:
    """The UTF-8 text of the input file ``path`` (:func:`traydesign.io.read_regular`: a regular
    file of at most ``max_bytes``); ``ValueError`` naming ``name`` and the file if the path is
    empty, missing, not a regular file, unreadable, too large or not UTF-8."""
    from .io import read_regular

    raw = read_regular(name, path, max_bytes, "far above any real input of this kind")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"{name}: {str(path)!r} is not UTF-8 text (byte {exc.start})") from None


def load(path: str | Path) -> TraySystem:
    """Load a system from a TOML file; ``ValueError`` naming the file if missing, unreadable or invalid."""
    text = read_text_file("config", path)
    try:
        return loads_toml(text, "config")
    except ValueError as exc:
        raise ValueError(f"config: {str(path)!r}: {exc}".replace(": config: ", ": ")) from None


def save(system: TraySystem, path: str | Path) -> None:
    """Write ``system`` as TOML (to a temporary file, then renamed)."""
    from .io import atomic_write_text

    atomic_write_text(Path(path), dumps_toml(system))
