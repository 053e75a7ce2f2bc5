"""Code generation of a planned controller (minimum-time move, then the law): the plan is
played exactly, the law takes over as the scoreboard's schedule does, C equals Python."""

import contextlib
import io
import json

import numpy as np
import pytest

from traydesign.cli import main
from traydesign.codegen import verify
from traydesign.codegen.binding import PythonStep
from traydesign.codegen.step import (PLAN_MIN_DISTANCE, STATUS_BAD_MEASUREMENT, STATUS_PLAN, StepOptions,
                                     build_step)
from traydesign.controllers.candidates import ControllerModel, Task, build, wrap_loop
from traydesign.params import preset
from traydesign.sim import simulate

SYSTEM = preset("paper")


@pytest.fixture(scope="module")
def generated(codegen_cli):
    return codegen_cli("mintime+lqr", 500)


@pytest.fixture(scope="module")
def spec():
    return build_step("mintime+lqr", SYSTEM, StepOptions(), distance=1.0)


def test_cli_generates_and_verifies_the_planned_step(generated):
    folder, res = generated
    assert res["verified"] and res["verified_max_abs_err"] == 0.0
    assert res["plan"]["distance_m"] == 1.0 and res["plan"]["n_periods"] == 55
    # the recorded log covers the plan (with a dropout in it) and the law
    counts = res["log"]["status_counts"]
    assert sum(v for k, v in counts.items() if int(k) & STATUS_PLAN) == 55  # every period of the plan
    assert any(int(k) & STATUS_PLAN and int(k) & STATUS_BAD_MEASUREMENT for k in counts)
    man = json.loads((folder / "controller.json").read_text())
    assert man["status_codes"]["PLAN"] == STATUS_PLAN and len(man["plan"]["velocity_mps"]) == 55
    assert {"plan_tick", "plan_dir"} <= set(man["state"]["layout"])
    header = (folder / "traydesign_ctrl.h").read_text()
    assert "#define TRAYDESIGN_CTRL_PLAN_PERIODS 55" in header and "PLANNED MOVE" in header
    assert (folder / "input_log.csv").read_text().startswith("# target 1.0,0.0\n")


def test_the_step_plays_the_scoreboards_plan_exactly(spec):
    """Same pivot path as the Python candidate (feedforward at 25 Hz) until arrival, then the
    law; the task ends at rest at the target."""
    task = Task(1.0)
    cand, info = build("mintime", task, ControllerModel(SYSTEM))
    outer, _ = wrap_loop(cand, "ideal", task)
    ref = simulate(SYSTEM, outer, duration=info["t_arrival"] + 0.5, target_world=task.target_world)
    res, ctrl = verify.planned_closed_loop(SYSTEM, PythonStep(spec), 1.0, duration=8.0)
    n = int(round(info["t_arrival"] / 0.01))
    assert np.max(np.abs(res.r[:n + 1] - ref.r[:n + 1])) < 1e-9
    status = np.array([e["status"] for e in ctrl.log])
    assert np.all(status[:spec.plan.n] & STATUS_PLAN) and not np.any(status[spec.plan.n:] & STATUS_PLAN)
    assert res.pivot_error_final < 1e-3 and res.tray_speed_final < 0.01 and res.s_min > 0


def test_plan_continues_through_a_dropout_and_the_integral_waits(spec):
    res, ctrl = verify.planned_closed_loop(SYSTEM, PythonStep(spec), 1.0, duration=3.0, plan_dropout=(0.4, 0.6))
    vx = np.array([e["v_world"][0] for e in ctrl.log])
    n = spec.plan.n
    assert np.allclose(vx[:n], spec.plan.velocity, atol=1e-12)
    st = np.array([e["status"] for e in ctrl.log])
    assert np.sum(((st & STATUS_PLAN) > 0) & ((st & STATUS_BAD_MEASUREMENT) > 0)) == 5
    gamma = spec.field(ctrl.state, "gamma")
    assert np.all(np.abs(gamma) < 0.05)  # started at arrival, not clamped by the 1 m of the move


def test_no_move_skips_the_plan_and_equals_the_law():
    """With the target where the pivot starts, the planned step is the plain law's step."""
    plain = PythonStep(build_step("lqr", SYSTEM, StepOptions()))
    planned_spec = build_step("mintime+lqr", SYSTEM, StepOptions(), distance=1.0)
    planned = PythonStep(planned_spec)
    _, ctrl = verify.nominal_closed_loop(SYSTEM, plain, duration=9.0)
    log = verify.log_array(ctrl)
    start = log[0, 4:6] + 0.5 * PLAN_MIN_DISTANCE * np.array([1.0, 0.0])
    a = verify.replay(plain, log, start)
    b = verify.replay(planned, log, start)
    for x, y in zip(a[:3], b[:3]):
        assert np.array_equal(x, y)
    assert int(planned_spec.field(b[3][-1], "plan_tick")[0]) == planned_spec.plan.n


def test_distance_is_only_for_planned_controllers(capsys):
    with contextlib.redirect_stdout(io.StringIO()):
        rc = main(["codegen", "--controller", "lqr", "--distance", "2", "--out", "/nonexistent/x"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "distance" in err
    with pytest.raises(ValueError, match="distance"):
        build_step("mintime+lqr", SYSTEM, StepOptions(), distance=-1.0)
