"""``traydesign report``: every study turned into one page of claims, figures and tables.

:func:`build_report` runs (or reuses from the cache) each available study, draws the figures,
checks the paper's claims, and writes into ``out``::

    index.html   self-contained (figures embedded as base64 PNG; no network needed)
    README.md    the same content as Markdown, figures linked from figures/
    figures/     <stem>.png and <stem>.svg
    data/        <study>.json (each study's summary without measured times), build.json (how it was
                 built, and every measured time)

The build is atomic: everything is written into a temporary folder next to ``out`` and renamed
over it at the end, so a build that fails midway leaves the previous report as it was.  The cache
(default ``out/.cache``, git-ignored by the ``.gitignore`` the build writes) is carried over into
the new folder, so it survives the swap; a failed build keeps the results it already computed.
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, Mapping

from .. import __version__
from .. import study as study_mod
from ..io import atomic_write_json, dumps, jsonable
from . import figures as F
from .cache import CachedResult, StudyCache, cache_key, code_hash
from .numbers import fmt, fmt_fixed, fmt_time
from . import claims as CL
from .render import Block, Bullets, Fig, Heading, Note, Para, Pre, Table, to_html, to_markdown
from .sections_mujoco import SECTIONS as ENGINE_SECTIONS
from .summary import Summary, build_summary, runner_up
from .timings import split_timings

#: the paper's Sec. VI studies in the order the report shows them (each its own section)
SEC_VI_STUDIES = ("swing-attenuation", "param-variation", "integral-term", "pump-failure")
#: the paper's studies on the rigid-body simulator: Sec. VI, then the Sec. VII-A motion profiles
PAPER_STUDIES = SEC_VI_STUDIES + ("hardware-profiles",)
#: the controller comparison
SCOREBOARD = "controllers"
#: the robot waiter's end-to-end demo (its own section)
WAITER = "waiter"
#: the Monte Carlo robustness study (its own section after the code generation)
ROBUSTNESS = "robustness"
#: a file that marks a folder as a traydesign report (so the swap never replaces anything else)
MARKER = ".traydesign-report"
CACHE_DIRNAME = ".cache"
#: packages whose versions the report records
PACKAGES = ("traydesign", "numpy", "scipy", "casadi", "clarabel", "cvxpy", "control", "matplotlib", "ruckig",
            "tqdm", "mujoco")
TITLE = "traydesign report: the hanging-tray paper's simulations, reproduced"
#: the paper, as the report cites it
PAPER = ("A. Heins and A. P. Schoellig, \u201cRobotic Nonprehensile Object Transportation with a Hanging "
         "Tray\u201d")
#: the Sec. VII-A studies on the second engine (in the Sec. VII-A section, after the motion profiles)
ENGINE_PAPER_STUDIES = ("hardware-slip", "liquid-handling")
#: headings of the other studies the report knows
OTHER_TITLES = {"mujoco-crosscheck": "Cross-check on a second physics engine (MuJoCo)",
                "fastest-transport": "Fastest non-sliding transport: hanging vs static tray"}


@dataclass
class StudyRun:
    """How one study's result was obtained for the report."""

    name: str
    title: str
    result: CachedResult | None
    cached: bool = False
    status: str = "built"  # built | not built


@dataclass
class BuildResult:
    out: Path
    runs: dict[str, StudyRun]
    claims: list[dict[str, Any]]
    figures: list[str]
    wall_s: float
    computed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


# --------------------------------------------------------------------------- helpers

def collect_claims(summaries: Mapping[str, Mapping[str, Any]]) -> list[dict[str, Any]]:
    """The paper claims of the studies in ``summaries`` (name -> summary), in the paper's order.

    The studies are the one place where a claim and its rule are defined: each paper study puts
    ``{"claim", "paper", "measured", "holds"}`` rows in ``summary["claims"]``; the report only
    gathers them and names the study.
    """
    order = ("param-variation", "swing-attenuation", "integral-term", "pump-failure", "hardware-profiles",
             "hardware-slip", "liquid-handling")
    return [{"study": name, **{k: c.get(k) for k in ("claim", "paper", "measured", "holds")}}
            for name in order if name in summaries for c in summaries[name].get("claims") or []]

def _check_out(out: Path) -> None:
    """``out`` must be new, empty, or an earlier report: the swap replaces it wholesale."""
    if not out.exists():
        return
    if not out.is_dir():
        raise ValueError(f"out: {out} exists and is not a folder")
    names = {p.name for p in out.iterdir()}
    if names - {CACHE_DIRNAME, ".gitkeep"} and MARKER not in names:
        raise ValueError(f"out: {out} is not empty and is not a traydesign report (no {MARKER}); "
                         "choose a new or empty folder")


def environment() -> dict[str, Any]:
    """Package versions and the machine (for "how it was built")."""
    versions = {}
    for p in PACKAGES:
        try:
            versions[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            versions[p] = None
    versions["traydesign"] = __version__
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = round(int(line.split()[1]) / 1024 ** 2, 1)
    except (OSError, ValueError):
        pass
    # every installed distribution, to compare with constraints.txt (what make setup pins)
    installed = {}
    for d in metadata.distributions():
        name = d.metadata["Name"]
        if name:
            installed[name] = d.version
    return {"python": platform.python_version(), "packages": versions, "platform": platform.platform(),
            "cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem_gb,
            "installed": dict(sorted(installed.items(), key=lambda kv: kv[0].lower()))}


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- studies
def obtain(name: str, mod, cache: StudyCache, quick: bool, force: bool, jobs: int | None,
           progress: bool | None, log: Callable[[str], None],
           conventions: str | None = None) -> tuple[CachedResult, bool]:
    """The study's result from the cache, or run it (via :func:`traydesign.study.run_study`) and
    store it.  Returns ``(result, cached)``.  ``conventions`` (a paper study's sampling, see
    :mod:`traydesign.conventions`) changes the config and so the key; results other than exact are
    kept in their own cache folder ``NAME.CONVENTIONS``, pruned separately."""
    cfg = study_mod.configure(mod, quick, conventions)
    key = cache_key(name, cfg, __version__, code_hash(mod))
    conv = cfg.get("conventions", "exact")
    slot = name if conv == "exact" else f"{name}.{conv}"
    if not force:
        hit = cache.load(slot, key)
        if hit is not None:
            log(f"  {slot:20s} cached (computed in {hit.meta.get('wall_s', float('nan')):.1f} s)")
            return hit, True
    log(f"  {slot:20s} running{' (quick grids)' if quick else ''} ...")

    def compute(folder: Path) -> float:
        _, wall = study_mod.run_study(name, folder, jobs=jobs, quick=quick, progress=progress, config=cfg)
        return wall

    res = cache.store(slot, key, compute, {"study": name, "version": __version__, "quick": quick,
                                           "conventions": conv})
    log(f"  {slot:20s} done in {res.meta['wall_s']:.1f} s")
    return res, False


#: controller the report generates when the scoreboard has no (generatable) winner
DEFAULT_CODEGEN = "lqr"


def codegen_summary(cache: StudyCache, quick: bool, force: bool, log: Callable[[str], None],
                    winner: str | None = None) -> tuple[StudyRun | None, str | None]:
    """The code-generation result (its summary is the JSON of ``traydesign codegen --json``), or
    ``(None, reason)`` when ``traydesign.codegen`` is absent.

    Calls the function behind ``traydesign codegen --json`` (:func:`traydesign.codegen.codegen`) for
    the scoreboard's winner (falling back to the LQR when the winner has no code generator) on the
    paper preset: quick builds verify on 1,000 random inputs without timing, full builds on 10,000
    with timing.  Cached like a study, keyed by the code generator's and the controllers' source.
    """
    try:
        from .. import codegen
    except ImportError:
        return None, None
    fn = getattr(codegen, "codegen", None)
    if fn is None:
        return None, "`traydesign.codegen` does not expose codegen() yet"
    import hashlib

    from ..params import preset

    h = hashlib.sha256(code_hash(codegen).encode())
    for p in sorted(Path(codegen.__file__).parent.rglob("*.py")):
        h.update(p.read_bytes())
    cfg = {"preset": "paper", "n_verify": 1000 if quick else 10_000, "bench": not quick}
    note = None
    for controller in dict.fromkeys([winner or DEFAULT_CODEGEN, DEFAULT_CODEGEN]):
        key = cache_key("codegen", {**cfg, "controller": controller}, __version__, h.hexdigest())
        hit = None if force else cache.load("codegen", key)
        if hit is not None:
            log(f"  {'codegen':20s} cached ({controller})")
            return _cg_run(hit, True, note), None
        log(f"  {'codegen':20s} running ({controller}) ...")

        def compute(folder: Path) -> float:
            t0 = time.perf_counter()
            res = fn(controller, preset(cfg["preset"]), folder / "generated", n_verify=cfg["n_verify"],
                     bench=cfg["bench"])
            wall = time.perf_counter() - t0
            # paths into the cache mean nothing to a reader of the report
            res = {**res, "out": "generated", "library": Path(res.get("library") or "").name or None}
            atomic_write_json(folder / "summary.json", res)
            atomic_write_json(folder / "config.json", {**cfg, "controller": controller})
            import numpy as np

            with open(folder / "series.npz", "wb") as fh:
                np.savez(fh)
            return wall

        try:
            res = cache.store("codegen", key, compute, {"study": "codegen", "version": __version__, "quick": quick})
        except ValueError as exc:
            if controller == DEFAULT_CODEGEN:
                raise
            note = f"the winner {controller!r} has no code generator ({exc}); generated {DEFAULT_CODEGEN!r}"
            log(f"  {'codegen':20s} {note}")
            continue
        except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
            # a missing or failing C toolchain must not take the paper's results down with it: the
            # section says what failed (not cached, so the next build tries again)
            msg = f"code generation failed for {controller!r}: {type(exc).__name__}: {str(exc).splitlines()[0]}"
            log(f"  {'codegen':20s} {msg}")
            return None, msg
        log(f"  {'codegen':20s} done in {res.meta['wall_s']:.1f} s")
        return _cg_run(res, False, note), None
    return None, note  # pragma: no cover - the loop returns or raises


def _cg_run(res: CachedResult, cached: bool, note: str | None) -> StudyRun:
    if note:
        res = CachedResult(res.name, {**res.summary, "note": note}, res.series, res.config, res.meta, res.path)
    return StudyRun("codegen", "Code generation of the controller's base-loop step", res, cached)


# --------------------------------------------------------------------------- sections
class Doc:
    """Blocks plus the figures drawn so far (numbered in order of appearance)."""

    def __init__(self):
        self.blocks: list[Block] = []
        self.figures: list[F.RenderedFigure] = []
        self.warnings: list[str] = []
        #: (what was timed, seconds, unit shown) for the one timings table
        self.timings: list[tuple[str, float | None, str]] = []

    def add(self, *blocks: Block) -> None:
        self.blocks.extend(blocks)

    def timing(self, what: str, seconds: float | None, unit: str = "µs") -> None:
        """A measured, machine-dependent time: listed in the report's one timings table (never in a
        section's own tables, so a rebuild changes only that table).  Per-call and per-step times
        use µs throughout."""
        self.timings.append((what, seconds, unit))

    def figure(self, draw: Callable[[], Any], stem: str, title: str, caption: str) -> None:
        """Draw a figure; a study whose series lack a key the contract promises gets a visible note
        instead of a crash (the rest of the report is still useful)."""
        try:
            fig = draw()
        except KeyError as exc:
            msg = f"figure {stem} not drawn: the study's results lack {exc}"
            self.warnings.append(msg)
            self.add(Note(msg, "warn"))
            return
        rf = F.render(fig, stem, title, caption)
        self.warnings += [f"figure {stem}: {p}" for p in rf.problems]
        self.figures.append(rf)
        self.add(Fig(rf, len(self.figures)))


def _not_built(doc: Doc, name: str) -> None:
    doc.add(Note(f"Not built: the study `{name}` is not available "
                 f"(no module in `studies/` defines NAME = \"{name}\")."))


def _data_link(name: str) -> Para:
    return Para(f"Numbers: `data/{name}.json`.")


def sec_swing(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    doc.figure(lambda: F.swing_attenuation(s, r.series), "swing_attenuation",
               "Pivot and tray velocities with and without LQR swing attenuation",
               "As the paper's Fig. 4 (simulated pivot and tray velocities, with and without LQR-based swing "
               f"attenuation). Nominal run; the LQR starts at the dashed line (t = {fmt(s.get('t_stabilize'))} s). "
               "Dashed coloured lines: no stabilizer, solid: LQR.")
    speed, settle = s.get("tray_speed_final") or {}, s.get("settling_time") or {}
    delay = s.get("settling_delay") or {}
    rows = [[label, fmt_fixed(None if speed.get(k) is None else 1e3 * speed[k], 2, "mm/s"),
             fmt(settle.get(k), 4, "s"), fmt(delay.get(k), 3, "s")]
            for k, label in (("none", "no stabilizer"), ("lqr", "LQR"))]
    doc.add(Table(["run", "final tray speed", "settled at (tray < 1 cm/s relative to the pivot from then on)",
                   "after the LQR starts"], rows), _data_link(r.name))


def sec_param(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    mu_g = s.get("mu_g")
    doc.figure(lambda: F.param_variation(s, r.series, mu_g=mu_g), "param_variation",
               "Friction constraint margin s_min vs a, h and l for every tray variant",
               "As the paper's Fig. 5 (friction constraint margin). "
               "s_min is the smallest friction margin s* along the trajectory (trapezoid a for 2 s, cruise 2 s, "
               "-a for 2 s; LQR variants stabilize from t = 8 s for 8 s). Below zero no feasible contact forces "
               "exist: the object slides.")
    for key, label, unit in (("accel", "a", "m/s²"), ("height", "h", "m"), ("length", "l", "m")):
        block = s.get(key)
        if not block:
            continue
        rows = [[fmt(float(k), 3, unit)] + [fmt_fixed(v.get(var), 4, signed=True) for var in F.VARIANTS]
                for k, v in sorted(block.items(), key=lambda kv: float(kv[0]))]
        doc.add(Table([label] + [f"s_min (N), {F.LABELS[v]}" for v in F.VARIANTS], rows,
                      caption=f"s_min vs {label} (others nominal)"))
    doc.add(_data_link(r.name))


def sec_integral(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    doc.figure(lambda: F.integral_term(s, r.series), "integral_term",
               "Pivot position error vs time for each object CoM offset, with and without γ",
               "As the paper's Fig. 6 (effect of the integral term γ on the pivot position error). "
               "The controller measures the tray's centre, not the combined CoM, so an off-centre object is a "
               "model error; the integral (absement) state γ removes the steady-state error it causes.")
    rows = [[fmt(100 * float(o), 3, "cm"), fmt_fixed(None if a is None else 1e3 * a, 2, "mm"),
             fmt_fixed(None if b is None else 1e3 * b, 2, "mm")]
            for o, a, b in zip(s.get("offsets", []), s.get("error_without_integral", []),
                               s.get("error_with_integral", []))]
    doc.add(Table(["object x-offset", "final pivot error, LQR without γ", "final pivot error, LQR with γ"], rows),
            _data_link(r.name))


def sec_pump(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    t_push = (r.config.get("t_push") if isinstance(r.config, dict) else None)
    doc.figure(lambda: F.pump_failure(s, r.series, t_push=t_push), "pump_failure",
               "Friction margin s*(t) under energy pumping, with the failure time marked",
               "The pivot accelerates at a = 0.5 m/s² for 2 s, then follows eq. (11) with the same magnitude; "
               "the hanging run stops at the first violation (s* < 0). The static tray under the same |a| stays "
               "feasible.")
    doc.add(Table(["quantity", "simulated", "paper"],
                  [["failure time t_fail", fmt(s.get("t_fail"), 4, "s"), fmt(s.get("paper_t_fail", 4.69), 3, "s")],
                   ["static tray s_min", fmt_fixed(s.get("static_s_min"), 4, "N", signed=True), "≥ 0 (no sliding)"]]),
            _data_link(r.name))


def sec_hardware(doc: Doc, r: CachedResult) -> None:
    s = r.summary
    t_stab = s.get("t_stabilize") or {}
    doc.figure(lambda: F.hardware_profiles(s, r.series), "hardware_profiles",
               "Velocity response of the base and the hanging tray for the slow and fast profiles",
               "As the paper's Fig. 7 (velocity response of the mobile base and hanging tray). "
               "Slow: 0.5 m/s² for 2 s then -0.5 m/s² for 2 s; fast: 1 m/s² for 1 s, 1 m/s for 2 s, -1 m/s² for 1 s. "
               "25 Hz control loop, acceleration integrated into a base velocity command; the LQR starts 1 s "
               "after the base stops (dashed line: "
               + ", ".join(f"{p} t = {fmt(v)} s" for p, v in t_stab.items()) + ").")
    smin, settle = s.get("s_min") or {}, s.get("settling_time") or {}
    delay = s.get("settling_delay") or {}
    order = {n: i for i, n in enumerate(F.HW_PROFILES + F.HW_OBJECTS + ("static", "hanging"))}
    rows = []
    for k in sorted(smin, key=lambda k: [order.get(p, 99) for p in k.split("_")] + [k]):
        parts = k.split("_")
        rows.append(parts[:3] + [fmt_fixed(smin[k], 4, "N", signed=True),
                                 fmt(settle.get(k), 4, "s") if k in settle else "–",
                                 fmt(delay.get(k), 3, "s") if k in delay else "–"])
    if rows:
        doc.add(Table(["profile", "object", "tray", "s_min", "settled at", "after the LQR starts"], rows))
    doc.add(_data_link(r.name))


def sec_scoreboard(doc: Doc, r: CachedResult, runner_up: str | None = None) -> None:
    s = r.summary
    res = s.get("results") or {}
    cands = list(s.get("candidates") or res)
    scens = list(s.get("scenarios") or sorted({sc for c in res.values() for sc in c}))
    if s.get("winner") is not None:
        doc.add(Para(f"Winner: **{s['winner']}**. Rule: {s.get('rule', '(not stated)')}"))
    doc.figure(lambda: F.scoreboard(s, r.series), "scoreboard",
               "Controller scoreboard: task time relative to the minimum-time bound",
               "Each candidate solves the same transport task in every scenario on the full tray-object simulator; "
               "1.0 is the minimum-time bound of the same task with the true parameters.")

    if F._runs_scenarios(s, r.series):
        shown = tuple(c for c in dict.fromkeys((s.get("winner"), runner_up, "lqr")) if c)
        doc.figure(lambda: F.controller_runs(s, r.series, highlight=shown), "controller_runs",
                   "Pivot and tray velocities on the nominal transport: winner, runner-up and LQR highlighted",
                   "Each candidate moves the pivot 1 m (and 3 m) from rest to rest on the full simulator; "
                   + ", ".join(f"`{c}`" for c in shown) + " in colour, every other candidate in grey; the dotted "
                   "line, labelled with its value, is the minimum-time bound of the task (the tray at rest at "
                   "arrival).")

    def metric(c, sc, m):
        return ((res.get(c) or {}).get(sc) or {}).get(m)

    rows = []
    for c in cands:
        ratios = [metric(c, sc, "ratio_to_bound") for sc in scens]
        smins = [metric(c, sc, "s_min") for sc in scens]
        errs = [metric(c, sc, "final_pivot_error") for sc in scens]
        us = sorted(x for x in (metric(c, sc, "compute_us") for sc in scens) if x is not None)
        fin = [x for x in ratios if x is not None]
        worst = max(fin) if len(fin) == len(ratios) and fin else None
        feas = all(x is not None and x >= 0 for x in smins)
        err_ok = all(x is not None and x < 0.01 for x in errs)
        largest = max((x for x in errs if x is not None), default=None)
        swing = max((x for x in (metric(c, sc, "peak_swing_deg") for sc in scens) if x is not None), default=None)
        smallest = min((x for x in smins if x is not None), default=None)
        rows.append([c + (" (winner)" if c == s.get("winner") else ""), fmt_fixed(worst, 2),
                     fmt_fixed(smallest, 4, "N", signed=True), "yes" if feas else "no",
                     fmt_fixed(None if largest is None else 1e3 * largest, 2, "mm"),
                     "yes" if err_ok else "no", fmt_fixed(swing, 1, "°")])
        if us:
            doc.timing(f"scoreboard: median controller compute per step, {c}", 1e-6 * us[len(us) // 2])
    doc.add(Table(["candidate", "worst ratio to bound", "smallest s_min", "s_min ≥ 0 everywhere",
                   "largest final error", "final error < 1 cm everywhere", "largest peak swing"], rows,
                  row_cls=["pass" if c == s.get("winner") else "" for c in cands],
                  caption="Each candidate over every scenario (per-scenario values of every metric in "
                          "`data/controllers.json`)"))
    bounds = s.get("bounds") or {}
    for dist, cols in F.by_distance(scens).items():
        rows = [["minimum-time bound"] + [fmt_fixed(bounds.get(sc), 2) for sc in cols]] if bounds else []
        rows += [[c] + [fmt_fixed(metric(c, sc, "task_time"), 2) for sc in cols] for c in cands]
        suffix = f"-{dist}" if dist else ""
        doc.add(Table(["candidate"] + [sc.removesuffix(suffix) for sc in cols], rows,
                      caption=f"Task time (s) per scenario{f', {dist} transport' if dist else ''} ('–': never "
                              "settled)"))
    doc.add(_data_link(r.name))


def sec_codegen(doc: Doc, summary: Mapping[str, Any]) -> None:
    if summary.get("note"):
        doc.add(Note(summary["note"], "warn"))
    rc, lg = summary.get("random_cases") or {}, summary.get("log") or {}
    for key, what in (("ns_per_call_c", "C step, mean per call"),
                      ("ns_per_call_python_binding", "C step through the Python binding (ctypes), per call")):
        if summary.get(key) is not None:
            doc.timing(f"generated {summary.get('controller')}: {what}", 1e-9 * summary[key])
    rows = [["controller", str(summary.get("controller"))],
            ["verified (compiled C = Python)", fmt(summary.get("verified"))],
            ["max |C − Python| over all outputs", fmt(summary.get("verified_max_abs_err"), 3)
             + f" (tolerance {fmt(summary.get('tolerance'), 3)})"],
            ["random valid inputs checked", fmt(rc.get("n"), 6) + (
                f" ({fmt(rc.get('distinct_inputs'), 6)} distinct, {rc['calls_per_input']} calls each: "
                "the QP's iteration budget stops some solves, the next call continues them)"
                if (rc.get("calls_per_input") or 1) > 1 and rc.get("n") else "")],
            ["recorded log replayed by the C example", f"{fmt(lg.get('rows'), 6)} steps, status codes "
             + ("match" if lg.get("status_match") else "differ")],
            ["step time", "see the timings table" if summary.get("ns_per_call_c") is not None
             else "not timed (quick build)"],
            ["heap allocation", str(summary.get("heap_allocation", "–"))],
            ["library", str(summary.get("library"))]]
    doc.add(Table(["quantity", "value"], rows))
    files = [f for f in summary.get("files") or [] if not f.endswith(".o")]  # object files are build output
    if files:
        top = [f for f in files if "/" not in f]
        vendored = sorted({f.split("/", 1)[0] for f in files if "/" in f})
        doc.add(Para("Generated: " + ", ".join(f"`{f}`" for f in top)
                     + (" and the sources of the bundled QP solver (" + ", ".join(f"`{d}/`" for d in vendored) + ")"
                        if vendored else "")
                     + f". To get them: `traydesign codegen --controller {summary.get('controller')} --out DIR`."))
    doc.add(_data_link("codegen"))


def sec_waiter(doc: Doc, r: CachedResult, winner: str | None = None) -> None:
    """The robot waiter: path, state timeline, swing and s*, camera still, serves and checks."""
    s = r.summary
    doc.add(Para(f"The built-in scene (two seated people; the second raises a hand while the robot serves the "
                 f"first or retreats), the paper preset's hanging tray on the full simulator with s* at every step, "
                 f"and in SERVE the generated `{s.get('controller')}` step ({s.get('law')}). Reproduce with "
                 f"`traydesign demo waiter --json` (`--animate demo.gif` for the animation)."))
    if winner is not None:
        from ..codegen.step import PLANNED

        law = PLANNED.get(winner, winner)
        if law != s.get("controller"):
            doc.add(Note(f"The scoreboard's winner is `{winner}` (law `{law}`); the waiter ran "
                         f"`{s.get('controller')}`.", "warn"))
    doc.figure(lambda: F.waiter_path(s, r.series), "waiter_path", "The waiter's path through the room",
               "Base centre, coloured by the state machine's state; people in pink, stars where SERVE began.")
    doc.figure(lambda: F.waiter_timeline(s, r.series), "waiter_timeline", "States, tray swing and s* over the demo",
               "Swing: angle of the pivot-to-tray line from straight down; triangles mark the end of each SERVE. "
               "The paper's machine damps only in SERVE, so swing started by RETREAT persists at HOME.")
    doc.figure(lambda: F.waiter_camera(s, r.series), "waiter_camera", "The end-effector camera while following",
               "Synthetic RGB-D view (640 x 480) midway through the first FOLLOW, drawn as the camera view (bottom "
               "left) of the paper's Fig. 11, the interactive robot waiter.")
    rows = [[x["person"], fmt(x["t_hand_up"], 4, "s"), fmt(x["t_follow"], 4, "s"), fmt(x["t_arrive"], 4, "s"),
             fmt(x["t_done"], 4, "s"), fmt(x["distance_at_serve_m"], 3, "m"), fmt(x["swing_deg_at_arrive"], 3, "°"),
             fmt(x["swing_deg_at_done"], 3, "°"), fmt(x["s_min"], 4, "N")] for x in s.get("serves") or []]
    doc.add(Table(["person", "hand up", "follow", "arrive", "done", "distance at serve", "swing at arrival",
                   "swing at done", "s_min"], rows))
    checks = s.get("checks") or {}
    doc.add(Table(["check", "holds?"], [[CL.pretty(c), CL.holds_text(ok)] for c, ok in checks.items()],
                  row_cls=["pass" if ok else "fail" for ok in checks.values()]))
    doc.add(Para(f"s_min over the demo {fmt(s.get('s_min'), 4, 'N')}; path {fmt(s.get('path_length_m'), 3, 'm')}; "
                 f"largest swing {fmt(s.get('swing_deg_max'), 3, '°')}, at the end {fmt(s.get('swing_deg_final'), 3, '°')}."))
    doc.add(_data_link(r.name))


def sec_fastest(doc: Doc, r: CachedResult) -> None:
    """The fastest non-sliding transport: hanging vs static table, t_min vs a_max, the rope-length
    sweep and the robust plan's planned vs simulated s*(t)."""
    s = r.summary
    rows = [[t["preset"], fmt(t["distance_m"], 3, "m"), fmt(t["a_max"], 3, "m/s²"), fmt(t["t_hanging_s"], 4, "s"),
             fmt(t["t_static_s"], 4, "s"), fmt(t["ratio_static_hanging"], 3), fmt(t["a_friction_static"], 3, "m/s²")]
            for t in s.get("table", [])]
    doc.add(Table(["preset", "distance", "acceleration limit a_max", "t_min hanging", "t_min static",
                   "static / hanging", "static tray's friction limit μ|g|"], rows,
                  caption="Fastest non-sliding rest-to-rest move, re-simulated"))
    doc.figure(lambda: F.fastest_transport(s, r.series), "fastest_transport",
               "Fastest non-sliding transport: t_min vs a_max, rope length, robust plan s*(t)",
               f"Every plan keeps the friction margin {fmt(s.get('margin_N'), 3, 'N')} at every contact in the OCP "
               "and s* >= 0 when re-simulated at dt = 0.01 s. Right: the plan robust to the CoM offset, planned s* "
               "at the OCP's evaluation points vs the simulator's.")
    rb = s.get("robust")
    if rb:
        doc.add(Table(["robust to", "models", "t_min", "nominal t_min", "price", "status"],
                      [[fmt(c["offset_m"], 3, "m"), str(c["models"]), fmt(c["t_robust_s"], 4, "s"),
                        fmt(rb["t_nominal_s"], 4, "s"), fmt(c["price_s"], 3, "s"), c["status"]] for c in rb["cases"]],
                      caption="The price of robustness to the CoM offset (paper preset, 1 m, a_max = 1)"))


#: sections of the other (non-paper) studies, shown after their table
OTHER_SECTIONS = {"fastest-transport": sec_fastest}

SECTIONS = {
    "swing-attenuation": ("Swing attenuation with and without LQR (Sec. VI-B)", sec_swing),
    "param-variation": ("Robustness to parameter variation (Sec. VI-A)", sec_param),
    "integral-term": ("The integral term γ and an off-centre object (Sec. VI-B)", sec_integral),
    "pump-failure": ("A failure case: energy pumping (Sec. VI-C)", sec_pump),
    "hardware-profiles": ("Motion profiles: velocity response and friction margin", sec_hardware),
}
#: Sec. VII-A in one section: the motion profiles, the object error and the liquid, each a subsection
HARDWARE_PARTS = (("hardware-profiles", "Motion profiles: velocity response and friction margin"),
                  ("hardware-slip", "Object error on a lagging, vibrating base (MuJoCo)"),
                  ("liquid-handling", "Liquid handling: slosh and spill"))


def hardware_section(doc: Doc, runs: Mapping[str, StudyRun]) -> None:
    """The paper's hardware experiments (Sec. VII-A), simulated: one section, three parts."""
    doc.add(Heading(2, "Hardware experiments, simulated (Sec. VII-A)", "hardware"))
    for name, title in HARDWARE_PARTS:
        run = runs.get(name)
        if run is None:
            continue
        doc.add(Heading(3, title, name))
        if run.result is None:
            _not_built(doc, name)
        elif name in SECTIONS:
            SECTIONS[name][1](doc, run.result)
        else:
            ENGINE_SECTIONS[name](doc, run.result)


def claims_section(doc: Doc, claims: list[dict[str, Any]], runs: Mapping[str, StudyRun]) -> None:
    """The paper's claims of Sec. VI and VII-A, with units, and one sentence of why for each that
    does not hold (from the study's measured data, :func:`.claims.why_not`)."""
    doc.add(Heading(2, "The paper's claims, checked", "claims"))
    missing = [n for n in PAPER_STUDIES + ENGINE_PAPER_STUDIES if n in runs and runs[n].result is None]
    if claims:
        ok = sum(c["holds"] is True for c in claims)
        bad = sum(c["holds"] is False for c in claims)
        doc.add(Para(f"{ok} of {len(claims)} claims of the paper's Sec. VI and VII-A hold, {bad} do not, "
                     f"{len(claims) - ok - bad} cannot be checked on the grids used. Numbers come from running the "
                     "simulations; a claim that does not reproduce shows the measured value, and the list after the "
                     "table says why."))
        rows, whys = [], []
        for c in claims:
            text, how = CL.statement(c.get("claim", ""))
            unit = CL.unit_of(c.get("claim", ""))
            rows.append([text + (f" (measured: {how.removeprefix('measured: ').removeprefix('measured ')})"
                                 if how else ""),
                         CL.value_cell(c.get("paper"), unit),
                         "none found" if c.get("measured") is None else CL.value_cell(c.get("measured"), unit),
                         CL.holds_text(c.get("holds")), "Sec.\u00a0" + CL.SECTION_OF.get(c.get("study", ""), "?")])
            if c.get("holds") is False:
                summary = runs[c["study"]].result.summary if runs.get(c["study"]) and runs[c["study"]].result else {}
                whys.append(f"**{text}** ({CL.SECTION_OF.get(c['study'], '?')}): "
                            + CL.why_not(c["study"], c, summary))
        cls = ["unknown" if c.get("holds") is None else ("pass" if c["holds"] else "fail") for c in claims]
        doc.add(Table(["paper claim", "paper", "measured", "holds?", "section"], rows, cls="claims", row_cls=cls))
        if whys:
            doc.add(Para("**Why the claims that do not hold do not:**"), Bullets(whys))
    if missing:
        doc.add(Note("Claims of studies not built are missing: "
                     + ", ".join(runs[n].title if runs[n].title != n else n for n in missing) + "."))
    doc.add(Para("Numbers: " + ", ".join(f"`data/{n}.json`" for n in PAPER_STUDIES + ENGINE_PAPER_STUDIES
                                         if n in runs and runs[n].result is not None) + "."))


def summary_section(doc: Doc, summ: "Summary") -> None:
    doc.add(Heading(2, "Summary: what to deploy, and does the paper hold", "summary"))
    for t in summ.deploy:
        doc.add(Para(t))
    for t in summ.verdict:
        doc.add(Para(t))
    doc.add(Para("Numbers: `data/summary.json` (each with the file and keys it comes from), "
                 "`data/controllers.json`, `data/robustness.json`, `data/codegen.json`, `data/build.json`."))


#: how the report names the studies that have no section of that name
_TITLES = {"controllers": "Controller scoreboard", "codegen": "Code generation of the controller",
           "conventions": "Effect of each of the authors' sampling choices", "waiter": "The interactive robot waiter",
           "robustness": "Robustness under uncertainty (Monte Carlo)"}


def study_title(name: str, run: StudyRun | None = None) -> str:
    """The report's name for a study: its section's heading, else the study's own title."""
    known = {**{n: t for n, (t, _) in SECTIONS.items()}, **dict(HARDWARE_PARTS), **OTHER_TITLES, **_TITLES}
    return known.get(name) or CL.pretty(run.title if run is not None else name)


def build_section(doc: Doc, runs: Mapping[str, StudyRun], env: Mapping[str, Any], quick: bool) -> None:
    """Versions, machine and the one timings table.

    Every measured time of the page is in that table (each study's wall time, then what the
    sections passed to :meth:`Doc.timing`), so a rebuild that recomputes a result without changing
    it changes only that table and ``data/build.json``; when each result was computed and its cache
    key are in ``data/build.json`` only.  The assembly time is logged, not written.
    """
    doc.add(Heading(2, "How this report was built", "build"))
    doc.add(Para(f"Command: `traydesign report{' --quick' if quick else ''}` (traydesign {__version__}). "
                 "A study runs again only when its configuration, the package version or the code it depends on "
                 "changes; otherwise its stored result is reused, so the wall times below are those of the run "
                 "that computed each result (for a Sec. VI study, both its runs: the exact and the paper-code "
                 "sampling). Times depend on the machine and its load: they are all in this "
                 "table (and in `data/build.json`, with when each result was computed); every other number of "
                 "the report is a deterministic result of the simulations."))
    rows, total, merged = [], 0.0, {}
    for n, run in runs.items():  # a study and its run under the paper's sampling: one row
        title = study_title(n.split(".", 1)[0], run)
        w = None if run.result is None else (run.result.meta.get("wall_s") or 0.0)
        prev = merged.get(title)
        merged[title] = w if prev is None else (prev if w is None else prev + w)
    for title, w in merged.items():
        rows.append([f"{title}: computing its results", "not built" if w is None else fmt_time(w, "s")])
        total += w or 0.0
    rows.append(["all results", fmt_time(total, "s")])
    rows += [[what, fmt_time(sec, unit)] for what, sec, unit in doc.timings]
    doc.add(Table(["measured", "time"], rows, cls="timings", caption="Timings (machine-dependent)"))
    pk = env["packages"]
    doc.add(Table(["package", "version"], [[p, pk[p] or "not installed"] for p in pk]))
    # the kernel build and the memory total vary between runs on one machine: build.json only
    doc.add(Table(["machine", ""], [["Python", env["python"]], ["system", f"{platform.system()} {platform.machine()}"],
                                    ["CPU", env["cpu"]], ["cores", str(env["cores"])]]))


# --------------------------------------------------------------------------- the build
def build_report(out: str | Path = "reports", quick: bool = False, force: bool = False, jobs: int | None = None,
                 progress: bool | None = None, cache_dir: str | Path | None = None,
                 log: Callable[[str], None] | None = None) -> BuildResult:
    """Build the report into ``out`` (atomically); see the module docstring.

    Parameters
    ----------
    out : folder of the report; replaced as a whole (it must be new, empty or an earlier report).
    quick : reduced grids (each study's ``config(quick=True)``).
    force : recompute every study even if cached.
    jobs : worker processes per study (default: all cores).
    cache_dir : where results are cached (default ``out/.cache``).
    """
    log = log or _stderr
    t0 = time.perf_counter()
    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    out = Path(out).absolute()
    _check_out(out)
    for stale in out.parent.glob(f".{out.name}.old-*"):  # left by a build killed mid-swap
        shutil.rmtree(stale, ignore_errors=True)
    cache_root = Path(cache_dir).absolute() if cache_dir is not None else out / CACHE_DIRNAME
    cache = StudyCache(cache_root)

    available = study_mod.available()
    order = list(PAPER_STUDIES) + [SCOREBOARD] + sorted(n for n in available
                                                       if n not in PAPER_STUDIES and n != SCOREBOARD)
    log(f"traydesign report -> {out}{' (quick grids)' if quick else ''}")
    runs: dict[str, StudyRun] = {}
    computed = []
    for name in order:
        mod = available.get(name)
        if mod is None:
            runs[name] = StudyRun(name, name, None, status="not built")
            log(f"  {name:20s} not built (no such study in studies/)")
            continue
        res, cached = obtain(name, mod, cache, quick, force, jobs, progress, log)
        runs[name] = StudyRun(name, getattr(mod, "TITLE", name), res, cached)
        if not cached:
            computed.append(name)
    from . import comparison  # the paper studies again under the authors' script's sampling

    paper_code = comparison.obtain_paper_code(available, runs, cache, quick, force, jobs, progress, log)
    computed += [n for n, r in paper_code.items() if not r.cached]
    board = runs[SCOREBOARD].result
    winner = board.summary.get("winner") if board is not None else None
    cg_run, cg_note = codegen_summary(cache, quick, force, log, winner)
    cg_failed = cg_run is None and cg_note is not None and cg_note.startswith("code generation failed")
    cg_summary = cg_run.result.summary if cg_run is not None else None
    if cg_run is not None and not cg_run.cached:
        computed.append("codegen")

    summaries = {n: r.result.summary for n, r in runs.items() if r.result is not None}
    claims = collect_claims(summaries)

    doc = Doc()
    doc.add(Heading(1, TITLE, "top"))
    doc.add(Para(f"{PAPER}, reproduced in simulation and extended: a controller scoreboard, code generation, "
                 "Monte Carlo robustness and a cross-check on a second physics engine. Each number, table and "
                 f"figure below comes from running the simulations of traydesign {__version__}. `index.html` is "
                 "self-contained; `README.md` shows the same content with the figures in `figures/`; `data/` "
                 "holds each study's JSON summary."))
    if quick:
        doc.add(Note("Quick build (`--quick`): reduced grids for tests and smoke runs. Some claims cannot be "
                     "checked on a reduced grid; run `traydesign report` (or `make report`) for the full one.",
                     "warn"))
    board_mod = available.get(SCOREBOARD)
    summ = build_summary({n: split_timings(sm)[0] for n, sm in {**summaries, "codegen": cg_summary}.items()
                          if sm is not None},
                         {"timings": {"measured": _measured_timings(summaries, cg_summary)}, "claims": claims},
                         claims, board_mod)
    summary_section(doc, summ)
    claims_section(doc, claims, runs)
    for name in SEC_VI_STUDIES:
        title, fn = SECTIONS[name]
        doc.add(Heading(2, title, name))
        run = runs[name]
        if run.result is None:
            _not_built(doc, name)
        else:
            fn(doc, run.result)
    hardware_section(doc, runs)
    comparison.section(doc, runs, paper_code)
    doc.add(Heading(2, "Controller scoreboard", "scoreboard"))
    if runs[SCOREBOARD].result is None:
        _not_built(doc, SCOREBOARD)
    else:
        second, _ = runner_up(board_mod, runs[SCOREBOARD].result.summary)
        sec_scoreboard(doc, runs[SCOREBOARD].result, second)
    doc.add(Heading(2, "Code generation of the controller", "codegen"))
    if cg_summary is not None:
        sec_codegen(doc, cg_summary)
    else:
        if cg_failed:
            doc.warnings.append(cg_note)
        doc.add(Note(("" if cg_failed else "Not built: ") + (cg_note or "`traydesign.codegen` is not part of this "
                                                              "report."), "warn" if cg_failed else "info"))
    if WAITER in runs:
        doc.add(Heading(2, "The interactive robot waiter (Sec. V, VII-B)", WAITER))
        if runs[WAITER].result is None:
            _not_built(doc, WAITER)
        else:
            sec_waiter(doc, runs[WAITER].result, winner)
    rob = runs.get(ROBUSTNESS)
    if rob is not None and rob.result is not None:
        from .robustness import section as sec_robustness

        doc.add(Heading(2, "Robustness under uncertainty (Monte Carlo)", ROBUSTNESS))
        sec_robustness(doc, rob.result)
    others = [n for n in order if n not in PAPER_STUDIES + ENGINE_PAPER_STUDIES
              and n not in (SCOREBOARD, WAITER, ROBUSTNESS, comparison.EFFECTS)]
    if others:
        doc.add(Heading(2, "Other studies", "other"))
        for n in others:
            run = runs[n]
            doc.add(Heading(3, study_title(n, run), n))
            if n in ENGINE_SECTIONS:
                ENGINE_SECTIONS[n](doc, run.result)
                continue
            if n in OTHER_SECTIONS and run.result is not None:
                OTHER_SECTIONS[n](doc, run.result)
            else:  # a study the report has no section for: its own table (the JSON is in data/)
                try:
                    doc.add(Pre(available[n].table(run.result.summary)))
                except Exception as exc:
                    doc.add(Note(f"table not available ({type(exc).__name__}: {exc})", "warn"))
            doc.add(_data_link(n))
    env = environment()
    all_runs = {**runs, **paper_code, **({"codegen": cg_run} if cg_run is not None else {})}
    build_section(doc, all_runs, env, quick)

    build_info = {"version": __version__, "quick": quick, "environment": env,
                  "timings": {"shown": [{"what": w, "seconds": t} for w, t, _ in doc.timings],
                              "measured": _measured_timings(summaries, cg_summary)},
                  "studies": {n: (None if r.result is None else
                                  {"created": r.result.meta.get("created"), "wall_s": r.result.meta.get("wall_s"),
                                   "key": r.result.meta.get("key"), "config": r.result.config})
                              for n, r in all_runs.items()},
                  "total_wall_s": sum((r.result.meta.get("wall_s") or 0.0) for r in all_runs.values()
                                      if r.result is not None),
                  "claims": claims}
    data = {**summaries, **{n: r.result.summary for n, r in paper_code.items()}}
    _write_and_swap(out, cache_root, doc, data, cg_summary, build_info, summ)
    for w in doc.warnings:
        log(f"warning: {w}")
    log(f"report written to {out} ({len(doc.figures)} figures, {len(claims)} claims, "
        f"{time.perf_counter() - t0:.1f} s)")
    return BuildResult(out, runs, claims, [f.stem for f in doc.figures], time.perf_counter() - t0, computed,
                       doc.warnings)


def _measured_timings(summaries: Mapping[str, Any], cg_summary: Mapping[str, Any] | None) -> dict[str, Any]:
    """Every measured time of the studies' summaries (what ``data/build.json`` holds)."""
    return {n: t for n, t in ((n, split_timings(sm)[1]) for n, sm in
                              {**summaries, "codegen": cg_summary or {}}.items()) if t is not None}


def _write_and_swap(out: Path, cache_root: Path, doc: Doc, summaries: Mapping[str, Any],
                    cg_summary: Mapping[str, Any] | None, build_info: Mapping[str, Any], summ: Summary) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=f".{out.name}.build-"))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o777 & ~umask)  # mkdtemp makes it 0700; the report is an ordinary folder
    try:
        (tmp / "figures").mkdir()
        (tmp / "data").mkdir()
        for f in doc.figures:
            (tmp / "figures" / f"{f.stem}.png").write_bytes(f.png)
            (tmp / "figures" / f"{f.stem}.svg").write_bytes(f.svg)
        # measured times go to build.json only (see split_timings)
        for n, s in summaries.items():
            (tmp / "data" / f"{n}.json").write_text(dumps(split_timings(s)[0]) + "\n")
        if cg_summary is not None:
            (tmp / "data" / "codegen.json").write_text(dumps(split_timings(cg_summary)[0]) + "\n")
        (tmp / "data" / "build.json").write_text(dumps(jsonable(build_info)) + "\n")
        (tmp / "data" / "summary.json").write_text(dumps(jsonable(
            {"facts": [{"key": f.key, "value": f.value, "source": f.source, "path": list(f.path)}
                       for f in summ.facts], "text": summ.deploy + summ.verdict})) + "\n")
        (tmp / "index.html").write_text(to_html(TITLE, doc.blocks), encoding="utf-8")
        (tmp / "README.md").write_text(to_markdown(doc.blocks), encoding="utf-8")
        (tmp / ".gitignore").write_text(f"{CACHE_DIRNAME}/\n")
        (tmp / MARKER).write_text(json.dumps({"generator": "traydesign report", "version": __version__}) + "\n")
        _swap(tmp, out, cache_root)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(tmp: Path, out: Path, cache_root: Path) -> None:
    """Rename ``tmp`` over ``out``, carrying the cache along when it lives inside ``out``."""
    carried = None
    if cache_root.parent == out and cache_root.exists():
        carried = tmp / cache_root.name
        os.rename(cache_root, carried)
    if not out.exists():
        os.rename(tmp, out)
        return
    old = out.parent / f".{out.name}.old-{uuid.uuid4().hex[:8]}"
    try:
        os.rename(out, old)
    except BaseException:
        if carried is not None:
            os.rename(carried, cache_root)
        raise
    try:
        os.rename(tmp, out)
    except BaseException:
        os.rename(old, out)
        if carried is not None:
            os.rename(carried, cache_root)
        raise
    shutil.rmtree(old, ignore_errors=True)
