"""Report sections of the paper's studies on the rigid-body simulator: Sec. VI (swing attenuation,
parameter variation, the integral term, energy pumping), the Sec. VII-A motion profiles, and the
table of the paper's claims checked.

Each ``sec_*(doc, result)`` adds the blocks of one study below the heading the report gives it
(:mod:`.contents`); :func:`claims_section` is a whole section.
"""

from __future__ import annotations

from . import claims as CL
from . import figures as F
from .cache import CachedResult
from .claims import ENGINE_PAPER_STUDIES, PAPER_STUDIES
from .document import Context, Doc, data_link
from .numbers import fmt, fmt_fixed
from .render import Bullets, Note, Para, Table


def sec_swing(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    doc.figure(lambda: F.swing_attenuation(s, r.series), "swing_attenuation",
               "Pivot and tray velocities with and without LQR swing attenuation",
               "As the paper's Fig. 4 (simulated pivot and tray velocities, with and without LQR-based swing "
               f"attenuation). Nominal run; the LQR starts at the dashed line (t = {fmt(s.get('t_stabilize'))} s). "
               "Dashed coloured lines: no stabilizer, solid: LQR.")
    speed, settle = s.get("tray_speed_final") or {}, s.get("settling_time") or {}
    delay = s.get("settling_delay") or {}
    rows = [[label, fmt_fixed(None if speed.get(k) is None else 1e3 * speed[k], 2, "mm/s"),
             fmt(settle.get(k), 4, "s"), fmt(delay.get(k), 3, "s")]
            for k, label in (("none", "no stabilizer"), ("lqr", "LQR"))]
    doc.add(Table(["run", "final tray speed", "settled at (tray < 1 cm/s relative to the pivot from then on)",
                   "after the LQR starts"], rows), data_link(r.name))


def sec_param(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    mu_g = s.get("mu_g")
    doc.figure(lambda: F.param_variation(s, r.series, mu_g=mu_g), "param_variation",
               "Friction constraint margin s_min vs a, h and l for every tray variant",
               "As the paper's Fig. 5 (friction constraint margin). "
               "s_min is the smallest friction margin s* along the trajectory (trapezoid a for 2 s, cruise 2 s, "
               "-a for 2 s; LQR variants stabilize from t = 8 s for 8 s). Below zero no feasible contact forces "
               "exist: the object slides.")
    for key, label, unit in (("accel", "a", "m/s²"), ("height", "h", "m"), ("length", "l", "m")):
        block = s.get(key)
        if not block:
            continue
        rows = [[fmt(float(k), 3, unit)] + [fmt_fixed(v.get(var), 4, signed=True) for var in F.VARIANTS]
                for k, v in sorted(block.items(), key=lambda kv: float(kv[0]))]
        doc.add(Table([label] + [f"s_min (N), {F.LABELS[v]}" for v in F.VARIANTS], rows,
                      caption=f"s_min vs {label} (others nominal)"))
    doc.add(data_link(r.name))


def sec_integral(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    doc.figure(lambda: F.integral_term(s, r.series), "integral_term",
               "Pivot position error vs time for each object CoM offset, with and without γ",
               "As the paper's Fig. 6 (effect of the integral term γ on the pivot position error). "
               "The controller measures the tray's centre, not the combined CoM, so an off-centre object is a "
               "model error; the integral (absement) state γ removes the steady-state error it causes.")
    rows = [[fmt(100 * float(o), 3, "cm"), fmt_fixed(None if a is None else 1e3 * a, 2, "mm"),
             fmt_fixed(None if b is None else 1e3 * b, 2, "mm")]
            for o, a, b in zip(s.get("offsets", []), s.get("error_without_integral", []),
                               s.get("error_with_integral", []))]
    doc.add(Table(["object x-offset", "final pivot error, LQR without γ", "final pivot error, LQR with γ"], rows),
            data_link(r.name))


def sec_pump(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    t_push = (r.config.get("t_push") if isinstance(r.config, dict) else None)
    doc.figure(lambda: F.pump_failure(s, r.series, t_push=t_push), "pump_failure",
               "Friction margin s*(t) under energy pumping, with the failure time marked",
               "The pivot accelerates at a = 0.5 m/s² for 2 s, then follows eq. (11) with the same magnitude; "
               "the hanging run stops at the first violation (s* < 0). The static tray under the same |a| stays "
               "feasible.")
    doc.add(Table(["quantity", "simulated", "paper"],
                  [["failure time t_fail", fmt(s.get("t_fail"), 4, "s"), fmt(s.get("paper_t_fail", 4.69), 3, "s")],
                   ["static tray s_min", fmt_fixed(s.get("static_s_min"), 4, "N", signed=True), "≥ 0 (no sliding)"]]),
            data_link(r.name))


def sec_hardware(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    t_stab = s.get("t_stabilize") or {}
    doc.figure(lambda: F.hardware_profiles(s, r.series), "hardware_profiles",
               "Velocity response of the base and the hanging tray for the slow and fast profiles",
               "As the paper's Fig. 7 (velocity response of the mobile base and hanging tray). "
               "Slow: 0.5 m/s² for 2 s then -0.5 m/s² for 2 s; fast: 1 m/s² for 1 s, 1 m/s for 2 s, -1 m/s² for 1 s. "
               "25 Hz control loop, acceleration integrated into a base velocity command; the LQR starts 1 s "
               "after the base stops (dashed line: "
               + ", ".join(f"{p} t = {fmt(v)} s" for p, v in t_stab.items()) + ").")
    smin, settle = s.get("s_min") or {}, s.get("settling_time") or {}
    delay = s.get("settling_delay") or {}
    order = {n: i for i, n in enumerate(F.HW_PROFILES + F.HW_OBJECTS + ("static", "hanging"))}
    rows = []
    for k in sorted(smin, key=lambda k: [order.get(p, 99) for p in k.split("_")] + [k]):
        parts = k.split("_")
        rows.append(parts[:3] + [fmt_fixed(smin[k], 4, "N", signed=True),
                                 fmt(settle.get(k), 4, "s") if k in settle else "–",
                                 fmt(delay.get(k), 3, "s") if k in delay else "–"])
    if rows:
        doc.add(Table(["profile", "object", "tray", "s_min", "settled at", "after the LQR starts"], rows))
    doc.add(data_link(r.name))


def claims_section(doc: Doc, ctx: Context) -> None:
    """The paper's claims of Sec. VI and VII-A, with units, and one sentence of why for each that
    does not hold (from the study's measured data, :func:`.claims.why_not`)."""
    claims, runs = ctx.claims, ctx.runs
    missing = [n for n in PAPER_STUDIES + ENGINE_PAPER_STUDIES if n in runs and runs[n].result is None]
    if claims:
        ok = sum(c["holds"] is True for c in claims)
        bad = sum(c["holds"] is False for c in claims)
        doc.add(Para(f"{ok} of {len(claims)} claims of the paper's Sec. VI and VII-A hold, {bad} do not, "
                     f"{len(claims) - ok - bad} cannot be checked on the grids used. Numbers come from running the "
                     "simulations; a claim that does not reproduce shows the measured value, and the list after the "
                     "table says why."))
        rows, whys = [], []
        for c in claims:
            text, how = CL.statement(c.get("claim", ""))
            unit = CL.unit_of(c.get("claim", ""))
            rows.append([text + (f" (measured: {how.removeprefix('measured: ').removeprefix('measured ')})"
                                 if how else ""),
                         CL.value_cell(c.get("paper"), unit),
                         "none found" if c.get("measured") is None else CL.value_cell(c.get("measured"), unit),
                         CL.holds_text(c.get("holds")), "Sec.\u00a0" + CL.SECTION_OF.get(c.get("study", ""), "?")])
            if c.get("holds") is False:
                summary = runs[c["study"]].result.summary if runs.get(c["study"]) and runs[c["study"]].result else {}
                whys.append(f"**{text}** ({CL.SECTION_OF.get(c['study'], '?')}): "
                            + CL.why_not(c["study"], c, summary))
        cls = ["unknown" if c.get("holds") is None else ("pass" if c["holds"] else "fail") for c in claims]
        doc.add(Table(["paper claim", "paper", "measured", "holds?", "section"], rows, cls="claims", row_cls=cls))
        if whys:
            doc.add(Para("**Why the claims that do not hold do not:**"), Bullets(whys))
    if missing:
        doc.add(Note("Claims of studies not built are missing: "
                     + ", ".join(runs[n].title if runs[n].title != n else n for n in missing) + "."))
    doc.add(Para("Numbers: " + ", ".join(f"`data/{n}.json`" for n in PAPER_STUDIES + ENGINE_PAPER_STUDIES
                                         if n in runs and runs[n].result is not None) + "."))

