"""Controller scoreboard: LQR vs MPC vs ruckig anti-swing moves vs planned minimum-time moves on
equal terms, against the minimum-time bound of each task.

Every candidate of :mod:`traydesign.controllers.candidates` runs every scenario on the full
simulator (contact SOCP each step).  The bound of a scenario is the minimum-time rest-to-rest
transport (:func:`traydesign.ocp.min_time_transport`) with the true parameters: the spherical
pendulum of the true system's equivalent length, from the scenario's initial swing.

Scenarios (``-1m`` / ``-3m`` distances):

* ``nominal``       the paper's tray and 10 cm box, ideal 25 Hz loop;
* ``offset-5cm``    the object 5 cm off the tray centre along x (unmodelled: the controllers
  believe the nominal system);
* ``length-20pct`` / ``length+20pct``  every model length of the controllers 20 % short / long;
* ``height-30cm``   a 0.30 m tall box (known to the controllers);
* ``disturbed-10deg`` the tray starts swinging: tilted 10 degrees about y, at rest;
* ``hardware``      velocity-controlled base at 25 Hz, tray position measured with 1 mm noise,
  tray position and velocity estimated by the estimator
  :data:`traydesign.controllers.measurement.ESTIMATOR_RULE` picks among its families -- finite
  differences with exponential or Holt smoothing, and the steady-state Kalman filter of the
  linearized swing driven by the known pivot acceleration -- by the worst noise-plus-lag error
  over the swing frequencies of rope lengths 0.8-1.2 times the model's (no closed-loop number);
  the same for every candidate and reported in the summary.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from traydesign.controllers.candidates import (CANDIDATES, FASTEST_CANDIDATES, FASTEST_ROBUST_OFFSET, PARTS,
                                               ControllerModel, Task, believed_system, build, hardware_estimator,
                                               wrap_loop)
from traydesign.controllers.measurement import (ESTIMATOR_RULE, Estimator, KalmanEstimator, choose_estimator,
                                               estimator_from)
from traydesign.controllers.mpc import REST_POSITION, REST_SPEED
from traydesign.controllers.shaping import (MotionLimits, plan_key, remember_plan, solve_planned_move,
                                            swing_period)
from traydesign.fastest import hanging_rotation, move_key, remember_move, solve_grid_move
from traydesign.ocp import equivalent_length, min_time_transport
from traydesign.params import preset
from traydesign.parallel import pmap
from traydesign.sim import simulate, so3_exp
from traydesign.study import StudyOutput

NAME = "controllers"
TITLE = "Controller scoreboard: LQR, MPC, ruckig and planned moves vs the minimum-time bound"

#: scenario kind -> (system changes, model length scale, model knows the change, initial tilt deg, loop)
KINDS: dict[str, dict[str, Any]] = {
    "nominal": {},
    "offset-5cm": {"changes": {"offset_x": 0.05}, "modelled": False},
    "length-20pct": {"length_scale": 0.8},
    "length+20pct": {"length_scale": 1.2},
    "height-30cm": {"changes": {"height": 0.30}},
    "disturbed-10deg": {"tilt_deg": 10.0},
    "hardware": {"loop": "hardware"},
}

SETTLE_SPEED = REST_SPEED  #: m/s (0.01), tray CoM speed relative to the pivot
SETTLE_POSITION = REST_POSITION  #: m (0.01), horizontal pivot distance from the target
SETTLE_HOLD = 1.0  #: s, the settled condition must hold at least this long before the run ends
RULE = ("A scenario passes if the candidate settles (tray CoM speed relative to the pivot < 1 cm/s and pivot "
        "within 1 cm of the target from task_time to the end of the run, task_time at least 1 s before the "
        "end), keeps s_min >= 0 (required only in scenarios where some candidate keeps it) and ends with the "
        "pivot < 1 cm from the target.  Winner: the candidate passing every scenario with the lowest "
        "worst-case task_time / bound (ties: lower nominal ratio); if none passes all, the fewest failed "
        "scenarios, then the lowest worst-case ratio over the scenarios it passes.")


#: candidates the scoreboard runs only when asked (``config(opt_in=...)``, ``traydesign study
#: controllers --opt-in NAME``): the nonlinear MPC ties the linear one in every scenario and took
#: most of the study's time (a nonlinear program per control step); the robust non-sliding plan +
#: MPC needs 8 robust contact-force OCPs (one per belief and distance) of 0.5-3 min of IPOPT each,
#: against about 17 s for the rest of the study
OPT_IN = ("mpc-nl",) + FASTEST_CANDIDATES
#: ``traydesign study controllers`` options (see :func:`config`)
OPTIONS = ("opt_in",)


def config(quick: bool = False, opt_in: tuple[str, ...] = ()) -> dict:
    """Everything that determines the scoreboard.  ``quick``: 4 candidates x 2 scenarios, short runs.
    ``opt_in``: candidates of :data:`OPT_IN` to run too (e.g. ``("fastest+mpc",)``)."""
    if isinstance(opt_in, str) or not all(isinstance(c, str) for c in opt_in):
        raise ValueError(f"opt_in: expected a list of candidate names, got {opt_in!r}")
    bad = sorted(set(opt_in) - set(OPT_IN))
    if bad:
        raise ValueError(f"opt_in: {bad[0]!r} is not an opt-in candidate (choose from {', '.join(OPT_IN)})")
    extra = [c for c in OPT_IN if c in opt_in]
    limits = {"v_max": 1.0, "a_max": 1.0, "j_max": 5.0}
    if quick:
        return {"preset": "paper", "limits": limits, "control_period": 0.04, "dt": 0.01,
                "candidates": ["lqr", "mpc", "ruckig-zv", "mintime+mpc"] + extra,
                "kinds": ["nominal", "length+20pct"],
                "distances": [1.0], "duration": {"1": 8.0}, "ocp_n": 60, "mpc_horizon": 1.0, "seed": 0,
                "noise_std": 1e-3, "estimator": "rule", "series": False}
    return {"preset": "paper", "limits": limits, "control_period": 0.04, "dt": 0.01,
            "candidates": [c for c in CANDIDATES if c not in OPT_IN] + extra,
            "kinds": list(KINDS), "distances": [1.0, 3.0],
            "duration": {"1": 12.0, "3": 14.0}, "ocp_n": 120, "mpc_horizon": 2.0, "seed": 0,
            "noise_std": 1e-3, "estimator": "rule", "series": True}


def estimator_of(cfg: dict) -> Estimator | KalmanEstimator:
    """The hardware loop's estimator: ``"rule"`` (chosen by ESTIMATOR_RULE for the preset, noise
    and control period of ``cfg``) or a dict of estimator fields (:func:`estimator_from`: an
    :class:`Estimator`, or a :class:`KalmanEstimator` for ``kind`` ``'kalman'``); an old
    config's ``smoothing`` alone means the exponential smoothing of that weight."""
    spec = cfg.get("estimator", "rule" if "smoothing" not in cfg else {"kind": "ema", "alpha": cfg["smoothing"]})
    if spec == "rule":
        return hardware_estimator(cfg["noise_std"], cfg["control_period"], cfg["preset"])
    if not isinstance(spec, dict):
        raise ValueError(f"estimator must be 'rule' or a dict of estimator fields, got {spec!r}")
    return estimator_from(spec)


def estimator_report(cfg: dict) -> dict:
    """The chosen estimator and, per family, its best member and the previous ema(0.3): noise,
    gain, lag and RMS error at the settle speed (SI units)."""
    omega = 2 * math.pi / swing_period(preset(cfg["preset"]), (1.0, 0.0, 0.0))
    _, table = choose_estimator(cfg["noise_std"], cfg["control_period"], omega, SETTLE_SPEED)
    est = estimator_of(cfg)
    return {"chosen": est.summary(cfg["noise_std"], cfg["control_period"], omega, SETTLE_SPEED),
            "rule": ESTIMATOR_RULE, "families": table}


def scenario_name(kind: str, distance: float) -> str:
    return f"{kind}-{distance:g}m"


def _scenario(cfg: dict, kind: str, distance: float) -> dict:
    spec = KINDS[kind]
    base = preset(cfg["preset"])
    true = base.with_(**spec.get("changes", {}))
    believed = true if spec.get("modelled", True) else base
    tilt = math.radians(spec.get("tilt_deg", 0.0))
    rotvec, rest_xy = calibrated_start(true, None if tilt == 0 else np.array([0.0, tilt, 0.0]))
    return {"name": scenario_name(kind, distance), "kind": kind, "distance": distance, "system": true,
            "model": ControllerModel(believed, spec.get("length_scale", 1.0), rest_xy),
            "rotvec": rotvec, "loop": spec.get("loop", "ideal"), "duration": cfg["duration"][f"{distance:g}"]}


def calibrated_start(system, tilt_rotvec=None) -> tuple[np.ndarray | None, tuple[float, float]]:
    """Where a run on the true ``system`` starts and what a calibration at rest measured first:
    the initial tray rotation vector (rad; ``None`` if level) -- the hanging equilibrium (an
    object off the centre tilts the tray at rest), tilted further by ``tilt_rotvec`` (a
    disturbance, world frame) -- and the tray centre's horizontal offset from the pivot at that
    rest (m, world frame: the candidates' ``ControllerModel.tray_rest_xy``)."""
    rest = Rotation.from_matrix(hanging_rotation(system))
    start = rest if tilt_rotvec is None else Rotation.from_rotvec(np.asarray(tilt_rotvec, float)) * rest
    rotvec = start.as_rotvec()
    rest_xy = (rest.as_matrix() @ np.asarray(system.tray_body.c, float))[:2]
    clean = tuple(float(v) if abs(v) > 1e-12 else 0.0 for v in rest_xy)  # a centred object: exactly level
    return (rotvec if np.any(np.abs(rotvec) > 1e-15) else None), clean


def _bound_key(sc: dict) -> tuple:
    rv = sc["rotvec"]
    return (round(equivalent_length(sc["system"]), 12), sc["distance"], None if rv is None else tuple(rv))


def _bound_task(args: tuple) -> dict:
    (length, distance, rotvec), system_dict_c, lim, n = args
    delta0 = np.array([0.0, 0.0, -1.0])
    if rotvec is not None:
        c = np.asarray(system_dict_c, float)
        delta0 = so3_exp(np.asarray(rotvec)) @ (c / np.linalg.norm(c))
    res = min_time_transport(length, distance, lim["a_max"], lim["v_max"], delta0=delta0, n=n,
                             hessian="limited-memory")  # only T is used
    return {"T": res.T, "success": res.success, "status": res.status, "violation": res.info["max_violation"]}


def settle_time(t: np.ndarray, rel_speed: np.ndarray, pivot_error: np.ndarray,
                hold: float = SETTLE_HOLD) -> float | None:
    """First time from which ``rel_speed < SETTLE_SPEED`` and ``pivot_error < SETTLE_POSITION``
    hold to the end of the run (s); ``None`` if they do not hold for the last ``hold`` s."""
    ok = (rel_speed < SETTLE_SPEED) & (pivot_error < SETTLE_POSITION)
    bad = np.nonzero(~ok)[0]
    ts = float(t[0]) if not bad.size else (float(t[bad[-1] + 1]) if bad[-1] + 1 < len(t) else None)
    if ts is None or ts > t[-1] - hold + 1e-9:
        return None
    return ts


def peak_swing_deg(rotvec: np.ndarray) -> float:
    """Largest tilt of the tray's normal from vertical along the run (degrees)."""
    from scipy.spatial.transform import Rotation

    czz = Rotation.from_rotvec(rotvec).as_matrix()[:, 2, 2]
    return float(np.degrees(np.max(np.arccos(np.clip(czz, -1.0, 1.0)))))


def _plan_task(args: tuple):
    return solve_planned_move(*args)


def _plan_args(cfg: dict, sc: dict) -> tuple:
    """The arguments of the minimum-time plan a ``mintime*`` candidate needs in scenario ``sc``
    (:func:`~traydesign.controllers.shaping.solve_planned_move`)."""
    return sc["distance"], MotionLimits(**cfg["limits"]), sc["model"].period, cfg["control_period"]


def _fastest_args(cfg: dict, sc: dict) -> tuple:
    """The arguments of the robust non-sliding plan a ``fastest*`` candidate needs in ``sc``
    (:func:`traydesign.fastest.solve_grid_move`)."""
    return (believed_system(sc["model"]), sc["distance"], MotionLimits(**cfg["limits"]), cfg["control_period"],
            FASTEST_ROBUST_OFFSET)


def _fastest_task(args: tuple):
    """The plan, or the one-line reason there is none (the candidate then fails its scenarios)."""
    try:
        return solve_grid_move(*args)
    except ValueError as exc:
        return str(exc)


def _prep_task(job: tuple):
    """One piece of work before the runs: ``("bound" | "plan" | "fastest", args)``."""
    kind, args = job
    return {"bound": _bound_task, "plan": _plan_task, "fastest": _fastest_task}[kind](args)


def _run_task(args: tuple) -> dict:
    cand, sc, cfg, plan = args
    lim = MotionLimits(**cfg["limits"])
    task = Task(sc["distance"], lim, cfg["control_period"])
    if isinstance(plan, str):  # no accepted non-sliding plan for this belief: nothing to run
        return {"metrics": {"task_time": None, "peak_swing_deg": None, "s_min": None, "peak_accel": None,
                            "peak_speed": None, "final_pivot_error": None, "compute_us": None, "t_arrival": None,
                            "note": plan}, "series": {}}
    if plan is not None and PARTS[cand][0] == "fastest":
        remember_move(plan, *_fastest_args(cfg, sc))
    elif plan is not None:  # solved once by run(); the worker reuses it instead of solving again
        remember_plan(plan, *_plan_args(cfg, sc))
    ctrl, info = build(cand, task, sc["model"], {"horizon": cfg["mpc_horizon"]})
    outer, timed = wrap_loop(ctrl, sc["loop"], task, seed=cfg["seed"], noise_std=cfg["noise_std"],
                             estimator=estimator_of(cfg))
    res = simulate(sc["system"], outer, duration=sc["duration"], dt=cfg["dt"], initial_rotvec=sc["rotvec"],
                   target_world=task.target_world)
    out = transport_metrics(res, task, timed, info)
    series = {}
    if cfg.get("series") and sc["kind"] == "nominal":
        key = f"{cand}__{sc['name']}"
        series = {f"{key}__t": res.t, f"{key}__v_tray": res.v_tray[:, 0], f"{key}__v_pivot": res.r_dot[:, 0]}
    return {"metrics": out, "series": series}


def transport_metrics(res, task: Task, timed, info: dict) -> dict:
    """The scoreboard's metrics of one transport run ``res`` (a SimResult) of ``task``:
    ``task_time`` (s, :func:`settle_time`, None if never settled), ``s_min`` (N),
    ``final_pivot_error`` (m), peak swing (deg), accel (m/s^2), speed (m/s), the median
    controller compute time (us, from the :class:`~traydesign.controllers.candidates.Timed`
    layer) and ``t_arrival`` (s, from the candidate's ``info``)."""
    err = np.linalg.norm(res.r[:, :2] - task.target_world[:2], axis=1)
    rel = res.relative_tray_speed()
    return {"task_time": settle_time(res.t, rel, err), "peak_swing_deg": peak_swing_deg(res.rotvec),
            "s_min": res.s_min, "peak_accel": float(np.max(np.linalg.norm(res.u, axis=1))),
            "peak_speed": float(np.max(np.linalg.norm(res.r_dot[:, :2], axis=1))),
            "final_pivot_error": res.pivot_error_final, "compute_us": timed.median_us,
            "t_arrival": info["t_arrival"]}


def _safe(metrics: dict) -> bool:
    return metrics["s_min"] is not None and metrics["s_min"] >= 0


def qualifies(metrics: dict, need_safe: bool = True) -> bool:
    """One scenario passes: settled, ``s_min >= 0`` (if ``need_safe``) and final error < 1 cm."""
    return (metrics["task_time"] is not None and (_safe(metrics) or not need_safe)
            and metrics["final_pivot_error"] is not None and metrics["final_pivot_error"] < SETTLE_POSITION)


def infeasible_scenarios(results: dict, scenarios: list[str]) -> list[str]:
    """Scenarios in which no candidate keeps ``s_min >= 0``."""
    return [s for s in scenarios if not any(_safe(results[c][s]) for c in results)]


def pick_winner(results: dict, scenarios: list[str]) -> str:
    """The winner by :data:`RULE`."""
    unsafe_all = set(infeasible_scenarios(results, scenarios))

    def key(cand):
        res = results[cand]
        ok = {s: qualifies(res[s], s not in unsafe_all) for s in scenarios}
        ratios = [res[s]["ratio_to_bound"] for s in scenarios if ok[s]]
        nominal = [res[s]["ratio_to_bound"] for s in scenarios if s.startswith("nominal") and ok[s]]
        return (sum(not v for v in ok.values()), max(ratios) if ratios else math.inf,
                max(nominal) if nominal else math.inf)

    return min(results, key=key)


def run(config: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    lim = config["limits"]
    scenarios = [_scenario(config, k, d) for d in config["distances"] for k in config["kinds"]]
    keys = {}
    for sc in scenarios:
        keys.setdefault(_bound_key(sc), sc)
    btasks = [(k, tuple(sc["system"].combined_body.c), lim, config["ocp_n"]) for k, sc in keys.items()]
    # plans solved once per (distance, belief) and handed to the runs that need them; bounds and
    # plans in one map, the slowest kind first, so that neither waits for the other's stragglers
    planned = [c for c in config["candidates"] if PARTS[c][0] == "mintime"]
    pargs = {plan_key(*_plan_args(config, sc)): _plan_args(config, sc) for sc in scenarios} if planned else {}
    fast = [c for c in config["candidates"] if PARTS[c][0] == "fastest"]
    fargs = {move_key(*_fastest_args(config, sc)): _fastest_args(config, sc) for sc in scenarios} if fast else {}
    prep = ([("fastest", a) for a in fargs.values()] + [("plan", a) for a in pargs.values()]
            + [("bound", a) for a in btasks])
    done = iter(pmap(_prep_task, prep, jobs=jobs, desc="plans and bounds", progress=progress))
    fplans = {k: next(done) for k in fargs}
    plans = {k: next(done) for k in pargs}
    bres = {k: next(done) for k in keys}
    bounds = {sc["name"]: bres[_bound_key(sc)]["T"] for sc in scenarios}

    def plan_of(c, sc):
        if c in fast:
            return fplans[move_key(*_fastest_args(config, sc))]
        return plans[plan_key(*_plan_args(config, sc))] if c in planned else None

    runs = [(c, sc, config, plan_of(c, sc)) for c in config["candidates"] for sc in scenarios]
    outs = pmap(_run_task, runs, jobs=jobs, desc="controllers", progress=progress)
    results: dict[str, dict[str, dict]] = {c: {} for c in config["candidates"]}
    series: dict[str, np.ndarray] = {}
    for (c, sc, _, _), o in zip(runs, outs):
        m = o["metrics"]
        m["ratio_to_bound"] = None if m["task_time"] is None else m["task_time"] / bounds[sc["name"]]
        results[c][sc["name"]] = m
        series.update(o["series"])
    names = [sc["name"] for sc in scenarios]
    summary = {"bounds": bounds, "candidates": list(config["candidates"]), "scenarios": names,
               "results": results, "winner": pick_winner(results, names), "rule": RULE,
               "estimator": estimator_report(config)}
    return StudyOutput(summary, series)


def goal(summary: dict) -> dict:
    """The scoreboard's goal for the winner: nominal ratio <= 1.3, s_min >= 0 (in every scenario where
    some candidate achieves it) and final error < 1 cm everywhere."""
    res = summary["results"][summary["winner"]]
    nominal = [res[s]["ratio_to_bound"] for s in summary["scenarios"] if s.startswith("nominal")]
    ratio_ok = all(r is not None and r <= 1.3 for r in nominal)
    waived = set(infeasible_scenarios(summary["results"], summary["scenarios"]))
    safe = all(res[s]["s_min"] is not None and res[s]["s_min"] >= 0 for s in summary["scenarios"]
               if s not in waived)
    accurate = all(res[s]["final_pivot_error"] is not None and res[s]["final_pivot_error"] < 0.01
                   for s in summary["scenarios"])
    return {"nominal_ratio_le_1.3": ratio_ok, "s_min_ge_0": safe, "error_lt_1cm": accurate,
            "met": ratio_ok and safe and accurate}


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def table(summary: dict) -> str:
    """Ratio to the bound per candidate and scenario (``-``: did not settle), then the winner."""
    scen = summary["scenarios"]
    w = max(8, max(len(s) for s in scen))
    lines = ["task time / bound (- : never settled; * : s_min < 0 or final error >= 1 cm)"]
    # the scenario names as everywhere else, one block of columns per task distance
    blocks: dict[str, list[str]] = {}
    for s in scen:
        blocks.setdefault(s.rsplit("-", 1)[-1] if s[-1:] == "m" else "", []).append(s)
    for cols in blocks.values():
        lines += ["", "bound (s)      " + " ".join(f"{s:>{w}}" for s in cols),
                  " " * 15 + " ".join(f"{summary['bounds'][s]:>{w}.3f}" for s in cols)]
        for c in summary["candidates"]:
            cells = []
            for s in cols:
                m = summary["results"][c][s]
                cell = _fmt(m["ratio_to_bound"], ".2f")
                if not (m["s_min"] is not None and m["s_min"] >= 0 and m["final_pivot_error"] is not None
                        and m["final_pivot_error"] < 0.01):
                    cell += "*"
                cells.append(f"{cell:>{w}}")
            lines.append(f"{c:14s} " + " ".join(cells))
    lines += ["", "per candidate: worst s_min (N), worst final error (mm), peak swing (deg), median compute (us)"]
    for c in summary["candidates"]:
        rs = [summary["results"][c][s] for s in scen]
        smin = min((r["s_min"] for r in rs if r["s_min"] is not None), default=None)
        err = max((r["final_pivot_error"] for r in rs if r["final_pivot_error"] is not None), default=None)
        sw = max((r["peak_swing_deg"] for r in rs if r["peak_swing_deg"] is not None), default=math.nan)
        cu = float(np.median([r["compute_us"] for r in rs if r["compute_us"] is not None] or [math.nan]))
        lines.append(f"{c:14s} s_min {_fmt(smin, '.4f'):>8}  err {_fmt(None if err is None else 1e3 * err, '.2f'):>8}"
                     f"  swing {sw:6.2f}  compute {cu:8.1f}")
    g = goal(summary)
    lines += ["", "no candidate keeps s_min >= 0 in: " + (", ".join(infeasible_scenarios(
        summary["results"], scen)) or "-")]
    est = summary.get("estimator")
    if est:
        ch = est["chosen"]
        lines.append(f"hardware estimator: {ch['estimator']}: velocity noise {1e3 * ch['velocity_noise']:.2f} mm/s, "
                     f"lag {1e3 * ch['velocity_lag']:.0f} ms, RMS error {1e3 * ch['velocity_error']:.2f} mm/s at the "
                     f"swing frequency (previous ema(a=0.3): {1e3 * est['families']['current']['velocity_noise']:.2f} "
                     f"mm/s, {1e3 * est['families']['current']['velocity_lag']:.0f} ms, "
                     f"{1e3 * est['families']['current']['velocity_error']:.2f} mm/s)")
    lines += [f"winner: {summary['winner']}  (goal met: {g['met']}; nominal ratio <= 1.3: "
                  f"{g['nominal_ratio_le_1.3']}, s_min >= 0 where achievable: {g['s_min_ge_0']}, "
                  f"error < 1 cm: {g['error_lt_1cm']})",
              f"rule: {summary['rule']}"]
    return "\n".join(lines)
