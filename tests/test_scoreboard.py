"""The controllers scoreboard study: output contract, rule, bounds, hardware measurement."""

import numpy as np
import pytest

from studies import controllers as study
from traydesign.controllers.base import Observation
from traydesign.controllers.candidates import CANDIDATES, ControllerModel, Task, build
from traydesign.controllers.measurement import Measured
from traydesign.params import preset

METRICS = {"task_time", "ratio_to_bound", "peak_swing_deg", "s_min", "peak_accel", "final_pivot_error",
           "compute_us"}


@pytest.fixture(scope="module")
def quick():
    return study.run(study.config(quick=True), jobs=2, progress=False).summary


def test_summary_contract(quick):
    assert set(quick) == {"bounds", "candidates", "scenarios", "results", "winner", "rule"}
    assert quick["winner"] in quick["candidates"] and quick["rule"]
    assert any(s.startswith("nominal") for s in quick["scenarios"])
    assert set(quick["bounds"]) == set(quick["scenarios"])
    for c in quick["candidates"]:
        for s in quick["scenarios"]:
            assert METRICS <= set(quick["results"][c][s])


def test_nothing_beats_the_bound_and_nominal_runs_are_clean(quick):
    for c in quick["candidates"]:
        for s in quick["scenarios"]:
            m = quick["results"][c][s]
            assert m["peak_accel"] <= 1.0 + 1e-9
            if m["task_time"] is not None:  # 0.1 s: the settle band (1 cm, 1 cm/s) of the metric
                assert m["task_time"] >= quick["bounds"][s] - 0.1
                assert m["ratio_to_bound"] == pytest.approx(m["task_time"] / quick["bounds"][s])
        nom = quick["results"][c]["nominal-1m"]
        assert nom["s_min"] > 0 and nom["final_pivot_error"] < 0.01 and nom["task_time"] is not None


def test_same_numbers_on_one_core(quick):
    one = study.run(study.config(quick=True), jobs=1, progress=False).summary
    strip = lambda r: {c: {s: {k: v for k, v in m.items() if k != "compute_us"} for s, m in d.items()}
                       for c, d in r.items()}
    assert strip(one["results"]) == strip(quick["results"]) and one["bounds"] == quick["bounds"]


def test_settle_time_definition():
    t = np.arange(0, 5, 0.01)
    speed = np.where(t < 2.0, 0.05, 0.001)
    err = np.where(t < 3.0, 0.02, 0.001)
    assert study.settle_time(t, speed, err) == pytest.approx(3.0)
    assert study.settle_time(t, speed, np.where(t < 4.5, 0.02, 0.0)) is None  # not held 1 s


def _m(ratio, s_min=0.1, err=0.001):
    return {"task_time": None if ratio is None else ratio, "ratio_to_bound": ratio, "s_min": s_min,
            "final_pivot_error": err}


def test_winner_rule():
    sc = ["nominal-1m", "hard-1m", "slippery-1m"]
    res = {"a": {"nominal-1m": _m(1.1), "hard-1m": _m(2.0), "slippery-1m": _m(1.5, s_min=-0.1)},
           "b": {"nominal-1m": _m(1.0), "hard-1m": _m(None), "slippery-1m": _m(1.2, s_min=-0.2)},
           "c": {"nominal-1m": _m(1.2), "hard-1m": _m(1.9), "slippery-1m": _m(1.3, s_min=-0.3)}}
    # slippery: nobody keeps s_min >= 0, so it is not held against anyone; b fails hard-1m
    assert study.infeasible_scenarios(res, sc) == ["slippery-1m"]
    assert study.pick_winner(res, sc) == "c"
    res["c"]["nominal-1m"] = _m(1.2, err=0.02)
    assert study.pick_winner(res, sc) == "a"


def test_every_candidate_builds_and_arrives_at_rest():
    task = Task(1.0)
    model = ControllerModel(preset("paper"))
    for name in CANDIDATES:
        ctrl, info = build(name, task, model)
        assert info["t_arrival"] > 2.0 and abs(info["period"] - 1.0965) < 1e-3
    with pytest.raises(ValueError, match="candidate"):
        build("pid", task, model)


def test_measurement_noise_is_seeded_and_sized():
    class Echo:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.asarray(obs.r_tray_world)

    z = np.zeros(3)
    m = Measured(Echo(), noise_std=1e-3, seed=3)
    a = np.array([m(0.04 * k, Observation(0.04 * k, z, z, z, z)) for k in range(2000)])
    m.reset()
    b = np.array([m(0.04 * k, Observation(0.04 * k, z, z, z, z)) for k in range(5)])
    np.testing.assert_array_equal(a[:5], b)
    assert np.std(a) == pytest.approx(1e-3, rel=0.05)
    m.reset()
    m.measure(Observation(0.0, z, z, z, z))
    v = m.measure(Observation(0.04, z, z, np.array([0.05, 0, 0]), z)).v_tray_world
    # 5 cm in one period: finite difference 1.25 m/s, weighted by the smoothing 0.3 (+ noise)
    assert v[0] == pytest.approx(0.3 * 0.05 / 0.04, abs=0.3 * 4 * np.sqrt(2) * 1e-3 / 0.04)
