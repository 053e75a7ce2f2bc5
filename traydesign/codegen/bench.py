"""Speed of the step on three paths, side by side: raw C (timed in C), the ctypes binding, and
the Python/CasADi evaluation.  :func:`bench_codegen` is what ``traydesign bench`` reports."""

from __future__ import annotations

import json
import math
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from . import templates

#: the code generator's goals: a straight-line (SX) step like the LQR at most 1 us; a solver-based step
#: (an MPC) at most 2 ms, 5 % of the 40 ms period
GOAL_NS_C_SX = 1_000.0
GOAL_NS_C_SOLVER = 2_000_000.0


def calls_for(spec) -> tuple[int, int]:
    """Default (C calls, Python calls) for timing ``spec``'s step: a straight-line step is
    timed over 1,000,000 C calls, a solver-based one (about 0.5 ms a call) over 2,000."""
    return (1_000_000, 20_000) if not spec.law.solver else (2_000, 200)


def bench_inputs(n: int, period: float = 0.04) -> np.ndarray:
    """The inputs ``bench.c`` cycles through, as a log (n, 9): a tray swinging 0.1 rad with a
    1.1 s period on a 0.3 m rope under a pivot at rest at (0, 0, 1) m."""
    i = np.arange(n) % 1024
    th = 0.1 * np.sin(2.0 * math.pi * i * period / 1.1)
    log = np.zeros((n, 9))
    log[:, 0] = np.arange(n) * period
    log[:, 1], log[:, 2], log[:, 3] = 0.3 * np.sin(th), 0.05 * th, 1.0 - 0.3 * np.cos(th)
    log[:, 6] = 1.0
    log[:, 8] = period
    return log


def time_c(out_dir: str | Path, calls: int = 1_000_000) -> dict[str, Any]:
    """Run the emitted ``traydesign_ctrl_bench`` (built by ``make``): ns per call of the API and
    of the generated function alone, timed in C with ``clock_gettime``."""
    exe = Path(out_dir) / "traydesign_ctrl_bench"
    p = subprocess.run([str(exe), str(int(calls))], capture_output=True, text=True, check=True)
    return json.loads(p.stdout)


def time_evaluator(evaluator, log: np.ndarray, calls: int = 20_000) -> float:
    """ns per call of ``evaluator.step`` (Python-side call included) cycling over ``log`` rows."""
    log = np.asarray(log, float)
    state = evaluator.init(None, None)
    rows = [(r[1:4].copy(), r[4:7].copy(), float(r[7]), float(r[8])) for r in log]
    m = len(rows)
    step = evaluator.step
    for k in range(min(200, calls)):  # warm up
        _, _, state, _ = step(*rows[k % m], state)
    t0 = time.perf_counter_ns()
    for k in range(calls):
        _, _, state, _ = step(*rows[k % m], state)
    return (time.perf_counter_ns() - t0) / calls


def bench_codegen(controller: str = "lqr", preset: str = "paper", calls_c: int | None = None,
                  calls_python: int | None = None, out_dir: str | Path | None = None,
                  **law_options) -> dict[str, Any]:
    """Generate and build ``controller`` (in a temporary folder unless ``out_dir``) and time it.

    Returns ns per call of the raw C step (``traydesign_ctrl_step`` and the generated function
    alone, timed in C over ``calls_c`` calls), of the ctypes binding and of the CasADi Function
    evaluated in Python (``calls_python`` calls each, same inputs), the ratios to C, and whether
    the C goal (1 us for the LQR, 2 ms for a solver-based step) is met.  ``law_options`` go to
    :func:`~.step.build_step` (e.g. ``state_steps`` of the MPC).  ``None`` calls:
    :func:`calls_for` (fewer for a solver-based step such as ``mpc``).  ``ns_max_single_call_c``
    is the slowest single API call (each timed alone; includes preemption by other load);
    ``ns_worst_input_c`` the slowest input of the bench sequence, each input's fastest of three
    passes (the solver's own worst case there, less sensitive to load), and
    ``ns_per_call_best_of_3_c`` the mean over the inputs of those fastest passes.
    """
    from ..params import preset as get_preset
    from . import emit
    from .binding import PythonStep
    from .step import build_step

    system = get_preset(preset)
    spec = build_step(controller, system, **law_options)
    dc, dp = calls_for(spec)
    calls_c = dc if calls_c is None else int(calls_c)
    calls_python = dp if calls_python is None else int(calls_python)
    log = bench_inputs(1024, spec.options.period)
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-") as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp)
        emit.generate(spec, system, out)
        lib = emit.build(out)
        c = time_c(out, calls_c)
        compiled = emit.load(lib)
        ns_binding = time_evaluator(compiled, log, calls_python)
        ns_python = time_evaluator(PythonStep(spec), log, calls_python)
    goal = GOAL_NS_C_SOLVER if (spec.law.solver or not spec.is_sx) else GOAL_NS_C_SX
    ns_c = float(c["ns_per_call"])
    return {
        "controller": controller, "preset": preset, "sx": spec.is_sx, "solver": spec.law.solver or None,
        "ns_per_call_c": ns_c, "ns_per_call_c_generated": float(c["ns_per_call_generated"]),
        "ns_max_single_call_c": float(c.get("ns_max_single_call", math.nan)),
        "ns_worst_input_c": float(c.get("ns_worst_input", math.nan)),
        "ns_per_call_best_of_3_c": float(c.get("ns_per_call_best_of_3", math.nan)),
        "ns_per_call_python_binding": ns_binding, "ns_per_call_python_casadi": ns_python,
        "ratio_binding_over_c": ns_binding / ns_c, "ratio_casadi_over_c": ns_python / ns_c,
        "calls_c": int(c["calls"]), "calls_python": int(calls_python),
        "goal_ns_per_call_c": goal, "meets_goal": ns_c <= goal,
        "period_s": spec.options.period, "fraction_of_period_c": ns_c * 1e-9 / spec.options.period,
    }


# --------------------------------------------------------------------------- MPC: persistent vs set-up per call
def aggressive_episodes(spec, system, n_episodes: int = 40, duration: float = 10.0, seed: int = 0) -> list[dict]:
    """Step input sequences of ``n_episodes`` aggressive closed loops of the generated step
    ``spec`` (compiled, in the simulator of ``system``): the pivot at rest at the origin, the target 0.3-1.5 m
    away in a random direction (the step drives there itself, at its limits), the tray tilted
    up to 20 degrees in a random direction and at rest, a random yaw.  Returns one dict per
    episode: ``state0`` (nx,), ``rows`` (K, 8) = r_tray, r_pivot, yaw, dt, and ``status`` (K,)
    the step's status codes in the loop."""
    from ..sim import simulate
    from . import emit
    from .binding import StepController

    rng = np.random.default_rng(seed)
    out = []
    with tempfile.TemporaryDirectory(prefix="traydesign-episodes-") as tmp:
        emit.generate(spec, system, tmp)
        compiled = emit.load(emit.build(tmp, (emit.LIBRARY,)))
        for _ in range(n_episodes):
            ang, dist = rng.uniform(-math.pi, math.pi), rng.uniform(0.3, 1.5)
            target = np.array([dist * math.cos(ang), dist * math.sin(ang), 0.0])
            tilt, az = math.radians(rng.uniform(0.0, 20.0)), rng.uniform(-math.pi, math.pi)
            ctrl = StepController(compiled, yaw=float(rng.uniform(-math.pi, math.pi)), target_world=target)
            simulate(system, ctrl, duration=duration, dt=0.01, target_world=target,
                     initial_rotvec=np.array([tilt * math.cos(az), tilt * math.sin(az), 0.0]))
            rows = np.array([[*e["r_tray"], *e["r_pivot"], e["yaw"], e["dt"]] for e in ctrl.log])
            out.append({"state0": compiled.init(target[:2], np.zeros(2)), "rows": rows,
                        "status": np.array([int(e["status"]) for e in ctrl.log])})
    return out


def _stats(t: np.ndarray) -> dict[str, float]:
    """Per-call times (passes, calls) in ns -> us: medians and p99 best of the passes, max over all."""
    return {"p50": float(np.min(np.median(t, axis=1))) / 1e3, "p99": float(np.min(np.percentile(t, 99, axis=1))) / 1e3,
            "max": float(np.max(t)) / 1e3, "mean": float(np.min(np.mean(t, axis=1))) / 1e3}


def _run_harness(out: Path, spec, episodes: list[dict], passes: int) -> np.ndarray:
    """Times (passes, 2 paths, 2 clocks (wall, thread CPU), calls) in ns of the two steps over
    ``episodes`` (see the harness)."""
    k = min(len(e["rows"]) for e in episodes)
    blob = [np.array([len(episodes), k], float)]
    for e in episodes:
        blob += [np.asarray(e["state0"], float), np.asarray(e["rows"][:k], float).ravel()]
    np.concatenate(blob).tofile(out / "episodes.bin")
    p = subprocess.run([str(out / "bench_mpc"), "episodes.bin", str(spec.nx), str(passes), "times.bin"], cwd=out,
                       capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"bench: the MPC harness failed ({p.returncode}): {p.stderr.strip()[:500]}")
    return np.fromfile(out / "times.bin").reshape(passes, 2, 2, len(episodes) * k)


def bench_mpc_paths(preset: str = "paper", n: int = 10_000, passes: int = 3, seed: int = 0,
                    **mpc_options) -> dict[str, Any]:
    """The generated MPC step with its persistent, hot-started workspace against today's
    set-up-every-call path (the same step, the same QP(s), solved by CasADi's daqp conic), in the
    same run, each call timed in C (raw ``*_step`` functions).  The MPC is the shipped default's
    (:func:`~.step.default_law_options`: the near-rest schedule's two QPs); ``mpc_options``
    override its settings (e.g. ``state_steps``, ``iter_budget``).

    Inputs: ``n`` steps of aggressive random closed loops (:func:`aggressive_episodes`, 250
    steps each: the step is in the loop, so consecutive inputs are what it sees in operation),
    each episode from its init; and, as a stress case without a closed loop, ``n // 4`` random
    valid inputs with running states (:func:`~.verify.random_cases` at phase 2: every call
    solves a QP unrelated to the previous one).  Medians and p99 are the best of ``passes``
    passes; ``max`` is over every call of every pass (preemption by other load included).
    Keys in us: ``us_*`` (new step), ``setup_every_call_us_*``, ``random_us_*``,
    ``random_setup_every_call_us_*`` (wall clock), and ``cpu_us_*`` ... the same calls' thread CPU
    time (no preemption: what an idle machine's wall clock would show); ``speedup`` = ratio of
    the wall-clock medians; ``worst_call_best_pass_us`` the slowest call taking each call's
    fastest pass (the solve's own worst case, without the machine's spikes); ``fallback_steps``
    the closed loops' steps whose QP gave no answer (status ``QP_FAILED``: the LQR fallback
    commanded, e.g. while a cold solve continues over its iteration budget).
    """
    import casadi as ca

    from ..params import preset as get_preset
    from . import emit, verify
    from .law import STATUS_QP_FAILED, LawSpec
    from .mpc_law import law_function, scoreboard_mpc
    from .step import build_step, default_law_options, default_options

    system = get_preset(preset)
    options = default_options("mpc", system)
    mpc_options = default_law_options("mpc", system, options) | mpc_options  # the shipped default's QPs
    spec = build_step("mpc", system, options, **mpc_options)
    mpc = scoreboard_mpc(system, a_max=options.a_max, v_max=options.v_max, period=options.period, **mpc_options)
    old_law = LawSpec("mpc", law_function(mpc, conic=True), uses_integral=mpc.cfg.integral, solver="daqp",
                      parameters=spec.law.parameters)
    old = build_step("mpc", system, options, law=old_law, prefix="bench_old")
    n_ep = max(1, int(math.ceil(n / 250)))
    episodes = aggressive_episodes(spec, system, n_ep, duration=10.0, seed=seed)
    cases = verify.random_cases(spec, max(1, n // 4), seed=seed)
    S = cases["state"]
    for name, val in (("phase", 2.0), ("target_set", 1.0), ("t_gap", 0.0)):
        o, k = spec.layout[name]
        S[:, o:o + k] = val
    rand_rows = np.column_stack([cases["r_tray"], cases["r_pivot"], cases["yaw"], cases["dt"]])
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-mpc-") as tmp:
        out = Path(tmp)
        emit.generate(spec, system, out)
        emit.build(out, ("libtraydesign_ctrl.a",))
        cg = ca.CodeGenerator("bench_old.c", {"with_header": True, "casadi_int": "long long int",
                                              "casadi_real": "double"})
        cg.add(old.step)
        cg.generate(str(out) + "/")
        arena = emit.daqp_arena_bytes(*emit.solver_dims(spec))
        (out / "bench_old.h").write_text((out / "bench_old.h").read_text() + f"\n#define REF_ARENA {arena}\n")
        (out / "bench_mpc.c").write_text(templates.render("bench_mpc.c.in", {}))
        # the static library holds the step, the QP module, the arena and daqp
        p = subprocess.run(["gcc", "-O2", "-std=c99", "-fno-fast-math", "-ffp-contract=off", "-I.", "-o",
                            "bench_mpc", "bench_mpc.c", "bench_old.c", "libtraydesign_ctrl.a", "-lm"], cwd=out,
                           capture_output=True, text=True)
        if p.returncode != 0:
            raise RuntimeError(f"bench: building the MPC harness failed: {p.stderr.strip()[:2000]}")
        t_loop = _run_harness(out, spec, episodes, passes)
        t_rand = _run_harness(out, spec, [{"state0": s_, "rows": r[None, :]} for s_, r in zip(S, rand_rows)], passes)
    k_timed = min(len(e["rows"]) for e in episodes)  # the steps of each episode the harness timed
    new, ref = _stats(t_loop[:, 0, 0]), _stats(t_loop[:, 1, 0])
    rnew, rref = _stats(t_rand[:, 0, 0]), _stats(t_rand[:, 1, 0])
    res = {"preset": preset, "calls": int(t_loop.shape[3]), "episodes": len(episodes), "random_calls":
           int(t_rand.shape[3]), "passes": passes, "qp_variables": int(mpc.qp.H.shape[0]),
           "qp_constraints": int(mpc.qp.A.shape[0]), "iter_budget": mpc.cfg.iter_budget,
           "state_steps": mpc.cfg.state_steps,
           "fallback_steps": int(sum(np.sum(e["status"][:k_timed] & STATUS_QP_FAILED > 0) for e in episodes)),
           "worst_call_best_pass_us": float(np.max(np.min(t_loop[:, 0, 0], axis=0))) / 1e3}
    res |= {f"us_{k}": v for k, v in new.items()} | {f"setup_every_call_us_{k}": v for k, v in ref.items()}
    # thread CPU time of the same calls: the cost without preemption (an idle machine's wall time)
    res |= {f"cpu_us_{k}": v for k, v in _stats(t_loop[:, 0, 1]).items()}
    res |= {f"setup_every_call_cpu_us_{k}": v for k, v in _stats(t_loop[:, 1, 1]).items()}
    res |= {f"random_us_{k}": v for k, v in rnew.items()}
    res |= {f"random_setup_every_call_us_{k}": v for k, v in rref.items()}
    res |= {f"random_cpu_us_{k}": v for k, v in _stats(t_rand[:, 0, 1]).items()}
    res["speedup"] = ref["p50"] / new["p50"]
    res["random_speedup"] = rref["p50"] / rnew["p50"]
    res["goals_met"] = {"p50_le_100us": new["p50"] <= 100.0, "p99_le_250us": new["p99"] <= 250.0,
                        "max_le_1000us": new["max"] <= 1000.0}
    return res
