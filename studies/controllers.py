"""Controller scoreboard: LQR vs MPC vs ruckig anti-swing moves vs planned minimum-time moves on
equal terms, against the minimum-time bound of each task.

Every candidate of :mod:`traydesign.scoreboard` runs every scenario
(:data:`traydesign.scoreboard.KINDS`, at each distance: ``nominal-1m``, ``offset-5cm-3m``, ...)
on the full simulator (contact SOCP each step) and is judged by the scoreboard's rules
(:data:`~traydesign.scoreboard.RULE`).  The planned moves the field needs are solved once, before
the runs, and handed to the runs that play them (:mod:`traydesign.scoreboard.plans`).  The bound of
a scenario is the minimum-time rest-to-rest transport
(:func:`traydesign.planner.bounds.min_time_transport`) with the true parameters: the spherical
pendulum of the true system's equivalent length, from the scenario's initial swing.

The ``hardware`` scenario's loop: velocity-controlled base at 25 Hz, tray position measured with
1 mm noise, tray position and velocity estimated by the estimator
:data:`traydesign.controllers.measurement.ESTIMATOR_RULE` picks among its families -- finite
differences with exponential or Holt smoothing, and the steady-state Kalman filter of the
linearized swing driven by the known pivot acceleration -- by the worst noise-plus-lag error
over the swing frequencies of rope lengths 0.8-1.2 times the model's (no closed-loop number);
the same for every candidate and reported in the summary.  The linear MPC in that loop runs its
near-rest schedule for that noise (:func:`traydesign.scoreboard.near_rest_schedule`): below three
times the swing amplitude the noise alone shows at rest it acts with the input ten times dearer.
"""

from __future__ import annotations

import math

import numpy as np

from traydesign.controllers.measurement import (ESTIMATOR_RULE, Estimator, KalmanEstimator, choose_estimator,
                                               estimator_from)
from traydesign.controllers.shaping import MotionLimits, swing_period
from traydesign.params import preset
from traydesign.parallel import pmap
from traydesign.planner.bounds import equivalent_length, min_time_transport
from traydesign.scoreboard import (CANDIDATES, KIND_NAMES, REPLAN_CANDIDATES, RULE, SETTLE_SPEED, Candidate,
                                   NoPlan, PlanStore, Scenario, Task, board_requests, build, hardware_estimator,
                                   infeasible_scenarios, is_accurate, is_safe, loop_mpc_options, pick_winner,
                                   plan_from, scenario, scenario_kind, settle_time, solve_plan, stored_and_missing,
                                   wrap_loop)
from traydesign.models import so3_exp, tray_tilt_rad
from traydesign.sim import simulate
from traydesign.study import StudyOutput

NAME = "controllers"
TITLE = "Controller scoreboard: LQR, MPC, ruckig and planned moves vs the minimum-time bound"

#: candidates the scoreboard runs only when asked (``config(opt_in=...)``, ``traydesign study
#: controllers --opt-in NAME``): the nonlinear MPC ties the linear one in every scenario and took
#: most of the study's time (a nonlinear program per control step); the re-planning moves build a
#: re-planner for every run and re-plan every 5 periods (3.3-3.8 s CPU a run against 0.15 s for
#: the other candidates: a third of the runs' time) and, on this board, do not beat the plans they
#: start from (the board's worst cases are model errors the re-planner shares).  (The robust
#: non-sliding plans are on the board: their 10 robust contact-force OCPs, one per belief, start
#: and distance, take most of the study's time.)
OPT_IN = ("mpc-nl", *REPLAN_CANDIDATES)
#: ``traydesign study controllers`` options (see :func:`config`)
OPTIONS = ("opt_in",)


def config(quick: bool = False, opt_in: tuple[str, ...] = ()) -> dict:
    """Everything that determines the scoreboard.  ``quick``: 4 candidates x 2 scenarios, short runs.
    ``opt_in``: candidates of :data:`OPT_IN` to run too (e.g. ``("fastest-replan+mpc",)``)."""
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
            "kinds": list(KIND_NAMES), "distances": [1.0, 3.0],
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


def task_of(cfg: dict, distance: float) -> Task:
    """The transport task of ``distance`` (m) under the limits and control period of ``cfg``."""
    return Task(distance, MotionLimits(**cfg["limits"]), cfg["control_period"])


def _scenario(cfg: dict, kind: str, distance: float) -> Scenario:
    return scenario(scenario_kind(kind), task_of(cfg, distance), preset(cfg["preset"]),
                    cfg["duration"][f"{distance:g}"])


def _bound_key(sc: Scenario) -> tuple:
    rv = sc.rotvec
    return (round(equivalent_length(sc.system), 12), sc.task.distance, None if rv is None else tuple(rv))


def _bound_task(args: tuple) -> dict:
    (length, distance, rotvec), system_dict_c, lim, n = args
    delta0 = np.array([0.0, 0.0, -1.0])
    if rotvec is not None:
        c = np.asarray(system_dict_c, float)
        delta0 = so3_exp(np.asarray(rotvec)) @ (c / np.linalg.norm(c))
    res = min_time_transport(length, distance, lim["a_max"], lim["v_max"], delta0=delta0, n=n,
                             hessian="limited-memory")  # only T is used
    return {"T": res.T, "success": res.success, "status": res.status, "violation": res.info["max_violation"]}


def peak_swing_deg(rotvec: np.ndarray) -> float:
    """Largest tilt of the tray's normal from vertical along the run (degrees), from the
    rotation vectors (N, 3) of the run.  The matrices are scipy's, not the result's
    :attr:`~traydesign.engine.SimResult.tray_tilt_deg_max` (:func:`traydesign.models.so3_exp_rows`):
    the two differ by round-off, and the scoreboard's published numbers were made with these."""
    from scipy.spatial.transform import Rotation

    return float(np.degrees(np.max(tray_tilt_rad(Rotation.from_rotvec(rotvec).as_matrix()))))


def _prep_task(job: tuple):
    """One piece of work before the runs: ``("bound", args)`` or ``("plan", request)``."""
    kind, args = job
    return {"bound": _bound_task, "plan": solve_plan}[kind](args)


def _run_task(args: tuple) -> dict:
    cand, sc, cfg, plan = args
    task = sc.task
    if isinstance(plan, NoPlan):  # no accepted non-sliding plan for this belief: nothing to run
        return {"metrics": {"task_time": None, "peak_swing_deg": None, "s_min": None, "peak_accel": None,
                            "peak_speed": None, "final_pivot_error": None, "compute_us": None, "t_arrival": None,
                            "note": plan.reason}, "series": {}}
    est = estimator_of(cfg)
    mpc_options = {"horizon": cfg["mpc_horizon"]} | loop_mpc_options(cand, sc.loop, est, cfg["noise_std"],
                                                                    task.control_period, sc.model)
    ctrl, info = build(cand, task, sc.model, mpc_options, plan=plan)
    outer, timed = wrap_loop(ctrl, sc.loop, task, seed=cfg["seed"], noise_std=cfg["noise_std"], estimator=est)
    res = simulate(sc.system, outer, duration=sc.duration, dt=cfg["dt"], initial_rotvec=sc.rotvec,
                   target_world=task.target_world)
    out = transport_metrics(res, task, timed, info)
    if "replanning" in info:  # the re-plans of the run (counts and iterations: no measured time)
        out["replan"] = info["replanning"].summary(timings=False)
    series = {}
    if cfg.get("series") and sc.kind.name == "nominal":
        key = f"{cand.name}__{sc.name}"
        series = {f"{key}__t": res.t, f"{key}__v_tray": res.v_tray[:, 0], f"{key}__v_pivot": res.r_dot[:, 0]}
    return {"metrics": out, "series": series}


def transport_metrics(res, task: Task, timed, info: dict) -> dict:
    """The scoreboard's metrics of one transport run ``res`` (a SimResult) of ``task``:
    ``task_time`` (s, :func:`~traydesign.scoreboard.settle_time`, None if never settled), ``s_min`` (N),
    ``final_pivot_error`` (m), peak swing (deg), accel (m/s^2), speed (m/s), the median
    controller compute time (us, from the :class:`~traydesign.scoreboard.Timed`
    layer) and ``t_arrival`` (s, from the candidate's ``info``)."""
    err = np.linalg.norm(res.r[:, :2] - task.target_world[:2], axis=1)
    rel = res.relative_tray_speed()
    return {"task_time": settle_time(res.t, rel, err), "peak_swing_deg": peak_swing_deg(res.rotvec),
            "s_min": res.s_min, "peak_accel": float(np.max(np.linalg.norm(res.u, axis=1))),
            "peak_speed": float(np.max(np.linalg.norm(res.r_dot[:, :2], axis=1))),
            "final_pivot_error": res.pivot_error_final, "compute_us": timed.median_us,
            "t_arrival": info["t_arrival"]}


def run(config: dict, jobs: int | None = None, progress: bool | None = None,
        plans: PlanStore | None = None) -> StudyOutput:
    """The scoreboard of ``config``; ``plans``: where solved plans are kept and found (a plan
    another study or run already solved is not solved again; the numbers are the same either way)."""
    lim = config["limits"]
    cands = [Candidate.parse(c) for c in config["candidates"]]
    scenarios = [_scenario(config, k, d) for d in config["distances"] for k in config["kinds"]]
    keys = {}
    for sc in scenarios:
        keys.setdefault(_bound_key(sc), sc)
    btasks = [(k, tuple(sc.system.combined_body.c), lim, config["ocp_n"]) for k, sc in keys.items()]
    # plans solved once per (distance, belief) and handed to the runs that need them; bounds and
    # plans in one map, the slowest kind first, so that neither waits for the other's stragglers
    # (those the store holds are not solved again)
    stored, missing = stored_and_missing(board_requests(cands, [(sc.task, sc.model) for sc in scenarios]), plans)
    prep = [("plan", r) for r in missing] + [("bound", a) for a in btasks]
    done = iter(pmap(_prep_task, prep, jobs=jobs, desc="plans and bounds", progress=progress))
    fresh = {r: next(done) for r in missing}
    if plans is not None:
        plans.put_all(fresh)
    solved = {**stored, **fresh}
    bres = {k: next(done) for k in keys}
    bounds = {sc.name: bres[_bound_key(sc)]["T"] for sc in scenarios}

    runs = [(c, sc, config, plan_from(solved, c, sc.task, sc.model)) for c in cands for sc in scenarios]
    outs = pmap(_run_task, runs, jobs=jobs, desc="controllers", progress=progress)
    results: dict[str, dict[str, dict]] = {c.name: {} for c in cands}
    series: dict[str, np.ndarray] = {}
    for (c, sc, _, _), o in zip(runs, outs):
        m = o["metrics"]
        m["ratio_to_bound"] = None if m["task_time"] is None else m["task_time"] / bounds[sc.name]
        results[c.name][sc.name] = m
        series.update(o["series"])
    names = [sc.name for sc in scenarios]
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
    safe = all(is_safe(res[s]) for s in summary["scenarios"] if s not in waived)
    accurate = all(is_accurate(res[s]) for s in summary["scenarios"])
    return {"nominal_ratio_le_1.3": ratio_ok, "s_min_ge_0": safe, "error_lt_1cm": accurate,
            "met": ratio_ok and safe and accurate}


def _fmt(v, spec):
    return "-" if v is None else format(v, spec)


def table(summary: dict) -> str:
    """Ratio to the bound per candidate and scenario (``-``: did not settle), then the winner."""
    scen = summary["scenarios"]
    w = max(8, max(len(s) for s in scen))
    cw = max(14, max(len(c) for c in summary["candidates"]))  # the candidates' column
    lines = ["task time / bound (- : never settled; * : s_min < 0 or final error >= 1 cm)"]
    # the scenario names as everywhere else, one block of columns per task distance
    blocks: dict[str, list[str]] = {}
    for s in scen:
        blocks.setdefault(s.rsplit("-", 1)[-1] if s[-1:] == "m" else "", []).append(s)
    for cols in blocks.values():
        lines += ["", f"{'bound (s)':{cw}s} " + " ".join(f"{s:>{w}}" for s in cols),
                  " " * (cw + 1) + " ".join(f"{summary['bounds'][s]:>{w}.3f}" for s in cols)]
        for c in summary["candidates"]:
            cells = []
            for s in cols:
                m = summary["results"][c][s]
                cell = _fmt(m["ratio_to_bound"], ".2f")
                if not (is_safe(m) and is_accurate(m)):
                    cell += "*"
                cells.append(f"{cell:>{w}}")
            lines.append(f"{c:{cw}s} " + " ".join(cells))
    lines += ["", "per candidate: worst s_min (N), worst final error (mm), peak swing (deg), median compute (us)"]
    for c in summary["candidates"]:
        rs = [summary["results"][c][s] for s in scen]
        smin = min((r["s_min"] for r in rs if r["s_min"] is not None), default=None)
        err = max((r["final_pivot_error"] for r in rs if r["final_pivot_error"] is not None), default=None)
        sw = max((r["peak_swing_deg"] for r in rs if r["peak_swing_deg"] is not None), default=math.nan)
        cu = float(np.median([r["compute_us"] for r in rs if r["compute_us"] is not None] or [math.nan]))
        lines.append(f"{c:{cw}s} s_min {_fmt(smin, '.4f'):>8}  err {_fmt(None if err is None else 1e3 * err, '.2f'):>8}"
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
