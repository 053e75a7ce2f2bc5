"""Code generation of a planned controller (minimum-time move, then the law): the plan is
played exactly, the law takes over as the scoreboard's schedule does, C equals Python."""

import contextlib
import io
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traydesign.cli import main
from traydesign.codegen import verify
from traydesign.codegen.binding import PythonStep
from traydesign.codegen.step import (PLAN_DISTANCE_TOL, STATUS_BAD_DT, STATUS_BAD_MEASUREMENT, STATUS_BAD_STATE,
                                     STATUS_PLAN, STATUS_PLAN_SKIPPED, StepOptions, build_step)
from traydesign.scoreboard import Candidate, ControllerModel, Loop, Task, build_solving_plan, wrap_loop
from traydesign.params import preset
from traydesign.sim import simulate

SYSTEM = preset("paper")
P = 0.04


@pytest.fixture(scope="module")
def generated(codegen_cli):
    return codegen_cli("mintime+lqr", 500)


@pytest.fixture(scope="module")
def spec():
    return build_step("mintime+lqr", SYSTEM, StepOptions(), distance=1.0)


@pytest.fixture(scope="module")
def py_step(spec):
    return PythonStep(spec)


def _status(ctrl):
    return np.array([e["status"] for e in ctrl.log])


def test_cli_generates_and_verifies_the_planned_step(generated):
    folder, res = generated
    assert res["verified"] and res["verified_max_abs_err"] == 0.0
    n = res["plan"]["n_periods"]
    assert res["plan"]["distance_m"] == 1.0 and abs(res["plan"]["duration_s"] - n * P) < 1e-12
    # the recorded log covers every period of the plan (with a dropout in it) and the law
    counts = {int(k): v for k, v in res["log"]["status_counts"].items()}
    assert sum(v for k, v in counts.items() if k & STATUS_PLAN) == n
    assert any(k & STATUS_PLAN and k & STATUS_BAD_MEASUREMENT for k in counts)
    assert counts.get(0, 0) > 0  # the law's steps
    man = json.loads((folder / "controller.json").read_text())
    assert man["status_codes"]["PLAN"] == STATUS_PLAN and len(man["plan"]["velocity_mps"]) == n
    assert {"plan_time", "plan_dir"} <= set(man["state"]["layout"])
    header = (folder / "traydesign_ctrl.h").read_text()
    assert f"#define TRAYDESIGN_CTRL_PLAN_PERIODS {n}" in header and "PLANNED MOVE" in header
    assert (folder / "input_log.csv").read_text().startswith("# target 1.0,0.0\n")


def test_the_step_plays_the_scoreboards_plan_exactly(spec, py_step):
    """Same pivot path as the Python candidate (feedforward at 25 Hz) until arrival, then the
    law with the integral from zero; the task ends at rest at the target."""
    task = Task(1.0)
    cand, info = build_solving_plan(Candidate.parse("mintime"), task, ControllerModel(SYSTEM))
    assert abs(info["t_arrival"] - spec.plan.duration) < 1e-12
    outer, _ = wrap_loop(cand, Loop.IDEAL, task)
    ref = simulate(SYSTEM, outer, duration=info["t_arrival"] + 0.5, target_world=task.target_world)
    res, ctrl = verify.planned_closed_loop(SYSTEM, py_step, 1.0, duration=8.0)
    n = int(round(info["t_arrival"] / 0.01))
    assert np.max(np.abs(res.r[:n + 1] - ref.r[:n + 1])) < 1e-9
    status = _status(ctrl)
    assert np.all(status[:spec.plan.n] & STATUS_PLAN) and not np.any(status[spec.plan.n:] & STATUS_PLAN)
    assert res.pivot_error_final < 1e-3 and res.tray_speed_final < 0.01 and res.s_min > 0


@pytest.mark.parametrize("shape", ["zv", "zvd"])
def test_a_shaped_ruckig_plan_is_played_as_the_scoreboards_feedforward(shape):
    """``ruckig-zv+lqr`` / ``ruckig-zvd+lqr``: the generated step plays the shaped move on the same
    pivot path as the scoreboard's feedforward (to 1e-9 m) until arrival, then the law."""
    task = Task(1.0)
    cand, info = build_solving_plan(Candidate.parse(f"ruckig-{shape}"), task, ControllerModel(SYSTEM))
    spec = build_step(f"ruckig-{shape}+lqr", SYSTEM, StepOptions(), distance=1.0)
    assert abs(info["t_arrival"] - spec.plan.duration) < 1e-12 and spec.plan.velocity[-1] == 0.0
    assert shape.upper() in spec.plan.parameters["kind"]
    outer, _ = wrap_loop(cand, Loop.IDEAL, task)
    ref = simulate(SYSTEM, outer, duration=info["t_arrival"] + 0.5, target_world=task.target_world)
    res, ctrl = verify.planned_closed_loop(SYSTEM, PythonStep(spec), 1.0, duration=6.0)
    n = int(round(info["t_arrival"] / 0.01))
    assert np.max(np.abs(res.r[:n + 1] - ref.r[:n + 1])) < 1e-9
    status = _status(ctrl)
    assert np.all(status[:spec.plan.n] & STATUS_PLAN) and not np.any(status[spec.plan.n:] & STATUS_PLAN)
    assert res.pivot_error_final < 1e-3 and res.tray_speed_final < 0.01 and res.s_min > 0


def test_plan_continues_through_a_dropout_and_the_integral_waits(spec):
    states = []

    class Recording(PythonStep):
        def step(self, *args):
            out = super().step(*args)
            states.append(out[2])
            return out

    res, ctrl = verify.planned_closed_loop(SYSTEM, Recording(spec), 1.0, duration=3.0, plan_dropout=(0.4, 0.6))
    vx = np.array([e["v_world"][0] for e in ctrl.log])
    n = spec.plan.n
    assert np.allclose(vx[:n], spec.plan.velocity, atol=1e-12)
    st_ = _status(ctrl)
    assert np.sum(((st_ & STATUS_PLAN) > 0) & ((st_ & STATUS_BAD_MEASUREMENT) > 0)) == 5
    gamma = np.array([spec.field(s, "gamma") for s in states])
    assert np.all(gamma[:n] == 0.0) and np.any(gamma[n:] != 0.0)  # the integral starts with the law


def test_a_target_at_another_distance_skips_the_plan(py_step, spec):
    """The plan is for one move: a target 0.3 m away goes to the law alone (status says so),
    which still gets there; one within the tolerance of the plan's distance plays it."""
    res, ctrl = verify.planned_closed_loop(SYSTEM, py_step, 0.3, duration=8.0)
    st_ = _status(ctrl)
    assert st_[0] & STATUS_PLAN_SKIPPED and not np.any(st_ & STATUS_PLAN)
    assert np.max(res.r[:, 0]) < 0.45 and res.pivot_error_final < 0.01
    _, ctrl = verify.planned_closed_loop(SYSTEM, py_step, 1.0 + 0.5 * PLAN_DISTANCE_TOL, duration=1.0)
    assert np.all(_status(ctrl) & STATUS_PLAN)


def test_off_nominal_dt_keeps_the_acceleration_limit_and_the_plans_clock(spec, py_step):
    """At dt = 0.02 s the plan is read at the time into the move (not one entry per call) and
    the command never changes by more than a_max dt; a bad dt counts as one nominal period."""
    state = py_step.init([1.0, 0.0], None)
    rt, rp = np.array([0.0, 0.0, -0.3]), np.zeros(3)
    v_prev, t_plan = 0.0, []
    for k in range(40):
        dt = float("nan") if k in (10, 11) else 0.02
        vw, _, state, status = py_step.step(rt, rp, 0.0, dt, state)
        assert abs(vw[0] - v_prev) <= spec.options.a_max * (0.02 if dt == dt else P) + 1e-12
        v_prev = vw[0]
        t_plan.append(spec.field(state, "plan_time")[0])
        assert bool(status & STATUS_BAD_DT) == (dt != dt)
    assert abs(t_plan[-1] - (38 * 0.02 + 2 * P)) < 1e-12  # the two bad dt advanced it by a period each
    # at the plan's grid points the command is the plan's own (0.02 s = half a period)
    vw_grid = []
    state = py_step.init([1.0, 0.0], None)
    for k in range(20):
        vw, _, state, _ = py_step.step(rt, rp, 0.0, 0.02, state)
        vw_grid.append(vw[0])
    assert np.allclose(vw_grid[1::2], spec.plan.velocity[:10], atol=1e-12)


def test_bad_dt_during_the_plan_costs_nothing(spec):
    """A timing glitch mid-move (dt NaN for three steps) neither stops the plan nor leaves it
    short: it ends where it should, and the task takes as long as without the glitch."""
    from traydesign.scoreboard import settle_time

    class Glitch(PythonStep):
        calls = 0

        def step(self, r_tray, r_pivot, yaw, dt, state):
            Glitch.calls += 1
            return super().step(r_tray, r_pivot, yaw, float("nan") if Glitch.calls in (25, 26, 27) else dt, state)

    times = []
    for ev in (PythonStep(spec), Glitch(spec)):
        res, ctrl = verify.planned_closed_loop(SYSTEM, ev, 1.0, duration=5.0)
        k = int(round(spec.plan.duration / 0.01))
        assert abs(res.r[k, 0] - 1.0) < 2e-3
        err = np.linalg.norm(res.r[:, :2] - np.array([1.0, 0.0]), axis=1)
        times.append(settle_time(res.t, res.relative_tray_speed(), err))
    assert np.sum((_status(ctrl) & STATUS_BAD_DT) > 0) == 3
    assert times[0] is not None and times[1] is not None and abs(times[1] - times[0]) <= 2 * P + 1e-9


def test_inconsistent_plan_state_is_reinitialized(spec, py_step):
    """A state playing the plan without a direction (or a non-unit one) is corrupt."""
    state = py_step.init([1.0, 0.0], None)
    o, _ = spec.layout["plan_time"]
    d, _ = spec.layout["plan_dir"]
    for t_plan, direction in ((0.4, (0.0, 0.0)), (0.4, (0.6, 0.0)), (0.0, (1.0, 0.0))):
        bad = state.copy()
        bad[o], bad[d:d + 2] = t_plan, direction
        _, _, nxt, status = py_step.step([0.0, 0.0, -0.3], [0.0, 0.0, 0.0], 0.0, P, bad)
        assert status & STATUS_BAD_STATE, (t_plan, direction)
    _, _, _, status = py_step.step([0.0, 0.0, -0.3], [0.0, 0.0, 0.0], 0.0, P, state)
    assert not status & STATUS_BAD_STATE


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), dt=st.floats(0.005, 0.2))
def test_random_plan_states_stay_finite_and_within_limits(spec, py_step, seed, dt):
    case = verify.random_cases(spec, 1, seed)
    vin = spec.field(case["state"][0], "v_cmd")
    vin = vin * min(1.0, spec.options.v_max / max(np.linalg.norm(vin), 1e-300))
    vw, vb, nxt, status = py_step.step(case["r_tray"][0], case["r_pivot"][0], case["yaw"][0], dt, case["state"][0])
    assert np.all(np.isfinite(vw)) and np.all(np.isfinite(nxt))
    assert np.linalg.norm(vw) <= spec.options.v_max + 1e-12
    assert np.linalg.norm(vw[:2] - vin) <= spec.options.a_max * dt + 1e-9
    assert not status & STATUS_BAD_STATE  # random_cases makes consistent plan states


def test_no_move_skips_the_plan_and_equals_the_law():
    """With the target where the pivot starts, the planned step is the plain law's step."""
    plain = PythonStep(build_step("lqr", SYSTEM, StepOptions()))
    planned_spec = build_step("mintime+lqr", SYSTEM, StepOptions(), distance=1.0)
    planned = PythonStep(planned_spec)
    _, ctrl = verify.nominal_closed_loop(SYSTEM, plain, duration=9.0)
    log = verify.log_array(ctrl)
    start = log[0, 4:6] + np.array([1e-4, 0.0])
    a = verify.replay(plain, log, start)
    b = verify.replay(planned, log, start)
    for x, y in zip(a[:2], b[:2]):
        assert np.array_equal(x, y)
    assert np.array_equal(a[2], b[2] & ~STATUS_PLAN_SKIPPED) and b[2][0] & STATUS_PLAN_SKIPPED
    assert planned_spec.field(b[3][-1], "plan_time")[0] == planned_spec.plan.duration


def test_distance_is_only_for_planned_controllers(capsys, spec):
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["codegen", "--controller", "lqr", "--distance", "2", "--out", "/nonexistent/x"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "distance" in err
    for bad in (-1.0, 2 * PLAN_DISTANCE_TOL):  # too short: a target at the start would match it
        with pytest.raises(ValueError, match="distance"):
            build_step("mintime+lqr", SYSTEM, StepOptions(), distance=bad)
    with pytest.raises(ValueError, match="distance"):
        build_step("mintime+lqr", SYSTEM, StepOptions(), plan=spec.plan, distance=1.0)
    with pytest.raises(ValueError, match="plan"):
        build_step("mintime+lqr", SYSTEM, StepOptions(period=0.02), plan=spec.plan)
    assert math.isclose(spec.plan.duration, spec.plan.n * P)


@pytest.mark.parametrize("name", ["ruckig-zv+mpc", "mintime+mpc"])
def test_generated_winner_in_the_loop_matches_the_scoreboards_candidate(name):
    """Two independent paths to the same controller: the scoreboard's ``name`` (Python
    objects in the hardware-like loop) and the generated step (one CasADi Function, its own
    estimator and command integration) with the same 1 mm tray noise: same task time to within
    one control period, both at the target."""
    from traydesign.scoreboard import settle_time
    from traydesign.codegen.binding import StepController
    from traydesign.codegen.step import default_options

    task = Task(1.0)
    tgt = task.target_world

    def task_time(res):
        err = np.linalg.norm(res.r[:, :2] - tgt[:2], axis=1)
        return settle_time(res.t, res.relative_tray_speed(), err)

    cand, _ = build_solving_plan(Candidate.parse(name), task, ControllerModel(SYSTEM))
    outer, _ = wrap_loop(cand, Loop.HARDWARE, task, seed=0)
    ref = simulate(SYSTEM, outer, duration=5.0, target_world=tgt)
    spec = build_step(name, SYSTEM, default_options(name, SYSTEM), distance=1.0)
    rng = np.random.default_rng(1)

    def noisy(t, obs):
        return np.asarray(obs.r_tray_world) + rng.normal(0.0, 1e-3, 3), np.asarray(obs.r_pivot_world)

    gen = simulate(SYSTEM, StepController(PythonStep(spec), target_world=tgt, measure=noisy), duration=5.0,
                   target_world=tgt)
    t_ref, t_gen = task_time(ref), task_time(gen)
    assert t_ref is not None and t_gen is not None and abs(t_ref - t_gen) <= P + 1e-9
    assert ref.pivot_error_final < 0.01 and gen.pivot_error_final < 0.01 and gen.s_min > 0
