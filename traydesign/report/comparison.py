"""Report section "Published numbers vs exact simulation".

The paper studies run a second time under the ``paper-code`` conventions (the authors'
simulation script's sampling, :mod:`traydesign.conventions`), through the report's cache: a
different config is a different key, so these runs are computed once and reused like the others.
The section puts every headline number under both conventions side by side with the difference
(paper-code - exact), evaluates the paper's claims under both, and explains each of the five
choices with the ``conventions`` study (each choice alone and removed from paper-code, on the
nominal LQR run and a = 3 m/s^2).  The figures and the main claims table keep the exact simulation.

The paper-code runs are obtained by :func:`obtain_paper_code` (through :func:`.runs.obtain`, like
every study); the section is :func:`section`.
"""

from __future__ import annotations

from typing import Any, Callable, Mapping

from ..conventions import DESCRIPTIONS, PAPER_CODE, label as flag_label
from . import claims as CL
from . import figures as F
from .cache import StudyCache
from .claims import collect_claims
from .document import Context, Doc
from .numbers import fmt
from .render import Note, Para, Table
from .runs import StudyRun, obtain

#: the studies compared under both conventions (their headline numbers are the paper's Sec. VI)
COMPARED = ("param-variation", "swing-attenuation", "integral-term", "pump-failure")
#: the study measuring each choice
EFFECTS = "conventions"
OTHER = PAPER_CODE.name
TITLE = "Published numbers vs exact simulation"
ANCHOR = "conventions"


def slot(name: str) -> str:
    """Name of a compared study's paper-code result (its data file, cache folder, build row)."""
    return f"{name}.{OTHER}"


def obtain_paper_code(available: Mapping[str, Any], runs: Mapping[str, StudyRun], cache: StudyCache, quick: bool,
                      force: bool, jobs: int | None, progress: bool | None,
                      log: Callable[[str], None]) -> dict[str, StudyRun]:
    """The compared studies (those built under exact) under the paper-code conventions."""
    out = {}
    for name in COMPARED:
        mod = available.get(name)
        if mod is None or name not in runs or runs[name].result is None or "conventions" not in mod.config(quick):
            continue
        res, cached = obtain(name, mod, cache, quick, force, jobs, progress, log, conventions=OTHER)
        out[slot(name)] = StudyRun(slot(name), f"{getattr(mod, 'TITLE', name)} ({OTHER} conventions)", res, cached)
    return out


def _three(a: Any, b: Any, digits: int = 4, unit: str = "", scale: float = 1.0, signed: bool = False) -> list[str]:
    """exact, paper-code and their difference (signed) as table cells."""
    def num(x):
        return None if x is None else scale * float(x)

    a, b = num(a), num(b)
    d = None if (a is None or b is None) else b - a
    return [fmt(a, digits, unit, signed=signed), fmt(b, digits, unit, signed=signed), fmt(d, 3, unit, signed=True)]


def _cell(a: Any, b: Any) -> str:
    """One grid point: ``exact → paper-code (Δ)``, N."""
    ex, pc, d = _three(a, b, signed=True)
    return f"{ex} → {pc} (Δ {d})"


BOTH = ["exact", OTHER, f"Δ ({OTHER} − exact)"]


def _param(doc: Doc, ex: Mapping, pc: Mapping) -> None:
    variants = [v for v in F.VARIANTS if any(v in row for row in (ex.get("accel") or {}).values())]
    for sweep, label, unit in (("accel", "a", "m/s²"), ("height", "h", "m"), ("length", "l", "m")):
        a, b = ex.get(sweep) or {}, pc.get(sweep) or {}
        rows = [[fmt(float(k), 3, unit)] + [_cell(a[k].get(v), (b.get(k) or {}).get(v)) for v in variants]
                for k in sorted(a, key=float)]
        doc.add(Table([label] + [F.LABELS[v] for v in variants], rows,
                      caption=f"Parameter variation: s_min (N) vs {label}, others nominal: exact → {OTHER} "
                              f"(Δ = {OTHER} − exact)"))


def _swing(doc: Doc, ex: Mapping, pc: Mapping) -> None:
    def g(s, *path):
        for p in path:
            s = (s or {}).get(p)
        return s

    rows = []
    for label, path, unit, scale in (
            ("s_min, LQR", ("s_min", "lqr"), "N", 1.0), ("s_min, no stabilizer", ("s_min", "none"), "N", 1.0),
            ("settling after the LQR starts", ("settling_delay", "lqr"), "s", 1.0),
            ("final tray speed, LQR", ("tray_speed_final", "lqr"), "mm/s", 1e3),
            ("final tray speed, no stabilizer", ("tray_speed_final", "none"), "mm/s", 1e3),
            ("final pivot error, LQR", ("pivot_error_final", "lqr"), "mm", 1e3),
            ("peak relative tray speed before t_stab", ("swing_amplitude", "none", "before"), "mm/s", 1e3)):
        rows.append([label] + _three(g(ex, *path), g(pc, *path), unit=unit, scale=scale, signed=unit == "N"))
    doc.add(Table(["swing attenuation, nominal run"] + BOTH, rows, caption="Swing attenuation: the nominal run"))


def _integral(doc: Doc, ex: Mapping, pc: Mapping) -> None:
    offs = ex.get("offsets") or []
    rows = []
    for i, o in enumerate(offs):
        row = [fmt(100 * float(o), 3, "cm")]
        for key in ("error_with_integral", "error_without_integral"):
            a, b = (ex.get(key) or [None] * len(offs))[i], (pc.get(key) or [None] * len(offs))[i]
            row += _three(a, b, unit="mm", scale=1e3)
        rows.append(row)
    head = ["object x-offset"] + [f"with γ: {c}" for c in BOTH] + [f"without γ: {c}" for c in BOTH]
    doc.add(Table(head, rows, caption="Integral term: final pivot error"))


def _pump(doc: Doc, ex: Mapping, pc: Mapping) -> None:
    rows = [["failure time t_fail"] + _three(ex.get("t_fail"), pc.get("t_fail"), unit="s") + [
                fmt(ex.get("paper_t_fail"), 3, "s")],
            ["hanging s_min (at the stop)"] + _three(ex.get("hanging_s_min"), pc.get("hanging_s_min"), unit="N",
                                                      signed=True) + ["< 0"],
            ["static tray s_min, same input"] + _three(ex.get("static_s_min"), pc.get("static_s_min"), unit="N",
                                                       signed=True) + ["≥ 0"]]
    doc.add(Table(["energy pumping"] + BOTH + ["paper"], rows, caption="A failure case: energy pumping"))


TABLES = {"param-variation": _param, "swing-attenuation": _swing, "integral-term": _integral, "pump-failure": _pump}


def _claims(doc: Doc, exact: Mapping[str, Mapping], paper: Mapping[str, Mapping]) -> None:
    pc = {(c["study"], c["claim"]): c for c in collect_claims(paper)}
    rows, changed = [], 0
    for c in collect_claims(exact):
        o = pc.get((c["study"], c["claim"])) or {}
        changed += o.get("holds") != c.get("holds")
        unit = CL.unit_of(c["claim"])
        rows.append([CL.statement(c["claim"])[0], "Sec. " + CL.SECTION_OF.get(c["study"], "?"),
                     CL.value_cell(c.get("measured"), unit), CL.holds_text(c.get("holds")),
                     CL.value_cell(o.get("measured"), unit), CL.holds_text(o.get("holds"))])
    n_ex = sum(r[3].startswith("yes") for r in rows)
    n_pc = sum(r[5].startswith("yes") for r in rows)
    doc.add(Para(f"The paper's claims under both conventions: {n_ex} of {len(rows)} hold with the exact sampling, "
                 f"{n_pc} with the paper-code sampling; {changed} change their verdict."))
    doc.add(Table(["paper claim", "section", "exact", "holds?", OTHER, "holds?"], rows))


#: |change of s_min| below which a choice counts as negligible (N)
NEGLIGIBLE = 1e-4


#: why a choice alone, on top of the exact sampling, leaves s_min as it is (said only of the choices measured so)
WHY_QUIET = {
    "planned_target": "with the exact phases the pivot is at rest at the planned end point when the LQR starts, so "
                      "the error reference changes nothing",
    "integral_first": "the error is zero at the LQR's first call, the one step where accumulating before the input "
                      "differs",
    "unnormalized_swing": "δ scaled by l is the unit vector times the ratio of the tray centre's distance from the "
                          "pivot to l, constant (rigid ropes) and close to 1",
}


def _round_off(x: float, tol: float = 1e-9) -> float:
    """``x``, or 0 when it is round-off (``|x| < tol``), so the text does not quote 1e-16 m/s as a speed."""
    return 0.0 if abs(x) < tol else x


def _effects(doc: Doc, eff: StudyRun | None) -> None:
    s = None if eff is None or eff.result is None else eff.result.summary
    if not s:
        doc.add(Note("The per-choice measurements are not built."))
        return
    runs, flags, t_stab = s["runs"], s["flags"], s["t_stabilize"]
    accs = list(runs)
    nominal, hard = accs[0], accs[-1]
    en, pn = runs[nominal]["exact"], runs[nominal]["paper-code"]
    doc.add(Para(
        "**Which convention follows the paper's stated experiment.** The paper states a = 1 m/s² for 2 s, cruise "
        "for 2 s, −a for 2 s, then a 2 s wait with the pivot at rest and the LQR from t = 8 s. The exact sampling "
        f"does that: 200 steps of 10 ms per phase, the pivot at rest at the planned end point at t = {fmt(t_stab)} s "
        f"(speed {fmt(_round_off(en['v_pivot_at_stabilize']), 2, 'm/s')}, "
        f"{fmt(_round_off(100 * en['pivot_past_end_at_stabilize']), 2, 'cm')} past it), the LQR's first input at "
        f"t = {fmt(t_stab)} s. The authors' script (paper-code) closes each phase on the right, so at a = "
        f"{fmt(float(nominal))} m/s² the pivot enters the wait at {fmt(pn['v_pivot_at_stabilize'], 3, 'm/s')} "
        f"(a dt) and is {fmt(100 * pn['pivot_past_end_at_stabilize'], 3, 'cm')} past the planned end at "
        f"t = {fmt(t_stab)} s, and the LQR starts one step late. The plant, the contact problem and the integrator "
        "are the same under both: the paper-code input sequences replayed open loop through the simulator give "
        "the same s* at every step (largest difference "
        + ", ".join(f"{fmt(v, 2, 'N')} at a = {fmt(float(a))}" for a, v in (s.get("replay_max_abs_ds") or {}).items())
        + "); only the inputs differ. The figures and the claims table above use the exact sampling."))

    def d_alone(a, f):
        return s["effects"][a][f]["alone"]

    def d_removed(a, f):
        return s["effects"][a][f]["removed"]

    per_acc = []
    for a in (nominal, hard):
        ex, pc = runs[a]["exact"], runs[a]["paper-code"]
        top_alone = max(flags, key=lambda f: abs(d_alone(a, f)))
        top_removed = max(flags, key=lambda f: abs(d_removed(a, f)))
        per_acc.append(
            f"at a = {fmt(float(a))} m/s² s_min goes from {fmt(ex['s_min'], 4, 'N')} (exact, smallest at "
            f"t = {fmt(ex['t_s_min'])} s) to {fmt(pc['s_min'], 4, 'N')} (paper-code, at t = {fmt(pc['t_s_min'])} s); "
            f"alone, `{flag_label(top_alone)}` changes it most ({fmt(d_alone(a, top_alone), 3, 'N', signed=True)}), "
            f"and removing `{flag_label(top_removed)}` from paper-code costs most "
            f"({fmt(d_removed(a, top_removed), 3, 'N', signed=True)})")
    quiet = [f for f in flags if all(abs(d_alone(a, f)) < NEGLIGIBLE for a in (nominal, hard))]
    why = [WHY_QUIET[f] for f in quiet if f in WHY_QUIET]
    quiet_txt = (" Alone, " + ", ".join(f"`{flag_label(f)}`" for f in quiet) + f" change s_min by less than "
                 f"{fmt(NEGLIGIBLE)} N at both accelerations" + (": " + "; ".join(why) if why else "") + "."
                 ) if quiet else ""
    closed, closed_txt = runs[nominal].get("only closed-phases"), ""
    if closed and closed["pivot_error_final"] is not None:
        closed_txt = (f" `closed-phases` alone leaves the LQR holding the pivot where it drifted to: final pivot "
                      f"error {fmt(100 * closed['pivot_error_final'], 3, 'cm')} at a = {fmt(float(nominal))} m/s² "
                      f"(exact {fmt(100 * en['pivot_error_final'], 2, 'cm')})")
        unplanned = runs[nominal].get("paper-code without planned-target")
        if unplanned and unplanned["pivot_error_final"] is not None and pn["pivot_error_final"] is not None:
            closed_txt += (f"; paper-code without `planned-target` ends "
                           f"{fmt(100 * unplanned['pivot_error_final'], 3, 'cm')} from the planned end point, with "
                           f"it {fmt(100 * pn['pivot_error_final'], 2, 'cm')}")
        closed_txt += "."
    doc.add(Para(
        "**What each choice changes**, measured on the hanging tray with the LQR: "
        + "; ".join(per_acc) + ". \"Alone\": the choice on top of the exact sampling, minus exact; \"removed\": "
        "paper-code minus paper-code without the choice. The choices interact, so both are shown." + quiet_txt
        + closed_txt))
    rows = []
    for f in flags:
        row = [flag_label(f), DESCRIPTIONS[f]]
        for a in (nominal, hard):
            only = runs[a][f"only {flag_label(f)}"]
            row += [fmt(d_alone(a, f), 3, "N", signed=True), fmt(d_removed(a, f), 3, "N", signed=True),
                    fmt(None if only["pivot_error_final"] is None else 1e3 * only["pivot_error_final"], 3, "mm")]
        rows.append(row)
    total = ["all five (paper-code − exact)", ""]
    for a in (nominal, hard):
        pe = runs[a]["paper-code"]["pivot_error_final"]
        total += [fmt(runs[a]["paper-code"]["s_min"] - runs[a]["exact"]["s_min"], 3, "N", signed=True), "",
                  fmt(None if pe is None else 1e3 * pe, 3, "mm")]
    head = ["choice", "what it changes"]
    for a in (nominal, hard):
        head += [f"a = {fmt(float(a))}: Δs_min alone", f"a = {fmt(float(a))}: Δs_min removed",
                 f"a = {fmt(float(a))}: final pivot error alone"]
    doc.add(Table(head, rows + [total], caption=f"Per-choice effect on the LQR runs (numbers in "
                                                f"`data/{EFFECTS}.json`)"))


def section(doc: Doc, ctx: Context) -> None:
    """The section's blocks: tables per compared study, the claims under both, the per-choice effects."""
    runs, paper = ctx.runs, ctx.paper_code
    built = [n for n in COMPARED if slot(n) in paper and runs[n].result is not None]
    exact = {n: runs[n].result.summary for n in built}
    other = {n: paper[slot(n)].result.summary for n in built}
    if not built:
        doc.add(Note("Not built: none of the compared paper studies is available."))
        return
    doc.add(Para(
        "The authors' own simulation script samples time differently from the exact simulation used everywhere "
        f"else in this report (the five choices below, switched on together by `--conventions {OTHER}` on "
        "`traydesign simulate` and `traydesign study`). Each number is given under the exact sampling (the "
        "default) and under the paper-code sampling, with the difference. Numbers: "
        + ", ".join(f"`data/{n}.{OTHER}.json`" for n in built) + f", `data/{EFFECTS}.json`."))
    for n in built:
        TABLES[n](doc, exact[n], other[n])
    _claims(doc, exact, other)
    _effects(doc, runs.get(EFFECTS))
