"""The controllers scoreboard: the typed candidates and scenarios, the plans handed in, the rules,
and the study's output contract, bounds and hardware measurement."""

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign import scoreboard as board
from traydesign.controllers.base import Observation
from traydesign.controllers.shaping import GridMove
from traydesign.scoreboard import (CANDIDATES, Candidate, ControllerModel, Move, MoveKind, Stabilizer, StabilizerKind,
                                   Task, build)
from traydesign.studies import controllers as study

from traydesign.controllers.measurement import Estimator, Measured, choose_estimator
from traydesign.params import preset

METRICS = {"task_time", "ratio_to_bound", "peak_swing_deg", "s_min", "peak_accel", "final_pivot_error",
           "compute_us"}


@pytest.fixture(scope="module")
def quick():
    return study.run(study.config(quick=True), jobs=2, progress=False).summary


def test_summary_contract(quick):
    assert {"bounds", "candidates", "scenarios", "results", "winner", "rule"} <= set(quick)
    assert set(quick) - {"bounds", "candidates", "scenarios", "results", "winner", "rule"} == {"estimator"}
    est = quick["estimator"]
    assert est["rule"] and est["chosen"]["velocity_error"] <= est["families"]["current"]["velocity_error"]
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
    assert board.settle_time(t, speed, err) == pytest.approx(3.0)
    assert board.settle_time(t, speed, np.where(t < 4.5, 0.02, 0.0)) is None  # not held 1 s


def _m(ratio, s_min=0.1, err=0.001):
    return {"task_time": None if ratio is None else ratio, "ratio_to_bound": ratio, "s_min": s_min,
            "final_pivot_error": err}


def test_winner_rule():
    sc = ["nominal-1m", "hard-1m", "slippery-1m"]
    res = {"a": {"nominal-1m": _m(1.1), "hard-1m": _m(2.0), "slippery-1m": _m(1.5, s_min=-0.1)},
           "b": {"nominal-1m": _m(1.0), "hard-1m": _m(None), "slippery-1m": _m(1.2, s_min=-0.2)},
           "c": {"nominal-1m": _m(1.2), "hard-1m": _m(1.9), "slippery-1m": _m(1.3, s_min=-0.3)}}
    # slippery: nobody keeps s_min >= 0, so it is not held against anyone; b fails hard-1m
    assert board.infeasible_scenarios(res, sc) == ["slippery-1m"]
    assert board.pick_winner(res, sc) == "c"
    res["c"]["nominal-1m"] = _m(1.2, err=0.02)
    assert board.pick_winner(res, sc) == "a"


_METRIC = st.fixed_dictionaries({
    "task_time": st.one_of(st.none(), st.floats(0.0, 20.0)),
    "s_min": st.one_of(st.none(), st.floats(-1.0, 1.0)),
    "final_pivot_error": st.one_of(st.none(), st.floats(0.0, 0.05))})


@settings(max_examples=200, deadline=None)
@given(m=_METRIC)
def test_pass_rule_is_settled_safe_and_accurate(m):
    """The pass rule read off its definition: settled, s_min >= 0 unless waived, error < 1 cm."""
    settled = m["task_time"] is not None
    safe = m["s_min"] is not None and m["s_min"] >= 0
    accurate = m["final_pivot_error"] is not None and m["final_pivot_error"] < 0.01
    assert board.is_safe(m) == safe and board.is_accurate(m) == accurate
    assert board.qualifies(m) == (settled and safe and accurate)
    assert board.qualifies(m, need_safe=False) == (settled and accurate)


@settings(max_examples=100, deadline=None)
@given(cells=st.lists(st.tuples(_METRIC, st.floats(1.0, 3.0)), min_size=6, max_size=6), order=st.permutations(range(3)))
def test_winner_rule_ignores_the_order_of_the_field_and_prefers_fewer_failures(cells, order):
    scens = ["nominal-1m", "hard-1m"]
    res = {}
    for i, cand in enumerate("abc"):
        res[cand] = {s: {**cells[2 * i + j][0], "ratio_to_bound": cells[2 * i + j][1]} for j, s in enumerate(scens)}
    win = board.pick_winner(res, scens)
    shuffled = {k: res[k] for k in (["a", "b", "c"][i] for i in order)}
    unsafe = set(board.infeasible_scenarios(res, scens))
    fails = {c: sum(not board.qualifies(res[c][s], s not in unsafe) for s in scens) for c in res}
    assert fails[win] == min(fails.values())
    w2 = board.pick_winner(shuffled, scens)
    assert fails[w2] == fails[win]


def test_candidate_names_are_the_published_ones_and_round_trip():
    """The names configs, the command line and the report use, in the scoreboard's order, each the
    name of its (move, stabilizer) pair and parsed back into the same pair."""
    assert board.NAMES == ("lqr", "lqr-noint", "mpc", "mpc-nl", "ruckig", "ruckig-zv", "ruckig-zvd", "ruckig-scurve",
                           "ruckig-zv+lqr", "ruckig-zvd+lqr", "ruckig-zv+mpc", "mintime", "mintime+lqr",
                           "mintime+mpc", "fastest+mpc", "fastest-cal+mpc", "mintime-replan+mpc", "fastest-replan+mpc")
    assert CANDIDATES == board.NAMES and board.REPLAN_CANDIDATES == board.NAMES[-2:]
    for c in board.FIELD:
        assert Candidate.parse(c.name) is c and pickle.loads(pickle.dumps(c)) == c
    assert Candidate.parse("ruckig-zv+mpc") == Candidate(Move(MoveKind.ZV), Stabilizer(StabilizerKind.MPC))
    assert Candidate.parse("lqr") == Candidate(Move(MoveKind.PLAIN), Stabilizer(StabilizerKind.LQR))
    assert Candidate.parse("ruckig") == Candidate(Move(MoveKind.PLAIN))
    assert [c.name for c in board.FIELD if c.move.planned] == ["mintime", "mintime+lqr", "mintime+mpc", "fastest+mpc",
                                                               "fastest-cal+mpc", "mintime-replan+mpc",
                                                               "fastest-replan+mpc"]
    assert Candidate.parse("fastest-cal+mpc") == Candidate(Move(MoveKind.FASTEST, calibrated=True),
                                                           Stabilizer(StabilizerKind.MPC))
    assert Candidate.parse("fastest-replan+mpc") == Candidate(Move(MoveKind.FASTEST, replan=True),
                                                              Stabilizer(StabilizerKind.MPC))
    with pytest.raises(ValueError, match="move: only a planned move re-plans, not 'zv'"):
        Move(MoveKind.ZV, replan=True)
    with pytest.raises(ValueError, match="move: only a planned move is planned on the calibrated length, not 'zv'"):
        Move(MoveKind.ZV, calibrated=True)
    for bad in ("pid", "ruckig+lqr", "ZV", "", None):
        with pytest.raises(ValueError, match="candidate: unknown candidate"):
            Candidate.parse(bad)


@pytest.fixture(scope="module")
def mintime_plan():
    """The minimum-time move of the nominal belief over 1 m, solved once here and handed in."""
    return board.solve_candidate_plan(Candidate.parse("mintime"), Task(1.0), ControllerModel(preset("paper")))


def test_every_candidate_builds_and_arrives_at_rest(mintime_plan):
    task = Task(1.0)
    model = ControllerModel(preset("paper"))
    for c in board.FIELD[:-1]:
        ctrl, info = build(c, task, model, plan=mintime_plan if c.move.planned else None)
        assert info["t_arrival"] > 2.0 and abs(info["period"] - 1.0965) < 1e-3
        assert info["move"] == c.move.kind.value
        assert info["stabilizer"] == (None if c.stabilizer is None else c.stabilizer.name)
    with pytest.raises(TypeError, match="candidate"):
        build("lqr", task, model)


def test_a_planned_move_is_handed_in_and_must_fit_the_task(mintime_plan):
    """A planned candidate plays exactly the plan it is given and has no other way to get one; a
    plan for another grid or distance, or for a move that is not planned, is refused."""
    task, model = Task(1.0), ControllerModel(preset("paper"))
    mintime = Candidate.parse("mintime+mpc")
    with pytest.raises(ValueError, match="plan: the mintime move is solved by a planner"):
        build(mintime, task, model)
    with pytest.raises(ValueError, match="takes no plan"):
        build(Candidate.parse("ruckig-zv"), task, model, plan=mintime_plan)
    with pytest.raises(ValueError, match="does not fit the task"):
        build(mintime, Task(2.0), model, plan=mintime_plan)
    with pytest.raises(ValueError, match="does not fit the task"):
        build(mintime, Task(1.0, control_period=0.02), model, plan=mintime_plan)
    with pytest.raises(ValueError, match="expected a solved GridMove"):
        build(mintime, task, model, plan=board.NoPlan("no accepted plan"))
    ctrl, info = build(mintime, task, model, plan=mintime_plan)
    ff = ctrl.segments[0][1]
    assert ff.move is mintime_plan and info["t_arrival"] == pytest.approx(mintime_plan.duration)
    # another plan of the task is played as given (nothing solves behind the caller's back)
    other = GridMove(np.concatenate([mintime_plan.accel, np.zeros(5)]), 0.04)
    ctrl, info = build(mintime, task, model, plan=other)
    assert ctrl.segments[0][1].move is other and info["t_arrival"] == pytest.approx(mintime_plan.duration + 0.2)


def test_a_board_solves_each_distinct_plan_once_and_the_requests_travel():
    """One request per distinct belief, start and distance (the nominal and hardware scenarios
    share the nominal belief; the disturbed one plans from its measured start), the robust kind first, the
    longest moves first within a kind; requests and scenarios survive pickling
    (how the parallel workers receive them) equal and with the same hash."""
    cfg = study.config()
    scens = [study._scenario(cfg, k, d) for d in cfg["distances"] for k in cfg["kinds"]]
    field = [Candidate.parse(c) for c in ("lqr", "mintime", "mintime+mpc", "fastest+mpc")]
    reqs = board.board_requests(field, [(sc.task, sc.model) for sc in scens])
    fast = [r for r in reqs if isinstance(r, board.FastestRequest)]
    mint = [r for r in reqs if isinstance(r, board.MinTimeRequest)]
    assert reqs == fast + mint
    assert [r.distance for r in fast] == sorted((r.distance for r in fast), reverse=True)  # longest first
    beliefs = {(sc.task.distance, sc.model.system, sc.model.length_scale, sc.model.start) for sc in scens}
    # 5 beliefs (nominal, nominal from the disturbed start, height, 0.8, 1.2 length) x 2 distances
    assert len(fast) == len(beliefs) == 10
    assert len(mint) == 10 and len(set(r.length for r in mint)) == 4
    assert sum(r.delta0 != (0.0, 0.0, -1.0) for r in mint) == sum(not r.start.at_rest for r in fast) == 2
    for r in reqs:
        back = pickle.loads(pickle.dumps(r))
        assert back == r and hash(back) == hash(r)
    sc = pickle.loads(pickle.dumps(scens[0]))
    assert board.plan_request(field[1], sc.task, sc.model) == board.plan_request(field[1], scens[0].task, scens[0].model)
    assert board.plan_request(field[0], sc.task, sc.model) is None
    with pytest.raises(ValueError, match="plan: the mintime candidate's plan was not solved"):
        board.plan_from({}, field[1], sc.task, sc.model)
    assert board.plan_from({}, field[0], sc.task, sc.model) is None


def test_scenarios_are_the_published_ones():
    """The scenario kinds' names and values (what the summary's scenario names and the report say)."""
    got = {k.name: (dict(k.changes), k.modelled, k.length_scale, k.tilt_deg, k.loop.value) for k in board.KINDS}
    assert got == {"nominal": ({}, True, 1.0, 0.0, "ideal"),
                   "offset-5cm": ({"offset_x": 0.05}, False, 1.0, 0.0, "ideal"),
                   "length-20pct": ({}, True, 0.8, 0.0, "ideal"), "length+20pct": ({}, True, 1.2, 0.0, "ideal"),
                   "height-30cm": ({"height": 0.30}, True, 1.0, 0.0, "ideal"),
                   "disturbed-10deg": ({}, True, 1.0, 10.0, "ideal"), "hardware": ({}, True, 1.0, 0.0, "hardware")}
    assert study.config()["kinds"] == list(got)
    cfg = study.config()
    sc = study._scenario(cfg, "length+20pct", 3.0)
    assert sc.name == "length+20pct-3m" and sc.duration == 14.0 and sc.model.length_scale == 1.2
    assert sc.model.believed_system.length == pytest.approx(1.2 * sc.system.length)
    tilted = study._scenario(cfg, "disturbed-10deg", 1.0)
    assert math.degrees(np.linalg.norm(tilted.rotvec)) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="kinds: unknown scenario 'windy'"):
        study._scenario(cfg, "windy", 1.0)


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


# --------------------------------------------------------------------------- estimators
P = 0.04


def test_ema_noise_matches_its_closed_form():
    """Lyapunov noise of the EMA of finite differences vs the closed form alpha sqrt(2 / (2 - alpha)) sigma / h
    (impulse response alpha, -alpha^2 (1 - alpha)^(k-1))."""
    for alpha in (1.0, 0.6, 0.3, 0.1):
        _, sv = Estimator("ema", alpha).noise_std(1e-3, P)
        assert sv == pytest.approx(alpha * math.sqrt(2 / (2 - alpha)) * 1e-3 / P, rel=1e-9)


@pytest.mark.parametrize("est", [Estimator("ema2", 0.35), Estimator("holt", 0.4, 0.35, "smoothed")])
def test_estimator_noise_and_response_match_the_time_domain(est):
    """The wrapper run on noise alone and on a clean sinusoid vs the analysis of its linear form."""

    class Echo:
        def reset(self):
            pass

        def __call__(self, t, obs):
            return np.concatenate([obs.r_tray_world, obs.v_tray_world])

    z = np.zeros(3)
    m = Measured(Echo(), noise_std=1e-3, seed=1, estimator=est)
    out = np.array([m(P * k, Observation(P * k, z, z, z, z)) for k in range(20000)])[200:]
    sp, sv = est.noise_std(1e-3, P)
    assert np.std(out[:, 3]) == pytest.approx(sv, rel=0.05) and np.std(out[:, 0]) == pytest.approx(sp, rel=0.05)
    w = 2 * math.pi / 1.0965
    m = Measured(Echo(), noise_std=0.0, estimator=est)
    t = P * np.arange(3000)
    out = np.array([m(tk, Observation(tk, z, z, np.array([math.sin(w * tk) / w, 0, 0]), z)) for tk in t])
    keep = t > 20
    basis = np.column_stack([np.cos(w * t[keep]), np.sin(w * t[keep])])
    c = np.linalg.lstsq(basis, out[keep, 3], rcond=None)[0]
    gp, gv = est.response(w, P)
    assert complex(c[0], -c[1]) == pytest.approx(gv, abs=1e-6)  # v_hat = Re(G e^{jwt}), v = cos(wt)


@settings(max_examples=30, deadline=None)
@given(slope=st.floats(-2, 2), alpha=st.floats(0.05, 1.0), beta=st.floats(0.05, 1.0))
def test_holt_tracks_a_ramp_without_lag(slope, alpha, beta):
    est = Estimator("holt", alpha, beta, "smoothed")
    s = est.initial(np.zeros(1))
    for k in range(1, 600):
        s, p_hat, v_hat = est.update(s, np.array([slope * P * k]), P)
    assert v_hat[0] == pytest.approx(slope, abs=1e-6) and p_hat[0] == pytest.approx(slope * P * 599, abs=1e-6)


def test_smoothing_positions_first_gives_the_same_ema_velocity():
    rng = np.random.default_rng(4)
    p = np.cumsum(rng.normal(0, 0.01, 300))
    est = Estimator("ema", 0.3)
    s, v = est.initial(p[:1]), []
    for pk in p[1:]:
        s, _, vk = est.update(s, np.array([pk]), P)
        v.append(vk[0])
    ps = [p[0]]  # EMA of the positions (started at the first), then the finite difference
    for pk in p[1:]:
        ps.append(ps[-1] + 0.3 * (pk - ps[-1]))
    np.testing.assert_allclose(v, np.diff(ps) / P, atol=1e-12)


def test_estimator_choice_beats_the_previous_smoothing():
    w = 2 * math.pi / 1.0965
    best, table = choose_estimator(1e-3, P, w, 0.01)
    err = best.tracking_error(1e-3, P, w, 0.01)[1]
    assert err <= min(v["velocity_error"] for v in table.values()) + 1e-15
    assert err < 0.8 * table["current"]["velocity_error"]
    with pytest.raises(ValueError, match="sigma"):
        choose_estimator(-1.0, P, w, 0.01)
    with pytest.raises(ValueError, match="beta"):
        Estimator("holt", 0.4)
    with pytest.raises(ValueError, match="kind"):
        Estimator("kalman", 0.4)


def test_offset_scenario_starts_at_rest_and_the_stabilizers_take_that_rest():
    """The 5 cm offset scenario starts at the true tray's hanging equilibrium: with the pivot
    held still the tray stays at rest and the object does not slide.  The candidates' model
    carries the tray centre's measured rest offset; an LQR stabilizer with it commands nothing
    there, without it it pushes against the tilt it reads as a swing."""
    from traydesign.controllers import make_stabilizer
    from traydesign.controllers.base import Hold
    from traydesign.controllers.measurement import RestOffset
    from traydesign.sim import simulate

    cfg = study.config()
    sc = study._scenario(cfg, "offset-5cm", 1.0)
    assert sc.rotvec is not None and math.degrees(np.linalg.norm(sc.rotvec)) == pytest.approx(5.19, abs=0.01)
    res = simulate(sc.system, Hold(), duration=2.0, dt=0.01, initial_rotvec=sc.rotvec)
    assert res.s_min > 0 and np.max(res.relative_tray_speed()) < 1e-3
    rest = np.array(sc.model.tray_rest_xy)
    assert rest[0] == pytest.approx(-0.0272, abs=1e-4) and rest[1] == 0.0
    assert study._scenario(cfg, "nominal", 1.0).model.tray_rest_xy == (0.0, 0.0)
    # at the rest: the pivot at the target, the tray centre beside it, nothing moving
    obs = Observation(0.0, res.r[0], np.zeros(3), res.r_tray[0], np.zeros(3))
    lqr = make_stabilizer("lqr", sc.system, a_max=1.0, target_world=res.r[0])
    assert np.linalg.norm(lqr(0.0, obs)) > 0.05
    lqr.reset()
    assert np.linalg.norm(RestOffset(lqr, rest)(0.0, obs)) < 1e-9
    with pytest.raises(ValueError, match="offset_xy"):
        RestOffset(lqr, (0.1,))


def test_opt_in_candidates_join_the_field_only_when_asked():
    """The default field has no opt-in candidate; asking adds exactly the named ones (also to the
    quick field) and an unknown name is a one-line error before anything runs."""
    from clirun import assert_one_line_error, run_cli

    assert not set(study.OPT_IN) & set(study.config()["candidates"])
    assert "fastest+mpc" in study.config()["candidates"]
    assert study.OPT_IN == ("mpc-nl", "mintime-replan+mpc", "fastest-replan+mpc")
    asked = study.config(opt_in=("fastest-replan+mpc",))["candidates"]
    assert asked[-1] == "fastest-replan+mpc" and "mintime-replan+mpc" not in asked
    full = study.config(opt_in=("mpc-nl",))["candidates"]
    assert full == study.config()["candidates"] + ["mpc-nl"]
    assert study.config(True, opt_in=["mpc-nl"])["candidates"] == study.config(True)["candidates"] + ["mpc-nl"]
    with pytest.raises(ValueError, match="opt_in: 'lqr' is not an opt-in candidate"):
        study.config(opt_in=("lqr",))
    with pytest.raises(ValueError, match="opt_in: expected a list"):
        study.config(opt_in="mpc-nl")
    assert_one_line_error(run_cli(["study", "controllers", "--opt-in", "mpc,bogus", "--quick"]), "opt_in", "bogus")
    assert_one_line_error(run_cli(["study", "robustness", "--opt-in", "mpc-nl"]), "--opt-in", "robustness")


def test_loop_mpc_options_schedule_only_the_linear_mpc_in_the_hardware_loop():
    from traydesign.controllers.mpc import FAST_WEIGHTS, QUIET_WEIGHTS, LinearMPC, blend_amplitudes

    model, est = ControllerModel(preset("paper")), board.hardware_estimator(1e-3)
    opts = board.loop_mpc_options(Candidate.parse("ruckig-zv+mpc"), board.Loop.HARDWARE, est, 1e-3, 0.04, model)
    assert set(opts) == {"quiet_q_diag", "blend", "swing_omega"}
    np.testing.assert_allclose(opts["quiet_q_diag"], 0.1 * np.array(FAST_WEIGHTS))
    assert opts["quiet_q_diag"] == QUIET_WEIGHTS
    # three times the swing amplitude (rad) that the estimator's noise alone shows at rest
    sp, sv = est.noise_std(1e-3, 0.04)
    lt, omega = float(np.linalg.norm(model.system.tray_body.c)), math.sqrt(9.81 / model.length)
    a0, a1 = opts["blend"]
    assert a0 == pytest.approx(3 * math.sqrt(2 * (sp**2 + (sv / omega) ** 2)) / lt, rel=1e-3) and a1 == 2 * a0
    assert blend_amplitudes(est, 2e-3, 0.04, lt, omega)[0] == pytest.approx(2 * a0)  # linear in the noise
    for cand, loop, e in (("ruckig-zv+mpc", board.Loop.IDEAL, est), ("ruckig-zv+lqr", board.Loop.HARDWARE, est),
                          ("mpc-nl", board.Loop.HARDWARE, est), ("mpc", board.Loop.HARDWARE, None),
                          ("ruckig", board.Loop.HARDWARE, est)):
        assert board.loop_mpc_options(Candidate.parse(cand), loop, e, 1e-3, 0.04, model) == {}
    ctrl, _ = board.build(Candidate.parse("mpc"), board.Task(1.0), model, {"horizon": 2.0} | opts)
    mpc = ctrl.segments[-1][1]  # the plain ruckig move, then the stabilizer
    assert isinstance(mpc, LinearMPC) and mpc.quiet_qp is not None and mpc.cfg.blend == (a0, a1)
    assert mpc.cfg.swing_omega == opts["swing_omega"] == pytest.approx(omega)  # the blend's frequency
    x = np.zeros(10)
    for amp, w in ((a0, 0.0), (a1, 1.0), (0.5 * a0, 0.0), (2 * a1, 1.0)):
        x[4] = amp  # tilted, at rest: the amplitude is the tilt
        assert mpc.blend_weight(x) == pytest.approx(w, abs=1e-12)
    with pytest.raises(ValueError, match="noise_std"):
        board.near_rest_schedule(est, 0.0, 0.04, model)
