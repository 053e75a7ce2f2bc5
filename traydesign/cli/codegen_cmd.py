"""``traydesign codegen``: the controller's 25 Hz step as a dependency-free C library, verified."""

from __future__ import annotations

from .. import limits
from .common import add_system_args, count_arg, float_arg, load_system, note, path_arg, positive_float, print_json


def register(sub) -> None:
    p = sub.add_parser(
        "codegen", help="generate, build and verify the controller as a C library",
        description="Generate the controller's base-loop step with CasADi's code generator, write a "
                    "folder with the C sources, a documented API header, Makefile, CMakeLists.txt, "
                    "controller.json and an example that replays a recorded log; build it with make and "
                    "verify the compiled step against the Python evaluation.")
    p.add_argument("--controller", default="lqr",
                   help="controller to generate: lqr, lqr-noint, mpc (the controllers study's MPC, solved "
                        "by daqp, which is bundled and linked statically), a scoreboard candidate with a move "
                        "and a stabilizer, its move planned for --distance: fastest+mpc (the robust non-sliding plan "
                        "of traydesign.planner, then the MPC), fastest-cal+mpc (the same on the configuration's rope "
                        "length: give the length a calibration at rest measured), ruckig-zv+mpc, ruckig-zv+lqr, ruckig-zvd+lqr, "
                        "mintime+lqr, mintime+mpc (the re-planning ones as their first plan), or a module "
                        "traydesign.controllers.NAME with codegen_law (default lqr)")
    p.add_argument("--distance", type=positive_float("distance", maximum=1e4), default=None, metavar="M",
                   help="planned controllers only: the move the plan is made for, m (default 1)")
    add_system_args(p)
    p.add_argument("--out", type=path_arg("out"), default=None, metavar="DIR",
                   help="output folder (default codegen/<controller>): new, empty or an earlier codegen folder (one "
                        "with its controller.json and traydesign_ctrl.h), which is replaced as a whole once the "
                        "build is verified (files you added to it are removed; a failure leaves it as it was); "
                        "any other non-empty folder is refused unless --force")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty folder that is not a codegen output: its other files are kept, files "
                        "of the same names replaced, and the folder is marked so that no later run replaces it")
    p.add_argument("--period", type=float_arg("period", limits.PERIOD_MIN.value, inclusive=True, maximum=1.0),
                   default=0.04, help=f"nominal base period, s (default 0.04 = 25 Hz; at least "
                                      f"{limits.PERIOD_MIN.text()}, at most 1/{limits.PERIODS_PER_SWING.value:g} of "
                                      "the swing period)")
    p.add_argument("--a-max", type=positive_float("a-max", maximum=limits.ACCEL), default=1.0,
                   help="acceleration limit, m/s^2 (default 1)")
    p.add_argument("--v-max", type=positive_float("v-max", maximum=100.0), default=1.0,
                   help="velocity limit, m/s (default 1)")
    p.add_argument("--tau", type=float_arg("tau", 0.0, inclusive=True, maximum=10.0), default=None,
                   help="velocity smoothing time constant of the ema (pivot; tray with --estimator ema), s "
                        "(default 0.02; 0 = raw finite difference)")
    p.add_argument("--estimator", choices=("ema", "holt", "kalman"), default=None,
                   help="tray estimator: ema (finite difference smoothed with --tau), holt (level + trend, "
                        "--alpha, --beta; the level is the tray position) or kalman (steady-state Kalman filter of "
                        "the linearized swing with the commanded pivot acceleration, the estimator rule's for the "
                        "system at --period). Default: for mpc the controllers study's hardware estimator "
                        "(scoreboard.hardware_estimator()), else ema")
    p.add_argument("--noise-std", type=positive_float("noise-std", maximum=limits.NOISE_STD), default=None, metavar="M",
                   help="tray-position noise (m, each axis) the default mpc estimator or --estimator kalman is "
                        "designed for, and an mpc's near-rest schedule (default 0.001, the scoreboard's "
                        "hardware loop; for a noise known only to lie in a band, its top, as the robustness "
                        "study's loops)")
    p.add_argument("--alpha", type=float_arg("alpha", 0.0, maximum=1.0), default=None,
                   help="holt: level weight per sample, in (0, 1]")
    p.add_argument("--beta", type=float_arg("beta", 0.0, maximum=1.0), default=None,
                   help="holt: trend weight per sample, in (0, 1]")
    p.add_argument("--pivot-velocity", choices=("measured", "command"), default="measured",
                   help="pivot velocity in the state: finite difference of the measured pivot (default) "
                        "or the last velocity command")
    p.add_argument("--horizon", type=positive_float("horizon", maximum=1e4), default=None, metavar="S",
                   help=f"MPC prediction horizon, s (mpc only; default that of the controllers study, 2 s; at most "
                        f"{limits.MPC_STEPS.text()})")
    p.add_argument("--state-steps", choices=("all", "blocks"), default=None,
                   help="MPC only: soft speed/friction constraints at every prediction step or only at the input "
                        "blocks' ends (default, as the controllers study: about half the QP rows)")
    p.add_argument("--iter-budget", type=count_arg("iter_budget", limits.QP_ITERATIONS), default=None, metavar="N",
                   help="MPC only: daqp iterations per step (default 40, as the controllers study; at most "
                        f"{limits.QP_ITERATIONS.text()}, daqp's own limit): a solve that needs more continues at the "
                        "next step, the LQR fallback commanding meanwhile")
    p.add_argument("--tray-rest", type=_offset_pair, default=None, metavar="DX,DY",
                   help="the tray centre's horizontal offset from the pivot when it hangs at rest, m, world x,y "
                        "(calibrated; an object off the centre tilts the tray): the step takes it as the rest "
                        "(default 0,0; write --tray-rest=-0.03,0 for a negative first value)")
    p.add_argument("--verify", type=count_arg("verify", limits.VERIFY), default=10_000, metavar="N",
                   help=f"random valid inputs on which compiled and Python must agree (default 10000, at most "
                        f"{limits.VERIFY.text()})")
    p.add_argument("--no-bench", action="store_true", help="skip the timing")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _offset_pair(text: str) -> tuple[float, float]:
    """argparse type: ``DX,DY`` (m), two finite numbers within the step's rest-offset bound."""
    import argparse

    from ..codegen.step import REST_OFFSET_MAX
    from ..controllers.measurement import rest_offset

    try:
        return rest_offset("tray_rest", [float(v) for v in text.split(",")], REST_OFFSET_MAX)
    except ValueError:
        raise argparse.ArgumentTypeError(f"tray_rest must be DX,DY in m within {REST_OFFSET_MAX:g} m, "
                                         f"got {text!r}") from None


def run(args) -> int:
    from ..codegen import codegen
    from ..codegen.step import PLANNED, default_law_options, default_options, designs_noise

    system = load_system(args)
    if args.estimator == "holt" and (args.alpha is None or args.beta is None):
        raise ValueError("alpha: --estimator holt needs --alpha and --beta")
    if args.estimator != "holt" and (args.alpha is not None or args.beta is not None):
        raise ValueError("alpha: --alpha/--beta need --estimator holt")
    if args.noise_std is not None and not designs_noise(args.controller, args.estimator):
        raise ValueError("noise-std: only for the estimator an mpc gets by default or for --estimator kalman")
    extra = {"tau": args.tau} if args.tau is not None else {}
    if args.tray_rest is not None:
        extra["tray_rest_xy"] = args.tray_rest
    if args.estimator is not None:
        extra.update(estimator=args.estimator, estimator_source="--estimator (command line)")
    if args.estimator == "holt":
        extra.update(alpha=args.alpha, beta=args.beta)
    options = default_options(args.controller, system, noise_std=args.noise_std, period=args.period,
                              a_max=args.a_max, v_max=args.v_max, pivot_velocity=args.pivot_velocity, **extra)
    # an mpc runs the scoreboard's near-rest schedule for its estimator and noise
    law_options = default_law_options(args.controller, system, options, args.noise_std)
    for flag, key in (("horizon", "horizon"), ("state-steps", "state_steps"), ("iter-budget", "iter_budget")):
        if getattr(args, key) is not None:
            if PLANNED.get(args.controller, args.controller) != "mpc":
                raise ValueError(f"{flag}: only for an MPC controller (mpc, or a candidate +mpc), not "
                                 f"{args.controller!r}")
            law_options[key] = getattr(args, key)
    if args.distance is not None:
        law_options["distance"] = args.distance
    out = args.out or f"codegen/{args.controller}"
    res = codegen(args.controller, system, out, options, n_verify=args.verify, bench=not args.no_bench,
                  force=args.force, progress=lambda text: note(f"codegen: {text} ..."), **law_options)
    if args.json:
        print_json(res)
    else:
        rc, lg = res["random_cases"], res["log"]
        print(f"{res['controller']} controller for {system.name}: {len(res['files'])} files in {res['out']}")
        print(f"  library            {res['library']} (and libtraydesign_ctrl.a; API traydesign_ctrl.h)")
        held = rc.get("calls_per_input", 1)
        inputs = (f"{rc['n']} random inputs" if held == 1 else
                  f"{rc['n']} random inputs ({rc['distinct_inputs']} distinct, {held} calls each)")
        print(f"  verified           max |C - Python| = {res['verified_max_abs_err']:.3g} on {inputs} "
              f"and a {lg['rows']}-step log ({'ok' if res['verified'] else 'FAILED'}, "
              f"tolerance {res['tolerance']:g})")
        if res["ns_per_call_c"] is not None:
            # one unit for every time of the line; the slowest input is compared with the mean of the
            # same measurement (each input timed alone, its fastest of 3 passes), not with the loop mean
            b = res["bench_c"]
            per_input = (f"; each input alone (best of 3 passes): mean {b['ns_per_call_best_of_3'] / 1e3:.3g} us, "
                         f"slowest {b['ns_worst_input'] / 1e3:.3g} us"
                         if b.get("ns_worst_input") is not None and b.get("ns_per_call_best_of_3") is not None else "")
            print(f"  step time          C {res['ns_per_call_c'] / 1e3:.3g} us/call (loop mean){per_input}; "
                  f"ctypes binding {res['ns_per_call_python_binding'] / 1e3:.3g} us/call")
        est = res.get("estimator") or {}
        if est.get("kind") == "holt":
            est_text = f"alpha {est['alpha']:g}, beta {est['beta']:g}, level as position"
        elif est.get("kind") == "kalman":
            est_text = (f"steady-state, omega {est['omega']:.4g} rad/s, q {est['q']:.3g} m^2/s^3, designed for "
                        f"{1e3 * est['sigma']:g} mm noise at {est['period']:g} s, gain "
                        f"({', '.join(f'{k:.4g}' for k in est['gain'])})"
                        + (f", measurement {est['latency']} periods late" if est["latency"] else ""))
        else:
            est_text = f"tau {est.get('tau_s', 0):g} s"
        print(f"  tray estimator     {est.get('kind')} ({est_text})")
        plan = res.get("plan")
        if plan:
            print(f"  planned move       {plan['distance_m']:g} m in {plan['n_periods']} periods "
                  f"({plan['duration_s']:.2f} s), then the law; init with a target that far away "
                  f"(+-{100 * plan['distance_tolerance_m']:g} cm)")
        print(f"  heap allocation    {res['heap_allocation']}")
        sol = res.get("solver")
        if sol:
            ar = sol["arena"] or {}
            print(f"  QP solver          {sol['name']}, {sol['linking']}; arena {ar.get('peak_bytes')} of "
                  f"{ar.get('bytes')} bytes used, {ar.get('heap_fallbacks')} heap fallbacks; QP_FAILED "
                  f"{sol['qp_failed_random']} random / {sol['qp_failed_log']} log steps")
        print(f"  replay             make -C {res['out']} check")
    return 0 if res["verified"] else 1
