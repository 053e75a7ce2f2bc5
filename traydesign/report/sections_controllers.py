"""Report sections of the controllers beyond the paper's figures: the controller scoreboard, the
winner's step generated as C, the robot waiter running it, and the fastest non-sliding transport.

Each ``sec_*(doc, ...)`` adds its blocks below the heading the report gives it (:mod:`.contents`).
"""

from __future__ import annotations

from typing import Any, Mapping

from .. import scoreboard as board
from ..scoreboard import is_accurate, is_safe
from . import claims as CL
from . import figures as F
from .cache import CachedResult
from .codegen_run import failed, planned_law
from .document import Context, Doc, data_link
from .numbers import fmt, fmt_fixed
from .render import Note, Para, Table


def sec_scoreboard(doc: Doc, r: CachedResult, runner_up: str | None = None) -> None:
    s = r.summary
    res = s.get("results") or {}
    cands = list(s.get("candidates") or res)
    scens = list(s.get("scenarios") or sorted({sc for c in res.values() for sc in c}))
    if s.get("winner") is not None:
        doc.add(Para(f"Winner: **{s['winner']}**. Rule: {s.get('rule', '(not stated)')}"))
    calibrated = [c for c in cands if c in board.NAMES and board.Candidate.parse(c).move.calibrated]
    if calibrated:
        told = [k for k in board.KINDS if k.length_scale != 1 and any(sc.startswith(k.name + "-") for sc in scens)]
        length = ("; in the " + ", ".join(f"`{k.name}`" for k in told) + " scenarios, told a rope "
                  + " or ".join(f"{abs(k.length_scale - 1):.0%} {'short' if k.length_scale < 1 else 'long'}"
                                for k in told)
                  + ", it plays the nominal scenario's plan and designs its MPC on the measured length") if told else ""
        doc.add(Para(", ".join(f"`{c}`" for c in calibrated) + (" plans" if len(calibrated) == 1 else " plan")
                     + " on the rope length a calibration at rest measured (the tray centre hangs the rope length "
                     "plus half the tray's thickness from the pivot, whatever the tilt), rounded to "
                     f"{fmt(board.CALIBRATED_LENGTH_STEP, 3, 'm')}, instead of the length the candidates are told"
                     + length + ". The calibration is exact here, as the rest offset every stabilizer takes is."))
    doc.figure(lambda: F.scoreboard(s, r.series), "scoreboard",
               "Controller scoreboard: task time relative to the minimum-time bound",
               "Each candidate solves the same transport task in every scenario on the full tray-object simulator; "
               "1.0 is the minimum-time bound of the same task with the true parameters.")

    if F.runs_scenarios(s, r.series):
        shown = tuple(c for c in dict.fromkeys((s.get("winner"), runner_up, "lqr")) if c)
        doc.figure(lambda: F.controller_runs(s, r.series, highlight=shown), "controller_runs",
                   "Pivot and tray velocities on the nominal transport: winner, runner-up and LQR highlighted",
                   "Each candidate moves the pivot 1 m (and 3 m) from rest to rest on the full simulator; "
                   + ", ".join(f"`{c}`" for c in shown) + " in colour, every other candidate in grey; the dotted "
                   "line, labelled with its value, is the minimum-time bound of the task (the tray at rest at "
                   "arrival).")

    def run(c, sc):  # one candidate's metrics in one scenario (unknown ones None)
        return {"s_min": None, "final_pivot_error": None, **((res.get(c) or {}).get(sc) or {})}

    def metric(c, sc, m):
        return run(c, sc).get(m)

    rows = []
    for c in cands:
        ratios = [metric(c, sc, "ratio_to_bound") for sc in scens]
        smins = [metric(c, sc, "s_min") for sc in scens]
        errs = [metric(c, sc, "final_pivot_error") for sc in scens]
        us = sorted(x for x in (metric(c, sc, "compute_us") for sc in scens) if x is not None)
        fin = [x for x in ratios if x is not None]
        worst = max(fin) if len(fin) == len(ratios) and fin else None
        feas = all(is_safe(run(c, sc)) for sc in scens)
        err_ok = all(is_accurate(run(c, sc)) for sc in scens)
        largest = max((x for x in errs if x is not None), default=None)
        swing = max((x for x in (metric(c, sc, "peak_swing_deg") for sc in scens) if x is not None), default=None)
        smallest = min((x for x in smins if x is not None), default=None)
        rows.append([c + (" (winner)" if c == s.get("winner") else ""), fmt_fixed(worst, 2),
                     fmt_fixed(smallest, 4, "N", signed=True), "yes" if feas else "no",
                     fmt_fixed(None if largest is None else 1e3 * largest, 2, "mm"),
                     "yes" if err_ok else "no", fmt_fixed(swing, 1, "°")])
        if us:
            doc.timing(f"scoreboard: median controller compute per step, {c}", 1e-6 * us[len(us) // 2])
    doc.add(Table(["candidate", "worst ratio to bound", "smallest s_min", "s_min ≥ 0 everywhere",
                   "largest final error", "final error < 1 cm everywhere", "largest peak swing"], rows,
                  row_cls=["pass" if c == s.get("winner") else "" for c in cands],
                  caption="Each candidate over every scenario (per-scenario values of every metric in "
                          "`data/controllers.json`)"))
    bounds = s.get("bounds") or {}
    for dist, cols in F.by_distance(scens).items():
        rows = [["minimum-time bound"] + [fmt_fixed(bounds.get(sc), 2) for sc in cols]] if bounds else []
        rows += [[c] + [fmt_fixed(metric(c, sc, "task_time"), 2) for sc in cols] for c in cands]
        suffix = f"-{dist}" if dist else ""
        doc.add(Table(["candidate"] + [sc.removesuffix(suffix) for sc in cols], rows,
                      caption=f"Task time (s) per scenario{f', {dist} transport' if dist else ''} ('–': never "
                              "settled)"))
    doc.add(data_link(r.name))


def sec_codegen(doc: Doc, summary: Mapping[str, Any]) -> None:
    if summary.get("note"):
        doc.add(Note(summary["note"], "warn"))
    rc, lg = summary.get("random_cases") or {}, summary.get("log") or {}
    for key, what in (("ns_per_call_c", "C step, mean per call"),
                      ("ns_per_call_python_binding", "C step through the Python binding (ctypes), per call")):
        if summary.get(key) is not None:
            doc.timing(f"generated {summary.get('controller')}: {what}", 1e-9 * summary[key])
    rows = [["controller", str(summary.get("controller"))],
            ["verified (compiled C = Python)", fmt(summary.get("verified"))],
            ["max |C − Python| over all outputs", fmt(summary.get("verified_max_abs_err"), 3)
             + f" (tolerance {fmt(summary.get('tolerance'), 3)})"],
            ["random valid inputs checked", fmt(rc.get("n"), 6) + (
                f" ({fmt(rc.get('distinct_inputs'), 6)} distinct, {rc['calls_per_input']} calls each: "
                "the QP's iteration budget stops some solves, the next call continues them)"
                if (rc.get("calls_per_input") or 1) > 1 and rc.get("n") else "")],
            ["recorded log replayed by the C example", f"{fmt(lg.get('rows'), 6)} steps, status codes "
             + ("match" if lg.get("status_match") else "differ")],
            ["step time", "see the timings table" if summary.get("ns_per_call_c") is not None
             else "not timed (quick build)"],
            ["heap allocation", str(summary.get("heap_allocation", "–"))],
            ["library", str(summary.get("library"))]]
    doc.add(Table(["quantity", "value"], rows))
    files = [f for f in summary.get("files") or [] if not f.endswith(".o")]  # object files are build output
    if files:
        top = [f for f in files if "/" not in f]
        vendored = sorted({f.split("/", 1)[0] for f in files if "/" in f})
        doc.add(Para("Generated: " + ", ".join(f"`{f}`" for f in top)
                     + (" and the sources of the bundled QP solver (" + ", ".join(f"`{d}/`" for d in vendored) + ")"
                        if vendored else "")
                     + f". To get them: `traydesign codegen --controller {summary.get('controller')} --out DIR`."))
    doc.add(data_link("codegen"))


def codegen_section(doc: Doc, ctx: Context) -> None:
    """The generated step of the scoreboard's winner, or why it is missing."""
    if ctx.codegen is not None:
        sec_codegen(doc, ctx.codegen.result.summary)
        return
    note, bad = ctx.codegen_note, failed(ctx.codegen_note)
    if bad:
        doc.warnings.append(note)
    doc.add(Note(("" if bad else "Not built: ") + (note or "`traydesign.codegen` is not part of this report."),
                 "warn" if bad else "info"))


def sec_waiter(doc: Doc, r: CachedResult, winner: str | None = None) -> None:
    """The robot waiter: path, state timeline, swing and s*, camera still, serves and checks."""
    s = r.summary
    doc.add(Para(f"The built-in scene (two seated people; the second raises a hand while the robot serves the "
                 f"first or retreats), the paper preset's hanging tray on the full simulator with s* at every step, "
                 f"and in SERVE the generated `{s.get('controller')}` step ({s.get('law')}). Reproduce with "
                 f"`traydesign demo waiter --json` (`--animate demo.gif` for the animation)."))
    if winner is not None:
        law = planned_law(winner)
        if law != s.get("controller"):
            doc.add(Note(f"The scoreboard's winner is `{winner}` (law `{law}`); the waiter ran "
                         f"`{s.get('controller')}`.", "warn"))
    doc.figure(lambda: F.waiter_path(s, r.series), "waiter_path", "The waiter's path through the room",
               "Base centre, coloured by the state machine's state; people in pink, stars where SERVE began.")
    doc.figure(lambda: F.waiter_timeline(s, r.series), "waiter_timeline", "States, tray swing and s* over the demo",
               "Swing: angle of the pivot-to-tray line from straight down; triangles mark the end of each SERVE. "
               "The paper's machine damps only in SERVE, so swing started by RETREAT persists at HOME.")
    doc.figure(lambda: F.waiter_camera(s, r.series), "waiter_camera", "The end-effector camera while following",
               "Synthetic RGB-D view (640 x 480) midway through the first FOLLOW, drawn as the camera view (bottom "
               "left) of the paper's Fig. 11, the interactive robot waiter.")
    rows = [[x["person"], fmt(x["t_hand_up"], 4, "s"), fmt(x["t_follow"], 4, "s"), fmt(x["t_arrive"], 4, "s"),
             fmt(x["t_done"], 4, "s"), fmt(x["distance_at_serve_m"], 3, "m"), fmt(x["swing_deg_at_arrive"], 3, "°"),
             fmt(x["swing_deg_at_done"], 3, "°"), fmt(x["s_min"], 4, "N")] for x in s.get("serves") or []]
    doc.add(Table(["person", "hand up", "follow", "arrive", "done", "distance at serve", "swing at arrival",
                   "swing at done", "s_min"], rows))
    checks = s.get("checks") or {}
    doc.add(Table(["check", "holds?"], [[CL.pretty(c), CL.holds_text(ok)] for c, ok in checks.items()],
                  row_cls=["pass" if ok else "fail" for ok in checks.values()]))
    doc.add(Para(f"s_min over the demo {fmt(s.get('s_min'), 4, 'N')}; path {fmt(s.get('path_length_m'), 3, 'm')}; "
                 f"largest swing {fmt(s.get('swing_deg_max'), 3, '°')}, at the end {fmt(s.get('swing_deg_final'), 3, '°')}."))
    doc.add(data_link(r.name))


def sec_fastest(doc: Doc, r: CachedResult) -> None:
    """The fastest non-sliding transport: hanging vs static table, t_min vs a_max, the rope-length
    sweep and the robust plan's planned vs simulated s*(t)."""
    s = r.summary
    rows = [[t["preset"], fmt(t["distance_m"], 3, "m"), fmt(t["a_max"], 3, "m/s²"), fmt(t["t_hanging_s"], 4, "s"),
             fmt(t["t_static_s"], 4, "s"), fmt(t["ratio_static_hanging"], 3), fmt(t["a_friction_static"], 3, "m/s²")]
            for t in s.get("table", [])]
    doc.add(Table(["preset", "distance", "acceleration limit a_max", "t_min hanging", "t_min static",
                   "static / hanging", "static tray's friction limit μ|g|"], rows,
                  caption="Fastest non-sliding rest-to-rest move, re-simulated"))
    doc.figure(lambda: F.fastest_transport(s, r.series), "fastest_transport",
               "Fastest non-sliding transport: t_min vs a_max, rope length, robust plan s*(t)",
               f"Every plan keeps the friction margin {fmt(s.get('margin_N'), 3, 'N')} at every contact in the OCP "
               "and s* >= 0 when re-simulated at dt = 0.01 s. Right: the plan robust to the CoM offset, planned s* "
               "at the OCP's evaluation points vs the simulator's.")
    rb = s.get("robust")
    if rb:
        doc.add(Table(["robust to", "models", "t_min", "nominal t_min", "price", "status"],
                      [[fmt(c["offset_m"], 3, "m"), str(c["models"]), fmt(c["t_robust_s"], 4, "s"),
                        fmt(rb["t_nominal_s"], 4, "s"), fmt(c["price_s"], 3, "s"), c["status"]] for c in rb["cases"]],
                      caption="The price of robustness to the CoM offset (paper preset, 1 m, a_max = 1)"))
    doc.add(data_link(r.name))

