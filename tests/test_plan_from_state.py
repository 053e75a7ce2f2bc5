"""Plans from the measured state: the friction-constrained planner and the minimum-time plan start
from a swinging tray (``TrayStart``), the replay starts there too, and a start no plan can leave
safely is refused with its reason before any solve."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from clirun import one_line_error, run_cli
from fifo import fed_fifo
from traydesign.params import preset
from traydesign.planner import REST, PlanRequest, Solver, TrayKind, TrayStart, check, load_plan, load_start, plan
from traydesign.planner.accept import REST_SPEED
from traydesign.planner.bounds import equivalent_length, min_time_transport, simulate_spherical, spherical_state
from traydesign.planner.model import demand, displaced, geometry, start_margin
from traydesign.contact import make_solver
from traydesign.scoreboard import Candidate, solve_plan
from traydesign.scoreboard.plans import FastestRequest, MinTimeRequest, plan_request
from traydesign.scoreboard.scenarios import scenario, scenario_kind
from traydesign.scoreboard.candidates import Task

PAPER = preset("paper")
TILT = TrayStart((0.0, math.radians(10.0), 0.0))  # the CoM swung back, against a move along +x


@pytest.fixture(scope="module")
def tilted_plan():
    return plan(PlanRequest(PAPER, 1.0, a_max=1.0, start=TILT))


def test_a_start_is_checked_and_knows_its_rest():
    assert REST.at_rest and TrayStart((0, 0, 0), (0, 0, 0)).at_rest and not TILT.at_rest
    for bad in [(1.0, 0.0), (math.nan, 0, 0), "abc", (0, 0, math.inf)]:
        with pytest.raises(ValueError, match="tilt_rotvec must be 3 finite numbers"):
            TrayStart(bad)
    with pytest.raises(ValueError, match="tilt_rotvec: a start tilted 70.0 deg"):
        TrayStart((0, math.radians(70), 0))
    with pytest.raises(ValueError, match="omega_body: a start turning at"):
        TrayStart(omega_body=(0, 100.0, 0))
    # the start is relative to each model's own rest: at rest it is that model's equilibrium
    off = displaced(PAPER, 0.05, 0.0)
    from traydesign.models import hanging_rotation
    assert np.allclose(REST.rotation(off), hanging_rotation(off))


def test_the_plan_from_a_tilted_start_equals_the_frictionless_bound_where_friction_does_not_bind():
    """Two formulations of one OCP: with friction far from binding (mu 0.6), the contact-force NLP
    on the full rigid model from the tilted start takes the time of the spherical pendulum's
    minimum-time move from the same start (its CoM direction)."""
    grippy = PAPER.with_(mu=0.6)
    got = plan(PlanRequest(grippy, 1.0, a_max=1.0, start=TILT, accept=False))
    assert got.status == "optimal"
    delta0, rate0 = TILT.com_direction(grippy)
    ref = min_time_transport(equivalent_length(grippy), 1.0, 1.0, 1e3, delta0=delta0, delta_dot0=rate0, n=80,
                             hessian="limited-memory")
    assert ref.success
    assert abs(got.T - ref.T) < 2e-3, (got.T, ref.T)
    rest = plan(PlanRequest(grippy, 1.0, a_max=1.0, accept=False))
    assert got.T > rest.T + 0.02  # the swing costs time: the start is really used


def test_the_plan_replays_to_rest_from_its_start_and_not_from_rest(tilted_plan):
    p = tilted_plan
    assert p.accepted, p.message
    assert p.summary()["start"] == {"tilt_rotvec_rad": [0.0, math.radians(10.0), 0.0],
                                    "omega_body_radps": [0.0, 0.0, 0.0]}
    assert p.checks[0].rest_speed < REST_SPEED and p.checks[0].s_min >= 0
    wrong = check(PAPER, p.u_world, p.interval, start=REST)
    assert wrong.rest_speed > 5 * REST_SPEED  # played from the hanging rest it leaves the tray swinging


def test_start_margin_is_the_best_first_input():
    """Golden section on the concave margin against a brute-force scan of the first input."""
    m = displaced(PAPER, 0.05, 0.0)
    start = TrayStart((0.0, math.radians(6.0), 0.0), (0.0, 0.3, 0.0))
    best = start_margin(m, start, (1.0, 0.0), 1.0)
    solver, at = make_solver(geometry(m, TrayKind.HANGING)), demand(m, TrayKind.HANGING)
    z = start.state(m)
    scan = [solver.solve(*at(z, np.zeros(3), np.array([a, 0.0, 0.0]))).s_star for a in np.linspace(-1, 1, 201)]
    assert max(scan) <= best + 1e-9
    assert best <= max(scan) + 1e-4


def test_a_start_where_the_object_slides_is_refused_before_any_solve():
    # 10 deg back with the object 5 cm ahead of its place: s* < 0 at the start whatever the input
    req = PlanRequest(PAPER, 1.0, start=TILT, robust_offset=0.05, directions=2, max_iter=1)
    with pytest.raises(ValueError, match=r"start: the object slides at the start \(object at offset \+0.050"):
        plan(req)


def test_a_swing_across_the_move_is_refused_and_along_keeps_the_rest():
    across = TrayStart((math.radians(5.0), 0.0, 0.0))
    with pytest.raises(ValueError, match="start: the tray swings across the move"):
        PlanRequest(PAPER, 1.0, start=across).validate()
    both = TrayStart((math.radians(5.0), math.radians(3.0), 0.0), (0.2, 0.1, 0.0))
    kept = both.along((1.0, 0.0))
    assert kept.tilt_rotvec == pytest.approx((0.0, math.radians(3.0), 0.0))
    assert kept.across_speed(PAPER, (1.0, 0.0)) < 1e-3
    PlanRequest(PAPER, 1.0, start=kept).validate()
    # a tilt along the move turning about the vertical moves the CoM sideways: along() takes that out too
    yawing = TrayStart((0.05, 0.17, 0.0), (0.5, -1.0, 0.3))
    assert yawing.across_speed(PAPER, (1.0, 0.0)) > 0.05
    assert yawing.along((1.0, 0.0)).across_speed(PAPER, (1.0, 0.0)) < 1e-3
    # a move along +y: the same tilt about x is now in its plane
    PlanRequest(PAPER, 1.0, direction=(0.0, 1.0), start=TrayStart((math.radians(-5.0), 0.0, 0.0))).validate()


def test_a_start_is_refused_where_it_means_nothing():
    static = preset("paper", tray="static")
    with pytest.raises(ValueError, match="start: a static tray does not swing"):
        PlanRequest(static, 0.5, TrayKind.STATIC, start=TILT).validate()
    with pytest.raises(ValueError, match="start: the facets solver plans from rest only"):
        PlanRequest(PAPER, 1.0, solver=Solver.FACETS, start=TILT).validate()
    with pytest.raises(ValueError, match="start must be a TrayStart"):
        PlanRequest(PAPER, 1.0, start=(0.0, 0.1, 0.0)).validate()


# --------------------------------------------------------------------------- files and the CLI
def test_state_files_are_checked(tmp_path):
    good = tmp_path / "s.json"
    good.write_text(json.dumps({"tilt_rotvec_rad": [0, 0.1, 0]}))
    assert load_start(good) == TrayStart((0.0, 0.1, 0.0))
    cases = {"key": ({"tilt": [0, 0, 0]}, "tilt: unknown key"),
             "str": ({"tilt_rotvec_rad": [0, "a", 0]}, "tilt_rotvec_rad[1] must be a finite number"),
             "len": ({"omega_body_radps": [0, 0]}, "omega_body_radps: must be a list of 3 numbers"),
             "big": ({"tilt_rotvec_rad": [0, 2.0, 0]}, "a start tilted 114.6 deg"),
             "list": ([0, 0.1, 0], "must be a table"),
             "huge": ({"tilt_rotvec_rad": [0, 10 ** 400, 0]}, "tilt_rotvec_rad[1] must be a finite number")}
    for name, (data, msg) in cases.items():
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=re.escape(msg)):
            load_start(path)
        assert msg in one_line_error(["plan", "fastest", "--from-state", path])
    assert "not a regular file" in one_line_error(["plan", "fastest", "--from-state", tmp_path])


def test_a_fifo_state_file_is_not_read(tmp_path):
    with fed_fifo(tmp_path / "state.fifo") as fifo:
        with pytest.raises(ValueError, match="state: .* not a regular file"):
            load_start(fifo)
        assert "not a regular file" in one_line_error(["plan", "fastest", "--from-state", fifo])


def test_the_cli_plans_from_a_state_saves_it_and_simulate_replays_from_it(tmp_path, tilted_plan):
    state = tmp_path / "state.json"
    state.write_text(json.dumps(TILT.as_dict()))
    saved = tmp_path / "plan.json"
    r = run_cli(["plan", "fastest", "--from-state", state, "--json", "--save", saved])
    assert r.rc == 0, r.err
    out = json.loads(r.out)
    assert out["t_min_s"] == pytest.approx(tilted_plan.T, abs=1e-9)
    tilt = run_cli(["plan", "fastest", "--start-tilt", "10", "--json"])
    assert json.loads(tilt.out)["t_min_s"] == pytest.approx(tilted_plan.T, abs=1e-9)
    assert load_plan(saved).start == TILT
    sim = run_cli(["simulate", "--plan", saved, "--json"])
    assert sim.rc == 0, sim.err
    assert json.loads(sim.out)["rest_speed_after_arrival"] < REST_SPEED
    assert "start-tilt: not with --from-state" in one_line_error(
        ["plan", "fastest", "--from-state", state, "--start-tilt", "5"])


def test_an_old_plan_file_without_a_start_starts_at_rest(tmp_path, tilted_plan):
    data = tilted_plan.to_json()
    del data["start"]
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    assert load_plan(path).start == REST
    data["start"] = {"tilt_rotvec_rad": [0, True, 0]}
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"plan: .*old.json: start: tilt_rotvec_rad\[1\] must be a finite number"):
        load_plan(path)
    data["start"] = None  # present, so it must say what it is
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"plan: .*old.json: start: must be a table"):
        load_plan(path)
    data["start"], data["tray"] = TILT.as_dict(), "static"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match=r"start: a static tray does not swing"):
        load_plan(path)


# --------------------------------------------------------------------------- the scoreboard
def test_the_disturbed_scenario_hands_its_measured_start_to_the_planned_moves():
    task = Task(1.0)
    sc = scenario(scenario_kind("disturbed-10deg"), task, PAPER, 12.0)
    assert sc.model.start == TILT
    req = plan_request(Candidate.parse("mintime+mpc"), task, sc.model)
    assert isinstance(req, MinTimeRequest)
    assert req.delta0 == pytest.approx(tuple(TILT.com_direction(PAPER)[0]))
    fast = plan_request(Candidate.parse("fastest+mpc"), task, sc.model)
    assert isinstance(fast, FastestRequest) and fast.start == TILT
    assert plan_request(Candidate.parse("ruckig-zv+mpc"), task, sc.model) is None
    nominal = scenario(scenario_kind("nominal"), task, PAPER, 12.0)
    assert plan_request(Candidate.parse("mintime+mpc"), task, nominal.model) == \
        MinTimeRequest(1.0, task.limits, nominal.model.length, task.control_period)


def test_the_minimum_time_plan_from_the_start_ends_at_rest_there():
    task = Task(1.0)
    sc = scenario(scenario_kind("disturbed-10deg"), task, PAPER, 12.0)
    req = plan_request(Candidate.parse("mintime"), task, sc.model)
    move = solve_plan(req)
    u = np.column_stack([move.accel, np.zeros((len(move.accel), 2))])
    xs = simulate_spherical(req.length, spherical_state(delta=req.delta0), u, task.control_period)
    assert np.linalg.norm(xs[-1][3:6] - [1.0, 0.0, 0.0]) < 1e-4  # the pivot at the target
    assert np.linalg.norm(xs[-1][6:9] - [0.0, 0.0, -1.0]) < 1e-4  # hanging
    assert np.linalg.norm(xs[-1][9:15]) < 1e-3  # pivot and tray still
    from_rest = solve_plan(MinTimeRequest(1.0, task.limits, req.length, task.control_period))
    xr = simulate_spherical(req.length, spherical_state(delta=req.delta0),
                            np.column_stack([from_rest.accel, np.zeros((len(from_rest.accel), 2))]), task.control_period)
    w0 = math.sqrt(9.81 / req.length)
    amplitude = math.hypot(np.linalg.norm(xr[-1][6:9] - [0.0, 0.0, -1.0]), np.linalg.norm(xr[-1][12:15]) / w0)
    assert amplitude > math.radians(5.0)  # the plan from rest leaves this start swinging (10 deg in, ~10 out)
