"""Write the deployable folder: generated C, the stable API, build files, manifest, example.

:func:`generate_sources` runs CasADi's ``CodeGenerator`` (not ``Function.generate`` with a
path) in a scratch directory and refuses output holding ``#error`` (what CasADi writes for a
plugin it cannot generate).  :func:`emit` writes every file atomically; :func:`build` runs
``make``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from .. import __version__
from ..io import atomic_write_json, atomic_write_text
from ..params import TraySystem, to_dict
from . import step as stepmod
from . import templates

GEN = "traydesign_gen"  #: basename of the CasADi-generated files (and prefix of their symbols)
LIBRARY = "libtraydesign_ctrl.so"
STATIC_LIBRARY = "libtraydesign_ctrl.a"
EXAMPLE = "traydesign_ctrl_example"
BENCH = "traydesign_ctrl_bench"
INPUT_LOG = "input_log.csv"
EXPECTED = "expected_commands.csv"
LOG_COLUMNS = ("t", "r_tray_x", "r_tray_y", "r_tray_z", "r_pivot_x", "r_pivot_y", "r_pivot_z", "yaw", "dt")
OUT_COLUMNS = ("t", "v_world_x", "v_world_y", "v_world_z", "v_base_x", "v_base_y", "v_base_z", "status")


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
    return out


def sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def template_values(spec: stepmod.StepSpec, system: TraySystem) -> dict[str, Any]:
    o = spec.options
    law = spec.law
    heap = ("The generated law allocates nothing." if law.heap == "none"
            else "The generated solver allocates once, at the first call, never per step.")
    return {
        "controller": spec.controller, "version": __version__, "casadi_version": ca.__version__,
        "system_name": system.name, "period": _c_double(o.period), "rate_hz": f"{1.0 / o.period:g}",
        "a_max": _c_double(o.a_max), "v_max": _c_double(o.v_max), "gamma_max": f"{o.gamma_max:g}",
        "tau": f"{o.tau:g}", "pivot_velocity": "measured (finite-difference)" if o.pivot_velocity == "measured"
        else "commanded (last velocity command)",
        "v_est_max": f"{stepmod.V_EST_MAX:g}", "pos_max": f"{stepmod.POS_MAX:g}", "yaw_max": f"{stepmod.YAW_MAX:g}",
        "l_min": f"{stepmod.L_MIN:g}", "dt_max": _c_double(stepmod.DT_MAX), "nx": spec.nx,
        "st_startup": stepmod.STATUS_STARTUP, "st_bad_meas": stepmod.STATUS_BAD_MEASUREMENT,
        "st_bad_dt": stepmod.STATUS_BAD_DT, "st_bad_state": stepmod.STATUS_BAD_STATE,
        "prefix": GEN, "heap_note": heap, **work_sizes(spec),
    }


def manifest(spec: stepmod.StepSpec, system: TraySystem, sources: dict[str, str],
             hand_written: dict[str, str]) -> dict[str, Any]:
    """``controller.json``: what was generated, from what, with which numbers."""
    o = spec.options
    law = spec.law
    return {
        "controller": spec.controller,
        "package_version": __version__,
        "casadi_version": ca.__version__,
        "system": to_dict(system),
        "parameters": {"period_s": o.period, "rate_hz": 1.0 / o.period, "a_max_mps2": o.a_max,
                       "v_max_mps": o.v_max, "gamma_max_ms": o.gamma_max, "tau_s": o.tau,
                       "pivot_velocity": o.pivot_velocity, **law.parameters},
        "gains": law.gains,
        "dt_s": o.period,
        "limits": {"a_max_mps2": o.a_max, "v_max_mps": o.v_max, "gamma_max_ms": o.gamma_max,
                   "dt_max_s": stepmod.DT_MAX, "pos_max_m": stepmod.POS_MAX, "yaw_max_rad": stepmod.YAW_MAX,
                   "l_min_m": stepmod.L_MIN, "v_est_max_mps": stepmod.V_EST_MAX},
        "status_codes": stepmod.STATUS_CODES | {"ERR_WORK": -1},
        "state": {"nx": spec.nx, "layout": {k: {"offset": off, "size": n} for k, (off, n) in spec.layout.items()},
                  "fields": {name: doc for name, _, doc in stepmod.STATE_FIELDS}},
        "api": {"header": "traydesign_ctrl.h", "init": "traydesign_ctrl_init", "step": "traydesign_ctrl_step",
                "generated_step": f"{GEN}_step", "generated_init": f"{GEN}_init", "casadi_int": "long long int",
                "work_sizes": work_sizes(spec), "step_function": str(spec.step), "sx": spec.is_sx,
                "n_instructions": int(spec.step.n_instructions()) if spec.is_sx else None},
        "heap_allocation": law.heap,
        "reentrant_law": law.reentrant,
        "threading": "static work arrays, no lock: call from one thread at a time",
        "notes": law.notes,
        "sha256": {name: sha256(text) for name, text in {**sources, **hand_written}.items()},
    }


def _csv(rows, header) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow([repr(float(v)) if isinstance(v, (float, np.floating)) else v for v in row])
    return buf.getvalue()


def log_csv(log: np.ndarray) -> str:
    """``input_log.csv`` text of a log array (N, 9): t, r_tray (3), r_pivot (3), yaw, dt."""
    log = np.asarray(log, dtype=float)
    if log.ndim != 2 or log.shape[1] != len(LOG_COLUMNS):
        raise ValueError(f"log must have shape (N, {len(LOG_COLUMNS)}), got {log.shape}")
    return _csv(log.tolist(), LOG_COLUMNS)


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


def emit(spec: stepmod.StepSpec, system: TraySystem, out_dir: str | Path, log: np.ndarray | None = None,
         expected: str | None = None) -> dict[str, Any]:
    """Write the folder ``out_dir``; returns ``{"files": [...], "manifest": {...}}``.

    ``log`` (N, 9) and ``expected`` (CSV text of the Python commands on it) become
    ``input_log.csv`` and ``expected_commands.csv``.
    """
    out = Path(out_dir)
    sources = generate_sources(spec)
    vals = template_values(spec, system)
    hand = {
        "traydesign_ctrl.h": templates.API_HEADER.substitute(vals),
        "traydesign_ctrl.c": templates.API_SOURCE.substitute(vals),
        "example.c": templates.EXAMPLE.substitute(vals),
        "bench.c": templates.BENCH.substitute(vals),
        "Makefile": templates.MAKEFILE.substitute(vals),
        "CMakeLists.txt": templates.CMAKELISTS.substitute(vals),
        "README.md": templates.README.substitute(vals),
    }
    data = {}
    if log is not None:
        data[INPUT_LOG] = log_csv(log)
    if expected is not None:
        data[EXPECTED] = expected
    for name, text in {**sources, **hand, **data}.items():
        atomic_write_text(out / name, text)
    man = manifest(spec, system, sources, hand)
    atomic_write_json(out / "controller.json", man)
    files = sorted([*sources, *hand, *data, "controller.json"])
    return {"files": files, "manifest": man}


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
