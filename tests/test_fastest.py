"""The friction-constrained minimum-time transport (traydesign.planner) and its CLI."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from clirun import one_line_error
from traydesign.cli import main
from traydesign.params import preset
from traydesign.planner import DEFAULT_MARGIN, PlanRequest, Solver, TrayKind, check, judge, load_plan, plan
from traydesign.planner.accept import replay_rigid
from traydesign.planner import facets, grid, transport
from traydesign.planner.model import displaced, rest_margin, static_closed_form, static_friction_limit
from traydesign.planner.request import MAX_NODES, bang_bang_time
from traydesign.planner.solve import Attempt

PAPER = preset("paper")
STATIC = preset("paper", tray="static")
HANGING, STATIC_TRAY = TrayKind.HANGING, TrayKind.STATIC


def _plan(system, distance, tray=HANGING, **fields):
    return plan(PlanRequest(system, distance, tray, **fields))


@pytest.fixture(scope="module")
def nominal_plan():
    return _plan(PAPER, 1.0, HANGING, a_max=3.0, n=30)


def test_static_matches_closed_form():
    # no jerk bound: bang-bang at a_eff = min(a_max, friction limit), the limit found by bisection
    # on the contact SOCP (an independent path)
    for a_max in (0.5, 2.0):
        answer = _plan(STATIC, 1.0, STATIC_TRAY, a_max=a_max, n=20)
        assert answer.accepted
        T_ref = static_closed_form(STATIC, 1.0, a_max)
        assert answer.T == pytest.approx(T_ref, rel=5e-3)
    assert static_friction_limit(STATIC) < 2.0 < 1e9  # the friction limit binds at a_max = 2


def test_accepted_plan_replays_safely(nominal_plan):
    p = nominal_plan
    assert p.status == "optimal" and p.accepted
    res = replay_rigid(PAPER, p.u_world, p.interval, HANGING, dt=0.01)
    assert np.all(res.s_star >= 0)
    k = math.ceil(p.T / 0.01 - 1e-9)
    assert np.max(res.relative_tray_speed()[k:]) < 0.01
    # the input averaged over each step stops the pivot exactly (sampling would leave it moving)
    assert np.max(np.abs(res.final["r_dot"])) < 1e-9 and abs(res.final["r"][0] - 1.0) < 1e-4
    # the hanging tray beats the static one at a_max = 3 (the static friction limit is below 1 m/s^2)
    assert p.T < static_closed_form(STATIC, 1.0, 3.0)
    assert p.s_min_planned >= DEFAULT_MARGIN - 1e-6


def test_y_move_is_the_rotated_x_move(nominal_plan):
    py = _plan(PAPER, 1.0, HANGING, direction=(0.0, 1.0), a_max=3.0, n=30)
    assert py.accepted
    assert py.T == pytest.approx(nominal_plan.T, rel=1e-5)
    np.testing.assert_allclose(py.u_world[:, 1], nominal_plan.u_world[:, 0], atol=1e-4)
    np.testing.assert_allclose(py.u_world[:, 0], 0.0, atol=1e-12)


def test_longer_distance_never_faster():
    Ts = [_plan(STATIC, d, STATIC_TRAY, a_max=2.0, n=16, accept=False).T for d in (0.5, 1.0, 2.0)]
    assert Ts[0] < Ts[1] < Ts[2]
    Th = [_plan(PAPER, d, HANGING, a_max=2.0, n=30, accept=False).T for d in (0.5, 1.0)]
    assert Th[0] < Th[1]


def test_sliding_at_rest_is_refused_before_solving(capsys):
    tilted = PAPER.with_(offset_x=0.07)  # the tray tilts more than atan(mu) at rest
    assert rest_margin(tilted) < 0
    with pytest.raises(ValueError, match="slides at rest"):
        _plan(tilted, 1.0)
    cfg_rc = main(["plan", "fastest", "--robust-offset", "0.07", "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert cfg_rc == 2 and len(err) == 1 and "slides at rest" in err[0]


def _rc(argv):
    try:
        return main(argv)
    except SystemExit as exc:  # argparse's own errors
        return exc.code


def test_bad_requests_are_one_line_errors(capsys):
    for argv in (["--distance", "-1"], ["--distance", "50"], ["--margin", "-0.1"], ["--robust-offset", "1"]):
        assert _rc(["plan", "fastest", *argv]) == 2
        assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_cli_json_and_plan_replay(tmp_path, capsys):
    plan_file = tmp_path / "plan.json"
    rc = main(["plan", "fastest", "--tray", "static", "--a-max", "0.5", "--intervals", "16", "--save", str(plan_file),
               "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0
    for key in ("t_min_s", "tray", "distance_m", "a_max", "margin_N", "robust_offsets_m", "s_min_planned",
                "s_min_simulated", "swing_deg_at_arrival", "peak_accel", "status", "solve_s"):
        assert key in out
    assert out["status"] == "optimal" and out["t_min_s"] == pytest.approx(2 * math.sqrt(1 / 0.5), rel=5e-3)
    saved = load_plan(plan_file)
    assert saved.T == pytest.approx(out["t_min_s"])
    assert main(["simulate", "--plan", str(plan_file), "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    assert sim["s_min"] >= 0 and sim["pivot_error_final"] < 1e-4
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["simulate", "--plan", str(bad)]) == 2
    assert "not a traydesign plan" in capsys.readouterr().err


@pytest.fixture(scope="module")
def robust_plan():
    return _plan(PAPER, 1.0, HANGING, a_max=1.0, robust_offset=ROBUST_R, directions=ROBUST_DIRS, n=16)


ROBUST_R, ROBUST_DIRS = 0.02, 4


def test_robust_plan_holds_off_its_models(robust_plan):
    p = robust_plan
    assert p.accepted and len(p.offsets) == 1 + ROBUST_DIRS
    rng = np.random.default_rng(1)
    eight = [(ROBUST_R * math.cos(a), ROBUST_R * math.sin(a)) for a in np.arange(8) * math.pi / 4 + math.pi / 8]
    rand = []
    for _ in range(3):
        r, b = ROBUST_R * math.sqrt(rng.uniform()), rng.uniform(0, 2 * math.pi)
        rand.append((r * math.cos(b), r * math.sin(b)))
    for off in eight + rand:  # none of these is a planned model
        model = displaced(PAPER, *off)
        res = replay_rigid(model, p.u_world, p.interval, HANGING)
        assert np.all(res.s_star >= 0), off
        c = judge(model, res, p.T, HANGING)
        assert c.rest_speed < 0.01 and c.ok, off
    # the replay and its verdict in one call give the same verdict
    assert check(model, p.u_world, p.interval, HANGING) == c


def test_fastest_candidate_plays_its_plan():
    # the scoreboard's candidate plays the robust plan handed in, then the MPC; no solve here
    from traydesign.controllers.shaping import GridMove
    from traydesign.scoreboard import Candidate, ControllerModel, Task, build

    answer = _plan(STATIC, 0.2, STATIC_TRAY, a_max=0.5, n=10, accept=False)
    move = GridMove(answer.accel, answer.interval)
    task = Task(0.2, control_period=answer.interval)
    ctrl, info = build(Candidate.parse("fastest+mpc"), task, ControllerModel(PAPER), plan=move)
    assert info["move"] == "fastest" and info["stabilizer"] == "mpc"
    assert info["t_arrival"] == pytest.approx(answer.T)
    ff = ctrl.segments[0][1]
    assert ff(0.0)[0] == pytest.approx(answer.accel[0])


def test_codegen_plays_the_fastest_plan():
    # the generated step's plan table is the scoreboard's robust plan (handed in here, no solve)
    from traydesign.codegen.step import PLANNED, default_options, plan_for
    from traydesign.controllers.shaping import GridMove

    assert PLANNED["fastest+mpc"] == "mpc"
    opts = default_options("fastest+mpc", PAPER)
    answer = _plan(STATIC, 0.3, STATIC_TRAY, a_max=0.5, n=10, accept=False, period=opts.period)
    move = GridMove(answer.accel, opts.period)
    spec = plan_for("fastest+mpc", PAPER, opts, 0.3, plan=move)
    np.testing.assert_allclose(spec.velocity[:-1], move.velocity_at_ticks()[:-1])
    assert spec.velocity[-1] == 0.0 and "non-sliding" in spec.parameters["kind"]


def test_doctored_plan_files_are_one_line_errors(tmp_path, capsys):
    good = tmp_path / "good.json"
    _plan(STATIC, 0.2, STATIC_TRAY, a_max=0.5, n=10, accept=False).save(good)
    data = json.loads(good.read_text())
    assert load_plan(good).T > 0
    for key, val in (("direction", [1.0]), ("direction", []), ("direction", [0.0, 0.0]), ("direction", [1, 0, 0]),
                     ("distance_m", -5.0), ("interval_s", 1e6), ("accel_mps2", [1e300] * 10),
                     ("accel_mps2", [0.0] * (MAX_NODES + 1))):
        bad = tmp_path / "bad.json"
        bad.write_text(json.dumps({**data, key: val}))
        with pytest.raises(ValueError, match="plan: "):
            load_plan(bad)
    bad.write_text(json.dumps({**data, "direction": [1.0]}))
    assert _rc(["simulate", "--plan", str(bad)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


def test_period_is_bounded(capsys):
    assert _rc(["plan", "fastest", "--period", "1e300"]) == 2  # refused before solving
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    with pytest.raises(ValueError, match="more than 400"):  # would build a billion-interval problem
        _plan(STATIC, 0.2, STATIC_TRAY, a_max=0.5, n=10, period=1e-9, accept=False)


def test_intervals_out_of_range_name_the_option(capsys):
    rc = main(["plan", "fastest", "--intervals", "1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "intervals must be in [8, 400]" in err[0]


def test_too_fine_a_period_is_refused_before_solving(monkeypatch):
    _no_solve(monkeypatch)
    with pytest.raises(ValueError, match="bang-bang move .* more than 400 intervals"):
        _plan(PAPER, 1.0, period=1e-9)


def test_robust_solve_falls_back_to_the_initial_move(monkeypatch):
    """A robust free-time solve that fails from the nominal optimum is tried again from the
    initial move; one that succeeds is not repeated."""
    calls = []

    def run(what, models, tray, distance, d, n, a_max, j_max, v_max, margin, period, accel0, T0, max_iter):
        calls.append(T0)
        ok = T0 == 3.0 or succeed_first
        status = "Solve_Succeeded" if ok else "Error_In_Step_Computation"
        return facets.Solved(np.zeros(n), T0, ok, Attempt(what, n, T0, status, 7, 0.0, 0.0))

    monkeypatch.setattr(facets, "_run", run)
    args = ([preset("paper")], HANGING, 1.0, np.array([1.0, 0.0]), 10, 1.0, (None, None), DEFAULT_MARGIN)
    succeed_first = False
    runs = facets._robust_free(*args, (np.ones(10), 2.0), (np.ones(10), 3.0), 50)
    assert calls == [2.0, 3.0] and runs[-1].ok and runs[-1].T == 3.0 and sum(r.attempt.iterations for r in runs) == 14
    calls.clear()
    succeed_first = True
    runs = facets._robust_free(*args, (np.ones(10), 2.0), (np.ones(10), 3.0), 50)
    assert calls == [2.0] and runs[-1].T == 2.0 and sum(r.attempt.iterations for r in runs) == 7


def test_grid_search_starts_at_the_larger_estimate_from_below(monkeypatch):
    """A robust grid plan's first attempt is on ceil(max(robust free-time optimum without the
    bounds, nominal optimum with them) / period) intervals, and each failed attempt adds
    GRID_STEP intervals under at most GRID_MAX_ITER iterations."""
    tried = []

    def run(what, models, tray, distance, d, n, a_max, j_max, v_max, margin, period, accel0, T0, max_iter):
        if period is None:  # nominal with the bounds 2.0 s, robust without them 1.8 s
            T = 2.0 if len(models) == 1 else 1.8
            return facets.Solved(np.zeros(n), T, True, Attempt(what, n, T, "Solve_Succeeded", 5, 0.0, 0.0))
        tried.append((n, max_iter))
        ok = len(tried) == 2
        status = "Solve_Succeeded" if ok else "Maximum_Iterations_Exceeded"
        return facets.Solved(np.zeros(n), n * period, ok, Attempt(what, n, n * period, status, 9, 0.0, 0.0))

    monkeypatch.setattr(facets, "_run", run)
    answer = _plan(PAPER, 1.0, a_max=1.0, j_max=5.0, v_max=1.0, robust_offset=0.05, directions=2,
                   period=0.04, accept=False, solver=Solver.FACETS)
    assert tried == [(50, facets.GRID_MAX_ITER), (50 + facets.GRID_STEP, facets.GRID_MAX_ITER)]
    assert answer.status == "optimal" and len(answer.accel) == 50 + facets.GRID_STEP
    assert answer.iterations == 5 + 5 + 9 + 9 and answer.summary()["solver"] == "facets"
    assert [a.what for a in answer.attempts] == ["nominal", "robust", "grid 50", "grid 53"]
    assert facets._ipopt(10)["ipopt.acceptable_iter"] == facets.ACCEPTABLE_ITER < 15


def test_robust_reach_is_the_offset_the_object_survives_at_rest():
    """A grid plan is robust to the requested offset where the object keeps the margin at rest
    there; under a belief where it would not (a 20 % shorter rope tilts the tray more), to
    REACH_FRACTION of the largest offset that does, which itself keeps the margin."""
    paper = preset("paper")
    assert grid.robust_reach(paper, 0.05) == 0.05
    short = paper.with_(length=0.8 * paper.length)
    reach = grid.robust_reach(short, 0.05)
    assert 0.0 < reach < 0.05
    edge = reach / grid.REACH_FRACTION
    assert rest_margin(displaced(short, edge, 0.0)) >= DEFAULT_MARGIN
    assert rest_margin(displaced(short, edge + 2e-4, 0.0)) < DEFAULT_MARGIN
    assert grid.robust_reach(paper.with_(mu=0.001), 0.05) == 0.0  # not even the nominal object keeps it


def _no_solve(monkeypatch):
    def no_solve(*a, **k):
        raise AssertionError("solved")

    monkeypatch.setattr(transport, "solve_blocks", no_solve)
    monkeypatch.setattr(transport, "solve_facets", no_solve)


def test_a_move_beyond_the_interval_limit_is_refused_before_solving(monkeypatch, capsys):
    # bang-bang at a_max is a lower bound on the duration: 2 sqrt(D / a_max) (or the trapezoid at v_max)
    assert bang_bang_time(1.0, 1e-4) == pytest.approx(200.0)
    assert bang_bang_time(1.0, 1.0, v_max=0.1) == pytest.approx(10.1)
    assert bang_bang_time(1.0, 1.0, v_max=5.0) == pytest.approx(2.0)
    _no_solve(monkeypatch)
    for a_max in ("1e-6", "1e-4"):
        err = one_line_error(["plan", "fastest", "--a-max", a_max])
        assert err.startswith("traydesign plan fastest: error: a-max: ") and "at least" in err
    err = one_line_error(["plan", "fastest", "--v-max", "1e-3"])
    assert err.startswith("traydesign plan fastest: error: v-max: ")
    with pytest.raises(ValueError, match="a_max: .* more than 10 intervals"):
        _plan(PAPER, 1.0, a_max=0.5, n=10)  # 2.83 s on 10 intervals of at most 0.22 s
    with pytest.raises(ValueError, match="the longest plan"):
        _plan(STATIC, 1.0, STATIC_TRAY, a_max=1e-5)


def test_the_nominal_plan_is_no_faster_than_bang_bang(nominal_plan):
    assert nominal_plan.T >= bang_bang_time(1.0, 3.0)


def test_period_and_intervals_together_are_refused(monkeypatch, capsys):
    _no_solve(monkeypatch)
    err = one_line_error(["plan", "fastest", "--period", "0.04", "--intervals", "40"])
    assert err.startswith("traydesign plan fastest: error: intervals: not with --period")


def test_save_is_checked_before_solving(monkeypatch, tmp_path, capsys):
    _no_solve(monkeypatch)
    blocker = tmp_path / "file"
    blocker.write_text("x")
    for target in (blocker / "plan.json", tmp_path):
        err = one_line_error(["plan", "fastest", "--tray", "static", "--save", str(target)])
        assert err.startswith("traydesign plan fastest: error: save: ")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_every_error_of_the_command_names_the_option_one_way(monkeypatch, capsys):
    # argparse's own errors and the planner's ValueErrors read alike: the command, then the option
    _no_solve(monkeypatch)
    for argv, option in ((["--a-max", "0"], "a-max"), (["--a-max", "1e-6"], "a-max"),
                         (["--a-max", "500"], "a-max"), (["--intervals", "3"], "intervals"),
                         (["--robust-offset", "1"], "robust-offset"), (["--period", "2"], "period")):
        err = one_line_error(["plan", "fastest", *argv])
        assert err.startswith(f"traydesign plan fastest: error: {option}"), err
        assert "_" not in err.split("error: ")[1].split()[0], err


def test_the_request_takes_the_enums_and_the_cli_the_names(monkeypatch):
    """The API names the tray and the solver by their enums (a plain string is a one-line
    ValueError naming the field, before any solve); the plan's JSON has the plain names."""
    _no_solve(monkeypatch)
    with pytest.raises(ValueError, match="^tray must be a TrayKind"):
        plan(PlanRequest(STATIC, 0.2, "static"))
    with pytest.raises(ValueError, match="^solver must be a Solver"):
        plan(PlanRequest(STATIC, 0.2, STATIC_TRAY, solver="facets"))
    assert TrayKind("static") is STATIC_TRAY and f"{STATIC_TRAY}" == "static"


def test_cli_budget_cuts_a_plan_off_as_not_established(capsys):
    """A plan cut off by ``--budget`` exits 1 as not established (never infeasible); a budget that
    is not a positive number is refused by name before any solve."""
    rc = main(["plan", "fastest", "--robust-offset", "0.05", "--budget", "0.05", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 1 and out["status"] == "solver_failed" and not out["accepted"]
    assert "budget" in out["message"] and "infeasible" not in out["message"]
    for bad in ("0", "-1", "nan"):
        assert "budget" in one_line_error(["plan", "fastest", "--budget", bad])
