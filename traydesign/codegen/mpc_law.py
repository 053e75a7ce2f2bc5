"""The scoreboard's MPC (:class:`traydesign.controllers.mpc.LinearMPC`) as a code-generation law.

The law is what :attr:`LinearMPC.step` computes, re-expressed on the codegen error state::

    (x[10] in STATE_NAMES order, z[0], mode) -> (u[2], z_next[0], status)

``LinearMPC.step`` takes ``meas = [r_pivot_xy, v_pivot_xy, delta_xy, delta_dot_xy]``,
``gamma`` and ``target`` and forms ``x' = [gamma, r_pivot - target, delta, r_dot,
delta_dot]`` -- exactly the codegen ``x`` (the step already subtracts the target and
integrates ``gamma``, as for the LQR).  The law here solves the same condensed QP (the
MPC's own ``mpc.qp`` data) with the same parameter ``p = x'`` (``x'[2:]`` without the
integral) in the QP module (:mod:`.qp_module`: a persistent daqp workspace, hot-started per
step; a third input ``mode`` says whether to solve and whether to set the workspace up again
first), and adds what a deployed step needs:

* a *certificate* of the solver's answer: every entry finite and every constraint of the
  condensed QP satisfied within :data:`CERT_TOL` (scaled by the row norm).  daqp is a dual
  active-set method: its iterates are dual feasible and complementary, and only primal
  feasibility is missing before the optimum, so this check is a KKT check.  It is computed
  inside the Function, so the Python and the compiled step decide identically;
* the fallback when the certificate fails: the MPC's own discrete LQR gain ``u = -K p``
  (the unconstrained MPC solution, what ``LinearMPC.__call__`` falls back to), with the
  status bit :data:`traydesign.codegen.step.STATUS_QP_FAILED`.

In the MPC's scheduled mode (a second, "quiet" QP blended in by the swing amplitude, when
``mpc.quiet_qp`` is set) each QP gets its own certificate and fallback (``mpc.quiet_model["K"]``)
and the two first moves are blended with the MPC's own weight Function, as
``LinearMPC.law`` does.

The QP part is an MX Function (its matrices stay constant arrays in the generated C, so
nothing is copied per step); the wrapper is SX, so the step around it stays SX and calls
it once.  :func:`check_against_step` compares the law (solving from scratch) with
``LinearMPC.step`` itself (CasADi's daqp conic), and :func:`mpc_law` refuses to generate a law
that differs from it.  ``law_function(mpc, conic=True)`` is the law on the CasADi conic (daqp
set up in every call), the reference path the benchmarks time.
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from ..params import TraySystem
from .qp_module import INFO_REINIT, INFO_STOPPED, MODE_REINIT, MODE_SOLVE, QPModule
from .law import STATUS_QP_FAILED, STATUS_QP_REINIT, LawSpec

#: absolute primal-feasibility tolerance of the certificate, per unit row norm.  daqp's
#: successful solves of this QP violate rows by up to ~1.1e-5 (its primal tolerance 1e-6
#: applies in its scaled dual space); a failed (iteration limit, cycling) iterate is far off.
CERT_TOL = 1e-4
#: an entry of the QP solution beyond this magnitude counts as garbage
X_BOUND = 1e6

#: MPCConfig fields the task sets (the limits and period of the step, the believed length)
_TASK_FIELDS = ("length", "dt", "a_max", "v_max", "input_weight_ref")


def mpc_options() -> tuple[str, ...]:
    """The MPC settings a caller may override: the fields of
    :class:`traydesign.controllers.mpc.MPCConfig` except those the task sets, with
    ``friction`` a bool (the surrogate of the system, as the controllers study builds it)."""
    import dataclasses

    from ..controllers.mpc import MPCConfig

    return tuple(f.name for f in dataclasses.fields(MPCConfig) if f.name not in _TASK_FIELDS)


def _find_linear_mpc(ctrl):
    """The :class:`LinearMPC` inside a candidate (a Schedule of move and stabilizer)."""
    from ..controllers.mpc import LinearMPC

    seen, todo = set(), [ctrl]
    while todo:
        c = todo.pop()
        if id(c) in seen:
            continue
        seen.add(id(c))
        if isinstance(c, LinearMPC):
            return c
        todo += [seg[1] for seg in getattr(c, "segments", [])]
        for attr in ("inner", "stabilizer", "mpc"):
            if getattr(c, attr, None) is not None:
                todo.append(getattr(c, attr))
    raise ValueError("controller: the 'mpc' candidate holds no LinearMPC (cannot generate it)")


def scoreboard_mpc(system: TraySystem, a_max: float = 1.0, v_max: float = 1.0, period: float = 0.04,
                   **options):
    """The ``mpc`` candidate of the controllers study, as the scoreboard builds it.

    :func:`traydesign.scoreboard.build` with the nominal belief
    ``ControllerModel(system)`` (model length identified from the swing period), the limits
    ``a_max`` (m/s^2), ``v_max`` (m/s) and the control period (s); ``options`` override
    its MPC settings (``horizon`` s, ``friction`` bool, ...; see :func:`mpc_options`).
    Returns the ``LinearMPC``.
    """
    from ..scoreboard import Candidate, ControllerModel, Task, build
    from ..controllers.shaping import MotionLimits

    allowed = mpc_options()
    bad = sorted(set(options) - set(allowed))
    if bad:
        raise ValueError(f"{bad[0]}: not an MPC option (choose from {', '.join(allowed)})")
    task = Task(distance=1.0, limits=MotionLimits(v_max=v_max, a_max=a_max), control_period=period)
    ctrl, _ = build(Candidate.parse("mpc"), task, ControllerModel(system), options or None)
    return _find_linear_mpc(ctrl)


def conic_solve(qp, solver: ca.Function):
    """``(g, uba, mode) -> (z, 0)`` through a CasADi conic ``solver`` of ``qp`` (daqp set up
    from scratch in every call; ``mode`` ignored): the path :func:`certified_first_move` took
    before the QP module, kept as the reference the benchmarks time."""

    def solve(g, uba, mode):
        sol = solver(h=ca.DM(qp.H), g=g, a=ca.DM(qp.A), lba=ca.DM.ones(len(qp.b0)) * -ca.inf, uba=uba,
                     lbx=ca.DM(qp.lbx), ubx=ca.DM(qp.ubx))
        return sol["x"], 0

    return solve


def info_bit(info, bit: int):
    """1 if the QP module's ``info`` (a sum of distinct power-of-two bits) has ``bit``, else 0 (symbolic)."""
    return ca.floor(ca.fmod(info, 2 * bit) / bit)


def certified_first_move(qp, solve, K: np.ndarray, p: ca.MX, mode, cert_tol: float = CERT_TOL):
    """First move of the condensed QP ``qp`` solved by ``solve`` (its
    :class:`~.qp_module.QPModule` external, or :func:`conic_solve`) at the MPC state ``p`` (MX), checked:
    ``(u[2], ok, u_qp[2], info)`` with ``u = u_qp`` if ``ok`` else ``-K p``; ``mode`` the
    module's call mode, ``info`` its answer bits."""
    if p.shape[0] != qp.nx:
        raise ValueError(f"controller: MPC state size {qp.nx} does not match the codegen state")
    # the QP data exactly as LinearMPC forms it
    g = ca.mtimes(ca.DM(qp.G), p) + ca.DM(qp.g0)
    uba = ca.DM(qp.b0) + ca.mtimes(ca.DM(qp.Bx), p)
    z, info = solve(g, uba, mode)
    # certificate: comparisons are 0 for NaN, so a NaN entry counts as a violation
    row_norm = np.linalg.norm(qp.A, axis=1)
    tol_a = ca.DM(cert_tol * np.maximum(row_norm, 1.0))
    bad = (ca.sum1(1 - (ca.fabs(z) <= X_BOUND))
           + ca.sum1(1 - ((ca.mtimes(ca.DM(qp.A), z) - uba) <= tol_a))
           + ca.sum1(1 - ((ca.DM(qp.lbx) - z) <= cert_tol))
           + ca.sum1(1 - ((z - ca.DM(qp.ubx)) <= cert_tol)))
    # a solve stopped at the iteration budget is no answer yet, whatever its point
    ok = ca.logic_and(bad == 0, info_bit(info, INFO_STOPPED) == 0)
    u_qp = z[0:2]
    u_fb = -ca.mtimes(ca.DM(np.asarray(K, float)), p)
    return ca.if_else(ok, u_qp, u_fb), ok, u_qp, info


def qp_module(mpc) -> QPModule:
    """The :class:`~.qp_module.QPModule` of ``mpc``'s QP(s) (primary, and quiet in scheduled mode)."""
    quiet = getattr(mpc, "quiet_qp", None)
    return QPModule([mpc.qp] + ([quiet] if quiet is not None else []), mpc.cfg.iter_budget)


def qp_function(mpc, cert_tol: float = CERT_TOL, module: QPModule | None = None,
                conic: bool = False) -> ca.Function:
    """MX Function ``(x[10], mode) -> (u[2], ok, u_qp[2], reinit)`` of ``mpc`` (a :class:`LinearMPC`).

    ``u_qp`` the MPC's command from the QP solution(s) as is, ``ok`` 1 if every QP solution
    passed its certificate, ``u`` the command with each failed QP replaced by its fallback
    ``-K p`` (the MPC's discrete LQR gain); ``mode`` the QP module's call mode (solve, set up
    again first), ``reinit`` 1 if a workspace was set up again.  ``conic``: solve with the MPC's
    own CasADi conics instead (set up in every call; the reference path of the benchmarks).
    """
    cfg = mpc.cfg
    if cfg.input_weight_ref > 0:
        raise ValueError("controller: a safety-filter MPC (input_weight_ref > 0) needs a reference input; "
                         "code generation supports the stabilizing MPC only")
    quiet = getattr(mpc, "quiet_qp", None)
    if conic:
        solves = [conic_solve(mpc.qp, mpc.solver)] + ([conic_solve(quiet, mpc.quiet_solver)] if quiet is not None else [])
    else:
        solves = (qp_module(mpc) if module is None else module).functions
    x, mode = ca.MX.sym("x", 10), ca.MX.sym("mode")
    p = x if cfg.integral else x[2:]
    u, ok, u_qp, info = certified_first_move(mpc.qp, solves[0], mpc.model["K"], p, mode, cert_tol)
    reinit = info_bit(info, INFO_REINIT)
    if getattr(mpc, "quiet_qp", None) is not None:  # scheduled mode: blend in the quiet QP
        blend = getattr(mpc, "_blend_fn", None)
        if not isinstance(blend, ca.Function):
            raise ValueError("controller: scheduled MPC without its blend Function (cannot generate it)")
        w = blend(p)
        uq, okq, uq_qp, infoq = certified_first_move(mpc.quiet_qp, solves[1], mpc.quiet_model["K"], p, mode,
                                                     cert_tol)
        u, u_qp = w * u + (1 - w) * uq, w * u_qp + (1 - w) * uq_qp
        ok = ca.logic_and(ok, okq)
        reinit = ca.fmax(reinit, info_bit(infoq, INFO_REINIT))
    # never_inline: the SX step calls this MX Function (constant matrices stay arrays) instead of
    # expanding every product into scalar instructions
    return ca.Function("mpc_qp_law", [x, mode], [u, ok, u_qp, reinit], ["x", "mode"], ["u", "ok", "u_qp", "reinit"],
                       {"never_inline": True})


def law_function(mpc, cert_tol: float = CERT_TOL, module: QPModule | None = None, conic: bool = False) -> ca.Function:
    """SX Function ``(x[10], z[0], mode) -> (u[2], z_next[0], status)`` calling :func:`qp_function`
    once (so the step around it stays SX); ``status`` has :data:`STATUS_QP_FAILED` when the certificate failed (counted by the
    step only when the law's command is used) and :data:`STATUS_QP_REINIT` when a workspace
    was set up again.  ``conic``: see :func:`qp_function`."""
    inner = qp_function(mpc, cert_tol, module, conic)
    x, z, mode = ca.SX.sym("x", 10), ca.SX.sym("z", 0), ca.SX.sym("mode")
    u, ok, _, reinit = inner(x, mode)
    status = ca.if_else(ok, 0.0, float(STATUS_QP_FAILED)) + reinit * float(STATUS_QP_REINIT)
    return ca.Function("mpc_law", [x, z, mode], [u, z, status], ["x", "z", "mode"], ["u", "z_next", "status"])


def step_inputs(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``LinearMPC.step`` inputs ``(meas[8], gamma[2], target[2], u_ref[2])`` that give the
    codegen state ``x`` (10,): ``meas = [r - r_d, r_dot, delta, delta_dot]`` with ``target = 0``."""
    x = np.asarray(x, float).reshape(10)
    meas = np.concatenate([x[2:4], x[6:8], x[4:6], x[8:10]])
    return meas, x[0:2].copy(), np.zeros(2), np.zeros(2)


def check_against_step(mpc, law: ca.Function, n: int = 20, seed: int = 0) -> float:
    """Max ``|u_law - u_step|`` over ``n`` random states, ``u_step`` from ``LinearMPC.step``
    (whose QP data the law must reproduce), only where the certificate passed."""
    rng = np.random.default_rng(seed)
    err = 0.0
    for _ in range(n):
        x = np.concatenate([rng.uniform(-0.5, 0.5, 2), rng.normal(0, 0.1, 2), rng.normal(0, 0.1, 2),
                            rng.normal(0, 0.3, 2), rng.normal(0, 0.5, 2)])
        # a solve from scratch each time (set up again, then solve): what LinearMPC.step does;
        # one stopped at the iteration budget is continued on the same state to its end
        u_law, _, st = law(x, ca.DM(0, 1), MODE_SOLVE + MODE_REINIT)
        for _ in range(_continuations(mpc)):
            if int(float(st)) & STATUS_QP_FAILED == 0:
                break
            u_law, _, st = law(x, ca.DM(0, 1), MODE_SOLVE)
        u_ref = np.array(mpc.step(*step_inputs(x))[0]).ravel()
        if int(float(st)) & STATUS_QP_FAILED == 0:
            err = max(err, float(np.max(np.abs(np.array(u_law).ravel() - u_ref))))
    return err


def _continuations(mpc) -> int:
    """Calls that continue a solve stopped at ``mpc``'s iteration budget to daqp's own limit."""
    from ..controllers.mpc.qp import DAQP_ITER_LIMIT

    b = mpc.cfg.iter_budget
    return 0 if b is None else int(math.ceil(DAQP_ITER_LIMIT / b))


def _weights(mpc, state_weights) -> dict[str, Any]:
    """The weights the generated QP(s) were built with: ``Q_diag`` (10 or 8, STATE_NAMES order,
    without the integral pair if the MPC has none), ``q_diag`` (the 5 per-pair weights),
    ``R_diag`` (2), and for the scheduled mode the near-rest QP's ``quiet_Q_diag``."""
    from dataclasses import replace

    cfg = mpc.cfg
    Q = state_weights(cfg)
    pairs = (cfg.q,) * 5 if cfg.q_diag is None else tuple(cfg.q_diag)
    out: dict[str, Any] = {"Q_diag": Q.tolist(), "Q_states": [n for n in _state_names(cfg.integral)],
                           "q_diag": [float(v) for v in pairs], "R_diag": [float(cfg.r)] * 2,
                           "weights_source": "q_diag (per pair gamma, r, delta, r_dot, delta_dot)"
                           if cfg.q_diag is not None else "q (scalar times identity)"}
    if getattr(mpc, "quiet_qp", None) is not None and cfg.quiet_q_diag is not None:
        out["quiet_Q_diag"] = state_weights(replace(cfg, q_diag=cfg.quiet_q_diag)).tolist()
    return out


def _state_names(integral: bool) -> list[str]:
    from ..models import STATE_NAMES

    return list(STATE_NAMES) if integral else list(STATE_NAMES[2:])


def mpc_law(system: TraySystem, a_max: float = 1.0, v_max: float = 1.0, period: float = 0.04,
            cert_tol: float = CERT_TOL, **options) -> LawSpec:
    """The :class:`LawSpec` of the scoreboard's MPC for ``system`` (see the module docstring).

    Raises ``ValueError`` if the MPC is not one this generator supports (a conic plugin other
    than ``daqp``, the safety-filter mode) or if the law does not reproduce
    ``LinearMPC.step`` (to 1e-9) on a few random states.
    """
    if not (math.isfinite(cert_tol) and cert_tol > 0):
        raise ValueError(f"cert_tol must be a positive number, got {cert_tol}")
    mpc = scoreboard_mpc(system, a_max=a_max, v_max=v_max, period=period, **options)
    cfg = mpc.cfg
    # a scalar q is ignored by the MPC when per-pair weights are set: refuse it rather than
    # generate (and report) weights the caller did not ask for
    if "q" in options and cfg.q_diag is not None:
        raise ValueError(f"q: the MPC uses per-pair state weights q_diag={tuple(cfg.q_diag)} that override q; "
                         "pass q_diag (5 weights) instead, or q_diag=None with q")
    if cfg.plugin != "daqp":
        raise ValueError(f"controller: MPC plugin {cfg.plugin!r} is not supported by codegen (daqp is bundled)")
    if abs(cfg.dt - period) > 1e-12:
        raise ValueError(f"period: the MPC is discretized at {cfg.dt} s, the step runs at {period} s")
    module = qp_module(mpc)
    fn = law_function(mpc, cert_tol, module)
    err = check_against_step(mpc, fn)
    module.setup_all()  # the checks above left their active sets: start the step's workspaces fresh
    if not err <= 1e-9:
        raise ValueError(f"controller: the codegen MPC law differs from LinearMPC.step by {err:.3g}")
    qp = mpc.qp
    quiet = getattr(mpc, "quiet_qp", None)
    qps = [qp] + ([quiet] if quiet is not None else [])
    fm = cfg.friction
    import dataclasses

    from ..controllers.mpc import state_weights

    simple = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg)
              if isinstance(getattr(cfg, f.name), (int, float, str, bool, tuple, type(None)))}
    if cfg.q_diag is not None:  # q is not used: do not report it as if it were
        del simple["q"]
    weights = _weights(mpc, state_weights)
    params: dict[str, Any] = {
        "length_m": cfg.length, "length_model": "identified (ControllerModel of the controllers study)",
        "horizon_s": cfg.horizon, "horizon_steps": cfg.n_steps, "blocks": list(cfg.block_lengths),
        **weights,
        "friction_surrogate": fm is not None, "scheduled": quiet is not None, "mpc_config": simple,
        "qp_count": len(qps), "qp_variables": max(int(q.H.shape[0]) for q in qps),
        "qp_constraints": max(int(q.A.shape[0]) for q in qps),
        "iter_budget": cfg.iter_budget, "state_steps": cfg.state_steps,
        "certificate_tol": cert_tol, "law_vs_LinearMPC_step_max_abs_err": err,
        "qp_workspace": "persistent (set up in traydesign_ctrl_init; per step update_ldp(UPDATE_v | UPDATE_d), "
                        "hot start, cold retry; at most iter_budget iterations a step)",
        "qp_arena_region_bytes": module.arena_bytes,
    }
    gains = {"K_fallback": np.asarray(mpc.model["K"]).tolist(), "K_fallback_note":
             "discrete LQR gain of the MPC model (the unconstrained MPC); used when the QP fails"}
    if quiet is not None:
        gains["K_fallback_quiet"] = np.asarray(mpc.quiet_model["K"]).tolist()
    sched = (" Scheduled: a second QP with the near-rest weights is solved too and blended in by the swing "
             f"amplitude between {cfg.blend[0]:g} and {cfg.blend[1]:g} rad." if quiet is not None else "")
    desc = (f"Control law: linear MPC (condensed QP, {qp.H.shape[0]} variables, {qp.A.shape[0]} constraint "
            f"rows, horizon {cfg.horizon:g} s = {cfg.n_steps} steps at {cfg.dt:g} s, move blocking "
            f"{len(cfg.block_lengths)} blocks) on the linearized model of length {cfg.length:.4g} m with the "
            f"integral state; constraints ||u|| <= {cfg.a_max:g} m/s^2 (hard, {cfg.sides}-gon), "
            f"||r_dot|| <= {cfg.v_max:g} m/s (soft)"
            + (", friction-margin surrogate s* >= " f"{cfg.s_min:g} N (soft)" if fm is not None else "")
            + (" at every prediction step" if cfg.state_steps == "all" else
               " (speed at the input blocks' ends, friction at their first steps)")
            + "; solved by daqp (dual active set) on a persistent workspace set up in traydesign_ctrl_init: "
            "each step updates the gradient and the bounds and starts from the previous active set (a cold "
            "retry from the empty set if that is not optimal)"
            + (f", at most {cfg.iter_budget} daqp iterations a step (a longer solve continues at the next step)"
               if cfg.iter_budget is not None else "")
            + "." + sched + "  If a QP solution fails its certificate "
            "(finite, primal feasible within the tolerance) or its solve was stopped by the budget, the step uses the "
            "MPC's discrete LQR gain u = -K x and sets TRAYDESIGN_CTRL_QP_FAILED.")
    return LawSpec("mpc", fn, np.zeros(0), cfg.integral, parameters=params, gains=gains, heap="none",
                   reentrant=False, solver="daqp", description=desc, qp_module=module,
                   notes="daqp QP solve inside the step (traydesign_qp.c) on workspaces set up once in "
                         "traydesign_ctrl_init; daqp's blocks come from static arena regions (its malloc/free "
                         "renamed at generation), so no heap is used")


__all__ = ["CERT_TOL", "certified_first_move", "check_against_step", "law_function", "mpc_law", "mpc_options",
           "qp_function",
           "scoreboard_mpc", "step_inputs"]
