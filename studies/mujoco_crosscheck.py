"""Cross-check of the friction-margin model against MuJoCo over the param-variation grid.

Every point of the ``param-variation`` grid (a, h, l sweeps on the paper preset) and variant
``static``, ``hanging``, ``hanging_lqr`` runs twice with the same controller: on
:func:`traydesign.sim.simulate` (rigid object, the friction margin ``s_min``) and on
:func:`traydesign.sim_mujoco.simulate_mujoco` (the object free to slide; its largest distance
from its initial place on the tray, ``slip_max_m``).  Beside them, ``slip_coulomb_m``: the
largest displacement of a Coulomb block (one body, friction ``mu`` times the normal force)
driven by the rigid model's own contact forces, :func:`coulomb_slip` -- exact for the static
tray while the object is on it, first order for the hanging tray (the slip does not feed back
into the swing).  Where ``s_min`` is clearly positive (above :data:`MARGIN_BAND` of the at-rest
margin ``mu m_o g / n_c``) the object must stay within the soft contact's elastic creep
(:func:`traydesign.sim_mujoco.creep_bound`); elsewhere the slip is reported in mm, with no
verdict.  Those sliding points that stay on the tray are run again at half MuJoCo's step: the
slip is converged if the two agree within 20 % or 0.05 mm
(:func:`traydesign.sim_mujoco.slip_converged`).  The tray's swing angle is compared too: its
largest value in each engine and the largest difference of the two angle histories before the
object first moves 1 mm in MuJoCo (the rigid model integrates at 10 ms with a first-order
Lie-Euler step, so the histories drift apart slowly in phase).  A static-tray slip larger than the
tray's radius means the object left the tray (``left_tray``) and fell.
"""

from __future__ import annotations

import math

import numpy as np

from traydesign.params import GRAVITY
from traydesign.parallel import pmap
from traydesign.sim import simulate
from traydesign.sim_mujoco import (CONVERGENCE_ABS_M, CONVERGENCE_REL, CREEP_TOLERANCE, NUMERICS, Numerics,
                                   creep_bound, simulate_mujoco, slip_converged)
from traydesign.study import StudyOutput

from . import param_variation as pv
from ._common import build_controller, build_system, claim, claims_table, format_table

NAME = "mujoco-crosscheck"
TITLE = "Friction margin s_min vs MuJoCo object slip over the param-variation grid"
COULOMB_SUBSTEPS = 10  #: integration steps of the Coulomb block per rigid-model step
VARIANTS = ("static", "hanging", "hanging_lqr")
MARGIN_BAND = 0.01  #: |s_min| below this fraction of the at-rest margin counts as marginal


def config(quick: bool = False) -> dict:
    base = pv.config(quick)
    # quick: the nominal point and the largest acceleration only (the test suite's report build runs it)
    grid = {"accel": [1.0, 3.0], "height": [], "length": []} if quick else base["grid"]
    return {"preset": base["preset"], "nominal": base["nominal"], "grid": grid, "variants": list(VARIANTS),
            "pv": {k: base[k] for k in ("t_acc", "t_cruise", "wait", "duration", "static_duration", "dt", "a_max")},
            "creep_tolerance": CREEP_TOLERANCE, "margin_band": MARGIN_BAND,
            "numerics": {"timestep": NUMERICS.timestep, "contact_solref": list(NUMERICS.contact_solref),
                         "rope_solref": list(NUMERICS.rope_solref)},
            "convergence": {"rel": CONVERGENCE_REL, "abs_m": CONVERGENCE_ABS_M}}


def _numerics(cfg: dict) -> Numerics:
    n = cfg.get("numerics") or {}
    return Numerics(n.get("timestep", NUMERICS.timestep), tuple(n.get("contact_solref", NUMERICS.contact_solref)),
                    tuple(n.get("rope_solref", NUMERICS.rope_solref)))


def _cases(cfg: dict) -> list[tuple[str, dict]]:
    pcfg = {**cfg["pv"], "preset": cfg["preset"], "nominal": cfg["nominal"]}
    points = sorted({pv.grid_point(pcfg, s, v) for s in pv.SWEEPS for v in cfg["grid"].get(s, [])})
    num = _numerics(cfg)
    out = []
    for p in points:
        for var in cfg["variants"]:
            label = f"{var} a={p[0]:g} h={p[1]:g} l={p[2]:g}"
            out.append((label, {**pv.point_case(pcfg, p, var), "numerics": num}))
    return out


def coulomb_slip(t: np.ndarray, f_contact: np.ndarray, mu: float, mass: float,
                 substeps: int = COULOMB_SUBSTEPS) -> float:
    """Largest displacement (m) of a Coulomb block on the tray driven by the contact forces that
    hold it rigidly.

    The block (mass ``mass``, kg) needs the tangential force ``F_t(t)`` (the sum of the rigid
    model's contact forces ``f_contact`` (N, n_c, 3), tray frame, N, in the tray plane) to move
    with the tray; friction supplies at most ``mu N(t)`` (``N`` their normal sum).  It sticks
    while ``|F_t| <= mu N``, else slides relative to the tray with ``m dv/dt = -F_t - mu N v/|v|``
    until ``v`` returns to zero; the forces are interpolated linearly between the samples ``t``
    (s) and integrated with ``substeps`` steps per sample.  Samples without contact forces (NaN:
    no solve, or the ropes went slack) count as zero force.
    """
    F = np.nansum(np.asarray(f_contact, float), axis=1)
    if len(t) < 2:
        return 0.0
    h = float(t[1] - t[0]) / substeps
    tt = np.arange(len(t) - 1) * (substeps * h)
    tt = (tt[:, None] + np.arange(substeps) * h).ravel()
    Ft = np.stack([np.interp(tt, t, F[:, i]) for i in range(2)], axis=1)
    limit = mu * np.interp(tt, t, F[:, 2])
    x, v, xmax = np.zeros(2), np.zeros(2), 0.0
    for k in range(len(tt)):
        f, lim = Ft[k], limit[k]
        fn, speed = math.hypot(f[0], f[1]), math.hypot(v[0], v[1])
        if speed == 0.0:
            if fn <= lim:
                continue
            acc = -f * (1.0 - lim / fn) / mass  # breaks away along -F_t
        else:
            acc = (-f - lim * v / speed) / mass
        v_new = v + acc * h
        if speed > 0.0 and float(v_new @ v) <= 0.0 and fn <= lim:
            v_new = np.zeros(2)  # friction stops it within the step
        x = x + 0.5 * (v + v_new) * h
        v = v_new
        xmax = max(xmax, math.hypot(x[0], x[1]))
    return xmax


def run_pair(case: dict) -> dict:
    """One case on both engines: margins, slip (MuJoCo and the Coulomb block), swing histories and
    their difference."""
    system = build_system(case)
    kw = dict(duration=case["duration"], dt=case["dt"], mode=case["mode"])
    ctrl, target, _ = build_controller(case, system)
    td = simulate(system, ctrl, target_world=target, **kw)
    mj = _mujoco(case, system, case["numerics"])
    sw_td = np.degrees(td.tray_tilt)
    sw_mj = np.degrees(mj.tray_tilt)
    moved = np.nonzero(mj.slip > CREEP_TOLERANCE)[0]
    upto = moved[0] if moved.size else len(mj.t)
    err = float(np.max(np.abs(sw_td[:upto] - sw_mj[:upto]))) if upto else 0.0
    s_rest = system.mu * system.obj.mass * GRAVITY / system.n_contacts
    return {"s_min": td.s_min, "s_rest": s_rest, "slip_max_m": mj.slip_max_m, "yaw_max_rad": mj.yaw_max_rad,
            "slip_coulomb_m": coulomb_slip(td.t, td.f_contact, system.mu, system.obj.mass),
            "creep_bound_m": creep_bound(system, case["numerics"]),
            "left_tray": bool(mj.slip_max_m > system.tray.radius),
            "swing_deg_max_traydesign": float(np.max(sw_td)), "swing_deg_max_mujoco": float(np.max(sw_mj)),
            "swing_err_deg": err, "t_moved": float(mj.t[moved[0]]) if moved.size else None,
            "wall_s": mj.meta["wall_s"]}


def _mujoco(case: dict, system, numerics: Numerics):
    ctrl, _, _ = build_controller(case, system)  # a fresh controller for each run
    return simulate_mujoco(system, ctrl, duration=case["duration"], dt=case["dt"], mode=case["mode"],
                           numerics=numerics)


def run_half_step(case: dict) -> dict:
    """MuJoCo alone at half the case's step (same contacts): the slip's convergence check."""
    num = case["numerics"].halved()
    mj = _mujoco(case, build_system(case), num)
    return {"slip_max_m": mj.slip_max_m, "yaw_max_rad": mj.yaw_max_rad, "timestep": num.timestep,
            "wall_s": mj.meta["wall_s"]}


def regime(s_min: float, s_rest: float, band: float = MARGIN_BAND) -> str:
    """``'holds'`` (s_min clearly positive), ``'slides'`` (clearly negative) or ``'marginal'``."""
    if abs(s_min) <= band * s_rest:
        return "marginal"
    return "holds" if s_min > 0 else "slides"


def run(cfg: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    cases = _cases(cfg)
    results = pmap(run_pair, [c for _, c in cases], jobs=jobs, desc=NAME, progress=progress)
    points = []
    for (label, case), r in zip(cases, results):
        sch = case["schedule"]
        points.append({"case": label, "variant": label.split()[0], "accel": sch["accel"],
                       "height": case["changes"]["height"], "length": case["changes"]["length"],
                       "s_min": r["s_min"], "regime": regime(r["s_min"], r["s_rest"], cfg["margin_band"]),
                       "slip_max_m": r["slip_max_m"], "slip_coulomb_m": r["slip_coulomb_m"],
                       "creep_bound_m": r["creep_bound_m"],
                       "yaw_max_rad": r["yaw_max_rad"], "t_moved": r["t_moved"], "left_tray": r["left_tray"],
                       "swing_deg_max_traydesign": r["swing_deg_max_traydesign"],
                       "swing_deg_max_mujoco": r["swing_deg_max_mujoco"], "swing_err_deg": r["swing_err_deg"]})
    conv = convergence(cfg, cases, points, jobs, progress)
    held = [p for p in points if p["regime"] == "holds"]
    creep_bad = [p["case"] for p in held if p["slip_max_m"] > p["creep_bound_m"]]
    creep_max = max((p["slip_max_m"] for p in held), default=None)
    swing = [p["swing_err_deg"] / p["swing_deg_max_traydesign"] for p in points
             if p["variant"] != "static" and p["swing_deg_max_traydesign"] > 0]
    summary = {"points": points, "n_points": len(points), "n_holds": len(held),
               "n_marginal": sum(p["regime"] == "marginal" for p in points),
               "creep_exceeded": creep_bad, "creep_max_m": creep_max,
               "convergence": conv,
               "swing_err_deg_max": max((p["swing_err_deg"] for p in points), default=None),
               "swing_err_rel_max": max(swing) if swing else None,
               "creep_tolerance_m": cfg["creep_tolerance"], "margin_band": cfg["margin_band"],
               "numerics": cfg.get("numerics")}
    summary["claims"] = [
        claim("MuJoCo keeps the object within the soft contact's elastic creep bound mu g tau^2 wherever s_min is "
              "clearly positive (measured: largest slip at those points, m)",
              "stays put", creep_max, None if not held else not creep_bad),
        claim("MuJoCo's slip is converged in its time step: at every sliding point still on the tray, the slip at "
              "the step and at half of it agree within 20 % or 0.05 mm (measured: largest difference as a fraction of "
              "that tolerance)", "converged", conv["worst_tolerance_used"], conv["converged"]),
        claim("both engines swing the same rigid pendulum before any slip (measured: largest swing-angle "
              "difference over the largest swing angle; holds: < 5 %)", "close", summary["swing_err_rel_max"],
              None if not swing else summary["swing_err_rel_max"] < 0.05),
    ]
    return StudyOutput(summary, {})


def convergence(cfg: dict, cases: list[tuple[str, dict]], points: list[dict], jobs: int | None = None,
                progress: bool | None = None) -> dict:
    """The slip of every point that is not clearly holding and whose object stays on the tray, at
    half MuJoCo's step: per point both slips and whether they agree
    (:func:`traydesign.sim_mujoco.slip_converged` with the configured tolerances); ``converged``
    is ``None`` when no point slides."""
    tol = cfg.get("convergence") or {"rel": CONVERGENCE_REL, "abs_m": CONVERGENCE_ABS_M}
    sel = [i for i, p in enumerate(points) if p["regime"] != "holds" and not p["left_tray"]]
    half = pmap(run_half_step, [cases[i][1] for i in sel], jobs=jobs, desc=f"{NAME} half step", progress=progress)
    num = _numerics(cfg)
    rows = []
    for i, r in zip(sel, half):
        a, b = points[i]["slip_max_m"], r["slip_max_m"]
        allowed = max(tol["rel"] * abs(b), tol["abs_m"])
        rows.append({"case": points[i]["case"], "slip_m": a, "slip_half_step_m": b, "diff_m": abs(a - b),
                     "yaw_max_rad": points[i]["yaw_max_rad"], "yaw_half_step_rad": r["yaw_max_rad"],
                     "tolerance_used": abs(a - b) / allowed if allowed > 0 else (0.0 if a == b else math.inf),
                     "converged": slip_converged(a, b, tol["rel"], tol["abs_m"])})
    return {"timestep_s": num.timestep, "half_timestep_s": num.timestep / 2, "rel": tol["rel"], "abs_m": tol["abs_m"],
            "points": rows, "worst_tolerance_used": max((r["tolerance_used"] for r in rows), default=None),
            "converged": all(r["converged"] for r in rows) if rows else None}


def table(summary: dict) -> str:
    rows = [[p["case"], p["s_min"], p["regime"], p["slip_max_m"] * 1e3, p["slip_coulomb_m"] * 1e3,
             p["swing_deg_max_traydesign"], p["swing_deg_max_mujoco"], p["swing_err_deg"]] for p in summary["points"]]
    head = format_table(["case", "s_min N", "margin", "MuJoCo slip mm", "Coulomb slip mm", "swing td deg",
                         "swing mj deg", "swing diff deg"], rows, ".4g")
    return "\n\n".join([head, convergence_table(summary["convergence"]), claims_table(summary["claims"])])


def convergence_table(conv: dict) -> str:
    """The half-step check as text: one row per sliding point and the verdict."""
    rows = [[r["case"], r["slip_m"] * 1e3, r["slip_half_step_m"] * 1e3, r["diff_m"] * 1e3, r["tolerance_used"],
             math.degrees(max(r["yaw_max_rad"], r["yaw_half_step_rad"])), "yes" if r["converged"] else "NO"]
            for r in conv["points"]]
    step, half = conv["timestep_s"] * 1e3, conv["half_timestep_s"] * 1e3
    head = format_table(["sliding point", f"slip at {step:g} ms mm", f"slip at {half:g} ms mm", "diff mm",
                         "of tolerance", "yaw max deg", "converged"], rows, ".4g") if rows else \
        "no sliding point on the tray to check"
    verdict = {None: "not checked (no sliding point)", True: "converged", False: "NOT CONVERGED"}[conv["converged"]]
    return (f"{head}\n\nslip convergence in MuJoCo's step ({step:g} ms vs {half:g} ms, within "
            f"{conv['rel'] * 100:g} % or {conv['abs_m'] * 1e3:g} mm): {verdict}")
