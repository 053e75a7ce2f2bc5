"""``traydesign validate mujoco``: the friction-margin model against an independent contact engine.

Runs the ``mujoco-crosscheck`` study: every point of the param-variation grid (static, hanging,
hanging + LQR) on both engines; for each, traydesign's friction margin ``s_min`` next to MuJoCo's
largest object displacement on the tray and that of a Coulomb block driven by the rigid model's
contact forces (both in mm), and the tray's swing angle from both.  The sliding points run again at half MuJoCo's
step: the validation fails (exit 1) unless the slip at the step and at half of it agree within
20 % or 0.05 mm.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .. import limits
from .common import count_arg, out_dir, path_arg, print_json

TARGETS = {"mujoco": "mujoco-crosscheck"}


def register(sub) -> None:
    p = sub.add_parser("validate", help="cross-check the friction-margin model against MuJoCo",
                       description=__doc__.split("\n\n")[1].replace("\n", " ").replace("``", ""))
    p.add_argument("target", choices=tuple(TARGETS), help="the engine to check against (mujoco)")
    p.add_argument("--quick", action="store_true", help="two accelerations only (a = 1 and 3 m/s^2 at the nominal h, l)")
    p.add_argument("--jobs", type=count_arg("jobs", limits.JOBS), default=None, metavar="N",
                   help=f"worker processes (default: all cores; at most {limits.JOBS.text()})")
    p.add_argument("--out", type=path_arg("out"), default=None, metavar="DIR",
                   help="also write summary.json, series.npz and config.json into DIR")
    p.add_argument("--no-progress", action="store_true", help="no progress bar even on a terminal")
    p.add_argument("--json", action="store_true", help="print one JSON object: points, convergence, claims, ...")
    p.set_defaults(func=run)


def run(args) -> int:
    from .. import study

    if args.out is not None:
        out_dir("out", args.out)
    name = TARGETS[args.target]
    out, wall = study.run_study(name, Path(args.out) if args.out else None, jobs=args.jobs, quick=args.quick,
                                progress=False if args.no_progress else None)
    conv = out.summary["convergence"]
    if args.json:
        print_json(out.summary)
        print(f"{name}: {wall:.1f} s", file=sys.stderr)
    else:
        print(f"== validate {args.target}: {study.get(name).TITLE} ({wall:.1f} s)")
        print(study.get(name).table(out.summary))
    if conv["converged"] is False:
        bad = [r["case"] for r in conv["points"] if not r["converged"]]
        print(f"traydesign validate: error: MuJoCo's slip is not converged in its {conv['timestep_s'] * 1e3:g} ms step "
              f"(vs {conv['half_timestep_s'] * 1e3:g} ms, beyond {conv['rel'] * 100:g} % and "
              f"{conv['abs_m'] * 1e3:g} mm) at {', '.join(bad)}", file=sys.stderr)
        return 1
    return 0
