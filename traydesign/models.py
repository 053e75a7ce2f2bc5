"""Symbolic CasADi models: the 3D pendulum with a moving pivot, the Newton-Euler wrench of one
body, and the spherical (2D) pendulum of the LQR design with its linearization.

Every model is built once as a named ``casadi.Function`` (numeric evaluation, Jacobians and
code generation all reuse it).  Numeric callers pass plain arrays and get ``casadi.DM`` back;
``np.asarray(...)`` or :func:`evaluate` turns outputs into numpy arrays.

Conventions: body frame at the pivot (see :mod:`traydesign.params`); ``C`` rotates body
vectors into the world frame; world z up, ``g = [0, 0, -9.81]``.
"""

from __future__ import annotations

import math
from functools import lru_cache

import casadi as ca
import numpy as np

from .params import G_WORLD, RigidBody, TraySystem

#: State of the spherical pendulum model (world frame): absement, pivot position, unit vector
#: from pivot to CoM, pivot velocity, rate of that unit vector.
STATE_NAMES_FULL = [f"{q}_{a}" for q in ("gamma", "r", "delta", "r_dot", "delta_dot") for a in "xyz"]
REDUCED_INDEX = [i for i, n in enumerate(STATE_NAMES_FULL) if not n.endswith("_z")]
STATE_NAMES = [STATE_NAMES_FULL[i] for i in REDUCED_INDEX]
INPUT_NAMES = ["u_x", "u_y"]
DELTA_HANGING = np.array([0.0, 0.0, -1.0])


def _G(p):
    """Wrench map of a force at point ``p``: ``G(p) f = [p x f; f]`` (paper: [-p^x, 1]^T)."""
    return ca.vertcat(ca.skew(p), ca.SX.eye(3))


def _ad(xi):
    w, v = xi[:3], xi[3:]
    z = ca.SX.zeros(3, 3)
    return ca.vertcat(ca.horzcat(ca.skew(w), z), ca.horzcat(ca.skew(v), ca.skew(w)))


def inverse_inertia(inertia: np.ndarray, rtol: float = 1e-9) -> np.ndarray:
    """(Pseudo-)inverse of an inertia about the pivot, shape (3, 3).

    A point-mass system has no inertia about the rope axis; the pseudo-inverse then gives the
    least-squares angular acceleration with no spin about that axis (the ``c^T omega = 0``
    assumption of the spherical pendulum) instead of dividing by zero.
    """
    return np.linalg.pinv(inertia, rcond=rtol)


@lru_cache(maxsize=64)
def pendulum3d(body: RigidBody) -> ca.Function:
    """3D pendulum with an accelerating pivot (paper eq. 3, with the combined body).

    Inputs: ``C`` (3x3, world from body), ``omega`` (3, body frame, rad/s), ``v`` (3, pivot
    velocity in body frame, m/s), ``u`` (3, pivot acceleration, world frame, m/s^2).
    Outputs: ``omega_dot`` (3, body frame, rad/s^2) and ``v_dot = C^T u - omega x v``
    (3, body frame, m/s^2).
    """
    C = ca.SX.sym("C", 3, 3)
    w = ca.SX.sym("omega", 3)
    v = ca.SX.sym("v", 3)
    u = ca.SX.sym("u", 3)
    inertia = ca.DM(body.inertia_pivot)
    rhs = ca.cross(ca.DM(body.h), C.T @ (ca.DM(G_WORLD) - u)) - ca.cross(w, inertia @ w)
    w_dot = ca.DM(inverse_inertia(body.inertia_pivot)) @ rhs
    v_dot = C.T @ u - ca.cross(w, v)
    return ca.Function("pendulum3d", [C, w, v, u], [w_dot, v_dot],
                       ["C", "omega", "v", "u"], ["omega_dot", "v_dot"])


@lru_cache(maxsize=64)
def newton_euler(body: RigidBody) -> ca.Function:
    """Wrench the surroundings must apply to ``body`` (besides gravity), body frame at the pivot.

    ``w = M xi_dot - ad(xi)^T M xi - m G(c) C^T g`` with ``w = [torque about pivot; force]``.
    Inputs: ``C`` (3x3), ``xi = [omega; v]`` (6, body frame), ``xi_dot`` (6, body frame).
    Output: ``w`` (6, body frame, N m and N).
    """
    C = ca.SX.sym("C", 3, 3)
    xi = ca.SX.sym("xi", 6)
    xi_dot = ca.SX.sym("xi_dot", 6)
    M = ca.DM(body.spatial_mass_matrix)
    w = M @ xi_dot - _ad(xi).T @ M @ xi - body.mass * _G(ca.DM(body.c)) @ (C.T @ ca.DM(G_WORLD))
    return ca.Function("newton_euler", [C, xi, xi_dot], [w], ["C", "xi", "xi_dot"], ["w"])


@lru_cache(maxsize=64)
def pendulum_energy(body: RigidBody) -> ca.Function:
    """Mechanical energy of the pendulum with a fixed pivot: ``0.5 w^T I w - (C h)^T g`` (J)."""
    C = ca.SX.sym("C", 3, 3)
    w = ca.SX.sym("omega", 3)
    e = 0.5 * w.T @ ca.DM(body.inertia_pivot) @ w - (C @ ca.DM(body.h)).T @ ca.DM(G_WORLD)
    return ca.Function("pendulum_energy", [C, w], [e], ["C", "omega"], ["E"])


# --------------------------------------------------------------------------- spherical pendulum
@lru_cache(maxsize=64)
def spherical(length: float) -> ca.Function:
    """Spherical pendulum in the delta parameterization (paper Sec. IV), world frame.

    ``x = [gamma, r, delta, r_dot, delta_dot]`` (15), ``u`` pivot acceleration (3, m/s^2);
    ``x_dot = [r, r_dot, delta_dot, u, -|delta_dot|^2 delta - delta^x delta^x (g - u) / l]``.
    """
    if not (np.isfinite(length) and length > 0):
        raise ValueError(f"length must be positive, got {length}")
    x = ca.SX.sym("x", 15)
    u = ca.SX.sym("u", 3)
    r, d, r_dot, d_dot = x[3:6], x[6:9], x[9:12], x[12:15]
    dx = ca.skew(d)
    d_ddot = -ca.dot(d_dot, d_dot) * d - dx @ dx @ (ca.DM(G_WORLD) - u) / length
    x_dot = ca.vertcat(r, r_dot, d_dot, u, d_ddot)
    return ca.Function("spherical", [x, u], [x_dot], ["x", "u"], ["x_dot"])


def rk4_step(f: ca.Function, x, u, h):
    """One classical Runge-Kutta step of ``x_dot = f(x, u)`` over ``h`` (s) with ``u`` held
    (symbolic or numeric arguments)."""
    k1 = f(x, u)
    k2 = f(x + h / 2 * k1, u)
    k3 = f(x + h / 2 * k2, u)
    k4 = f(x + h * k3, u)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def hanging_equilibrium() -> np.ndarray:
    """Full 15-state at the hanging equilibrium, pivot at the origin."""
    x = np.zeros(15)
    x[6:9] = DELTA_HANGING
    return x


def linearize(length: float) -> tuple[np.ndarray, np.ndarray]:
    """Jacobians ``A = df/dx`` (15x15) and ``B = df/du`` (15x3) at the hanging equilibrium."""
    f = spherical(length)
    x, u = ca.SX.sym("x", 15), ca.SX.sym("u", 3)
    xdot = f(x, u)
    jac = ca.Function("spherical_jac", [x, u], [ca.jacobian(xdot, x), ca.jacobian(xdot, u)],
                      ["x", "u"], ["A", "B"])
    A, B = jac(hanging_equilibrium(), np.zeros(3))
    return np.array(A), np.array(B)


def reduce(A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop every z component: ``A'`` (10x10), ``B'`` (10x2), state order :data:`STATE_NAMES`."""
    idx = np.array(REDUCED_INDEX)
    return A[np.ix_(idx, idx)], B[np.ix_(idx, [0, 1])]


def linearize_reduced(length: float) -> tuple[np.ndarray, np.ndarray]:
    """``A'`` (10x10) and ``B'`` (10x2) of the spherical pendulum of length ``length`` (m)."""
    return reduce(*linearize(length))


def controllability_rank(A: np.ndarray, B: np.ndarray) -> int:
    """Rank of ``[B, AB, ..., A^(n-1) B]`` (SVD, default numpy tolerance)."""
    n = A.shape[0]
    blocks = [B]
    for _ in range(n - 1):
        blocks.append(A @ blocks[-1])
    return int(np.linalg.matrix_rank(np.hstack(blocks)))


def model_length(system: TraySystem, which: str = "configured") -> float:
    """Length used by the spherical model: the configured ``l`` (paper) or pivot-to-combined-CoM."""
    if which == "configured":
        return system.length
    if which == "com":
        return float(np.linalg.norm(system.combined_body.c))
    raise ValueError(f"model_length: unknown choice {which!r} (use 'configured' or 'com')")


def evaluate(fn: ca.Function, *args) -> list[np.ndarray]:
    """Call ``fn`` numerically; outputs as flat numpy arrays (matrices keep their shape)."""
    out = fn(*args)
    out = out if isinstance(out, (list, tuple)) else [out]
    res = []
    for o in out:
        a = np.array(o)
        res.append(a.ravel() if 1 in a.shape else a)
    return res


@lru_cache(maxsize=64)
def contact_demand(tray: RigidBody, obj: RigidBody, rigidly_held: bool = False) -> ca.Function:
    """Shared motion of tray + object and the wrenches it demands, in one Function.

    Inputs: ``C`` (3x3), ``omega`` (3, body), ``v`` (3, pivot velocity, body), ``u`` (3, pivot
    acceleration, world).  Outputs: ``omega_dot`` and ``v_dot`` (body; from the combined 3D
    pendulum, or zero rotation when the tray is ``rigidly_held``), ``w_object`` (6, body: the
    wrench the tray's contacts must apply to the object) and ``w_total`` (6, body: the wrench
    the ropes or the holder must apply to tray + object together).
    """
    C = ca.SX.sym("C", 3, 3)
    w = ca.SX.sym("omega", 3)
    v = ca.SX.sym("v", 3)
    u = ca.SX.sym("u", 3)
    if rigidly_held:
        w_dot = ca.SX.zeros(3)
        v_dot = C.T @ u - ca.cross(w, v)
    else:
        w_dot, v_dot = pendulum3d(tray + obj)(C, w, v, u)
    xi, xi_dot = ca.vertcat(w, v), ca.vertcat(w_dot, v_dot)
    w_obj = newton_euler(obj)(C, xi, xi_dot)
    w_tot = w_obj + newton_euler(tray)(C, xi, xi_dot)
    return ca.Function("contact_demand", [C, w, v, u], [w_dot, v_dot, w_obj, w_tot],
                       ["C", "omega", "v", "u"], ["omega_dot", "v_dot", "w_object", "w_total"])


def hanging_rotation(system: TraySystem) -> np.ndarray:
    """Orientation ``C`` (3, 3, body to world) of the tray at rest: the combined CoM straight
    below the pivot, no yaw (the shortest rotation taking the CoM direction to world -z)."""
    from scipy.spatial.transform import Rotation

    c = system.combined_body.c
    rot, _ = Rotation.align_vectors([[0.0, 0.0, -1.0]], [c / np.linalg.norm(c)])
    return rot.as_matrix()


# --------------------------------------------------------------------------- rotations and swing angles
def so3_exp(phi: np.ndarray) -> np.ndarray:
    """Rotation matrix ``exp(phi^x)`` (Rodrigues' closed form); ``phi`` shape (3,), rad.

    ``exp(K) = 1 + a K + b K^2`` with ``a = sin(th)/th``, ``b = (1 - cos th)/th^2`` written as
    ``2 sin^2(th/2)/th^2`` (no cancellation for small angles) and ``K^2 = phi phi^T - th^2 1``;
    scalar arithmetic, one array allocation (this runs every simulation step).
    """
    x, y, z = np.asarray(phi, dtype=float).ravel().tolist()
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:  # Taylor terms: exact to round-off below 1e-6 rad
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    elif not th2 < math.inf:  # a diverged state: propagate NaN rather than raise from math.sin
        return np.full((3, 3), math.nan)
    else:
        th = math.sqrt(th2)
        sh = math.sin(0.5 * th)
        a, b = math.sin(th) / th, 2.0 * sh * sh / th2
    bx, by, bz = b * x, b * y, b * z
    bxy, bxz, byz = bx * y, bx * z, by * z
    ax, ay, az = a * x, a * y, a * z
    return np.array([1.0 - by * y - bz * z, bxy - az, bxz + ay,
                     bxy + az, 1.0 - bx * x - bz * z, byz - ax,
                     bxz - ay, byz + ax, 1.0 - bx * x - by * y]).reshape(3, 3)


def so3_log(C: np.ndarray) -> np.ndarray:
    """Rotation vector(s) of ``C`` (3, 3) or (N, 3, 3), rad: the inverse of :func:`so3_exp`."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(C).as_rotvec()


def so3_exp_rows(rotvecs: np.ndarray) -> np.ndarray:
    """:func:`so3_exp` of every row of ``rotvecs`` (N, 3), rad: shape (N, 3, 3)."""
    return np.array([so3_exp(v) for v in rotvecs]) if len(rotvecs) else np.zeros((0, 3, 3))


def tray_tilt_rad(C_world_tray: np.ndarray) -> np.ndarray:
    """Tilt of the tray, rad: the angle between the tray's normal (body z) and world z, for
    orientations ``C_world_tray`` (..., 3, 3, tray body to world); shape (...).

    ``arccos(C[2, 2])``: 0 for a level tray whatever its yaw.  Not the swing of the CoM or of the
    rope line (:func:`com_swing_rad`, :func:`tray_line_swing_rad`), which differ from it when the
    combined CoM is off the tray's axis.
    """
    return np.arccos(np.clip(np.asarray(C_world_tray)[..., 2, 2], -1.0, 1.0))


def _down_angle(d: np.ndarray):
    """Angle (rad) of the direction ``d`` (..., 3, world) from straight down (world -z).  One
    vector is evaluated in scalar arithmetic (NaN for a zero vector), a stack vectorized; the
    two agree to round-off (amplified by the arccos near zero angle, to about 1e-8 rad)."""
    if d.ndim == 1:
        n = float(np.linalg.norm(d))
        return math.acos(max(-1.0, min(1.0, -d[2] / n))) if n > 0 else math.nan
    return np.arccos(np.clip(-d[..., 2] / np.linalg.norm(d, axis=-1), -1.0, 1.0))


def com_swing_rad(C_world_body: np.ndarray, c_body: np.ndarray):
    """Swing of a pendulum's CoM, rad: the angle between the pivot-to-CoM direction ``C c``
    (world frame) and straight down, for orientations ``C_world_body`` ((3, 3) or (N, 3, 3),
    body to world) and the CoM ``c_body`` (3, body frame at the pivot, m); a float for one
    orientation, shape (N,) for a stack.  Zero at the hanging equilibrium
    (:func:`hanging_rotation`) whatever the object's offset."""
    return _down_angle(np.asarray(C_world_body, dtype=float) @ np.asarray(c_body, dtype=float))


def tray_line_swing_rad(r_tray_world: np.ndarray, r_pivot_world: np.ndarray):
    """Swing of the tray as a camera or motion capture sees it, rad: the angle between the line
    from the pivot to the tray body's CoM and straight down, for positions ``r_tray_world`` and
    ``r_pivot_world`` ((3,) or (N, 3), world frame, m); a float for one pair (NaN if the two
    coincide), shape (N,) for a series."""
    return _down_angle(np.asarray(r_tray_world, dtype=float) - np.asarray(r_pivot_world, dtype=float))
