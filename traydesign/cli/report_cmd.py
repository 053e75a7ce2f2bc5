"""``traydesign report``: run (or reuse) every study and write the report folder."""

from __future__ import annotations

import sys
import traceback
from pathlib import Path

from .. import limits
from .common import count_arg, out_dir, path_arg


def register(sub) -> None:
    p = sub.add_parser(
        "report", help="build the report (index.html, README.md, figures/, data/) from all studies",
        description="Run every study (reusing cached results), check the paper's claims, regenerate its figures "
                    "and write DIR/index.html (self-contained), DIR/README.md, DIR/figures/ and DIR/data/. "
                    "The folder is replaced atomically: a failed build leaves the previous report as it was.")
    p.add_argument("--out", type=path_arg("out"), default="reports", metavar="DIR",
                   help="report folder (default reports); replaced atomically, cache in DIR/.cache")
    p.add_argument("--quick", action="store_true", help="reduced grids (for tests and smoke runs)")
    p.add_argument("--force", action="store_true", help="recompute every study even if its result is cached")
    p.add_argument("--jobs", type=count_arg("jobs", limits.JOBS), default=None, metavar="N",
                   help=f"worker processes per study (default: all cores; at most {limits.JOBS.text()})")
    p.add_argument("--cache-dir", type=path_arg("cache-dir"), default=None, metavar="DIR",
                   help="cache folder (default DIR/.cache of --out)")
    from .study_cmd import add_executor_args

    add_executor_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from ..report import build_report
    from ..report.output import MARKER

    out_dir("out", args.out, replace=True)  # swapped in by a rename: its parent is written too
    if args.cache_dir is not None:
        out_dir("cache-dir", args.cache_dir)
    from ..parallel import check_executor, executor

    check_executor(args.executor, args.scheduler, args.jobs)
    had_report = (Path(args.out) / MARKER).exists()
    try:
        with executor(args.executor, args.scheduler, args.jobs):
            build_report(args.out, quick=args.quick, force=args.force, jobs=args.jobs, cache_dir=args.cache_dir)
    except (ValueError, OSError):  # bad input or a file-system error: one line (traydesign.cli.main)
        raise
    except Exception as exc:  # a study or figure failed: say so, keep the traceback, the old report stays
        traceback.print_exc()
        kept = (f"the previous report in {args.out} was left as it was" if had_report
                else f"nothing was written to {args.out}")
        print(f"traydesign report: error: {type(exc).__name__}: {exc}; {kept}", file=sys.stderr)
        return 1
    return 0
