"""The acceptance replay: a plan counts only after the full simulator (:func:`traydesign.sim.simulate`,
``dt`` = :data:`ACCEPT_DT`, the input averaged over each step) keeps ``s* >= 0`` at every step for
every planned model and the tray ends at rest relative to the pivot (below :data:`REST_SPEED`).

Frames: the input ``u_world`` is the pivot acceleration in the world frame (z up, m/s^2).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..models import com_swing_rad, hanging_rotation, so3_exp, so3_log
from ..params import TraySystem
from .model import REST, TrayKind, TrayStart

REST_SPEED = 0.01  #: m/s, tray CoM speed relative to the pivot that counts as at rest
ACCEPT_DT = 0.01  #: s, simulator step of the acceptance replay
TAIL_S = 1.0  #: s, simulated after arrival to check the tray stays at rest


class PlanPlayer:
    """Controller playing a piecewise-constant input ``u_world`` (n, 3) of step ``interval`` s:
    each call at ``t`` returns the input's mean over ``[t, t + dt]``, so the pivot velocity at
    every simulator step equals the plan's exactly (sampling would leave the pivot moving when
    ``interval`` is not a multiple of ``dt``).  Zero after the plan."""

    name = "plan"

    def __init__(self, u_world: np.ndarray, interval: float, dt: float):
        self.u = np.asarray(u_world, float)
        self.h, self.dt = float(interval), float(dt)
        self.knots = np.arange(len(self.u) + 1) * self.h
        self.vel = np.vstack([np.zeros(3), np.cumsum(self.u, axis=0) * self.h])  # velocity at the knots
        self.duration = len(self.u) * self.h

    def reset(self) -> None:
        pass

    def velocity(self, t: float) -> np.ndarray:
        t = min(max(t, 0.0), self.duration)
        return np.array([np.interp(t, self.knots, self.vel[:, i]) for i in range(3)])

    def __call__(self, t: float, obs=None) -> np.ndarray:
        return (self.velocity(t + self.dt) - self.velocity(t)) / self.dt


def replay(plant, u_world: np.ndarray, interval: float, dt: float = ACCEPT_DT, tail: float = TAIL_S,
           stabilizer=None, duration: float | None = None, start: TrayStart = REST, **run_kwargs):
    """Play the plan open loop on ``plant`` (either engine: a :class:`traydesign.sim.Plant` or a
    :class:`traydesign.sim_mujoco.MujocoPlant`) from ``start`` (:class:`~.model.TrayStart`: the
    tray's own hanging equilibrium by default; level for a static tray), then ``stabilizer``, a
    controller switched on at the plan's end, if given;
    ``run_kwargs`` go to :func:`traydesign.engine.run`.  Returns the
    :class:`~traydesign.engine.SimResult`."""
    from ..controllers.base import Schedule
    from ..engine import run

    player = PlanPlayer(u_world, interval, dt)
    ctrl = player if stabilizer is None else Schedule([(0.0, player), (player.duration, stabilizer)])
    dur = duration if duration is not None else math.ceil((player.duration + tail) / dt - 1e-9) * dt
    if plant.mode == TrayKind.STATIC.value:
        return run(plant, ctrl, dur, dt, **run_kwargs)
    moved = {} if start.at_rest else {"initial_rotvec": np.array(start.tilt_rotvec),
                                      "initial_omega_body": np.array(start.omega_body)}
    return run(plant, ctrl, dur, dt, rest_rotvec=so3_log(hanging_rotation(plant.system)), **moved, **run_kwargs)


def replay_rigid(system: TraySystem, u_world: np.ndarray, interval: float, tray: TrayKind = TrayKind.HANGING,
                 **replay_kwargs):
    """:func:`replay` on the rigid engine (:class:`traydesign.sim.Plant` of ``system`` in
    ``tray``), as the acceptance check and the studies replay a plan."""
    from ..sim import Plant

    return replay(Plant(system, TrayKind(tray).value), u_world, interval, **replay_kwargs)


@dataclass(frozen=True)
class ReplayCheck:
    """The verdict on one replayed model: its object offset (body frame xy, m), the least
    friction margin ``s_min`` over every step (N), the largest speed of the tray relative to the
    pivot after arrival (m/s), the swing at arrival (deg) and ``ok`` (``s* >= 0`` throughout and
    that speed below :data:`REST_SPEED`)."""

    offset_m: tuple[float, float]
    s_min: float
    rest_speed: float
    swing_deg: float
    ok: bool

    def to_dict(self) -> dict:
        """The plan file's ``checks`` entry (SI units)."""
        return {"offset_m": list(self.offset_m), "s_min": self.s_min, "rest_speed": self.rest_speed,
                "swing_deg": self.swing_deg, "ok": self.ok}


def judge(system: TraySystem, result, duration: float, tray: TrayKind = TrayKind.HANGING) -> ReplayCheck:
    """The :class:`ReplayCheck` of a replay ``result`` (a :class:`~traydesign.engine.SimResult`
    of the rigid engine) of a plan lasting ``duration`` s; the swing is the combined CoM's
    (:func:`traydesign.models.com_swing_rad`) at the first sample at or after arrival."""
    rest = result.rest_speed_after(duration)
    C = so3_exp(result.rotvec[result.sample_at(duration)])
    sw = 0.0 if tray == TrayKind.STATIC else float(np.degrees(com_swing_rad(C, system.combined_body.c)))
    s_min = result.s_min
    ok = bool(np.isfinite(s_min) and s_min >= 0 and rest < REST_SPEED)
    return ReplayCheck((system.obj.offset_x, system.obj.offset_y), s_min, rest, sw, ok)


def check(system: TraySystem, u_world: np.ndarray, interval: float, tray: TrayKind = TrayKind.HANGING,
          dt: float = ACCEPT_DT, tail: float = TAIL_S, start: TrayStart = REST) -> ReplayCheck:
    """:func:`replay` the plan on ``system`` from ``start`` and :func:`judge` it."""
    res = replay_rigid(system, u_world, interval, tray, dt=dt, tail=tail, start=start)
    return judge(system, res, len(u_world) * interval, tray)
