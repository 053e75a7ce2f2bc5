"""Report sections of the studies on the second engine (MuJoCo cross-check, object error with
the base-vibration sweep, liquid slosh); each ``fn(doc, result)`` adds its blocks to the report
under the heading the report gives it (a section adds no heading of its own).

The paper's claims of the object-error and liquid studies are in the report's claims table; the
cross-check's own checks (not claims of the paper) are listed in its section, in the same
wording and units (:mod:`traydesign.report.claims`).  Lengths are shown in mm throughout."""

from __future__ import annotations

import re
from typing import Any, Mapping, Sequence

from . import claims as CL
from . import figures_mujoco as FM
from .cache import CachedResult
from .document import Doc, data_link
from .figures import LABELS
from .numbers import fmt, fmt_fixed
from .render import Para, Table

#: what a wall rise or spill beyond the linear slosh model's validity shows instead of its value
OUTSIDE_MODEL = "outside the model"


def _mm(x_m: Any, digits: int = 3) -> str:
    """A length given in m, printed in mm (no unit: the column header has it)."""
    return fmt(None if x_m is None else 1e3 * float(x_m), digits)


def _param(x: Any) -> str:
    """A profile acceleration or vibration level (m/s²) as a table cell or in text."""
    return fmt(float(x), 3, "m/s²")


def case_label(point: Mapping[str, Any]) -> str:
    """A cross-check grid point in words: ``"hanging tray + LQR, a = 3 m/s², h = 0.10 m, l = 0.30 m"``."""
    var = point.get("variant", "")
    return (f"{LABELS.get(var, CL.pretty(var))}, a = {fmt(point['accel'], 3)} m/s², "
            f"h = {point['height']:.2f} m, l = {point['length']:.2f} m")


def checks_table(checks: Sequence[Mapping[str, Any]]) -> Table:
    """A study's own checked statements, worded and with units as the report's claims table."""
    rows, cls = [], []
    for c in checks:
        text, how = CL.statement(c.get("claim", ""))
        unit = CL.unit_of(c.get("claim", ""))
        if unit:  # the cells carry the unit
            how = re.sub(rf",\s*{re.escape(CL.pretty(unit))}(?=;|$)", "", how)
        measured = c.get("measured")
        if unit is None and isinstance(measured, float) and re.search(r"holds: [<>≤≥] ?[\d.]+ ?%", how):
            measured = fmt(100 * measured, 3, "%")  # a ratio held against a percentage: in %
        rows.append([text + (f" ({how})" if how else ""), CL.value_cell(c.get("paper"), unit),
                     CL.value_cell(measured, unit),
                     CL.holds_text(c.get("holds"))])
        cls.append("unknown" if c.get("holds") is None else ("pass" if c["holds"] else "fail"))
    return Table(["check", "expected", "measured", "holds?"], rows, cls="checks", row_cls=cls)


def _convergence(conv: Mapping[str, Any], label: Mapping[str, str]) -> tuple[str, Table | None]:
    """The half-step check: one sentence and its table (``None`` when no point slides)."""
    step, half = fmt(1e3 * conv["timestep_s"], 3, "ms"), fmt(1e3 * conv["half_timestep_s"], 3, "ms")
    tol = f"within {fmt(100 * conv['rel'], 3, '%')} or {fmt(1e3 * conv['abs_m'], 3, 'mm')}"
    pts = conv.get("points") or []
    bad = [label.get(c["case"], c["case"]) for c in pts if not c["converged"]]
    verdict = ("no point slides while staying on the tray, so there is nothing to check" if not pts else
               f"the slip is converged at all {len(pts)} point{'s' if len(pts) > 1 else ''} ({tol})" if not bad else
               f"the slip is not converged ({tol}) at {', '.join(bad)}")
    text = (f"The points that do not clearly hold and whose object stays on the tray ran again at half MuJoCo's "
            f"step ({step} and {half}): {verdict}.")
    if not pts:
        return text, None
    rows = [[label.get(c["case"], c["case"]), _mm(c["slip_m"]), _mm(c["slip_half_step_m"]), _mm(c["diff_m"], 2),
             fmt(100 * c["tolerance_used"], 2), "yes" if c["converged"] else "no"] for c in pts]
    return text, Table(["sliding point", f"slip at the {step} step (mm)", f"slip at {half} (mm)", "difference (mm)",
                        "share of the tolerance (%)", "converged"], rows,
                       caption=f"Convergence of MuJoCo's slip in its time step ({tol})")


def sec_crosscheck(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    pts = s["points"]
    label = {p["case"]: case_label(p) for p in pts}
    bounds = sorted({p["creep_bound_m"] for p in pts if p.get("creep_bound_m")})
    bound = (fmt(1e3 * bounds[0], 3, "mm") if len(bounds) == 1 else
             f"{fmt(1e3 * bounds[0], 3)}–{fmt(1e3 * bounds[-1], 3, 'mm')}") if bounds else None
    held = sum(p["regime"] == "holds" for p in pts)
    exceeded = [label.get(c, c) for c in s.get("creep_exceeded") or []]
    conv_text, conv_table = _convergence(s["convergence"], label)
    doc.add(Para("Every point of the parameter grid of the paper's Fig. 5 (friction constraint margin: the sweeps of "
                 "the pivot acceleration a, the object's height h and the rope length l) on both engines with the "
                 "same controller: the rigid model's friction margin s_min next to MuJoCo's largest object "
                 "displacement on the tray (the object free to slide) and that of a Coulomb block driven by the rigid "
                 "model's own contact forces (exact for the static tray while the object is on it, first order for "
                 "the hanging tray). The margin regime is 'holds' where s_min exceeds "
                 f"{fmt(100 * s['margin_band'], 3, '%')} of the at-rest margin, 'slides' below minus that, else "
                 f"'marginal'. At the {held} point{'' if held == 1 else 's'} that hold{'s' if held == 1 else ''}, "
                 "MuJoCo's object must stay within the soft contact's elastic creep μ g τ²"
                 + (f" ({bound})" if bound else "")
                 + (f"; it exceeds that at {', '.join(exceeded)}." if exceeded else
                    f"; the largest slip there is {fmt(1e3 * s['creep_max_m'], 3, 'mm')}."
                    if s.get("creep_max_m") is not None else ".")
                 + " Where the margin is marginal or the object slides, the slip is a measurement in mm, not a "
                 "verdict. " + conv_text))
    doc.figure(lambda: FM.crosscheck(s, r.series), "mujoco_crosscheck",
               "Friction margin vs object slip: MuJoCo and the Coulomb block",
               "Filled markers: MuJoCo, one per grid point and tray variant; the open marker of the same shape "
               "and colour: the Coulomb block's slip from the rigid model's contact forces; dotted: the soft "
               "contact's creep bound; ×: the object left the tray (its distance is then a fall). Zero "
               "displacement is drawn at 10⁻⁵ mm.")
    rows = [[label[p["case"]], fmt_fixed(p["s_min"], 4, signed=True), p["regime"],
             "left the tray" if p.get("left_tray") else _mm(p["slip_max_m"]), _mm(p["slip_coulomb_m"]),
             fmt_fixed(p["swing_deg_max_traydesign"], 2), fmt_fixed(p["swing_deg_max_mujoco"], 2),
             fmt_fixed(p["swing_err_deg"], 2)] for p in pts]
    doc.add(Table(["grid point", "s_min (N)", "margin regime", "MuJoCo slip (mm)", "Coulomb slip (mm)",
                   "largest swing, rigid model (°)", "largest swing, MuJoCo (°)",
                   "swing difference before a 1 mm slip (°)"], rows,
                  caption="Rigid model vs MuJoCo at each grid point"))
    if conv_table is not None:
        doc.add(conv_table)
    if s.get("claims"):
        doc.add(Para("The cross-check's own checks (not claims of the paper):"), checks_table(s["claims"]))
    doc.add(data_link(r.name))


def _combo(p: str, o: str, t: str | None = None) -> str:
    return f"{p} profile, {o}" + (f", {t} tray" if t else "")


def sec_hardware_slip(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    bm, sig, res = s["base_model"], s["sigmas"], s["results"]
    m = s.get("sigma_match")
    by = s.get("sigma_match_by_combo") or {}
    per = ", ".join(f"{_combo(*k.split('_', 1))}: {'none' if v is None else _param(v)}" for k, v in by.items())
    doc.add(Para("The Sec. VII-A experiment on MuJoCo, where the objects can slide. The base follows each 25 Hz "
                 f"velocity command as a step through a first-order lag (τ = {fmt(1e3 * bm['tau_s'], 3, 'ms')}) "
                 f"and vibrates with band-limited acceleration noise ({fmt(bm['band_hz'][0], 3)}–"
                 f"{fmt(bm['band_hz'][1], 3, 'Hz')}, three axes) of RMS σ per axis; the ideal base is the linear "
                 "velocity ramp of the motion-profile study above. σ_match, the smallest σ at which every static "
                 "case exceeds 20 mm while every hanging case stays at or below 3 mm: "
                 + (_param(m) if m is not None else "none of the swept values")
                 + (f" (per profile and object: {per})" if per else "") + ". The paper's claims of this experiment "
                 "are in the report's claims table."))
    doc.figure(lambda: FM.object_error(s, r.series), "object_error",
               "Maximum object error per profile, object and tray, with the base-vibration sweep",
               "As the paper's Fig. 8 (maximum object error across combinations of trajectory profile, object and "
               "tray type), from MuJoCo; log scale, zero drawn at 10⁻⁵ mm. Dashed: the paper's static-tray errors "
               "(> 20 mm); dotted: its hanging-tray bound (3 mm); ×: the object left the tray (its distance is then a "
               "fall, not an error).")
    doc.figure(lambda: FM.object_error_vs_sigma(s, r.series), "object_error_sigma",
               "Object error vs the base's vibration level, per combination",
               "Dotted: the paper's 20 mm (static) and 3 mm (hanging) marks; ×: the object left the tray. The same "
               "noise realisation drives every combination.")
    combos = [(p, o, t) for p, objs in res.items() for o, trays in objs.items() for t in trays]

    def cell(c: Mapping[str, Any], i: int | None) -> str:
        if i is None:
            return _mm(c.get("ideal_slip_m"))
        return "left the tray" if (c.get("left_tray") or [False] * len(sig))[i] else _mm(c["slip_max_m"][i])

    rows = [["ideal base"] + [cell(res[p][o][t], None) for p, o, t in combos]]
    rows += [[fmt(x, 3)] + [cell(res[p][o][t], i) for p, o, t in combos] for i, x in enumerate(sig)]
    doc.add(Table(["lagging base's vibration σ (m/s²)"] + [f"{_combo(p, o, t)} (mm)" for p, o, t in combos], rows,
                  caption="Largest object error on the tray, per base (rows) and combination (columns)"),
            data_link(r.name))


def _liquid_row(profile: str, base: str, tray: str, v: Mapping[str, Any]) -> list[str]:
    out = CL.outside_slosh_validity(v)
    return [profile, base, f"{tray} tray", fmt(v.get("theta_max_deg"), 3),
            OUTSIDE_MODEL if out else _mm(v["peak_height_m"]), OUTSIDE_MODEL if out else fmt(v["spilled_ml"], 3)]


def sec_liquid(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    freeboards = sorted({v["freeboard_m"] for trays in s["sweep"].values() for v in trays.values()})
    doc.add(Para(f"{fmt(s['fill_ml'], 3, 'ml')} of water in the cup as the first slosh mode (an equivalent "
                 "pendulum) driven by the cup's specific force in the tray frame; the spill is the liquid above the "
                 "rim while the wall rise exceeds the freeboard (a declared estimate). The freeboard, the rim's "
                 "height above the still surface, is "
                 + (", ".join(fmt(1e3 * f, 3, "mm") for f in freeboards) or "–") + ". The paper's claims of this "
                 "experiment are in the report's claims table."))
    doc.figure(lambda: FM.slosh(s, r.series), "liquid_slosh", "Slosh height at the cup wall vs the freeboard",
               "As the paper's Fig. 10 (liquid handling experiments: the fast trajectory with the hanging and the "
               "static tray), simulated: fast profile on the 25 Hz base; the LQR starts 1 s after the base stops "
               "on the hanging tray.")
    rows = [_liquid_row(f"a = {_param(a)}" + (" (fast)" if float(a) == 1.0 else ""), "ideal", t, v)
            for a, trays in sorted(s["sweep"].items(), key=lambda kv: float(kv[0])) for t, v in trays.items()]
    rows += [_liquid_row(f"a = {_param(1.0)} (fast)", f"lagging, vibrating, σ = {_param(sg)}", t, v)
             for sg, trays in sorted((s.get("vibration") or {}).items(), key=lambda kv: float(kv[0]))
             for t, v in trays.items()]
    flagged = sum(row[4] == OUTSIDE_MODEL for row in rows)
    doc.add(Table(["profile", "base", "tray", "largest slosh angle (°)", "peak wall rise (mm)", "spilled (ml)"],
                  rows, caption="Slosh per profile, base and tray"))
    if flagged:
        doc.add(Para(f"'{OUTSIDE_MODEL}': {flagged} run{'s' if flagged > 1 else ''} whose slosh angle exceeds "
                     f"{fmt(CL.SLOSH_VALID_DEG, 3, '°')}, beyond the validity of the linear slosh model (a fair model "
                     "for angles up to a few tens of degrees); their wall rise and spill are not results, only a "
                     "sign that the liquid moves far more than on the other runs (the model's numbers are in the "
                     "data file)."))
    doc.add(data_link(r.name))
