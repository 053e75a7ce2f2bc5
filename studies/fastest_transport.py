"""The fastest non-sliding transport: hanging vs static tray, rope length, price of robustness.

For every preset, tray, distance and acceleration bound: the minimum time of a rest-to-rest
move that keeps the friction margin ``s_req`` at every contact
(:func:`traydesign.planner.plan`, re-simulated on the full simulator before it counts),
and the ratio static / hanging.  Then the rope length sweep of the paper preset at the largest
``a_max`` (which constraints bind: the acceleration bound or the friction cone), and the plan
robust to a CoM offset of ``R`` against the nominal one, with the robust plan's planned and
simulated ``s*(t)``.
"""

from __future__ import annotations


import numpy as np

from traydesign.parallel import pmap
from traydesign.params import preset
from traydesign.planner import DEFAULT_MARGIN, PlanRequest, TrayKind, plan
from traydesign.planner.accept import replay_rigid
from traydesign.planner.model import displaced, static_closed_form, static_friction_limit
from traydesign.study import StudyOutput

from ._common import claim, claims_table, format_table

NAME = "fastest-transport"
TITLE = "Fastest non-sliding transport: hanging vs static tray, rope length, robustness to the CoM offset"

CLOSED_FORM_TOL = 5e-3  #: relative
BIND_TOL = 1e-3  #: N or m/s^2: a constraint within this of its bound counts as binding


def config(quick: bool = False) -> dict:
    if quick:
        return {"presets": ["paper"], "distances": [1.0], "a_max": [1.0, 3.0], "margin": DEFAULT_MARGIN,
                "intervals": 24, "lengths": [0.3, 0.6], "sweep_a_max": 3.0, "sweep_distance": 1.0,
                "robust": None}
    return {"presets": ["paper", "cup", "bottle"], "distances": [1.0, 3.0], "a_max": [1.0, 2.0, 3.0],
            "margin": DEFAULT_MARGIN, "intervals": 40, "lengths": [0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
            "sweep_a_max": 3.0, "sweep_distance": 1.0,
            "robust": {"preset": "paper", "distance": 1.0, "a_max": 1.0, "intervals": 30,
                       # (offset m, displaced models): 5 cm along the move (the scoreboard's offset), and
                       # 5 cm in 4 and in 8 directions around the nominal place
                       "cases": [[0.05, 2], [0.05, 4], [0.05, 8]]}}


def _plan_task(args: tuple) -> dict:
    name, tray, distance, a_max, margin, n, length, robust, dirs = args
    kind = TrayKind(tray)  # the config names the tray
    system = preset(name, tray=tray)
    if length is not None:
        system = system.with_(length=length)
    try:
        answer = plan(PlanRequest(system, distance, kind, a_max=a_max, margin=margin, n=n, robust_offset=robust,
                                  directions=dirs))
    except ValueError as exc:
        return {"status": "refused", "message": str(exc), "t_min_s": None}
    out = answer.summary()
    out["closed_form_s"] = (static_closed_form(system, distance, a_max, margin) if kind == TrayKind.STATIC else None)
    out["a_friction_static"] = static_friction_limit(preset(name, tray="static").with_(
        **({} if length is None else {"length": length})), margin)
    s = answer.s_planned
    out["accel_bound_fraction"] = (float(np.mean(np.abs(answer.accel) >= a_max - BIND_TOL)) if answer.accel.size
                                   else None)
    out["friction_bound_fraction"] = float(np.mean(np.min(s, axis=0) <= margin + BIND_TOL)) if s.size else None
    out["series"] = {}
    if robust and s.size:
        res = replay_rigid(system, answer.u_world, answer.interval, kind)
        worst = int(np.argmin(np.min(s, axis=1)))  # the model with the least planned margin
        res_w = replay_rigid(displaced(system, *answer.offsets[worst]), answer.u_world, answer.interval, kind)
        out["series"] = {"t_planned": answer.t_nodes, "s_planned": s[worst], "s_planned_nominal": s[0],
                         "t_sim": res.t, "s_sim": res.s_star, "t_sim_worst": res_w.t, "s_sim_worst": res_w.s_star}
        out["worst_offset_m"] = list(answer.offsets[worst])
    return out


def run(cfg: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    grid = [(p, tray, d, a, cfg["margin"], cfg["intervals"], None, 0.0, 4)
            for p in cfg["presets"] for tray in ("hanging", "static") for d in cfg["distances"] for a in cfg["a_max"]]
    sweep = [("paper", "hanging", cfg["sweep_distance"], cfg["sweep_a_max"], cfg["margin"], cfg["intervals"], ell, 0.0, 4)
             for ell in cfg["lengths"]]
    rob = cfg.get("robust")
    robust = [] if not rob else [(rob["preset"], "hanging", rob["distance"], rob["a_max"], cfg["margin"],
                                  rob["intervals"], None, r, nd) for r, nd in [(0.0, 4)] + list(rob["cases"])]
    # the robust plans first: they take the longest, and a map's last tasks leave cores idle
    outs = pmap(_plan_task, robust + grid + sweep, jobs=jobs, desc=NAME, progress=progress)
    outs = outs[len(robust):] + outs[:len(robust)]
    series = {}
    rows = []
    for args, o in zip(grid, outs[:len(grid)]):
        o.pop("series", None)
        rows.append({"preset": args[0], "tray": args[1], "distance_m": args[2], "a_max": args[3], **o})
    table_rows = []
    for p in cfg["presets"]:
        for d in cfg["distances"]:
            for a in cfg["a_max"]:
                h = next(r for r in rows if (r["preset"], r["tray"], r["distance_m"], r["a_max"]) == (p, "hanging", d, a))
                s = next(r for r in rows if (r["preset"], r["tray"], r["distance_m"], r["a_max"]) == (p, "static", d, a))
                ok = h["t_min_s"] is not None and s["t_min_s"] is not None
                table_rows.append({"preset": p, "distance_m": d, "a_max": a, "t_hanging_s": h["t_min_s"],
                                   "t_static_s": s["t_min_s"], "ratio_static_hanging": s["t_min_s"] / h["t_min_s"] if ok else None,
                                   "a_friction_static": s["a_friction_static"], "accepted": bool(h.get("accepted") and s.get("accepted"))})
    sweep_rows = []
    for args, o in zip(sweep, outs[len(grid):len(grid) + len(sweep)]):
        o.pop("series", None)
        sweep_rows.append({"length_m": args[6], "t_min_s": o["t_min_s"], "accepted": o.get("accepted"),
                           "accel_bound_fraction": o.get("accel_bound_fraction"),
                           "friction_bound_fraction": o.get("friction_bound_fraction"), "status": o["status"]})
    robust_out = None
    if robust:
        nom, *cases = outs[len(grid) + len(sweep):]
        nom.pop("series", None)
        robust_out = {"t_nominal_s": nom["t_min_s"], "cases": []}
        for i, ((r, nd), rb) in enumerate(zip(rob["cases"], cases)):
            for k, v in rb.pop("series", {}).items():
                if i == 0:  # the planned vs simulated s*(t) of the first case
                    series[f"robust__{k}"] = np.asarray(v, float)
            robust_out["cases"].append({
                "offset_m": r, "models": 1 + nd, "t_robust_s": rb["t_min_s"],
                "price_s": (rb["t_min_s"] - nom["t_min_s"]) if (rb["t_min_s"] and nom["t_min_s"]) else None,
                "accepted": rb.get("accepted"), "status": rb["status"], "s_min_planned": rb.get("s_min_planned"),
                "s_min_simulated": rb.get("s_min_simulated"), "solve_s": rb.get("solve_s"),
                "message": rb.get("message")})
    fastest_l = min((r for r in sweep_rows if r["t_min_s"]), key=lambda r: r["t_min_s"], default=None)
    statics = [r for r in rows if r["tray"] == "static" and r["t_min_s"] is not None]
    cf_err = max((abs(r["t_min_s"] / r["closed_form_s"] - 1) for r in statics), default=None)
    above = [t for t in table_rows if t["a_max"] > t["a_friction_static"] and t["ratio_static_hanging"] is not None]
    worst = min((t["ratio_static_hanging"] for t in above), default=None)
    summary = {"grid": rows, "table": table_rows, "length_sweep": sweep_rows, "robust": robust_out,
               "fastest_length_m": None if fastest_l is None else fastest_l["length_m"], "margin_N": cfg["margin"]}
    summary["claims"] = [
        claim(f"the static tray's t_min equals 2 sqrt(D / a_eff) (largest relative error; holds: <= "
              f"{CLOSED_FORM_TOL:g})", 0.0, cf_err, cf_err is not None and cf_err <= CLOSED_FORM_TOL),
        claim("the hanging tray is faster than the static one wherever a_max exceeds the static friction limit "
              "(smallest t_static / t_hanging there)", "> 1", worst, None if worst is None else worst > 1),
    ]
    return StudyOutput(summary, series)


def table(summary: dict) -> str:
    rows = [[t["preset"], t["distance_m"], t["a_max"], t["t_hanging_s"], t["t_static_s"], t["ratio_static_hanging"],
             t["a_friction_static"]] for t in summary["table"]]
    out = [format_table(["preset", "D m", "a_max", "t hanging s", "t static s", "static/hanging", "a_fric static"], rows)]
    out.append("")
    out.append(format_table(["l m", "t_min s", "|a| = a_max", "s* at margin"],
                            [[r["length_m"], r["t_min_s"], r["accel_bound_fraction"], r["friction_bound_fraction"]]
                             for r in summary["length_sweep"]]))
    if summary.get("fastest_length_m") is not None:
        out.append(f"fastest rope length: {summary['fastest_length_m']:g} m")
    rb = summary.get("robust")
    if rb:
        out.append("")
        out.append(format_table(["robust to", "models", "t s", "nominal t s", "price s", "status", "s_min sim N"],
                                [[f"{100 * c['offset_m']:g} cm", c["models"], c["t_robust_s"], rb["t_nominal_s"],
                                  c["price_s"], c["status"], c["s_min_simulated"]] for c in rb["cases"]]))
    out += ["", claims_table(summary["claims"])]
    return "\n".join(out)
