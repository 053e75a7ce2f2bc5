"""The rigid-object engine: the tray + object with a contact-force SOCP at every step (paper Sec. VI).

:class:`Plant` implements :class:`traydesign.engine.PlantProtocol`; :func:`simulate` builds one
and runs it with :func:`traydesign.engine.run`.  Each step: the controller gives the pivot
acceleration ``u`` (world frame); the combined 3D-pendulum model gives the shared spatial
acceleration; the friction-margin problem (:mod:`traydesign.contact`) gives ``s*``; then the
semi-implicit Lie-Euler scheme::

    r_dot += dt u,   r += dt r_dot,   omega += dt omega_dot,   C = C exp(dt omega^x)

keeps ``C`` on SO(3).  Modes: ``hanging`` (the pendulum), ``static`` (the tray rigidly held:
``C = 1``, ``omega = 0``) and ``point-mass`` (hanging, tray and object as point masses at the
centre of the tray's top surface: the paper's limiting case, no shear for any ``u``).
"""

from __future__ import annotations

from typing import Any, Callable

import casadi as ca
import numpy as np

from . import limits
from .contact import SOLVER_ERROR, ContactGeometry, make_solver
from .controllers.base import Controller
from .engine import Channel, PlantState, SimResult, StepOutput, run
from .models import contact_demand, so3_exp
from .params import TraySystem, skew

MODES = ("hanging", "static", "point-mass")
_ZERO3 = np.zeros(3)  # the angular acceleration of a rigidly held tray (never written)


def lie_euler_step(r: np.ndarray, r_dot: np.ndarray, C: np.ndarray, omega: np.ndarray, u: np.ndarray,
                   omega_dot: np.ndarray, dt: float, rotate: bool = True):
    """One semi-implicit Lie-Euler step (paper Sec. VI); returns new arrays, inputs untouched.

    ``r_dot += dt u``, ``r += dt r_dot``, ``omega += dt omega_dot``, ``C = C exp(dt omega^x)``
    (the updated velocities are used, which makes it semi-implicit; the exponential keeps ``C``
    on SO(3)).  ``r``, ``r_dot``, ``u``: pivot, world frame (m, m/s, m/s^2); ``C`` (3, 3) world
    from body; ``omega``, ``omega_dot``: body frame (rad/s, rad/s^2).  ``rotate=False`` (the
    rigidly held tray) leaves ``C`` and ``omega`` as they are.

    Returns
    -------
    r, r_dot, C, omega
    """
    r_dot = r_dot + dt * u
    r = r + dt * r_dot
    if rotate:
        omega = omega + dt * omega_dot
        C = C.dot(so3_exp(dt * omega))  # ndarray.dot: half the call overhead of @ on 3x3
    return r, r_dot, C, omega


class Plant:
    """The tray + object as the simulator integrates it: bodies, contact geometry, the contact
    solver and the compiled-once ``contact_demand`` Function for one system and mode; the
    rigid-object engine of :class:`traydesign.engine.PlantProtocol` (its state: the pivot
    ``r``, ``r_dot`` (world), the tray's ``C`` and ``omega`` (tray frame)).

    Each :meth:`step` records ``s_star`` (the friction margin, N) and the contact solution
    ``[f_contact (3 n_c, tray frame), tensions (n_a)]`` (N; NaN where no solve succeeded), and
    violates the rigid model when ``s* < 0``.

    The demand Function is evaluated through CasADi's buffer interface: its one flat input
    ``z = [C (column-major, 9), omega (3), r_dot (3, pivot velocity, world), u (3)]`` and output
    ``[omega_dot, v_dot, w_object, w_total]`` (18) live in preallocated numpy arrays, so a call
    costs about a microsecond instead of the ~20 us of a ``DM`` round trip.
    """

    def __init__(self, system: TraySystem, mode: str = "hanging", solver: str = "clarabel",
                 cone: str = "soc", facets: int = 8):
        if mode not in MODES:
            raise ValueError(f"mode: unknown mode {mode!r} (choose from {', '.join(MODES)})")
        self.system, self.mode, self.solver_name = system, mode, solver
        if mode == "point-mass" and (system.obj.offset_x or system.obj.offset_y):
            # the limit puts the object at the tray centre; contacts around an offset base would
            # carry a moment that no point mass exerts
            raise ValueError("offset: the point-mass limit puts tray and object at the tray's centre, so an object "
                             "offset has no meaning there (drop the offset or the point-mass mode)")
        if mode == "point-mass":
            tray, obj = system.point_mass_bodies()
        else:
            tray, obj = system.tray_body, system.object_body
        self.tray_body, self.object_body = tray, obj
        self.static = mode == "static"
        anchors = None if self.static else system.anchor_points_body
        self.geometry = ContactGeometry(system.contact_points_body, anchors, system.mu, cone, facets)
        self.contact = make_solver(self.geometry, solver)
        fn = contact_demand(tray, obj, rigidly_held=self.static)
        z = ca.SX.sym("z", 18)
        C = ca.reshape(z[:9], 3, 3)
        outs = fn(C, z[9:12], C.T @ z[12:15], z[15:18])  # the model wants v in the body frame
        self._demand = ca.Function("demand_flat", [z], [ca.vertcat(*outs)], ["z"], ["out"])
        self._z, self._out = np.zeros(18), np.zeros(18)
        self._zC = self._z[:9].reshape(3, 3, order="F")  # a view: writing C fills z[:9]
        self._buf, self._eval = self._demand.buffer()
        self._buf.set_arg(0, memoryview(self._z))
        self._buf.set_res(0, memoryview(self._out))
        self.c_tray = tray.c
        # C [c, -c^x] gives the tray offset C c and the map omega -> C (omega x c) in one product
        self._kin = np.column_stack([self.c_tray, -skew(self.c_tray)])
        self.stepped = (Channel("s_star", (), np.nan), Channel("contact", (self.geometry.n_forces,), np.nan))
        self.reset(None, None)

    engine = "traydesign"
    observed: tuple[Channel, ...] = ()
    keeps_matrices = False  #: the record is the rotation vectors (3 numbers a sample)

    def __getstate__(self):  # rebuilt from its arguments in another process
        return {"args": (self.system, self.mode, self.solver_name, self.geometry.cone, self.geometry.facets)}

    def __setstate__(self, state):
        self.__init__(*state["args"])

    def eval_demand(self, C: np.ndarray, omega: np.ndarray, r_dot: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The demand at one state into the plant's output buffer, shape (18,):
        ``[omega_dot (3), v_dot (3), w_object (6), w_total (6)]`` (body frame), for ``C``
        (3, 3), ``omega`` (3, body), ``r_dot`` (3, pivot velocity, world frame) and ``u`` (3,
        world).  The buffer is overwritten by the next call: copy what must outlive it."""
        z = self._z
        self._zC[...] = C
        z[9:12] = omega
        z[12:15] = r_dot
        z[15:18] = u
        self._eval()
        return self._out

    def demand(self, C: np.ndarray, omega: np.ndarray, v_body: np.ndarray, u: np.ndarray):
        """``omega_dot``, ``v_dot`` (body), ``w_object``, ``w_total`` (body) at one state: copies.

        ``C`` (3, 3) world from body; ``omega`` (3, body, rad/s); ``v_body`` pivot velocity in
        the body frame (m/s); ``u`` pivot acceleration, world frame (m/s^2).
        """
        C = np.asarray(C, dtype=float)
        out = self.eval_demand(C, omega, C @ np.asarray(v_body, dtype=float), u).copy()
        return out[0:3], out[3:6], out[6:12], out[12:18]

    def tray_state(self, r, r_dot, C, omega):
        """Tray-CoM position and velocity, world frame: ``r + C c``, ``r_dot + C (omega x c)``."""
        P = C.dot(self._kin)
        return r + P[:, 0], r_dot + P[:, 1:].dot(omega)

    # -- the engine protocol (traydesign.engine) ----------------------------------------
    def prepare(self, dt: float, n_steps: int) -> None:
        """``dt`` must resolve the swing (:func:`check_dt_resolves_swing`)."""
        check_dt_resolves_swing(self.system, self.mode, dt)

    def reset(self, initial_rotvec: np.ndarray | None, initial_omega_body: np.ndarray | None,
              rest_rotvec: np.ndarray | None = None) -> None:
        """The pivot at the origin at rest; ``C = exp(initial_rotvec) exp(rest_rotvec)`` (either
        factor 1 when not given), ``omega = initial_omega_body`` (default 0); a static tray
        stays level and at rest.  (The rigid model needs no settling: any orientation is a
        start.)"""
        rotate = not self.static
        self.r, self.r_dot = np.zeros(3), np.zeros(3)
        C = None if rest_rotvec is None else so3_exp(rest_rotvec)
        if initial_rotvec is not None:
            C = so3_exp(initial_rotvec) if C is None else so3_exp(initial_rotvec) @ C
        self.C = C if (C is not None and rotate) else np.eye(3)
        self.omega = initial_omega_body if (initial_omega_body is not None and rotate) else np.zeros(3)
        self.solver_errors, self.first_solver_error = 0, None

    def observe(self) -> PlantState:
        r, rd, C, w = self.r, self.r_dot, self.C, self.omega
        r_tray, v_tray = self.tray_state(r, rd, C, w)
        return PlantState(r, rd, C, w, r_tray, v_tray)

    def step(self, t: float, u_world: np.ndarray, dt: float) -> StepOutput:
        """The demand and the friction-margin problem at the current state, then one
        :func:`lie_euler_step`."""
        r, rd, C, w = self.r, self.r_dot, self.C, self.omega
        out = self.eval_demand(C, w, rd, u_world)
        s, x, status, msg = self.contact.solve_raw(out[6:12], out[12:18])
        if x is None and status == SOLVER_ERROR:
            self.solver_errors += 1
            if self.first_solver_error is None:
                self.first_solver_error = f"t = {t:g} s: {msg}"
        rotate = not self.static
        self.r, self.r_dot, self.C, self.omega = lie_euler_step(r, rd, C, w, u_world,
                                                                out[0:3] if rotate else _ZERO3, dt, rotate)
        return StepOutput((s, x), s < 0)

    def describe(self) -> dict[str, Any]:
        return {"solver": self.solver_name, "cone": self.geometry.cone, "facets": int(self.geometry.facets),
                "solver_errors": self.solver_errors, "first_solver_error": self.first_solver_error}

    def fields(self, recorded: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        X, nc = recorded["contact"], self.geometry.n_c
        return {"s_star": recorded["s_star"], "f_contact": X[:, : 3 * nc].reshape(len(X), nc, 3),
                "tensions": X[:, 3 * nc:]}


def check_dt_resolves_swing(system: TraySystem, mode: str, dt: float) -> None:
    """``ValueError`` unless ``dt`` takes at least :data:`traydesign.limits.STEPS_PER_SWING` steps
    per small-swing period of ``system`` (the shorter of the compound and the simple pendulum's);
    a rigidly held tray (``mode='static'``) does not swing."""
    if mode != "static":
        limits.check_resolves("dt", dt, system.swing_period(), limits.STEPS_PER_SWING)


def simulate(system: TraySystem, controller: Controller, duration: float = 16.0, dt: float = 0.01,
             mode: str = "hanging", solver: str = "clarabel", *, initial_rotvec: np.ndarray | None = None,
             initial_omega_body: np.ndarray | None = None, rest_rotvec: np.ndarray | None = None,
             target_world: np.ndarray | None = None,
             stop_on_violation: bool = False, progress: Callable[[int, int], None] | None = None,
             meta: dict[str, Any] | None = None) -> SimResult:
    """Run ``controller`` on a new :class:`Plant` of ``system`` in ``mode`` with the contact
    ``solver`` (``'clarabel'``, the fast path, or ``'cvxpy'``, the reference) for ``duration`` s
    with step ``dt``: :func:`traydesign.engine.run` (see it for the other arguments).  To reuse a
    built plant, or for the pyramid friction cone, build the :class:`Plant` and call ``run``.

    ``mode``: ``'hanging'``, ``'static'`` or ``'point-mass'``.  ``stop_on_violation``: stop
    after the first step with ``s* < 0`` (the object would start to slide, so the rigid model
    is no longer valid).
    """
    return run(Plant(system, mode, solver), controller, duration, dt, initial_rotvec=initial_rotvec,
               initial_omega_body=initial_omega_body, rest_rotvec=rest_rotvec, target_world=target_world,
               stop_on_violation=stop_on_violation, progress=progress, meta=meta)
