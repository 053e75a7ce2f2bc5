"""The bench's grid section: today's grid search beside the earlier one on the same requests,
ratios and verdicts from what each path returned (the plans themselves are stood in for: a
real run takes minutes and belongs to ``traydesign bench``)."""

from __future__ import annotations

from traydesign import bench
from traydesign.planner import RestRows
from traydesign.planner.transport import NODES_PER_S, free_intervals


def test_the_grid_section_puts_both_searches_side_by_side(monkeypatch):
    calls = []

    def fake(system, kw, solver, max_iter=3000, budget_s=None, accept=False, seed_scale=1.0):
        calls.append(dict(kw))
        earlier = kw.get("quick_infeasible") is False
        ipopt_down = kw.get("elastic_down") is False and not earlier
        n = 66 if earlier and kw["distance"] == 3.0 else 65
        cpu = 3.0 if earlier else 1.8 if ipopt_down else 1.5
        return {"wall_s": 4.0 if earlier else 2.0, "cpu_s": cpu, "outcome": "accepted",
                "status": "optimal", "T_s": n * 0.04, "iterations": 100, "message": "", "intervals": n,
                "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    res = bench.bench_grid(bench.BenchConfig())
    assert len(calls) == 3 * len(bench.GRID_CASES)
    for name, kw in bench.GRID_CASES:
        today, ipopt_down, earlier = [c for c in calls if c["distance"] == kw["distance"]
                                      and c.get("robust_offset") == kw["robust_offset"]][:3]
        assert not {"n", "quick_infeasible", "rest_rows", "elastic_down"} & set(today)  # today's defaults
        assert {k: v for k, v in ipopt_down.items() if k not in today} == {"elastic_down": False}
        assert res[name]["ratio_cpu_ipopt_down_over_today"] == 1.2 and res[name]["same_plan_ipopt_down"]
        assert earlier["quick_infeasible"] is False and earlier["n"] % 2 == 0
        assert earlier["rest_rows"] == RestRows.PER_MODEL and earlier["elastic_down"] is False
        assert earlier["n"] >= 30 and earlier["n"] > NODES_PER_S * 2  # the earlier 20-a-second estimate
        assert res[name]["ratio_cpu_earlier_over_today"] == 2.0
        assert res[name]["same_plan"] is (kw["distance"] != 3.0)
    assert res["grid_ratio_median_cpu"] == 2.0 and res["grid_today_summary"]["worst_wall_s"] == 2.0
    text = bench.format_text({**res, "sections": ["grid"], "bench_wall_s": 1.0})
    assert "robust grid plans, today's search vs the earlier one" in text and "other sections" not in text
    assert text.count("same plan: NO") == 1
    assert "median CPU ratio earlier / today: 2.00x; ipopt_down / today: 1.20x" in text
    assert text.count("today with IPOPT's certificates on the way down") == len(bench.GRID_CASES)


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
        old = kw.get("rest_rows") == RestRows.PER_MODEL
        outcome = "not established" if old and kw["distance"] > 3.0 else "accepted"
        return {"wall_s": 1.0, "cpu_s": 4.0 if old else 2.0, "outcome": outcome, "status": "optimal",
                "T_s": 2.0, "iterations": 50, "message": "", "intervals": 40, "attempts": [], "s_min_simulated": 0.001}

    monkeypatch.setattr(bench, "_timed_plan", fake)
    monkeypatch.setattr(bench, "FASTEST_SWEEP", 6)
    res = bench.bench_fastest(bench.BenchConfig())
    reqs = bench.sweep_requests(6)
    far = sum(r["distance"] > 3.0 for r in reqs)
    assert 0 < far < 6
    assert [c for c in calls if c.get("rest_rows") == RestRows.DIVIDED] == [{**r, "rest_rows": RestRows.DIVIDED}
                                                                             for r in reqs]
    assert res["fastest_sweep_accepted"] == 6 and res["fastest_sweep_per_model_accepted"] == 6 - far
    assert res["fastest_sweep_per_model_not_established"] == far
    assert res["fastest_sweep_ratio_cpu_per_model_over_divided"] == 2.0
    text = bench.format_text({**res, "sections": ["fastest"], "bench_wall_s": 1.0})
    assert f"each model's own rest rows: {6 - far} accepted, {far} not established" in text and "(2.00x)" in text
