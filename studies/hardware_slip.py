"""How far the objects slide in the Sec. VII-A experiment, on MuJoCo, with a declared base model.

The experiment of ``hardware-profiles`` (slow / fast profiles along +x, cup and bottle with
Table I's friction per tray, static and hanging tray, the 25 Hz velocity-controlled base, the
LQR 1 s after the base stops on the hanging tray) run on :func:`traydesign.sim_mujoco.simulate_mujoco`,
which lets the object slide: per combination the largest distance of the object from its initial
place on the tray, like the paper's Fig. object_error (static tray > 20 mm in every case,
hanging tray <= 3 mm).

The base is :class:`traydesign.controllers.vibration.RealBase`: the 25 Hz velocity command as
steps that the base follows with a first-order lag (``tau`` = 20 ms), plus band-limited
acceleration noise (5-30 Hz, 3 axes) of RMS ``sigma``, swept over ``sigmas``.  The same noise
realisation (``seed``) drives every combination.  ``ideal_slip_m`` is the same run on the ideal
base of ``hardware-profiles`` (linear velocity ramps, no noise).  ``sigma_match`` is the smallest
swept ``sigma`` at which every static combination exceeds 20 mm while every hanging one stays at
or below 3 mm (``null`` if none does); ``sigma_match_by_combo`` the same per profile and object.
Nothing here is fitted to the paper: the base model's numbers are declared in its module.
"""

from __future__ import annotations

import numpy as np

from traydesign.controllers import hardware_schedule
from traydesign.controllers.vibration import BASE_TAU, VIBRATION_BAND, RealBase
from traydesign.parallel import pmap
from traydesign.params import preset
from traydesign.sim_mujoco import simulate_mujoco
from traydesign.study import StudyOutput

from ._common import claim, claims_table, format_table

NAME = "hardware-slip"
TITLE = "Sec. VII-A object error on MuJoCo: slow/fast, cup/bottle, static/hanging, base vibration sweep"
STATIC_MIN = 0.020  #: m, the paper's static-tray error (exceeded in every case)
HANGING_MAX = 0.003  #: m, the paper's hanging-tray error (at most)


def config(quick: bool = False) -> dict:
    return {"profiles": ["fast"] if quick else ["slow", "fast"], "objects": ["cup"] if quick else ["cup", "bottle"],
            "trays": ["static", "hanging"], "sigmas": [0.0, 2.0] if quick else [0.0, 0.5, 1.0, 1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0],
            "wait": 1.0, "period": 0.04, "a_max": 1.0, "duration": 6.0 if quick else 10.0, "dt": 0.005,
            "tau": BASE_TAU, "band": list(VIBRATION_BAND), "seed": 0}


def run_slip(task: dict) -> dict:
    """One combination on MuJoCo; ``sigma`` None: the ideal base."""
    system = preset(task["object"], tray=task["tray"])
    stab = "lqr" if task["tray"] == "hanging" else "none"
    kw = {"a_max": task["a_max"]} if stab != "none" else {}
    loop, _, _ = hardware_schedule(system, task["profile"], stab, wait=task["wait"], period=task["period"], **kw)
    ctrl = loop if task["sigma"] is None else RealBase(loop, task["dt"], task["duration"], task["sigma"],
                                                         task["tau"], tuple(task["band"]), task["seed"])
    res = simulate_mujoco(system, ctrl, duration=task["duration"], dt=task["dt"], mode=task["tray"])
    every = max(1, int(round(0.02 / task["dt"])))
    return {"slip_max_m": res.slip_max_m, "yaw_max_rad": res.yaw_max_rad, "swing_deg_max": res.tray_tilt_deg_max,
            "left_tray": bool(res.slip_max_m > system.tray.radius), "t": res.t[::every], "slip": res.slip[::every]}


def _tasks(cfg: dict) -> list[dict]:
    base = {k: cfg[k] for k in ("wait", "period", "a_max", "duration", "dt", "tau", "band", "seed")}
    return [{**base, "profile": p, "object": o, "tray": t, "sigma": s}
            for p in cfg["profiles"] for o in cfg["objects"] for t in cfg["trays"] for s in [None] + cfg["sigmas"]]


def _match(results: dict, sigmas: list[float], combos: list[tuple[str, str]]) -> float | None:
    for i, s in enumerate(sigmas):
        if all(results[p][o]["static"]["slip_max_m"][i] > STATIC_MIN and
               results[p][o]["hanging"]["slip_max_m"][i] <= HANGING_MAX for p, o in combos):
            return s
    return None


def run(cfg: dict, jobs: int | None = None, progress: bool | None = None) -> StudyOutput:
    tasks = _tasks(cfg)
    out = pmap(run_slip, tasks, jobs=jobs, desc=NAME, progress=progress)
    results: dict = {}
    series = {}
    for task, r in zip(tasks, out):
        cell = results.setdefault(task["profile"], {}).setdefault(task["object"], {}).setdefault(
            task["tray"], {"slip_max_m": [], "left_tray": [], "swing_deg_max": []})
        if task["sigma"] is None:
            cell["ideal_slip_m"] = r["slip_max_m"]
            tag = "ideal"
        else:
            cell["slip_max_m"].append(r["slip_max_m"])
            cell["left_tray"].append(r["left_tray"])
            cell["swing_deg_max"].append(r["swing_deg_max"])
            tag = f"sigma{task['sigma']:g}"
        k = f"{task['profile']}_{task['object']}_{task['tray']}_{tag}"
        series[f"{k}_t"], series[f"{k}_slip"] = r["t"], r["slip"]
    sigmas = cfg["sigmas"]
    combos = [(p, o) for p in cfg["profiles"] for o in cfg["objects"]]
    summary = {"sigmas": sigmas, "results": results, "sigma_match": _match(results, sigmas, combos),
               "sigma_match_by_combo": {f"{p}_{o}": _match(results, sigmas, [(p, o)]) for p, o in combos},
               "static_min_m": STATIC_MIN, "hanging_max_m": HANGING_MAX,
               "base_model": {"tau_s": cfg["tau"], "band_hz": cfg["band"], "seed": cfg["seed"]}}
    summary["claims"] = claims(summary, cfg, combos)
    return StudyOutput(summary, {k: np.asarray(v, dtype=float) for k, v in series.items()})


def claims(summary: dict, cfg: dict, combos) -> list[dict]:
    res, sig = summary["results"], summary["sigmas"]
    ideal_static = min(res[p][o]["static"]["ideal_slip_m"] for p, o in combos)
    ideal_hang = max(res[p][o]["hanging"]["ideal_slip_m"] for p, o in combos)
    hang_all = max(max(res[p][o]["hanging"]["slip_max_m"]) for p, o in combos)
    out = [
        claim("static tray: > 20 mm object error in every case (measured: smallest static error on the ideal base, m)",
              "> 0.02", ideal_static, ideal_static > STATIC_MIN),
        claim("hanging tray: at most 3 mm object error (measured: largest hanging error on the ideal base, m)",
              "<= 0.003", ideal_hang, ideal_hang <= HANGING_MAX),
        claim(f"hanging tray stays <= 3 mm at every swept vibration level up to sigma = {max(sig):g} m/s^2 "
              "(measured: largest hanging error, m)", "<= 0.003", hang_all, hang_all <= HANGING_MAX),
        claim("some declared vibration level reproduces both (static > 20 mm, hanging <= 3 mm in every case) "
              "(measured: smallest such sigma, m/s^2)", "unmodelled effects and vibrations", summary["sigma_match"],
              summary["sigma_match"] is not None),
    ]
    return out


def table(summary: dict) -> str:
    sig = summary["sigmas"]
    rows = []
    for p, objs in summary["results"].items():
        for o, trays in objs.items():
            for t, cell in trays.items():
                rows.append([p, o, t, cell.get("ideal_slip_m", float("nan")) * 1e3] + [v * 1e3 for v in cell["slip_max_m"]])
    head = format_table(["profile", "object", "tray", "ideal base mm"] + [f"sigma {s:g} mm" for s in sig], rows, ".3g")
    m = summary["sigma_match"]
    foot = (f"sigma_match = {m:g} m/s^2" if m is not None else "sigma_match: none of the swept sigmas") + \
        " (static > 20 mm and hanging <= 3 mm in every case); per combination: " + \
        ", ".join(f"{k} {'-' if v is None else format(v, 'g')}" for k, v in summary["sigma_match_by_combo"].items())
    return "\n\n".join([head, foot, claims_table(summary["claims"])])
