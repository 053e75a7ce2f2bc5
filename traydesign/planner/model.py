"""The tray models the planner works on: rest, displaced objects, the static friction limit and
the symbolic pendulum step (CasADi SX).

Frames: body (tray) frame for object offsets and contact forces, world (z up) for the pivot.
"""

from __future__ import annotations

import math
from enum import StrEnum

import casadi as ca
import numpy as np

from ..contact import ContactGeometry, make_solver
from ..models import contact_demand, hanging_rotation, pendulum3d, rk4_step
from ..params import TraySystem

DEFAULT_MARGIN = 0.005  #: N, required friction margin s_req of every contact (4 % of the paper preset's rest margin)


class Solver(StrEnum):
    """Which NLP and strategy plans: ``blocks`` (:mod:`traydesign.planner.solve`: generator-form
    forces, block derivatives, certificate-based grid search) or ``facets``
    (:mod:`traydesign.planner.facets`: the pyramid's facet rows with CasADi's MX derivatives of the
    whole NLP and a spherical-pendulum seed: the earlier path, kept for side-by-side benchmarks)."""

    BLOCKS = "blocks"
    FACETS = "facets"


class TrayKind(StrEnum):
    """How the tray is held: hanging on its ropes (a 3D pendulum) or rigidly (the holder supplies
    any wrench).  A ``StrEnum``: ``TrayKind("hanging")`` reads a name (the CLI, plan files) and
    ``str()`` gives it back."""

    HANGING = "hanging"
    STATIC = "static"


def offset_models(system: TraySystem, robust_offset: float = 0.0, directions: int = 4) -> list[tuple[float, float]]:
    """Object offsets (body frame xy, m) added to the configured one: the nominal ``(0, 0)``, then
    ``robust_offset`` in ``directions`` evenly spaced directions (starting along +x)."""
    if robust_offset == 0:
        return [(0.0, 0.0)]
    ang = 2 * math.pi * np.arange(directions) / directions
    return [(0.0, 0.0)] + [(float(robust_offset * math.cos(a)), float(robust_offset * math.sin(a))) for a in ang]


def displaced(system: TraySystem, dx: float, dy: float) -> TraySystem:
    """``system`` with the object moved by ``(dx, dy)`` (body frame, m); ``ValueError`` if it
    leaves the tray."""
    if dx == 0 and dy == 0:
        return system
    return system.with_(offset_x=system.obj.offset_x + dx, offset_y=system.obj.offset_y + dy)


def geometry(system: TraySystem, tray: TrayKind) -> ContactGeometry:
    """The contact points (and, on a hanging tray, the rope anchors) of ``system``, body frame."""
    anchors = None if tray == TrayKind.STATIC else system.anchor_points_body
    return ContactGeometry(system.contact_points_body, anchors, system.mu)


def rest_margin(system: TraySystem, tray: TrayKind = TrayKind.HANGING) -> float:
    """``s*`` (N) of the object at rest (the tray hanging at its equilibrium, or held level)."""
    geom = geometry(system, tray)
    static = tray == TrayKind.STATIC
    C = np.eye(3) if static else hanging_rotation(system)
    fn = contact_demand(system.tray_body, system.object_body, rigidly_held=static)
    _, _, w_obj, w_tot = fn(C, np.zeros(3), np.zeros(3), np.zeros(3))
    return float(make_solver(geom).solve(np.asarray(w_obj).ravel(), np.asarray(w_tot).ravel()).s_star)


def static_friction_limit(system: TraySystem, margin: float = DEFAULT_MARGIN, direction=(1.0, 0.0),
                          a_hi: float = 50.0, tol: float = 1e-10) -> float:
    """Largest pivot acceleration (m/s^2) along ``direction`` that keeps ``s* >= margin`` on a
    rigidly held tray: bisection on the contact SOCP (Clarabel), independent of the OCP."""
    geom = geometry(system, TrayKind.STATIC)
    solver = make_solver(geom)
    fn = contact_demand(system.tray_body, system.object_body, rigidly_held=True)
    d = np.array([*unit(direction), 0.0])

    def s_at(a):
        _, _, w_obj, _ = fn(np.eye(3), np.zeros(3), np.zeros(3), a * d)
        return solver.solve(np.asarray(w_obj).ravel()).s_star

    if s_at(0.0) < margin:
        return 0.0
    lo, hi = 0.0, a_hi
    if s_at(hi) >= margin:
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if s_at(mid) >= margin else (lo, mid)
    return lo


def static_closed_form(system: TraySystem, distance: float, a_max: float, margin: float = DEFAULT_MARGIN,
                       direction=(1.0, 0.0)) -> float:
    """``2 sqrt(D / a_eff)`` (s) with ``a_eff = min(a_max, static_friction_limit)``."""
    a_eff = min(a_max, static_friction_limit(system, margin, direction))
    return 2.0 * math.sqrt(distance / a_eff) if a_eff > 0 else math.inf


def unit(direction) -> np.ndarray:
    d = np.asarray(direction, float).ravel()[:2]
    n = float(np.linalg.norm(d)) if d.size == 2 and np.all(np.isfinite(d)) else 0.0
    if n == 0:
        raise ValueError(f"direction must be a non-zero horizontal vector, got {direction!r}")
    return d / n


def pendulum_fn(system: TraySystem) -> ca.Function:
    """``z = [vec(C) (9, column-major), omega (3, body)]``, ``u`` (3, world) -> ``z_dot``."""
    f3 = pendulum3d(system.combined_body)
    z, u = ca.SX.sym("z", 12), ca.SX.sym("u", 3)
    C, w = ca.reshape(z[:9], 3, 3), z[9:12]
    w_dot, _ = f3(C, w, ca.SX.zeros(3), u)
    return ca.Function("pendulum_flat", [z, u], [ca.vertcat(ca.reshape(C @ ca.skew(w), 9, 1), w_dot)],
                       ["z", "u"], ["z_dot"])


def step_fn(system: TraySystem, substeps: int) -> ca.Function:
    f = pendulum_fn(system)
    z, u, h = ca.SX.sym("z", 12), ca.SX.sym("u", 3), ca.SX.sym("h")
    zk = z
    for _ in range(substeps):
        zk = rk4_step(f, zk, u, h / substeps)
    return ca.Function("pendulum_rk4", [z, u, h], [zk], ["z", "u", "h"], ["z_next"])


# --------------------------------------------------------------------------- evaluation of an input
def simulate_model(m: TraySystem, accel: np.ndarray, h: float, d3: np.ndarray, substeps: int = 2) -> np.ndarray:
    step = step_fn(m, substeps)
    z = np.concatenate([hanging_rotation(m).ravel(order="F"), np.zeros(3)])
    zs = [z]
    for a in accel:
        zs.append(np.asarray(step(zs[-1], a * d3, h)).ravel())
    return np.array(zs)


def eval_points(zs, v, accel, d3):
    """(z, r_dot, u) at the 2 n evaluation points: interval starts, then interval ends."""
    n = len(accel)
    z_eval = None if zs is None else np.vstack([zs[:-1], zs[1:]])
    rd = np.outer(np.concatenate([v[:-1], v[1:]]), d3)
    u = np.outer(np.concatenate([accel, accel]), d3)
    return [(None if z_eval is None else z_eval[j], rd[j], u[j]) for j in range(2 * n)]


def demand(m: TraySystem, tray: TrayKind):
    """``(z, r_dot, u) -> (w_object, w_total)`` (body frame) at one evaluation point; ``z`` None
    on a static tray."""
    fn = contact_demand(m.tray_body, m.object_body, rigidly_held=(tray == TrayKind.STATIC))

    def at(z, rd, u):
        if z is None:
            C, w = np.eye(3), np.zeros(3)
        else:
            C, w = z[:9].reshape(3, 3, order="F"), z[9:12]
        _, _, w_obj, w_tot = fn(C, w, C.T @ rd, u)
        return np.asarray(w_obj).ravel(), np.asarray(w_tot).ravel()

    return at


def planned_margins(m: TraySystem, tray: TrayKind, zs, v, accel, d3) -> tuple[np.ndarray, np.ndarray]:
    """``s*`` (2 n,) of the contact SOCP at the plan's evaluation points and the forces
    (2 n, 3 n_c + n_a) it gives (NaN where it has none)."""
    geom = geometry(m, tray)
    solver, at = make_solver(geom), demand(m, tray)
    pts = eval_points(zs, v, accel, d3)
    s, F = np.zeros(len(pts)), np.full((len(pts), geom.n_forces), np.nan)
    for j, (z, rd, u) in enumerate(pts):
        w_obj, w_tot = at(z, rd, u)
        sj, x, _, _ = solver.solve_raw(w_obj, w_tot)
        s[j] = sj
        if x is not None:
            F[j] = x
    return s, F


def force_guess(m, tray, zs, v, accel, d3) -> np.ndarray:
    """Forces (2 n, 3 n_c + n_a; body frame, N) seeding the NLP at the evaluation points: the
    contact SOCP's, else the least-squares forces of the wrench."""
    geom = geometry(m, tray)
    _, F = planned_margins(m, tray, zs, v, accel, d3)
    bad = ~np.all(np.isfinite(F), axis=1)
    if bad.any():  # no SOCP answer (e.g. slack ropes): the least-squares forces of the wrench
        at = demand(m, tray)
        pts = eval_points(zs, v, accel, d3)
        Wp = np.linalg.pinv(geom.contact_map)
        Dp = None if not geom.n_a else np.linalg.pinv(geom.rope_directions)
        for j in np.nonzero(bad)[0]:
            w_obj, w_tot = at(*pts[j])
            parts = [Wp @ w_obj] + ([] if Dp is None else [Dp @ w_tot[3:6]])
            F[j] = np.concatenate(parts)
    return F
