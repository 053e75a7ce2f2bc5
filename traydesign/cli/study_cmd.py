"""``traydesign study NAME``: run one study (or ``all`` paper studies, or ``list`` them)."""

from __future__ import annotations

import sys
from pathlib import Path

from .. import limits
from ..uncertainty import ABOUT, DEFAULT_MODEL
from .common import count_arg, path_arg, print_json
from .common import out_dir as check_out_dir


def register(sub) -> None:
    p = sub.add_parser("study", help="run a study of the paper or a controller comparison",
                       description="Run a study: NAME (see 'traydesign study list'), 'all' (the paper's "
                                   "five studies) or 'list'. Each study writes summary.json, series.npz and "
                                   "config.json into its output folder and prints a table (or, with --json, "
                                   "the summary object).")
    p.add_argument("name", help="study name, 'all' or 'list'")
    p.add_argument("--out", type=path_arg("out"), default=None, metavar="DIR",
                   help="output folder (default out/study/NAME; for 'all': DIR/NAME, default out/study/NAME)")
    p.add_argument("--jobs", type=count_arg("jobs", limits.JOBS), default=None, metavar="N",
                   help=f"worker processes, or LocalCluster workers with --executor dask (default: all cores; at "
                        f"most {limits.JOBS.text()})")
    p.add_argument("--quick", action="store_true", help="reduced grids (for tests and smoke runs)")
    p.add_argument("--json", action="store_true", help="print the summary object (for 'all': name -> summary)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    p.add_argument("--conventions", default=None, metavar="NAME",
                   help="paper studies only: exact (default) or paper-code, how the inputs are sampled "
                        "(see 'traydesign simulate --help'); recorded in config.json and the summary")
    p.add_argument("--plans", type=path_arg("plans"), default=None, metavar="DIR",
                   help="keep the plans the controllers and robustness studies solve in DIR and reuse those it "
                        "holds (a plan is reused only for the same request on the same traydesign code and solver "
                        "versions, and the plans of all but the three codes used last are removed; the numbers "
                        "are the same either way; 'traydesign report' keeps its own in its cache)")
    add_executor_args(p)
    g = p.add_argument_group("robustness study options")
    g.add_argument("--samples", type=count_arg("samples", limits.SAMPLES), default=None, metavar="N",
                   help=f"Monte Carlo samples (default 400, --quick 20; at most {limits.SAMPLES.text()})")
    g.add_argument("--seed", type=int, default=None, metavar="S", help="study seed (default 0)")
    g.add_argument("--candidates", default=None, metavar="A,B",
                   help="comma-separated candidates (default fastest-cal+mpc,fastest+mpc,ruckig-zv+mpc,mintime+mpc,lqr)")
    g.add_argument("--distance", type=float, default=None, metavar="M", help="transport distance, m (default 1)")
    g.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulated time per run, s (default 11 + distance: the scoreboard's; at most 120)")
    g.add_argument("--uncertainty", type=path_arg("uncertainty"), default=None, metavar="NAME|FILE",
                   help="uncertainty model: a built-in one, "
                        + ", ".join(f"{n} ({about}{', the default' if n == DEFAULT_MODEL else ''})"
                                    for n, about in ABOUT.items())
                        + ", or a TOML file (fields it leaves out: the default's; a file named like a built-in "
                          "model: ./NAME); see traydesign.uncertainty")
    g = p.add_argument_group("controllers study options")
    g.add_argument("--opt-in", dest="opt_in", default=None, metavar="A,B",
                   help="comma-separated candidates the scoreboard runs only when asked: mpc-nl (the nonlinear "
                        "MPC, a nonlinear program per step), mintime-replan+mpc, fastest-replan+mpc (planned "
                        "moves re-planned every 5 periods from the measured state)")
    p.set_defaults(func=run)


def add_executor_args(p) -> None:
    """``--executor``, ``--scheduler`` (shared with ``traydesign report``)."""
    p.add_argument("--executor", choices=("local", "dask"), default="local",
                   help="local: a process pool of --jobs workers (default); dask: dask.distributed, an "
                        "in-process LocalCluster of --jobs workers or the cluster at --scheduler")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.5:8786 (with --executor dask)")


def _study_options(args) -> dict:
    opts = {k: getattr(args, k) for k in ("samples", "seed", "distance", "duration", "uncertainty")
            if getattr(args, k) is not None}
    for key in ("candidates", "opt_in"):
        if getattr(args, key) is not None:
            opts[key] = [c.strip() for c in getattr(args, key).split(",") if c.strip()]
    return opts


def _out_dir(args, name: str, many: bool) -> Path:
    if args.out is None:
        return Path("out/study") / name
    return Path(args.out) / name if many else Path(args.out)


def run(args) -> int:
    from .. import study

    if args.name == "list":
        rows = [{"name": n, "group": getattr(mod, "GROUP", ""), "title": getattr(mod, "TITLE", "")}
                for n, mod in study.available().items()]
        if args.json:
            print_json(rows)
        for r in rows if not args.json else ():
            print(f"{r['name']:20s} {r['group']:6s} {r['title']}")
        return 0
    if args.name == "all":
        todo = study.group("paper")
        if not todo:
            raise ValueError("study: no paper studies found in the studies package")
    else:
        todo = [study.get(args.name).NAME]
    for n in todo:  # every output folder is checked before the first study runs
        check_out_dir("out", _out_dir(args, n, args.name == "all"))
    if args.plans is not None:
        check_out_dir("plans", args.plans)
    progress = False if args.no_progress else None
    opts = _study_options(args)
    configs = {}
    for n in todo:  # all checked first
        mod = study.get(n)
        bad = [k for k in opts if k not in getattr(mod, "OPTIONS", ())]
        if bad:
            flag = bad[0].replace("_", "-")
            raise ValueError(f"{flag}: study {n!r} has no --{flag} option")
        if args.plans is not None and not study.solves_plans(mod):
            raise ValueError(f"plans: study {n!r} solves no plans (the controllers and robustness studies do)")
        configs[n] = study.configure(mod, args.quick, args.conventions)
        if opts:  # only studies without a conventions setting take options
            configs[n] = mod.config(args.quick, **opts)
    from ..parallel import TaskFailed, check_executor, executor

    check_executor(args.executor, args.scheduler, args.jobs)
    try:
        with executor(args.executor, args.scheduler, args.jobs):
            return _run_all(args, todo, configs, progress)
    except TaskFailed as exc:  # a simulation raised: nothing was written for this study
        print(f"traydesign study: error: {exc}".splitlines()[0], file=sys.stderr)
        return 1


def _run_all(args, todo, configs, progress) -> int:
    from .. import study

    plans = None
    if args.plans is not None:
        from ..report.cache import plan_store

        plans = plan_store(args.plans)
        plans.prune()  # the plans of earlier code, but the two used last
    results, total = {}, 0.0
    for n in todo:
        out_dir = _out_dir(args, n, args.name == "all")
        out, wall = study.run_study(n, out_dir, jobs=args.jobs, progress=progress, config=configs[n], plans=plans)
        total += wall
        results[n] = out.summary
        if not args.json:
            mod = study.get(n)
            conv = out.summary.get("conventions", "exact")
            note = "" if conv == "exact" else f"{conv} conventions, "
            print(f"== {n}: {getattr(mod, 'TITLE', '')} ({note}{wall:.1f} s, written to {out_dir})")
            print(mod.table(out.summary))
            print()
        else:
            print(f"{n}: {wall:.1f} s, written to {out_dir}", file=sys.stderr)
    if args.json:
        print_json(results if args.name == "all" else results[todo[0]])
    if len(todo) > 1:
        print(f"total wall time: {total:.1f} s for {len(todo)} studies", file=sys.stderr if args.json else sys.stdout)
    return 0
