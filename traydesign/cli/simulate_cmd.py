"""``traydesign simulate``: one run of the paper's experiment with the friction margin per step.

Defaults are the paper's nominal experiment (Sec. VI-A/B): preset ``paper``, a trapezoidal move
along +x with a = 1 m/s^2 (2 s accelerate, 2 s cruise, 2 s brake), 2 s wait, then 8 s of the
integral LQR; 16 s at dt = 10 ms on the hanging tray.  ``--pump`` runs the failure case of
Sec. VI-C instead (a = 0.5 m/s^2 for 2 s, then eq. (11) with the same magnitude).
``--conventions paper-code`` samples the inputs as the authors' simulation script does.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from .. import limits
from .common import add_system_args, add_tray_arg, float_arg, load_system, out_file, path_arg, positive_float, print_json

STABILIZE_HELP = "none, lqr (integral LQR, default for a hanging tray) or lqr-noint; a static tray defaults to none"
CONVENTIONS_HELP = ("how the inputs are sampled in time: exact (default) or paper-code (the authors' simulation "
                    "script: closed profile phases, stabilizer from t_stab + dt, error from the planned end, "
                    "delta scaled by l, integral before the input); or single choices joined by '+': "
                    "closed-phases, strict-switch, planned-target, unnormalized-swing, integral-first")


def conventions_arg(text: str) -> str:
    """``--conventions``: the name of a setting of :class:`traydesign.conventions.Conventions`,
    checked when the command line is read (argparse error naming the choices)."""
    from ..conventions import Conventions

    try:
        return Conventions.parse(text).name
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: options of the paper's experiment that a replayed plan has no use for (attribute, option)
NOT_FOR_PLAN = (("pump", "--pump"), ("point_mass", "--point-mass"), ("accel", "--accel"),
                ("conventions", "--conventions"), ("from_sample", "--from-sample"), ("sample", "--sample"),
                ("candidate", "--candidate"))


def register(sub) -> None:
    p = sub.add_parser("simulate", help="simulate the tray, solving the friction-margin problem at every step",
                       description=__doc__.split("\n\n")[1].replace("\n", " ").replace("``", ""))
    add_system_args(p)
    add_tray_arg(p)
    p.set_defaults(tray=None)  # given or not: a plan's own tray unless --tray names one
    p.add_argument("--point-mass", action="store_true",
                   help="the paper's limiting case: tray and object as point masses at the tray's top centre")
    p.add_argument("--accel", type=float_arg("accel", 0.0, inclusive=True, maximum=limits.ACCEL), default=None,
                   metavar="A", help=f"profile acceleration a, m/s^2 (default 1, or 0.5 with --pump; at most "
                                     f"{limits.ACCEL.text()})")
    p.add_argument("--height", type=positive_float("height"), default=None, metavar="H", help="object height, m")
    p.add_argument("--length", type=positive_float("length"), default=None, metavar="L", help="pendulum length, m")
    p.add_argument("--mu", type=float_arg("mu"), default=None, help="object-tray friction coefficient")
    p.add_argument("--offset-x", type=float_arg("offset-x"), default=None, metavar="X",
                   help="object offset from the tray centre along body x, m")
    p.add_argument("--offset-y", type=float_arg("offset-y"), default=None, metavar="Y",
                   help="object offset from the tray centre along body y, m")
    p.add_argument("--stabilize", default=None, metavar="NAME", help=STABILIZE_HELP)
    p.add_argument("--pump", action="store_true",
                   help="Sec. VI-C failure case: a for 2 s, then the energy-pumping law eq. (11)")
    p.add_argument("--stop-on-violation", action="store_true", help="stop at the first step with s* < 0")
    p.add_argument("--duration", type=positive_float("duration"), default=None, metavar="S",
                   help=f"simulated time, s (default 16; with --plan the plan's duration + 4; at most "
                        f"{limits.SIM_STEPS.text()} of dt)")
    p.add_argument("--plan", default=None, metavar="FILE",
                   help="replay a plan of 'traydesign plan fastest --save' open loop (input averaged over each "
                        "step), then --stabilize from its end (default none); its system unless --preset/--config, "
                        "its tray unless --tray; not with --pump, --point-mass, --accel, --conventions")
    p.add_argument("--dt", type=positive_float("dt"), default=0.01, metavar="S",
                   help=f"time step, s (default 0.01; must divide 2 s and be at most 1/"
                        f"{limits.STEPS_PER_SWING.value:g} of the swing period)")
    p.add_argument("--solver", default="clarabel", metavar="NAME",
                   help="contact solver: clarabel (fast path, default) or cvxpy (reference)")
    p.add_argument("--conventions", type=conventions_arg, default=None, metavar="NAME",
                   help=CONVENTIONS_HELP + "; not with --plan")
    p.add_argument("--engine", choices=("traydesign", "mujoco"), default="traydesign",
                   help="traydesign (rigid object, friction margin s* per step; default) or mujoco (the object "
                        "free to slide on MuJoCo contacts: object slip and tray swing; dt a multiple of its "
                        "slip-converged step, which 'validate mujoco' checks); either replays a --plan")
    p.add_argument("--save", type=path_arg("save"), default=None, metavar="FILE",
                   help="write the result (npz with JSON metadata)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    g = p.add_argument_group("re-run one sample of a robustness study (the other options are ignored)")
    g.add_argument("--from-sample", type=path_arg("from-sample"), default=None, metavar="SUMMARY",
                   help="a robustness study's summary.json (or its config.json)")
    g.add_argument("--sample", type=int, default=None, metavar="I", help="the sample's index")
    g.add_argument("--candidate", default=None, metavar="NAME", help="only this candidate (default: all of the study)")
    p.set_defaults(func=run)


def _system(args, base=None):
    """The system of ``--preset``/``--config`` (or ``base``) with the command line's overrides."""
    system = load_system(args, tray=args.tray) if base is None else base
    changes = {k: v for k, v in (("height", args.height), ("length", args.length), ("mu", args.mu),
                                 ("offset_x", args.offset_x), ("offset_y", args.offset_y)) if v is not None}
    return system.with_(**changes) if changes else system


def progress_bar(n_hint: int):
    """A tqdm bar on a terminal (stderr) only; returns (callback, close)."""
    if not sys.stderr.isatty():
        return None, lambda: None
    from tqdm import tqdm

    bar = tqdm(total=n_hint, desc="simulate", unit="step", leave=False, file=sys.stderr)
    every = max(1, n_hint // 200)

    def cb(k: int, n: int) -> None:
        if k % every == 0 or k == n:
            bar.update(k - bar.n)

    return cb, bar.close


def run(args) -> int:
    from ..controllers import make_stabilizer, paper_schedule, pump_schedule
    from ..conventions import Conventions
    from ..engine import run as run_engine
    from ..sim import check_dt_resolves_swing

    if args.plan is not None:
        return run_plan(args)
    if args.from_sample is not None or args.sample is not None:
        return _from_sample(args)
    args.tray = args.tray or "hanging"
    args.duration = 16.0 if args.duration is None else args.duration
    if args.point_mass and args.tray == "static":
        raise ValueError("point-mass: the point-mass limit is a hanging-tray mode (drop --tray static)")
    if args.pump and args.stabilize is not None:
        raise ValueError("stabilize: --pump runs eq. (11) after the push, with no stabilizer")
    if args.save is not None:
        out_file("save", args.save)
    n = limits.steps("duration", args.duration, args.dt)
    if args.dt > args.duration:
        raise ValueError(f"dt must not exceed duration ({args.dt:g} > {args.duration:g} s)")
    conv = Conventions.parse(args.conventions or "exact")
    system = _system(args)
    mode = "point-mass" if args.point_mass else args.tray
    accel = args.accel if args.accel is not None else (0.5 if args.pump else 1.0)
    steps_per_phase = 2.0 / args.dt  # every phase of both experiments lasts 2 s
    if abs(steps_per_phase - round(steps_per_phase)) > 1e-6:
        raise ValueError(f"dt must divide the profile's 2 s phases (a sampled profile would not end at rest), "
                         f"got {args.dt}")
    if args.engine == "mujoco":
        _check_mujoco_options(args, mode)
    # built first: it refuses a mode the system does not fit before anything runs
    plant = _plant(args, system, mode)
    check_dt_resolves_swing(system, mode, args.dt)
    if args.pump:
        controller = pump_schedule(accel=accel, t_push=2.0, conventions=conv)
        target, t_stab, stabilize = None, None, None
    else:
        stabilize = args.stabilize or ("none" if args.tray == "static" else "lqr")
        make_stabilizer(stabilize, system)  # validates the name before anything runs
        controller, target, t_stab = paper_schedule(system, accel, stabilize, conventions=conv, dt=args.dt)
    meta = {"experiment": "pump" if args.pump else "trapezoid", "accel": accel, "stabilize": stabilize,
            "t_stabilize": t_stab, "conventions": conv.name}
    res = _with_progress(args, n, lambda cb: run_engine(plant, controller, args.duration, args.dt, target_world=target,
                                                          stop_on_violation=args.stop_on_violation, progress=cb,
                                                          meta=meta))
    rigid = res.s_star is not None  # the rigid engine: the friction margin and its solver
    out = {"engine": res.meta["engine"], **res.summary()}
    # the settling of the swing after the stabilizer's switch-on (a rigid tray has no swing)
    settle = res.settling_time(t_stab) if (t_stab is not None and mode != "static") else None
    out.update({"system": system.name, "mode": mode, **({"solver": args.solver} if rigid else {}), "accel": accel,
                "stabilize": stabilize, "t_stabilize": t_stab, "settling_time": settle,
                "duration": args.duration, "dt": args.dt, "mu": system.mu,
                **({"solver_errors": res.meta["solver_errors"], "conventions": conv.name} if rigid else {}),
                "saved": args.save})
    if args.json:
        print_json(out)
    elif rigid:
        print(_human(out, res))
    else:
        print("\n".join([f"{out['system']} / {mode} tray, a = {accel:g} m/s^2, {_what(out)}: {out['steps']} steps "
                         f"of {args.dt:g} s in {out['wall_s']:.2f} s (mujoco)"] + _mujoco_lines(out, system)))
    if rigid and not res.margin_established:  # a failed solve may hide a violation: the run did not answer
        print(f"traydesign simulate: error: the friction margin is not established: {out['solver_errors']} of "
              f"{out['steps']} contact solves failed (first: {res.meta['first_solver_error']})", file=sys.stderr)
        return 1
    return 0


def _plant(args, system, mode):
    """The plant of ``--engine`` for ``system`` in ``mode``."""
    if args.engine == "mujoco":
        from ..sim_mujoco import MujocoPlant

        return MujocoPlant(system, mode)
    from ..sim import Plant

    return Plant(system, mode, args.solver)


def _with_progress(args, n: int, go):
    """``go(progress)`` (one run of ``n`` steps) with a progress bar on a terminal; the result
    saved to ``--save``."""
    cb, close = progress_bar(n)
    try:
        res = go(cb)
    finally:
        close()
    if args.save:
        res.save(args.save)
    return res


def _check_mujoco_options(args, mode: str) -> None:
    """The options that only the traydesign engine has, refused on the MuJoCo engine."""
    if mode == "point-mass":
        raise ValueError("engine: the MuJoCo engine has no point-mass mode (drop --point-mass)")
    if args.stop_on_violation:
        raise ValueError("stop-on-violation: belongs to the traydesign engine (the friction margin), not --engine mujoco")
    if args.solver != "clarabel":
        raise ValueError("solver: the contact solver belongs to the traydesign engine, not --engine mujoco")


def _mujoco_lines(out: dict, system) -> list[str]:
    """The MuJoCo run's slip, swing, final error and settling as lines of text."""
    lines = [f"  object slip max {out['object_slip_max_m'] * 1e3:.3f} mm, yaw max "
             f"{math.degrees(out['object_yaw_max_rad']):.3f} deg (mu = {system.mu:g})",
             f"  tray swing max {out['swing_deg_max']:.2f} deg"]
    if out["pivot_error_final"] is not None:
        lines.append(f"  final pivot error {out['pivot_error_final'] * 1e3:.2f} mm, "
                     f"final tray speed {out['tray_speed_final'] * 1e3:.2f} mm/s")
    if out.get("settling_time") is not None:
        lines.append(f"  tray settled (speed relative to the pivot < 1 cm/s) from t = {out['settling_time']:.2f} s")
    if out["saved"]:
        lines.append(f"  saved to {out['saved']}")
    return lines


def _what(out: dict) -> str:
    return ("eq. (11) energy pumping after a 2 s push" if out["stabilize"] is None else
            "trapezoid" + (f", {out['stabilize']} from t = {out['t_stabilize']:g} s"
                           if out["stabilize"] != "none" else ", no stabilizer"))


def _human(out: dict, res) -> str:
    what = _what(out)
    lines = [f"{out['system']} / {out['mode']} tray, a = {out['accel']:g} m/s^2, {what}: "
             f"{out['steps']} steps of {out['dt']:g} s in {out['wall_s']:.2f} s ({out['solver']})"]
    tf = out["t_fail"]
    margin = f"friction margin s_min = {out['s_min']:+.6f} N (mu = {out['mu']:g}): "
    if not out["margin_established"]:
        verdict = (f"NOT ESTABLISHED, {out['solver_errors']} of {out['steps']} contact solves failed"
                   + ("" if tf is None else f"; first violation at t = {tf:.2f} s"))
    else:
        verdict = "feasible throughout" if tf is None else f"first violation at t = {tf:.2f} s"
    lines.append("  " + margin + verdict)
    if out["s_min"] == -math.inf:
        lines.append("  s_min = -inf: at some step no contact forces exist: the ropes can only pull and no tensions "
                     "give the demanded motion (the ropes go slack, the tray is thrown and the object lifts off)")
    if out["pivot_error_final"] is not None:
        lines.append(f"  final pivot error {out['pivot_error_final'] * 1e3:.2f} mm, "
                     f"final tray speed {out['tray_speed_final'] * 1e3:.2f} mm/s")
    else:
        lines.append(f"  final tray speed {out['tray_speed_final'] * 1e3:.2f} mm/s")
    if out["settling_time"] is not None:
        lines.append(f"  tray settled (speed relative to the pivot < 1 cm/s) from t = {out['settling_time']:.2f} s")
    if out["conventions"] != "exact":
        lines.append(f"  inputs sampled with the {out['conventions']} conventions (see traydesign.conventions)")
    if out["solver_errors"]:
        lines.append(f"  {out['solver_errors']} solver errors; first: {res.meta['first_solver_error']}")
    if out["saved"]:
        lines.append(f"  saved to {out['saved']}")
    return "\n".join(lines)


def _from_sample(args) -> int:
    """One sample of a robustness study alone: the same numbers as in its summary."""
    from ..studies import robustness

    if args.from_sample is None or args.sample is None:
        raise ValueError("from-sample: give both --from-sample SUMMARY and --sample I")
    from ..params import parse_json, read_text_file

    cfg = parse_json(read_text_file("from-sample", args.from_sample, max_bytes=256 << 20),
                     f"from-sample: {args.from_sample}")
    cfg = cfg.get("config", cfg) if isinstance(cfg, dict) else cfg
    if not isinstance(cfg, dict) or not set(robustness.config(True)) <= set(cfg):
        raise ValueError(f"from-sample: {args.from_sample} is not a robustness summary or config")
    out = robustness.rerun(cfg, args.sample, None if args.candidate is None else [args.candidate])
    if args.json:
        print_json(out)
        return 0
    print(f"robustness sample {out['index']} (seed {out['seed']}): {robustness.format_params(out['params'])}")
    width = max([14, *map(len, out["results"])])
    for c, m in out["results"].items():
        if "no_plan" in m:
            print(f"  {c:{width}s} no plan ({m['no_plan']}), fails")
            continue
        tt = "never settled" if m["task_time"] is None else f"task time {m['task_time']:.2f} s"
        smin = "no contact solve" if m["s_min"] is None else f"s_min {m['s_min']:+.6f} N"
        print(f"  {c:{width}s} {smin}, {tt}, final error {1e3 * m['final_pivot_error']:.2f} mm, "
              f"{'passes' if m['passes'] else 'fails'}")


def _check_plan_options(args) -> None:
    """Refuse the first option given that a replayed plan does not use (named, exit 2)."""
    for attr, opt in NOT_FOR_PLAN:
        if getattr(args, attr) not in (None, False):
            raise ValueError(f"{opt.lstrip('-')}: does not apply to a replayed plan (--plan plays the saved "
                             "input, then --stabilize)")


def run_plan(args) -> int:
    """``--plan FILE``: the saved plan open loop on either engine, then the stabilizer."""
    import numpy as np

    from ..controllers import make_stabilizer
    from ..planner import load_plan, replay

    _check_plan_options(args)
    if args.engine == "mujoco":
        _check_mujoco_options(args, "hanging")
    if args.save is not None:
        out_file("save", args.save)
    plan = load_plan(args.plan)
    tray = args.tray or plan.tray
    system = _system(args, load_system(args, tray=tray) if (args.preset or args.config) else plan.system)
    stabilize = args.stabilize or "none"
    target = np.array([plan.distance * plan.direction[0], plan.distance * plan.direction[1], 0.0])
    stab = None if stabilize == "none" else make_stabilizer(stabilize, system, target_world=target)
    if stab is None:
        make_stabilizer(stabilize, system)  # validates the name
    duration = args.duration if args.duration is not None else plan.T + 4.0
    n = limits.steps("duration", duration, args.dt)
    meta = {"experiment": "plan", "plan": str(args.plan), "stabilize": stabilize}
    plant = _plant(args, system, tray)
    res = _with_progress(args, n, lambda cb: replay(plant, plan.u_world, plan.interval, args.dt, stabilizer=stab,
                                                    duration=duration, start=plan.start, target_world=target,
                                                    stop_on_violation=args.stop_on_violation, progress=cb, meta=meta))
    out = {"engine": res.meta["engine"], **res.summary(), **_plan_fields(args, plan, system, tray, stabilize,
                                                                           duration, res)}
    rigid = res.s_star is not None
    if rigid:
        out.update({"solver": args.solver, "solver_errors": res.meta["solver_errors"]})
    if args.json:
        print_json(out)
        return 0
    head = f"{out['system']} / {tray} tray, plan {args.plan} ({plan.T:.3f} s), then {stabilize}: {out['steps']} " \
           f"steps of {args.dt:g} s in {out['wall_s']:.2f} s"
    offset = f"  object offset {out['offset_m'][0]:+.3f}, {out['offset_m'][1]:+.3f} m"
    if not rigid:
        print("\n".join([f"{head} (mujoco)", f"{offset}; largest tray speed after arrival "
                         f"{1e3 * out['rest_speed_after_arrival']:.2f} mm/s"] + _mujoco_lines(out, system)))
        return 0
    tf = out["t_fail"]
    print(f"{head} ({args.solver})\n{offset}; friction margin s_min = {out['s_min']:+.6f} N: "
          + ("feasible throughout" if tf is None else f"first violation at t = {tf:.2f} s")
          + f"\n  final pivot error {1e3 * out['pivot_error_final']:.2f} mm, largest tray speed after arrival "
          f"{1e3 * out['rest_speed_after_arrival']:.2f} mm/s" + (f"\n  saved to {args.save}" if args.save else ""))
    return 0


def _plan_fields(args, plan, system, tray, stabilize, duration, res) -> dict:
    """What a plan replay reports on either engine (``res`` the engine's SimResult)."""
    return {"system": system.name, "mode": tray, "plan": str(args.plan), "plan_T_s": plan.T,
            "plan_start": plan.start.as_dict(), "stabilize": stabilize,
            "duration": duration, "dt": args.dt, "mu": system.mu,
            "offset_m": [system.obj.offset_x, system.obj.offset_y],
            "rest_speed_after_arrival": res.rest_speed_after(plan.T),
            "settling_time": None if tray == "static" else res.settling_time(plan.T), "saved": args.save}
