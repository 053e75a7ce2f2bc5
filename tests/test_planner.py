"""The block-structured planner NLP (traydesign.planner): derivatives, forces in generator form,
the shared pendulum interval, the grid search's verdicts, and the same answers as the facet path."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from traydesign.params import preset
from traydesign.planner import (DEFAULT_MARGIN, Barrier, Ordering, PlanRequest, RobustStart, Solver, Strategy, TrayKind,
                                pivot_end, plan)
from traydesign.planner import problem as PR
from traydesign.planner import solve as S
from traydesign.planner.blocks import BlockNLP
from traydesign.planner.model import displaced, step_fn
from traydesign.planner.request import bang_bang_time

PAPER = preset("paper")
STATIC = preset("paper", tray="static")


def test_block_derivatives_match_casadi_on_the_whole_nlp():
    """The assembled Jacobian and upper-triangle Hessian of the Lagrangian equal CasADi's
    derivatives of the same NLP written as one SX expression."""
    prob = PR.TransportNLP([PAPER, displaced(PAPER, 0.02, 0.0)], TrayKind.HANGING, 0.5, np.array([1.0, 0.0]), 6,
                           1.0, 5.0, 1.0, None, {"ipopt.print_level": 0, "print_time": False})
    nlp, jac_g, hess = prob.nlp.functions()
    rng = np.random.default_rng(3)
    x = rng.normal(size=prob.layout.n_x)
    lam_g = rng.normal(size=prob.nlp.n_g)
    lam_f = 0.7
    xs = ca.SX.sym("x", prob.layout.n_x)
    g_sx = ca.Function("g", [nlp["x"]], [nlp["g"]]).expand()(xs)
    f_sx = ca.Function("f", [nlp["x"]], [nlp["f"]]).expand()(xs)
    J_ref = ca.Function("J", [xs], [ca.jacobian(g_sx, xs)])(x)
    H_ref = ca.Function("H", [xs], [ca.hessian(lam_f * f_sx + ca.dot(ca.DM(lam_g), g_sx), xs)[0]])(x)
    g_val, J = jac_g(x, [])
    H = hess(x, [], lam_f, lam_g)
    np.testing.assert_allclose(np.asarray(ca.densify(J)), np.asarray(ca.densify(J_ref)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(ca.densify(H)), np.triu(np.asarray(ca.densify(H_ref))), rtol=1e-12,
                               atol=1e-12)


def test_a_small_block_nlp_solves_like_plain_casadi():
    n = 8
    z = ca.SX.sym("z", 2)
    fn = ca.Function("step", [z], [z[1] - z[0] - 0.1 * ca.sin(z[0]) * z[1] ** 2 - 0.2])
    nlp = BlockNLP(n)
    nlp.add(fn, np.column_stack([np.arange(n - 1), np.arange(1, n)]))
    nlp.c[0] = -2.0
    nlp.add_quadratic(np.arange(n), np.arange(n), np.ones(n))
    nlp.add_quadratic([0], [3], [0.5])
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
    x = np.asarray(nlp.solver(opts)(x0=np.zeros(n), lbg=0, ubg=0)["x"]).ravel()
    X = ca.SX.sym("x", n)
    g = ca.vertcat(*[fn(ca.vertcat(X[i], X[i + 1])) for i in range(n - 1)])
    f = -2 * X[0] + ca.sumsqr(X) + 0.5 * X[0] * X[3]
    ref = ca.nlpsol("ref", "ipopt", {"x": X, "f": f, "g": g}, opts)(x0=np.zeros(n), lbg=0, ubg=0)["x"]
    np.testing.assert_allclose(x, np.asarray(ref).ravel(), atol=1e-9)


def test_the_shared_interval_function_is_the_models_rk4():
    m = PAPER.with_(offset_x=0.03, offset_y=-0.02)
    d3, n = np.array([0.6, 0.8, 0.0]), 37
    fn, q = PR.dynamics_fn(), PR.dynamics_params(m, d3, n)
    step = step_fn(m, PR.SUBSTEPS)
    rng = np.random.default_rng(0)
    for _ in range(3):
        z0, z1, a, T = rng.normal(size=12), rng.normal(size=12), rng.normal(), 2.0
        ref = z1 - np.asarray(step(z0, a * d3, T / n)).ravel()
        np.testing.assert_allclose(np.asarray(fn(np.concatenate([z0, z1, [a, T]]), q)).ravel(), ref, atol=1e-13)


def test_generator_weights_rebuild_forces_inside_the_pyramid():
    """Weights >= 0 on the edges plus the margin's shift give back any force of the shifted
    pyramid, and every such force keeps the cone margin (mu f_z - |f_xy| >= s_req)."""
    mu, angle, s_req, k = 0.4, 0.3, 0.01, PR.FACETS
    E = PR.edges(mu, angle)
    rng = np.random.default_rng(7)
    lam = rng.exponential(size=(200, k)) * (rng.uniform(size=(200, k)) < 0.6)
    f = lam @ E.T + np.array([0.0, 0.0, s_req / mu])
    assert np.all(mu * f[:, 2] - np.hypot(f[:, 0], f[:, 1]) >= s_req - 1e-12)
    w = PR.force_weights(f, mu, angle, s_req, 1)
    assert np.all(w >= 0)
    np.testing.assert_allclose(w @ E.T + np.array([0.0, 0.0, s_req / mu]), f, atol=1e-12)


@pytest.mark.parametrize("case", ["nominal", "static", "robust"])
def test_same_minimum_time_as_the_facet_path(case):
    """T within 1e-3 s of the facet-form NLP with MX derivatives (its rest conditions are
    equalities, here a band of < 1 mm/s of residual swing), and the plan replays safely."""
    kw = {"nominal": dict(system=PAPER, distance=0.5, tray=TrayKind.HANGING, a_max=2.0, n=20),
          "static": dict(system=STATIC, distance=0.5, tray=TrayKind.STATIC, a_max=0.5, n=12),
          "robust": dict(system=PAPER, distance=0.5, tray=TrayKind.HANGING, a_max=1.0, n=16, robust_offset=0.02,
                         directions=2)}[case]
    new = plan(PlanRequest(**kw, solver=Solver.BLOCKS))
    old = plan(PlanRequest(**kw, solver=Solver.FACETS, accept=False))
    assert old.status == "optimal" and new.accepted
    assert abs(new.T - old.T) < 1e-3
    assert all(c.s_min >= 0 for c in new.checks)


def test_grid_attempts_are_infeasible_only_on_a_certificate(monkeypatch):
    """A grid size that ends on an iteration cap is 'not established' (the search goes on, one
    interval at a time, and comes back to it from the feasible size above); one with IPOPT's
    infeasibility certificate is 'infeasible' (and not tried again)."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append((what, n))
        status = {"grid 50": S.INFEASIBLE,
                  "grid 51": "Maximum_Iterations_Exceeded"}.get(what, "Solve_Succeeded")
        T_sol = 1.97 if period is None else n * period
        return {"T": T_sol, "accel": np.zeros(n), "states": []}, S.Attempt(what, n, T_sol, status, 5, 0.0, 0.0)

    monkeypatch.setattr(S, "_solve", fake)
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04, max_iter=100)
    out = S.solve(request, [PAPER, PAPER], np.array([1.0, 0.0]), 40)
    assert [w for w, _ in seen] == ["robust, rest relaxed", "grid 50", "grid 51", "grid 52",
                                    "grid 51, largest margin", "grid 51"]
    assert out.ok and len(out.accel) == 52 and out.interval == 0.04
    assert out.notes == ["50 intervals: infeasible (IPOPT's certificate)",
                         "51 intervals: not established (Maximum_Iterations_Exceeded)"]
    assert out.iterations == 30


def test_a_size_not_established_on_the_way_up_is_found_from_the_size_above(monkeypatch):
    """51 intervals capped from the stretched estimate, feasible from the 52-interval plan: the
    plan is on 51, the note of 51 is gone, 50's certificate ends the walk without a retry."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append(what)
        retry = seen.count("grid 51") > 1
        status = {"grid 50": S.INFEASIBLE,
                  "grid 51": "Solve_Succeeded" if retry else "Maximum_Iterations_Exceeded"}.get(what, "Solve_Succeeded")
        T_sol = 1.97 if period is None else n * period
        return {"T": T_sol, "accel": np.zeros(n), "states": []}, S.Attempt(what, n, T_sol, status, 5, 0.0, 0.0)

    monkeypatch.setattr(S, "_solve", fake)
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04, max_iter=100)
    out = S.solve(request, [PAPER, PAPER], np.array([1.0, 0.0]), 40)
    assert seen == ["robust, rest relaxed", "grid 50", "grid 51", "grid 52", "grid 51, largest margin", "grid 51"]
    assert out.ok and len(out.accel) == 51
    assert out.notes == ["50 intervals: infeasible (IPOPT's certificate)"]


def test_a_first_grid_size_that_works_is_followed_down(monkeypatch):
    """Feasible at the first size: shorter grids are tried from the found input until one fails;
    on the way down each size's elastic form comes first, and the size's own problem is solved only
    where that reaches the required margin (the last size's largest margin certifies it too
    short)."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append(what)
        ok = period is None or n >= 48
        T_sol = 2.0 if period is None else n * period
        if elastic:
            return ({"T": T_sol, "accel": np.zeros(n), "states": [], "s_req": mv.margin if ok else 0.004},
                    S.Attempt(what, n, T_sol, "Solve_Succeeded" if ok else S.MARGIN_BELOW, 5, 0.0, 0.0,
                              mv.margin if ok else 0.004))
        return ({"T": T_sol, "accel": np.zeros(n), "states": []},
                S.Attempt(what, n, T_sol, "Solve_Succeeded" if ok else S.INFEASIBLE, 5, 0.0, 0.0))

    monkeypatch.setattr(S, "_solve", fake)
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04, max_iter=100)
    out = S.solve(request, [PAPER], np.array([1.0, 0.0]), 40)
    assert seen == ["nominal", "grid 50", "grid 49, largest margin", "grid 49", "grid 48, largest margin", "grid 48",
                    "grid 47, largest margin"]
    assert out.ok and len(out.accel) == 48
    assert out.notes == ["47 intervals: infeasible (its largest margin is 0.004 N, an elastic solve)"]
    assert out.attempts[-1].certified_infeasible and out.attempts[-1].margin == 0.004


def test_an_elastic_solve_not_established_on_the_way_down_is_a_miss(monkeypatch):
    """Sizes whose elastic form ends on an iteration cap are not established: their own problem
    is not solved, and two such sizes in a row end the walk down (GRID_DOWN_MISSES)."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append(what)
        status = "Maximum_Iterations_Exceeded" if elastic else "Solve_Succeeded"
        T_sol = 2.0 if period is None else n * period
        return ({"T": T_sol, "accel": np.zeros(n), "states": [], "s_req": 0.0},
                S.Attempt(what, n, T_sol, status, 5, 0.0, 0.0, 0.0 if elastic else None))

    monkeypatch.setattr(S, "_solve", fake)
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04, max_iter=100)
    out = S.solve(request, [PAPER], np.array([1.0, 0.0]), 40)
    assert seen == ["nominal", "grid 50", "grid 49, largest margin", "grid 48, largest margin"]
    assert out.ok and len(out.accel) == 50
    assert out.notes == ["49 intervals: not established (Maximum_Iterations_Exceeded)",
                         "48 intervals: not established (Maximum_Iterations_Exceeded)"]


def test_the_earlier_walk_down_solves_each_size_alone(monkeypatch):
    """With ``elastic_down=False`` no elastic form is solved: the sizes' own problems, each
    certified (or not) by IPOPT."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append((what, elastic))
        ok = period is None or n >= 48
        T_sol = 2.0 if period is None else n * period
        return ({"T": T_sol, "accel": np.zeros(n), "states": []},
                S.Attempt(what, n, T_sol, "Solve_Succeeded" if ok else S.INFEASIBLE, 5, 0.0, 0.0))

    monkeypatch.setattr(S, "_solve", fake)
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04, max_iter=100,
                          strategy=Strategy(elastic_down=False))
    out = S.solve(request, [PAPER], np.array([1.0, 0.0]), 40)
    assert seen == [("nominal", False), ("grid 50", False), ("grid 49", False), ("grid 48", False), ("grid 47", False)]
    assert out.ok and len(out.accel) == 48 and out.notes == ["47 intervals: infeasible (IPOPT's certificate)"]
    with pytest.raises(ValueError, match="strategy.elastic_down must be True or False"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(elastic_down=0)).validate()


def _ipopt_option(monkeypatch, key: str) -> list:
    """The IPOPT option ``key`` of every transport NLP built from now on, in order."""
    seen = []
    real = PR.TransportNLP.__init__

    def spy(self, *args, **kw):
        seen.append(args[9][key])
        real(self, *args, **kw)

    monkeypatch.setattr(PR.TransportNLP, "__init__", spy)
    return seen


def test_both_orderings_find_the_same_grid_plan(monkeypatch):
    """MUMPS's minimum degree ordering (default) and its own choice factorize the same KKT
    systems: a small grid plan ends on the same size with the same input (to IPOPT's tolerance),
    and each ordering reaches IPOPT as its pivot order."""
    orders = _ipopt_option(monkeypatch, "ipopt.mumps_pivot_order")
    kw = dict(system=PAPER, distance=0.3, tray=TrayKind.HANGING, a_max=1.0, j_max=5.0, period=0.04)
    amd = plan(PlanRequest(**kw))
    n_amd = len(orders)
    auto = plan(PlanRequest(**kw, strategy=Strategy(ordering=Ordering.AUTO)))
    assert set(orders[:n_amd]) == {0} and set(orders[n_amd:]) == {7}
    assert amd.accepted and auto.accepted and len(amd.accel) == len(auto.accel)
    np.testing.assert_allclose(amd.accel, auto.accel, atol=1e-5)
    with pytest.raises(ValueError, match="strategy.ordering must be an Ordering"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(ordering="amd")).validate()
    with pytest.raises(ValueError, match="strategy must be a Strategy"):
        PlanRequest(PAPER, 1.0, strategy={"ordering": Ordering.AUTO}).validate()


def test_the_robust_solve_starts_pushed_inside_its_bounds_to_the_same_optimum(monkeypatch):
    """Only the robust solve's first attempt gets PUSHED (and only when the strategy asks for it);
    started near its bounds instead, it reaches the same minimum time."""
    pushes = _ipopt_option(monkeypatch, "ipopt.bound_push")
    kw = dict(system=PAPER, distance=0.5, a_max=1.0, n=16, robust_offset=0.02, directions=2, accept=False)
    pushed = plan(PlanRequest(**kw))
    near = plan(PlanRequest(**kw, strategy=Strategy(pushed_start=False)))
    assert [a.what for a in pushed.attempts] == [a.what for a in near.attempts] == ["robust"]
    assert pushes == [S.PUSHED["ipopt.bound_push"], S.IPOPT["ipopt.bound_push"]]
    assert S.PUSHED["ipopt.bound_push"] > S.IPOPT["ipopt.bound_push"]
    assert pushed.status == near.status == "optimal" and abs(pushed.T - near.T) < 1e-6


def test_the_robust_solve_from_the_seed_and_from_the_nominal_optimum_agree(monkeypatch):
    """From the seed (default: no nominal solve) or from the nominal optimum (which is solved
    first), under the monotone barrier (default) or the adaptive one on the free-time solves, from
    ``mu_init`` 1e-2 (default) or 1e-3: the same minimum time, on every start the same problem."""
    barriers = _ipopt_option(monkeypatch, "ipopt.mu_strategy")
    mu = _ipopt_option(monkeypatch, "ipopt.mu_init")
    kw = dict(system=PAPER, distance=0.5, a_max=1.0, n=16, robust_offset=0.02, directions=2, accept=False)
    seed = plan(PlanRequest(**kw))
    nominal = plan(PlanRequest(**kw, strategy=Strategy(robust_start=RobustStart.NOMINAL)))
    adaptive = plan(PlanRequest(**kw, strategy=Strategy(free_time_barrier=Barrier.ADAPTIVE)))
    low = plan(PlanRequest(**kw, strategy=Strategy(free_time_mu_init=1e-3)))
    assert [a.what for a in seed.attempts] == [a.what for a in adaptive.attempts] == ["robust"]
    assert [a.what for a in low.attempts] == ["robust"]
    assert [a.what for a in nominal.attempts] == ["nominal", "robust"]
    assert barriers == ["monotone", "monotone", "monotone", "adaptive", "monotone"]
    assert mu == [1e-2, 1e-2, 1e-2, 1e-2, 1e-3]
    assert seed.status == nominal.status == adaptive.status == low.status == "optimal"
    for other in (nominal, adaptive, low):
        assert abs(seed.T - other.T) < 1e-6
    for bad in (0.0, -1e-2, float("nan"), float("inf"), True, "1e-2"):
        with pytest.raises(ValueError, match="strategy.free_time_mu_init must be a positive finite number"):
            PlanRequest(PAPER, 1.0, strategy=Strategy(free_time_mu_init=bad)).validate()
    with pytest.raises(ValueError, match="strategy.robust_start must be a RobustStart"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(robust_start="seed")).validate()
    with pytest.raises(ValueError, match="strategy.free_time_barrier must be a Barrier"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(free_time_barrier="monotone")).validate()


def test_grid_solves_keep_the_adaptive_barrier(monkeypatch):
    """The monotone barrier is for the free-time solves only: every grid attempt, elastic or not,
    keeps IPOPT's adaptive one (measured: with the monotone one a certificate from 10 degrees ran
    into its iteration cap); every solve of a grid request, its free-time estimate too, starts the
    barrier from 1e-3 (``Strategy.free_time_mu_init`` is for the free-time plans)."""
    barriers = _ipopt_option(monkeypatch, "ipopt.mu_strategy")
    mu = _ipopt_option(monkeypatch, "ipopt.mu_init")
    periods = []
    real = S._solve

    def spy(what, mv, models, n, period, *args, **kw):
        periods.append(period)
        return real(what, mv, models, n, period, *args, **kw)

    monkeypatch.setattr(S, "_solve", spy)
    out = plan(PlanRequest(PAPER, 0.3, tray=TrayKind.HANGING, a_max=1.0, j_max=5.0, period=0.04, accept=False))
    assert out.status == "optimal" and len(barriers) == len(periods) >= 3
    assert barriers == ["monotone" if p is None else "adaptive" for p in periods]
    assert mu == [S.IPOPT["ipopt.mu_init"]] * len(periods) and S.IPOPT["ipopt.mu_init"] == 1e-3  # the estimate too


def test_seed_move_is_a_rest_to_rest_move_over_the_distance():
    for tray in (TrayKind.HANGING, TrayKind.STATIC):
        sys_ = PAPER if tray == TrayKind.HANGING else STATIC
        accel, T = S.seed_move(sys_, tray, 1.3, 1.0, None, 40, np.array([1.0, 0.0]), DEFAULT_MARGIN)
        p, v = pivot_end(accel, T / 40)
        assert abs(v) < 1e-9 and p == pytest.approx(1.3, rel=1e-9)
        assert math.isfinite(T) and T >= bang_bang_time(1.3, 1.0) * 0.999
