"""The paper's claims as the report shows them: plain wording, units in every cell, and for each
claim that does not hold one sentence of why, computed from the same study summary.

The studies define each claim and its rule (``summary["claims"]``: ``claim``, ``paper``,
``measured``, ``holds``); this module only presents them:

* :func:`statement` splits a claim's text into what the paper says and how it is measured, in the
  report's typography (μ, γ, σ, m/s², ≥; variant names as words);
* :func:`unit_of` reads the unit of the measured value from the claim's own text, and
  :func:`value_cell` prints a paper or measured value with it (lengths in mm);
* :func:`why_not` explains a claim that does not hold from the measured data of its study.
"""

from __future__ import annotations

import re
from typing import Any, Callable, Mapping

from .numbers import fmt

#: paper section of each study with claims, in the paper's order
SECTION_OF = {"param-variation": "VI-A", "swing-attenuation": "VI-B", "integral-term": "VI-B",
              "pump-failure": "VI-C", "hardware-profiles": "VII-A", "hardware-slip": "VII-A",
              "liquid-handling": "VII-A"}
#: the studies whose claims make the paper verdict (Sec. VI and VII)
PAPER_CLAIM_STUDIES = tuple(SECTION_OF)
#: the paper's Sec. VI studies in the order the report shows them (each its own section)
SEC_VI_STUDIES = ("swing-attenuation", "param-variation", "integral-term", "pump-failure")
#: the paper's studies on the rigid-body simulator: Sec. VI, then the Sec. VII-A motion profiles
PAPER_STUDIES = SEC_VI_STUDIES + ("hardware-profiles",)
#: the Sec. VII-A studies on the second engine (in the Sec. VII-A section, after the motion profiles)
ENGINE_PAPER_STUDIES = ("hardware-slip", "liquid-handling")

#: largest slosh-pendulum angle (deg) at which the report quotes the linear slosh model's wall rise and
#: spill as results (:mod:`traydesign.slosh`: "a fair model for pendulum angles up to a few tens of
#: degrees"); beyond it a value is flagged as outside the model's validity
SLOSH_VALID_DEG = 30.0

_WORDS = (("hanging_lqr", "hanging tray + LQR"), ("point_mass", "point-mass tray"), ("m/s^2", "m/s²"),
          ("mu|g|", "μ|g|"), (">=", "≥"), ("<=", "≤"), ("sigma_match", "σ_match"), ("tau^2", "τ²"))
_GREEK = ((r"\bmu\b", "μ"), (r"\bgamma\b", "γ"), (r"\bsigma\b", "σ"), (r"\bdeg\b", "°"))
_UNITS = {"m", "s", "N", "m/s^2", "m/s", "ml", "mm", "cm", "deg"}
#: shown unit and scale of each unit the claims measure in (lengths in mm throughout)
_SHOWN = {"m": ("mm", 1e3), "m/s^2": ("m/s²", 1.0), "deg": ("°", 1.0)}


def collect_claims(summaries: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The paper claims of the studies in ``summaries`` (name -> summary), in the paper's order.

    The studies are the one place where a claim and its rule are defined: each paper study puts
    ``{"claim", "paper", "measured", "holds"}`` rows in ``summary["claims"]``; the report only
    gathers them and names the study.
    """
    return [{"study": name, **{k: c.get(k) for k in ("claim", "paper", "measured", "holds")}}
            for name in PAPER_CLAIM_STUDIES if name in summaries for c in summaries[name].get("claims") or []]


def pretty(text: str) -> str:
    """The report's typography for a study's plain-ASCII text."""
    for a, b in _WORDS:
        text = text.replace(a, b)
    for pat, b in _GREEK:
        text = re.sub(pat, b, text)
    return text


def _split(text: str) -> tuple[str, str]:
    """``(statement, last parenthetical)`` of a claim's text."""
    m = re.search(r"\s*\(([^()]*(?:\([^()]*\)[^()]*)*)\)\s*$", text)
    return (text[:m.start()], m.group(1)) if m else (text, "")


def statement(text: str) -> tuple[str, str]:
    """``(what the paper says, how it is measured)`` in the report's typography."""
    head, how = _split(text)
    return pretty(head), pretty(how)


def unit_of(text: str) -> str | None:
    """The unit of a claim's measured value, as its text states it (``None``: a ratio or a count)."""
    _, how = _split(text)
    parts = [p.strip() for p in how.split(";")[0].split(",")]
    for p in parts:
        if p in _UNITS:
            return p
    first = parts[0] if parts else ""
    if first.startswith("measured:") and not re.search(r"\d", first):
        last = first.split()[-1]
        if last in _UNITS:
            return last
    return None


def _num_cell(x: float, unit: str | None) -> str:
    shown, scale = _SHOWN.get(unit or "", (unit or "", 1.0))
    return fmt(scale * x, 4, shown)


def value_cell(v: Any, unit: str | None) -> str:
    """A paper or measured value with its unit: numbers scaled to the shown unit, comparisons
    (``> 0``, ``<= 0.003``) with theirs, lists and words as text; ``None`` as '–'."""
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, float)):
        return _num_cell(float(v), unit)
    if isinstance(v, list):
        return ", ".join(value_cell(x, unit) for x in v) if v else "none"
    text = str(v)
    m = re.fullmatch(r"\s*(>=|<=|>|<|=)?\s*(-?\d+(?:\.\d+)?(?:e-?\d+)?)\s*", text)
    if m:
        op = pretty(m.group(1) or "")
        return (op + " " if op else "") + _num_cell(float(m.group(2)), unit)
    # a list the study wrote as text ("['5.0'] / ['5.0']"): its items, with the unit
    text = re.sub(r"\[([^\]]*)\]", lambda mm: ", ".join(x.strip(" '\"") for x in mm.group(1).split(",")
                                                         if x.strip(" '\"")) or "none", text)
    if re.fullmatch(r"[\d.,/ none-]+", text):
        return re.sub(r"-?\d+(?:\.\d+)?", lambda mm: _num_cell(float(mm.group(0)), unit), text)
    return pretty(text)


# --------------------------------------------------------------------------- why a claim does not hold
def _f(x: float, unit: str = "", digits: int = 3) -> str:
    return fmt(x, digits, unit)


def _grid(block: Mapping[str, Any]) -> list[tuple[float, Mapping[str, Any]]]:
    return sorted(((float(k), v) for k, v in block.items()), key=lambda kv: kv[0])


def _why_height(s: Mapping[str, Any], claim: str) -> str | None:
    var = "hanging_lqr" if "hanging_lqr" in claim or "LQR" in claim else "hanging"
    grid = _grid(s.get("height") or {})
    for (h0, r0), (h1, r1) in zip(grid, grid[1:]):
        a, b = r0.get(var), r1.get(var)
        if a is None or b is None or b < a:
            continue
        txt = (f"From h = {_f(h0, 'm')} to {_f(h1, 'm')} the margin rises ({_f(a, 'N', 4)} → {_f(b, 'N', 4)})")
        n0, n1 = r0.get("hanging"), r1.get("hanging")
        if var != "hanging" and None not in (n0, n1) and a < n0 and abs(b - n1) < 1e-9:
            txt += (f": at h = {_f(h0, 'm')} the smallest margin comes while the LQR damps the swing "
                    f"({_f(n0 - a, 'N', 3)} below the unstabilized run), from h = {_f(h1, 'm')} on it comes during "
                    "the move, before the LQR acts, where both runs are identical")
            hang = [r.get("hanging") for _, r in grid]
            if None not in hang and all(y < x for x, y in zip(hang, hang[1:])):
                txt += "; that minimum of the move decreases with h at every step"
        return txt + "."
    return None


def _why_lqr_effect(s: Mapping[str, Any], claim: str) -> str | None:
    best = None
    for sweep, sym, unit in (("accel", "a", "m/s²"), ("height", "h", "m"), ("length", "l", "m")):
        for x, row in _grid(s.get(sweep) or {}):
            none, lqr = row.get("hanging"), row.get("hanging_lqr")
            if none is None or lqr is None or none <= 0:
                continue
            rel = abs(lqr - none) / none
            if best is None or rel > best[0]:
                best = (rel, sym, x, unit, none, lqr)
    if best is None:
        return None
    rel, sym, x, unit, none, lqr = best
    eff = s.get("lqr_effect") or {}
    txt = (f"The largest relative change, {_f(100 * rel, '%', 2)}, is at {sym} = {_f(x, unit)}, where the "
           f"unstabilized margin is only {_f(none, 'N')} (with the LQR {_f(lqr, 'N')}): a small absolute change "
           "near zero is a large fraction of it")
    if eff.get("max_abs_change") is not None:
        txt += f"; in absolute terms the LQR changes s_min by at most {_f(eff['max_abs_change'], 'N')}"
    return txt + "."


def _why_raw_margin(s: Mapping[str, Any], claim: str) -> str | None:
    smin, mu, rest = s.get("s_min") or {}, s.get("mu") or {}, s.get("s_rest") or {}
    pairs = sorted({k.rsplit("_", 1)[0] for k in smin})
    lower = [p for p in pairs if f"{p}_hanging" in smin and f"{p}_static" in smin
             and smin[f"{p}_hanging"] < smin[f"{p}_static"]]
    if not lower:
        return None
    p = lower[0]
    obj = p.split("_", 1)[-1]
    return (f"In {len(lower)} of {len(pairs)} profile-object pairs the hanging tray's margin is the lower one because "
            f"Table I gives it less friction (the {obj}: μ = {_f(mu.get(p + '_hanging'))} on the hanging tray, "
            f"{_f(mu.get(p + '_static'))} on the static one), so it starts lower at rest "
            f"({_f(rest.get(p + '_hanging'), 'N')} vs {_f(rest.get(p + '_static'), 'N')}); relative to each tray's "
            "at-rest margin the hanging tray keeps more in every pair (next row).")


def _slip_cases(s: Mapping[str, Any], tray: str) -> list[tuple[str, Mapping[str, Any]]]:
    return [(f"{p} profile, {o}", trays[tray]) for p, objs in (s.get("results") or {}).items()
            for o, trays in objs.items() if tray in trays]


def _why_static_slip(s: Mapping[str, Any], claim: str) -> str | None:
    cases, sig = _slip_cases(s, "static"), s.get("sigmas") or []
    if not cases or not sig:
        return None
    worst_ideal = min(c.get("ideal_slip_m") or 0.0 for _, c in cases)
    need = s.get("static_min_m", 0.02)
    first = next((x for i, x in enumerate(sig) if all(c["slip_max_m"][i] > need for _, c in cases)), None)
    txt = (f"On the ideal base the static tray moves the object by at most {_f(1e3 * worst_ideal, 'mm')} in its "
           "least-moving case: the profiles stay below the static tray's friction limit, so an object on an ideal, "
           "vibration-free base does not slide; the paper's > 20 mm needs base vibration")
    txt += (f", which the sweep reproduces in every static case from σ = {_f(first, 'm/s²')} on." if first is not None
            else ", and no swept vibration level moves every static case beyond it.")
    return txt


def _why_hanging_vibration(s: Mapping[str, Any], claim: str) -> str | None:
    cases, sig = _slip_cases(s, "hanging"), s.get("sigmas") or []
    lim = s.get("hanging_max_m", 0.003)
    for i, x in enumerate(sig):
        over = [(n, c["slip_max_m"][i]) for n, c in cases if c["slip_max_m"][i] > lim]
        if over:
            n, v = max(over, key=lambda nv: nv[1])
            return (f"From σ = {_f(x, 'm/s²')} the vibration moves the object on the hanging tray beyond "
                    f"{_f(1e3 * lim, 'mm')} ({n}: {_f(1e3 * v, 'mm')}): the ropes filter the base's shaking, but not "
                    "without limit.")
    return None


def _why_sigma_match(s: Mapping[str, Any], claim: str) -> str | None:
    stat, hang, sig = _slip_cases(s, "static"), dict(_slip_cases(s, "hanging")), s.get("sigmas") or []
    need, lim = s.get("static_min_m", 0.02), s.get("hanging_max_m", 0.003)
    i = next((i for i in range(len(sig)) if stat and all(c["slip_max_m"][i] > need for _, c in stat)), None)
    if i is None:
        return "No swept vibration level moves every static case beyond 20 mm."
    n, v = max(((n, c["slip_max_m"][i]) for n, c in hang.items()), key=lambda nv: nv[1])
    if v <= lim:
        return None
    by = s.get("sigma_match_by_combo") or {}
    none = [k.replace("_", " profile, ") for k, x in by.items() if x is None]
    return (f"At σ = {_f(sig[i], 'm/s²')}, the smallest level at which every static case exceeds "
            f"{_f(1e3 * need, 'mm')}, the hanging tray already moves the object by {_f(1e3 * v, 'mm')} ({n})"
            + (f"; per combination a matching level exists except for {', '.join(none)}" if none else "") + ".")


def _why_spill(s: Mapping[str, Any], claim: str) -> str | None:
    fast = ((s.get("profiles") or {}).get("fast") or {}).get("static")
    if not fast:
        return None
    txt = (f"On the fast profile the liquid rises {_f(1e3 * fast['peak_height_m'], 'mm')} at the cup wall on the "
           f"static tray, {_f(100 * fast['peak_height_m'] / fast['freeboard_m'], '%', 2)} of the "
           f"{_f(1e3 * fast['freeboard_m'], 'mm')} freeboard, so nothing spills from an ideal base")
    for key, sym, what in (("sweep", "a", "at a profile acceleration of"), ("vibration", "σ", "with base vibration of")):
        cases = sorted((float(x), v["static"]) for x, v in (s.get(key) or {}).items() if "static" in v)
        first = next(((x, v) for x, v in cases if (v.get("spilled_ml") or 0) > 0), None)
        if first is None:
            continue
        x, v = first
        txt += f"; the static tray first spills {what} {sym} = {_f(x, 'm/s²')} ({_f(v['spilled_ml'], 'ml')}"
        if outside_slosh_validity(v):
            txt += (f" at a slosh angle of {_f(v['theta_max_deg'], '°')}, beyond the linear model's validity of "
                    f"about {_f(SLOSH_VALID_DEG, '°')}: a rough bound")
        txt += ")"
    return txt + "."


def holds_text(h: Any) -> str:
    """A claim's or check's verdict as a table cell."""
    return "n/a" if h is None else ("yes ✓" if h else "NO ✗")


def outside_slosh_validity(case: Mapping[str, Any]) -> bool:
    """Whether a slosh result (``theta_max_deg``, deg) lies beyond :data:`SLOSH_VALID_DEG`."""
    return (case.get("theta_max_deg") or 0.0) > SLOSH_VALID_DEG


#: (study, pattern on the claim text) -> the function that explains it
WHY: tuple[tuple[str, str, Callable[[Mapping[str, Any], str], str | None]], ...] = (
    ("param-variation", r"margin decreases as h increases", _why_height),
    ("param-variation", r"swing attenuation changes the margin", _why_lqr_effect),
    ("hardware-profiles", r"above static, Table I friction", _why_raw_margin),
    ("hardware-slip", r"static tray: > ?20 mm", _why_static_slip),
    ("hardware-slip", r"hanging tray stays <= ?3 mm at every swept vibration", _why_hanging_vibration),
    ("hardware-slip", r"vibration level reproduces both", _why_sigma_match),
    ("liquid-handling", r"spilled from the cup on the static tray", _why_spill),
)


def why_not(study: str, claim: Mapping[str, Any], summary: Mapping[str, Any]) -> str:
    """One sentence of why a claim does not hold, from its study's ``summary``; for a claim no
    explainer knows, the measured value against the paper's."""
    text = claim.get("claim") or ""
    for name, pat, fn in WHY:
        if name == study and re.search(pat, text):
            try:
                got = fn(summary, text)
            except (KeyError, TypeError, ValueError, IndexError, ZeroDivisionError):
                got = None
            if got:
                return got
    unit = unit_of(text)
    return (f"Measured {value_cell(claim.get('measured'), unit)} where the paper has "
            f"{value_cell(claim.get('paper'), unit)}.")
