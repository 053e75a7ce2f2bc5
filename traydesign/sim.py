"""Simulator of the tray + object with a contact-force SOCP at every step (paper Sec. VI).

Each step: the controller gives the pivot acceleration ``u`` (world frame); the combined
3D-pendulum model gives the shared spatial acceleration; the friction-margin problem
(:mod:`traydesign.contact`) gives ``s*``; then the semi-implicit Lie-Euler scheme::

    r_dot += dt u,   r += dt r_dot,   omega += dt omega_dot,   C = C exp(dt omega^x)

keeps ``C`` on SO(3).  Modes: ``hanging`` (the pendulum), ``static`` (the tray rigidly held:
``C = 1``, ``omega = 0``) and ``point-mass`` (hanging, tray and object as point masses at the
centre of the tray's top surface: the paper's limiting case, no shear for any ``u``).
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import casadi as ca
import numpy as np

from . import __version__
from .contact import ContactGeometry, make_solver
from .controllers.base import Controller, Observation
from .io import atomic_savez, jsonable
from .models import contact_demand
from .params import TraySystem, from_dict, to_dict

MODES = ("hanging", "static", "point-mass")


def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp(phi^x)`` (Rodrigues' closed form); ``phi`` shape (3,), rad."""
    th2 = float(phi @ phi)
    x, y, z = phi
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    if th2 < 1e-12:  # Taylor terms to keep the formula exact to round-off near zero
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    return np.eye(3) + a * K + b * (K @ K)


def so3_log(C: np.ndarray) -> np.ndarray:
    """Rotation vector(s) of ``C`` (3, 3) or (N, 3, 3): the inverse of :func:`so3_exp`."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(C).as_rotvec()


@dataclass
class SimResult:
    """Time series of one run, N samples at ``t_k = k dt`` (state before step k).

    ``u`` (N, 3, world, m/s^2); ``r``, ``r_dot`` (pivot, world, m, m/s); ``rotvec`` (N, 3, the
    tray orientation C as a rotation vector, rad); ``omega`` (N, 3, body, rad/s); ``r_tray``,
    ``v_tray`` (N, 3, world: the tray body's CoM); ``s_star`` (N, N); ``f_contact`` (N, n_c, 3,
    body, N); ``tensions`` (N, n_a, N); ``final`` holds the state after the last step.
    """

    t: np.ndarray
    u: np.ndarray
    r: np.ndarray
    r_dot: np.ndarray
    rotvec: np.ndarray
    omega: np.ndarray
    r_tray: np.ndarray
    v_tray: np.ndarray
    s_star: np.ndarray
    f_contact: np.ndarray
    tensions: np.ndarray
    final: dict[str, np.ndarray]
    meta: dict[str, Any] = field(default_factory=dict)

    ARRAYS = ("t", "u", "r", "r_dot", "rotvec", "omega", "r_tray", "v_tray", "s_star", "f_contact", "tensions")

    # -- derived --------------------------------------------------------------------
    @property
    def s_min(self) -> float:
        """Smallest friction margin along the run (N); ``nan`` if no solve succeeded."""
        s = self.s_star[np.isfinite(self.s_star) | (self.s_star == -np.inf)]
        return float(np.min(s)) if s.size else math.nan

    @property
    def t_fail(self) -> float | None:
        """First time with ``s* < 0`` (s), or ``None``."""
        bad = np.nonzero(self.s_star < 0)[0]
        return float(self.t[bad[0]]) if bad.size else None

    @property
    def target_world(self) -> np.ndarray | None:
        tgt = self.meta.get("target_world")
        return None if tgt is None else np.asarray(tgt, dtype=float)

    @property
    def pivot_error_final(self) -> float | None:
        """Horizontal distance of the final pivot position from the target (m)."""
        tgt = self.target_world
        if tgt is None:
            return None
        return float(np.linalg.norm((self.final["r"] - tgt)[:2]))

    @property
    def tray_speed_final(self) -> float:
        """Final speed of the tray CoM, world frame (m/s)."""
        return float(np.linalg.norm(self.final["v_tray"]))

    def relative_tray_speed(self) -> np.ndarray:
        """Speed of the tray CoM relative to the pivot, shape (N,), m/s."""
        return np.linalg.norm(self.v_tray - self.r_dot, axis=1)

    def settling_time(self, t_from: float, threshold: float = 0.01) -> float | None:
        """First time ``>= t_from`` from which the tray's speed relative to the pivot stays
        below ``threshold`` (m/s) to the end of the run; ``None`` if never."""
        rel = self.relative_tray_speed()
        idx = np.nonzero(self.t >= t_from - 1e-9)[0]
        if not idx.size:
            return None
        above = np.nonzero(rel[idx] >= threshold)[0]
        if not above.size:
            return float(self.t[idx[0]])
        k = idx[above[-1]] + 1
        return float(self.t[k]) if k < len(self.t) else None

    def summary(self) -> dict[str, Any]:
        return {"s_min": self.s_min, "t_fail": self.t_fail, "pivot_error_final": self.pivot_error_final,
                "tray_speed_final": self.tray_speed_final, "steps": int(len(self.t)),
                "wall_s": self.meta.get("wall_s")}

    # -- storage ----------------------------------------------------------------------
    def save(self, path: str | Path) -> None:
        """npz of the series, with the metadata (parameters, version) as embedded JSON."""
        arrays = {k: getattr(self, k) for k in self.ARRAYS}
        arrays.update({f"final_{k}": v for k, v in self.final.items()})
        arrays["meta_json"] = np.array(json.dumps(jsonable(self.meta)))
        atomic_savez(Path(path), **arrays)

    @classmethod
    def load(cls, path: str | Path) -> "SimResult":
        with np.load(Path(path), allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
        meta = json.loads(str(data.pop("meta_json")))
        final = {k[6:]: data.pop(k) for k in list(data) if k.startswith("final_")}
        return cls(**{k: data[k] for k in cls.ARRAYS}, final=final, meta=meta)

    @property
    def system(self) -> TraySystem:
        return from_dict(self.meta["system"])


class Plant:
    """The tray + object as the simulator integrates it: bodies, contact geometry and the
    compiled-once ``contact_demand`` Function for one system and mode."""

    def __init__(self, system: TraySystem, mode: str = "hanging", solver: str = "clarabel",
                 cone: str = "soc", facets: int = 8):
        if mode not in MODES:
            raise ValueError(f"mode: unknown mode {mode!r} (choose from {', '.join(MODES)})")
        self.system, self.mode = system, mode
        if mode == "point-mass":
            tray, obj = system.point_mass_bodies()
        else:
            tray, obj = system.tray_body, system.object_body
        self.tray_body, self.object_body = tray, obj
        self.static = mode == "static"
        fn = contact_demand(tray, obj, rigidly_held=self.static)
        # one flat input/output: a single conversion per call is the cheap way through CasADi
        z = ca.SX.sym("z", 18)
        outs = fn(ca.reshape(z[:9], 3, 3), z[9:12], z[12:15], z[15:18])
        self._demand = ca.Function("demand_flat", [z], [ca.vertcat(*outs)])
        anchors = None if self.static else system.anchor_points_body
        self.geometry = ContactGeometry(system.contact_points_body, anchors, system.mu, cone, facets)
        self.contact = make_solver(self.geometry, solver)
        self.c_tray = tray.c

    def demand(self, C: np.ndarray, omega: np.ndarray, v_body: np.ndarray, u: np.ndarray):
        """``omega_dot``, ``v_dot`` (body), ``w_object``, ``w_total`` (body) at one state."""
        z = np.concatenate([C.ravel(order="F"), omega, v_body, u])
        out = np.asarray(self._demand(ca.DM(z))).ravel()
        return out[0:3], out[3:6], out[6:12], out[12:18]


def simulate(system: TraySystem, controller: Controller, duration: float = 16.0, dt: float = 0.01,
             mode: str = "hanging", solver: str = "clarabel", cone: str = "soc", facets: int = 8,
             stop_on_violation: bool = False, initial_rotvec: np.ndarray | None = None,
             initial_omega_body: np.ndarray | None = None, target_world: np.ndarray | None = None,
             progress: Callable[[int, int], None] | None = None, plant: Plant | None = None,
             meta: dict[str, Any] | None = None) -> SimResult:
    """Run ``controller`` on the tray for ``duration`` seconds with step ``dt``.

    Parameters
    ----------
    system : TraySystem
    controller : Controller
        ``reset()`` is called once before the first step.
    duration, dt : float
        Seconds; ``round(duration / dt)`` steps.
    mode : {'hanging', 'static', 'point-mass'}
    solver : {'clarabel', 'cvxpy'}
        Contact solver: the fast path or the CVXPY reference.
    stop_on_violation : bool
        Stop after the first step with ``s* < 0``.
    initial_rotvec, initial_omega_body : array (3,), optional
        Initial tray orientation (rotation vector, rad) and body angular velocity (rad/s).
    target_world : array (3,), optional
        Desired final pivot position, for :attr:`SimResult.pivot_error_final`.
    """
    for name, val in (("duration", duration), ("dt", dt)):
        if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
            raise ValueError(f"{name} must be a positive number, got {val}")
    if plant is None:
        plant = Plant(system, mode, solver, cone, facets)
    n = int(round(duration / dt))
    nc, na = plant.geometry.n_c, plant.geometry.n_a
    T = np.arange(n) * dt
    U, R, RD, W, RT, VT = (np.zeros((n, 3)) for _ in range(6))
    CS = np.zeros((n, 3, 3))
    S = np.full(n, np.nan)
    FC = np.full((n, nc, 3), np.nan)
    TEN = np.full((n, na), np.nan)
    r, rd = np.zeros(3), np.zeros(3)
    C = np.eye(3) if initial_rotvec is None or plant.static else so3_exp(np.asarray(initial_rotvec, float))
    w = np.zeros(3) if initial_omega_body is None or plant.static else np.asarray(initial_omega_body, float).copy()
    ct = plant.c_tray
    controller.reset()
    wall0 = time.perf_counter()
    k_end = n
    for k in range(n):
        t = T[k]
        r_tray = r + C @ ct
        v_tray = rd + C @ np.cross(w, ct)
        obs = Observation(t, r.copy(), rd.copy(), r_tray, v_tray)
        u = np.asarray(controller(t, obs), dtype=float)
        w_dot, _, w_obj, w_tot = plant.demand(C, w, C.T @ rd, u)
        res = plant.contact.solve(w_obj, w_tot)
        U[k], R[k], RD[k], W[k], RT[k], VT[k] = u, r, rd, w, r_tray, v_tray
        CS[k] = C
        S[k], FC[k], TEN[k] = res.s_star, res.f_contact, res.tensions
        if progress is not None:
            progress(k + 1, n)
        if stop_on_violation and res.s_star < 0:
            k_end = k + 1
            break
        rd = rd + dt * u
        r = r + dt * rd
        if not plant.static:
            w = w + dt * w_dot
            C = C @ so3_exp(dt * w)
    wall = time.perf_counter() - wall0
    final = {"r": r, "r_dot": rd, "C": C, "omega": w, "r_tray": r + C @ ct, "v_tray": rd + C @ np.cross(w, ct)}
    md = {"system": to_dict(system), "mode": mode, "dt": dt, "duration": duration, "solver": solver,
          "cone": cone, "version": __version__, "wall_s": wall,
          "target_world": None if target_world is None else list(map(float, target_world))}
    md.update(meta or {})
    sl = slice(0, k_end)
    RV = so3_log(CS[sl]) if k_end else np.zeros((0, 3))
    return SimResult(T[sl], U[sl], R[sl], RD[sl], RV[sl], W[sl], RT[sl], VT[sl], S[sl], FC[sl], TEN[sl], final, md)
