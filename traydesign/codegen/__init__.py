"""Code generation of the controller's hardware step: a dependency-free C function, verified.

Modules: :mod:`.step` (the step as a CasADi Function), :mod:`.law` (what a law hands the step:
:class:`LawSpec`, the status bits), :mod:`.mpc_law` (the controllers study's MPC as a law: daqp
QP with a certificate and an LQR-gain fallback), :mod:`.qp_module` (its QPs in C on persistent,
hot-started daqp workspaces), :mod:`.daqp_bundle` (daqp from the CasADi wheel), :mod:`.emit`
(the output folder and ``make``), :mod:`.binding` (ctypes loader, Python
evaluator, simulator adapter), :mod:`.verify` (cross-checks and the recorded log),
:mod:`.bench` (:func:`bench_codegen`).

:func:`codegen` is the whole pipeline behind ``traydesign codegen``: build the step, record an
input log from the nominal closed loop (Python step in the loop, with a motion-capture
dropout), emit, ``make``, verify the compiled step against Python on random inputs and on the
log, and time it.
"""

from __future__ import annotations

import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

from .. import limits
from ..io import atomic_write_json
from ..params import TraySystem
from .bench import bench_codegen, calls_for, time_c
from .binding import CompiledStep, PythonStep, StepController
from .step import BUILTIN, STATUS_QP_FAILED, LawSpec, StepOptions, StepSpec, build_step, default_options

#: the verification tolerance (max abs error of any output, compiled vs Python)
TOLERANCE = 1e-12
#: dropout recorded in the example log: tray position reads NaN for these times (s)
LOG_DROPOUT = (9.0, 9.2)
#: planned controllers: a second dropout while the plan plays (s)
PLAN_DROPOUT = (0.8, 0.9)


def codegen(controller: str, system: TraySystem, out_dir: str | Path, options: StepOptions | None = None,
            n_verify: int = 10_000, bench: bool = True, log_duration: float = 12.0, distance: float | None = None,
            force: bool = False, progress=None, **law_options) -> dict[str, Any]:
    """Generate, build, verify and time ``controller`` for ``system`` into ``out_dir``.

    Returns the JSON of ``traydesign codegen``: ``controller``, ``out``, ``files``, ``library``,
    ``verified_max_abs_err`` (max over ``n_verify`` random valid cases and the log replay),
    ``ns_per_call_c``, ``ns_per_call_python_binding`` (None without ``bench``) and details.
    A solver-based step (the MPC) is timed over fewer calls (:func:`calls_for`) and reports
    its daqp arena use (``solver``).

    ``out_dir`` must be new, empty or an earlier codegen folder unless ``force``
    (:func:`.emit.check_out`); every size is checked against :mod:`traydesign.limits` before
    any work.  Everything is built and verified in a scratch folder; only then is ``out_dir``
    replaced by it as a whole (:func:`.emit.install`: no file of an earlier generation is left;
    with ``force``, a folder of other files keeps them), so a failure leaves ``out_dir`` as it
    was.  ``progress(text)`` is called at each stage.
    """
    from . import emit, verify

    n_verify = limits.check_count("verify", n_verify, limits.VERIFY)
    out = emit.check_out(out_dir, force)
    say = progress or (lambda text: None)
    t0 = time.perf_counter()
    if options is None:  # the CLI's defaults (for the mpc: the scoreboard's estimator)
        options = default_options(controller, system)
    limits.check_resolves("period", options.period, system.swing_period(), limits.PERIODS_PER_SWING)
    say("building the step")
    spec = build_step(controller, system, options, distance=distance, **law_options)
    py = PythonStep(spec)
    # the log: the Python step in the nominal closed loop (a planned controller: its task from
    # rest, with a second dropout during the plan), with a dropout
    if spec.plan is None:
        _, ctrl = verify.nominal_closed_loop(system, py, duration=log_duration, dropout=LOG_DROPOUT)
        target = None
    else:
        _, ctrl = verify.planned_closed_loop(system, py, spec.plan.distance, duration=log_duration,
                                             dropout=LOG_DROPOUT, plan_dropout=PLAN_DROPOUT)
        target = ctrl.target
    log = verify.log_array(ctrl)
    vw, vb, st, _ = verify.replay(py, log, target)
    expected = emit.commands_csv(log[:, 0], vw, vb, st)
    say("generating C and building it")
    # built and verified in a scratch folder, installed into out only when everything has run:
    # a failed or interrupted generation leaves out as it was
    with tempfile.TemporaryDirectory(prefix="traydesign-codegen-") as scratch:
        result = _build_and_verify(spec, system, Path(scratch), out, controller, log, expected, target, vw, vb, st,
                                   n_verify, bench, say)
        result["wall_s"] = time.perf_counter() - t0
        atomic_write_json(Path(scratch) / "verification.json", result)
        emit.install(Path(scratch), out, force)
    return result


def _build_and_verify(spec, system, work: Path, out: Path, controller, log, expected, target, vw, vb, st,
                      n_verify, bench, say) -> dict[str, Any]:
    """Emit into ``work``, build, verify and time; the result names the final folder ``out``."""
    from . import emit, verify

    written = emit.emit(spec, system, work, log=log, expected=expected, target_xy=target)
    lib = emit.build(work)
    compiled = CompiledStep(lib)
    if compiled.nx != spec.nx:
        raise RuntimeError(f"compiled state size {compiled.nx} != {spec.nx}")
    say(f"verifying on {n_verify:,} random inputs")
    repeats = verify.repeats_for(spec)
    cmp_random = verify.compare(compiled, spec, verify.random_cases(spec, n_verify, repeats=repeats))
    cmp_random["calls_per_input"] = repeats
    cmp_random["distinct_inputs"] = verify.distinct_cases(n_verify, repeats)
    p = subprocess.run([str(work / emit.EXAMPLE), str(work / emit.INPUT_LOG)], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"example failed: {p.stderr.strip()}")
    printed = emit.read_csv_text(p.stdout)
    err_log = float(max(abs(printed[:, 1:7] - [[*a, *b] for a, b in zip(vw, vb)]).max(), 0.0))
    log_status_ok = bool((printed[:, 7].astype(int) == st).all())
    err = max(cmp_random["max_abs_err"], err_log)
    verified = err <= TOLERANCE and cmp_random["status_mismatches"] == 0 and log_status_ok
    arena = compiled.arena()
    if arena is not None:  # every QP solve of the verification fitted the static arena
        verified = verified and arena["heap_fallbacks"] == 0 and arena["peak_bytes"] <= arena["bytes"]
    result: dict[str, Any] = {
        "controller": controller, "out": str(out), "files": written["files"] + ["verification.json"],
        "library": str(out / lib.name), "verified_max_abs_err": err, "ns_per_call_c": None,
        "ns_per_call_python_binding": None,
    }
    result["estimator"] = spec.options.estimator_dict()
    result["plan"] = None if spec.plan is None else {k: v for k, v in spec.plan.parameters.items()
                                                     if k != "velocity_mps"}
    details = {"verified": verified, "tolerance": TOLERANCE, "random_cases": cmp_random,
               "log": {"rows": int(len(log)), "max_abs_err": err_log, "status_match": log_status_ok,
                       "dropout_s": list(LOG_DROPOUT),
                       "status_counts": {int(k): int((st == k).sum()) for k in sorted(set(st.tolist()))}},
               "heap_allocation": spec.law.heap, "sha256_generated_c": written["manifest"]["sha256"][f"{emit.GEN}.c"]}
    if spec.law.solver:
        linking = (written["manifest"].get("solver") or {}).get("linking")
        details["solver"] = {"name": spec.law.solver, "linking": linking,
                             "qp_failed_random": int(sum(v for k, v in cmp_random["status_counts"].items()
                                                         if k & STATUS_QP_FAILED)),
                             "qp_failed_log": int(sum(1 for s in st if s & STATUS_QP_FAILED)),
                             "arena": arena}
    if bench:
        say("timing")
        calls_c, calls_py = calls_for(spec)
        tc = time_c(work, calls_c)
        result["ns_per_call_c"] = tc["ns_per_call"]
        result["ns_per_call_python_binding"] = _time_binding(compiled, log, calls_py)
        details["bench_c"] = tc
    result.update(details)
    return result


def _time_binding(compiled: CompiledStep, log, calls: int = 20_000) -> float:
    """ns per call of the ctypes binding (the full Python-side call) over the log's inputs."""
    from .bench import time_evaluator

    return time_evaluator(compiled, log, calls)


__all__ = ["BUILTIN", "CompiledStep", "default_options", "LawSpec", "PythonStep", "StepController", "StepOptions", "StepSpec",
           "TOLERANCE", "bench_codegen", "build_step", "codegen"]
