"""``traydesign bench``: speed of the simulator, as a list of named sections.

Each section is a function ``fn(cfg: BenchConfig) -> dict`` registered in :data:`SECTIONS`
(with :func:`section`); :func:`run` merges their dicts, in order, into one flat result.  To add
one (e.g. code generation)::

    from traydesign.bench import section

    @section("codegen")
    def bench_codegen(cfg):
        return {"codegen_step_ns": ...}

Sections
--------
``environment``
    Versions and core count (timings are only comparable on the same machine and load).
``step``
    The paper's nominal experiment (16 s, 1600 steps, trapezoid + wait + LQR) through the same
    :func:`traydesign.sim.simulate` loop with the fast contact path (Clarabel's API) and the
    CVXPY reference, runs interleaved in this process.  Each step's wall time is taken from
    the simulator's progress callback (called once per step, identically on both paths);
    ``step_us_*`` is the median over all steps of all runs, ``speedup`` their ratio.  Per-phase
    medians (open loop 0-8 s, stabilizer 8-16 s) are given too, because the controller's cost
    differs between the phases and the median falls between them.
``contact``
    The contact solve alone (``solve_us_*``) on the demands recorded along the nominal run, and
    the demand evaluation (``demand_us``): where a step's time goes.
``nominal``
    ``nominal_sim_s``: wall time of one default simulation (the CLI's default experiment,
    building the plant included; warm caches), median of ``cfg.repeats_fast`` runs;
    ``nominal_cpu_s`` the process CPU time of the same runs (less sensitive to other load).
``codegen``
    The generated controller step (:func:`traydesign.codegen.bench_codegen`): raw C timed in C,
    the ctypes binding and the CasADi Function evaluated in Python, side by side; keys
    ``codegen_*``; ``codegen-mpc`` the same for the MPC step (``codegen_mpc_*``).
``waiter``
    The robot-waiter demo (:func:`traydesign.waiter.bench.bench_waiter`): one run's wall and CPU
    time, the camera's rendering and the detector per frame, and the SERVE stabilizer step
    compiled vs Python on the run's recorded inputs; keys ``waiter_*``.
``executors``
    Samples of the robustness study per second (``executors_samples_per_s_*``) run serially, on
    a 2-process local pool (its start-up included; the forked workers inherit warm caches) and
    on a 2-worker Dask ``LocalCluster`` (start-up and one warm-up sample per worker reported
    apart), with a check that the three give identical results; and the overhead per task of
    each executor, from no-op tasks (``executors_overhead_ms_per_task_*``).
``estimator``
    The tray estimators in the noisy hardware loop: the rule's choice, the previous Holt filter
    and the best Holt fed the same recorded observations and noise (``estimator_CASE_NAME_*``:
    velocity RMS error, lag and gain at the swing frequency; for the move, each in the loop, its
    median settle time and the runs that never settled).

The other sections (``mpc``, ``studies``, ``ocp``, ``blas``, ``grid``, ``fastest``, ``replan``) say what they time in
their functions' docstrings; ``traydesign bench --help`` lists every section in order.
"""

from __future__ import annotations

import math
import os
import platform
import time
from dataclasses import dataclass, replace
from typing import Any, Callable

import numpy as np

SECTIONS: list[tuple[str, Callable[["BenchConfig"], dict[str, Any]]]] = []
DURATION, DT = 16.0, 0.01  #: the nominal experiment (simulate's defaults)


def section(name: str):
    """Decorator: append ``fn`` to :data:`SECTIONS` under ``name`` (replacing one of that name)."""

    def deco(fn):
        SECTIONS[:] = [(n, f) for n, f in SECTIONS if n != name]
        SECTIONS.append((name, fn))
        return fn

    return deco


@dataclass(frozen=True)
class BenchConfig:
    """``repeats_fast``/``repeats_cvxpy``: nominal runs per path in the step section;
    ``preset``: the system; ``contact_every``: use every k-th recorded demand for the CVXPY
    solve-only timing."""

    repeats_fast: int = 5
    repeats_cvxpy: int = 3
    preset: str = "paper"
    contact_every: int = 2

    def __post_init__(self):
        from .limits import REPEATS, check_count

        for name in ("repeats_fast", "repeats_cvxpy", "contact_every"):
            check_count(name, getattr(self, name), REPEATS)


def _nominal(system):
    """The CLI's default experiment: (controller, target, t_stabilize)."""
    from .controllers import paper_schedule

    return paper_schedule(system, 1.0, "lqr")


def _timed_run(system, plant) -> tuple[np.ndarray, Any]:
    """One nominal run on ``plant``; per-step wall times (s, shape (n,)) and the result."""
    from .engine import run

    ctrl, target, _ = _nominal(system)
    stamps = np.zeros(int(round(DURATION / DT)) + 1)
    clock = time.perf_counter

    def stamp(k: int, n: int) -> None:
        stamps[k] = clock()

    stamps[0] = clock()
    # the first interval also holds run()'s set-up; it is one sample of 1600
    res = run(plant, ctrl, DURATION, DT, target_world=target, progress=stamp)
    return np.diff(stamps[: len(res.t) + 1]), res


@section("environment")
def bench_environment(cfg: BenchConfig) -> dict[str, Any]:
    import casadi
    import clarabel
    import cvxpy

    from . import __version__

    return {"traydesign": __version__, "python": platform.python_version(), "numpy": np.__version__,
            "casadi": casadi.__version__, "clarabel": clarabel.__version__, "cvxpy": cvxpy.__version__,
            "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None}


@section("step")
def bench_step(cfg: BenchConfig) -> dict[str, Any]:
    from .params import preset
    from .sim import Plant

    system = preset(cfg.preset)
    plants = {"fast": Plant(system, "hanging", "clarabel"), "cvxpy": Plant(system, "hanging", "cvxpy")}
    for p in plants.values():  # warm-up: caches, CVXPY's first canonicalization
        _timed_run(system, p)
    times: dict[str, list[np.ndarray]] = {"fast": [], "cvxpy": []}
    s_min: dict[str, float] = {}
    t_split = _nominal(system)[2]
    order = []  # interleaved, so that a change of machine load hits both paths
    for i in range(max(cfg.repeats_fast, cfg.repeats_cvxpy)):
        order += (["fast"] if i < cfg.repeats_fast else []) + (["cvxpy"] if i < cfg.repeats_cvxpy else [])
    for name in order:
        dt_steps, res = _timed_run(system, plants[name])
        times[name].append(dt_steps)
        s_min[name] = res.s_min
    n_open = int(round(t_split / DT))
    out: dict[str, Any] = {}
    for name, label in (("fast", "fast"), ("cvxpy", "cvxpy")):
        all_t = np.concatenate(times[name]) * 1e6
        open_t = np.concatenate([t[:n_open] for t in times[name]]) * 1e6
        stab_t = np.concatenate([t[n_open:] for t in times[name]]) * 1e6
        out[f"step_us_{label}"] = float(np.median(all_t))
        out[f"step_us_{label}_open_loop"] = float(np.median(open_t))
        out[f"step_us_{label}_stabilizer"] = float(np.median(stab_t))
        out[f"step_us_{label}_mean"] = float(np.mean(all_t))
        out[f"runs_{label}"] = len(times[name])
    out["speedup"] = out["step_us_cvxpy"] / out["step_us_fast"]
    out["speedup_open_loop"] = out["step_us_cvxpy_open_loop"] / out["step_us_fast_open_loop"]
    out["speedup_stabilizer"] = out["step_us_cvxpy_stabilizer"] / out["step_us_fast_stabilizer"]
    out["s_min_fast"], out["s_min_cvxpy"] = s_min["fast"], s_min["cvxpy"]
    out["s_min_abs_diff"] = abs(s_min["fast"] - s_min["cvxpy"])
    return out


def _recorded_demands(system, plant) -> list[tuple[np.ndarray, np.ndarray]]:
    """The (w_object, w_total) pairs along one nominal run."""
    from .engine import run

    rec: list[tuple[np.ndarray, np.ndarray]] = []
    inner = plant.contact.solve_raw

    def recording(w_obj, w_tot):
        rec.append((w_obj.copy(), w_tot.copy()))
        return inner(w_obj, w_tot)

    plant.contact.solve_raw = recording
    try:
        ctrl, target, _ = _nominal(system)
        run(plant, ctrl, DURATION, DT, target_world=target)
    finally:
        del plant.contact.solve_raw
    return rec


@section("contact")
def bench_contact(cfg: BenchConfig) -> dict[str, Any]:
    from .contact import make_solver
    from .params import preset
    from .sim import Plant

    system = preset(cfg.preset)
    plant = Plant(system, "hanging", "clarabel")
    demands = _recorded_demands(system, plant)
    out: dict[str, Any] = {}
    for name, every in (("fast", 1), ("cvxpy", cfg.contact_every)):
        solver = make_solver(plant.geometry, "clarabel" if name == "fast" else "cvxpy")
        sub = demands[::every]
        solver.solve_raw(*sub[0])
        per = []
        for w_obj, w_tot in sub:
            t0 = time.perf_counter()
            solver.solve_raw(w_obj, w_tot)
            per.append(time.perf_counter() - t0)
        out[f"solve_us_{name}"] = float(np.median(per) * 1e6)
    C, w, rd, u = np.eye(3), np.array([0.1, 0.2, 0.0]), np.array([0.5, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])
    n = 20000
    t0 = time.perf_counter()
    for _ in range(n):
        plant.eval_demand(C, w, rd, u)
    out["demand_us"] = (time.perf_counter() - t0) / n * 1e6
    return out


@section("nominal")
def bench_nominal(cfg: BenchConfig) -> dict[str, Any]:
    from .params import preset
    from .sim import simulate

    system = preset(cfg.preset)
    walls, cpus, steps = [], [], 0
    for _ in range(cfg.repeats_fast):
        ctrl, target, _ = _nominal(system)
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(system, ctrl, duration=DURATION, dt=DT, target_world=target)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
        steps = len(res.t)
    return {"nominal_sim_s": float(np.median(walls)), "nominal_cpu_s": float(np.median(cpus)),
            "nominal_steps": steps}


@section("engines")
def bench_engines(cfg: BenchConfig) -> dict[str, Any]:
    """The nominal run on both engines, alternating, same controller: median and worst wall time."""
    from .engine import run
    from .params import preset
    from .sim import simulate
    from .sim_mujoco import MujocoPlant

    system = preset(cfg.preset)
    plant = MujocoPlant(system, "hanging")
    walls: dict[str, list[float]] = {"traydesign": [], "mujoco": []}
    for _ in range(cfg.repeats_fast):
        for name in walls:
            ctrl, target, _ = _nominal(system)
            t0 = time.perf_counter()
            if name == "mujoco":
                run(plant, ctrl, DURATION, DT, target_world=target)
            else:
                simulate(system, ctrl, duration=DURATION, dt=DT, target_world=target)
            walls[name].append(time.perf_counter() - t0)
    out = {f"engine_{n}_s": float(np.median(w)) for n, w in walls.items()}
    out.update({f"engine_{n}_worst_s": float(np.max(w)) for n, w in walls.items()})
    out["engine_ratio_mujoco_over_traydesign"] = out["engine_mujoco_s"] / out["engine_traydesign_s"]
    return out


@section("codegen")
def bench_codegen_section(cfg: BenchConfig) -> dict[str, Any]:
    """The generated controller step: raw C vs ctypes binding vs CasADi in Python."""
    from .codegen import bench_codegen

    res = bench_codegen(preset=cfg.preset)
    return {f"codegen_{k}": v for k, v in res.items()}


@section("codegen-mpc")
def bench_codegen_mpc_section(cfg: BenchConfig) -> dict[str, Any]:
    """The generated MPC step: its persistent, hot-started daqp workspace against the step that
    sets daqp up in every call (same QP, same run, raw C; :func:`traydesign.codegen.bench.bench_mpc_paths`),
    then raw C vs ctypes binding vs CasADi in Python."""
    from .codegen import bench_codegen
    from .codegen.bench import bench_mpc_paths

    out = {f"codegen_mpc_{k}": v for k, v in bench_mpc_paths(preset=cfg.preset).items()}
    res = bench_codegen("mpc", preset=cfg.preset)
    out |= {f"codegen_mpc_{k}": v for k, v in res.items()}
    # the same MPC with its soft state rows at every prediction step and no iteration budget
    # (the QP twice as tall, every solve to its end), on the same closed loops
    full = bench_mpc_paths(preset=cfg.preset, state_steps="all", iter_budget=None)
    for k in ("qp_constraints", "us_p50", "us_p99", "us_max", "cpu_us_max", "worst_call_best_pass_us",
              "fallback_steps"):
        out[f"codegen_mpc_all_rows_{k}"] = full[k]
    out["codegen_mpc_ratio_all_rows_over_blocks_p50"] = full["us_p50"] / out["codegen_mpc_us_p50"]
    out["codegen_mpc_ratio_all_rows_over_blocks_max"] = full["us_max"] / out["codegen_mpc_us_max"]
    return out


def _mpc_episodes(system, cfg, n_episodes: int = 6, seed: int = 0) -> list[tuple[np.ndarray, list]]:
    """``(target_xy, [(t, obs), ...])`` of ``n_episodes`` closed loops of a :class:`LinearMPC` of
    ``cfg`` at its control steps: the pivot at rest, the target 0.3-1.5 m away in a random
    direction, the tray tilted up to 20 degrees at rest (10 s each)."""
    from .controllers.base import Sampled
    from .controllers.mpc import LinearMPC
    from .sim import simulate

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_episodes):
        ang, dist = rng.uniform(-np.pi, np.pi), rng.uniform(0.3, 1.5)
        target = np.array([dist * np.cos(ang), dist * np.sin(ang), 0.0])
        tilt, az = np.radians(rng.uniform(0, 20)), rng.uniform(-np.pi, np.pi)
        seen: list = []

        class Recording(Sampled):
            def sample(self, t, obs, seen=seen):
                seen.append((t, obs))
                return self.inner(t, obs)

        simulate(system, Recording(LinearMPC(cfg, target_world=target), cfg.dt), duration=10.0, dt=0.01,
                 target_world=target, initial_rotvec=np.array([tilt * np.cos(az), tilt * np.sin(az), 0.0]))
        out.append((target[:2], seen))
    return out


@section("mpc")
def bench_mpc_section(cfg: BenchConfig, passes: int = 3) -> dict[str, Any]:
    """The Python MPC controller step (``LinearMPC.__call__``: persistent daqp workspace, hot
    start) against today's path (the CasADi ``LinearMPC.step`` Function: daqp set up in every
    call) on the same recorded observations of aggressive closed loops, in the same run.
    Medians best of ``passes`` passes, max over all calls (us)."""
    from .codegen.mpc_law import scoreboard_mpc
    from .controllers.base import saturate
    from .params import preset

    system = preset(cfg.preset)
    mpc = scoreboard_mpc(system)
    episodes = _mpc_episodes(system, mpc.cfg)

    def setup_every_call(t, obs):  # what LinearMPC.__call__ did before the workspace
        m = mpc.measurement(obs)
        u, g = mpc.step(m, mpc.gamma, mpc.target, np.zeros(2))
        mpc.gamma = np.asarray(g).ravel()
        u = np.asarray(u).ravel()
        return saturate(np.array([u[0], u[1], 0.0]), mpc.cfg.a_max)

    n = sum(len(seen) for _, seen in episodes)
    times = {}
    for name, call in (("new", mpc), ("old", setup_every_call)):
        tt = np.zeros((passes, n))
        for p in range(passes):
            i = 0
            for target, seen in episodes:
                mpc.reset()
                mpc.target = np.array(target, float)
                for t, obs in seen:
                    t0 = time.perf_counter()
                    call(t, obs)
                    tt[p, i] = time.perf_counter() - t0
                    i += 1
        times[name] = tt * 1e6
    new, old = times["new"], times["old"]
    med = lambda a: float(np.min(np.median(a, axis=1)))  # noqa: E731
    ws = mpc.workspace
    return {"mpc_python_us_p50": med(new), "mpc_python_us_p99": float(np.min(np.percentile(new, 99, axis=1))),
            "mpc_python_us_max": float(np.max(new)), "mpc_python_setup_every_call_us_p50": med(old),
            "mpc_python_setup_every_call_us_max": float(np.max(old)), "mpc_python_speedup": med(old) / med(new),
            "mpc_python_calls": n, "mpc_python_hot_solves": ws.hot, "mpc_python_cold_solves": ws.cold,
            "mpc_python_failed_solves": ws.failed, "mpc_python_stopped_solves": ws.truncated}


#: the studies section: samples of each robustness run (the study's default candidates, all cores)
ROBUSTNESS_BENCH_SAMPLES = 100


def _time_study(name: str, config: dict | None = None, plans=None) -> tuple[float, float]:
    """Wall and CPU time (s, this process and its workers) of one study run into a fresh folder
    (``plans``: the :class:`~traydesign.scoreboard.PlanStore` it keeps and finds plans in)."""
    import tempfile

    from . import study

    cpu0 = os.times()
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-study-") as tmp:
        _, wall = study.run_study(name, tmp, progress=False, config=config, plans=plans)
    cpu1 = os.times()
    return wall, sum(getattr(cpu1, k) - getattr(cpu0, k) for k in ("user", "system", "children_user",
                                                                   "children_system"))


def _stored(store) -> int:
    """How many plans ``store`` holds for its code."""
    return len(list(store.here.glob("*.json"))) if store.here.is_dir() else 0


@section("studies")
def bench_studies_section(cfg: BenchConfig) -> dict[str, Any]:
    """The studies as ``traydesign report`` runs them, one after the other on all cores into fresh
    folders, sharing one fresh plan store (:class:`~traydesign.scoreboard.PlanStore`, as the
    report's cache does): ``traydesign study controllers`` (the full scoreboard): its wall and CPU
    time (s) and the closed-loop simulation steps it ran; then the robustness study under each
    built-in uncertainty model (:data:`traydesign.uncertainty.MODELS`) with
    :data:`ROBUSTNESS_BENCH_SAMPLES` samples of its default candidates: wall and CPU time, the
    wall time per 100 samples per candidate and the plans it solved (the others it found in the
    store) (``robustness_<model>_*``, ``-`` as ``_``).  Beside them, the last model's study again
    with a store of its own (every plan solved, as without sharing): its times and the ratio of
    its wall time over the shared run's (``robustness_own_plans_*``).  The studies' summaries
    themselves hold no wall times."""
    import tempfile

    from . import study, uncertainty
    from .report.cache import plan_store

    conf = study.get("controllers").config()
    steps = sum(int(round(conf["duration"][f"{d:g}"] / conf["dt"])) for d in conf["distances"]) * len(
        conf["kinds"]) * len(conf["candidates"])
    rob = study.get("robustness")
    out: dict[str, Any] = {"robustness_models": list(uncertainty.MODELS)}
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-plans-") as tmp:
        store = plan_store(tmp)
        wall, cpu = _time_study("controllers", plans=store)
        out |= {"controllers_study_s": wall, "controllers_study_cpu_s": cpu, "controllers_closed_loop_steps": steps,
                "controllers_runs": len(conf["kinds"]) * len(conf["distances"]) * len(conf["candidates"]),
                "controllers_study_jobs": os.cpu_count(), "controllers_plans_solved": _stored(store)}
        for model in uncertainty.MODELS:
            rcfg = rob.config(samples=ROBUSTNESS_BENCH_SAMPLES, uncertainty=model)
            before = _stored(store)
            wall, cpu = _time_study("robustness", rcfg, plans=store)
            pre = f"robustness_{model.replace('-', '_')}_"
            out |= {pre + "study_s": wall, pre + "study_cpu_s": cpu, pre + "samples": rcfg["samples"],
                    pre + "candidates": len(rcfg["candidates"]), pre + "plans_solved": _stored(store) - before,
                    pre + "s_per_100_samples_per_candidate": wall * 100 / rcfg["samples"] / len(rcfg["candidates"])}
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-plans-") as tmp:
        own = plan_store(tmp)
        wall, cpu = _time_study("robustness", rcfg, plans=own)
        solved = _stored(own)
    out |= {"robustness_own_plans_model": model, "robustness_own_plans_study_s": wall,
            "robustness_own_plans_study_cpu_s": cpu, "robustness_own_plans_solved": solved,
            "robustness_own_plans_ratio_wall_over_shared": wall / out[pre + "study_s"]}
    return out


@section("waiter")
def bench_waiter_section(cfg: BenchConfig) -> dict[str, Any]:
    """The waiter demo: camera, detector, and the compiled vs Python stabilizer step."""
    from .waiter.bench import bench_waiter

    return {f"waiter_{k}": v for k, v in bench_waiter(preset=cfg.preset).items()}


def _noop(x):
    return x


#: the executors section: samples of the robustness study (one candidate) and no-op tasks
EXEC_SAMPLES, EXEC_CANDIDATE, EXEC_NOOPS = 8, "lqr", 200


@section("executors")
def bench_executors(cfg: BenchConfig) -> dict[str, Any]:
    """Robustness samples per second on 1 and 2 local workers and a 2-worker LocalCluster (same
    samples, same results), and the per-task overhead of the scheduler (no-op tasks)."""
    from .studies import robustness as R

    from .parallel import executor, pmap

    rcfg = R.config(False, samples=EXEC_SAMPLES, candidates=[EXEC_CANDIDATE])
    tasks = [(rcfg, i, *R.sample(rcfg, i), {}) for i in range(EXEC_SAMPLES)]  # {}: the candidate plays no plan
    per_sample = []
    t0 = time.perf_counter()
    ref = []
    for t in tasks:
        t1 = time.perf_counter()
        ref.append(R.sample_task(t))
        per_sample.append(time.perf_counter() - t1)
    wall1 = time.perf_counter() - t0
    t0 = time.perf_counter()
    two = pmap(R.sample_task, tasks, jobs=2, progress=False)  # pool start-up included
    wall2 = time.perf_counter() - t0
    t0 = time.perf_counter()
    noop_local = pmap(_noop, range(EXEC_NOOPS), jobs=2, progress=False)
    noop_local_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    with executor("dask", jobs=2) as ex:
        startup = time.perf_counter() - t0
        ex.client.run(R.sample_task, tasks[0])  # every worker imports and warms its caches first (as the
        # forked pool inherits them)
        t0 = time.perf_counter()
        dask = pmap(R.sample_task, tasks, progress=False)
        wall_dask = time.perf_counter() - t0
        t0 = time.perf_counter()
        noop_dask = pmap(_noop, range(EXEC_NOOPS), progress=False)
        noop_dask_s = time.perf_counter() - t0
        n_workers = len(ex.client.scheduler_info()["workers"])
    assert noop_local == noop_dask == list(range(EXEC_NOOPS))
    return {"executors_samples": EXEC_SAMPLES, "executors_candidate": EXEC_CANDIDATE,
            "executors_duration_s": rcfg["duration"],
            "executors_samples_per_s_local_1": EXEC_SAMPLES / wall1,
            "executors_samples_per_s_local_2": EXEC_SAMPLES / wall2,
            "executors_samples_per_s_dask_2": EXEC_SAMPLES / wall_dask,
            "executors_speedup_local_2": wall1 / wall2, "executors_speedup_dask_2": wall1 / wall_dask,
            "executors_sample_s_median": float(np.median(per_sample)), "executors_sample_s_worst": max(per_sample),
            "executors_dask_workers": n_workers, "executors_dask_startup_s": startup,
            "executors_overhead_ms_per_task_dask": 1e3 * noop_dask_s / EXEC_NOOPS,
            "executors_overhead_ms_per_task_local_2": 1e3 * noop_local_s / EXEC_NOOPS,
            "executors_identical": ref == two == dask}


#: the ocp section: distances (m) of the minimum-time transports, passes of each
OCP_DISTANCES, OCP_PASSES = (1.0, 3.0), 3


@section("ocp")
def bench_ocp(cfg: BenchConfig) -> dict[str, Any]:
    """The scoreboard's minimum-time bound (n = 120, v = a = 1) with IPOPT's exact Hessian and
    with L-BFGS, side by side: solve time (s, median of :data:`OCP_PASSES` passes, and the worst),
    iterations and the largest difference of ``T`` (s)."""
    from .planner.bounds import equivalent_length, min_time_transport
    from .params import preset

    length = equivalent_length(preset(cfg.preset))
    out: dict[str, Any] = {}
    for hessian, key in (("exact", "exact"), ("limited-memory", "lbfgs")):
        times, its, Ts = [], [], []
        for d in OCP_DISTANCES:
            for _ in range(OCP_PASSES):
                t0 = time.perf_counter()
                res = min_time_transport(length, d, 1.0, 1.0, n=120, hessian=hessian)
                times.append((d, time.perf_counter() - t0))
            its.append(res.info["iterations"])
            Ts.append(res.T)
        for d in OCP_DISTANCES:
            tt = [t for dd, t in times if dd == d]
            out[f"ocp_{key}_{d:g}m_s"] = float(np.median(tt))
            out[f"ocp_{key}_{d:g}m_worst_s"] = max(tt)
        out[f"ocp_{key}_iterations"] = its
        out[f"ocp_{key}_T_s"] = Ts
    out["ocp_T_max_difference_s"] = max(abs(a - b) for a, b in zip(out["ocp_exact_T_s"], out["ocp_lbfgs_T_s"]))
    out["ocp_speedup"] = {f"{d:g}m": out[f"ocp_exact_{d:g}m_s"] / out[f"ocp_lbfgs_{d:g}m_s"] for d in OCP_DISTANCES}
    return out


#: the replan section: the scoreboard's 1 m minimum-time plan believed 20 % long, re-planned every
#: 5 periods on the true (shorter) swing
REPLAN_DISTANCE, REPLAN_LENGTH_SCALE = 1.0, 1.2


@section("replan")
def bench_replan(cfg: BenchConfig) -> dict[str, Any]:
    """The shrinking-horizon re-plan (:mod:`traydesign.planner.replan`) warm-started from the
    current plan beside the same re-plan started cold (zero input), on the same states: the
    scoreboard's 1 m minimum-time plan on a model 20 % too long, played on the true swing and
    re-planned every 5 periods.  CPU seconds per re-plan (median, worst), IPOPT iterations, how
    many met their deadline of 20 iterations and the cold / warm ratio of the medians; and the
    time of building the re-planner (once per plan)."""
    from .params import preset
    from .planner.bounds import equivalent_length, planned_transport
    from .planner.replan import ReplanSettings, ShrinkingHorizon, SwingState, interval_fn
    from .scoreboard.replan import REPLAN

    true = equivalent_length(preset(cfg.preset))
    believed = true * REPLAN_LENGTH_SCALE
    plan = planned_transport(believed, REPLAN_DISTANCE, 0.04, 1.0, 1.0, 5.0).u[:, 0]
    n = len(plan)
    t0 = time.process_time()
    sh = ShrinkingHorizon(believed, REPLAN_DISTANCE, 0.04, n, 1.0, 1.0, 5.0, REPLAN)
    build_s = time.process_time() - t0
    loose = ShrinkingHorizon(believed, REPLAN_DISTANCE, 0.04, n, 1.0, 1.0, 5.0,
                             ReplanSettings(REPLAN.every, 500, None, REPLAN.min_remaining))
    truth = interval_fn(true, 0.04)  # the true swing, one period
    s, a = SwingState(0.0, 0.0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0)).vector(), plan.copy()
    rows = {"warm": [], "cold": []}
    for j in range(n):
        if j and j % REPLAN.every == 0 and n - j >= REPLAN.min_remaining:
            st = SwingState.of(s)
            for key, warm in (("warm", True), ("cold", False)):
                r = loose.solve(j, st, a, warm=warm)
                rows[key].append((r.cpu_s, r.iterations, r.ok))
            kept = sh.solve(j, st, a)  # capped as the scoreboard's re-plans (20 iterations), applied at once here
            if kept.ok:
                a[j:] = kept.accel
        s = np.asarray(truth(s, a[j])).ravel()
    out: dict[str, Any] = {"replan_build_cpu_s": build_s, "replan_plan_intervals": n,
                           "replan_deadline_iterations": REPLAN.max_iter, "replan_every_periods": REPLAN.every}
    for key, rr in rows.items():
        cpu = [c for c, _, _ in rr]
        out[f"replan_{key}_cpu_s_median"] = float(np.median(cpu))
        out[f"replan_{key}_cpu_s_worst"] = max(cpu)
        out[f"replan_{key}_iterations"] = [i for _, i, _ in rr]
        out[f"replan_{key}_within_deadline"] = sum(ok and i <= REPLAN.max_iter for _, i, ok in rr)
    out["replan_solves"] = len(rows["warm"])
    out["replan_cold_over_warm"] = out["replan_cold_cpu_s_median"] / out["replan_warm_cpu_s_median"]
    return out


def _qp_build_ms(threads: int) -> float:
    """Median time (ms) of building the scoreboard MPC's condensed QP with BLAS on ``threads``."""
    from threadpoolctl import threadpool_limits

    from .codegen.mpc_law import scoreboard_mpc
    from .controllers.mpc.qp import build_qp
    from .params import preset

    cfg = scoreboard_mpc(preset("paper")).cfg
    with threadpool_limits(threads, user_api="blas"):
        tt = []
        for _ in range(BLAS_BUILDS):
            t0 = time.perf_counter()
            build_qp(cfg)
            tt.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(tt))


#: the blas section: condensed-QP builds per worker
BLAS_BUILDS = 20


@section("blas")
def bench_blas(cfg: BenchConfig) -> dict[str, Any]:
    """The scoreboard MPC's condensed-QP build in two map workers at once (as a study runs it),
    with BLAS on one thread each (what the map's workers get) and on two: median ms per build."""
    from .parallel import pmap

    one = pmap(_qp_build_ms, [1, 1], jobs=2, progress=False)
    two = pmap(_qp_build_ms, [2, 2], jobs=2, progress=False)
    return {"blas_qp_build_ms_1_thread": float(np.median(one)), "blas_qp_build_ms_2_threads": float(np.median(two)),
            "blas_ratio_2_over_1": float(np.median(two) / np.median(one))}


#: the fastest section's cases: (name, :class:`~traydesign.planner.PlanRequest` fields, goal wall s for the block path)
FASTEST_CASES = (
    ("nominal", dict(distance=1.0, a_max=3.0), 1.0),
    ("robust4", dict(distance=1.0, a_max=1.0, robust_offset=0.05, directions=4), 10.0),
    ("robust8_3m", dict(distance=3.0, a_max=1.0, v_max=1.0, robust_offset=0.05, directions=8), 60.0),
    ("grid", dict(distance=1.0, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.05, directions=2, period=0.04), 10.0),
)
#: IPOPT iterations given to the facet path per solve in the side-by-side (it took > 1,500 s on robust4)
FASTEST_FACETS_ITER = 150
FASTEST_BUDGET_S = 120.0  #: CPU s per request and path of a case (a request cut off is "not established")
FASTEST_SWEEP = 20  #: random requests of the reliability sweep
FASTEST_SWEEP_BUDGET_S = 60.0  #: CPU s per request of the sweep and of its perturbed re-solves
#: the sweep's accepted requests re-solved from seeds perturbed by 1e-6 (iteration counts compared): all
FASTEST_PERTURBED = FASTEST_SWEEP
FASTEST_PERTURBED_SPREAD = 0.3  #: the goal: perturbed iteration counts within this fraction
#: the sweep's paths beside today's, as :data:`GRID_CHANGES`: how the text names each one and the
#: :class:`~traydesign.planner.Strategy` fields it undoes
SWEEP_CHANGES = {
    "per_model": ("with each model's own rest rows", {"rest_rows": "per-model"}),
    "low_mu": ("with the free-time solves from mu_init 1e-3 (the previous path)", {"free_time_mu_init": 1e-3}),
    "nominal_start": ("with the robust solve from the nominal optimum under the adaptive barrier from mu_init 1e-3",
                      {"robust_start": "nominal", "free_time_barrier": "adaptive", "free_time_mu_init": 1e-3}),
}
#: the sweep paths whose accepted requests are re-solved from perturbed seeds ("": today's)
PERTURBED_PATHS = ("", "low_mu", "nominal_start")


def _path_key(base: str, path: str) -> str:
    """The result key of a sweep ``path`` (``base`` for today's, ``""``; else ``base_path``)."""
    return f"{base}_{path}" if path else base


def _plan_outcome(p) -> str:
    """accepted | optimal (not replayed) | rejected | infeasible (certified) | not established."""
    if p.accepted:
        return "accepted"
    return p.status if p.status in ("optimal", "rejected", "infeasible") else "not established"


def _timed_plan(system, kw: dict, solver, max_iter: int = 3000, budget_s: float | None = FASTEST_BUDGET_S,
                accept: bool = False, seed_scale: float = 1.0) -> dict[str, Any]:
    """One request on ``solver`` within ``budget_s`` CPU s: wall and CPU s, outcome, T, iterations,
    message; a request refused up front: outcome 'refused' and the reason."""
    import time as _t

    from .planner import PlanRequest, TrayKind, plan

    t0, c0 = _t.perf_counter(), _t.process_time()
    try:
        p = plan(PlanRequest(system, tray=TrayKind.HANGING, accept=accept, max_iter=max_iter, solver=solver,
                             budget_s=budget_s, seed_scale=seed_scale, **kw))
    except ValueError as exc:
        return {"wall_s": _t.perf_counter() - t0, "cpu_s": _t.process_time() - c0, "outcome": "refused",
                "status": "refused", "T_s": None, "iterations": 0, "message": str(exc)}
    return {"wall_s": _t.perf_counter() - t0, "cpu_s": _t.process_time() - c0, "outcome": _plan_outcome(p),
            "status": p.status, "T_s": p.T if p.status in ("optimal", "rejected") else None,
            "iterations": p.iterations, "message": p.message, "intervals": int(len(p.accel)),
            "attempts": [f"{a.what}: {a.status} in {a.iterations}" for a in p.attempts],
            "s_min_simulated": p.s_min_simulated if p.checks else None}


def sweep_requests(count: int, seed: int = 0) -> list[dict[str, Any]]:
    """``count`` random plan requests: distance 0.2-5 m, a_max 0.5-3 m/s^2, offsets 0-5 cm in 2, 4
    or 8 directions, half with a jerk bound (2-10 m/s^3), half with a speed bound (0.5-1.5 m/s)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        kw = {"distance": round(float(rng.uniform(0.2, 5.0)), 3), "a_max": round(float(rng.uniform(0.5, 3.0)), 3),
              "robust_offset": round(float(rng.uniform(0.0, 0.05)), 4), "directions": int(rng.choice([2, 4, 8]))}
        if rng.uniform() < 0.5:
            kw["j_max"] = round(float(rng.uniform(2.0, 10.0)), 2)
        if rng.uniform() < 0.5:
            kw["v_max"] = round(float(rng.uniform(0.5, 1.5)), 2)
        out.append(kw)
    return out


def _sweep_summary(key: str, sweep: list[dict[str, Any]]) -> dict[str, Any]:
    """The sweep's runs under ``key``, its counts by outcome under ``key_<outcome>``, the median
    CPU s and the worst wall and CPU s of the requests not refused."""
    out: dict[str, Any] = {key: sweep}
    for kind in ("accepted", "refused", "infeasible", "rejected", "not established"):
        out[f"{key}_{kind.replace(' ', '_')}"] = sum(r["outcome"] == kind for r in sweep)
    solved = [r for r in sweep if r["outcome"] != "refused"]
    out[f"{key}_wall_s_median"] = float(np.median([r["wall_s"] for r in solved])) if solved else 0.0
    out[f"{key}_cpu_s_median"] = float(np.median([r["cpu_s"] for r in solved])) if solved else 0.0
    out[f"{key}_wall_s_max"] = max((r["wall_s"] for r in solved), default=0.0)
    out[f"{key}_cpu_s_max"] = max((r["cpu_s"] for r in solved), default=0.0)
    return out


def _path_summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """Median wall and CPU s over the cases of one path and its worst call."""
    worst = max(rows, key=lambda r: r["wall_s"])
    return {"wall_s_median": float(np.median([r["wall_s"] for r in rows])),
            "cpu_s_median": float(np.median([r["cpu_s"] for r in rows])),
            "iterations_median": float(np.median([r["iterations"] for r in rows])),
            "worst_case": worst["case"], "worst_wall_s": worst["wall_s"], "worst_cpu_s": worst["cpu_s"]}


#: the grid section's plans: the scoreboard's 1 m robust plan from rest and from its disturbed
#: start (10 deg about world y, robust to the 3.7 cm the object keeps its margin at there), and
#: its 3 m plan from rest; each search ends on a grid size IPOPT certifies infeasible
GRID_CASES = (
    ("grid_1m", dict(distance=1.0, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.05, directions=2, period=0.04)),
    ("grid_1m_from_10deg", dict(distance=1.0, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.037, directions=2,
                                period=0.04, start=(0.0, math.radians(10.0), 0.0))),
    ("grid_3m", dict(distance=3.0, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.05, directions=2, period=0.04)),
)
GRID_GOAL_S = 10.0  #: wall s, the goal for one scoreboard grid plan
#: the grid section's paths between today's search and the earlier one: for each, how the text
#: names its change and the :class:`~traydesign.planner.Strategy` fields it undoes (values as
#: their enum's value; :func:`_undone`)
GRID_CHANGES = {"ipopt_down": ("with IPOPT's certificates on the way down", {"elastic_down": False}),
                "auto_order": ("with MUMPS's own ordering", {"ordering": "auto"}),
                "near_start": ("with the robust solve started near its bounds", {"pushed_start": False}),
                "nominal_start": ("with the robust solve started from the nominal optimum", {"robust_start": "nominal"}),
                "adaptive_free": ("with the adaptive barrier on the free-time solves", {"free_time_barrier": "adaptive"}),
                "elastic_nominal": ("with the nominal model in the elastic solves", {"elastic_nominal": True})}
GRID_PATHS = ("today", *GRID_CHANGES, "earlier")  #: the paths, run one after the other for each case


def _undone(undo: dict[str, Any]):
    """Today's :class:`~traydesign.planner.Strategy` with the fields of ``undo`` set (each value
    converted to its field's type: an enum from its value)."""
    from .planner import Strategy

    today = Strategy()
    return replace(today, **{name: type(getattr(today, name))(value) for name, value in undo.items()})


@section("grid")
def bench_grid(cfg: BenchConfig) -> dict[str, Any]:
    """The scoreboard's robust grid plans (:data:`GRID_CASES`, replayed and accepted) by today's
    search beside the earlier one, alternating in one run: today's estimates the grid size on a
    coarse free-time problem (:data:`traydesign.planner.transport.ESTIMATE_NODES_PER_S`) and solves
    with today's :class:`~traydesign.planner.Strategy`; the earlier one estimates on
    :data:`~traydesign.planner.transport.NODES_PER_S` intervals a second
    (:func:`~traydesign.planner.transport.free_intervals`) and solves with
    :meth:`Strategy.earlier() <traydesign.planner.Strategy.earlier>` (both with today's iteration
    cap and walk down).  Between them, today's search with one choice undone (:data:`GRID_CHANGES`).
    Wall and CPU s, iterations, the attempts, medians, the worst plan, the CPU ratios of each path
    over today's and whether each found today's plan."""
    from .params import preset
    from .planner import PlanRequest, Solver, Strategy, TrayKind, TrayStart
    from .planner.transport import free_intervals

    system = preset(cfg.preset)
    out: dict[str, Any] = {}
    rows: dict[str, list] = {key: [] for key in GRID_PATHS}

    def same(a, b):
        return a.get("intervals") == b.get("intervals") and a["status"] == b["status"]

    for name, kw in GRID_CASES:
        kw = dict(kw)
        if "start" in kw:
            kw["start"] = TrayStart(kw["start"])
        n_old = free_intervals(PlanRequest(system, tray=TrayKind.HANGING, **kw), estimate_only=False)
        changes = {"today": {}, **{key: {"strategy": _undone(undo)} for key, (_, undo) in GRID_CHANGES.items()},
                   "earlier": {"n": n_old, "strategy": Strategy.earlier()}}
        runs = {key: _timed_plan(system, {**kw, **changes[key]}, Solver.BLOCKS, budget_s=None, accept=True)
                for key in GRID_PATHS}
        today = runs["today"]
        for key, r in runs.items():
            rows[key].append({**r, "case": name})
        out[name] = {**runs, "ratio_cpu_earlier_over_today": runs["earlier"]["cpu_s"] / today["cpu_s"],
                     "same_plan": same(today, runs["earlier"])}
        for key in GRID_CHANGES:
            out[name][f"ratio_cpu_{key}_over_today"] = runs[key]["cpu_s"] / today["cpu_s"]
            out[name][f"same_plan_{key}"] = same(today, runs[key])
    for key, rr in rows.items():
        out[f"grid_{key}_summary"] = _path_summary(rr)
    out["grid_ratio_median_cpu"] = out["grid_earlier_summary"]["cpu_s_median"] / out["grid_today_summary"]["cpu_s_median"]
    for key in GRID_CHANGES:
        out[f"grid_ratio_median_cpu_{key}"] = (out[f"grid_{key}_summary"]["cpu_s_median"]
                                               / out["grid_today_summary"]["cpu_s_median"])
    out["grid_goal_wall_s"] = GRID_GOAL_S
    return out


@section("fastest")
def bench_fastest(cfg: BenchConfig) -> dict[str, Any]:
    """The friction-constrained minimum-time planner, paper preset: each case of
    :data:`FASTEST_CASES` by the block path (generator-form forces, block derivatives) and the
    facet path (facet rows, MX derivatives; at most :data:`FASTEST_FACETS_ITER` iterations a
    solve) side by side, each request within :data:`FASTEST_BUDGET_S` CPU s (cut off: "not
    established") -- wall and CPU s, IPOPT iterations, T, medians, the worst call and the ratios;
    then a reliability sweep of :data:`FASTEST_SWEEP` random requests on the block path within
    :data:`FASTEST_SWEEP_BUDGET_S` each (accepted after the replay of every planned model,
    refused up front with a reason, certified infeasible, rejected, or not established), beside
    the same sweep with a choice of today's :class:`~traydesign.planner.Strategy` undone
    (:data:`SWEEP_CHANGES`: ``fastest_sweep_<key>*``, with the median CPU ratio over today's), and
    for :data:`PERTURBED_PATHS` the iteration counts of the accepted requests from seeds scaled by
    1 +- 1e-6 (:func:`_perturbed`, ``fastest_perturbed_<key>*``)."""
    from .params import preset
    from .planner import Solver

    system = preset(cfg.preset)
    out: dict[str, Any] = {}
    paths: dict[str, list] = {"blocks": [], "facets": []}
    for name, kw, goal in FASTEST_CASES:
        new = _timed_plan(system, kw, Solver.BLOCKS)
        old = _timed_plan(system, kw, Solver.FACETS, FASTEST_FACETS_ITER)
        paths["blocks"].append({**new, "case": name})
        paths["facets"].append({**old, "case": name})
        out[f"fastest_{name}"] = {"blocks": new, "facets": old, "goal_wall_s": goal,
                                  "meets_goal": new["status"] == "optimal" and new["wall_s"] <= goal,
                                  "ratio_wall_facets_over_blocks": old["wall_s"] / new["wall_s"],
                                  "ratio_cpu_facets_over_blocks": old["cpu_s"] / new["cpu_s"],
                                  "T_difference_s": (None if new["T_s"] is None or old["T_s"] is None
                                                     else new["T_s"] - old["T_s"])}
    for key, rows in paths.items():
        out[f"fastest_{key}_summary"] = _path_summary(rows)
    out["fastest_ratio_median_wall"] = (out["fastest_facets_summary"]["wall_s_median"]
                                        / out["fastest_blocks_summary"]["wall_s_median"])
    for path, (_, undo) in {"": ("", {}), **SWEEP_CHANGES}.items():
        how, key = _undone(undo), _path_key("fastest_sweep", path)
        sweep = [{"request": kw, **_timed_plan(system, {**kw, "strategy": how}, Solver.BLOCKS,
                                               budget_s=FASTEST_SWEEP_BUDGET_S, accept=True)}
                 for kw in sweep_requests(FASTEST_SWEEP)]
        out.update(_sweep_summary(key, sweep))
        if path:
            out[f"fastest_sweep_ratio_cpu_{path}_over_today"] = (out[f"{key}_cpu_s_median"]
                                                                 / out["fastest_sweep_cpu_s_median"])
        if path in PERTURBED_PATHS:
            out.update(_perturbed(_path_key("fastest_perturbed", path), system, out[key], how))
    return out


def _perturbed(key: str, system, sweep: list[dict[str, Any]], how) -> dict[str, Any]:
    """The first :data:`FASTEST_PERTURBED` accepted requests of ``sweep`` re-solved with ``how``
    from seeds scaled by 1 +- 1e-6: under ``key`` each one's iteration counts and largest relative
    change; ``key_within_goal`` how many stay within :data:`FASTEST_PERTURBED_SPREAD`, of
    ``key_count``, and ``key_worst`` the largest change."""
    from .planner import Solver

    rows = []
    for r in [r for r in sweep if r["outcome"] == "accepted"][:FASTEST_PERTURBED]:
        runs = [_timed_plan(system, {**r["request"], "strategy": how}, Solver.BLOCKS, budget_s=FASTEST_SWEEP_BUDGET_S,
                            seed_scale=1.0 + eps) for eps in (1e-6, -1e-6)]
        its = [p["iterations"] for p in runs]
        change = max(abs(i - r["iterations"]) / r["iterations"] for i in its)
        rows.append({"request": r["request"], "iterations": r["iterations"], "perturbed_iterations": its,
                     "perturbed_outcomes": [p["outcome"] for p in runs], "max_relative_change": change,
                     "within_goal": change <= FASTEST_PERTURBED_SPREAD})
    return {key: rows, f"{key}_count": len(rows), f"{key}_within_goal": sum(p["within_goal"] for p in rows),
            f"{key}_worst": max((p["max_relative_change"] for p in rows), default=0.0)}


@dataclass(frozen=True)
class EstimatorCase:
    """One run of the estimator section: the tray released ``tilt_deg`` (deg, about world y: a
    swing along x) from its hanging rest, on a rope ``length_ratio`` times the modelled length;
    ``move`` (m): a :data:`ESTIMATOR_MOVE` transport along +x in the hardware loop (0: the base
    holds still); ``late``: the tray measurement arrives :data:`ESTIMATOR_LATENCY` periods late."""

    name: str
    tilt_deg: float
    length_ratio: float = 1.0
    move: float = 0.0
    late: bool = False


#: the estimator section's runs (a free swing of 10 deg and of about the settle speed, the latter
#: on a rope 20 % longer than modelled and measured late, and a transport from a 10 deg start)
ESTIMATOR_CASES = (
    EstimatorCase("free10", 10.0),
    EstimatorCase("free03", 0.3),
    EstimatorCase("free03long", 0.3, length_ratio=1.2),
    EstimatorCase("move10", 10.0, move=1.0),
    EstimatorCase("free03late2", 0.3, late=True),
)
ESTIMATOR_PERIOD = 0.04  #: s, the hardware loop's control period (25 Hz)
ESTIMATOR_SEEDS = 5  #: noise sequences every estimator is fed (the same for all)
ESTIMATOR_DURATION = 10.0  #: s simulated per run
ESTIMATOR_MIN_DURATION = 2.5  #: s, the shortest run whose swing frequency and phase can be read (two periods)
ESTIMATOR_LATENCY = 2  #: control periods of a late case's tray measurement
ESTIMATOR_MOVE = "ruckig-zv+mpc"  #: the move case's candidate (the controllers study's winner)
#: the hardware loop's estimator before the Kalman filter (the rule's pick at the identified frequency alone)
HOLT_PREVIOUS = {"kind": "holt", "alpha": 0.4, "beta": 0.35, "position": "smoothed"}


class _Echo:
    """A controller returning the observation it is given (to read what a measurement layer passes on)."""

    def reset(self) -> None:
        pass

    def __call__(self, t, obs):
        return obs


def _estimator_runs(system, case: EstimatorCase, estimator, seeds: int, duration: float):
    """The case's hardware-loop runs with ``estimator`` in the loop: ``(results, task)``, one
    :class:`~traydesign.engine.SimResult` per seed for a move (the closed loop depends on the
    noise) and one for a free swing (the base holds still whatever it measures); ``task`` the
    move's :class:`~traydesign.scoreboard.Task` or ``None``."""
    import math

    from .controllers.base import Hold, VelocityCommandLoop
    from .controllers.shaping import MotionLimits
    from .scoreboard import (NOISE_STD, Candidate, ControllerModel, Loop, Task, build, calibrated_start,
                             loop_mpc_options, wrap_loop)
    from .sim import simulate
    from .studies import controllers as C

    true = system if case.length_ratio == 1 else system.with_(length=system.length * case.length_ratio)
    rotvec, rest_xy = calibrated_start(true, np.array([0.0, math.radians(case.tilt_deg), 0.0]))
    if not case.move:
        loop = VelocityCommandLoop(Hold(), ESTIMATOR_PERIOD)
        return [simulate(true, loop, duration=duration, dt=DT, initial_rotvec=rotvec)], None
    task = Task(case.move, MotionLimits(**C.config()["limits"]), ESTIMATOR_PERIOD)
    cand, model = Candidate.parse(ESTIMATOR_MOVE), ControllerModel(system, 1.0, rest_xy)
    # as on the scoreboard: the MPC runs the near-rest schedule for the loop's estimator
    mpc_options = loop_mpc_options(cand, Loop.HARDWARE, estimator, NOISE_STD, ESTIMATOR_PERIOD, model)
    out = []
    for seed in range(seeds):
        ctrl, _ = build(cand, task, model, mpc_options)
        outer, _ = wrap_loop(ctrl, Loop.HARDWARE, task, seed=seed, noise_std=NOISE_STD, estimator=estimator,
                             latency=ESTIMATOR_LATENCY if case.late else 0)
        out.append(simulate(true, outer, duration=duration, dt=DT, initial_rotvec=rotvec,
                            target_world=task.target_world))
    return out, task


def _control_instants(res) -> np.ndarray:
    """Indices of ``res``'s samples at the control instants (every :data:`ESTIMATOR_PERIOD`)."""
    return np.arange(0, len(res.t), int(round(ESTIMATOR_PERIOD / DT)))


def _fourier(t: np.ndarray, x: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """Hann-windowed Fourier coefficients of ``x`` (n, m) sampled at ``t`` (n,) at each ``omega``
    (k,) rad/s: (k, m) complex."""
    win = np.hanning(len(t) + 2)[1:-1]
    return np.exp(-1j * np.outer(omega, t)) @ (win[:, None] * x)


def _swing_frequency(t: np.ndarray, v_rel: np.ndarray, omega_model: float) -> float:
    """The dominant frequency (rad/s) of the true relative tray velocity ``v_rel`` (n, 2) within
    0.6-1.4 times the model's ``omega_model``: the windowed spectrum's peak, refined on a grid
    100 times finer."""
    grid = np.linspace(0.6, 1.4, 801) * omega_model
    k = int(np.argmax(np.sum(np.abs(_fourier(t, v_rel, grid)) ** 2, axis=1)))
    fine = np.linspace(grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)], 201)
    return float(fine[np.argmax(np.sum(np.abs(_fourier(t, v_rel, fine)) ** 2, axis=1))])


def _replay(estimator, res, seeds: int, late: bool) -> np.ndarray:
    """``estimator``'s horizontal tray velocity estimates (seeds, n, 2) (m/s, world) on the
    observations of ``res`` at the control instants, through the hardware loop's
    measurement (:class:`~traydesign.controllers.measurement.Measured`, the 1 mm noise of seeds
    0..seeds-1, the same for every estimator), :data:`ESTIMATOR_LATENCY` periods late if ``late``."""
    from .controllers.base import Observation
    from .controllers.measurement import Delayed, Measured
    from .scoreboard import NOISE_STD

    idx = _control_instants(res)
    out = np.zeros((seeds, len(idx), 2))
    for seed in range(seeds):
        loop = Measured(_Echo(), noise_std=NOISE_STD, seed=seed, estimator=estimator)
        if late:
            loop = Delayed(loop, ESTIMATOR_LATENCY)
        for i, k in enumerate(idx):
            obs = Observation(float(res.t[k]), res.r[k].copy(), res.r_dot[k].copy(), res.r_tray[k].copy(),
                              res.v_tray[k].copy())
            out[seed, i] = loop(obs.t, obs).v_tray_world[:2]
    return out


def _estimate_errors(t: np.ndarray, v_true: np.ndarray, v_pivot: np.ndarray, v_hat: np.ndarray,
                     omega: float) -> dict[str, float]:
    """Velocity RMS error (mm/s, of the horizontal error vector over every sample and seed) and
    the gain and lag (ms, > 0: the estimate lags) at the swing frequency ``omega`` (rad/s) of the
    estimated relative tray velocity: the seeds' mean ratio of its windowed Fourier coefficients
    to the truth's (least squares over the two axes).  ``v_true``, ``v_pivot`` (n, 2), ``v_hat``
    (seeds, n, 2), m/s, world."""
    err = v_hat - v_true[None]
    X = _fourier(t, v_true - v_pivot, np.array([omega]))[0]
    G = np.mean([np.vdot(X, _fourier(t, v - v_pivot, np.array([omega]))[0]) / np.vdot(X, X) for v in v_hat])
    return {"velocity_rms_mm_s": 1e3 * float(np.sqrt(np.mean(np.sum(err**2, axis=-1)))),
            "lag_ms": 1e3 * float(-np.angle(G) / omega), "gain": float(abs(G))}


def _settle_times(runs, task) -> list[float | None]:
    """Each run's settle time (s, the scoreboard's :func:`~traydesign.scoreboard.settle_time`:
    relative tray speed < 1 cm/s and pivot within 1 cm of ``task``'s target to the end, held
    1 s; ``None`` if never)."""
    from .scoreboard import settle_time

    return [settle_time(r.t, r.relative_tray_speed(), np.linalg.norm(r.r[:, :2] - task.target_world[:2], axis=1))
            for r in runs]


@section("estimator")
def bench_estimator(cfg: BenchConfig, seeds: int = ESTIMATOR_SEEDS, duration: float = ESTIMATOR_DURATION,
                    cases: tuple[EstimatorCase, ...] = ESTIMATOR_CASES) -> dict[str, Any]:
    """The tray estimators of the hardware loop side by side on the same runs and noise: the
    rule's (:func:`~traydesign.scoreboard.hardware_estimator`; for a late case also
    the rule's filter for that latency, ``rule_late``), the previous :data:`HOLT_PREVIOUS` and the
    rule's best holt.  Each case of ``cases`` is simulated (full simulator, 25 Hz
    velocity-controlled base; a move with the rule's estimator in the loop), its true
    observations at the control instants recorded, and every estimator fed them with the same
    1 mm noise of ``seeds`` seeds: velocity RMS error (mm/s), lag (ms) and gain at the run's
    swing frequency (:func:`_estimate_errors`), the ratio holt_previous / rule of the RMS error;
    for a move, the median settle time (s) over the seeds with each estimator in the loop."""
    import math

    from .controllers.measurement import choose_estimator, estimator_from
    from .controllers.mpc import REST_SPEED
    from .controllers.shaping import swing_period
    from .limits import REPEATS, check_count
    from .params import preset
    from .scoreboard import NOISE_STD, hardware_estimator

    check_count("seeds", seeds, REPEATS)
    if not (isinstance(duration, (int, float)) and duration >= ESTIMATOR_MIN_DURATION):
        raise ValueError(f"duration must be at least {ESTIMATOR_MIN_DURATION:g} s (two swing periods), "
                         f"got {duration!r}")
    system = preset(cfg.preset)
    omega = 2 * math.pi / swing_period(system, (1.0, 0.0, 0.0))
    rule = hardware_estimator(NOISE_STD, ESTIMATOR_PERIOD, cfg.preset)
    late = choose_estimator(NOISE_STD, ESTIMATOR_PERIOD, omega, REST_SPEED, latency=ESTIMATOR_LATENCY)[0]
    holt = choose_estimator(NOISE_STD, ESTIMATOR_PERIOD, omega, REST_SPEED)[1]["holt"]  # its fields and numbers
    holt = estimator_from({k: holt[k] for k in ("kind", "alpha", "beta", "position")})
    fixed = {"rule": rule, "holt_previous": estimator_from(HOLT_PREVIOUS), "holt_rule_best": holt}
    out: dict[str, Any] = {"estimator_rule_choice": rule.label(), "estimator_rule_late": late.label(),
                           "estimator_holt_rule_best": holt.label()}
    for case in cases:
        runs, task = _estimator_runs(system, case, rule, seeds, duration)
        rec = runs[0]  # the rule's run (noise of seed 0): what every estimator is fed
        idx = _control_instants(rec)
        t, v_true, v_pivot = rec.t[idx], rec.v_tray[idx, :2], rec.r_dot[idx, :2]
        w = _swing_frequency(t, v_true - v_pivot, omega)
        ests = fixed | ({"rule_late": late} if case.late else {})
        pre = f"estimator_{case.name}_"
        for name, est in ests.items():
            errs = _estimate_errors(t, v_true, v_pivot, _replay(est, rec, seeds, case.late), w)
            out |= {f"{pre}{name}_{k}": v for k, v in errs.items()}
        out[f"{pre}ratio_holt_over_rule_velocity_rms"] = (out[f"{pre}holt_previous_velocity_rms_mm_s"]
                                                          / out[f"{pre}rule_velocity_rms_mm_s"])
        out[f"{pre}swing_frequency_rad_s"] = w
        if task is None:
            continue
        for name, est in ests.items():
            settled = _settle_times(runs if est is rule else _estimator_runs(system, case, est, seeds, duration)[0],
                                    task)
            out[f"{pre}{name}_unsettled_runs"] = sum(s is None for s in settled)
            if all(s is not None for s in settled):
                out[f"{pre}{name}_settle_s"] = float(np.median(settled))
    return out


def run(cfg: BenchConfig | None = None, sections: list[str] | None = None,
        progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the named ``sections`` (all by default, in :data:`SECTIONS` order); one flat dict
    plus ``sections`` (names run) and ``bench_wall_s``."""
    cfg = cfg or BenchConfig()
    names = [n for n, _ in SECTIONS]
    if sections is not None and not list(sections):
        raise ValueError(f"sections: none given (choose from {', '.join(names)})")
    if sections is not None:
        unknown = [s for s in sections if s not in names]
        if unknown:
            raise ValueError(f"sections: unknown section {unknown[0]!r} (choose from {', '.join(names)})")
    todo = [(n, f) for n, f in SECTIONS if sections is None or n in sections]
    out: dict[str, Any] = {}
    t0 = time.perf_counter()
    for name, fn in todo:
        if progress is not None:
            progress(name)
        out.update(fn(cfg))
    out["sections"] = [n for n, _ in todo]
    out["bench_wall_s"] = time.perf_counter() - t0
    return out


def format_text(res: dict[str, Any]) -> str:
    """A short human report of :func:`run`'s result."""
    lines = []
    if "step_us_fast" in res:
        lines += [
            "per simulation step (median, nominal 16 s run, same loop, only the contact solver differs):",
            f"  fast path (Clarabel API)  {res['step_us_fast']:8.1f} us   "
            f"(open loop {res['step_us_fast_open_loop']:.1f}, stabilizer {res['step_us_fast_stabilizer']:.1f})",
            f"  CVXPY reference           {res['step_us_cvxpy']:8.1f} us   "
            f"(open loop {res['step_us_cvxpy_open_loop']:.1f}, stabilizer {res['step_us_cvxpy_stabilizer']:.1f})",
            f"  speedup                   {res['speedup']:8.1f} x    "
            f"(open loop {res['speedup_open_loop']:.1f}, stabilizer {res['speedup_stabilizer']:.1f}); "
            f"s_min differs by {res['s_min_abs_diff']:.1e} N",
        ]
    if "solve_us_fast" in res:
        lines.append(f"contact solve alone: fast {res['solve_us_fast']:.1f} us, CVXPY {res['solve_us_cvxpy']:.1f} us; "
                     f"demand evaluation {res['demand_us']:.2f} us")
    if "nominal_sim_s" in res:
        lines.append(f"nominal simulation ({res['nominal_steps']} steps): {res['nominal_sim_s']:.3f} s wall, "
                     f"{res['nominal_cpu_s']:.3f} s CPU")
    if "engine_mujoco_s" in res:
        lines.append(f"nominal run per engine (median / worst): traydesign {res['engine_traydesign_s']:.3f} / "
                     f"{res['engine_traydesign_worst_s']:.3f} s, MuJoCo (1 ms steps) {res['engine_mujoco_s']:.3f} / "
                     f"{res['engine_mujoco_worst_s']:.3f} s: {res['engine_ratio_mujoco_over_traydesign']:.2f}x")
    for pre in ("codegen_", "codegen_mpc_"):
        if f"{pre}ns_per_call_c" in res:
            lines.append(f"generated {res[pre + 'controller']} step: C {res[pre + 'ns_per_call_c'] / 1e3:.2f} us/call, "
                         f"ctypes binding {res[pre + 'ns_per_call_python_binding'] / 1e3:.1f} us "
                         f"({res[pre + 'ratio_binding_over_c']:.1f}x), CasADi in Python "
                         f"{res[pre + 'ns_per_call_python_casadi'] / 1e3:.1f} us "
                         f"({res[pre + 'ratio_casadi_over_c']:.1f}x); goal <= "
                         f"{res[pre + 'goal_ns_per_call_c'] / 1e3:g} us: {'met' if res[pre + 'meets_goal'] else 'NOT met'}")
    if "codegen_mpc_all_rows_us_p50" in res:
        lines.append(f"  mpc in aggressive closed loops ({res['codegen_mpc_qp_constraints']} rows, "
                     f"{res['codegen_mpc_iter_budget']} iterations a step) vs every-step rows, no budget "
                     f"({res['codegen_mpc_all_rows_qp_constraints']} rows): p50 {res['codegen_mpc_us_p50']:.1f} vs "
                     f"{res['codegen_mpc_all_rows_us_p50']:.1f} us, p99 {res['codegen_mpc_us_p99']:.1f} vs "
                     f"{res['codegen_mpc_all_rows_us_p99']:.1f} us, max {res['codegen_mpc_us_max']:.1f} vs "
                     f"{res['codegen_mpc_all_rows_us_max']:.1f} us (each call's best pass "
                     f"{res['codegen_mpc_worst_call_best_pass_us']:.1f} vs "
                     f"{res['codegen_mpc_all_rows_worst_call_best_pass_us']:.1f}); LQR-fallback steps "
                     f"{res['codegen_mpc_fallback_steps']} vs {res['codegen_mpc_all_rows_fallback_steps']} of "
                     f"{res['codegen_mpc_calls']}")
    if "executors_samples_per_s_local_1" in res:
        lines.append(f"robustness samples ({res['executors_samples']} x {res['executors_candidate']}, "
                     f"{res['executors_duration_s']:g} s simulated each; median "
                     f"{res['executors_sample_s_median']:.2f} s, "
                     f"worst {res['executors_sample_s_worst']:.2f} s): 1 local worker "
                     f"{res['executors_samples_per_s_local_1']:.2f}/s, 2 local workers "
                     f"{res['executors_samples_per_s_local_2']:.2f}/s ({res['executors_speedup_local_2']:.2f}x), "
                     f"2-worker LocalCluster {res['executors_samples_per_s_dask_2']:.2f}/s "
                     f"({res['executors_speedup_dask_2']:.2f}x; start-up {res['executors_dask_startup_s']:.1f} s); "
                     f"identical results: {res['executors_identical']}")
        lines.append(f"  overhead per no-op task: dask scheduler {res['executors_overhead_ms_per_task_dask']:.2f} ms, "
                     f"local pool {res['executors_overhead_ms_per_task_local_2']:.2f} ms (pool start-up included)")
    if "waiter_demo_wall_s" in res:
        lines.append(f"waiter demo ({res['waiter_simulated_s']:g} s simulated, {res['waiter_sim_steps']} steps): "
                     f"{res['waiter_demo_wall_s']:.2f} s wall, {res['waiter_demo_cpu_s']:.2f} s CPU; per frame: "
                     f"render {res['waiter_render_us']:.0f} us (worst {res['waiter_render_us_worst']:.0f}), detect "
                     f"{res['waiter_detect_us']:.0f} us (worst {res['waiter_detect_us_worst']:.0f}); "
                     f"{res['waiter_controller']} step compiled {res['waiter_step_us_compiled']:.0f} us vs Python "
                     f"{res['waiter_step_us_python']:.0f} us ({res['waiter_ratio_python_over_compiled']:.2f}x)")
    if "codegen_mpc_us_p50" in res:
        lines.append(f"generated mpc step, {res['codegen_mpc_calls']} calls of aggressive closed loops: "
                     f"p50 {res['codegen_mpc_us_p50']:.1f} us, p99 {res['codegen_mpc_us_p99']:.1f}, max "
                     f"{res['codegen_mpc_us_max']:.1f} (CPU time p50 {res['codegen_mpc_cpu_us_p50']:.1f}, p99 "
                     f"{res['codegen_mpc_cpu_us_p99']:.1f}, max {res['codegen_mpc_cpu_us_max']:.1f}); set up every "
                     f"call: p50 {res['codegen_mpc_setup_every_call_us_p50']:.1f} us: "
                     f"{res['codegen_mpc_speedup']:.1f}x")
    if "mpc_python_us_p50" in res:
        lines.append(f"python mpc step: p50 {res['mpc_python_us_p50']:.1f} us, max {res['mpc_python_us_max']:.1f}; "
                     f"set up every call {res['mpc_python_setup_every_call_us_p50']:.1f} us: "
                     f"{res['mpc_python_speedup']:.1f}x")
    if "controllers_study_s" in res:
        lines.append(f"study controllers: {res['controllers_study_s']:.1f} s wall, {res['controllers_study_cpu_s']:.1f} s "
                     f"CPU, {res['controllers_closed_loop_steps']} closed-loop steps in {res['controllers_runs']} runs, "
                     f"{res['controllers_plans_solved']} plans solved")
    for model in res.get("robustness_models", ()):
        pre = f"robustness_{model.replace('-', '_')}_"
        lines.append(f"study robustness under {model}: {res[pre + 'samples']} samples x {res[pre + 'candidates']} "
                     f"candidates in {res[pre + 'study_s']:.1f} s wall, {res[pre + 'study_cpu_s']:.1f} s CPU: "
                     f"{res[pre + 's_per_100_samples_per_candidate']:.1f} s per 100 samples per candidate; "
                     f"{res[pre + 'plans_solved']} plans solved, the others found in the shared store")
    if "robustness_own_plans_study_s" in res:
        lines.append(f"study robustness under {res['robustness_own_plans_model']} again with a store of its own: "
                     f"{res['robustness_own_plans_solved']} plans solved, {res['robustness_own_plans_study_s']:.1f} s "
                     f"wall, {res['robustness_own_plans_study_cpu_s']:.1f} s CPU: "
                     f"{res['robustness_own_plans_ratio_wall_over_shared']:.2f}x the shared run's wall time")
    if "grid_ratio_median_cpu" in res:
        lines.append("robust grid plans, today's search vs the earlier one (wall / CPU s, iterations; accepted "
                     "after the replay):")
        for name, _ in GRID_CASES:
            c = res[name]
            t, e = c["today"], c["earlier"]
            lines.append(f"  {name:18s} today {t['wall_s']:6.1f} / {t['cpu_s']:5.1f} s, {t['iterations']:4d} it, "
                         f"{t['outcome']} on {t.get('intervals', 0)}; earlier {e['wall_s']:6.1f} / {e['cpu_s']:5.1f} s, "
                         f"{e['iterations']:4d} it, {e['outcome']} on {e.get('intervals', 0)}; CPU "
                         f"{c['ratio_cpu_earlier_over_today']:.2f}x; same plan: {'yes' if c['same_plan'] else 'NO'}")
            for key, (change, _) in GRID_CHANGES.items():
                if key not in c:
                    continue
                d = c[key]
                lines.append(f"  {'':18s} today {change} {d['wall_s']:6.1f} / "
                             f"{d['cpu_s']:5.1f} s, {d['iterations']:4d} it, {d['outcome']} on {d.get('intervals', 0)}; "
                             f"CPU {c[f'ratio_cpu_{key}_over_today']:.2f}x; same plan: "
                             f"{'yes' if c[f'same_plan_{key}'] else 'NO'}")
        for key in GRID_PATHS:
            if f"grid_{key}_summary" not in res:
                continue
            sm = res[f"grid_{key}_summary"]
            lines.append(f"  {key}: median {sm['wall_s_median']:.1f} s wall / {sm['cpu_s_median']:.1f} s CPU, "
                         f"worst {sm['worst_case']} {sm['worst_wall_s']:.1f} / {sm['worst_cpu_s']:.1f} s "
                         f"(goal one plan <= {res['grid_goal_wall_s']:g} s)")
        lines.append(f"  median CPU ratio earlier / today: {res['grid_ratio_median_cpu']:.2f}x"
                     + "".join(f"; {key} / today: {res[f'grid_ratio_median_cpu_{key}']:.2f}x" for key in GRID_CHANGES
                               if f"grid_ratio_median_cpu_{key}" in res))
    if "fastest_sweep" in res:
        lines.append("non-sliding minimum-time plans, block path vs facet path (wall / CPU s, iterations; "
                     f"each request within {FASTEST_BUDGET_S:g} CPU s):")
        for name, _, _ in FASTEST_CASES:
            c = res[f"fastest_{name}"]
            b, f = c["blocks"], c["facets"]
            lines.append(f"  {name:11s} blocks {b['wall_s']:6.1f} / {b['cpu_s']:5.1f} s, {b['iterations']:4d} it, "
                         f"{b['outcome']}" + (f" T {b['T_s']:.4f}" if b["T_s"] else "") + f"; facets {f['wall_s']:6.1f} / "
                         f"{f['cpu_s']:5.1f} s, {f['iterations']:4d} it, {f['outcome']}"
                         + (f" T {f['T_s']:.4f}" if f["T_s"] else "") + f"; {c['ratio_wall_facets_over_blocks']:.1f}x; "
                         f"goal <= {c['goal_wall_s']:g} s: {'met' if c['meets_goal'] else 'NOT met'}")
        for key in ("blocks", "facets"):
            sm = res[f"fastest_{key}_summary"]
            lines.append(f"  {key}: median {sm['wall_s_median']:.1f} s wall / {sm['cpu_s_median']:.1f} s CPU, "
                         f"worst {sm['worst_case']} {sm['worst_wall_s']:.1f} / {sm['worst_cpu_s']:.1f} s")
        lines.append(f"  median wall ratio facets / blocks: {res['fastest_ratio_median_wall']:.1f}x")
        lines.append(f"  sweep of {len(res['fastest_sweep'])} random requests (each within {FASTEST_SWEEP_BUDGET_S:g} "
                     f"CPU s): {res['fastest_sweep_accepted']} accepted, {res['fastest_sweep_refused']} refused up "
                     f"front, {res['fastest_sweep_infeasible']} infeasible, {res['fastest_sweep_rejected']} rejected, "
                     f"{res['fastest_sweep_not_established']} not established; median "
                     f"{res['fastest_sweep_wall_s_median']:.1f} s, worst {res['fastest_sweep_wall_s_max']:.1f} s wall")
        for path, (change, _) in SWEEP_CHANGES.items():
            pre = _path_key("fastest_sweep", path)
            if pre not in res:
                continue
            lines.append(f"  the same sweep {change}: {res[pre + '_accepted']} accepted, "
                         f"{res[pre + '_not_established']} not established; median CPU {res[pre + '_cpu_s_median']:.1f} s "
                         f"vs {res['fastest_sweep_cpu_s_median']:.1f} s "
                         f"({res[f'fastest_sweep_ratio_cpu_{path}_over_today']:.2f}x today's)")
        for path in PERTURBED_PATHS:
            pre = _path_key("fastest_perturbed", path)
            if pre not in res:
                continue
            what = SWEEP_CHANGES[path][0] if path else "today"
            lines.append(f"  seeds perturbed by +-1e-6, {what}: {res[pre + '_within_goal']} of {res[pre + '_count']} "
                         f"accepted requests within +-{100 * FASTEST_PERTURBED_SPREAD:.0f} % of their iterations, "
                         f"worst {100 * res[pre + '_worst']:.0f} %")
            for p in res[pre]:
                if not p["within_goal"]:
                    lines.append(f"    {p['request']}: {p['iterations']} -> {p['perturbed_iterations']} iterations "
                                 f"({100 * p['max_relative_change']:.0f} %)")
    if "estimator_rule_choice" in res:
        lines.append(f"tray estimators on the same recorded hardware-loop runs and noise (velocity RMS error, lag, "
                     f"gain): rule {res['estimator_rule_choice']}, for a late measurement {res['estimator_rule_late']}, "
                     f"best holt {res['estimator_holt_rule_best']}")
        tail = "_velocity_rms_mm_s"
        cases = [k[len("estimator_"):-len("_rule" + tail)] for k in res
                 if k.startswith("estimator_") and k.endswith("_rule" + tail)]
        for case in cases:
            pre = f"estimator_{case}_"
            names = [k[len(pre):-len(tail)] for k in res if k.startswith(pre) and k.endswith(tail)]
            cols = [f"{n} {res[pre + n + tail]:.2f} mm/s, {res[pre + n + '_lag_ms']:.0f} ms, "
                    f"{res[pre + n + '_gain']:.3f}" for n in names]
            settle = [f"{n} {res[pre + n + '_settle_s']:.2f} s" if pre + n + "_settle_s" in res
                      else f"{n} never in {res[pre + n + '_unsettled_runs']} run(s)"
                      for n in names if pre + n + "_unsettled_runs" in res]
            lines.append(f"  {case:11s} " + "; ".join(cols)
                         + f"; holt_previous / rule {res[pre + 'ratio_holt_over_rule_velocity_rms']:.1f}x"
                         + (f"; settled after {', '.join(settle)}" if settle else ""))
    if "ocp_speedup" in res:
        lines.append("minimum-time bound, exact Hessian vs L-BFGS: " + ", ".join(
            f"{d:g} m {res[f'ocp_exact_{d:g}m_s']:.2f} s vs {res[f'ocp_lbfgs_{d:g}m_s']:.2f} s "
            f"({res['ocp_speedup'][f'{d:g}m']:.1f}x)" for d in OCP_DISTANCES)
            + f"; T differs by {res['ocp_T_max_difference_s']:.1e} s at most")
    if "blas_ratio_2_over_1" in res:
        lines.append(f"MPC QP build in 2 workers: BLAS 1 thread {res['blas_qp_build_ms_1_thread']:.1f} ms, "
                     f"2 threads {res['blas_qp_build_ms_2_threads']:.1f} ms: {res['blas_ratio_2_over_1']:.1f}x")
    if "replan_cold_over_warm" in res:
        lines.append(f"re-plan of the rest of a 1 m move ({res['replan_solves']} re-plans, every "
                     f"{res['replan_every_periods']} periods): warm {res['replan_warm_cpu_s_median'] * 1e3:.0f} ms "
                     f"(worst {res['replan_warm_cpu_s_worst'] * 1e3:.0f}), cold "
                     f"{res['replan_cold_cpu_s_median'] * 1e3:.0f} ms (worst {res['replan_cold_cpu_s_worst'] * 1e3:.0f}): "
                     f"{res['replan_cold_over_warm']:.1f}x; within {res['replan_deadline_iterations']} iterations: "
                     f"warm {res['replan_warm_within_deadline']}, cold {res['replan_cold_within_deadline']} of "
                     f"{res['replan_solves']}; re-planner built in {res['replan_build_cpu_s']:.2f} s CPU")
    known = {"step", "contact", "nominal", "engines", "environment", "codegen", "codegen-mpc", "waiter",
             "executors", "fastest", "estimator", "mpc", "studies", "ocp", "blas", "replan", "grid"}
    extra = [n for n in res.get("sections", []) if n not in known]
    if extra:
        lines.append(f"other sections: {', '.join(extra)} (see --json)")
    if "python" in res:
        load = res["load_avg_1min"]
        lines.append(f"python {res['python']}, numpy {res['numpy']}, casadi {res['casadi']}, "
                     f"clarabel {res['clarabel']}, cvxpy {res['cvxpy']}; {res['cpus']} cpus, "
                     f"load {'?' if load is None else f'{load:.2f}'}; "
                     f"bench {res['bench_wall_s']:.1f} s")
    return "\n".join(lines)
