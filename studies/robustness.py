"""Monte Carlo robustness: how often each controller lets the object slide or fails to settle,
and how long the task takes, over the uncertainty the real robot sees.

N situations are drawn from the uncertainty model (:mod:`traydesign.uncertainty`: object
offset, mass and height, friction, true rope length vs the model, tray position noise and
latency, initial swing, the base's acceleration limit): by default the built-in ``hardware``
model (Table I's measured friction, well above the 0.1 the controllers believe), and in the
report also ``design-point`` (the paper's Sec. VI friction, mu = 0.1 +-20 %, where the margins
are small; :data:`REPORT_RUNS`).  Every candidate runs the same N
situations (common random numbers: sample ``i`` has the seed :func:`sample_seed` ``(seed, i)``,
which fixes its parameters and its measurement noise), each on the full tray-object simulator in
the scoreboard's transport task (:mod:`traydesign.studies.controllers`: move ``distance`` m along +x under
v = 1 m/s, a = 1 m/s^2, j = 5 m/s^3 on the velocity-controlled 25 Hz base with the tray
estimator the scoreboard's rule chooses for the largest tray noise the model declares, and the
linear MPC's near-rest schedule for that noise) and judged
by its pass rule (:func:`traydesign.scoreboard.qualifies`: settled, ``s_min >= 0``, final error
< 1 cm).  A planned candidate's move is solved before the samples run, from rest, each distinct
plan once (:func:`sample_plans`), and handed to the samples that play it: the nominal belief's plan
to every sample, a calibrated candidate's (``fastest-cal+mpc``) one per centimetre of the rope
length its calibration measured on the sampled tray.  The controllers are designed for the
nominal preset: none of the sampled values is known to them (the declared model's noise band is:
the estimator is designed for its top), but where the tray hangs at rest, which a calibration
measures.

Per sample, the object's margin at rest on the sampled tray: ``p_slide_at_rest`` is the fraction
of samples where it is negative (the object slides before any move: no controller keeps it),
``rest_margin_median_N`` its median (N).
Per candidate: ``p_slide`` (fraction with ``s_min < 0``; a run without a successful contact
solve counts as a slide; ``slid_at_rest`` of them on such a sample, ``slid_safe_at_rest`` on the
others, and of those ``slid_safe_rest_margin``: the median and largest margin (N) the object had
at rest, and how many samples had more, none of which slid), ``p_unsettled`` (never settled by
the rule), ``p_fail`` (fails the pass rule), each with its Wilson 95 % interval; task time and
final error percentiles (an
unsettled sample's task time counts as infinite, so a percentile that lands on one is ``null``);
the worst samples (lowest ``s_min``); and the sensitivity: Spearman's rank correlation of
``s_min`` with each sampled parameter (and the offset's distance from the centre,
``com_offset_r``), which says which parameter drives the margin most (sign: + means a larger value
gives a larger margin), and the same of the failure indicator (``sensitivity_fail``: + means a
larger value fails more often), which says what drives failures that are not slides.

One sample runs alone with :func:`rerun` (``traydesign simulate --from-sample SUMMARY
--sample I``) and gives the same numbers as in the study.

Failure hook: a config with ``"raise_in_samples": [i, ...]`` (never set by :func:`config`) makes
those samples raise inside whichever worker runs them, to check how a failing task is reported
on every executor (the config travels with each task, whatever the process start method).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from traydesign import uncertainty as unc
from traydesign.controllers.shaping import GridMove, MotionLimits
from traydesign.parallel import current_executor, pmap
from traydesign.scoreboard import (CANDIDATES, Candidate, ControllerModel, FastestRequest, Loop, MoveKind, MoveRequest,
                                   NoPlan, PlanStore, Task, board_requests, build, calibrated_start, loop_mpc_options,
                                   plan_from, plan_request, qualifies, solve_plan, solve_plans, tray_rest_distance,
                                   wrap_loop)
from traydesign.sim import simulate
from traydesign.study import StudyOutput

from .controllers import estimator_of, task_of, transport_metrics

NAME = "robustness"
TITLE = "Monte Carlo robustness of the controllers under uncertainty (P(slide), P(unsettled), task time)"
#: options of ``traydesign study robustness`` passed to :func:`config`
OPTIONS = ("samples", "seed", "candidates", "distance", "duration", "uncertainty")

#: the scoreboard's winner (fastest-cal+mpc, the robust non-sliding plan at the calibrated rope
#: length), the same plan at the length the controllers are told (fastest+mpc), the best candidate
#: without a planner (ruckig-zv+mpc), the fastest nominal one (mintime+mpc, which lets the 5 cm
#: offset object slide) and the paper's LQR
DEFAULT_CANDIDATES = ("fastest-cal+mpc", "fastest+mpc", "ruckig-zv+mpc", "mintime+mpc", "lqr")
QUICK_CANDIDATES = ("lqr", "ruckig-zv+lqr")
REPORT_SAMPLES = 400  #: samples the report runs per uncertainty model (the CLI's default too; --samples for more)
QUICK_SAMPLES = 20
MAX_SAMPLES = 100_000  #: upper limit of --samples (about a day of one core per candidate)
MAX_DISTANCE = 10.0  #: m, upper limit of --distance
MAX_DURATION = 120.0  #: s, upper limit of --duration (simulated time per run)
N_WORST = 5  #: worst samples listed per candidate
#: the report's runs of this study besides its default one (run name -> options of :func:`config`):
#: the same candidates and samples under the paper's Sec. VI design point, where they differ
REPORT_RUNS = {"design-point": {"uncertainty": "design-point"}}
Z95 = 1.959963984540054  #: two-sided 95 % standard normal quantile


def sample_seed(seed: int, index: int) -> int:
    """The seed of sample ``index`` of a study seeded ``seed`` (a 32-bit integer)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])


def _duration(distance: float, quick: bool = False) -> float:
    """Simulated time (s): the scoreboard's 12 s for 1 m and 14 s for 3 m (quick: its 8 s for 1 m)."""
    return (7.0 if quick else 11.0) + distance


def config(quick: bool = False, samples: int | None = None, seed: int | None = None,
           candidates: list[str] | tuple[str, ...] | None = None, distance: float | None = None,
           duration: float | None = None, uncertainty: str | Path | dict | None = None) -> dict:
    """The study's configuration; options given override the defaults (``ValueError`` on bad
    ones).  ``uncertainty``: a built-in model's name (:data:`traydesign.uncertainty.MODELS`), a
    TOML path or a model dict (default: :data:`traydesign.uncertainty.DEFAULT_MODEL`); the config
    holds the model as used, whichever way it was named."""
    n = (QUICK_SAMPLES if quick else REPORT_SAMPLES) if samples is None else samples
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_SAMPLES:
        raise ValueError(f"samples must be an integer in 1..{MAX_SAMPLES}, got {n!r}")
    seed = 0 if seed is None else seed
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**63:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    cands = list((QUICK_CANDIDATES if quick else DEFAULT_CANDIDATES) if candidates is None else candidates)
    if not cands:
        raise ValueError("candidates: give at least one candidate")
    for c in cands:
        if c not in CANDIDATES:
            raise ValueError(f"candidates: unknown candidate {c!r} (choose from {', '.join(CANDIDATES)})")
    if len(set(cands)) != len(cands):
        raise ValueError("candidates: a candidate is listed twice")
    d = 1.0 if distance is None else distance
    if isinstance(d, bool) or not isinstance(d, (int, float)) or not (0.05 <= d <= MAX_DISTANCE):
        raise ValueError(f"distance must be in [0.05, {MAX_DISTANCE:g}] m, got {d!r}")
    dur = _duration(float(d), quick) if duration is None else duration
    if isinstance(dur, bool) or not isinstance(dur, (int, float)) or not (1.0 <= dur <= MAX_DURATION):
        raise ValueError(f"duration must be in [1, {MAX_DURATION:g}] s, got {dur!r}")
    dt = 0.01  # the simulator step of every sample: the model must not draw a swing it cannot resolve
    model = unc.parse(uncertainty, dt=dt) if isinstance(uncertainty, dict) else unc.load(uncertainty, dt=dt)
    # the estimator is designed for the largest tray noise the model declares (what a designer who
    # knows only the band would choose: a filter tuned for less keeps the settled loop jittering)
    design_noise = unc.support(model.as_dict()["noise_sigma"])[1]
    return {"samples": n, "seed": seed, "candidates": cands, "distance": float(d),
            "duration": float(dur), "uncertainty": model.as_dict(),
            "limits": {"v_max": 1.0, "a_max": 1.0, "j_max": 5.0}, "control_period": 0.04, "dt": dt,
            "mpc_horizon": 2.0, "mode": "hanging", "loop": "hardware", "estimator": "rule",
            "preset": model.preset, "noise_std": design_noise if 0 < design_noise < math.inf else 1e-3}


# --------------------------------------------------------------------------- one sample
Plans = dict[MoveRequest, GridMove]


@dataclass(frozen=True)
class Situation:
    """One sample as a run sees it: the true situation ``truth`` (what
    :meth:`traydesign.uncertainty.Model.apply` returns: the system, noise, latency, ...), the
    initial tray rotation vector ``rotvec`` (rad, world frame; ``None``: level) -- the sampled
    tray's hanging equilibrium tilted by the sampled disturbance -- and the candidates' ``belief``:
    the nominal system, with the rest a calibration at rest measured on the sampled tray (its
    centre's offset and distance from the pivot, as in the scoreboard)."""

    truth: dict
    rotvec: np.ndarray | None
    belief: ControllerModel


def situation(cfg: dict, values: dict) -> Situation:
    """The sampled ``values`` of ``cfg`` as a run sees them (:class:`Situation`)."""
    model = unc.parse(cfg["uncertainty"])
    sit = model.apply(values)
    rotvec, rest_xy = calibrated_start(sit["system"], sit["rotvec"])
    belief = ControllerModel(model.nominal(), tray_rest_xy=rest_xy,
                             tray_rest_distance=tray_rest_distance(sit["system"]))
    return Situation(sit, rotvec, belief)


def sample_plans(cfg: dict, candidates: list[str], beliefs: list[ControllerModel], jobs: int | None = None,
                 progress: bool | None = None, store: PlanStore | None = None) -> Plans:
    """The plans the planned ``candidates`` play under the samples' ``beliefs``
    (:attr:`Situation.belief`), for the task of ``cfg``: each distinct one once, from ``store``
    if it holds it, else solved now (:func:`traydesign.scoreboard.solve_plan`, on the pool) and
    kept there.  The nominal belief's plans are the same for every sample; a calibrated
    candidate's depend on the rope length its calibration measured (one per
    :data:`~traydesign.scoreboard.CALIBRATED_LENGTH_STEP`)."""
    task = task_of(cfg, cfg["distance"])
    requests = board_requests([Candidate.parse(c) for c in candidates], [(task, b) for b in beliefs])
    return solve_plans(requests, lambda missing: pmap(solve_plan, missing, jobs=jobs, desc="robustness plans",
                                                      progress=progress), store)


def plan_row(request: MoveRequest, plan: GridMove | NoPlan, runs: int) -> dict:
    """What the summary says of one solved plan: its kind, the rope length it was planned on (m),
    the duration (s) and the offset it is robust to (m; a robust plan), or why the planner did
    not accept it, and how many runs played it."""
    robust = isinstance(request, FastestRequest)
    row = {"kind": (MoveKind.FASTEST if robust else MoveKind.MINTIME).value,
           "length_m": request.system.length if robust else None, "runs": runs}
    if isinstance(plan, NoPlan):
        return row | {"accepted": False, "reason": plan.reason}
    return row | {"accepted": True, "duration_s": plan.duration,
                  "robust_offset_m": getattr(plan, "robust_offset_m", None) if robust else None}


def run_candidate(cfg: dict, cand: str, sseed: int, values: dict, plans: Plans) -> dict:
    """One candidate in one sampled situation, playing its plan of ``plans`` (:func:`sample_plans`)
    if it is planned: the scoreboard's transport metrics plus ``passes`` (the pass rule),
    ``slid`` (``s_min < 0`` or no successful contact solve) and ``unsettled``.  A planned
    candidate whose plan the planner did not accept has nothing to run: it fails the sample
    (``no_plan``: the reason), neither slid nor unsettled."""
    here = situation(cfg, values)
    sit, rotvec, belief = here.truth, here.rotvec, here.belief
    task = task_of(cfg, cfg["distance"])
    lim = task.limits
    candidate = Candidate.parse(cand)
    plan = plan_from(plans, candidate, task, belief)
    if isinstance(plan, NoPlan):
        return {"task_time": None, "s_min": None, "final_pivot_error": None, "slid": False, "unsettled": False,
                "passes": False, "no_plan": plan.reason}
    # the loop's estimator (and the MPC's near-rest schedule) are designed for the declared noise
    # band's top, the controllers do not know the sample's noise
    loop, est = Loop(cfg["loop"]), estimator_of(cfg)
    mpc_options = {"horizon": cfg["mpc_horizon"]} | loop_mpc_options(candidate, loop, est, cfg["noise_std"],
                                                                    task.control_period, belief)
    ctrl, info = build(candidate, task, belief, mpc_options, plan=plan)
    # the base's true acceleration limit clamps the loop; the controllers plan with the nominal one
    base_task = Task(cfg["distance"], MotionLimits(lim.v_max, sit["a_max"], lim.j_max), cfg["control_period"])
    outer, timed = wrap_loop(ctrl, loop, base_task, seed=sseed, noise_std=sit["noise_std"], estimator=est,
                             latency=sit["latency"])
    res = simulate(sit["system"], outer, duration=cfg["duration"], dt=cfg["dt"], mode=cfg["mode"],
                   initial_rotvec=rotvec, target_world=task.target_world)
    m = transport_metrics(res, task, timed, info)
    s = m["s_min"]
    m["s_min"] = None if s is None or math.isnan(s) else s
    m["slid"] = not (m["s_min"] is not None and m["s_min"] >= 0)
    m["unsettled"] = m["task_time"] is None
    m["passes"] = qualifies(m, need_safe=True)
    del m["compute_us"]  # a wall time: not part of a deterministic result
    return m


def sample_task(args: tuple) -> dict:
    """One sample: ``{"rest_margin": s* (N) of the object at rest on the sampled tray, "runs":
    {candidate: metrics}}``."""
    cfg, index, sseed, values, plans = args
    if index in cfg.get("raise_in_samples", ()):  # the failure hook (see the module docstring)
        raise RuntimeError(f"raise_in_samples: sample {index} raises as configured")
    return {"rest_margin": rest_margin_of(cfg, values),
            "runs": {c: run_candidate(cfg, c, sseed, values, plans) for c in cfg["candidates"]}}


def rest_margin_of(cfg: dict, values: dict) -> float:
    """``s*`` (N) of the object at rest on the tray of a sample (hanging at its equilibrium): below
    zero the object slides before any move, whatever the controller."""
    from traydesign.planner.model import rest_margin

    return float(rest_margin(unc.parse(cfg["uncertainty"]).apply(values)["system"]))


def sample(cfg: dict, index: int) -> tuple[int, dict]:
    """``(seed, values)`` of sample ``index`` of the study configured by ``cfg``."""
    sseed = sample_seed(cfg["seed"], index)
    return sseed, unc.parse(cfg["uncertainty"]).sample(sseed)


def rerun(cfg: dict, index: int, candidates: list[str] | None = None) -> dict:
    """Sample ``index`` alone: ``{"index", "seed", "params", "results": {cand: metrics}}``; the
    same numbers as the study's (``cfg``: the study's config, or its summary, which holds it)."""
    cfg = cfg.get("config", cfg)
    if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < cfg["samples"]:
        raise ValueError(f"sample: index must be in 0..{cfg['samples'] - 1}, got {index!r}")
    cands = list(cfg["candidates"] if candidates is None else candidates)
    for c in cands:
        if c not in cfg["candidates"]:
            raise ValueError(f"candidate: {c!r} is not in this study (choose from {', '.join(cfg['candidates'])})")
    sseed, values = sample(cfg, index)
    plans = sample_plans(cfg, cands, [situation(cfg, values).belief])
    return {"index": index, "seed": sseed, "params": values,
            "results": {c: run_candidate(cfg, c, sseed, values, plans) for c in cands}}


# --------------------------------------------------------------------------- statistics
def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``k / n`` (95 % for the default ``z``)."""
    if n <= 0 or not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n and n > 0, got k = {k}, n = {n}")
    p = k / n
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z / den * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # the bounds at k = 0 and k = n are exactly 0 and 1 (the formula gives them up to round-off)
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))


def percentiles(values: np.ndarray) -> dict[str, float | None]:
    """p50, p95 and max of ``values`` (inf allowed: a percentile that is inf is None); the
    percentiles are sample values (inverted CDF), not interpolations."""
    v = np.asarray(values, float)
    out = {}
    for key, q in (("p50", 0.5), ("p95", 0.95), ("max", 1.0)):
        x = float(np.quantile(v, q, method="inverted_cdf"))
        out[key] = x if math.isfinite(x) else None
    return out


SENSITIVITY_PARAMS = unc.SAMPLED + ("com_offset_r",)


def _features(values: dict) -> dict[str, float]:
    f = {k: float(values[k]) for k in unc.SAMPLED}
    f["com_offset_r"] = math.hypot(values["com_offset_x"], values["com_offset_y"])
    return f


def spearman(x: np.ndarray, y: np.ndarray) -> float | None:
    """Spearman's rank correlation (average ranks for ties); None if either side is constant.
    Infinite values rank beyond every finite one (``s_min`` of a run without a contact solve is
    ``-inf``: the worst margin, which must count); NaN pairs are left out."""
    from scipy.stats import rankdata

    ok = ~np.isnan(x) & ~np.isnan(y)
    if ok.sum() < 3:
        return None
    rx, ry = rankdata(x[ok]), rankdata(y[ok])
    sx, sy = rx.std(), ry.std()
    if sx == 0 or sy == 0:
        return None
    return float(np.mean((rx - rx.mean()) * (ry - ry.mean())) / (sx * sy))


def _summarize(outs: list[dict], cand: str, seeds: list[int], values: list[dict]) -> tuple[dict, dict]:
    n = len(outs)
    ms = [o["runs"][cand] for o in outs]
    res: dict[str, Any] = {}
    for key, flag in (("p_slide", "slid"), ("p_unsettled", "unsettled")):
        k = sum(m[flag] for m in ms)
        res[key], res[key + "_ci95"] = k / n, list(wilson_interval(k, n))
    # the slides no controller could have avoided (the object slides at rest) and the others
    rest_ok = [not o["rest_margin"] < 0 for o in outs]
    res["slid_at_rest"] = sum(m["slid"] and not ok for m, ok in zip(ms, rest_ok))
    res["slid_safe_at_rest"] = sum(m["slid"] and ok for m, ok in zip(ms, rest_ok))
    # which physics: how much margin the object had at rest where it slid anyway, and how many
    # samples with more margin at rest than that all held
    rest = np.array([o["rest_margin"] for o in outs], float)
    slid_safe = [r for m, r, ok in zip(ms, rest, rest_ok) if m["slid"] and ok]
    top = max(slid_safe) if slid_safe else None
    res["slid_safe_rest_margin"] = None if top is None else {
        "median_N": float(np.median(slid_safe)), "max_N": float(top),
        "samples_with_more": int(np.sum(rest > top))}
    k_fail = sum(not m["passes"] for m in ms)
    res["p_fail"], res["p_fail_ci95"] = k_fail / n, list(wilson_interval(k_fail, n))
    res["no_plan"] = sum("no_plan" in m for m in ms)  # failed: the planner accepted no plan for its belief
    tt = np.array([math.inf if m["task_time"] is None else m["task_time"] for m in ms])
    err = np.array([math.inf if m["final_pivot_error"] is None else m["final_pivot_error"] for m in ms])
    res["task_time_s"] = percentiles(tt)
    res["final_error_m"] = percentiles(err)
    # no margin without a contact solve (-inf: counted as a slide); none measured without a plan (NaN)
    smin = np.array([math.nan if "no_plan" in m else -math.inf if m["s_min"] is None else m["s_min"] for m in ms])
    ran = [i for i in range(n) if not math.isnan(smin[i])]
    worst = sorted(ran, key=lambda i: (smin[i], i))[:N_WORST]
    res["worst_samples"] = [{"index": i, "seed": seeds[i], "params": values[i], "s_min": ms[i]["s_min"],
                             "task_time_s": ms[i]["task_time"]} for i in worst]
    res["s_min_p05"] = float(np.quantile(smin[ran], 0.05, method="inverted_cdf")) if ran else None
    feats = [_features(v) for v in values]
    sens = {p: spearman(np.array([f[p] for f in feats]), smin) for p in SENSITIVITY_PARAMS}
    fail = np.array([0.0 if m["passes"] else 1.0 for m in ms])
    sens_fail = {p: spearman(np.array([f[p] for f in feats]), fail) for p in SENSITIVITY_PARAMS}
    res["most_influential"] = _strongest(sens)
    res["most_influential_fail"] = _strongest(sens_fail)
    series = {f"{cand}__s_min": smin, f"{cand}__task_time": tt, f"{cand}__final_error": err, f"{cand}__fail": fail}
    return res, {"sens": sens, "sens_fail": sens_fail, "series": series}


def _strongest(sens: dict[str, float | None]) -> str | None:
    ranked = [p for p in sens if sens[p] is not None]
    return max(ranked, key=lambda p: (abs(sens[p]), p)) if ranked else None


def run(config: dict, jobs: int | None = None, progress: bool | None = None,
        plans: PlanStore | None = None) -> StudyOutput:
    """The study of ``config``; ``plans``: where solved plans are kept and found (a plan another
    study or run already solved is not solved again; the numbers are the same either way)."""
    model = unc.parse(config["uncertainty"])
    seeds, values = zip(*(sample(config, i) for i in range(config["samples"])))
    beliefs = [situation(config, v).belief for v in values]
    # each distinct plan once, here; each sample gets them as an argument
    solved = sample_plans(config, config["candidates"], beliefs, jobs=jobs, progress=progress, store=plans)
    tasks = [(config, i, s, v, solved) for i, (s, v) in enumerate(zip(seeds, values))]

    def describe(t):
        return f"sample {t[1]}, seed {t[2]}, params {format_params(t[3])}"

    outs = pmap(sample_task, tasks, jobs=jobs, desc="robustness", progress=progress, describe=describe)
    task = task_of(config, config["distance"])
    uses = Counter(plan_request(Candidate.parse(c), task, b) for b in beliefs for c in config["candidates"])
    results, sensitivity, sensitivity_fail = {}, {}, {}
    series: dict[str, np.ndarray] = {"params": np.array([[_features(v)[p] for p in SENSITIVITY_PARAMS]
                                                          for v in values]),
                                     "param_names": np.array(SENSITIVITY_PARAMS)}
    for c in config["candidates"]:
        res, extra = _summarize(outs, c, list(seeds), list(values))
        results[c], sensitivity[c], sensitivity_fail[c] = res, extra["sens"], extra["sens_fail"]
        series.update(extra["series"])
    k_rest = sum(o["rest_margin"] < 0 for o in outs)
    series["rest_margin"] = np.array([o["rest_margin"] for o in outs])
    summary = {"samples": config["samples"], "seed": config["seed"], "executor": current_executor(),
               "p_slide_at_rest": k_rest / len(outs), "p_slide_at_rest_ci95": list(wilson_interval(k_rest, len(outs))),
               "rest_margin_median_N": float(np.median(series["rest_margin"])),
               "uncertainty": model.as_dict(), "candidates": list(config["candidates"]), "results": results,
               "plans": [plan_row(r, p, uses[r]) for r, p in solved.items()],
               "sensitivity": sensitivity, "sensitivity_fail": sensitivity_fail,
               "sensitivity_method": "spearman rank correlation of s_min (sensitivity) and of the failure "
                                     "indicator (sensitivity_fail) with each parameter",
               "task": {"distance_m": config["distance"], "duration_s": config["duration"],
                        "limits": config["limits"], "loop": config["loop"], "mode": config["mode"]},
               "config": config}
    return StudyOutput(summary, series)


def format_params(values: dict) -> str:
    return "{" + ", ".join(f"{k}: {v:.4g}" if isinstance(v, float) else f"{k}: {v}" for k, v in values.items()) + "}"


def _influence(summary: dict, cand: str, key: str, table_key: str) -> str:
    p = summary["results"][cand].get(key)
    return "-" if p is None else f"{p} ({summary[table_key][cand][p]:+.2f})"


def _f(v, spec):
    return "-" if v is None else format(v, spec)


def table(summary: dict) -> str:
    """Per candidate: P(slide), P(unsettled), P(fail) with Wilson 95 % intervals, task time
    percentiles, the most influential parameter."""
    n = summary["samples"]
    model = unc.name_of(summary["uncertainty"]) or "of a file"
    cw = max(14, max(len(c) for c in summary["candidates"]))  # the candidates' column
    lines = [f"{n} samples (seed {summary['seed']}, executor {summary['executor']}, uncertainty model {model}); "
             "intervals: Wilson 95 %",
             f"{'candidate':{cw}s} {'P(slide)':>20s} {'P(unsettled)':>20s} {'P(fail)':>20s} "
             f"{'task p50':>8s} {'p95':>6s} {'max':>6s}  most influential: on s_min; on failing (spearman rho)"]
    for c in summary["candidates"]:
        r = summary["results"][c]

        def pc(key):
            lo, hi = r[key + "_ci95"]
            return f"{r[key]:.3f} [{lo:.3f}, {hi:.3f}]"

        t = r["task_time_s"]
        lines.append(f"{c:{cw}s} {pc('p_slide'):>20s} {pc('p_unsettled'):>20s} {pc('p_fail'):>20s} "
                     f"{_f(t['p50'], '8.2f')} {_f(t['p95'], '6.2f')} {_f(t['max'], '6.2f')}  "
                     f"{_influence(summary, c, 'most_influential', 'sensitivity')}; "
                     f"{_influence(summary, c, 'most_influential_fail', 'sensitivity_fail')}")
    lines.append("task time in s ('-': the percentile falls on an unsettled sample); fail = slid, unsettled or "
                 "final error >= 1 cm")
    if "p_slide_at_rest" in summary:
        k = round(summary["p_slide_at_rest"] * n)
        lines.append(f"the object slides at rest (before any move, whatever the controller) in {k} of {n} samples")
    unplanned = [f"{c} {r['no_plan']}" for c, r in summary["results"].items() if r.get("no_plan")]
    if unplanned:
        lines.append("samples without an accepted plan (failed, neither slid nor unsettled): " + ", ".join(unplanned))
    return "\n".join(lines)
