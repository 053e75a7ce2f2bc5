"""The calibrated candidate: the rope length a calibration at rest measures, the belief it
designs on, and the plans it asks a board and a Monte Carlo for."""

from __future__ import annotations

import math

import numpy as np
import pytest

from traydesign.controllers.shaping import GridMove
from traydesign.models import hanging_rotation
from traydesign.params import preset
from traydesign.scoreboard import (CALIBRATED_LENGTH_STEP, Candidate, ControllerModel, FastestRequest, NoPlan, Task,
                                   board_requests, build, calibrated_start, loop_mpc_options, Loop, plan_request,
                                   scenario, scenario_kind, tray_rest_distance)
from traydesign.studies import robustness as R

PAPER = preset("paper")
CAL, FAST = Candidate.parse("fastest-cal+mpc"), Candidate.parse("fastest+mpc")


@pytest.mark.parametrize("changes", [{}, {"offset_x": 0.05}, {"offset_x": -0.03, "offset_y": 0.04},
                                     {"length": 0.27, "height": 0.14, "obj_mass": 0.4}])
def test_the_calibration_measures_the_rope_length_whatever_the_tilt(changes):
    """The tray centre hangs the rope length plus half the tray's thickness from the pivot: an
    object off the centre tilts the tray (the centre moves sideways, the distance stays)."""
    true = PAPER.with_(**changes)
    d = tray_rest_distance(true)
    assert d == pytest.approx(true.length + true.tray.thickness / 2, abs=1e-15)
    model = ControllerModel(PAPER, 0.8, calibrated_start(true)[1], tray_rest_distance=d)
    assert model.measured_length == pytest.approx(true.length, abs=1e-15)
    tilt = math.degrees(math.acos(min(1.0, hanging_rotation(true)[2, 2])))  # body z from world z
    assert (tilt > 1.0) == bool(changes.get("offset_x") or changes.get("offset_y"))


def test_the_calibrated_belief_rounds_the_measured_length_and_drops_the_told_scale():
    told = ControllerModel(PAPER, 1.2, (0.01, 0.0), tray_rest_distance=0.3183 + PAPER.tray.thickness / 2)
    cal = told.calibrated()
    assert cal.system.length == 0.32 and cal.length_scale == 1.0 and cal.tray_rest_xy == told.tray_rest_xy
    assert cal.system == PAPER.with_(length=0.32) and cal.calibrated() == cal  # idempotent
    assert abs(cal.system.length - told.measured_length) <= CALIBRATED_LENGTH_STEP / 2
    assert ControllerModel(PAPER, 0.8).calibrated() == ControllerModel(PAPER, 0.8)  # nothing measured: as told
    exact = ControllerModel(PAPER, 0.8, tray_rest_distance=tray_rest_distance(PAPER)).calibrated()
    assert exact.system is PAPER and exact.believed_system is PAPER  # the told system itself: plans shared
    for bad in (0.0, -0.3, math.nan, math.inf, True, "0.3"):
        with pytest.raises(ValueError, match="tray_rest_distance must be a positive distance"):
            ControllerModel(PAPER, tray_rest_distance=bad)
    with pytest.raises(ValueError, match="tray_rest_distance: 0.001 m leaves no rope"):
        ControllerModel(PAPER, tray_rest_distance=0.001).calibrated()


@pytest.mark.parametrize("kind", ["length-20pct", "length+20pct"])
def test_in_the_length_scenarios_the_calibrated_candidate_plans_and_stabilizes_the_true_length(kind):
    """Told a rope 20 % off, the calibrated candidate asks for the nominal scenario's plan (the
    board solves it once) and designs its MPC on the measured length; the uncalibrated one plans
    and designs on what it was told."""
    task = Task(1.0)
    sc, nominal = (scenario(scenario_kind(k), task, PAPER, 12.0) for k in (kind, "nominal"))
    assert plan_request(CAL, task, sc.model) == plan_request(FAST, task, nominal.model)
    told = plan_request(FAST, task, sc.model)
    assert isinstance(told, FastestRequest) and told.system.length == pytest.approx(0.3 * sc.model.length_scale)
    assert len(board_requests([CAL, FAST], [(task, sc.model), (task, nominal.model)])) == 2
    plan = GridMove(np.r_[np.full(25, 1.0), np.full(25, -1.0)] * 0.4, task.control_period)
    task_fit = Task(plan.distance, task.limits, task.control_period)
    _, info_cal = build(CAL, task_fit, sc.model, plan=plan)
    _, info_fast = build(FAST, task_fit, sc.model, plan=plan)
    _, info_nom = build(FAST, task_fit, nominal.model, plan=plan)
    assert info_cal["length"] == pytest.approx(info_nom["length"], rel=1e-12)
    assert info_fast["length"] == pytest.approx(info_nom["length"] * sc.model.length_scale, rel=1e-9)
    est = R.estimator_of(R.config(quick=True))
    sched = loop_mpc_options(CAL, Loop.HARDWARE, est, 2e-3, 0.04, sc.model)
    assert sched == loop_mpc_options(FAST, Loop.HARDWARE, est, 2e-3, 0.04, nominal.model)


def test_the_monte_carlo_asks_one_calibrated_plan_per_measured_length_step():
    """Over sampled rope lengths the calibrated candidate needs one plan per centimetre of
    measured length, the uncalibrated one the nominal plan only (the same as the calibrated
    one's at 0.30 m); each sample's request is its own measured length rounded."""
    cfg = R.config(samples=40, candidates=["fastest-cal+mpc", "fastest+mpc"])
    values = [R.sample(cfg, i)[1] for i in range(cfg["samples"])]
    task = R.task_of(cfg, cfg["distance"])
    beliefs = [R.situation(cfg, v).belief for v in values]
    requests = board_requests([CAL, FAST], [(task, b) for b in beliefs])
    lengths = {round(b.measured_length, 2) for b in beliefs}
    assert len(requests) == len(lengths | {0.3}) and len(lengths) >= 8  # 0.30 m: the nominal plan itself
    for v, b in zip(values, beliefs):
        true = R.unc.parse(cfg["uncertainty"]).apply(v)["system"]
        assert b.measured_length == pytest.approx(true.length, abs=1e-12)
        assert plan_request(CAL, task, b).system.length == pytest.approx(round(true.length, 2), abs=1e-12)
        assert plan_request(FAST, task, b).system == R.unc.parse(cfg["uncertainty"]).nominal()


def test_a_sample_without_an_accepted_plan_fails_and_is_counted():
    cfg = R.config(samples=3, candidates=["fastest-cal+mpc"])
    seeds, values = zip(*(R.sample(cfg, i) for i in range(3)))
    task = R.task_of(cfg, cfg["distance"])
    plans = {plan_request(CAL, task, R.situation(cfg, v).belief): NoPlan("no accepted plan (stand-in)") for v in values}
    runs = [R.run_candidate(cfg, "fastest-cal+mpc", s, v, plans) for s, v in zip(seeds, values)]
    assert all(r["no_plan"] == "no accepted plan (stand-in)" and not r["passes"] and not r["slid"] for r in runs)
    outs = [{"rest_margin": 0.01, "runs": {"fastest-cal+mpc": r}} for r in runs]
    res, extra = R._summarize(outs, "fastest-cal+mpc", list(seeds), list(values))
    assert res["no_plan"] == 3 and res["p_fail"] == 1.0 and res["p_slide"] == 0.0 and res["p_unsettled"] == 0.0
    assert res["worst_samples"] == [] and res["s_min_p05"] is None and res["task_time_s"]["p50"] is None


def test_a_sample_without_a_plan_runs_again_alone_and_says_so(tmp_path, monkeypatch, capsys):
    """``simulate --from-sample`` prints a sample whose plan the planner did not accept (one line,
    no traceback), in a column wide enough for the calibrated candidate's name."""
    import json

    from traydesign.cli import main

    cfg = R.config(samples=3, candidates=["fastest-cal+mpc", "lqr"])
    path = tmp_path / "config.json"
    path.write_text(json.dumps(cfg))
    ran = {"index": 1, "seed": 7, "params": R.sample(cfg, 1)[1],
           "results": {"fastest-cal+mpc": {"task_time": None, "s_min": None, "final_pivot_error": None,
                                           "slid": False, "unsettled": False, "passes": False,
                                           "no_plan": "distance: no accepted non-sliding plan"},
                       "lqr": {"task_time": 2.5, "s_min": 0.01, "final_pivot_error": 1e-3, "passes": True}}}
    monkeypatch.setattr(R, "rerun", lambda cfg, index, candidates=None: ran)
    assert main(["simulate", "--from-sample", str(path), "--sample", "1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[1] == "  fastest-cal+mpc no plan (distance: no accepted non-sliding plan), fails"
    assert out[2].startswith("  lqr             s_min +0.010000 N, task time 2.50 s, final error 1.00 mm, passes")


def test_the_report_says_what_the_calibrated_candidate_measures():
    """The scoreboard section's paragraph on a calibrated candidate: its rounding step and the
    length scenarios it was run in, from the scoreboard's own data (none without one)."""
    from pathlib import Path

    from traydesign.report.cache import CachedResult
    from traydesign.report.document import Doc
    from traydesign.report.sections_controllers import sec_scoreboard

    def paragraphs(cands, scens):
        s = {"candidates": cands, "scenarios": scens, "winner": None, "results": {c: {} for c in cands}}
        doc = Doc()
        doc.figure = lambda *a, **k: None  # the paragraphs only
        sec_scoreboard(doc, CachedResult("controllers", s, {}, {}, {}, Path(".")))
        return [b.text for b in doc.blocks if type(b).__name__ == "Para" and "calibration" in b.text]

    text = paragraphs(["fastest+mpc", "fastest-cal+mpc"], ["nominal-1m", "length-20pct-1m", "length+20pct-3m"])
    assert len(text) == 1 and text[0].startswith("`fastest-cal+mpc` plans on the rope length a calibration")
    assert "rounded to 0.01 m" in text[0]
    assert "in the `length-20pct`, `length+20pct` scenarios, told a rope 20% short or 20% long" in text[0]
    assert not paragraphs(["fastest+mpc", "lqr"], ["nominal-1m"])


def test_the_summary_says_where_the_monte_carlo_separates_the_runner_up():
    """The deploy paragraph's runner-up sentence adds the Monte Carlo's P(slide) and P(fail) of both
    under each model where they differ, each a fact pointing into the robustness data."""
    from traydesign.report.summary import build_summary, lookup
    from traydesign.studies import controllers as board_module

    ok = {"task_time": 2.5, "s_min": 0.01, "final_pivot_error": 1e-4, "ratio_to_bound": 1.2}
    board = {"winner": "fastest-cal+mpc", "scenarios": ["nominal-1m"], "rule": "the rule",
             "results": {"fastest-cal+mpc": {"nominal-1m": ok},
                         "fastest+mpc": {"nominal-1m": {**ok, "task_time": 2.6, "ratio_to_bound": 1.3}}}}

    def mc(model, slide):
        return {"uncertainty": R.unc.builtin(model).as_dict(), "samples": 400,
                "results": {c: {"p_slide": p, "p_slide_ci95": [0, 0.1], "p_fail": p, "p_fail_ci95": [0, 0.1]}
                            for c, p in zip(("fastest-cal+mpc", "fastest+mpc"), slide)}}

    data = {"controllers": board, "robustness": mc("hardware", (0.0, 0.0)),
            "robustness.design-point": mc("design-point", (0.19, 0.14))}
    summ = build_summary(data, {}, [], board_module)
    line = next(t for t in summ.deploy if t.startswith("Runner-up: `fastest+mpc`"))
    assert line.endswith("In the Monte Carlo it has under `design-point` P(slide) 0.14 against the winner's 0.19 "
                         "and P(fail) 0.14 against the winner's 0.19.")
    facts = {f.key: f for f in summ.facts if f.key.startswith("runner_up_")}
    assert set(facts) == {"runner_up_p_slide[design-point]", "runner_up_p_fail[design-point]"}
    assert all(lookup(data[f.source], f.path) == f.value == 0.14 for f in facts.values())
