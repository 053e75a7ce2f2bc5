"""``traydesign bench``: per-step time of the fast contact path vs the CVXPY reference, and the
wall time of the nominal simulation (see :mod:`traydesign.bench` for the sections)."""

from __future__ import annotations

from .. import limits
from .common import count_arg, note, print_json


def register(sub) -> None:
    from .. import bench  # numpy only at import: the sections import what they time when they run

    names = ", ".join(n for n, _ in bench.SECTIONS)
    p = sub.add_parser("bench", help="speed: fast vs CVXPY contact path per step, nominal simulation wall time")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--sections", default=None, metavar="A,B",
                   help=f"comma-separated sections to run, in this order: {names} (default all)")
    p.add_argument("--repeats", type=count_arg("repeats", limits.REPEATS), default=None, metavar="N",
                   help=f"nominal runs of the fast path (default 5, at most {limits.REPEATS.text()}; CVXPY runs: 3, "
                        "or N if smaller)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import bench

    cfg = bench.BenchConfig()
    if args.repeats is not None:
        cfg = bench.BenchConfig(repeats_fast=args.repeats, repeats_cvxpy=min(args.repeats, 3))
    sections = None if args.sections is None else [s.strip() for s in args.sections.split(",") if s.strip()]
    if sections is not None and not sections:
        raise ValueError(f"sections: no section named in {args.sections!r} (choose from "
                         f"{', '.join(n for n, _ in bench.SECTIONS)})")
    res = bench.run(cfg, sections, progress=lambda name: note(f"bench: {name} ..."))
    if args.json:
        print_json(res)
    else:
        print(bench.format_text(res))
    return 0
