"""The tray models the planner works on: rest, displaced objects, the static friction limit and
the symbolic pendulum step (CasADi SX).

Frames: body (tray) frame for object offsets and contact forces, world (z up) for the pivot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import casadi as ca
import numpy as np

from ..contact import ContactGeometry, make_solver
from ..engine import vec3
from ..models import contact_demand, hanging_rotation, pendulum3d, rk4_step, so3_exp
from ..params import GRAVITY, TraySystem
from .bounds import equivalent_length

DEFAULT_MARGIN = 0.005  #: N, required friction margin s_req of every contact (4 % of the paper preset's rest margin)


class Solver(StrEnum):
    """Which NLP and strategy plans: ``blocks`` (:mod:`traydesign.planner.solve`: generator-form
    forces, block derivatives, certificate-based grid search) or ``facets``
    (:mod:`traydesign.planner.facets`: the pyramid's facet rows with CasADi's MX derivatives of the
    whole NLP and a spherical-pendulum seed: the earlier path, kept for side-by-side benchmarks)."""

    BLOCKS = "blocks"
    FACETS = "facets"


class RestRows(StrEnum):
    """How the block NLP writes the exact rest rows on arrival of the models displaced along the
    move (:class:`traydesign.planner.problem.TransportNLP`): ``divided`` (default) as Newton
    divided differences over the models' CoM shifts, ``per-model`` as each model's own rows (the
    earlier path, kept for side-by-side benchmarks).  The same equalities either way."""

    DIVIDED = "divided"
    PER_MODEL = "per-model"


class RobustStart(StrEnum):
    """Where the block path's robust free-time solve starts (:mod:`traydesign.planner.solve`):
    ``seed`` (the seed input, with no nominal solve before it) or ``nominal`` (the nominal
    free-time optimum, solved first; the earlier path, kept for side-by-side benchmarks).  Either
    way a failed first solve is tried again from the seed, and the problem is the same."""

    SEED = "seed"
    NOMINAL = "nominal"


class Barrier(StrEnum):
    """How IPOPT updates its barrier parameter on the block path's free-time solves (IPOPT's
    ``mu_strategy``): ``monotone`` (Fiacco-McCormick, from ``Strategy.free_time_mu_init``; default) or
    ``adaptive`` (the earlier path, kept for side-by-side benchmarks).  The same problem either way."""

    MONOTONE = "monotone"
    ADAPTIVE = "adaptive"


class Ordering(StrEnum):
    """The fill-reducing ordering MUMPS factorizes IPOPT's KKT systems of the block NLP with
    (IPOPT's ``mumps_pivot_order``): ``amd`` (approximate minimum degree, the default) or ``auto``
    (MUMPS's own choice, IPOPT's default; the earlier path, kept for side-by-side benchmarks).  The
    same problem either way; the factorizations differ in cost, and in round-off, so IPOPT's
    iterates may part after many iterations."""

    AMD = "amd"
    AUTO = "auto"


#: IPOPT's ``mumps_pivot_order`` for each :class:`Ordering`.  Measured side by side (one process
#: each, one thread): at the same iterations IPOPT's linear algebra took 1.3-1.5x less time with
#: AMD on the 3 m plans (its timing statistics); on the scoreboard's ten plans 150 CPU s instead of
#: 206, every plan on the same grid.  IPOPT's path differs in round-off, and with it the iterations
#: of a certificate: 31 instead of 97 on one 3 m size, 123 instead of 37 on one 1 m size
MUMPS_PIVOT_ORDER = {Ordering.AMD: 0, Ordering.AUTO: 7}


class TrayKind(StrEnum):
    """How the tray is held: hanging on its ropes (a 3D pendulum) or rigidly (the holder supplies
    any wrench).  A ``StrEnum``: ``TrayKind("hanging")`` reads a name (the CLI, plan files) and
    ``str()`` gives it back."""

    HANGING = "hanging"
    STATIC = "static"


#: rad, largest tilt of a start state from the hanging rest (the swing models hold below 60 deg)
MAX_START_TILT = math.radians(60.0)
#: rad/s, largest angular speed of a start state (ten times the paper tray's swing frequency)
MAX_START_RATE = 60.0


@dataclass(frozen=True)
class TrayStart:
    """The tray's state when a plan starts, relative to its hanging rest: turned about the pivot by
    ``tilt_rotvec`` (rad, world frame) from each model's own hanging equilibrium and turning at
    ``omega_body`` (rad/s, tray frame); the pivot at rest.  The default is the rest.

    Relative to the rest because that is what a loop measures against its calibration: a model
    with the object elsewhere hangs elsewhere, and the same measured swing is a swing about its
    own rest (:meth:`state`).  The engines start the same way (``rest_rotvec`` turned by
    ``initial_rotvec``, :meth:`traydesign.engine.PlantProtocol.reset`)."""

    tilt_rotvec: tuple[float, float, float] = (0.0, 0.0, 0.0)
    omega_body: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self):
        tilt, rate = (tuple(float(x) for x in vec3(name, v)) for name, v in
                      (("tilt_rotvec", self.tilt_rotvec), ("omega_body", self.omega_body)))
        if not np.linalg.norm(tilt) <= MAX_START_TILT * (1 + 1e-12):
            raise ValueError(f"tilt_rotvec: a start tilted {math.degrees(np.linalg.norm(tilt)):.1f} deg from rest, "
                             f"more than {math.degrees(MAX_START_TILT):g} deg")
        if not np.linalg.norm(rate) <= MAX_START_RATE:
            raise ValueError(f"omega_body: a start turning at {np.linalg.norm(rate):.3g} rad/s, more than "
                             f"{MAX_START_RATE:g} rad/s")
        object.__setattr__(self, "tilt_rotvec", tilt)
        object.__setattr__(self, "omega_body", rate)

    @property
    def at_rest(self) -> bool:
        return not (any(self.tilt_rotvec) or any(self.omega_body))

    def rotation(self, m: TraySystem) -> np.ndarray:
        """``C`` (3, 3; world from tray) of model ``m`` at the start: ``exp(tilt) C_rest``."""
        return so3_exp(np.array(self.tilt_rotvec)) @ hanging_rotation(m)

    def state(self, m: TraySystem) -> np.ndarray:
        """The planner's pendulum state ``z = [vec(C) (column-major), omega (body)]`` (12,) of
        model ``m`` at the start."""
        return np.concatenate([self.rotation(m).ravel(order="F"), self.omega_body])

    def com_direction(self, m: TraySystem) -> tuple[np.ndarray, np.ndarray]:
        """The unit direction from the pivot to ``m``'s combined CoM (world frame) and its rate
        (1/s): the spherical pendulum's ``delta`` and ``delta_dot`` at the start."""
        c = np.asarray(m.combined_body.c, float)
        C = self.rotation(m)
        return C @ c / np.linalg.norm(c), C @ np.cross(self.omega_body, c) / np.linalg.norm(c)

    def across_speed(self, m: TraySystem, direction) -> float:
        """m/s: the amplitude of ``m``'s CoM speed (relative to the pivot) in its swing across the
        line of the move along ``direction`` (world xy), which no input along the move can stop
        (small-swing estimate: ``|c| sqrt((w0 th)^2 + th_dot^2)`` of the swing about the move's
        axis, ``w0`` the equivalent pendulum's frequency)."""
        d = np.array([*unit(direction), 0.0])
        c = np.asarray(m.combined_body.c, float)
        length = float(np.linalg.norm(c))
        delta, rate = self.com_direction(m)
        rest = hanging_rotation(m) @ c / length
        across = np.cross([0.0, 0.0, 1.0], d)
        theta = float((delta - rest) @ across)
        theta_dot = float(rate @ across)
        w0 = math.sqrt(GRAVITY / equivalent_length(m))
        return length * math.hypot(w0 * theta, theta_dot)

    def along(self, direction) -> "TrayStart":
        """This start with its swing across the move along ``direction`` (world xy) taken out (what
        a straight-line move can steer; the swing across it is left to a stabilizer): the tilt's
        component about the world axis ``d`` dropped, and of the CoM direction's rate the part
        across the move, the spin about the CoM direction kept.  The CoM direction is taken at
        rest straight down (an offset object's small turn at rest is neglected here)."""
        d = np.array([*unit(direction), 0.0])
        across = np.cross([0.0, 0.0, 1.0], d)
        down = np.array([0.0, 0.0, -1.0])
        tilt = np.array(self.tilt_rotvec)
        C = so3_exp(tilt)
        w = C @ np.array(self.omega_body)  # world frame
        delta = C @ down
        rate = np.cross(w, delta)
        rate = rate - (rate @ across) * across
        tilt = tilt - (tilt @ d) * d
        C2 = so3_exp(tilt)
        delta2 = C2 @ down
        w2 = np.cross(delta2, rate) + (w @ delta) * delta2
        return TrayStart(tuple(tilt), tuple(C2.T @ w2))

    def as_dict(self) -> dict:
        """The state file's fields (:func:`traydesign.planner.files.load_start`)."""
        return {"tilt_rotvec_rad": list(self.tilt_rotvec), "omega_body_radps": list(self.omega_body)}


REST = TrayStart()  #: the hanging rest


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


START_SCAN = 41  #: inputs :func:`start_margin` scans when its first two probes find no contact solution


def start_margin(system: TraySystem, start: TrayStart, direction, a_max: float, tol: float = 1e-6) -> float:
    """The best ``s*`` (N) any first input can give the object at the hanging tray's ``start``:
    the largest, over pivot accelerations ``a`` in ``[-a_max, a_max]`` along ``direction`` (world
    xy), of the contact SOCP's margin at the start state with the pivot at rest.  ``s*`` is
    concave in ``a`` (the optimal value of a concave maximisation whose constraints are affine in
    the wrench, which is affine in ``a``), so a golden-section search finds the maximum and a
    finite value below the required margin proves that no plan from ``start`` exists.  ``-inf``:
    the contact problem had no solution at any input tried (the search's and a scan of
    :data:`START_SCAN` inputs), which proves nothing: the concave function may be finite on an
    interval narrower than the scan's step."""
    geom = geometry(system, TrayKind.HANGING)
    solver, at = make_solver(geom), demand(system, TrayKind.HANGING)
    z, d3 = start.state(system), np.array([*unit(direction), 0.0])

    def s_at(a: float) -> float:
        w_obj, w_tot = at(z, np.zeros(3), a * d3)
        s = solver.solve(w_obj, w_tot).s_star
        return s if math.isfinite(s) else -math.inf

    lo, hi = -a_max, a_max
    r = (math.sqrt(5) - 1) / 2
    x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
    f1, f2 = s_at(x1), s_at(x2)
    best = -math.inf
    if f1 == f2 == -math.inf:  # both probes outside the (interval) domain: find a point inside it
        scan = [(s_at(a), a) for a in np.linspace(-a_max, a_max, START_SCAN)]
        best, a_best = max(scan)
        if best == -math.inf:
            return -math.inf
        step = 2 * a_max / (START_SCAN - 1)
        lo, hi = max(-a_max, a_best - step), min(a_max, a_best + step)
        x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
        f1, f2 = s_at(x1), s_at(x2)
    while hi - lo > tol * max(a_max, 1.0):
        if f1 < f2:
            lo, x1, f1 = x1, x2, f2
            x2 = lo + r * (hi - lo)
            f2 = s_at(x2)
        else:
            hi, x2, f2 = x2, x1, f1
            x1 = hi - r * (hi - lo)
            f1 = s_at(x1)
    return max(f1, f2, best, s_at(-a_max), s_at(a_max))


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
def simulate_model(m: TraySystem, accel: np.ndarray, h: float, d3: np.ndarray, substeps: int = 2,
                   start: TrayStart = REST) -> np.ndarray:
    """The pendulum states (n + 1, 12) of model ``m`` at the knots of the input ``accel`` (n,)
    along ``d3`` (world) on intervals of ``h`` s, from ``start``."""
    step = step_fn(m, substeps)
    z = start.state(m)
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
