"""Linear MPC: LQR equivalence, constraints, QP cross-check with CVXPY/Clarabel, safety filter."""

import numpy as np
import pytest
import control

from traydesign.contact import ClarabelContact, ContactGeometry
from traydesign.controllers import pump_schedule
from traydesign.controllers.base import Observation, Sampled
from traydesign.controllers.lqr import design_lqr
from traydesign.controllers.mpc import (LinearMPC, MPCConfig, default_blocks, discretize, make_safety_filter,
                                        shear_model)
from traydesign.models import contact_demand, so3_exp
from traydesign.params import preset
from traydesign.sim import simulate

L = 0.3
SYSTEM = preset("paper")


def obs_at(r_pivot, tilt_y=0.0, v_pivot=(0, 0, 0)):
    """Observation of the tray tilted ``tilt_y`` rad about y, at rest, pivot at ``r_pivot``."""
    r = np.asarray(r_pivot, float)
    c = SYSTEM.tray_body.c
    return Observation(0.0, r, np.asarray(v_pivot, float), r + so3_exp(np.array([0, tilt_y, 0])) @ c, np.zeros(3))


def test_unconstrained_mpc_is_the_sampled_lqr():
    mpc = LinearMPC(MPCConfig(L, horizon=1.0), target_world=(0, 0, 0))
    x0 = np.zeros(10)
    x0[2], x0[5], x0[9] = -0.01, 0.002, -0.001  # small: no constraint active
    z, stats = mpc.solve(x0)
    assert stats["success"]
    A, B = design_lqr(L).A, design_lqr(L).B
    Ad, Bd, Qd, Rd, Nd = discretize(A, B, np.eye(10), 0.1 * np.eye(2), 0.04)
    K, _, _ = control.dlqr(Ad, Bd, Qd, Rd, Nd)  # independent Riccati solve
    np.testing.assert_allclose(z[:2], -K @ x0, atol=1e-9)


@pytest.mark.parametrize("blocks", [False, True])
def test_first_move_direction_matches_continuous_lqr(blocks):
    cfg = MPCConfig(L, blocks=default_blocks(50) if blocks else None)
    mpc = LinearMPC(cfg, target_world=(0, 0, 0))
    K = design_lqr(L).K
    for x0 in (np.r_[0, 0, 0.01, -0.02, 0, 0, 0, 0, 0, 0], np.r_[0, 0, 0, 0, 0.01, 0.003, 0, 0, 0.01, 0]):
        u = mpc.solve(x0)[0][:2]
        ul = -K @ x0
        assert u @ ul / np.linalg.norm(u) / np.linalg.norm(ul) > 0.99


def test_tight_bound_is_never_exceeded():
    a_max = 0.05
    mpc = LinearMPC(MPCConfig(L, a_max=a_max, horizon=1.0, blocks=default_blocks(25)), target_world=(0, 0, 0))
    x0 = mpc.state_vector(obs_at((-0.5, 0.2, 0), tilt_y=0.15))
    assert np.linalg.norm(mpc.solve(x0)[0][:2]) <= a_max + 1e-9  # the QP itself, before saturation
    res = simulate(SYSTEM, Sampled(mpc, 0.04), duration=3.0, initial_rotvec=[0, 0.15, 0])
    norms = np.linalg.norm(res.u, axis=1)
    assert norms.max() <= a_max + 1e-9 and norms.max() > 0.9 * a_max


def _cvxpy_solve(mpc, x0):
    import cvxpy as cp

    qp, a = mpc.qp, mpc.qp_arguments(x0)
    z = cp.Variable(len(qp.H))
    cons = [qp.A @ z <= a["uba"], z >= qp.lbx, z[:qp.n_u] <= qp.ubx[:qp.n_u]]
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(z, cp.psd_wrap(qp.H)) + a["g"] @ z), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    assert prob.status == cp.OPTIMAL
    return z.value, prob.value


@pytest.mark.parametrize("friction,state_steps", [(False, "all"), (True, "all"), (True, "blocks")])
def test_qp_solutions_match_cvxpy_clarabel(friction, state_steps):
    cfg = MPCConfig(L, horizon=1.2, blocks=default_blocks(30), friction=shear_model(SYSTEM) if friction else None,
                    v_max=0.3, state_steps=state_steps)
    mpc = LinearMPC(cfg, target_world=(0, 0, 0))
    rng = np.random.default_rng(1)
    active = 0
    for _ in range(6):
        x0 = mpc.state_vector(obs_at(rng.uniform(-1, 1, 3) * [1, 1, 0], tilt_y=rng.uniform(-0.2, 0.2),
                                     v_pivot=rng.uniform(-0.2, 0.2, 3) * [1, 1, 0]))
        z, stats = mpc.solve(x0)
        assert stats["success"]
        zc, cost_c = _cvxpy_solve(mpc, x0)
        qp, a = mpc.qp, mpc.qp_arguments(x0)
        cost = 0.5 * z @ qp.H @ z + a["g"] @ z
        assert cost == pytest.approx(cost_c, rel=1e-6, abs=1e-6)
        np.testing.assert_allclose(z, zc, atol=1e-5)
        active += np.linalg.norm(z[:2]) > 0.99 * cfg.a_max * np.cos(np.pi / cfg.sides)
    assert active >= 1  # some of the states saturate the input


def test_block_state_constraints_are_the_rows_of_every_step_at_the_block_ends():
    """``state_steps='blocks'`` keeps the soft speed rows at each block's end and the friction
    rows at each block's first step, identical to those rows of the every-step QP."""
    blocks = default_blocks(50)
    base = dict(length=L, horizon=2.0, blocks=blocks, friction=shear_model(SYSTEM))
    full, few = (LinearMPC(MPCConfig(**base, state_steps=m)).qp for m in ("all", "blocks"))
    sides = MPCConfig(L).state_sides
    ends = np.cumsum(blocks)
    starts = np.concatenate([[0], ends[:-1]])
    for name, steps, first in (("speed", ends, 1), ("friction", starts, 0)):
        rows = np.concatenate([np.arange(sides) + sides * (k - first) for k in steps])
        sl_full, sl_few = full.rows[name], few.rows[name]
        assert sl_few.stop - sl_few.start == sides * len(blocks)
        for M in ("A", "Bx"):
            np.testing.assert_array_equal(getattr(few, M)[sl_few], getattr(full, M)[sl_full][rows])
        np.testing.assert_array_equal(few.b0[sl_few], full.b0[sl_full][rows])
    assert len(few.b0) == len(full.b0) - 2 * sides * (50 - len(blocks))


def test_step_function_equals_direct_solve():
    mpc = LinearMPC(MPCConfig(L, horizon=1.0, blocks=default_blocks(25), friction=shear_model(SYSTEM)),
                    target_world=(0.3, 0, 0))
    ob = obs_at((0, 0.05, 0), tilt_y=0.1)
    x0 = mpc.state_vector(ob)
    u, g_next = mpc.step(mpc.measurement(ob), np.zeros(2), [0.3, 0.0], np.zeros(2))
    np.testing.assert_allclose(np.asarray(u).ravel(), mpc.solve(x0)[0][:2], atol=1e-10)
    assert mpc.step.name_in() == ["meas", "gamma", "target", "u_ref"]


def test_step_generates_c_without_errors(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # CasADi writes into the working directory
    mpc = LinearMPC(MPCConfig(L, horizon=0.4), target_world=(0, 0, 0))
    cg = mpc.step.generate("mpc_step.c", {"with_header": True})
    text = (tmp_path / cg).read_text()
    assert "mpc_step" in text and "daqp" in text.lower() and "#error" not in text


def test_shear_model_agrees_with_the_contact_socp():
    sm = shear_model(SYSTEM)
    geom = ContactGeometry(SYSTEM.contact_points_body, SYSTEM.anchor_points_body, SYSTEM.mu)
    socp = ClarabelContact(geom)
    fn = contact_demand(SYSTEM.tray_body, SYSTEM.object_body, False)
    rng = np.random.default_rng(2)
    for _ in range(20):
        phi = np.r_[rng.uniform(-0.05, 0.05, 2), 0.0]
        u = np.r_[rng.uniform(-1, 1, 2), 0.0]
        C = so3_exp(phi)
        _, _, w_obj, w_tot = (np.asarray(v).ravel() for v in fn(C, np.zeros(3), np.zeros(3), u))
        s_star = socp.solve(w_obj, w_tot).s_star
        delta = C @ np.array([0, 0, -1.0])
        x = np.zeros(10)
        x[4:6] = delta[:2]
        assert sm.margin(x, u) == pytest.approx(s_star, abs=2e-3)


def test_integral_state_removes_the_offset_error():
    off = SYSTEM.with_(offset_x=0.05)
    errors = {}
    for integral in (True, False):
        mpc = LinearMPC(MPCConfig(L, integral=integral, horizon=1.0, blocks=default_blocks(25)),
                        target_world=(0, 0, 0))
        res = simulate(off, Sampled(mpc, 0.04), duration=12.0, target_world=np.zeros(3))
        errors[integral] = res.pivot_error_final
    assert errors[True] < 0.01 < 0.05 < errors[False]


def test_safety_filter_keeps_the_margin_where_pumping_fails():
    raw = simulate(SYSTEM, Sampled(pump_schedule(0.5, 2.0), 0.04), duration=7.0)
    assert raw.t_fail is not None and raw.s_min < 0
    filt = make_safety_filter(SYSTEM, pump_schedule(0.5, 2.0), a_max=0.5, horizon=2.0)
    res = simulate(SYSTEM, Sampled(filt, 0.04), duration=7.0)
    assert res.t_fail is None and res.s_min >= 0
    assert np.max(np.linalg.norm(res.u, axis=1)) <= 0.5 + 1e-9
    # the filter passes the reference while it is safe: the first push is untouched
    np.testing.assert_allclose(res.u[res.t < 1.9], raw.u[raw.t < 1.9], atol=1e-3)


def test_bad_config():
    with pytest.raises(ValueError, match="horizon"):
        MPCConfig(L, horizon=-1)
    with pytest.raises(ValueError, match="plugin"):
        MPCConfig(L, plugin="clarabel")
    with pytest.raises(ValueError, match="blocks"):
        MPCConfig(L, horizon=0.4, blocks=(1, 2))


# --------------------------------------------------------------------------- tuned / scheduled / nonlinear
import math  # noqa: E402

import scipy.linalg as sla  # noqa: E402

from traydesign.controllers.measurement import Estimator  # noqa: E402
from traydesign.controllers.mpc import (FAST_WEIGHTS, REST_SPEED, TUNED_SLACK_WEIGHT,  # noqa: E402
                                        NonlinearMPC, blend_amplitudes, hardware_jitter, linear_settle_time,
                                        unconstrained_gain)
from traydesign.models import linearize_reduced  # noqa: E402
from traydesign.planner.bounds import equivalent_length  # noqa: E402

L_EQ = equivalent_length(SYSTEM)
L_T = float(np.linalg.norm(SYSTEM.tray_body.c))
HOLT = Estimator("holt", 0.4, 0.35, "smoothed")


def _tuned(q_diag, **kw):
    return LinearMPC(MPCConfig(L_EQ, horizon=2.0, blocks=default_blocks(50), q_diag=q_diag, r=0.1,
                               slack_weight=TUNED_SLACK_WEIGHT, **kw), target_world=(0, 0, 0))


def test_jitter_lyapunov_matches_a_monte_carlo_loop():
    """Stationary noise-induced tray speed: Lyapunov on the assembled loop vs a time-domain run of
    the plant (own ZOH), the estimator's update and the gain, 30000 samples."""
    K = design_lqr(0.3).K
    lyap = hardware_jitter(K, L_EQ, L_T, HOLT)
    A, B = linearize_reduced(L_EQ)
    M = sla.expm(np.block([[A, B], [np.zeros((2, 12))]]) * 0.04)
    Ad, Bd = M[:10, :10], M[:10, 10:]
    rng = np.random.default_rng(0)
    x, s, out = np.zeros(10), None, []
    for k in range(30000):
        p = x[2:4] + L_T * x[4:6] + 1e-3 * rng.standard_normal(2)
        if s is None:
            s, ph, vh = HOLT.initial(p), p, np.zeros(2)
        else:
            s, ph, vh = HOLT.update(s, p, 0.04)
        xh = np.concatenate([x[0:4], (ph - x[2:4]) / L_T, x[6:8], (vh - x[6:8]) / L_T])
        x = Ad @ x + Bd @ (-K @ xh)
        if k > 500:
            out.append(L_T * np.linalg.norm(x[8:10]))
    mc = math.sqrt(np.mean(np.square(out)))
    assert mc == pytest.approx(lyap, rel=0.05)
    assert 2e-3 < lyap < 2e-2  # mm/s-scale: the noise does reach the tray


def test_tuned_weights_settle_faster_than_the_paper_weights_and_stay_quiet():
    """The documented design numbers of FAST_WEIGHTS (linear loop) against the paper weights."""
    fast, paper = _tuned(FAST_WEIGHTS), _tuned((1.0,) * 5)
    t_fast, t_paper = linear_settle_time(fast, L_EQ, L_T), linear_settle_time(paper, L_EQ, L_T)
    assert t_fast <= 1.0 < 3.0 < t_paper
    for scale in (0.8, 1.2):  # the robustness the tuning rule asked for
        assert linear_settle_time(fast, scale * L_EQ, L_T) <= 1.15
    off_fast = linear_settle_time(fast, L_EQ, L_T, tilt_deg=0.0, duration=8.0, bias=(0.09, 0.0))
    off_paper = linear_settle_time(paper, L_EQ, L_T, tilt_deg=0.0, duration=8.0, bias=(0.09, 0.0))
    assert off_fast <= 1.3 < 4.0 < off_paper
    assert hardware_jitter(unconstrained_gain(fast), L_EQ, L_T, HOLT) <= REST_SPEED / 3
    assert hardware_jitter(unconstrained_gain(paper), L_EQ, L_T, HOLT) > REST_SPEED / 3


def test_unconstrained_gain_is_the_small_state_solution():
    mpc = _tuned(FAST_WEIGHTS)
    x0 = np.r_[0, 0, 1e-4, 0, 2e-4, -1e-4, 0, 0, 1e-4, 0]
    np.testing.assert_allclose(mpc.solve(x0)[0][:2], -unconstrained_gain(mpc) @ x0, atol=1e-9)


def test_scheduled_mpc_blends_by_the_swing_amplitude():
    a0, a1 = blend_amplitudes(HOLT, 1e-3, 0.04, L_T, 2 * math.pi / 1.0965)
    assert a1 == pytest.approx(2 * a0) and math.radians(0.5) < a0 < math.radians(1.5)
    mpc = _tuned(FAST_WEIGHTS, quiet_q_diag=(1.0,) * 5, blend=(a0, a1))
    for amp, w_expect in ((0.5 * a0, 0.0), (2 * a1, 1.0), ((a0 + a1) / 2, 0.5)):
        x0 = np.zeros(10)
        x0[2], x0[4] = 0.003, amp  # pivot 3 mm off, tray tilted (at rest): amplitude = tilt
        u = mpc.control(x0)
        uf, uq = mpc.solve(x0)[0][:2], mpc.solve(x0, quiet=True)[0][:2]
        assert mpc.blend_weight(x0) == pytest.approx(w_expect, abs=1e-12)
        np.testing.assert_allclose(u, w_expect * uf + (1 - w_expect) * uq, atol=1e-10)
    assert np.linalg.norm(uf - uq) > 1e-3  # the two modes do differ
    big = mpc.state_vector(obs_at((-0.5, 0.2, 0), tilt_y=0.2))
    assert np.linalg.norm(mpc.control(big)) <= 1.0 + 1e-9


@pytest.fixture(scope="module")
def nmpc_pair():
    cfg = MPCConfig(L_EQ, horizon=2.0, blocks=default_blocks(50), q_diag=FAST_WEIGHTS, r=0.1,
                    slack_weight=TUNED_SLACK_WEIGHT)
    return NonlinearMPC(cfg, target_world=(0, 0, 0), solver="sqp"), LinearMPC(cfg, target_world=(0, 0, 0))


def test_nonlinear_mpc_reproduces_the_linear_first_move_near_rest(nmpc_pair):
    nl, lin = nmpc_pair
    for ob in (obs_at((0.004, -0.002, 0), tilt_y=0.004), obs_at((0, 0.003, 0), tilt_y=-0.006, v_pivot=(0.01, 0, 0))):
        nl.reset(), lin.reset()
        u_nl, u_lin = nl(0.0, ob)[:2], lin(0.0, ob)[:2]
        assert np.linalg.norm(u_lin) < 0.9  # no input constraint active
        cos = u_nl @ u_lin / np.linalg.norm(u_nl) / np.linalg.norm(u_lin)
        assert math.degrees(math.acos(min(1.0, cos))) < 2.0
        assert np.linalg.norm(u_nl) == pytest.approx(np.linalg.norm(u_lin), rel=0.03)


def test_nonlinear_mpc_respects_the_input_bound(nmpc_pair):
    nl, _ = nmpc_pair
    nl.reset()
    U, X, ok = nl.solve(nl.full_state(obs_at((-0.4, 0.3, 0), tilt_y=0.25)))
    assert ok and np.max(np.linalg.norm(U, axis=0)) <= 1.0 + 1e-6
    assert np.max(np.linalg.norm(U, axis=0)) > 0.99  # the bound is active for this state
    # the predicted nodes are the nonlinear model's: |delta| stays 1 (to the RK4 error)
    np.testing.assert_allclose(np.linalg.norm(X[6:9], axis=0), 1.0, atol=1e-4)
    res = simulate(SYSTEM, Sampled(nl, 0.04), duration=1.0, initial_rotvec=[0, 0.2, 0])
    assert np.max(np.linalg.norm(res.u, axis=1)) <= 1.0 + 1e-9 and nl.failures == 0


def test_bad_scheduled_and_nonlinear_config():
    with pytest.raises(ValueError, match="blend"):
        MPCConfig(L, quiet_q_diag=(1, 1, 1, 1, 1))
    with pytest.raises(ValueError, match="q_diag"):
        MPCConfig(L, q_diag=(1, 1, 1))
    with pytest.raises(ValueError, match="solver"):
        NonlinearMPC(MPCConfig(L, horizon=0.2), solver="snopt")


# --------------------------------------------------------------------------- persistent workspace
def test_workspace_controller_equals_casadi_law_on_recorded_states():
    """The controller's hot-started daqp workspace (daqp package) gives the command of the
    CasADi law (daqp set up from scratch per call) to 1e-9 on closed-loop states: every step
    without an iteration budget, and with the scoreboard's budget every step whose solve was
    not stopped by it (a stopped one commands the unconstrained law -K x)."""
    from dataclasses import replace

    from conftest import recorded_mpc_states
    from traydesign.codegen.mpc_law import scoreboard_mpc

    budgeted = scoreboard_mpc(SYSTEM)
    assert budgeted.cfg.iter_budget is not None
    xs = recorded_mpc_states(budgeted, SYSTEM)
    for mpc in (LinearMPC(replace(budgeted.cfg, iter_budget=None)), budgeted):
        mpc.reset()
        errs = []
        for x in xs:
            u = mpc.control(x)
            ref = -mpc.model["K"] @ x if mpc.workspace.stopped else mpc.control_reference(x)
            errs.append(float(np.max(np.abs(u - ref))))
        ws = mpc.workspace
        assert max(errs) <= 1e-9 and len(xs) >= 200
        assert ws.hot >= 0.9 * len(xs) and ws.failed == 0  # hot starts did the work
    assert budgeted.workspace.truncated <= 0.05 * len(xs)
    saturated = [np.linalg.norm(budgeted.control_reference(x)) > 0.9 * budgeted.cfg.a_max for x in xs]
    assert sum(saturated) > 3  # the input bound was active along the way


def test_iteration_budget_continues_a_stopped_solve_to_the_same_optimum():
    """A budget of a few iterations stops a cold solve that needs many; each further call on
    the same state continues from the working set reached, and the last one ends at the
    unbudgeted optimum (to 1e-9) after about as many iterations in total."""
    from traydesign.controllers.mpc import QPWorkspace
    from traydesign.codegen.mpc_law import scoreboard_mpc

    mpc = scoreboard_mpc(SYSTEM)
    x = np.zeros(10)
    x[2:6] = (-1.2, 0.5, 0.2, -0.1)  # 1.3 m from the target, tilted: most input blocks saturate
    z_ref, ok_ref = QPWorkspace(mpc.qp).solve(x)
    ws = QPWorkspace(mpc.qp, iter_budget=8)
    calls = 0
    while True:
        z, ok = ws.solve(x)
        calls += 1
        if ok or calls > 200:
            break
        assert ws.stopped
    assert ok_ref and ok and calls > 3 and ws.truncated == calls - 1 and ws.failed == 0
    np.testing.assert_allclose(z, z_ref, atol=1e-9)
    with pytest.raises(ValueError, match="iter_budget"):
        QPWorkspace(mpc.qp, iter_budget=0)
    with pytest.raises(ValueError, match="iter_budget"):
        MPCConfig(L, iter_budget=2.5)


def test_workspace_cold_retry_and_non_finite_state():
    from traydesign.controllers.mpc import QPWorkspace

    mpc = LinearMPC(MPCConfig(L, horizon=0.8), target_world=(0, 0, 0))
    ws = QPWorkspace(mpc.qp)
    x = np.zeros(10)
    x[4] = 0.2
    z1, ok1 = ws.solve(x)
    z2, ok2 = ws.solve(-x)  # a jump: hot start from the opposite active set still ends optimal
    assert ok1 and ok2 and ws.cold == 1 and ws.hot == 1
    zn, okn = ws.solve(np.full(10, np.nan))
    assert not okn and np.all(np.isnan(zn))
    z3, ok3 = ws.solve(x)  # untouched by the NaN call
    assert ok3 and np.allclose(z3, z1, atol=1e-10)
    ws.reset()
    ws.solve(x)
    assert ws.cold == 2
    # the controller falls back to -K x0 for a non-finite result
    u = mpc.control(np.full(10, np.nan))
    assert u.shape == (2,)


def test_workspace_recovers_from_a_state_at_daqps_infinity():
    """A state so large that a bound reaches daqp's infinity marks rows absent; the next,
    ordinary state must not inherit that working set (it claimed optimal, 1.4 off, before)."""
    from traydesign.controllers.mpc import QPWorkspace
    from traydesign.controllers.mpc.linear import make_mpc

    mpc = make_mpc(SYSTEM.length, system=SYSTEM, friction=True, s_min=0.03)
    x = np.random.default_rng(0).normal(size=10) * 0.1
    z0, ok0 = QPWorkspace(mpc.qp).solve(x)
    ws = QPWorkspace(mpc.qp)
    ws.solve(x)
    ws.solve(np.full(10, 1e200))
    z, ok = ws.solve(x)
    assert ok0 and ok and np.allclose(z, z0, atol=1e-9)


def test_controller_with_workspace_pickles():
    """Controllers are sent to worker processes: the workspace is rebuilt on the other side."""
    import pickle

    mpc = LinearMPC(MPCConfig(L, horizon=0.8), target_world=(0, 0, 0))
    x = np.zeros(10)
    x[4] = 0.1
    u = mpc.control(x)
    copy = pickle.loads(pickle.dumps(mpc))
    np.testing.assert_allclose(copy.control(x), u, rtol=0, atol=1e-12)


def test_controllers_of_one_design_share_it_but_not_their_workspaces():
    """Two controllers of equal configurations reuse one design (the QP and its Functions), and
    interleaved calls on them give what each gives alone: the solver state is per instance."""
    cfg = MPCConfig(L, horizon=0.8)
    a, b = LinearMPC(cfg, target_world=(0, 0, 0)), LinearMPC(MPCConfig(L, horizon=0.8), target_world=(0, 0, 0))
    assert a.qp is b.qp and a.law is b.law and a.workspace is not b.workspace
    rng = np.random.default_rng(1)
    xa, xb = rng.normal(size=(20, 10)) * 0.2, -rng.normal(size=(20, 10)) * 0.2
    both = [(a.control(p), b.control(q)) for p, q in zip(xa, xb)]
    alone_a = LinearMPC(cfg, target_world=(0, 0, 0))
    alone_b = LinearMPC(cfg, target_world=(0, 0, 0))
    for (ua, ub), p, q in zip(both, xa, xb):
        np.testing.assert_allclose(ua, alone_a.control(p), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ub, alone_b.control(q), rtol=0, atol=1e-12)
    assert LinearMPC(MPCConfig(L, horizon=1.0)).qp is not a.qp  # another configuration, another design
