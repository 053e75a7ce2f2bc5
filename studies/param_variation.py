"""Friction margin s_min vs pivot acceleration a, object height h and pendulum length l
(paper Sec. VI-A, Fig. "constraint margin").

Each parameter is swept with the other two at their nominal values (a = 1 m/s^2, h = 0.1 m,
l = 0.3 m) on the paper preset (0.2 m disk, 10 cm box, mu = 0.1), for four variants:

- ``static``: tray rigidly held by the end effector; the trapezoid only.  The run stops 1 s
  after the profile ends (``static_duration``): from then on the tray is at rest with ``u = 0``,
  so ``s*`` is constant and a longer run cannot change ``s_min``.
- ``hanging``: hanging tray, no stabilizer (free swing after the profile), 16 s.
- ``hanging_lqr``: hanging tray, the LQR from t = 8 s (2 s after the profile) for 8 s.
- ``point_mass``: the limiting case, tray and object as point masses, with the LQR.

The LQR is designed for the configured length l (so the h sweep also sweeps model error).
"""

from __future__ import annotations

import numpy as np

from traydesign.parallel import pmap
from traydesign.params import GRAVITY, preset
from traydesign.study import StudyOutput

from ._common import claim, claims_table, format_table, key, run_case, with_conventions

NAME = "param-variation"
TITLE = "Friction margin s_min vs acceleration, object height and pendulum length (Sec. VI-A)"
GROUP = "paper"
ORDER = 1  #: position in 'traydesign study all' (the paper's order)

VARIANTS = ("static", "hanging", "hanging_lqr", "point_mass")
SWEEPS = ("accel", "height", "length")
#: variant -> (simulator mode, stabilizer)
_VARIANT = {"static": ("static", "none"), "hanging": ("hanging", "none"),
            "hanging_lqr": ("hanging", "lqr"), "point_mass": ("point-mass", "lqr")}


def config(quick: bool = False) -> dict:
    grid = {"accel": [0.5, 1.0, 1.5, 2.0, 2.5, 3.0], "height": [0.10, 0.15, 0.20, 0.25, 0.30],
            "length": [0.2, 0.3, 0.4, 0.5, 0.6]}
    if quick:  # still enough points for every claim to get a measured value
        grid = {"accel": [0.5, 1.0, 2.5, 3.0], "height": [0.10, 0.30], "length": [0.3, 0.6]}
    return {"preset": "paper", "nominal": {"accel": 1.0, "height": 0.10, "length": 0.30}, "grid": grid,
            "variants": list(VARIANTS), "t_acc": 2.0, "t_cruise": 2.0, "wait": 2.0, "duration": 16.0,
            "static_duration": 7.0, "dt": 0.01, "a_max": 1.0, "conventions": "exact"}


def grid_point(cfg: dict, sweep: str, value: float) -> tuple[float, float, float]:
    p = dict(cfg["nominal"])
    p[sweep] = float(value)
    return p["accel"], p["height"], p["length"]


def point_case(cfg: dict, point: tuple[float, float, float], variant: str) -> dict:
    accel, height, length = point
    mode, stab = _VARIANT[variant]
    schedule = {"kind": "paper", "accel": accel, "stabilize": stab, "t_acc": cfg["t_acc"],
                "t_cruise": cfg["t_cruise"], "wait": cfg["wait"]}
    if stab != "none":
        schedule["a_max"] = cfg["a_max"]
    return {"preset": cfg["preset"], "changes": {"height": height, "length": length}, "mode": mode,
            "schedule": schedule, "dt": cfg["dt"],
            "duration": cfg["static_duration"] if variant == "static" else cfg["duration"]}


def run(cfg: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    # the nominal point is in every sweep: simulate each distinct (point, variant) once
    points = sorted({grid_point(cfg, s, v) for s in SWEEPS for v in cfg["grid"][s]})
    tasks = [(p, var) for p in points for var in cfg["variants"]]
    cases = with_conventions(cfg, [point_case(cfg, p, var) for p, var in tasks])
    results = pmap(run_case, cases, jobs=jobs, desc=NAME, progress=progress)
    s_min = {task: r["s_min"] for task, r in zip(tasks, results)}
    summary: dict = {}
    series = {}
    for sweep in SWEEPS:
        vals = cfg["grid"][sweep]
        summary[sweep] = {key(v): {var: s_min[(grid_point(cfg, sweep, v), var)] for var in cfg["variants"]}
                          for v in vals}
        series[f"{sweep}_values"] = [float(v) for v in vals]
        for var in cfg["variants"]:
            series[f"{sweep}_{var}"] = [summary[sweep][key(v)][var] for v in vals]
    summary["nominal"] = cfg["nominal"]
    summary["mu_g"] = preset(cfg["preset"]).mu * GRAVITY
    if {"hanging", "hanging_lqr"} <= set(cfg["variants"]):
        diffs = [(abs(v["hanging_lqr"] - v["hanging"]), sweep, k) for sweep in SWEEPS
                 for k, v in summary[sweep].items()]
        d, sweep, k = max(diffs)
        summary["lqr_effect"] = {"max_abs_change": d, "at": {sweep: float(k)}}
    summary["claims"] = claims(summary, cfg)
    return StudyOutput(summary, {k: np.asarray(v, dtype=float) for k, v in series.items()})


def claims(summary: dict, cfg: dict) -> list[dict]:
    """The Sec. VI-A claims this grid can check; ``holds`` is ``None`` where it cannot tell."""
    out = []
    acc = {float(k): v for k, v in summary["accel"].items()}
    hgt = {float(k): v for k, v in summary["height"].items()}
    lng = {float(k): v for k, v in summary["length"].items()}
    mu_g = summary["mu_g"]
    vars_ = cfg["variants"]

    if "static" in vars_:
        viol = sorted(a for a, v in acc.items() if v["static"] < 0)
        expect = sorted(a for a in acc if a > mu_g)
        out.append(claim(f"static tray violates (s_min < 0) for every a > mu|g| = {mu_g:.3f} m/s^2 and only "
                         "then (measured: smallest violating a of the grid, m/s^2)", mu_g,
                         viol[0] if viol else None, viol == expect))
    if "hanging_lqr" in vars_:
        bad = sorted(a for a, v in acc.items() if v["hanging_lqr"] < 0)
        first = bad[0] if bad else None
        out.append(claim("hanging tray with LQR feasible through a = 2.5, first violates at a = 3 m/s^2 "
                         "(measured: smallest violating a, m/s^2)", 3.0, first,
                         first == 3.0 if 3.0 in acc else None))
        if 0.3 in hgt:
            s = hgt[0.3]["hanging_lqr"]
            out.append(claim("hanging tray (LQR) margin still positive at h = 0.30 m, a = 1 (s_min, N)",
                             "> 0", s, s > 0))
    for var in ("hanging", "hanging_lqr"):
        if var not in vars_:
            continue
        hs = [hgt[h][var] for h in sorted(hgt)]
        if len(hs) > 1:
            out.append(claim(f"{var} margin decreases as h increases (measured: s_min(h_max) - s_min(h_min), N; "
                             "holds: every step decreases)", "< 0", hs[-1] - hs[0],
                             all(b < a for a, b in zip(hs, hs[1:]))))
        ls = [lng[x][var] for x in sorted(lng)]
        if len(ls) > 1:
            ups = sum(b > a for a, b in zip(ls, ls[1:])) / (len(ls) - 1)
            out.append(claim(f"a longer pendulum typically raises the {var} margin (measured: fraction of "
                             "length steps that raise s_min; holds: > 1/2 and s_min(l_max) > s_min(l_min))",
                             "typically", ups, ups > 0.5 and ls[-1] > ls[0]))
    if "static" in vars_ and "hanging_lqr" in vars_:
        pts = [v for d in (acc, hgt) for v in d.values()]
        above = sum(v["hanging_lqr"] > v["static"] for v in pts) / len(pts)
        out.append(claim("hanging tray (LQR) margin above the static tray's across the a and h sweeps "
                         "(measured: fraction of grid points)", 1.0, above, above == 1.0))
        if 1.0 in acc and len(hgt) > 1:
            st = [v["static"] for v in hgt.values()]
            spread = max(st) - min(st)
            out.append(claim("static violation independent of h and present at a = 1 (measured: spread of "
                             "static s_min over h, N; holds: < 1e-6 N and all < 0)", 0.0, spread,
                             spread < 1e-6 and max(st) < 0))
    if "hanging" in vars_ and "hanging_lqr" in vars_:
        pts = [v for d in (acc, hgt, lng) for v in d.values() if v["hanging"] > 0]
        rel = max(abs(v["hanging_lqr"] - v["hanging"]) / v["hanging"] for v in pts) if pts else None
        out.append(claim("swing attenuation changes the margin little (measured: largest |s_lqr - s_none| / "
                         "s_none where the unstabilized tray is feasible; holds: < 0.2)", "minimal", rel,
                         None if rel is None else rel < 0.2))
    if "point_mass" in vars_:
        pm = min(v["point_mass"] for d in (acc, hgt, lng) for v in d.values())
        out.append(claim("point-mass limiting case never slides (smallest point-mass s_min, N)", ">= 0", pm,
                         pm >= 0))
    return out


def table(summary: dict) -> str:
    parts = []
    for sweep, unit in (("accel", "a m/s^2"), ("height", "h m"), ("length", "l m")):
        rows = [[k] + [v.get(var) for var in VARIANTS] for k, v in summary[sweep].items()]
        parts.append(format_table([unit] + [f"s_min {v}" for v in VARIANTS], rows, ".4f"))
    parts.append(claims_table(summary["claims"]))
    return "\n\n".join(parts)
