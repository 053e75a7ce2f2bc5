"""The folder of solved plans the studies share (:class:`traydesign.scoreboard.PlanStore`): exact
round trips, keys by value, misses that are solved again, files it never replaces, and studies
that find there what another solved."""

from __future__ import annotations

import contextlib
import copy
import io
import json
import os
from dataclasses import replace

import numpy as np
import pytest

from traydesign.cli import main
from traydesign.controllers.shaping import GridMove, MotionLimits
from traydesign.params import preset
from traydesign.planner.model import REST, TrayStart
from traydesign.scoreboard import (FastestRequest, MinTimeRequest, NoPlan, PlanStore, request_key, solve_plans,
                                   stored_and_missing)

CODE = "0123456789abcdef" * 4
LIMITS = MotionLimits(1.0, 1.0, 5.0)


def _fastest(**kw) -> FastestRequest:
    return FastestRequest(**{"system": preset("paper"), "distance": 1.0, "limits": LIMITS, "control_period": 0.04,
                             **kw})


def _plan(n: int = 7, reach: float | None = 0.0361) -> GridMove:
    move = GridMove(np.random.default_rng(n).normal(size=n) / 3.0, 0.04)
    if reach is not None:
        move.robust_offset_m = reach
    return move


def test_round_trip_is_exact(tmp_path):
    store = PlanStore(tmp_path, CODE)
    a, b, c = _fastest(), _fastest(robust_offset=0.02), MinTimeRequest(1.0, LIMITS, 0.3, 0.04)
    plan, bare = _plan(), _plan(5, None)
    assert store.get(a) is None
    assert store.put(a, plan) and store.put(b, NoPlan("distance: no accepted plan")) and store.put(c, bare)
    got = store.get(a)
    assert np.array_equal(got.accel, plan.accel) and got.step == plan.step and got.robust_offset_m == 0.0361
    assert got.duration == plan.duration and got.distance == plan.distance
    assert store.get(b) == NoPlan("distance: no accepted plan")
    assert np.array_equal(store.get(c).accel, bare.accel) and not hasattr(store.get(c), "robust_offset_m")
    # another code's store holds none of them
    assert PlanStore(tmp_path, "f" * 64).get(a) is None


def test_keys_are_by_value():
    a = _fastest()
    system = preset("paper")
    b = FastestRequest(replace(system, obj=copy.deepcopy(system.obj)), 1.0, MotionLimits(1.0, 1.0, 5.0), 0.04)
    assert request_key(a) == request_key(b) == request_key(copy.deepcopy(a))
    assert request_key(a) != request_key(_fastest(distance=1.0 + 1e-15))
    assert request_key(a) != request_key(_fastest(start=TrayStart((0.0, 0.1, 0.0))))
    assert request_key(a) != request_key(_fastest(system=replace(system, length=0.31)))
    assert request_key(MinTimeRequest(1.0, LIMITS, 0.3, 0.04)) != request_key(_fastest())
    assert _fastest().start == REST


def test_what_is_not_a_stored_plan_is_a_miss_and_is_solved_again(tmp_path):
    store = PlanStore(tmp_path, CODE)
    reqs = [_fastest(distance=d) for d in (1.0, 2.0, 3.0)]
    store.put(reqs[0], _plan())
    store.put(reqs[1], _plan())
    store.path(reqs[1]).write_text("{not json")  # a torn or foreign file
    other = json.loads(store.path(reqs[0]).read_text())
    store.path(reqs[2]).parent.mkdir(parents=True, exist_ok=True)
    store.path(reqs[2]).write_text(json.dumps(other))  # another request's plan under this name
    calls = []

    def solve_all(missing):
        calls.append(list(missing))
        return [_plan(11) for _ in missing]

    out = solve_plans(reqs, solve_all, store)
    assert calls == [reqs[1:]]
    assert list(out) == reqs and np.array_equal(out[reqs[0]].accel, _plan().accel)
    assert stored_and_missing(reqs, store)[1] == []  # rewritten
    assert solve_plans(reqs, solve_all, store).keys() == out.keys() and len(calls) == 1
    assert stored_and_missing(reqs, None) == ({}, reqs)
    huge = {**json.loads(store.path(reqs[0]).read_text()), "accel": ["0x1p99999"]}
    store.path(reqs[0]).write_text(json.dumps(huge))  # a float no double holds
    assert store.get(reqs[0]) is None
    with pytest.raises(TypeError, match="cannot key"):  # before anything is solved
        stored_and_missing([_fastest(limits=object())], store)


def test_a_special_file_in_the_store_is_left_as_it_is(tmp_path):
    store = PlanStore(tmp_path, CODE)
    req = _fastest()
    store.path(req).parent.mkdir(parents=True)
    os.mkfifo(store.path(req))
    assert store.get(req) is None  # read without blocking, refused
    with pytest.warns(UserWarning, match="plans: .*FIFO.*not kept"):
        assert store.put(req, _plan()) is False
    assert store.path(req).is_fifo()
    with pytest.warns(UserWarning, match="not kept"):
        out = solve_plans([req], lambda missing: [_plan() for _ in missing], store)
    assert np.array_equal(out[req].accel, _plan().accel)  # the caller has its plan anyway


def test_prune_keeps_this_code_and_the_two_used_last(tmp_path):
    codes = [f"{i:x}" * 16 for i in range(1, 6)]
    for i, code in enumerate(codes):
        PlanStore(tmp_path, code).put(_fastest(), _plan())
        os.utime(tmp_path / code[:16], (1000.0 + i, 1000.0 + i))
    (tmp_path / "mine").mkdir()
    assert PlanStore(tmp_path, codes[1]).get(_fastest()) is not None  # a read is a use
    PlanStore(tmp_path, codes[0]).prune()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([codes[0][:16], codes[1][:16], codes[4][:16], "mine"])
    with pytest.raises(ValueError, match="plans: the code hash"):
        PlanStore(tmp_path, "not hex")


def test_a_study_with_a_store_solves_each_plan_once_and_gives_the_same_numbers(tmp_path, monkeypatch):
    from traydesign.studies import robustness as R

    cfg = R.config(quick=True, samples=2, candidates=["mintime+mpc"])
    store = PlanStore(tmp_path, CODE)
    first = R.run(cfg, jobs=1, progress=False, plans=store)
    assert len(list(store.here.iterdir())) == len(first.summary["plans"]) == 1
    solved = []
    monkeypatch.setattr(R, "solve_plan", lambda r: solved.append(r))
    again = R.run(cfg, jobs=1, progress=False, plans=store)
    assert solved == []
    assert json.dumps(again.summary, sort_keys=True) == json.dumps(first.summary, sort_keys=True)
    assert all(np.array_equal(again.series[k], first.series[k]) for k in first.series)


def test_cli_keeps_plans_and_refuses_a_file_as_the_folder(tmp_path):
    plans, out = tmp_path / "plans", tmp_path / "out"
    err = io.StringIO()
    (tmp_path / "afile").write_text("x")
    with contextlib.redirect_stderr(err):
        rc = main(["study", "robustness", "--quick", "--samples", "2", "--candidates", "mintime+mpc", "--jobs", "1",
                   "--out", str(out), "--plans", str(tmp_path / "afile"), "--json"])
    assert rc == 2 and err.getvalue().count("\n") == 1 and "plans:" in err.getvalue() and not out.exists()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        assert main(["study", "robustness", "--quick", "--samples", "2", "--candidates", "mintime+mpc", "--jobs",
                     "1", "--out", str(out), "--plans", str(plans), "--json", "--no-progress"]) == 0
    files = [p for d in plans.iterdir() for p in d.iterdir()]
    assert len(files) == 1 and json.loads(files[0].read_text())["format"] == "traydesign solved plan 1"
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        rc = main(["study", "pump-failure", "--quick", "--out", str(tmp_path / "pump"), "--plans", str(plans)])
    assert rc == 2 and err.getvalue().count("\n") == 1 and "plans: study 'pump-failure' solves no plans" in err.getvalue()
    assert not (tmp_path / "pump").exists()
