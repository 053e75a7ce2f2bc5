"""``traydesign bench``: per-step time of the fast contact path vs the CVXPY reference, and the
wall time of the nominal simulation (see :mod:`traydesign.bench` for the sections)."""

from __future__ import annotations

import sys

from .common import print_json


def register(sub) -> None:
    p = sub.add_parser("bench", help="speed: fast vs CVXPY contact path per step, nominal simulation wall time")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--sections", default=None, metavar="A,B",
                   help="comma-separated sections to run (default all; see traydesign.bench.SECTIONS)")
    p.add_argument("--repeats", type=int, default=None, metavar="N",
                   help="nominal runs of the fast path (default 5; CVXPY runs: 3, or N if smaller)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import bench

    cfg = bench.BenchConfig()
    if args.repeats is not None:
        if args.repeats < 1:
            raise ValueError(f"repeats must be >= 1, got {args.repeats}")
        cfg = bench.BenchConfig(repeats_fast=args.repeats, repeats_cvxpy=min(args.repeats, 3))
    sections = None if args.sections is None else [s.strip() for s in args.sections.split(",") if s.strip()]

    def note(name: str) -> None:
        if sys.stderr.isatty():
            print(f"bench: {name} ...", file=sys.stderr)

    res = bench.run(cfg, sections, progress=note)
    if args.json:
        print_json(res)
    else:
        print(bench.format_text(res))
    return 0
