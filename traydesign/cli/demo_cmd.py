"""``traydesign demo waiter``: the interactive robot waiter (paper Sec. V, VII-B) simulated end to end."""

from __future__ import annotations

import argparse

from .. import limits
from .common import add_system_args, load_system, path_arg, positive_float, print_json


def _seed(text: str) -> int:
    try:
        val = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"seed must be an integer, got {text!r}") from None
    if val < 0:
        raise argparse.ArgumentTypeError(f"seed must be non-negative, got {text}")
    return val


def register(sub) -> None:
    p = sub.add_parser("demo", help="end-to-end demonstrations (the robot waiter)",
                       description="End-to-end demonstrations on the tray simulator.")
    dsub = p.add_subparsers(dest="demo", required=True, metavar="DEMO", parser_class=type(p))
    w = dsub.add_parser(
        "waiter", help="the interactive robot waiter: follow a raised hand, serve, retreat",
        description="Simulate the interactive waiter of Sec. V: a base at home sees a raised hand, follows the "
                    "person by visual servoing, stops and damps the tray's swing with the generated stabilizer "
                    "(compiled C by default), waits, and retreats home. The hanging tray rides along on the full "
                    "tray-object simulator with s* solved at every step.")
    w.add_argument("--scene", type=path_arg("scene"), default=None, metavar="FILE", help="scene TOML (default: the built-in two-person demo)")
    add_system_args(w)
    w.add_argument("--controller", default=None, metavar="NAME",
                   help="stabilizer in SERVE, any controller codegen supports (default mpc: the law of the "
                        "controllers study's winner)")
    w.add_argument("--law", choices=("compiled", "python"), default="compiled",
                   help="evaluate the generated step as the compiled C library (default) or in Python")
    w.add_argument("--duration", type=positive_float("duration"), default=None, metavar="S",
                   help="simulated time, s (default the scene's, 50 s for the built-in scene)")
    w.add_argument("--seed", type=_seed, default=0, help="seed of the camera's depth noise (default 0)")
    w.add_argument("--animate", type=path_arg("animate"), default=None, metavar="FILE",
                   help="write a top-down animation (.gif, or .mp4 with ffmpeg) and a camera still FILE-camera.png "
                        "(x.gif: x-camera.png); both are checked before any work and neither is written unless "
                        "both can be")
    w.add_argument("--json", action="store_true", help="print one JSON object")
    w.add_argument("--no-progress", action="store_true", help="no progress bar")
    w.set_defaults(func=run)


def run(args) -> int:
    from ..waiter import scene as scenemod
    from ..waiter.demo import DEFAULT_CONTROLLER, DT_SIM, run_demo
    from .simulate_cmd import progress_bar

    sc = scenemod.default_scene() if args.scene is None else scenemod.load(args.scene)
    sc = scenemod.with_duration(sc, args.duration)
    limits.steps("duration", sc.duration, DT_SIM)  # before the controller is generated
    system = load_system(args)
    anim = None
    if args.animate is not None:  # both files it writes, before any work
        from ..waiter.animate import check_targets

        anim = check_targets(args.animate)[0]
    cb, close = (None, lambda: None) if args.no_progress else progress_bar(int(round(sc.duration / 0.01)))
    try:
        res = run_demo(sc, system, DEFAULT_CONTROLLER if args.controller is None else args.controller, args.law, seed=args.seed, progress=cb)
    finally:
        close()
    out = res.summary()
    if anim is not None:
        from ..waiter.animate import write_pictures

        out["animation"], out["camera_still"] = map(str, write_pictures(res, anim))
    if args.json:
        print_json(out)
        return 0
    print(f"waiter demo: {sc.duration:g} s in {out['wall_s']:.1f} s, stabilizer {out['controller']} ({out['law']}), "
          f"{len(sc.people)} people")
    print("  states     " + ", ".join(f"{t:.2f} {s}" for t, s in out["transitions"]))
    for s in out["serves"]:
        print(f"  served {s['person']}: hand up {s['t_hand_up']:.2f} s, follow {s['t_follow']:.2f} s, arrive "
              f"{s['t_arrive']:.2f} s at {s['distance_at_serve_m']:.2f} m, done "
              + ("-" if s["t_done"] is None else f"{s['t_done']:.2f} s")
              + f"; swing {s['swing_deg_at_arrive']:.2f} -> "
              + ("-" if s["swing_deg_at_done"] is None else f"{s['swing_deg_at_done']:.3f}")
              + f" deg, s_min {s['s_min']:+.4f} N")
    print(f"  s_min {out['s_min']:+.4f} N over the demo, path {out['path_length_m']:.2f} m, final state "
          f"{out['final_state']}")
    if anim is not None:
        print(f"  animation {out['animation']}, camera still {out['camera_still']}")
    return 0

