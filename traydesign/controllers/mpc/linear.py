"""The linear MPC controller (:class:`LinearMPC`) and its constructors.

:attr:`LinearMPC.step` is a ``casadi.Function`` mapping the measurement and the controller
state to the input and the next state; it contains CasADi's ``daqp`` conic call (its set-up
redone at every call) and is the reference the code generator is checked against
(:mod:`traydesign.codegen.mpc_law`).  The controller itself (``__call__``, :meth:`control`)
solves the same QP on a persistent daqp workspace per instance (:mod:`.workspace`): set up
once, then per step only the gradient and the bounds are updated and the solve is hot-started
from the previous active set, with a cold retry and the LQR fallback.

Scheduled mode (option, ``quiet_q_diag`` + ``blend``): a second QP with near-rest weights is
solved each step and the two commands blended by a smoothstep of the measured swing amplitude
between ``a0`` (3x its noise RMS at rest) and ``a1 = 2 a0``
(:func:`~.tuning.blend_amplitudes`) -- for fast weights too noisy near rest.
"""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import casadi as ca
import numpy as np

from ...params import GRAVITY, TraySystem
from ..base import Observation, saturate
from ..lqr import measured_state
from .qp import CondensedQP, MPCConfig, build_qp, default_blocks, shear_model
from .workspace import QPWorkspace

#: the designs built in this process, by configuration: a study builds the same MPC for hundreds of
#: runs, and a design (condensation, Riccati, two CasADi Functions) costs ~40 ms; the workspaces,
#: which hold a controller's solver state, stay per instance
_DESIGNS: dict[bytes, tuple] = {}
_MAX_DESIGNS = 32


def _conic_options(plugin: str) -> dict:
    """Quiet, tight settings; a failed solve returns its point (``error_on_fail`` off) and the
    controller checks ``solver.stats()``."""
    base = {"error_on_fail": False}
    if plugin == "osqp":
        return base | {"osqp": {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000,
                                "polish": True}}
    if plugin == "qrqp":
        return base | {"print_iter": False, "print_header": False, "print_info": False}
    if plugin == "highs":
        return base | {"highs": {"output_flag": False}}
    if plugin == "qpoases":
        return base | {"printLevel": "none"}
    return base


class LinearMPC:
    """The MPC controller; plugs into the simulator like the LQR.

    ``u = MPC(x')`` with ``x' = [gamma, r - r_d, delta, r_dot, delta_dot]`` (xy parts, as
    :meth:`traydesign.controllers.lqr.LQRController.state_vector`), then saturated to
    ``a_max``.  The target ``r_d`` is ``target_world`` or the pivot position at the first call
    after :meth:`reset`.  ``u_ref``: an optional reference controller whose command the MPC
    filters (safety-filter mode, ``cfg.input_weight_ref > 0``).

    Scheduled mode (``cfg.quiet_q_diag`` set): a second QP with the near-rest ("quiet")
    weights is solved too and the command is ``w u + (1 - w) u_quiet`` with ``w`` a smoothstep
    of the measured swing amplitude ``a = sqrt(|delta_xy|^2 + |delta_dot_xy|^2 / omega^2)``
    between ``cfg.blend = (a0, a1)`` (rad): the quiet QP alone below ``a0``, the primary above
    ``a1``.  Both QPs share the constraints, so the blend satisfies the hard input bound too.

    Attributes
    ----------
    step : casadi.Function
        ``(meas[8], gamma[2], target[2], u_ref[2]) -> (u[2], gamma_next[2])``, ``meas =
        [r_pivot_xy, v_pivot_xy, delta_xy, delta_dot_xy]`` (world frame); the QP solve inside.
    law : casadi.Function
        ``(x0[nx], u_ref[2]) -> u[2]``: the command (QP solve(s) and blend) at the MPC state.
    solver : casadi.Function
        The conic solver of the (primary) condensed QP (``h, g, a, lba, uba, lbx, ubx -> x, ...``).
    quiet_qp, quiet_solver : the quiet QP and its solver (scheduled mode), else ``None``.
    workspace, quiet_workspace : QPWorkspace
        The persistent daqp workspaces the controller solves on (``quiet_workspace`` in
        scheduled mode, else ``None``); they equal :attr:`law` to ~1e-11.
    """

    def __init__(self, cfg: MPCConfig, target_world=None, u_ref=None, name: str = "mpc"):
        self.cfg, self.name = cfg, name
        key = pickle.dumps(cfg)
        design = _DESIGNS.get(key)
        if design is None:
            design = self._design()
            if len(_DESIGNS) >= _MAX_DESIGNS:
                _DESIGNS.pop(next(iter(_DESIGNS)))
            _DESIGNS[key] = design
        (self.qp, self.model, self.solver, self.quiet_qp, self.quiet_model, self.quiet_solver, self.law,
         self.step, self._blend_fn) = design
        daqp_ = cfg.plugin == "daqp"  # other plugins: the CasADi law at every call
        budget = cfg.iter_budget
        self.workspace = QPWorkspace(self.qp, budget) if daqp_ else None
        self.quiet_workspace = QPWorkspace(self.quiet_qp, budget) if daqp_ and self.quiet_qp is not None else None
        self._fixed_target = None if target_world is None else np.asarray(target_world, float)[:2]
        self.u_ref = u_ref
        self.reset()

    def _design(self) -> tuple:
        """What a configuration fixes: both QPs, their conic solvers and the law and step Functions."""
        cfg = self.cfg
        self.qp, self.model = build_qp(cfg)
        self.solver = self._conic("mpc_qp", self.qp)
        self.quiet_qp = self.quiet_model = self.quiet_solver = self._blend_fn = None
        if cfg.quiet_q_diag is not None:
            qcfg = replace(cfg, q_diag=cfg.quiet_q_diag, quiet_q_diag=None, blend=None)
            self.quiet_qp, self.quiet_model = build_qp(qcfg)
            self.quiet_solver = self._conic("mpc_qp_quiet", self.quiet_qp)
        self.law = self._build_law()
        self.step = self._build_step()
        return (self.qp, self.model, self.solver, self.quiet_qp, self.quiet_model, self.quiet_solver, self.law,
                self.step, self._blend_fn)

    def _conic(self, name: str, qp: CondensedQP) -> ca.Function:
        return ca.conic(name, self.cfg.plugin, {"h": ca.DM(qp.H).sparsity(), "a": ca.DM(qp.A).sparsity()},
                        _conic_options(self.cfg.plugin))

    # -- CasADi pieces ----------------------------------------------------------------
    def qp_arguments(self, x0: np.ndarray, quiet: bool = False) -> dict:
        """Numeric QP data for the MPC state ``x0`` (with ``u_ref`` appended in filter mode);
        ``quiet``: of the quiet QP."""
        qp = self.quiet_qp if quiet else self.qp
        x0 = np.asarray(x0, float)
        return {"h": qp.H, "g": qp.G @ x0 + qp.g0, "a": qp.A, "lba": np.full(len(qp.b0), -np.inf),
                "uba": qp.b0 + qp.Bx @ x0, "lbx": qp.lbx, "ubx": qp.ubx}

    def solve(self, x0: np.ndarray, quiet: bool = False) -> tuple[np.ndarray, dict]:
        """Solve the (primary, or ``quiet``) QP at ``x0``: the decision vector ``z`` and the stats."""
        solver = self.quiet_solver if quiet else self.solver
        sol = solver(**self.qp_arguments(x0, quiet))
        return np.asarray(sol["x"]).ravel(), dict(solver.stats())

    @property
    def swing_omega(self) -> float:
        """Swing frequency (rad/s) of the amplitude in the blend: ``cfg.swing_omega`` or ``sqrt(g / l)``."""
        return self.cfg.swing_omega if self.cfg.swing_omega is not None else math.sqrt(GRAVITY / self.cfg.length)

    def blend_weight(self, x0: np.ndarray) -> float:
        """Weight ``w`` of the primary QP at the MPC state ``x0`` (1 without scheduling)."""
        return float(self._blend_fn(x0)) if self.quiet_qp is not None else 1.0

    def _blend_expr(self, x0):
        o = 2 if self.cfg.integral else 0
        a = ca.sqrt(ca.sumsqr(x0[o + 2:o + 4]) + ca.sumsqr(x0[o + 6:o + 8]) / self.swing_omega ** 2)
        a0, a1 = self.cfg.blend
        sgm = ca.fmin(ca.fmax((a - a0) / (a1 - a0), 0), 1)
        return sgm * sgm * (3 - 2 * sgm)

    def _build_law(self) -> ca.Function:
        cfg = self.cfg
        nx = self.qp.nx
        x0, uref = ca.SX.sym("x0", nx), ca.SX.sym("u_ref", 2)
        p = ca.vertcat(x0, uref) if cfg.input_weight_ref > 0 else x0

        def first_move(qp, solver):
            sol = solver(h=ca.DM(qp.H), g=ca.DM(qp.G) @ p + ca.DM(qp.g0), a=ca.DM(qp.A),
                         lba=ca.DM.ones(len(qp.b0)) * -ca.inf, uba=ca.DM(qp.b0) + ca.DM(qp.Bx) @ p,
                         lbx=ca.DM(qp.lbx), ubx=ca.DM(qp.ubx))
            return sol["x"][0:2]

        u = first_move(self.qp, self.solver)
        if self.quiet_qp is not None:
            w = self._blend_expr(x0)
            self._blend_fn = ca.Function("mpc_blend", [x0], [w], ["x0"], ["w"])
            u = w * u + (1 - w) * first_move(self.quiet_qp, self.quiet_solver)
        return ca.Function("mpc_law", [x0, uref], [u], ["x0", "u_ref"], ["u"])

    def _build_step(self) -> ca.Function:
        cfg = self.cfg
        meas, gamma, target, uref = ca.SX.sym("meas", 8), ca.SX.sym("gamma", 2), ca.SX.sym("target", 2), \
            ca.SX.sym("u_ref", 2)
        e = meas[0:2] - target
        x_full = ca.vertcat(gamma, e, meas[4:6], meas[2:4], meas[6:8])
        x0 = x_full if cfg.integral else x_full[2:]
        u = self.law(x0, uref)
        g_next = ca.fmin(ca.fmax(gamma + cfg.dt * e, -cfg.gamma_max), cfg.gamma_max)
        return ca.Function("mpc_step", [meas, gamma, target, uref], [u, g_next],
                           ["meas", "gamma", "target", "u_ref"], ["u", "gamma_next"])

    def control(self, x0: np.ndarray, u_ref=(0.0, 0.0)) -> np.ndarray:
        """The command (2,) at the MPC state ``x0``, not saturated: the :attr:`law` solved on the
        persistent workspaces (hot start, cold retry; the unconstrained law ``-K x0`` if the
        result is not finite)."""
        x0 = np.asarray(x0, float)
        if self.workspace is None:
            return self.control_reference(x0, u_ref)
        p = np.concatenate([x0, np.asarray(u_ref, float)[:2]]) if self.cfg.input_weight_ref > 0 else x0
        u = self._first_move(self.workspace, self.model, p, x0)
        if self.quiet_workspace is not None:
            w = self._blend_weight_np(x0)
            u = w * u + (1 - w) * self._first_move(self.quiet_workspace, self.quiet_model, p, x0)
        return u if np.all(np.isfinite(u)) else -self.model["K"] @ x0

    def _first_move(self, ws: QPWorkspace, model: dict, p: np.ndarray, x0: np.ndarray) -> np.ndarray:
        z, _ = ws.solve(p)
        # a solve stopped at the iteration budget is no answer yet: the unconstrained law for this
        # step, as the generated step does (a failed solve's point is kept: the caller checks it)
        return -model["K"] @ x0 if ws.stopped else z[:2]

    def control_reference(self, x0: np.ndarray, u_ref=(0.0, 0.0)) -> np.ndarray:
        """:meth:`control` through the CasADi :attr:`law` (daqp set up from scratch at every call):
        the reference the workspaces are checked against, and the path timed beside them."""
        x0 = np.asarray(x0, float)
        u = np.asarray(self.law(x0, np.asarray(u_ref, float))).ravel()
        return u if np.all(np.isfinite(u)) else -self.model["K"] @ x0

    def _blend_weight_np(self, x0: np.ndarray) -> float:
        """:meth:`_blend_expr` in numpy (the same smoothstep, without a CasADi call)."""
        o = 2 if self.cfg.integral else 0
        a = math.sqrt(float(x0[o + 2:o + 4] @ x0[o + 2:o + 4]) + float(x0[o + 6:o + 8] @ x0[o + 6:o + 8])
                      / self.swing_omega ** 2)
        a0, a1 = self.cfg.blend
        sgm = min(max((a - a0) / (a1 - a0), 0.0), 1.0)
        return sgm * sgm * (3 - 2 * sgm)

    # -- controller protocol ---------------------------------------------------------------
    def reset(self) -> None:
        self.gamma = np.zeros(2)
        self.target = self._fixed_target
        for ws in (getattr(self, "workspace", None), getattr(self, "quiet_workspace", None)):
            if ws is not None:
                ws.reset()
        if self.u_ref is not None:
            self.u_ref.reset()

    @staticmethod
    def measurement(obs: Observation) -> np.ndarray:
        """``[r_pivot_xy, v_pivot_xy, delta_xy, delta_dot_xy]`` (8,) from an observation."""
        delta, delta_dot = measured_state(obs)
        return np.concatenate([np.asarray(obs.r_pivot_world)[:2], np.asarray(obs.v_pivot_world)[:2], delta[:2],
                               delta_dot[:2]])

    def state_vector(self, obs: Observation) -> np.ndarray:
        """The MPC state ``x0`` at ``obs`` (does not advance the integral)."""
        m = self.measurement(obs)
        tgt = m[:2] if self.target is None else self.target
        x = np.concatenate([self.gamma, m[:2] - tgt, m[4:6], m[2:4], m[6:8]])
        return x if self.cfg.integral else x[2:]

    def __call__(self, t: float, obs: Observation) -> np.ndarray:
        m = self.measurement(obs)
        if self.target is None:
            self.target = m[:2].copy()
        uref = np.zeros(2) if self.u_ref is None else np.asarray(self.u_ref(t, obs), float)[:2]
        x0 = np.concatenate([self.gamma, m[:2] - self.target, m[4:6], m[2:4], m[6:8]])
        x0 = x0 if self.cfg.integral else x0[2:]
        u = self.control(x0, uref)  # what self.step computes, on the persistent workspaces
        cfg = self.cfg
        self.gamma = np.clip(self.gamma + cfg.dt * (m[:2] - self.target), -cfg.gamma_max, cfg.gamma_max)
        return saturate(np.array([u[0], u[1], 0.0]), cfg.a_max)


def make_mpc(length: float, target_world=None, system: TraySystem | None = None, friction: bool = False,
             s_min: float = 0.0, **kwargs) -> LinearMPC:
    """An MPC with model length ``length`` (m); ``friction=True`` adds the surrogate of
    ``system`` (required then) keeping the linear ``s*`` estimate above ``s_min`` (N)."""
    fm = None
    if friction:
        if system is None:
            raise ValueError("system is required for the friction constraint")
        fm = shear_model(system)
    return LinearMPC(MPCConfig(length=length, friction=fm, s_min=s_min, **kwargs), target_world)


def gravity_period(length: float) -> float:
    """``2 pi sqrt(l / g)`` (s), for horizons expressed in swing periods."""
    return 2 * math.pi * math.sqrt(length / GRAVITY)


def make_safety_filter(system: TraySystem, reference, length: float | None = None, a_max: float = 1.0,
                       s_min: float = 0.03, horizon: float = 2.0, dt: float = 0.04, weight: float = 100.0,
                       q: float = 1e-3, v_max: float = 10.0) -> LinearMPC:
    """Friction-aware MPC as a safety filter on the command of ``reference`` (a controller).

    Minimizes ``weight ||u_0 - u_ref||^2`` plus a light LQR-type cost (``q``, no integral) under
    ``||u|| <= a_max`` and the friction surrogate ``s*_lin >= s_min`` (N) over the horizon: the
    reference passes unchanged while every predicted margin stays positive.  ``length``
    defaults to the system's configured length.
    """
    n_steps = int(round(horizon / dt))
    cfg = MPCConfig(length=system.length if length is None else length, dt=dt, horizon=horizon, q=q,
                    a_max=a_max, v_max=v_max, friction=shear_model(system), s_min=s_min, integral=False,
                    blocks=default_blocks(n_steps), input_weight_ref=weight)
    return LinearMPC(cfg, u_ref=reference, name="safety-filter")

