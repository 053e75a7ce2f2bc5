"""``traydesign model linearize``: the reduced linearization A', B' of the LQR model."""

from __future__ import annotations

import numpy as np

from .common import add_system_args, load_system, print_json


def register(sub) -> None:
    p = sub.add_parser("model", help="symbolic models and their linearization")
    ps = p.add_subparsers(dest="model_command", required=True, metavar="ACTION")
    lin = ps.add_parser("linearize", help="A' (10x10), B' (10x2) at the hanging equilibrium, with ranks")
    add_system_args(lin)
    lin.add_argument("--length-model", choices=("configured", "com"), default="configured",
                     help="model length: the configured l (paper) or pivot to combined CoM")
    lin.add_argument("--json", action="store_true", help="print one JSON object")
    lin.set_defaults(func=run_linearize)


def run_linearize(args) -> int:
    from .. import models

    system = load_system(args)
    ell = models.model_length(system, args.length_model)
    A_full, B_full = models.linearize(ell)
    A, B = models.reduce(A_full, B_full)
    out = {"length_m": ell, "states": models.STATE_NAMES, "inputs": models.INPUT_NAMES,
           "A": A.tolist(), "B": B.tolist(), "rank_reduced": models.controllability_rank(A, B),
           "rank_full": models.controllability_rank(A_full, B_full)}
    if args.json:
        print_json(out)
        return 0
    with np.printoptions(precision=4, suppress=True, linewidth=120):
        print(f"spherical pendulum, l = {ell:.4f} m, linearized at delta = [0, 0, -1]")
        print("states:", " ".join(out["states"]))
        print("A' =\n", A, sep="")
        print("B' =\n", B, sep="")
    print(f"controllability rank: reduced {out['rank_reduced']}/10, full {out['rank_full']}/15")
    return 0
