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

#: goals of the issue: a straight-line (SX) step like the LQR at most 1 us; a solver-based step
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
    from .binding import CompiledStep, PythonStep
    from .step import build_step

    system = get_preset(preset)
    spec = build_step(controller, system, **law_options)
    dc, dp = calls_for(spec)
    calls_c = dc if calls_c is None else int(calls_c)
    calls_python = dp if calls_python is None else int(calls_python)
    log = bench_inputs(1024, spec.options.period)
    with tempfile.TemporaryDirectory(prefix="traydesign-bench-") as tmp:
        out = Path(out_dir) if out_dir is not None else Path(tmp)
        emit.emit(spec, system, out)
        lib = emit.build(out)
        c = time_c(out, calls_c)
        compiled = CompiledStep(lib)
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
