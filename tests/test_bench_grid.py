"""The bench's grid section: today's grid search beside the earlier one on the same requests,
ratios and verdicts from what each path returned (the plans themselves are stood in for: a
real run takes minutes and belongs to ``traydesign bench``)."""

from __future__ import annotations

from dataclasses import fields

from traydesign import bench
from traydesign.planner import RestRows, Strategy
from traydesign.planner.transport import NODES_PER_S, free_intervals


def test_the_grid_section_puts_both_searches_side_by_side(monkeypatch):
    calls = []
    cpu_by_path = {"today": 1.5, "ipopt_down": 1.8, "auto_order": 2.1, "near_start": 1.2, "earlier": 3.0}

    def path(kw):
        how = kw.get("strategy", Strategy())
        if how == Strategy.earlier():
            return "earlier"
        undone = {f.name for f in fields(Strategy) if getattr(how, f.name) != getattr(Strategy(), f.name)}
        return {frozenset(): "today", frozenset({"elastic_down"}): "ipopt_down",
                frozenset({"ordering"}): "auto_order", frozenset({"pushed_start"}): "near_start"}[frozenset(undone)]

    def fake(system, kw, solver, max_iter=3000, budget_s=None, accept=False, seed_scale=1.0):
        calls.append(dict(kw))
        key = path(kw)
        n = 66 if key == "earlier" and kw["distance"] == 3.0 else 65
        return {"wall_s": 4.0 if key == "earlier" else 2.0, "cpu_s": cpu_by_path[key], "outcome": "accepted",
                "status": "optimal", "T_s": n * 0.04, "iterations": 100, "message": "", "intervals": n,
                "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    res = bench.bench_grid(bench.BenchConfig())
    assert len(calls) == 5 * len(bench.GRID_CASES)
    for name, kw in bench.GRID_CASES:
        mine = [c for c in calls if c["distance"] == kw["distance"] and c.get("robust_offset") == kw["robust_offset"]]
        assert [path(c) for c in mine[:5]] == list(bench.GRID_PATHS)
        today, earlier = mine[0], mine[4]
        assert not {"n", "strategy"} & set(today)  # today's defaults
        assert all(set(c) - set(today) == {"strategy"} for c in mine[1:4])  # one choice undone, nothing else
        for key, ratio in (("ipopt_down", 1.2), ("auto_order", 1.4), ("near_start", 0.8)):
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
            "near_start / today: 0.80x") in text
    for change in bench.GRID_CHANGES.values():
        assert text.count(f"today {change}") == len(bench.GRID_CASES)


def test_the_earlier_estimate_is_the_planners_default_on_twenty_intervals_a_second():
    from traydesign.params import preset
    from traydesign.planner import PlanRequest

    kw = dict(bench.GRID_CASES[0][1])
    r = PlanRequest(preset("paper"), **kw)
    assert free_intervals(r, estimate_only=False) == 64 and free_intervals(r, estimate_only=True) == 40


def test_the_fastest_sweep_runs_both_ways_of_writing_the_rest_rows_side_by_side(monkeypatch):
    """Every sweep request once with divided rest rows and once with each model's own; counts,
    medians and the CPU ratio from what each returned (stood in for)."""
    calls = []

    def fake(system, kw, solver, max_iter=3000, budget_s=None, accept=False, seed_scale=1.0):
        calls.append(dict(kw))
        old = kw.get("strategy", Strategy()).rest_rows == RestRows.PER_MODEL
        outcome = "not established" if old and kw["distance"] > 3.0 else "accepted"
        return {"wall_s": 1.0, "cpu_s": 4.0 if old else 2.0, "outcome": outcome, "status": "optimal",
                "T_s": 2.0, "iterations": 50, "message": "", "intervals": 40, "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    monkeypatch.setattr(bench, "FASTEST_SWEEP", 6)
    res = bench.bench_fastest(bench.BenchConfig())
    reqs = bench.sweep_requests(6)
    far = sum(r["distance"] > 3.0 for r in reqs)
    assert 0 < far < 6
    assert [c for c in calls if c.get("strategy") == Strategy()] == [{**r, "strategy": Strategy()} for r in reqs]
    assert res["fastest_sweep_accepted"] == 6 and res["fastest_sweep_per_model_accepted"] == 6 - far
    assert res["fastest_sweep_per_model_not_established"] == far
    assert res["fastest_sweep_ratio_cpu_per_model_over_divided"] == 2.0
    text = bench.format_text({**res, "sections": ["fastest"], "bench_wall_s": 1.0})
    assert f"each model's own rest rows: {6 - far} accepted, {far} not established" in text and "(2.00x)" in text
