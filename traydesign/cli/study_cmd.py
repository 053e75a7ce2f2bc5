"""``traydesign study NAME``: run one study (or all) and print its table or JSON."""

from __future__ import annotations

from pathlib import Path

from .common import print_json


def register(sub) -> None:
    p = sub.add_parser("study", help="run a study of the paper or a controller comparison")
    p.add_argument("name", help="study name, or 'all' (see 'traydesign study list')")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="output folder (default out/study/NAME); each study writes summary.json, series.npz")
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: all cores)")
    p.add_argument("--quick", action="store_true", help="reduced grids (for tests and smoke runs)")
    p.add_argument("--json", action="store_true", help="print the summary object (for 'all': name -> summary)")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import study

    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {args.jobs}")
    names = list(study.available())
    if args.name == "list":
        for n, mod in study.available().items():
            print(f"{n:20s} {getattr(mod, 'TITLE', '')}")
        return 0
    todo = names if args.name == "all" else [study.get(args.name).NAME]
    results, total = {}, 0.0
    for n in todo:
        out_dir = Path(args.out) / n if args.out and len(todo) > 1 else Path(args.out or f"out/study/{n}")
        out, wall = study.run_study(n, out_dir, jobs=args.jobs, quick=args.quick)
        total += wall
        results[n] = out.summary
        if not args.json:
            mod = study.get(n)
            print(f"== {n}: {getattr(mod, 'TITLE', '')} ({wall:.1f} s, written to {out_dir})")
            print(mod.table(out.summary))
    if args.json:
        print_json(results if len(todo) > 1 else results[todo[0]])
    elif len(todo) > 1:
        print(f"total wall time: {total:.1f} s for {len(todo)} studies")
    return 0
