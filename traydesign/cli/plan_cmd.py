"""``traydesign plan fastest``: the fastest rest-to-rest move that never lets the object slide.

Minimum-time pivot move over a distance on the full tray + object model with every contact
force and rope tension as decision variables and the friction cone with a required margin at
every evaluation point (CasADi + IPOPT), then re-simulated on the full simulator at dt = 0.01 s;
accepted only if s* >= 0 at every step and the tray ends at rest relative to the pivot.
"""

from __future__ import annotations

import math
import sys

from .common import add_system_args, add_tray_arg, float_arg, load_system, out_file, positive_float, print_json


def register(sub) -> None:
    p = sub.add_parser("plan", help="plan moves by optimal control (fastest: friction-constrained minimum time)",
                       description=__doc__.split("\n\n")[1].replace("\n", " ").replace("``", ""))
    psub = p.add_subparsers(dest="planner", required=True, metavar="PLANNER")
    f = psub.add_parser("fastest", help="minimum-time non-sliding rest-to-rest move",
                        description=__doc__.split("\n\n")[1].replace("\n", " ").replace("``", ""))
    add_system_args(f)
    add_tray_arg(f)
    f.add_argument("--distance", type=positive_float("distance"), default=1.0, metavar="D",
                   help="move length, m (default 1; at most 20)")
    f.add_argument("--direction", type=float_arg("direction"), default=0.0, metavar="DEG",
                   help="horizontal direction of the move, degrees from world x (default 0)")
    f.add_argument("--a-max", type=positive_float("a-max"), default=1.0, metavar="A",
                   help="pivot acceleration bound, m/s^2 (default 1)")
    f.add_argument("--jerk-max", type=positive_float("jerk-max"), default=None, metavar="J",
                   help="bound on the input's change per interval over the interval, m/s^3 (default none)")
    f.add_argument("--v-max", type=positive_float("v-max"), default=None, metavar="V",
                   help="pivot speed bound, m/s (default none)")
    f.add_argument("--margin", type=float_arg("margin", 0.0, inclusive=True), default=None, metavar="S",
                   help="required friction margin of every contact, N (default 0.005)")
    f.add_argument("--robust-offset", type=float_arg("robust-offset", 0.0, inclusive=True), default=0.0,
                   metavar="R", help="plan for the object displaced by R m in 4 directions too (default 0)")
    f.add_argument("--robust-directions", type=int, choices=(2, 4, 8), default=4,
                   help="offset models around the nominal one: 4 (default) or 8 directions, or 2 (along body x)")
    f.add_argument("--intervals", type=int, default=None, metavar="N",
                   help="shooting intervals of the free-time solves (default about 20 per second of the move, 12 for a robust "
                        "plan with --period, where they only estimate the grid's size; 8..400, made even)")
    f.add_argument("--period", type=positive_float("period"), default=None, metavar="S",
                   help="put the plan on a control grid of this interval, s (e.g. 0.04 for 25 Hz; at most 1 s and 400 intervals)")
    f.add_argument("--budget", type=positive_float("budget"), default=None, metavar="S",
                   help="CPU seconds all the solves may take together (default: no limit); a plan cut off by it is "
                        "reported not established (exit 1), never infeasible")
    f.add_argument("--from-state", default=None, metavar="FILE",
                   help="plan from the tray's measured state instead of its hanging rest: a JSON file "
                        '{"tilt_rotvec_rad": [x, y, z], "omega_body_radps": [x, y, z]} (the turn from the hanging rest, '
                        "world frame, and the angular velocity, tray frame; the pivot at rest)")
    f.add_argument("--start-tilt", type=float_arg("start-tilt", -60.0, True, 60.0), default=None,
                   metavar="DEG", help="plan from the tray at rest tilted DEG degrees from its hanging rest about the "
                                       "horizontal axis across the move (positive: its centre of mass behind the pivot)")
    f.add_argument("--save", default=None, metavar="FILE", help="write the plan (input sequence and metadata) as JSON")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.set_defaults(func=run)


#: the planner's argument names as this command's options, so every error names the option
OPTION_NAMES = {"a_max": "a-max", "j_max": "jerk-max", "v_max": "v-max", "robust_offset": "robust-offset",
                "directions": "robust-directions", "n": "intervals", "budget_s": "budget"}
PROG = "traydesign plan fastest"


def _option_error(exc: ValueError, names: dict[str, str] = OPTION_NAMES) -> str:
    """The planner's one-line error with its leading argument name spelled as the option."""
    text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    head, sep, rest = text.partition(" ")
    key = head.rstrip(":")
    return names[key] + head[len(key):] + sep + rest if key in names else text


def run(args) -> int:
    # a start's errors name the option that gave it (a state file's name its file themselves)
    start = {} if getattr(args, "start_tilt", None) is None else \
        {k: "start-tilt" for k in ("start", "tilt_rotvec", "omega_body")}
    if getattr(args, "from_state", None) is not None:
        start = {"start": "from-state"}
    try:
        return _run(args)
    except ValueError as exc:
        print(f"{PROG}: error: {_option_error(exc, OPTION_NAMES | start)}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from ..planner import DEFAULT_MARGIN, REST, PlanRequest, TrayKind, TrayStart, load_start, plan
    from ..planner.request import MAX_NODES

    save = None if args.save is None else out_file("save", args.save)  # refused before any work
    if args.intervals is not None and not 8 <= args.intervals <= MAX_NODES:
        raise ValueError(f"intervals must be in [8, {MAX_NODES}], got {args.intervals}")
    if args.intervals is not None and args.period is not None:
        raise ValueError("intervals: not with --period (the control grid sets the number of intervals: "
                         "the move's duration over the period)")
    if args.from_state is not None and args.start_tilt is not None:
        raise ValueError("start-tilt: not with --from-state (the state file says how the tray starts)")
    rad = math.radians(args.direction)
    start = REST
    if args.from_state is not None:
        start = load_start(args.from_state)
    elif args.start_tilt:
        start = TrayStart((-math.sin(rad) * math.radians(args.start_tilt), math.cos(rad) * math.radians(args.start_tilt),
                           0.0))
    system = load_system(args, tray=args.tray)
    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    request = PlanRequest(system, args.distance, TrayKind(args.tray), (math.cos(rad), math.sin(rad)), args.a_max,
                          args.jerk_max, args.v_max, margin, args.robust_offset, args.robust_directions,
                          args.intervals, args.period, budget_s=args.budget, start=start)
    answer = plan(request)
    saved = save is not None and answer.status in ("optimal", "rejected")
    if saved:
        answer.save(save)
    out = answer.summary()
    out["saved"] = args.save if saved else None
    if args.json:
        print_json(out)
    else:
        print(_human(out))
    return 0 if answer.accepted else 1


def _start_text(start: dict) -> str:
    """``, from the tray tilted 10.0 deg from its rest`` (and its turning rate), or nothing at rest."""
    tilt = math.degrees(math.hypot(*start["tilt_rotvec_rad"]))
    rate = math.hypot(*start["omega_body_radps"])
    if tilt == 0 and rate == 0:
        return ""
    return f", from the tray tilted {tilt:.1f} deg from its rest" + (f", turning at {rate:.3g} rad/s" if rate else "")


def _human(o: dict) -> str:
    head = (f"{o['system']} / {o['tray']} tray, {o['distance_m']:g} m, a_max {o['a_max']:g} m/s^2"
            + (f", j_max {o['j_max']:g} m/s^3" if o["j_max"] else "") + (f", v_max {o['v_max']:g} m/s" if o["v_max"] else "")
            + f", margin {o['margin_N']:g} N" + (f", robust to {len(o['robust_offsets_m']) - 1} offsets of "
                                                  f"{max(abs(c) for r in o['robust_offsets_m'] for c in r):g} m"
                                                  if len(o["robust_offsets_m"]) > 1 else "")
            + _start_text(o["start"]))
    if o["t_min_s"] is None:
        return f"{head}\n  no plan: {o['status']} ({o['message']}; {o['solve_s']:.1f} s)"
    lines = [head, f"  t_min = {o['t_min_s']:.4f} s ({o['intervals']} intervals of {o['interval_s'] * 1e3:.1f} ms), "
                   f"peak |a| {o['peak_accel']:.3f} m/s^2, solved in {o['solve_s']:.1f} s ({o['iterations']} iterations)",
             f"  s_min planned {o['s_min_planned']:+.4f} N, simulated {o['s_min_simulated']:+.4f} N (dt = 0.01 s); "
             f"swing at arrival {o['swing_deg_at_arrival']:.3f} deg, tray speed after arrival "
             f"{o['rest_speed_mps'] * 1e3:.2f} mm/s",
             f"  status {o['status']}" + ("" if o["accepted"] else f": {o['message']}")]
    if o.get("saved"):
        lines.append(f"  saved to {o['saved']}")
    return "\n".join(lines)
