"""Write the deployable folder: generated C, the stable API, build files, manifest, example.

:func:`generate_sources` runs CasADi's ``CodeGenerator`` (not ``Function.generate`` with a
path) in a scratch directory and refuses output holding ``#error`` (what CasADi writes for a
plugin it cannot generate) or including a header of an external library that is not bundled.
:func:`generate` writes every file atomically, :func:`build` runs ``make``, :func:`load` binds the
built library (the three stages of :func:`traydesign.codegen.codegen`, each usable alone).

A step whose law solves QPs (the MPC) gets its QP module ``traydesign_qp.c``
(:mod:`.qp_module`: the QPs' constant data and one persistent daqp workspace each, set up in
``traydesign_ctrl_init``, hot-started per step) and daqp bundled (:mod:`.daqp_bundle`):
daqp's headers from the CasADi wheel, its object files from the wheel's ``libdaqpstat.a``
with ``malloc``/``free`` renamed to static arena regions (``traydesign_daqp_alloc.c``, filled
at set-up only), and daqp's MIT license.  They are linked statically into both libraries and
the programs.  The objects are x86-64 Linux ELF: for another target, build daqp from its
source (same version as the headers) with the same renaming.  CasADi's generated code is
written unchanged: the step calls the module as a CasADi ``external``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import re
import shutil
import subprocess
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import __version__
from ..io import atomic_write_bytes, atomic_write_json, atomic_write_text, check_owned_folder, check_writable, replace_folder
from ..params import TraySystem, to_dict
from . import step as stepmod
from . import templates
from .binding import CompiledStep
from .daqp_bundle import DAQP_ALLOC, DAQP_DIR, DAQP_LICENSE, DAQP_OBJECTS, daqp_headers, daqp_license, daqp_objects
from .qp_module import QP_SOURCE
from .qp_module import arena_bytes as daqp_arena_bytes

GEN = "traydesign_gen"  #: basename of the CasADi-generated files (and prefix of their symbols)
LIBRARY = "libtraydesign_ctrl.so"
STATIC_LIBRARY = "libtraydesign_ctrl.a"
EXAMPLE = "traydesign_ctrl_example"
BENCH = "traydesign_ctrl_bench"
INPUT_LOG = "input_log.csv"
EXPECTED = "expected_commands.csv"
LOG_COLUMNS = ("t", "r_tray_x", "r_tray_y", "r_tray_z", "r_pivot_x", "r_pivot_y", "r_pivot_z", "yaw", "dt")
OUT_COLUMNS = ("t", "v_world_x", "v_world_y", "v_world_z", "v_base_x", "v_base_y", "v_base_z", "status")

#: C headers the generated code may include without a bundled library (the C99 standard headers)
STD_HEADERS = frozenset(f"{h}.h" for h in (
    "assert", "complex", "ctype", "errno", "fenv", "float", "inttypes", "iso646", "limits", "locale", "math",
    "setjmp", "signal", "stdarg", "stdbool", "stddef", "stdint", "stdio", "stdlib", "string", "tgmath", "time",
    "wchar", "wctype"))
#: external libraries traydesign bundles: include prefix -> name
BUNDLED = {"daqp/": "daqp"}
#: the folder's hand-written files, each rendered from the template of its name + ``.in``
#: (:mod:`.templates`), in the manifest's order
HAND_WRITTEN = ("traydesign_ctrl.h", "traydesign_ctrl.c", "example.c", "bench.c", "Makefile", "CMakeLists.txt",
                "README.md")


def _c_double(x: float) -> str:
    """A C double literal that round-trips (``1.0`` not ``1``)."""
    r = repr(float(x))
    return r if ("." in r or "e" in r or "inf" in r or "nan" in r) else r + ".0"


def work_sizes(spec: stepmod.StepSpec) -> dict[str, int]:
    """Largest work sizes over the generated functions (step, init), each at least 1 (C
    arrays cannot be empty)."""
    fns = (spec.step, spec.init)
    return {"sz_arg": max(1, *(f.sz_arg() for f in fns)), "sz_res": max(1, *(f.sz_res() for f in fns)),
            "sz_iw": max(1, *(f.sz_iw() for f in fns)), "sz_w": max(1, *(f.sz_w() for f in fns))}


def generate_sources(spec: stepmod.StepSpec) -> dict[str, str]:
    """CasADi-generated ``traydesign_gen.c`` and ``.h`` of the step and init Functions.

    Raises ``ValueError`` if the code holds ``#error`` (an unsupported plugin).
    """
    opts = {"with_header": True, "casadi_int": "long long int", "casadi_real": "double", "verbose": False}
    cg = ca.CodeGenerator(f"{GEN}.c", opts)
    cg.add(spec.step)
    cg.add(spec.init)
    with tempfile.TemporaryDirectory(prefix="traydesign-cg-") as tmp:
        cg.generate(str(tmp) + "/")
        out = {name: (Path(tmp) / name).read_text() for name in (f"{GEN}.c", f"{GEN}.h")}
    for name, text in out.items():
        for line in text.splitlines():
            if line.lstrip().startswith("#error"):
                raise ValueError(f"controller: CasADi could not generate {spec.controller!r} "
                                 f"({name}: {line.strip()})")
    external_libraries(out[f"{GEN}.c"])  # refuses an include that is not bundled
    return out


def solver_libraries(spec: stepmod.StepSpec, c_source: str) -> set[str]:
    """Bundled libraries the step needs: those the generated C includes, and daqp for a law
    whose QPs run in the QP module (``traydesign_qp.c``)."""
    libs = external_libraries(c_source)
    if spec.law.qp_module is not None:
        libs.add("daqp")
    return libs


def external_libraries(c_source: str) -> set[str]:
    """Bundled external libraries the generated C includes (e.g. ``{"daqp"}``).

    ``ValueError`` for an include that is neither a standard C header nor bundled."""
    libs = set()
    for inc in re.findall(r"^\s*#\s*include\s*<([^>]+)>", c_source, flags=re.M):
        if inc in STD_HEADERS:
            continue
        lib = next((name for prefix, name in BUNDLED.items() if inc.startswith(prefix)), None)
        if lib is None:
            raise ValueError(f"controller: the generated C needs <{inc}>, an external library codegen does not "
                             f"bundle (bundled: {', '.join(sorted(BUNDLED.values()))})")
        libs.add(lib)
    return libs


def solver_dims(spec: stepmod.StepSpec) -> tuple[int, int]:
    """(QP variables, constraint rows) of a solver-based law, from its parameters."""
    p = spec.law.parameters
    try:
        return int(p["qp_variables"]), int(p["qp_constraints"])
    except KeyError:
        raise ValueError(f"controller: law of {spec.controller!r} calls daqp but does not state its QP size "
                         "(parameters qp_variables, qp_constraints)") from None


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _comment(text: str, width: int = 100) -> str:
    """``text`` as C comment lines `` *   ...`` (paragraphs kept)."""
    out = []
    for para in text.strip().split("\n"):
        out += textwrap.wrap(para, width - 5) or [""]
    return "\n".join(" *   " + ln if ln else " *" for ln in out)


def _solver_values(spec: stepmod.StepSpec, libs: set[str]) -> dict[str, Any]:
    """Template values that differ between a pure (LQR) step and one calling daqp, or with a
    plan: flags and names, and the parts of files rendered from their own templates
    (``<file>.<part>.<ext>.in``)."""
    law = spec.law
    vals = {"extra_objs": "", "prebuilt": "", "prebuilt_doc": "", "include_flags": "", "shared_ldflags": "",
            "extra_cmake_sources": "", "extra_cmake": "", "solver_api": "", "solver_readme": "",
            "solver_init": "", "solver_decl": "",
            "bench_calls": 1_000_000, "arena_bytes": 0, "qp_variables": 0, "qp_constraints": 0}
    status_doc, status_def = [], []
    if law.has_status:
        status_def += [f"#define TRAYDESIGN_CTRL_{name} {bit}\n" for name, bit in stepmod.LAW_STATUS_CODES.items()]
        status_doc.append(templates.render("traydesign_ctrl.qp_status.h.in", {}))
    plan = spec.plan
    if plan is not None:
        status_def.append(templates.render("traydesign_ctrl.plan_defines.h.in", {
            "st_plan": stepmod.STATUS_PLAN, "st_plan_skipped": stepmod.STATUS_PLAN_SKIPPED, "plan_periods": plan.n,
            "plan_distance": _c_double(plan.distance)}))
        status_doc.append(templates.render("traydesign_ctrl.plan_status.h.in", {}))
    vals["status_law_doc"] = "".join(status_doc)
    vals["status_law_defines"] = "".join(status_def)
    vals["plan_text"] = "" if plan is None else _comment(
        f"PLANNED MOVE: from the first valid step, the step plays a minimum-time move of {plan.distance:g} m "
        f"({plan.n} periods, {plan.duration:g} s) from the first valid pivot position toward the target given "
        f"to init, if that target is {plan.distance:g} m (+-{stepmod.PLAN_DISTANCE_TOL * 100:g} cm) away; "
        "otherwise the plan is skipped (TRAYDESIGN_CTRL_PLAN_SKIPPED) and the law alone drives there.  The "
        "command is the plan's velocity at the time into the move (controller.json: plan.velocity_mps, one "
        "value per period, linear in between), open loop whatever the measurement (a bad dt counts as one "
        "nominal period), and within a_max * dt of the previous command (at the nominal period that is the "
        "plan itself).  The plan assumes the base is at rest at init (v0 = 0).  It was planned on the swing "
        "model of the nominal system so that the tray "
        "arrives at rest; the law (and its integral) starts when the plan's time reaches its duration") + "\n"
    heap = ("The generated law allocates nothing." if law.heap == "none"
            else "The generated solver allocates once, at the first call, never per step.")
    if "daqp" in libs:
        n, rows = solver_dims(spec)
        arena = daqp_arena_bytes(n, rows)
        objs = " ".join(f"{DAQP_DIR}/obj/{o}.o" for o in DAQP_OBJECTS)
        heap = (f"daqp (linked statically, see README.md) keeps one workspace per QP (traydesign_qp.c), set up "
                f"in traydesign_ctrl_init; its malloc/free were renamed at generation to static arena regions of "
                f"{arena} bytes ({DAQP_ALLOC}) that are filled at set-up only, so no heap is used.  "
                "traydesign_ctrl_heap_fallbacks() counts requests the arena could not serve (they would go "
                "to malloc; 0 in every verified run).")
        vals.update({
            "extra_objs": " traydesign_qp.o traydesign_daqp_alloc.o", "prebuilt": " " + objs,
            "prebuilt_doc": templates.render("Makefile.daqp.in", {}),
            "include_flags": " -I.", "shared_ldflags": " -Wl,-Bsymbolic",
            "extra_cmake_sources": f" {QP_SOURCE} {DAQP_ALLOC} " + objs,
            "solver_init": "  if (traydesign_qp_setup_all() != 0) return TRAYDESIGN_CTRL_ERR_WORK;\n",
            "solver_decl": "int traydesign_qp_setup_all(void); /* traydesign_qp.c: every QP workspace set up */\n",
            "extra_cmake": templates.render("CMakeLists.daqp.txt.in", {}),
            "solver_api": templates.render("traydesign_ctrl.daqp.h.in", {}),
            "bench_calls": 2000, "arena_bytes": arena, "qp_variables": n, "qp_constraints": rows,
        })
        vals["solver_readme"] = templates.render("README.daqp.md.in", {
            "casadi_version": ca.__version__, "arena_bytes": arena, "qp_variables": n, "qp_constraints": rows,
            "objects": ", ".join(f"`{o}.o`" for o in DAQP_OBJECTS), "alloc": DAQP_ALLOC})
    vals["heap_note"] = _comment(heap)
    vals["law_text"] = _comment(law.description or "Control law: see controller.json.")
    return vals


def _estimator_text(o: stepmod.StepOptions) -> str:
    """The API header's paragraph on the velocity estimates (C comment lines)."""
    fd = "Pivot velocity" if o.estimator == "kalman" else "Velocities"
    common = (f"{fd} by finite difference of the positions over h, the time since the last valid "
              f"measurement (each component clamped to {stepmod.V_EST_MAX:g} m/s).  Pivot: exponentially "
              f"smoothed with time constant tau = {o.tau:g} s (weight h / (tau + h)).  ")
    if o.estimator == "holt":
        tray = (f"Tray: Holt level + trend smoothing per world axis, alpha = {o.alpha:g}, beta = {o.beta:g}: "
                "l = alpha p + (1 - alpha)(l_prev + h b_prev), b = beta (l - l_prev) / h + (1 - beta) b_prev "
                "(state r_tray_prev = l, v_tray_hat = b; a (re)start stores l = p, b = 0); the level l is "
                "used as the tray position and b as its velocity "
                "(= traydesign.controllers.measurement.Estimator('holt', alpha, beta, 'smoothed')).  "
                f"Source: {o.estimator_source}.")
    elif o.estimator == "kalman":
        tray = o.kalman_text()
    elif o.estimator == "ema":
        tray = "Tray: the same exponential smoothing of its finite difference; the raw position is used."
    else:
        raise ValueError(f"estimator: no header text for {o.estimator!r}")
    if any(o.tray_rest_xy):
        tray += (f"  The tray position is taken relative to its calibrated rest: ({o.tray_rest_xy[0]:g}, "
                 f"{o.tray_rest_xy[1]:g}) m (world xy) is subtracted from r_tray, the tray centre's offset from "
                 "the pivot hanging at rest (an object off the centre tilts the tray).")
    return _comment(common + tray)


def template_values(spec: stepmod.StepSpec, system: TraySystem, libs: set[str] | None = None) -> dict[str, Any]:
    o = spec.options
    return {
        "controller": spec.controller, "version": __version__, "casadi_version": ca.__version__,
        "system_name": system.name, "period": _c_double(o.period), "rate_hz": f"{1.0 / o.period:g}",
        "a_max": _c_double(o.a_max), "v_max": _c_double(o.v_max), "gamma_max": f"{o.gamma_max:g}",
        "tau": f"{o.tau:g}", "estimator_text": _estimator_text(o), "pivot_velocity": "measured (finite-difference)" if o.pivot_velocity == "measured"
        else "commanded (last velocity command)",
        "v_est_max": f"{stepmod.V_EST_MAX:g}", "pos_max": f"{stepmod.POS_MAX:g}", "yaw_max": f"{stepmod.YAW_MAX:g}",
        "l_min": f"{stepmod.L_MIN:g}", "dt_max": _c_double(stepmod.DT_MAX), "nx": spec.nx,
        "st_startup": stepmod.STATUS_STARTUP, "st_bad_meas": stepmod.STATUS_BAD_MEASUREMENT,
        "st_bad_dt": stepmod.STATUS_BAD_DT, "st_bad_state": stepmod.STATUS_BAD_STATE,
        "prefix": GEN, **work_sizes(spec), **_solver_values(spec, libs or set()),
    }


def state_fields(spec: stepmod.StepSpec) -> dict[str, str]:
    """Meaning of each field of the step's state (the manifest's ``state.fields``): the fields of
    its layout, in layout order, from the step's field tables (common, plan, Kalman estimator;
    the law's memory ``z`` is the law's own)."""
    docs = {fd.name: fd.meaning for fd in stepmod.STATE_FIELDS + stepmod.PLAN_FIELDS + stepmod.KALMAN_FIELDS}
    return {name: docs[name] for name in spec.layout if name in docs}


def manifest(spec: stepmod.StepSpec, system: TraySystem, sources: dict[str, str],
             hand_written: dict[str, str], bundled: dict[str, bytes] | None = None,
             solver: dict[str, Any] | None = None) -> dict[str, Any]:
    """``controller.json``: what was generated, from what, with which numbers."""
    o = spec.options
    law = spec.law
    law_bits = stepmod.LAW_STATUS_CODES if law.has_status else {}
    digests = {name: sha256(text) for name, text in {**sources, **hand_written}.items()}
    digests.update({name: hashlib.sha256(data).hexdigest() for name, data in (bundled or {}).items()})
    return {
        "controller": spec.controller,
        "package_version": __version__,
        "casadi_version": ca.__version__,
        "system": to_dict(system),
        "parameters": {"period_s": o.period, "rate_hz": 1.0 / o.period, "a_max_mps2": o.a_max,
                       "v_max_mps": o.v_max, "gamma_max_ms": o.gamma_max, "tau_s": o.tau,
                       "pivot_velocity": o.pivot_velocity, "estimator": o.estimator_dict(),
                       "tray_rest_xy_m": list(o.tray_rest_xy), **law.parameters},
        "gains": law.gains,
        "dt_s": o.period,
        "limits": {"a_max_mps2": o.a_max, "v_max_mps": o.v_max, "gamma_max_ms": o.gamma_max,
                   "dt_max_s": stepmod.DT_MAX, "pos_max_m": stepmod.POS_MAX, "yaw_max_rad": stepmod.YAW_MAX,
                   "l_min_m": stepmod.L_MIN, "v_est_max_mps": stepmod.V_EST_MAX},
        "status_codes": stepmod.STATUS_CODES | law_bits | ({"PLAN": stepmod.STATUS_PLAN,
                                                            "PLAN_SKIPPED": stepmod.STATUS_PLAN_SKIPPED}
                                                           if spec.plan is not None else {}) | {"ERR_WORK": -1},
        "state": {"nx": spec.nx, "layout": {k: {"offset": off, "size": n} for k, (off, n) in spec.layout.items()},
                  "fields": state_fields(spec)},
        "plan": None if spec.plan is None else spec.plan.parameters,
        "api": {"header": "traydesign_ctrl.h", "init": "traydesign_ctrl_init", "step": "traydesign_ctrl_step",
                "generated_step": f"{GEN}_step", "generated_init": f"{GEN}_init", "casadi_int": "long long int",
                "work_sizes": work_sizes(spec), "step_function": str(spec.step), "sx": spec.is_sx,
                "n_instructions": int(spec.step.n_instructions()) if spec.is_sx else None},
        "heap_allocation": law.heap,
        "reentrant_law": law.reentrant,
        "threading": "static work arrays, no lock: call from one thread at a time",
        "notes": law.notes,
        "solver": solver,
        "sha256": digests,
    }


def _csv(rows, header) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return buf.getvalue()


def log_csv(log: np.ndarray, target_xy=None) -> str:
    """``input_log.csv`` text of a log array (N, 9): t, r_tray (3), r_pivot (3), yaw, dt.
    ``target_xy`` (world, m): written first as ``# target x,y``, the target the example gives
    to init (a planned controller needs it to know where to go)."""
    log = np.asarray(log, dtype=float)
    if log.ndim != 2 or log.shape[1] != len(LOG_COLUMNS):
        raise ValueError(f"log must have shape (N, {len(LOG_COLUMNS)}), got {log.shape}")
    head = "" if target_xy is None else "# target {!r},{!r}\n".format(*map(float, np.asarray(target_xy)[:2]))
    return head + _csv(log.tolist(), LOG_COLUMNS)


def commands_csv(t, v_world, v_base, status) -> str:
    rows = [[float(ti), *map(float, vw), *map(float, vb), int(st)]
            for ti, vw, vb, st in zip(t, v_world, v_base, status)]
    return _csv(rows, OUT_COLUMNS)


def read_csv_text(text: str) -> np.ndarray:
    """Rows of a CSV written by :func:`log_csv`/:func:`commands_csv` or printed by the example
    (header and ``#`` lines skipped), shape (N, k)."""
    lines = [ln for ln in text.splitlines() if ln and not ln[0].isalpha() and ln[0] != "#"]
    return np.array([[float(x) for x in ln.split(",")] for ln in lines]).reshape(len(lines), -1)


def read_csv(path: str | Path) -> np.ndarray:
    return read_csv_text(Path(path).read_text())


#: manifest key set when --force wrote into a folder codegen does not own (so it is never swapped away)
SHARED_KEY = "written_into_a_foreign_folder"
#: what an earlier output holds (for the error refusing a foreign folder)
OURS = ("no controller.json of a folder traydesign codegen made, next to traydesign_ctrl.h; a folder written into "
        "with --force is never replaced")


def is_codegen_output(folder: str | Path) -> bool:
    """Whether ``folder`` is an output of :func:`emit` that codegen owns: a ``controller.json``
    manifest of traydesign next to the API header, not marked as written with ``force`` into a
    folder of other files (:data:`SHARED_KEY`).  Such a folder is replaced as a whole."""
    folder = Path(folder)
    try:
        man = json.loads((folder / "controller.json").read_text())
    except (OSError, ValueError):
        return False
    return (isinstance(man, dict) and "package_version" in man and not man.get(SHARED_KEY)
            and (folder / "traydesign_ctrl.h").is_file())


def check_out(out_dir: str | Path, force: bool = False) -> Path:
    """Refuse, before any work, an output folder that cannot be written or that holds other files.

    ``out_dir`` must be new, empty or an earlier output (:func:`is_codegen_output`): it is then
    replaced as a whole (:func:`install`).  With ``force`` any folder is accepted; one that is
    not an earlier output keeps its other files.  ``ValueError`` naming ``out``.
    """
    if force:
        return check_writable("out", out_dir, folder=True, replace=True)
    try:
        return check_owned_folder("out", out_dir, is_codegen_output, OURS)
    except ValueError as exc:
        if "not empty" not in str(exc):
            raise
        raise ValueError(f"{str(exc).rstrip('.')}, or give --force to write into it (its other files are "
                         "kept)") from None


def install(work: Path, out: Path, force: bool = False) -> None:
    """Put the finished folder ``work`` in place as ``out``.

    New, empty or an earlier output: ``out`` is replaced as a whole (:func:`traydesign.io.replace_folder`),
    so no file of an earlier generation survives.  A folder of other files (``force``): every
    file of ``work`` is moved into it through a temporary name and a rename, keeping its mode,
    and the manifest is marked (:data:`SHARED_KEY`) so that no later run replaces the folder."""
    out = Path(out)
    if force and out.is_dir() and any(out.iterdir()) and not is_codegen_output(out):
        man = json.loads((work / "controller.json").read_text())
        atomic_write_json(work / "controller.json", {**man, SHARED_KEY: True})
        for src in sorted(p for p in Path(work).rglob("*") if p.is_file()):
            dst = out / src.relative_to(work)
            dst.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_bytes(dst, src.read_bytes())
            shutil.copymode(src, dst)
        return
    with replace_folder("out", out, is_codegen_output, OURS) as new:
        shutil.copytree(work, new, symlinks=True, dirs_exist_ok=True)


@dataclass(frozen=True)
class RecordedLog:
    """Step inputs recorded in a closed loop and the Python step's commands on them: what the
    folder's example replays (``input_log.csv``) and must reproduce (``expected_commands.csv``).

    ``inputs`` (N, 9): t (s), r_tray (3, world, m), r_pivot (3, world, m), yaw (rad), dt (s), as
    :data:`LOG_COLUMNS`; ``target_xy``: the target init is given (world xy, m; None: the first
    valid pivot position); ``v_world``, ``v_base`` (N, 3; m/s, world and base frame) and
    ``status`` (N,): the Python step replayed over ``inputs`` from init."""

    inputs: np.ndarray
    target_xy: np.ndarray | None
    v_world: np.ndarray
    v_base: np.ndarray
    status: np.ndarray

    def input_csv(self) -> str:
        return log_csv(self.inputs, self.target_xy)

    def expected_csv(self) -> str:
        return commands_csv(self.inputs[:, 0], self.v_world, self.v_base, self.status)


@dataclass(frozen=True)
class Generated:
    """A folder written by :func:`generate`: ``folder``, its ``files`` (sorted, relative) and
    ``manifest`` (the content of ``controller.json``)."""

    folder: Path
    files: tuple[str, ...]
    manifest: dict[str, Any]


def _bundle(spec: stepmod.StepSpec, libs: set[str], arena: int) -> tuple[dict[str, bytes], dict[str, Any] | None]:
    """The bundled solver's files (headers, renamed objects, license) and its manifest entry;
    nothing for a step without one."""
    if "daqp" not in libs:
        return {}, None
    bundled = {k: v.encode() for k, v in daqp_headers().items()} | daqp_objects()
    bundled[DAQP_LICENSE] = daqp_license().encode()
    solver = {"name": "daqp", "license": "MIT (LICENSE.daqp)", "source": f"CasADi {ca.__version__} wheel: "
              "include/daqp/*.h, libdaqpstat.a", "linking": "static: daqp/obj/*.o in both libraries and the "
              "programs", "objects": [f"{DAQP_DIR}/obj/{o}.o" for o in DAQP_OBJECTS],
              "target": "x86-64 Linux (ELF objects from the wheel)", "heap": f"malloc/free renamed to a static "
              f"arena regions of {arena} bytes per QP ({DAQP_ALLOC}), filled at set-up only",
              "arena_bytes": arena, "module": QP_SOURCE,
              "workspace": "persistent: set up in traydesign_ctrl_init, per step update_ldp(UPDATE_v | UPDATE_d) "
                           "and a hot start from the previous active set, cold retry, re-set-up after a failure "
                           "or a corrupt state (status TRAYDESIGN_CTRL_QP_REINIT); at most iter_budget daqp "
                           "iterations a step, a longer solve continued at the next step"}
    return bundled, solver


def _hand_written(spec: stepmod.StepSpec, libs: set[str], vals: dict[str, Any]) -> dict[str, str]:
    """The folder's files rendered from the templates (and the law's QP module)."""
    hand = {name: templates.render(name + templates.SUFFIX, vals) for name in HAND_WRITTEN}
    if "daqp" in libs:
        hand[DAQP_ALLOC] = templates.render(DAQP_ALLOC + templates.SUFFIX, vals)
        hand[QP_SOURCE] = spec.law.qp_module.source
    return hand


def generate(spec: stepmod.StepSpec, system: TraySystem, out_dir: str | Path,
             log: RecordedLog | None = None) -> Generated:
    """Write the folder of ``spec`` into ``out_dir`` (created if needed; each file atomically):
    the CasADi-generated C, the API and build files, the manifest, the bundled solver, and with a
    ``log`` its ``input_log.csv`` and ``expected_commands.csv``.  Needs no compiler.

    :func:`traydesign.codegen.codegen` generates into a scratch folder and replaces its output
    folder only once the build is verified; this writes where it is told."""
    out = Path(out_dir)
    sources = generate_sources(spec)
    libs = solver_libraries(spec, sources[f"{GEN}.c"])
    vals = template_values(spec, system, libs)
    bundled, solver = _bundle(spec, libs, vals["arena_bytes"])
    hand = _hand_written(spec, libs, vals)
    data = {} if log is None else {INPUT_LOG: log.input_csv(), EXPECTED: log.expected_csv()}
    for name, text in {**sources, **hand, **data}.items():
        atomic_write_text(out / name, text)
    for name, blob in bundled.items():
        atomic_write_bytes(out / name, blob)
    man = manifest(spec, system, sources, hand, bundled, solver)
    atomic_write_json(out / "controller.json", man)
    return Generated(out, tuple(sorted([*sources, *hand, *data, *bundled, "controller.json"])), man)


def build(out_dir: str | Path, targets: tuple[str, ...] = ("all",)) -> Path:
    """Run ``make`` in ``out_dir``; returns the shared library's path.  ``ValueError`` with the
    compiler's first error line if the build fails or gcc/make is missing."""
    out = Path(out_dir)
    for tool in ("make", "gcc"):
        if shutil.which(tool) is None:
            raise ValueError(f"build: {tool} not found (needed to build the generated C)")
    p = subprocess.run(["make", "-s", "-C", str(out), *targets], capture_output=True, text=True)
    if p.returncode != 0:
        lines = [ln for ln in (p.stderr + p.stdout).splitlines() if "error" in ln.lower()] or p.stderr.splitlines()
        raise ValueError(f"build: make failed in {out}: {lines[0] if lines else 'exit ' + str(p.returncode)}")
    return out / LIBRARY


def load(library: str | Path, spec: stepmod.StepSpec | None = None) -> CompiledStep:
    """The built library (a folder's :data:`LIBRARY`, or the folder itself) through ctypes; with
    ``spec``, ``RuntimeError`` if its state size is not the step's (a stale build)."""
    path = Path(library)
    compiled = CompiledStep(path / LIBRARY if path.is_dir() else path)
    if spec is not None and compiled.nx != spec.nx:
        raise RuntimeError(f"compiled state size {compiled.nx} != {spec.nx}")
    return compiled
