"""The planner's budget and search strategy: a request cut off by its CPU budget is "not
established" (never infeasible), the grid search starts from the relaxed free-time problem,
robust problems are solved by working sets of models, and a first robust solve that fails
falls back to the seed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from traydesign.params import preset
from traydesign.planner import Barrier, PlanRequest, RobustStart, Strategy, TrayKind, plan
from traydesign.planner import problem as PR
from traydesign.planner import solve as S
from traydesign.planner.model import DEFAULT_MARGIN, REST, displaced, offset_models

PAPER = preset("paper")
X = np.array([1.0, 0.0])


def _fake(statuses: dict, seen: list, T_free: float = 2.0):
    """A stand-in for one IPOPT solve: the status by the attempt's name (default success)."""
    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append({"what": what, "models": len(models), "cap_s": cap_s, "relaxed": relaxed_rest, "T": T,
                     "barrier": mv.strategy.free_time_barrier, "mu_init": mv.strategy.free_time_mu_init})
        T_sol = T_free if period is None else n * period
        return ({"T": T_sol, "accel": np.zeros(n), "states": []},
                S.Attempt(what, n, T_sol, statuses.get(what, "Solve_Succeeded"), 5, 0.0, 0.0))
    return fake


def test_a_spent_budget_leaves_the_plan_not_established_without_solving():
    out = plan(PlanRequest(PAPER, 0.5, TrayKind.HANGING, a_max=2.0, n=20, budget_s=1e-9))
    assert out.status == "solver_failed" and not out.accepted
    assert [a.status for a in out.attempts] == [S.OUT_OF_BUDGET] and out.iterations == 0
    assert "not established within the CPU budget" in out.message


def test_ipopts_cpu_limit_is_not_established_and_the_search_goes_on(monkeypatch):
    seen = []
    monkeypatch.setattr(S, "_solve", _fake({"grid 50": "Maximum_CpuTime_Exceeded", "grid 51": S.INFEASIBLE}, seen))
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04)
    out = S.solve(request, [PAPER], X, 40)
    assert out.ok and len(out.accel) == 52
    assert out.notes == ["50 intervals: not established (Maximum_CpuTime_Exceeded)",
                         "51 intervals: infeasible (IPOPT's certificate)"]


def test_the_walk_down_stops_when_the_budget_is_spent(monkeypatch):
    seen = []
    monkeypatch.setattr(S, "_solve", _fake({"grid 49": S.OUT_OF_BUDGET}, seen))
    request = PlanRequest(PAPER, 1.0, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, period=0.04)
    out = S.solve(request, [PAPER], X, 40)
    assert [s["what"] for s in seen] == ["nominal", "grid 50", "grid 49, largest margin", "grid 49"]
    assert out.ok and len(out.accel) == 50 and out.notes == [f"49 intervals: not established ({S.OUT_OF_BUDGET})"]


def test_budget_options_are_what_is_left():
    assert S.Budget(None).options() == {} and math.isinf(S.Budget(None).left())
    b = S.Budget(100.0)
    left = b.options()["ipopt.max_cpu_time"]
    assert 0 < left <= 100.0
    assert b.options(cap=5.0)["ipopt.max_cpu_time"] == 5.0
    assert S.Budget(-1.0).left() < 0 and S.Budget(-1.0).options()["ipopt.max_cpu_time"] > 0


def test_the_request_refuses_a_bad_budget():
    for bad in (0.0, -1.0, math.nan, "5"):
        with pytest.raises(ValueError, match="budget_s"):
            PlanRequest(PAPER, 1.0, budget_s=bad).validate()


def test_a_grid_search_starts_from_the_relaxed_free_time_problem(monkeypatch):
    seen = []
    monkeypatch.setattr(S, "_solve", _fake({}, seen))
    models = [PAPER, displaced(PAPER, 0.05, 0.0), displaced(PAPER, -0.05, 0.0)]
    S.solve(PlanRequest(PAPER, 1.0, a_max=1.0, period=0.04), models, X, 40)
    assert [(s["what"], s["relaxed"]) for s in seen[:1]] == [("robust, rest relaxed", True)]
    assert all(not s["relaxed"] for s in seen[1:]) and seen[1]["what"] == "grid 50"
    seen.clear()
    S.solve(PlanRequest(PAPER, 1.0, a_max=1.0), models, X, 40)  # free time: the exact problem is the answer
    assert [(s["what"], s["relaxed"]) for s in seen] == [("robust", False)]
    seen.clear()
    S.solve(PlanRequest(PAPER, 1.0, a_max=1.0, period=0.04, strategy=Strategy(robust_start=RobustStart.NOMINAL)),
            models, X, 40)
    assert [(s["what"], s["relaxed"]) for s in seen[:2]] == [("nominal", False), ("robust, rest relaxed", True)]


def test_the_first_working_set_is_the_nominal_model_and_those_along_the_move():
    models = [displaced(PAPER, dx, dy) for dx, dy in offset_models(PAPER, 0.05, 8)]
    assert S.along(models, X) == [0, 1, 5]
    assert S.along(models, np.array([0.0, 1.0])) == [0, 3, 7]


def test_models_that_miss_a_row_join_the_working_set(monkeypatch):
    seen = []
    monkeypatch.setattr(S, "_solve", _fake({}, seen, T_free=2.5))
    models = [displaced(PAPER, dx, dy) for dx, dy in offset_models(PAPER, 0.05, 8)]
    checked = []

    def satisfied(m, nominal, mv, accel, h, relaxed_rest):
        i = models.index(m)
        checked.append(i)
        return i not in (3, 7) or len(checked) > 6  # the models across the move miss a row at first
    monkeypatch.setattr(S, "satisfied", satisfied)
    out = S.solve(PlanRequest(PAPER, 1.0, a_max=1.0), models, X, 40)
    assert [(s["what"], s["models"]) for s in seen] == [("robust on 3 of 9 models", 3),
                                                         ("robust on 5 of 9 models", 5)]
    assert checked[:6] == [2, 3, 4, 6, 7, 8] and checked[6:] == [2, 4, 6, 8]
    assert seen[0]["cap_s"] == seen[1]["cap_s"] == S.ROBUST_FIRST_CPU_S
    assert out.ok and out.notes == ["4 of 9 models met every row at the optimum of the others"]


def test_working_sets_give_the_whole_problems_optimum():
    """The same minimum time as the problem with every model at once, and the left-out models
    meet the margin by the pyramid's LP, which never exceeds the cone's (contact SOCP) margin."""
    from traydesign.planner.model import planned_margins, simulate_model

    models = [displaced(PAPER, dx, dy) for dx, dy in offset_models(PAPER, 0.02, 4)]
    request = PlanRequest(PAPER, 0.5, a_max=1.0, n=16, robust_offset=0.02, directions=4)
    mv = S.Move(request.tray, 0.5, X, 1.0, None, None, request.margin, S.Budget(None), request.start)
    a0, T0 = S.seed_move(PAPER, TrayKind.HANGING, 0.5, 1.0, None, 16, X, request.margin)
    nom, att = S._solve("nominal", mv, models[:1], 16, None, a0, T0, 3000)
    whole, att_w = S._solve("robust", mv, models, 16, None, nom["accel"], nom["T"], 3000)
    work, atts, checked = S._working("robust", mv, models, 16, None, nom["accel"], nom["T"], 3000)
    assert att_w.ok and atts[-1].ok and checked > 0
    assert abs(work["T"] - whole["T"]) < 1e-6
    h = work["T"] / 16
    for m in models:
        s_pyr = PR.pyramid_margins(m, TrayKind.HANGING, work["accel"], h, X)
        zs = simulate_model(m, work["accel"], h, np.array([1.0, 0.0, 0.0]))
        v = np.concatenate([[0.0], np.cumsum(work["accel"]) * h])
        s_cone = planned_margins(m, TrayKind.HANGING, zs, v, work["accel"], np.array([1.0, 0.0, 0.0]))[0]
        assert np.all(s_pyr >= request.margin - 1e-6)
        assert np.all(s_pyr <= s_cone + 1e-6)


def test_a_robust_solve_cut_off_falls_back_to_the_seed_uncapped(monkeypatch):
    """Cut off from its first start (the seed pushed inside its bounds, or the nominal optimum):
    the seed again, as near its bounds as the other solves, with no cap and under the adaptive
    barrier from the same ``mu_init`` (not the first solve again)."""
    models = [PAPER, displaced(PAPER, 0.05, 0.0)]
    seed_accel, seed_T = S.seed_move(PAPER, TrayKind.HANGING, 1.0, 1.0, None, 40, X, DEFAULT_MARGIN)
    for start, first in ((RobustStart.SEED, []), (RobustStart.NOMINAL, ["nominal"])):
        seen = []
        monkeypatch.setattr(S, "_solve", _fake({"robust": "Maximum_CpuTime_Exceeded"}, seen))
        out = S.solve(PlanRequest(PAPER, 1.0, a_max=1.0, strategy=Strategy(robust_start=start)), models, X, 40)
        assert [s["what"] for s in seen] == [*first, "robust", "robust from the seed"]
        assert seen[-2]["cap_s"] == S.ROBUST_FIRST_CPU_S and seen[-1]["cap_s"] is None and out.ok
        assert seen[-1]["T"] == pytest.approx(seed_T)
        assert (seen[-2]["T"] == pytest.approx(seed_T)) is (start == RobustStart.SEED)
        assert seen[-2]["barrier"] == Barrier.MONOTONE and seen[-1]["barrier"] == Barrier.ADAPTIVE
        assert seen[-2]["mu_init"] == seen[-1]["mu_init"] == Strategy().free_time_mu_init


def test_the_elastic_solve_holds_the_models_displaced_along_the_move(monkeypatch):
    """On the way down the size's elastic form is solved on the displaced models along the move
    only (a relaxation of the size's problem, as the set with the nominal model is), unless the
    strategy keeps the nominal model; with no displaced model it is the nominal model alone."""
    def run(models, how):
        seen = []

        def fake(what, mv, ms, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
                 pushed=False):
            seen.append((what, [models.index(m) for m in ms]))
            status = S.MARGIN_BELOW if elastic else "Solve_Succeeded"
            T_sol = 2.0 if period is None else n * period
            return ({"T": T_sol, "accel": np.zeros(n), "states": [], "s_req": 0.004},
                    S.Attempt(what, n, T_sol, status, 5, 0.0, 0.0, 0.004 if elastic else None))

        monkeypatch.setattr(S, "_solve", fake)
        out = S.solve(PlanRequest(PAPER, 1.0, a_max=1.0, period=0.04, strategy=how), models, X, 40)
        assert out.ok and len(out.accel) == 50 and out.notes[-1].startswith("49 intervals: infeasible")
        return dict(seen)["grid 49, largest margin"]

    three = [PAPER, displaced(PAPER, 0.05, 0.0), displaced(PAPER, -0.05, 0.0)]
    assert run(three, Strategy()) == [1, 2]
    assert run(three, Strategy(elastic_nominal=True)) == [0, 1, 2]
    across = [PAPER, displaced(PAPER, 0.0, 0.05), displaced(PAPER, 0.0, -0.05)]
    assert run(across, Strategy()) == [0]
    with pytest.raises(ValueError, match="strategy.elastic_nominal must be True or False"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(elastic_nominal=1)).validate()


def test_the_relaxed_problem_bands_every_models_rest_rows():
    models = [PAPER, displaced(PAPER, 0.02, 0.0), displaced(PAPER, 0.0, 0.02)]
    exact = PR.TransportNLP(models, TrayKind.HANGING, 0.5, X, 6, 1.0, None, None, None)
    relaxed = PR.TransportNLP(models, TrayKind.HANGING, 0.5, X, 6, 1.0, None, None, None, relaxed_rest=True)
    assert len(exact.rest_rows) == 1 and len(relaxed.rest_rows) == 3  # only the one across the move is banded
    for r in relaxed.rest_rows:
        np.testing.assert_array_equal(relaxed.ubg[r], PR.REST_TOL)
    assert np.all(exact.lbg[exact.rest_rows[0]] == -PR.REST_TOL)


def test_the_relaxed_free_time_is_a_lower_estimate_and_the_grid_plan_replays():
    """On a small grid plan: the relaxed free-time optimum is below the grid's answer, the grid
    answer is feasible on every planned model in replay (s_min >= 0), and the size below it is
    either certified infeasible or reported as not established."""
    request = PlanRequest(PAPER, 0.5, TrayKind.HANGING, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.02,
                          directions=2, n=20, period=0.08)
    out = plan(request)
    assert out.accepted and all(c.s_min >= 0 for c in out.checks) and len(out.checks) == 3
    relaxed = next(a for a in out.attempts if a.what == "robust, rest relaxed")
    assert relaxed.T <= out.T + 1e-9
    below = [a for a in out.attempts if a.what.startswith(f"grid {len(out.accel) - 1}")]
    assert below and not below[-1].ok
    assert any(n.startswith(f"{len(out.accel) - 1} intervals: ") for n in out.notes)


def test_two_certificates_agree_and_the_elastic_solve_finds_a_grids_largest_margin():
    """The grid one interval shorter than the plan: the walk down's elastic solve is certified
    infeasible by IPOPT (the move itself does not fit, whatever the margin), and so is the size's
    own problem, with and without the heuristic of GRID_QUICK (sooner with it); the plan is the same
    either way.  On the plan's grid, asked for more margin than the object has even at rest, the
    elastic solve says so with the largest margin: at least the plan's own, at most the rest's."""
    from traydesign import threads
    from traydesign.planner.model import rest_margin

    plans = {q: plan(PlanRequest(PAPER, 0.5, a_max=1.0, j_max=5.0, period=0.04, accept=False,
                                 strategy=Strategy(quick_infeasible=q)))
             for q in (True, False)}
    quick, plain = plans[True], plans[False]
    assert quick.status == plain.status == "optimal" and len(quick.accel) == len(plain.accel)
    assert np.max(np.abs(quick.accel - plain.accel)) < 1e-9
    n, h = len(quick.accel), 0.04
    for p in plans.values():
        assert p.notes == [f"{n - 1} intervals: infeasible (IPOPT's certificate)"]
        assert p.attempts[-1].what == f"grid {n - 1}, largest margin" and p.attempts[-1].certified_infeasible
    mv = {q: S.Move(TrayKind.HANGING, 0.5, X, 1.0, 5.0, None, DEFAULT_MARGIN, S.Budget(None), REST, Strategy(quick_infeasible=q))
          for q in (True, False)}
    own = {q: S._grid(mv[q], [PAPER], n - 1, h, quick.accel, n * h, 300)[1][-1] for q in (True, False)}
    assert all(a.status == S.INFEASIBLE for a in own.values())
    assert own[True].iterations < own[False].iterations
    sol, same = S._largest_margin(mv[True], [PAPER], n, h, quick.accel, n * h, 300)
    assert same.ok and same.margin >= DEFAULT_MARGIN - S.ELASTIC_GAP and sol["s_req"] == same.margin
    greedy = S.Move(TrayKind.HANGING, 0.5, X, 1.0, 5.0, None, 0.5, S.Budget(None), REST)
    _, most = S._largest_margin(greedy, [PAPER], n, h, quick.accel, n * h, 300)
    assert most.status == S.MARGIN_BELOW and most.certified_infeasible
    assert np.min(quick.s_planned) - 1e-6 <= most.margin <= rest_margin(PAPER) + 1e-9
    assert threads.casadi_blas_threads() in (None, 1)  # every solve on one BLAS thread: the same iterates anywhere
    if threads.casadi_blas_threads() is not None:  # and it is the library MUMPS runs on, not a second copy
        import ctypes
        import os

        loaded = ctypes.CDLL(threads.OPENBLAS, mode=os.RTLD_NOLOAD | os.RTLD_LAZY)
        assert loaded._handle == threads.casadi_openblas()._handle


def test_the_request_refuses_a_non_boolean_heuristic_switch():
    with pytest.raises(ValueError, match="quick_infeasible"):
        PlanRequest(PAPER, 1.0, strategy=Strategy(quick_infeasible=1)).validate()


def test_a_robust_grid_plan_estimates_its_size_on_a_coarser_free_time_problem():
    from traydesign.planner.request import max_interval
    from traydesign.planner.transport import ESTIMATE_NODES_PER_S, NODES_PER_S, free_intervals

    grid = PlanRequest(PAPER, 1.0, a_max=1.0, robust_offset=0.05, directions=2, period=0.04)
    T_est = 2 * math.sqrt(1.0) + 1.2
    assert free_intervals(grid, estimate_only=True) == 40 == math.ceil(ESTIMATE_NODES_PER_S * T_est) + 1
    assert free_intervals(grid, estimate_only=False) == 64 == math.ceil(NODES_PER_S * T_est)
    assert free_intervals(PlanRequest(PAPER, 1.0, n=50, period=0.04), estimate_only=True) == 50
    assert free_intervals(PlanRequest(PAPER, 1.0, n=31), estimate_only=False) == 32  # counts are even
    assert max_interval(PAPER, TrayKind.HANGING) > T_est / 40  # the paper's swing: 12 a second resolve it


def test_models_within_two_millimetres_get_the_rest_band_and_are_checked_not_solved():
    """An object displaced by at most NEAR_OFFSET has rest rows that would nearly repeat the
    nominal model's (IPOPT stalled on them for minutes): they get the band, so the robust plan
    is the nominal optimum checked on them, replayed and accepted on every planned model."""
    nominal = PAPER
    assert not PR.banded(nominal, nominal, X)
    assert PR.banded(displaced(PAPER, PR.NEAR_OFFSET, 0.0), nominal, X)
    assert PR.banded(displaced(PAPER, -0.0015, 0.0), nominal, X)
    assert not PR.banded(displaced(PAPER, 0.0021, 0.0), nominal, X)  # along the move, farther: exact rows
    assert PR.banded(displaced(PAPER, 0.0, 0.05), nominal, X)  # across it: the band at any offset
    models = [displaced(PAPER, dx, dy) for dx, dy in offset_models(PAPER, 0.002, 2)]
    assert S.along(models, X) == [0]
    robust = plan(PlanRequest(PAPER, 1.0, a_max=1.0, robust_offset=0.002, directions=2))
    nom = plan(PlanRequest(PAPER, 1.0, a_max=1.0))
    assert robust.accepted and len(robust.checks) == 3 and all(c.s_min >= 0 for c in robust.checks)
    assert [a.what for a in robust.attempts] == ["robust on 1 of 3 models"]
    assert abs(robust.T - nom.T) < 1e-6


def test_the_coarse_estimate_still_resolves_a_fast_swing(monkeypatch):
    from traydesign.planner import transport

    monkeypatch.setattr(transport, "max_interval", lambda system, tray: 0.01)  # a swing 20 times faster
    grid = PlanRequest(PAPER, 1.0, a_max=1.0, robust_offset=0.05, directions=2, period=0.04)
    assert transport.free_intervals(grid, estimate_only=True) == 320  # 3.2 s / 0.01 s, not 12 a second


def test_a_certified_free_time_solve_is_not_a_certified_grid_size(monkeypatch):
    """The robust free-time solve certified infeasible on 40 intervals (then solved from the seed):
    the grid search still tries a 40-interval grid on its way down."""
    seen = []

    def fake(what, mv, models, n, period, accel, T, max_iter, cap_s=None, relaxed_rest=False, elastic=False,
             pushed=False):
        seen.append(what)
        if period is None:
            status = S.INFEASIBLE if what == "robust, rest relaxed" else "Solve_Succeeded"
            return {"T": 1.77, "accel": np.zeros(n), "states": []}, S.Attempt(what, n, 1.77, status, 5, 0.0, 0.0)
        status = "Solve_Succeeded" if n >= 38 else S.INFEASIBLE
        return ({"T": n * period, "accel": np.zeros(n), "states": []},
                S.Attempt(what, n, n * period, status, 5, 0.0, 0.0))

    monkeypatch.setattr(S, "_solve", fake)
    models = [PAPER, displaced(PAPER, 0.05, 0.0), displaced(PAPER, -0.05, 0.0)]
    out = S.solve(PlanRequest(PAPER, 1.0, a_max=1.0, period=0.04), models, X, 40)
    assert "grid 40" in seen and out.ok and len(out.accel) == 38
    assert out.notes == ["37 intervals: infeasible (IPOPT's certificate)"]



D3 = np.array([1.0, 0.0, 0.0])


def _arrival_states(models, accel, h=0.05):
    return [PR.simulate_states(m, TrayKind.HANGING, accel, h, X)[-1] for m in models]


def _rows(fn, zs):
    return np.asarray(fn(np.concatenate(zs)), float).ravel()


def test_divided_rest_rows_are_newtons_recursion_of_the_models_own_rows():
    """The divided rows equal the textbook recursion on the raw rows (an independent formula), so
    they vanish together with them: the same equalities."""
    models = [PAPER, displaced(PAPER, 0.04, 0.0), displaced(PAPER, 0.02, 0.0)]
    zs = _arrival_states(models, np.random.default_rng(0).uniform(-1, 1, 12))
    raw = [_rows(PR._rest_fn(m, D3), [z]) for m, z in zip(models, zs)]
    nu = [PR.swing_node(m, PAPER, D3) for m in models]
    assert nu[0] == 0.0 and nu[1] > nu[2] > 0  # the object farther out: a longer pendulum
    div = [_rows(PR.divided_rest_fn(models[:j + 1], D3), zs[:j + 1]) for j in range(3)]
    first01, first12 = (raw[1] - raw[0]) / (nu[1] - nu[0]), (raw[2] - raw[1]) / (nu[2] - nu[1])
    np.testing.assert_allclose(div[0], raw[0], rtol=1e-14, atol=1e-16)
    np.testing.assert_allclose(div[1], first01, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(div[2], (first12 - first01) / (nu[2] - nu[0]), rtol=1e-6, atol=1e-9)
    with pytest.raises(ValueError, match="alike"):
        PR.divided_rest_fn([PAPER, displaced(PAPER, 0.04, 0.0), displaced(PAPER, -0.04, 0.0)], D3)


def test_the_object_ahead_and_behind_swings_alike_so_only_one_gets_rest_rows():
    """Twins: the object 4 cm ahead of and behind the nominal position give the same rest rows
    on any input (a planar pendulum of the same equivalent length); across the move it is not
    planar.  The NLP keeps the nominal and one of the pair."""
    ahead, behind, side = displaced(PAPER, 0.04, 0.0), displaced(PAPER, -0.04, 0.0), displaced(PAPER, 0.0, 0.04)
    zs = _arrival_states([ahead, behind], np.random.default_rng(1).uniform(-1, 1, 12))
    np.testing.assert_allclose(_rows(PR._rest_fn(ahead, D3), zs[:1]), _rows(PR._rest_fn(behind, D3), zs[1:]),
                               rtol=1e-9, atol=1e-12)
    assert PR.twins(ahead, behind, PAPER, D3) and not PR.twins(ahead, PAPER, PAPER, D3)
    assert not PR.planar(side, D3) and not PR.twins(side, displaced(PAPER, 0.0, -0.04), PAPER, D3)
    nlp = PR.TransportNLP([PAPER, ahead, behind], TrayKind.HANGING, 0.5, X, 6, 1.0, None, None, None)
    assert nlp.divided_models == [PAPER, ahead]
    per_model = PR.TransportNLP([PAPER, ahead, behind], TrayKind.HANGING, 0.5, X, 6, 1.0, None, None, None,
                                rest_rows=PR.RestRows.PER_MODEL)
    assert per_model.nlp.n_g == nlp.nlp.n_g + 2
    # the nominal object off the line of the move: ahead and behind share a node but swing out of
    # the plane, so both keep rows (the one behind its own)
    off_line = displaced(PAPER, 0.0, 0.01)
    pair = [displaced(off_line, 0.04, 0.0), displaced(off_line, -0.04, 0.0)]
    assert not PR.twins(*pair, off_line, D3)
    nlp = PR.TransportNLP([off_line, *pair], TrayKind.HANGING, 0.5, X, 6, 1.0, None, None, None)
    assert nlp.divided_models == [off_line, pair[0]] and nlp.nlp.n_g == per_model.nlp.n_g


def test_divided_rest_rows_are_far_better_conditioned_than_the_models_own():
    """The rest rows of the nominal model and the object 4 cm ahead and behind, as functions of
    the shared input (central differences through the simulation): per model they are rank
    deficient (the twins), without the twin nearly parallel, divided well apart."""
    models = [PAPER, displaced(PAPER, 0.04, 0.0), displaced(PAPER, -0.04, 0.0)]
    accel = np.array([0.8, 0.4, 0.0, -0.3, -0.6, -0.3])

    def rows(a, how):
        zs = _arrival_states(models, a, 0.3)
        if how == "divided":
            return np.concatenate([_rows(PR.divided_rest_fn(models[:j + 1], D3), zs[:j + 1]) for j in range(2)])
        raw = [_rows(PR._rest_fn(m, D3), [z]) for m, z in zip(models, zs)]
        return np.concatenate(raw if how == "per model" else raw[:2])

    def inverse_condition(how):
        J = np.column_stack([(rows(accel + 1e-6 * e, how) - rows(accel - 1e-6 * e, how)) / 2e-6 for e in np.eye(6)])
        sv = np.linalg.svd(J, compute_uv=False)
        return sv[-1] / sv[0]

    per_model, no_twin, divided = (inverse_condition(h) for h in ("per model", "no twin", "divided"))
    assert per_model < 1e-9 and divided > 10 * no_twin and divided > 1e-3

def test_divided_rest_rows_give_the_plan_of_the_models_own_rows_and_of_the_facet_nlp():
    """Same answers, three ways: the robust free-time plan (0.3 m, 2 cm ahead and behind, 12
    intervals) with divided rest rows, with each model's own (the earlier block NLP) and on the
    facet NLP (facet rows, MX derivatives, its own seed) agrees to 1e-6 s."""
    from traydesign.planner import Solver

    kw = dict(a_max=1.0, robust_offset=0.02, directions=2, n=12, accept=False)
    divided = plan(PlanRequest(PAPER, 0.3, **kw))
    per_model = plan(PlanRequest(PAPER, 0.3, strategy=Strategy(rest_rows=PR.RestRows.PER_MODEL), **kw))
    facets = plan(PlanRequest(PAPER, 0.3, solver=Solver.FACETS, **kw))
    assert divided.status == per_model.status == facets.status == "optimal"
    assert divided.T == pytest.approx(per_model.T, abs=1e-6) and divided.T == pytest.approx(facets.T, abs=1e-6)

def test_the_request_refuses_a_rest_rows_that_is_not_the_enum():
    with pytest.raises(ValueError, match="strategy.rest_rows must be a RestRows"):
        PlanRequest(PAPER, 0.5, strategy=Strategy(rest_rows="divided")).validate()
