"""``traydesign report``: every study turned into one page of claims, figures and tables.

:func:`build_report` runs (or reuses from the cache) each available study (:mod:`.runs`) and the
code generation (:mod:`.codegen_run`), checks the paper's claims, fills the page section by
section (:data:`.contents.SECTIONS`, on the document model of :mod:`.document`) and writes the
folder :mod:`.output` describes, atomically.  The cache (default ``out/.cache``, git-ignored by the
``.gitignore`` the build writes) survives the swap; a failed build keeps the results it already
computed.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from .. import __version__
from .. import study as study_mod
from . import comparison
from .cache import StudyCache
from .claims import PAPER_STUDIES, collect_claims
from .codegen_run import codegen_summary
from .contents import SCOREBOARD, SECTIONS, TITLE
from .document import Context, Doc
from .output import CACHE_DIRNAME, check_out, write_report
from .runs import StudyRun, environment, obtain_all
from .summary import build_summary, runner_up
from .timings import split_timings


@dataclass
class BuildResult:
    out: Path
    runs: dict[str, StudyRun]
    claims: list[dict[str, Any]]
    figures: list[str]
    wall_s: float
    computed: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _measured_timings(summaries: Mapping[str, Any]) -> dict[str, Any]:
    """Every measured time of the summaries (what ``data/build.json`` holds)."""
    return {n: t for n, t in ((n, split_timings(sm)[1]) for n, sm in summaries.items()) if t is not None}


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
    out = check_out(Path(out).absolute())
    cache_root = Path(cache_dir).absolute() if cache_dir is not None else out / CACHE_DIRNAME
    cache = StudyCache(cache_root)

    available = study_mod.available()
    order = list(PAPER_STUDIES) + [SCOREBOARD] + sorted(n for n in available
                                                       if n not in PAPER_STUDIES and n != SCOREBOARD)
    log(f"traydesign report -> {out}{' (quick grids)' if quick else ''}")
    cache.plans.prune()  # the plans of earlier code, but the two used last
    runs = obtain_all(order, available, cache, quick, force, jobs, progress, log)
    # the paper studies again under the authors' script's sampling
    paper_code = comparison.obtain_paper_code(available, runs, cache, quick, force, jobs, progress, log)
    board = runs[SCOREBOARD].result
    winner = board.summary.get("winner") if board is not None else None
    cg_run, cg_note = codegen_summary(cache, quick, force, log, winner)
    computed = [n for n, r in {**runs, **paper_code}.items() if r.result is not None and not r.cached]
    if cg_run is not None and not cg_run.cached:
        computed.append(cg_run.name)

    summaries = {n: r.result.summary for n, r in runs.items() if r.result is not None}
    with_codegen = {**summaries, **({cg_run.name: cg_run.result.summary} if cg_run is not None else {})}
    claims = collect_claims(summaries)
    measured = _measured_timings(with_codegen)
    board_mod = available.get(SCOREBOARD)
    summ = build_summary({n: split_timings(sm)[0] for n, sm in with_codegen.items()},
                         {"timings": {"measured": measured}, "claims": claims}, claims, board_mod)
    second = runner_up(board_mod, board.summary)[0] if board is not None else None
    ctx = Context(runs=runs, paper_code=paper_code, codegen=cg_run, codegen_note=cg_note, available=available,
                  claims=claims, summary=summ, winner=winner, runner_up=second, env=environment(), quick=quick)
    doc = Doc()
    for section in SECTIONS:
        section.put(doc, ctx)

    all_runs = ctx.all_runs()
    build_info = {"version": __version__, "quick": quick, "environment": ctx.env,
                  "timings": {"shown": [{"what": w, "seconds": t} for w, t, _ in doc.timings],
                              "measured": measured},
                  "studies": {n: (None if r.result is None else
                                  {"created": r.result.meta.get("created"), "wall_s": r.result.meta.get("wall_s"),
                                   "key": r.result.meta.get("key"), "config": r.result.config})
                              for n, r in all_runs.items()},
                  "total_wall_s": sum((r.result.meta.get("wall_s") or 0.0) for r in all_runs.values()
                                      if r.result is not None),
                  "claims": claims}
    data = {**with_codegen, **{n: r.result.summary for n, r in paper_code.items()}}
    write_report(out, cache_root, TITLE, doc, data, build_info, summ)
    for w in doc.warnings:
        log(f"warning: {w}")
    log(f"report written to {out} ({len(doc.figures)} figures, {len(claims)} claims, "
        f"{time.perf_counter() - t0:.1f} s)")
    return BuildResult(out, runs, claims, [f.stem for f in doc.figures], time.perf_counter() - t0, computed,
                       doc.warnings)
