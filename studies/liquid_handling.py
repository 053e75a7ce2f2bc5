"""Liquid handling (Sec. VII-A): 200 ml of water in the cup, static vs hanging tray.

The cup preset carries the water (its mass raised by the water's 200 g; the liquid moves with
the cup in the tray simulation, which the paper's container, rigidly fixed to the tray, makes
exact for the cup itself) and :func:`traydesign.sim.simulate` gives the tray's motion on the
25 Hz velocity-controlled base (the LQR 1 s after the base stops on the hanging tray).  The
water is the first slosh mode of :mod:`traydesign.slosh`, driven by the specific force at the
liquid's centre in the tray frame (tray tilt included), in a cup of the preset's inner size
(radius 4 cm, height 8 cm: 39.8 mm of water, 40.2 mm freeboard).  That point stands for the
slosh mass; the standard translational model puts it 11.6 mm lower (``H/2 - (2R/xi)
tanh(xi H / 2R)`` from the centre), which lowers the hanging tray's peak wall rise on the fast
profile from 0.89 to 0.64 mm (a = 2.5 m/s^2: 3.4 to 2.1 mm) and leaves the static tray's (a tray
that only translates) as it is: the liquid centre is the conservative choice here.

Runs: the ``fast`` profile of Sec. VII-A (1 m/s^2 for 1 s, 1 m/s for 2 s, -1 m/s^2 for 1 s), and
a sweep of the profile acceleration ``a`` (accelerate at ``a`` to 1 m/s, cruise 2 s, brake at
``-a``; each ``1/a`` a whole number of 25 Hz periods), both trays, on the ideal base of
``hardware-profiles``; and the fast profile on ``hardware-slip``'s lagging, vibrating base
(:class:`traydesign.controllers.vibration.RealBase`) at ``vibration_sigmas``.  Reported per run:
spilled volume (ml, the module's estimate), the peak free-surface rise at the wall, the
freeboard and the largest slosh angle (where it passes a few tens of degrees the linear mode is
out of its range and the numbers are rough bounds).
"""

from __future__ import annotations

import numpy as np

from traydesign.controllers import make_stabilizer
from traydesign.controllers.base import Schedule, Trapezoid, VelocityCommandLoop
from traydesign.controllers.vibration import BASE_TAU, VIBRATION_BAND, RealBase
from traydesign.parallel import pmap
from traydesign.params import preset
from traydesign.sim import simulate
from traydesign.slosh import Cup, cup_specific_force, simulate_slosh
from traydesign.study import StudyOutput

from ._common import claim, claims_table, format_table

NAME = "liquid-handling"
TITLE = "Sec. VII-A liquid handling: slosh and spill of 200 ml, static vs hanging tray"
WATER_KG_PER_ML = 1e-3


def config(quick: bool = False) -> dict:
    return {"fill_ml": 200.0, "trays": ["static", "hanging"],
            "accels": [1.0] if quick else [0.5, 1.0, 1.25, 2.5, 5.0],
            "v_max": 1.0, "t_cruise": 2.0, "wait": 1.0, "period": 0.04, "a_max": 1.0,
            "duration": 6.0 if quick else 12.0, "dt": 0.01,
            # the fast profile again on hardware-slip's lagging, vibrating base (RMS sigma, m/s^2)
            "vibration_sigmas": [] if quick else [2.0, 4.0], "tau": BASE_TAU, "band": list(VIBRATION_BAND), "seed": 0}


def _system(cfg: dict, tray: str):
    s = preset("cup", tray=tray)
    return s.with_(mass=s.obj.mass + cfg["fill_ml"] * WATER_KG_PER_ML)


def run_liquid(task: dict) -> dict:
    system = _system(task, task["tray"])
    a = task["accel"]
    prof = Trapezoid(a, task["v_max"] / a, task["t_cruise"])
    stab = "lqr" if task["tray"] == "hanging" else "none"
    kw = {"a_max": task["a_max"]} if stab != "none" else {}
    sched = Schedule([(0.0, prof), (prof.duration + task["wait"], make_stabilizer(stab, system, **kw))])
    ctrl = VelocityCommandLoop(sched, period=task["period"])
    if task.get("sigma") is not None:
        ctrl = RealBase(ctrl, task["dt"], task["duration"], task["sigma"], task["tau"], tuple(task["band"]),
                        task["seed"])
    res = simulate(system, ctrl, duration=task["duration"], dt=task["dt"], mode=task["tray"])
    cup = Cup(radius=system.obj.radius, height=system.obj.height, fill_ml=task["fill_ml"])
    p = np.array([system.obj.offset_x, system.obj.offset_y, -system.length + cup.depth / 2])
    f = cup_specific_force(res.t, res.u, res.C, res.omega, p)
    sl = simulate_slosh(cup, res.t, f)
    return {"spilled_ml": sl.spilled_ml, "peak_height_m": sl.peak_height_m, "freeboard_m": cup.freeboard,
            "theta_max_deg": sl.theta_max_deg,
            "t": res.t, "height": sl.height, "freeboard": sl.freeboard}


def _tasks(cfg: dict) -> list[dict]:
    base = {k: cfg[k] for k in ("fill_ml", "v_max", "t_cruise", "wait", "period", "a_max", "duration", "dt", "tau",
                                "band", "seed")}
    return ([{**base, "accel": float(a), "tray": t, "sigma": None} for a in cfg["accels"] for t in cfg["trays"]]
            + [{**base, "accel": 1.0, "tray": t, "sigma": float(sg)} for sg in cfg["vibration_sigmas"]
               for t in cfg["trays"]])


def run(cfg: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    if 1.0 not in [float(a) for a in cfg["accels"]]:
        raise ValueError("accels must include 1.0 (the fast profile)")
    tasks = _tasks(cfg)
    out = pmap(run_liquid, tasks, jobs=jobs, desc=NAME, progress=progress)
    sweep: dict = {}
    vib: dict = {}
    series = {}
    for task, r in zip(tasks, out):
        cell = {k: r[k] for k in ("spilled_ml", "peak_height_m", "freeboard_m", "theta_max_deg")}
        if task["sigma"] is not None:
            vib.setdefault(str(task["sigma"]), {})[task["tray"]] = cell
            continue
        sweep.setdefault(str(task["accel"]), {})[task["tray"]] = cell
        if task["accel"] == 1.0:
            for k in ("t", "height", "freeboard"):
                series[f"fast_{task['tray']}_{k}"] = np.asarray(r[k], dtype=float)
    summary = {"profiles": {"fast": sweep["1.0"]}, "sweep": sweep, "vibration": vib, "fill_ml": cfg["fill_ml"]}
    summary["claims"] = claims(summary)
    return StudyOutput(summary, series)


def claims(summary: dict) -> list[dict]:
    fast, sweep = summary["profiles"]["fast"], summary["sweep"]
    spills = [a for a, v in sweep.items() if v["static"]["spilled_ml"] > 0]
    hang_dry = [a for a in spills if sweep[a]["hanging"]["spilled_ml"] == 0]
    return [
        claim("fast profile: a considerable amount spilled from the cup on the static tray (measured: spilled ml)",
              "considerable", fast["static"]["spilled_ml"], fast["static"]["spilled_ml"] > 0),
        claim("fast profile: no liquid spilled on the hanging tray (measured: spilled ml)", 0.0,
              fast["hanging"]["spilled_ml"], fast["hanging"]["spilled_ml"] == 0),
        claim("the hanging tray spills nothing wherever the static tray spills, over the acceleration sweep "
              "(measured: accelerations where the static tray spills and the hanging one does not / where the "
              "static tray spills, m/s^2)", "all", f"{hang_dry} / {spills}",
              (hang_dry == spills) if spills else None),
    ]


def table(summary: dict) -> str:
    rows = [[a, t, v["spilled_ml"], v["peak_height_m"] * 1e3, v["freeboard_m"] * 1e3, v["theta_max_deg"]]
            for a, trays in summary["sweep"].items() for t, v in trays.items()]
    rows += [[f"1.0, sigma {sg}", t, v["spilled_ml"], v["peak_height_m"] * 1e3, v["freeboard_m"] * 1e3,
              v["theta_max_deg"]] for sg, trays in summary.get("vibration", {}).items() for t, v in trays.items()]
    return "\n\n".join([format_table(["a m/s^2", "tray", "spilled ml", "peak wall rise mm", "freeboard mm",
                                       "slosh angle max deg"], rows,
                                     ".4g"), claims_table(summary["claims"])])
