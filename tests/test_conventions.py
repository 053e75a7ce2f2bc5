"""The sampling conventions: exact (default) and the authors' script's five choices (paper-code).

The choices change the inputs only: an open-loop paper-code input is the exact one a step late with
one more +a step, a recorded paper-code input replayed through the exact simulator gives the same
s*, and the first paper-code LQR input is the hand-computed value of the five choices.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from traydesign.studies._common import Replay
from traydesign import study
from traydesign.cli import main
from traydesign.controllers import make_stabilizer, paper_schedule, pump_schedule
from traydesign.controllers.base import Observation, Schedule, Trapezoid, saturate
from traydesign.controllers.lqr import LQRController, design_lqr, measured_state
from traydesign.conventions import DESCRIPTIONS, EXACT, PAPER_CODE, Conventions
from traydesign.params import preset
from traydesign.engine import run
from traydesign.sim import Plant

PAPER = preset("paper")
DT = 0.01
PAPER_STUDIES = ["param-variation", "swing-attenuation", "integral-term", "pump-failure", "hardware-profiles"]


@pytest.fixture(scope="module")
def plant():
    return Plant(PAPER)


@pytest.fixture(scope="module")
def lqr_runs(plant):
    """The nominal run with the LQR under both conventions: {name: (result, target, t_stab)}."""
    out = {}
    for conv in (EXACT, PAPER_CODE):
        ctrl, target, t_stab = paper_schedule(PAPER, 1.0, "lqr", conventions=conv, dt=DT)
        out[conv.name] = (run(plant, ctrl, 16.0, DT, target_world=target), target,
                          t_stab)
    return out


# --------------------------------------------------------------------------- the setting itself
def test_names_round_trip_for_every_combination():
    flags = Conventions.flags()
    assert len(flags) == 5 and set(DESCRIPTIONS) == set(flags)
    seen = set()
    for bits in itertools.product([False, True], repeat=len(flags)):
        conv = Conventions(*bits)
        assert Conventions.parse(conv.name) == conv
        seen.add(conv.name)
    assert len(seen) == 32
    assert EXACT.name == "exact" and PAPER_CODE.name == "paper-code"
    assert Conventions.parse("closed-phases+strict-switch") == Conventions(closed_phases=True, strict_switch=True)


@pytest.mark.parametrize("bad", ["paper", "exact+closed-phases", "closed-phases+closed-phases", "", 3])
def test_bad_names_are_value_errors(bad):
    with pytest.raises(ValueError, match="conventions"):
        Conventions.parse(bad)
    with pytest.raises(ValueError, match="closed_phases"):
        Conventions(closed_phases=1)


def test_closed_phases_count_steps_on_the_grid():
    for closed, n_up, n_down in ((False, 200, 200), (True, 201, 200)):
        prof = Trapezoid(1.0, 2.0, 2.0, closed=closed)
        u = np.array([prof.accel_at(k * DT) for k in range(800)])
        assert (u > 0).sum() == n_up and (u < 0).sum() == n_down
        assert (u[0] > 0) and u[-1] == 0.0


def test_strict_segment_starts_one_step_late():
    class Const:
        def __init__(self, v):
            self.v, self.resets = v, 0

        def reset(self):
            self.resets += 1

        def __call__(self, t, obs):
            return np.array([self.v, 0.0, 0.0])

    obs = Observation(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    for strict, expect in (((), 2.0), ((1,), 1.0)):
        s = Schedule([(0.0, Const(1.0)), (1.0, Const(2.0))], strict=strict)
        assert s(1.0, obs)[0] == expect and s(1.0 + DT, obs)[0] == 2.0
    with pytest.raises(ValueError, match="strict"):
        Schedule([(0.0, Const(1.0))], strict=(3,))


# --------------------------------------------------------------------------- each flag alone
def _stabilizer(conv: Conventions):
    ctrl, target, t_stab = paper_schedule(PAPER, 1.0, "lqr", conventions=conv, dt=DT)
    return ctrl.segments[1][1], ctrl, target


def test_each_flag_alone_reaches_only_its_part():
    base, sched, target = _stabilizer(EXACT)
    assert base.target is None and not base.scaled_swing and base.integral_period is None and not sched.strict
    lqr, _, _ = _stabilizer(Conventions(planned_target=True))
    np.testing.assert_array_equal(lqr.target, target[:2])
    assert _stabilizer(Conventions(unnormalized_swing=True))[0].scaled_swing
    assert _stabilizer(Conventions(integral_first=True))[0].integral_period == DT
    assert _stabilizer(Conventions(strict_switch=True))[1].strict == {1}
    assert _stabilizer(Conventions(closed_phases=True))[1].segments[0][1].closed
    with pytest.raises(ValueError, match="dt"):
        paper_schedule(PAPER, 1.0, "lqr", conventions=Conventions(integral_first=True))
    noint = paper_schedule(PAPER, 1.0, "lqr-noint", conventions=PAPER_CODE, dt=DT)[0].segments[1][1]
    assert noint.integral_period is None and noint.scaled_swing


def test_integral_first_accumulates_from_the_first_call_without_clamp():
    d = design_lqr(PAPER.length)
    obs = [Observation(k * DT, np.array([1.0, -2.0, 0.0]), np.zeros(3), np.array([1.0, -2.0, -0.3]), np.zeros(3))
           for k in range(300)]
    script = LQRController(d, target_world=[0.0, 0.0, 0.0], integral_period=DT)
    exact = LQRController(d, target_world=[0.0, 0.0, 0.0])
    script(0.0, obs[0])
    exact(0.0, obs[0])
    np.testing.assert_allclose(script.gamma, [DT * 1.0, DT * -2.0], rtol=1e-15)
    np.testing.assert_array_equal(exact.gamma, [0.0, 0.0])
    for o in obs[1:]:
        script(o.t, o)
        exact(o.t, o)
    np.testing.assert_allclose(script.gamma, [3.0, -6.0], rtol=1e-12)  # 300 steps of dt e: no clamp
    np.testing.assert_allclose(exact.gamma, [1.0, -1.0])  # clamped at gamma_max


def test_scaled_swing_is_offset_over_length():
    d = design_lqr(PAPER.length)
    obs = Observation(0.0, np.zeros(3), np.zeros(3), np.array([0.03, 0.0, -0.4]), np.array([0.2, 0.1, 0.0]))
    x = LQRController(d, target_world=np.zeros(3), scaled_swing=True).state_vector(obs)
    np.testing.assert_allclose(x[4:6], [0.03 / 0.3, 0.0])
    np.testing.assert_allclose(x[8:10], [0.2 / 0.3, 0.1 / 0.3])
    x_unit = LQRController(d, target_world=np.zeros(3)).state_vector(obs)
    delta, _ = measured_state(obs)
    np.testing.assert_allclose(x_unit[4:6], delta[:2])


# --------------------------------------------------------------------------- inputs, replay and the first LQR input
def test_open_loop_paper_code_is_exact_one_step_late_with_one_more_push(plant):
    u = {}
    for conv in (EXACT, PAPER_CODE):
        ctrl, target, _ = paper_schedule(PAPER, 1.0, "none", conventions=conv, dt=DT)
        res = run(plant, ctrl, 7.0, DT, target_world=target)
        u[conv.name], vel = res.u[:, 0], res.r_dot[:, 0]
        k_end = int(round(6.0 / DT)) + 1  # the first sample after the (paper-code) profile
        expect_v = DT * 1.0 if conv is PAPER_CODE else 0.0
        np.testing.assert_allclose(vel[k_end:], expect_v, atol=1e-12)
    np.testing.assert_array_equal(u["paper-code"][1:], u["exact"][:-1])
    assert u["paper-code"][0] == 1.0
    # the pumping run: the push lasts while t <= 2 s, eq. (11) only from t > 2 s
    sched = pump_schedule(0.5, 2.0, conventions=PAPER_CODE)
    res = run(plant, sched, 2.05, DT)
    k2 = int(round(2.0 / DT))
    np.testing.assert_array_equal(res.u[: k2 + 1, 0], 0.5)
    assert res.u[k2 + 1, 0] < 0  # pumping against the tray's backward swing


def test_replayed_paper_code_input_gives_the_same_margin_through_the_exact_simulator(lqr_runs, plant):
    res, target, _ = lqr_runs["paper-code"]
    replay = run(plant, Replay(res.u, DT), 16.0, DT, target_world=target)
    assert np.max(np.abs(replay.s_star - res.s_star)) <= 1e-6
    np.testing.assert_allclose(replay.r, res.r, atol=1e-12)
    np.testing.assert_allclose(replay.rotvec, res.rotvec, atol=1e-12)


def test_first_paper_code_lqr_input_is_the_hand_computed_one(lqr_runs):
    res, target, t_stab = lqr_runs["paper-code"]
    k = int(round(t_stab / DT))
    assert res.u[k, 0] == 0.0 and res.u[k + 1, 0] != 0.0  # nothing at t_stab, the first input at t_stab + dt
    assert lqr_runs["exact"][0].u[k, 0] != 0.0  # exact: the LQR acts at t_stab
    j = k + 1
    r, v, rt, vt = res.r[j], res.r_dot[j], res.r_tray[j], res.v_tray[j]
    K = design_lqr(PAPER.length).K
    l = PAPER.length

    def law(e, gamma, delta, delta_dot):
        x = np.concatenate([gamma, e, delta[:2], v[:2], delta_dot[:2]])
        return saturate(np.append(-K @ x, 0.0), 1.0)

    e = r[:2] - target[:2]  # from the planned end point, 8 m
    assert abs(e[0]) > 0.05  # the pivot drifted: the reference matters here
    hand = law(e, DT * e, (rt - r) / l, (vt - v) / l)
    np.testing.assert_allclose(res.u[j], hand, rtol=0, atol=1e-12)
    # each choice is visible in the value: dropping any one of them gives a different input
    obs = Observation(j * DT, r, v, rt, vt)
    unit, unit_dot = measured_state(obs)
    for other in (law(r[:2] - res.r[k, :2], DT * (r[:2] - res.r[k, :2]), (rt - r) / l, (vt - v) / l),
                  law(e, np.zeros(2), (rt - r) / l, (vt - v) / l),
                  law(e, DT * e, unit, unit_dot)):
        assert np.max(np.abs(other - hand)) > 1e-5


def _tiny(name: str, cfg: dict) -> dict:
    """The smallest config of each paper study that still runs its whole code path."""
    shrink = {"param-variation": {"grid": {"accel": [1.0], "height": [0.1], "length": [0.3]},
                                  "variants": ["hanging_lqr"]},
              "integral-term": {"offsets": [0.05]},
              "hardware-profiles": {"profiles": ["slow"], "objects": ["cup"], "trays": ["hanging"]}}
    return {**cfg, **shrink.get(name, {})}


def test_every_paper_study_runs_under_both_conventions(tmp_path):
    headline = {"param-variation": lambda s: s["accel"]["1.0"]["hanging_lqr"],
                "swing-attenuation": lambda s: s["s_min"]["lqr"],
                "integral-term": lambda s: s["error_with_integral"][0],
                "pump-failure": lambda s: s["t_fail"], "hardware-profiles": lambda s: s["s_min"]["slow_cup_hanging"]}
    assert set(PAPER_STUDIES) <= set(study.group("paper"))
    for name in PAPER_STUDIES:
        mod = study.get(name)
        got = {}
        for conv in ("exact", "paper-code"):
            cfg = _tiny(name, study.configure(mod, True, conv))
            assert cfg["conventions"] == conv
            out, _ = study.run_study(name, tmp_path / name / conv, jobs=1, progress=False, config=cfg)
            assert out.summary["conventions"] == conv
            assert json.loads((tmp_path / name / conv / "config.json").read_text())["conventions"] == conv
            got[conv] = headline[name](out.summary)
        assert got["exact"] != got["paper-code"], name
    with pytest.raises(ValueError, match="no conventions setting"):
        study.configure(study.get("controllers"), True, "paper-code")


def test_run_study_takes_the_setting_by_name():
    out, _ = study.run_study("pump-failure", jobs=1, progress=False, conventions="closed-phases")
    assert out.summary["conventions"] == "closed-phases" and out.summary["t_fail"] == pytest.approx(4.69)
    with pytest.raises(ValueError, match="no conventions setting"):
        study.run_study("conventions", conventions="paper-code")


def test_the_report_cache_keeps_the_conventions_apart(tmp_path):
    from traydesign.report.runs import obtain
    from traydesign.report.cache import StudyCache

    mod, cache, logs = study.get("pump-failure"), StudyCache(tmp_path), []
    first = {c: obtain("pump-failure", mod, cache, False, False, 1, False, logs.append, conventions=c)
             for c in ("exact", "paper-code")}
    assert not any(cached for _, cached in first.values())
    assert first["exact"][0].meta["key"] != first["paper-code"][0].meta["key"]
    assert first["exact"][0].summary["t_fail"] == pytest.approx(4.68)
    assert first["paper-code"][0].summary["t_fail"] == pytest.approx(4.69)  # the published number
    again = {c: obtain("pump-failure", mod, cache, False, False, 1, False, logs.append, conventions=c)
             for c in ("exact", "paper-code")}
    for c, (res, cached) in again.items():
        assert cached and res.summary == first[c][0].summary and res.summary["conventions"] == c


# --------------------------------------------------------------------------- command line
def test_simulate_and_study_record_the_conventions(capsys, tmp_path):
    assert main(["simulate", "--pump", "--stop-on-violation", "--conventions", "paper-code", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["conventions"] == "paper-code" and out["t_fail"] == pytest.approx(4.69)
    assert main(["simulate", "--duration", "0.1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["conventions"] == "exact"
    assert main(["simulate", "--conventions", "paper"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "conventions" in err
    assert main(["study", "controllers", "--conventions", "paper-code"]) == 2
    assert "no conventions setting" in capsys.readouterr().err
    assert main(["study", "pump-failure", "--conventions", "paper-code", "--json", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["conventions"] == "paper-code" and printed["t_fail"] == pytest.approx(4.69)
    assert json.loads((tmp_path / "config.json").read_text())["conventions"] == "paper-code"


def test_stabilizer_registry_accepts_the_flags():
    lqr = make_stabilizer("lqr", PAPER, scaled_swing=True, integral_period=DT)
    assert lqr.scaled_swing and lqr.integral_period == DT
    with pytest.raises(ValueError, match="integral_period"):
        make_stabilizer("lqr", PAPER, integral_period=0.0)
