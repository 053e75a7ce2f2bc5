"""Shared pieces of the paper studies.

A simulation *case* is plain data (a dict, so it pickles to a worker process and can be written
to ``config.json``)::

    {"preset": "paper", "tray": "hanging",          # params.preset(name, tray=...) (Table I friction)
     "changes": {"height": 0.2},                      # TraySystem.with_(**changes)
     "mode": "hanging",                               # simulator mode: hanging | static | point-mass
     "schedule": {"kind": "paper", "accel": 1.0, "stabilize": "lqr", "t_acc": 2.0, "t_cruise": 2.0,
                  "wait": 2.0},                       # or kind pump | hardware | replay (see build_controller)
     "duration": 16.0, "dt": 0.01, "stop_on_violation": False,
     "conventions": "exact",                          # or paper-code (traydesign.conventions)
     "series": ["t", "v_tray_x"]}                     # time series to return (see SERIES)

The paper studies carry ``"conventions"`` in their config (so it is part of the cache key) and
hand it to every case (:func:`with_conventions`).

:func:`run_case` runs one case and returns its metrics and the requested series; the studies
map it over their grid with :func:`traydesign.parallel.pmap`.
"""

from __future__ import annotations

import math
from typing import Any, Iterable, Sequence

import numpy as np

from traydesign.controllers import hardware_schedule, paper_schedule, pump_schedule
from traydesign.controllers.base import Observation
from traydesign.conventions import Conventions
from traydesign.params import preset
from traydesign.sim import simulate

#: settling threshold of the studies: tray CoM speed relative to the pivot (m/s)
SETTLE_SPEED = 0.01

#: time series a case can return, each (N,) unless said (world frame)
SERIES = {
    "t": lambda r, tgt: r.t,
    "s_star": lambda r, tgt: r.s_star,
    "u_x": lambda r, tgt: r.u[:, 0],
    "v_pivot_x": lambda r, tgt: r.r_dot[:, 0],
    "v_tray_x": lambda r, tgt: r.v_tray[:, 0],
    "r_x": lambda r, tgt: r.r[:, 0],
    "u": lambda r, tgt: r.u,  # (N, 3)
    "rel_speed": lambda r, tgt: r.relative_tray_speed(),
    "pivot_error": lambda r, tgt: np.linalg.norm((r.r - tgt)[:, :2], axis=1),
}


class Replay:
    """Plays back a recorded pivot acceleration ``u`` (N, 3), one sample per step ``dt``;
    zero after the record ends.  Used to apply a hanging run's exact input to the static tray."""

    name = "replay"

    def __init__(self, u: np.ndarray, dt: float):
        self.u, self.dt = np.asarray(u, dtype=float).reshape(-1, 3), float(dt)

    def reset(self) -> None:
        pass

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        k = int(round(t / self.dt))
        return self.u[k].copy() if 0 <= k < len(self.u) else np.zeros(3)


def build_system(case: dict):
    return preset(case.get("preset", "paper"), tray=case.get("tray", "hanging")).with_(**case.get("changes", {}))


def build_controller(case: dict, system):
    """``(controller, target_world or None, t_stabilize or None)`` for the case's schedule, under
    the case's ``conventions`` (default exact)."""
    sch = dict(case["schedule"])
    kind = sch.pop("kind")
    conv = Conventions.parse(case.get("conventions", "exact"))
    if kind == "paper":
        return paper_schedule(system, conventions=conv, dt=case.get("dt", 0.01), **sch)
    if kind == "hardware":
        return hardware_schedule(system, conventions=conv, **sch)
    if kind == "pump":
        return pump_schedule(conventions=conv, **sch), None, None
    if kind == "replay":
        return Replay(sch["u"], sch["dt"]), None, None
    raise ValueError(f"schedule.kind: unknown schedule {kind!r}")


def run_case(case: dict) -> dict[str, Any]:
    """Simulate one case; returns metrics (``s_min`` N, ``t_fail`` s, ``pivot_error_final`` m,
    ``tray_speed_final`` m/s, ``settling_time`` s, ``t_stabilize`` s, ``steps``, ``gamma_final``
    m s for an LQR stabilizer) and the requested ``series``."""
    system = build_system(case)
    ctrl, target, t_stab = build_controller(case, system)
    res = simulate(system, ctrl, duration=case.get("duration", 16.0), dt=case.get("dt", 0.01),
                   mode=case.get("mode", "hanging"), stop_on_violation=case.get("stop_on_violation", False),
                   target_world=target)
    out: dict[str, Any] = {
        "s_min": res.s_min, "t_fail": res.t_fail, "pivot_error_final": res.pivot_error_final,
        "tray_speed_final": res.tray_speed_final, "steps": int(len(res.t)), "t_stabilize": t_stab,
        "settling_time": None if t_stab is None else res.settling_time(t_stab, SETTLE_SPEED),
        "gamma_final": _final_gamma(ctrl),
    }
    tgt = np.zeros(3) if target is None else np.asarray(target, dtype=float)
    out["series"] = {name: np.asarray(SERIES[name](res, tgt), dtype=float) for name in case.get("series", ())}
    return out


def _final_gamma(ctrl) -> list[float] | None:
    """The integral state of the last stabilizer of a (wrapped) schedule, if it has one."""
    inner = getattr(ctrl, "inner", ctrl)
    segs = getattr(inner, "segments", None)
    if not segs:
        return None
    g = getattr(segs[-1][1], "gamma", None)
    if g is None or not getattr(segs[-1][1].design, "integral", False):
        return None
    return [float(x) for x in g]


def with_conventions(cfg: dict, cases: list[dict]) -> list[dict]:
    """``cases``, each with the study config's ``conventions`` (checked here, before any run)."""
    name = Conventions.parse(cfg.get("conventions", "exact")).name
    return [{**c, "conventions": name} for c in cases]


# --------------------------------------------------------------------------- summaries
def key(x: float) -> str:
    """JSON key of a grid value: Python's ``str(float)`` (``1.0`` -> ``"1.0"``)."""
    return str(float(x))


def claim(text: str, paper: Any, measured: Any, holds: bool | None) -> dict:
    """One paper claim checked by a study: ``holds`` is ``None`` when the grid cannot tell."""
    return {"claim": text, "paper": paper, "measured": measured, "holds": None if holds is None else bool(holds)}


def fmt(x: Any, spec: str = ".4g") -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float, np.floating)):
        return "nan" if not math.isfinite(float(x)) else format(float(x), spec)
    return str(x)


def format_table(headers: Sequence[str], rows: Iterable[Sequence[Any]], spec: str = ".4g") -> str:
    """A plain left-aligned text table."""
    cells = [list(map(str, headers))] + [[fmt(c, spec) for c in row] for row in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(headers))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def claims_table(claims: Sequence[dict]) -> str:
    rows = [(c["claim"], fmt(c["paper"]), fmt(c["measured"]), "?" if c["holds"] is None else fmt(c["holds"]))
            for c in claims]
    return format_table(["paper claim", "paper", "measured", "holds"], rows)
