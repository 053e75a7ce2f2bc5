"""The bench's grid section: today's grid search beside the earlier one on the same requests,
ratios and verdicts from what each path returned (the plans themselves are stood in for: a
real run takes minutes and belongs to ``traydesign bench``)."""

from __future__ import annotations

from dataclasses import fields

from traydesign import bench
from traydesign.planner import Barrier, RestRows, RobustStart, Strategy
from traydesign.planner.transport import NODES_PER_S, free_intervals


def test_the_grid_section_puts_both_searches_side_by_side(monkeypatch):
    calls = []
    cpu_by_path = {"today": 1.5, "ipopt_down": 1.8, "auto_order": 2.1, "near_start": 1.2, "nominal_start": 1.95,
                   "adaptive_free": 1.65, "elastic_nominal": 1.725, "earlier": 3.0}

    def path(kw):
        how = kw.get("strategy", Strategy())
        if how == Strategy.earlier():
            return "earlier"
        undone = {f.name for f in fields(Strategy) if getattr(how, f.name) != getattr(Strategy(), f.name)}
        return {frozenset(): "today", frozenset({"elastic_down"}): "ipopt_down",
                frozenset({"ordering"}): "auto_order", frozenset({"pushed_start"}): "near_start",
                frozenset({"robust_start"}): "nominal_start", frozenset({"free_time_barrier"}): "adaptive_free",
                frozenset({"elastic_nominal"}): "elastic_nominal"}[frozenset(undone)]

    def fake(system, kw, solver, max_iter=3000, budget_s=None, accept=False, seed_scale=1.0):
        calls.append(dict(kw))
        key = path(kw)
        n = 66 if key == "earlier" and kw["distance"] == 3.0 else 65
        return {"wall_s": 4.0 if key == "earlier" else 2.0, "cpu_s": cpu_by_path[key], "outcome": "accepted",
                "status": "optimal", "T_s": n * 0.04, "iterations": 100, "message": "", "intervals": n,
                "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    res = bench.bench_grid(bench.BenchConfig())
    paths = len(bench.GRID_PATHS)
    assert paths == 8 and len(calls) == paths * len(bench.GRID_CASES)
    for name, kw in bench.GRID_CASES:
        mine = [c for c in calls if c["distance"] == kw["distance"] and c.get("robust_offset") == kw["robust_offset"]]
        assert [path(c) for c in mine[:paths]] == list(bench.GRID_PATHS)
        today, earlier = mine[0], mine[paths - 1]
        assert not {"n", "strategy"} & set(today)  # today's defaults
        assert all(set(c) - set(today) == {"strategy"} for c in mine[1:paths - 1])  # one choice undone, nothing else
        for key, ratio in (("ipopt_down", 1.2), ("auto_order", 1.4), ("near_start", 0.8), ("nominal_start", 1.3),
                           ("adaptive_free", 1.1), ("elastic_nominal", 1.15)):
            assert abs(res[name][f"ratio_cpu_{key}_over_today"] - ratio) < 1e-12 and res[name][f"same_plan_{key}"]
        assert earlier["strategy"].rest_rows == RestRows.PER_MODEL and earlier["n"] % 2 == 0
        assert earlier["n"] >= 30 and earlier["n"] > NODES_PER_S * 2  # the earlier 20-a-second estimate
        assert res[name]["ratio_cpu_earlier_over_today"] == 2.0
        assert res[name]["same_plan"] is (kw["distance"] != 3.0)
    assert res["grid_ratio_median_cpu"] == 2.0 and res["grid_today_summary"]["worst_wall_s"] == 2.0
    text = bench.format_text({**res, "sections": ["grid"], "bench_wall_s": 1.0})
    assert "robust grid plans, today's search vs the earlier one" in text and "other sections" not in text
    assert text.count("same plan: NO") == 1
    assert ("median CPU ratio earlier / today: 2.00x; ipopt_down / today: 1.20x; auto_order / today: 1.40x; "
            "near_start / today: 0.80x; nominal_start / today: 1.30x; adaptive_free / today: 1.10x; "
            "elastic_nominal / today: 1.15x") in text
    for change, _ in bench.GRID_CHANGES.values():
        assert text.count(f"today {change}") == len(bench.GRID_CASES)


def test_the_earlier_estimate_is_the_planners_default_on_twenty_intervals_a_second():
    from traydesign.params import preset
    from traydesign.planner import PlanRequest

    kw = dict(bench.GRID_CASES[0][1])
    r = PlanRequest(preset("paper"), **kw)
    assert free_intervals(r, estimate_only=False) == 64 and free_intervals(r, estimate_only=True) == 40


def test_the_fastest_sweep_runs_each_path_side_by_side(monkeypatch):
    """Every sweep request once on today's path and once with each choice of
    :data:`~traydesign.bench.SWEEP_CHANGES` undone; counts, medians and the CPU ratios from what
    each returned, and every accepted request of today's, the previous and the nominal-start sweep
    re-solved from perturbed seeds (stood in for: the nominal start's iteration counts move by
    40 %, the previous path's by 20 %, today's stay)."""
    calls = []
    previous = Strategy(free_time_mu_init=1e-3)
    nominal = Strategy(robust_start=RobustStart.NOMINAL, free_time_barrier=Barrier.ADAPTIVE, free_time_mu_init=1e-3)

    def fake(system, kw, solver, max_iter=3000, budget_s=None, accept=False, seed_scale=1.0):
        calls.append({**kw, "seed_scale": seed_scale})
        how = kw.get("strategy", Strategy())
        old = how.rest_rows == RestRows.PER_MODEL
        outcome = "not established" if old and kw["distance"] > 3.0 else "accepted"
        moved = {nominal: 70, previous: 60}.get(how, 50)
        its = moved if seed_scale != 1.0 else 50
        cpu = 4.0 if old else {nominal: 3.0, previous: 2.5}.get(how, 2.0)
        return {"wall_s": 1.0, "cpu_s": cpu, "outcome": outcome, "status": "optimal", "T_s": 2.0, "iterations": its,
                "message": "", "intervals": 40, "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    monkeypatch.setattr(bench, "FASTEST_SWEEP", 6)
    res = bench.bench_fastest(bench.BenchConfig())
    reqs = bench.sweep_requests(6)
    far = sum(r["distance"] > 3.0 for r in reqs)
    assert 0 < far < 6
    first = [c for c in calls if c["seed_scale"] == 1.0]
    for how in (Strategy(), Strategy(rest_rows=RestRows.PER_MODEL), previous, nominal):
        assert [c for c in first if c.get("strategy") == how] == [{**r, "strategy": how, "seed_scale": 1.0}
                                                                   for r in reqs]
    assert len([c for c in first if "strategy" in c]) == 4 * 6
    assert res["fastest_sweep_accepted"] == 6 and res["fastest_sweep_per_model_accepted"] == 6 - far
    assert res["fastest_sweep_per_model_not_established"] == far
    assert res["fastest_sweep_ratio_cpu_per_model_over_today"] == 2.0
    assert res["fastest_sweep_ratio_cpu_low_mu_over_today"] == 1.25
    assert res["fastest_sweep_ratio_cpu_nominal_start_over_today"] == 1.5
    perturbed = [c for c in calls if c["seed_scale"] != 1.0]
    assert len(perturbed) == 3 * 2 * 6 and {c["seed_scale"] for c in perturbed} == {1 + 1e-6, 1 - 1e-6}
    assert {c["strategy"] for c in perturbed} == {Strategy(), previous, nominal}
    assert res["fastest_perturbed_count"] == res["fastest_perturbed_within_goal"] == 6
    assert res["fastest_perturbed_worst"] == 0.0
    assert res["fastest_perturbed_low_mu_count"] == res["fastest_perturbed_low_mu_within_goal"] == 6
    assert abs(res["fastest_perturbed_low_mu_worst"] - 0.2) < 1e-12
    assert res["fastest_perturbed_nominal_start_count"] == 6 and res["fastest_perturbed_nominal_start_within_goal"] == 0
    assert abs(res["fastest_perturbed_nominal_start_worst"] - 0.4) < 1e-12
    text = bench.format_text({**res, "sections": ["fastest"], "bench_wall_s": 1.0})
    assert f"each model's own rest rows: {6 - far} accepted, {far} not established" in text and "(2.00x today's)" in text
    assert "(1.25x today's)" in text and "(1.50x today's)" in text
    assert ("seeds perturbed by +-1e-6, today: 6 of 6 accepted requests within +-30 % of their iterations, "
            "worst 0 %") in text
    assert "(the previous path): 6 of 6 accepted requests within +-30 % of their iterations, worst 20 %" in text
    assert "from mu_init 1e-3: 0 of 6 accepted requests within +-30 % of their iterations, worst 40 %" in text
    assert text.count("50 -> [70, 70] iterations (40 %)") == 6 and "[60, 60]" not in text


def test_undone_strategies_take_their_fields_types():
    from traydesign.planner import Ordering

    assert bench._undone({}) == Strategy()
    how = bench._undone({"ordering": "auto", "robust_start": "nominal", "free_time_mu_init": 1e-3})
    assert how.ordering is Ordering.AUTO and how.robust_start is RobustStart.NOMINAL and how.free_time_mu_init == 1e-3
    how.validate()
    for _, undo in (*bench.GRID_CHANGES.values(), *bench.SWEEP_CHANGES.values()):
        changed = bench._undone(undo)
        changed.validate()
        assert {f.name for f in fields(Strategy) if getattr(changed, f.name) != getattr(Strategy(), f.name)} == set(undo)
