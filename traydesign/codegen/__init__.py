"""Code generation of the controller's hardware step: a dependency-free C function, verified.

Modules: :mod:`.step` (the step as a CasADi Function), :mod:`.law` (what a law hands the step:
:class:`LawSpec`, the status bits), :mod:`.mpc_law` (the controllers study's MPC as a law: daqp
QP with a certificate and an LQR-gain fallback), :mod:`.qp_module` (its QPs in C on persistent,
hot-started daqp workspaces), :mod:`.daqp_bundle` (daqp from the CasADi wheel), :mod:`.emit`
(the output folder: generate, build, load, install), :mod:`.templates` (its hand-written files
as template files), :mod:`.binding` (ctypes loader, Python evaluator, simulator adapter),
:mod:`.verify` (cross-checks and the recorded log), :mod:`.bench` (:func:`bench_codegen`).

:func:`generate` (write the folder: generated C, API, build files, manifest; no compiler needed),
:func:`build` (``make`` in it) and :func:`load` (bind the built library) are the stages of a
folder, each usable alone.  :func:`codegen` is the whole pipeline behind ``traydesign codegen``:
build the step, record an input log from the nominal closed loop (Python step in the loop, with
a motion-capture dropout), generate, build and load in a scratch folder, verify the compiled
step against Python on random inputs and on the log, time it, and only then install the folder.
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
from .bench import bench_codegen, calls_for, time_c, time_evaluator
from .binding import CompiledStep, PythonStep, StepController
from .emit import Generated, RecordedLog, build, generate, load
from .step import (BUILTIN, STATUS_QP_FAILED, LawSpec, StepOptions, StepSpec, build_step, default_law_options,
                   default_options)

#: the verification tolerance (max abs error of any output, compiled vs Python)
TOLERANCE = 1e-12


def codegen(controller: str, system: TraySystem, out_dir: str | Path, options: StepOptions | None = None,
            n_verify: int = 10_000, bench: bool = True, log_duration: float = 12.0, distance: float | None = None,
            force: bool = False, progress=None, **law_options) -> dict[str, Any]:
    """Generate, build, verify and time ``controller`` for ``system`` into ``out_dir``.

    Returns the JSON of ``traydesign codegen``: ``controller``, ``out``, ``files``, ``library``,
    ``verified_max_abs_err`` (max over ``n_verify`` random valid cases and the log replay),
    ``ns_per_call_c``, ``ns_per_call_python_binding`` (None without ``bench``) and details.
    A solver-based step (the MPC) is timed over fewer calls (:func:`calls_for`) and reports
    its daqp arena use (``solver``).  ``options=None``: the CLI's defaults, :func:`default_options`
    and, for an MPC, :func:`default_law_options` (the scoreboard's hardware estimator and the
    near-rest schedule for it) under ``law_options``.

    The stages: :func:`build_step`, :func:`.verify.record_log` (the Python step in the nominal
    closed loop), :func:`generate`, :func:`build`, :func:`load`, the cross-checks and the timing.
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
    if options is None:  # the CLI's defaults (for the mpc: the scoreboard's estimator and near-rest schedule)
        options = default_options(controller, system)
        law_options = default_law_options(controller, system, options) | law_options
    limits.check_resolves("period", options.period, system.swing_period(), limits.PERIODS_PER_SWING)
    say("building the step")
    spec = build_step(controller, system, options, distance=distance, **law_options)
    log = verify.record_log(spec, system, log_duration)
    say("generating C and building it")
    # built and verified in a scratch folder, installed into out only when everything has run:
    # a failed or interrupted generation leaves out as it was
    with tempfile.TemporaryDirectory(prefix="traydesign-codegen-") as scratch:
        work = Path(scratch)
        written = emit.generate(spec, system, work, log)
        lib = emit.build(work)
        compiled = emit.load(lib, spec)
        result: dict[str, Any] = {
            "controller": controller, "out": str(out), "files": [*written.files, "verification.json"],
            "library": str(out / lib.name), "verified_max_abs_err": None, "ns_per_call_c": None,
            "ns_per_call_python_binding": None, "estimator": spec.options.estimator_dict(),
            "plan": None if spec.plan is None else {k: v for k, v in spec.plan.parameters.items()
                                                    if k != "velocity_mps"}}
        say(f"verifying on {n_verify:,} random inputs")
        checks, arena = _verification(spec, compiled, work, log, n_verify)
        result.update(checks)
        result.update(heap_allocation=spec.law.heap, sha256_generated_c=written.manifest["sha256"][f"{emit.GEN}.c"])
        if spec.law.solver:
            result["solver"] = _solver_summary(spec, written, checks["random_cases"], log, arena)
        if bench:
            say("timing")
            result.update(_timing(spec, compiled, work, log))
        result["wall_s"] = time.perf_counter() - t0
        atomic_write_json(work / "verification.json", result)
        emit.install(work, out, force)
    return result


def _verification(spec: StepSpec, compiled: CompiledStep, work: Path, log: RecordedLog,
                  n_verify: int) -> tuple[dict[str, Any], dict | None]:
    """Compiled vs Python on ``n_verify`` random valid inputs, and the folder's example over the
    recorded log vs the Python commands: the result's entries (errors, status agreement,
    verdict) and the compiled solver's arena use (None without a solver)."""
    from . import emit, verify

    repeats = verify.repeats_for(spec)
    cmp_random = verify.compare(compiled, spec, verify.random_cases(spec, n_verify, repeats=repeats))
    cmp_random["calls_per_input"] = repeats
    cmp_random["distinct_inputs"] = verify.distinct_cases(n_verify, repeats)
    p = subprocess.run([str(work / emit.EXAMPLE), str(work / emit.INPUT_LOG)], capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"example failed: {p.stderr.strip()}")
    printed = emit.read_csv_text(p.stdout)
    st = log.status
    err_log = float(max(abs(printed[:, 1:7] - [[*a, *b] for a, b in zip(log.v_world, log.v_base)]).max(), 0.0))
    log_status_ok = bool((printed[:, 7].astype(int) == st).all())
    err = max(cmp_random["max_abs_err"], err_log)
    verified = err <= TOLERANCE and cmp_random["status_mismatches"] == 0 and log_status_ok
    arena = compiled.arena()
    if arena is not None:  # every QP solve of the verification fitted the static arena
        verified = verified and arena["heap_fallbacks"] == 0 and arena["peak_bytes"] <= arena["bytes"]
    return {"verified_max_abs_err": err, "verified": verified, "tolerance": TOLERANCE, "random_cases": cmp_random,
            "log": {"rows": int(len(log.inputs)), "max_abs_err": err_log, "status_match": log_status_ok,
                    "dropout_s": list(verify.LOG_DROPOUT),
                    "status_counts": {int(k): int((st == k).sum()) for k in sorted(set(st.tolist()))}}}, arena


def _solver_summary(spec: StepSpec, written: Generated, cmp_random: dict, log: RecordedLog, arena) -> dict:
    """The solver entry of the result: its linking, QP failures on the random inputs and the log,
    the arena use."""
    return {"name": spec.law.solver, "linking": (written.manifest.get("solver") or {}).get("linking"),
            "qp_failed_random": int(sum(v for k, v in cmp_random["status_counts"].items() if k & STATUS_QP_FAILED)),
            "qp_failed_log": int(sum(1 for s in log.status if s & STATUS_QP_FAILED)), "arena": arena}


def _timing(spec: StepSpec, compiled: CompiledStep, work: Path, log: RecordedLog) -> dict:
    """ns per call of the C step (timed in C) and of the ctypes binding over the log's inputs."""
    calls_c, calls_py = calls_for(spec)
    tc = time_c(work, calls_c)
    return {"ns_per_call_c": tc["ns_per_call"],
            "ns_per_call_python_binding": time_evaluator(compiled, log.inputs, calls_py), "bench_c": tc}


__all__ = ["BUILTIN", "CompiledStep", "default_law_options", "default_options", "Generated", "LawSpec", "PythonStep",
           "RecordedLog", "StepController", "StepOptions", "StepSpec", "TOLERANCE", "bench_codegen", "build", "build_step",
           "codegen", "generate", "load"]
