"""Uncertainty model of the robustness study: what the real robot may see, as declared distributions.

A model is a built-in one, by name (:data:`MODELS`: ``hardware``, the default, and
``design-point``), or a TOML file; every field is a table with ``dist`` and that distribution's
parameters, and fields a file leaves out keep the default model's (:data:`DEFAULT_TOML`)::

    preset = "paper"                                   # the nominal system (what the controllers believe)
    [com_offset]      dist = "disk",     radius = 0.05 # object base centre on the tray, body x/y, m
    [object_mass]     dist = "uniform",  low = 0.4, high = 0.6      # kg
    [latency_periods] dist = "integers", low = 0, high = 2          # control periods

Distributions: ``fixed`` (``value``), ``uniform`` (``low``, ``high``), ``normal`` (``mean``,
``sigma``, ``low``, ``high``: truncated there, by inverse CDF), ``integers`` (``low``,
``high``, both included; integer fields only, written without a decimal point), and for
``com_offset`` ``disk`` (``radius``: uniform over the disk) or ``fixed`` (``x``, ``y``).

Every field has a range, the model's own limits (:func:`field_range`): the mass, height and
friction of :data:`traydesign.limits.PARAM_RANGES`, a rope length ratio that keeps the true
length in the rope range, the base acceleration of :data:`traydesign.limits.ACCEL`, a tilt below
60 deg, directions within two turns either way, the object on the tray.  Each distribution's whole
support must lie inside its field's range, checked when the model is loaded (one-line
``ValueError`` naming the field), so that every sample is a system the simulator accepts.  A
normal's support is unbounded, so a normal must be truncated on both sides (``low`` and
``high`` inside the range; nothing is truncated silently), its ``mean`` must lie in the range and
its ``sigma`` be 0 or between 1e-9 and 1 times the range's width (a narrower one is a ``fixed``
value, a wider one a uniform).  Unknown keys, missing parameters and non-finite numbers are
refused the same way.  :func:`parse` with ``dt`` also checks that the time step resolves the
swing of the shortest-period system the model can draw.

Sampling (:meth:`Uncertainty.sample`) is a pure function of the sample's seed: field ``k``
draws from ``numpy.random.default_rng([seed, k])``, so a sample is reproducible alone, and
changing one field's distribution leaves the draws of the others as they were.

Every sampled quantity is unknown to the controllers: they are designed for the nominal
preset; the simulated system, the loop and the initial state get the sampled values
(:meth:`Uncertainty.apply`).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import limits, params
from .params import TraySystem

DEFAULT_TOML = """\
# traydesign robustness: the built-in uncertainty model "hardware", the default (SI units; angles in
# degrees): the paper's system as the real robot of Sec. VII sees it, with Table I's measured friction
preset = "paper"          # nominal system: what every controller is designed for

[com_offset]              # object base centre on the tray, body x/y (m): uniform over a disk
dist = "disk"
radius = 0.05

[object_mass]             # kg (nominal 0.5)
dist = "uniform"
low = 0.4
high = 0.6

[object_height]           # m (nominal 0.10)
dist = "uniform"
low = 0.08
high = 0.14

[mu]                      # object-tray friction: Table I's range (bottle hanging 0.19 .. cup static 0.34)
dist = "uniform"
low = 0.19
high = 0.34

[length_ratio]            # true rope length / the controllers' model length
dist = "uniform"
low = 0.8
high = 1.2

[noise_sigma]             # tray position noise, each world axis (m)
dist = "uniform"
low = 0.0005
high = 0.002

[latency_periods]         # tray measurement latency, control periods (25 Hz: 40 ms each)
dist = "integers"
low = 0
high = 2

[swing_angle_deg]         # initial tilt of the tray, at rest
dist = "uniform"
low = 0.0
high = 5.0

[swing_direction_deg]     # horizontal direction of that tilt's swing, from world x
dist = "uniform"
low = 0.0
high = 360.0

[a_max]                   # the base's true acceleration limit (m/s^2; the controllers plan with 1)
dist = "uniform"
low = 0.8
high = 1.2
"""

DESIGN_POINT_TOML = """\
# traydesign robustness: the built-in uncertainty model "design-point" (SI units; angles in degrees):
# the paper's Sec. VI simulation point, mu = 0.1 ("fairly slippery", below every friction Table I
# measured), where the hanging tray's margin at the planned a = 1 m/s^2 is small: under "hardware"
# no candidate lets the object slide, here they do, in different shares (the report's robustness
# section measures them), the object's offset from the centre driving the margin most.
preset = "paper"          # nominal system: Sec. VI-A's (0.2 m disk, 10 cm box, mu = 0.1, l = 0.3 m)

[mu]                      # object-tray friction: Sec. VI's mu = 0.1 (what the controllers believe) +-20 %,
dist = "uniform"          # the relative spread of the other physical fields: wide enough that friction
low = 0.08                # is one cause among several, narrow enough that the point stays Sec. VI's (a
high = 0.12               # narrower or a wider band separated the candidates as well in a probe)

# Every other field is the "hardware" model's: the same robot, loop and object.  Sec. VI's nominal
# values are at their centres (a 0.5 kg box, h = 10 cm, l = 0.3 m: length ratio 1) and Sec. VI
# centres the box, where a placed object is off by up to the model's 5 cm.  The base's acceleration
# limit stays 0.8 .. 1.2 m/s^2 about the planned 1 m/s^2: the margin depends on the acceleration the
# controllers command, not on the base's headroom above it (a wider limit barely moved the slides
# in a probe).
"""

#: the built-in models by name (``--uncertainty NAME``), each a TOML model (fields left out:
#: the default model's, as for a file)
MODELS: dict[str, str] = {"hardware": DEFAULT_TOML, "design-point": DESIGN_POINT_TOML}
#: what each built-in model stands for (help texts, the report)
ABOUT: dict[str, str] = {"hardware": "Table I's measured friction, the real robot of Sec. VII",
                         "design-point": "the paper's Sec. VI friction ('fairly slippery'), where the margins "
                                         "are small"}
#: the model used when none is given
DEFAULT_MODEL = "hardware"

#: field -> (range low, range high, integer?, unit, why the range); ``length_ratio``'s range is
#: that of the true length over the nominal one (:func:`field_range`); order = draw stream
FIELDS: dict[str, tuple[float, float, bool, str, str]] = {
    "com_offset": (0.0, math.inf, False, "m", "the object's base must stay on the tray"),
    "object_mass": (*limits.PARAM_RANGES["mass"][:2], False, "kg", limits.PARAM_RANGES["mass"][3]),
    "object_height": (*limits.PARAM_RANGES["size"][:2], False, "m", limits.PARAM_RANGES["size"][3]),
    "mu": (*limits.PARAM_RANGES["mu"][:2], False, "", "friction coefficients of real materials stay below ~2"),
    "length_ratio": (*limits.PARAM_RANGES["length"][:2], False, "",
                     "the true rope length must stay in " + limits.PARAM_RANGES["length"][3]),
    "noise_sigma": (0.0, 0.1, False, "m", "a position noise beyond 10 cm is no measurement"),
    "latency_periods": (0, 25, True, "periods", "1 s of latency at 25 Hz; the loop keeps a buffer of them"),
    "swing_angle_deg": (0.0, 60.0, False, "deg", "the small-swing models and the rope geometry hold below 60 deg"),
    "swing_direction_deg": (-720.0, 720.0, False, "deg", "a direction repeats every turn; two turns either "
                            "way write any range"),
    "a_max": (0.01, limits.ACCEL.value, False, "m/s^2", "1 % of the planned 1 m/s^2 up to " + limits.ACCEL.why),
}
SIGMA_MIN_REL = 1e-9  #: smallest normal sigma, relative to its field's range (a narrower one is fixed)
MAX_MAGNITUDE = 1e15  #: no parameter of any field is larger (the widest range is a few thousand)
PARAMETERS = {"fixed": ("value",), "uniform": ("low", "high"), "normal": ("mean", "sigma"),
              "integers": ("low", "high"), "disk": ("radius",)}
OPTIONAL = {"normal": ("low", "high")}
#: names of the sampled values (com_offset gives two)
SAMPLED = ("com_offset_x", "com_offset_y") + tuple(FIELDS)[1:]


def _num(field: str, key: str, v: Any, integer: bool = False) -> float | int:
    """A finite number (``integer``: an ``int``, not ``1.0``) of at most 1e15 in magnitude."""
    if integer and not (isinstance(v, int) and not isinstance(v, bool)):
        raise ValueError(f"uncertainty: {field}.{key} must be an integer (written without a decimal point), "
                         f"got {v!r}")
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (isinstance(v, int) or math.isfinite(v)):
        raise ValueError(f"uncertainty: {field}.{key} must be a finite number, got {v!r}")
    if abs(v) > MAX_MAGNITUDE:
        raise ValueError(f"uncertainty: {field}.{key} is beyond any field's range (above {MAX_MAGNITUDE:g} in "
                         f"magnitude)")
    return v if integer else float(v)


def field_range(name: str, nominal: TraySystem) -> tuple[float, float]:
    """The range ``[low, high]`` every value of field ``name`` must lie in, for the ``nominal`` system."""
    lo, hi = FIELDS[name][:2]
    if name == "length_ratio":
        return lo / nominal.length, hi / nominal.length
    return lo, hi


def _check_field(name: str, spec: Any, nominal: TraySystem) -> dict[str, Any]:
    """The validated distribution of one field (a plain dict, as written in the summary)."""
    if not isinstance(spec, dict):
        raise ValueError(f"uncertainty: {name} must be a table with dist = ..., got {spec!r}")
    _, _, integer, unit, why = FIELDS[name]
    dist = spec.get("dist")
    allowed = ("disk", "fixed") if name == "com_offset" else (("integers", "fixed") if integer else
                                                              ("fixed", "uniform", "normal"))
    if dist not in allowed:
        raise ValueError(f"uncertainty: {name}.dist must be one of {', '.join(allowed)}, got {dist!r}")
    need = ("x", "y") if (name == "com_offset" and dist == "fixed") else PARAMETERS[dist]
    known = set(need) | set(OPTIONAL.get(dist, ())) | {"dist"}
    extra = sorted(set(spec) - known)
    if extra:
        raise ValueError(f"uncertainty: {name}: unknown key {extra[0]!r} for dist {dist!r} "
                         f"(expected {', '.join(need + OPTIONAL.get(dist, ()))})")
    missing = [k for k in need if k not in spec]
    if missing:
        raise ValueError(f"uncertainty: {name}: dist {dist!r} needs {missing[0]!r}")
    out: dict[str, Any] = {"dist": dist}
    for k in spec:
        if k != "dist":
            out[k] = _num(name, k, spec[k], integer)
    if name == "com_offset":
        if dist == "disk" and out["radius"] < 0:
            raise ValueError(f"uncertainty: com_offset.radius must be non-negative, got {out['radius']}")
        return out  # the tray's rim bounds it (_check_on_tray)
    lo_f, hi_f = field_range(name, nominal)
    rng = f"[{lo_f:g}, {hi_f:g}]{' ' + unit if unit else ''}"
    if dist == "normal":
        width = hi_f - lo_f
        if not lo_f <= out["mean"] <= hi_f:
            raise ValueError(f"uncertainty: {name}.mean {out['mean']:g} is outside the field's range {rng} ({why})")
        sig = out["sigma"]
        if sig != 0 and not SIGMA_MIN_REL * width <= sig <= width:
            raise ValueError(f"uncertainty: {name}.sigma must be 0 or in [{SIGMA_MIN_REL * width:g}, {width:g}] "
                             f"(1e-9 to 1 times the width of the field's range {rng}), got {sig:g}")
        if sig > 0 and ("low" not in out or "high" not in out):
            side = "low" if "low" not in out else "high"
            raise ValueError(f"uncertainty: {name}: a normal is unbounded: give {side!r} (truncate it inside the "
                             f"field's range {rng})")
        if sig > 0 and not out["low"] < out["high"]:
            raise ValueError(f"uncertainty: {name}: a normal needs low < high, got [{out['low']:g}, "
                             f"{out['high']:g}] (for one value use dist = 'fixed')")
    lo, hi = support(out)
    if lo > hi:
        raise ValueError(f"uncertainty: {name}: low {lo:g} is above high {hi:g}")
    if lo < lo_f or hi > hi_f:
        raise ValueError(f"uncertainty: {name}: the distribution's support [{lo:g}, {hi:g}] leaves the field's "
                         f"range {rng} ({why})")
    return out


def support(d: dict[str, Any]) -> tuple[float, float]:
    """Smallest and largest value a scalar distribution can give."""
    if d["dist"] == "fixed":
        return d["value"], d["value"]
    if d["dist"] == "normal":
        if d["sigma"] == 0:
            return d["mean"], d["mean"]
        return d.get("low", -math.inf), d.get("high", math.inf)
    return d["low"], d["high"]


def _draw(d: dict[str, Any], rng: np.random.Generator):
    kind = d["dist"]
    if kind == "fixed":
        return d["value"]
    if kind == "uniform":
        return float(d["low"] + (d["high"] - d["low"]) * rng.random())
    if kind == "integers":
        return int(rng.integers(d["low"], d["high"], endpoint=True))
    if kind == "disk":
        rad, ang = d["radius"] * math.sqrt(rng.random()), 2 * math.pi * rng.random()
        return float(rad * math.cos(ang)), float(rad * math.sin(ang))
    # truncated normal by inverse CDF; scipy's truncnorm stays exact for a window far in a tail,
    # where the difference of two normal CDF values rounds to 0 (and the draw to +-inf)
    from scipy.stats import truncnorm

    if d["sigma"] == 0:
        return d["mean"]
    lo, hi = d.get("low", -math.inf), d.get("high", math.inf)
    x = float(d["mean"] + d["sigma"] * truncnorm.ppf(rng.random(), (lo - d["mean"]) / d["sigma"],
                                                     (hi - d["mean"]) / d["sigma"]))
    return min(max(x, lo), hi)  # the inverse CDF's rounding stays inside the window


@dataclass(frozen=True)
class Uncertainty:
    """A validated uncertainty model: the nominal ``preset`` and one distribution per field
    (``fields``: name -> plain dict, in :data:`FIELDS` order).  Build with :func:`parse`."""

    preset: str
    fields: tuple[tuple[str, tuple[tuple[str, Any], ...]], ...]

    def as_dict(self) -> dict[str, Any]:
        """The model as used (JSON-able; :func:`parse` of it gives the same model)."""
        return {"preset": self.preset, **{n: dict(d) for n, d in self.fields}}

    def nominal(self) -> TraySystem:
        return params.preset(self.preset)

    def sample(self, seed: int) -> dict[str, float | int]:
        """The sampled values (:data:`SAMPLED` names) of the sample with this ``seed``."""
        out: dict[str, float | int] = {}
        for k, (name, items) in enumerate(self.fields):
            d = dict(items)
            rng = np.random.default_rng([int(seed), k])
            if name == "com_offset":
                x, y = (d["x"], d["y"]) if d["dist"] == "fixed" else _draw(d, rng)
                out["com_offset_x"], out["com_offset_y"] = float(x), float(y)
            else:
                out[name] = _draw(d, rng)
        return out

    def apply(self, values: dict[str, float | int]) -> dict[str, Any]:
        """What a sample changes: ``system`` (the true TraySystem), ``rotvec`` (initial tilt,
        world frame, rad, or None), ``noise_std`` (m), ``latency`` (periods), ``a_max`` (m/s^2)."""
        nom = self.nominal()
        system = nom.with_(offset_x=values["com_offset_x"], offset_y=values["com_offset_y"],
                           mass=values["object_mass"], height=values["object_height"], mu=values["mu"],
                           length=nom.length * values["length_ratio"])
        tilt = math.radians(values["swing_angle_deg"])
        direc = math.radians(values["swing_direction_deg"])
        # a swing toward direction d is a tilt about the horizontal axis perpendicular to it
        rotvec = None if tilt == 0 else np.array([-math.sin(direc), math.cos(direc), 0.0]) * tilt
        return {"system": system, "rotvec": rotvec, "noise_std": float(values["noise_sigma"]),
                "latency": int(values["latency_periods"]), "a_max": float(values["a_max"])}


def parse(data: dict[str, Any], base: dict[str, Any] | None = None, dt: float | None = None) -> Uncertainty:
    """Validate a model dict (as read from TOML); fields left out come from ``base`` (default:
    the built-in model).  ``dt`` (s): the simulator step the samples will run at, checked to
    resolve the swing of every system the model can draw (:func:`check_step`)."""
    if not isinstance(data, dict):
        raise ValueError("uncertainty: expected a table of fields")
    unknown = sorted(set(data) - set(FIELDS) - {"preset"})
    if unknown:
        raise ValueError(f"uncertainty: unknown key {unknown[0]!r} (fields: preset, {', '.join(FIELDS)})")
    merged = dict(tomllib.loads(DEFAULT_TOML) if base is None else base)
    merged.update(data)
    name = merged.get("preset", "paper")
    if not isinstance(name, str):
        raise ValueError(f"uncertainty: preset must be a preset name, got {name!r}")
    try:
        nom = params.preset(name)
    except ValueError as exc:  # name the file's field, as every other error here does
        raise ValueError(f"uncertainty: {exc}") from None
    fields = tuple((f, tuple(_check_field(f, merged[f], nom).items())) for f in FIELDS)
    model = Uncertainty(name, fields)
    _check_on_tray(model, nom)
    if dt is not None:
        check_step(model, dt)
    return model


def extreme_systems(model: Uncertainty) -> list[TraySystem]:
    """The true systems at the corners of the support of object mass, height and rope length
    (object centred): where the swing periods are extreme."""
    fields = {n: dict(d) for n, d in model.fields}
    nom = model.nominal()
    out = []
    for m in sorted(set(support(fields["object_mass"]))):
        for h in sorted(set(support(fields["object_height"]))):
            for r in sorted(set(support(fields["length_ratio"]))):
                out.append(nom.with_(mass=m, height=h, length=nom.length * r, offset_x=0.0, offset_y=0.0))
    return out


def check_step(model: Uncertainty, dt: float) -> None:
    """``ValueError`` naming ``length_ratio`` unless a step of ``dt`` (s) resolves the swing of
    every corner system (:func:`extreme_systems`), as the simulator requires."""
    worst = min(extreme_systems(model), key=lambda s: s.swing_period())
    period = worst.swing_period()
    if dt > period / limits.STEPS_PER_SWING.value:
        raise ValueError(f"uncertainty: length_ratio: the model draws a {worst.length:.4g} m rope (object "
                         f"{worst.obj.mass:g} kg, {worst.obj.height:g} m tall) with a swing period of {period:.3g} s, "
                         f"which the study's {dt:g} s step cannot resolve (at most 1/{limits.STEPS_PER_SWING.value:g} "
                         f"of the period: {limits.STEPS_PER_SWING.why})")


def _check_on_tray(model: Uncertainty, nom: TraySystem) -> None:
    """The object's base must stay on the tray for every offset the model can draw."""
    d = dict(dict(model.fields)["com_offset"])
    r_off = d["radius"] if d["dist"] == "disk" else math.hypot(d["x"], d["y"])
    o = nom.obj
    half = math.hypot(o.size_x / 2, o.size_y / 2) if o.shape == "box" else o.radius
    if r_off + half > nom.tray.radius + 1e-12:
        raise ValueError(f"uncertainty: com_offset: an offset of {r_off:g} m puts the object's base "
                         f"{r_off + half:.4g} m from the tray centre, beyond tray.radius {nom.tray.radius:g} m")


def default() -> Uncertainty:
    """The default model (:data:`DEFAULT_MODEL`)."""
    return builtin(DEFAULT_MODEL)


def builtin(name: str, dt: float | None = None) -> Uncertainty:
    """The built-in model called ``name`` (:data:`MODELS`); ``ValueError`` naming the choices
    otherwise.  ``dt``: as in :func:`parse`."""
    if name not in MODELS:
        raise ValueError(f"uncertainty: unknown built-in model {name!r} (choose from {', '.join(MODELS)})")
    return parse(tomllib.loads(MODELS[name]), dt=dt)


def name_of(model: Uncertainty | dict[str, Any]) -> str | None:
    """The name of the built-in model equal to ``model`` (a model or its :meth:`~Uncertainty.as_dict`),
    or ``None`` for any other model."""
    d = model.as_dict() if isinstance(model, Uncertainty) else model
    return next((n for n in MODELS if builtin(n).as_dict() == d), None)


def load(source: str | Path | None, dt: float | None = None) -> Uncertainty:
    """The model ``source`` names: a built-in model's name (:data:`MODELS`), else the TOML file
    at that path (fields left out: the default model's); ``None``: the default model.  A file
    named like a built-in model is read as ``./NAME``.  ``ValueError`` (one line, starting
    ``uncertainty:``) for a name that is neither, an unreadable file or an invalid model.
    ``dt``: as in :func:`parse`."""
    if source is None:
        return builtin(DEFAULT_MODEL, dt)
    if isinstance(source, str) and source in MODELS:
        return builtin(source, dt)
    p = Path(source)
    try:
        missing = str(source).strip() != "" and not os.path.lexists(p)
    except (OSError, ValueError):  # a NUL byte or the like: read_text_file names what is wrong
        missing = False
    if missing:
        raise ValueError(f"uncertainty: {source!r} is neither a built-in model ({', '.join(MODELS)}) nor a file")
    data = params.parse_toml(params.read_text_file("uncertainty", p), f"uncertainty: {p}")
    return parse(data, dt=dt)
