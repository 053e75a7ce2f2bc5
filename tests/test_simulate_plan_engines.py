"""``simulate --plan``: the replay on either engine, and the options a plan has no use for refused."""

from __future__ import annotations

import json

import pytest

from traydesign.planner import PlanRequest, TrayKind, plan
from traydesign.cli import main
from traydesign.params import preset

PAPER = preset("paper")


@pytest.fixture(scope="module")
def plans(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plans")
    out = {}
    for tray in ("hanging", "static"):
        path = folder / f"{tray}.json"
        plan(PlanRequest(preset("paper", tray=tray), 0.2, TrayKind(tray), a_max=0.5, n=10, accept=False)).save(path)
        out[tray] = str(path)
    return out


def _json(capsys, argv) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def _one_line_error(capsys, argv) -> str:
    assert main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and not captured.out
    return err[0]


def test_the_plan_replays_on_mujoco_as_on_the_rigid_model(capsys, plans):
    argv = ["simulate", "--plan", plans["hanging"], "--json", "--duration", "4"]
    rigid = _json(capsys, argv)
    mj = _json(capsys, argv + ["--engine", "mujoco"])
    assert rigid["engine"] == "traydesign" and mj["engine"] == "mujoco"
    assert mj["steps"] == rigid["steps"] == 400 and mj["plan_T_s"] == rigid["plan_T_s"]
    # the same pivot motion (the plan's input): the same pendulum swings the same way in both engines
    assert mj["swing_deg_max"] == pytest.approx(rigid["swing_deg_max"], abs=0.05)
    # the pivot follows the same input on both: the same end point, at the planned distance
    assert mj["pivot_error_final"] == pytest.approx(rigid["pivot_error_final"], abs=1e-9)
    assert rigid["pivot_error_final"] < 1e-4
    # a plan with a positive margin: the object stays put on MuJoCo's contacts (far below a millimetre)
    assert rigid["s_min"] > 0 and mj["object_slip_max_m"] < 1e-5
    assert mj["rest_speed_after_arrival"] == pytest.approx(rigid["rest_speed_after_arrival"], abs=2e-3)


def test_an_offset_object_replays_from_its_hanging_equilibrium_on_mujoco(capsys, plans):
    # the offset object tilts the tray at rest; the MuJoCo replay settles there (no swing of its own):
    # after the move both engines leave the tray equally still
    argv = ["simulate", "--plan", plans["hanging"], "--json", "--duration", "4", "--offset-x", "0.03"]
    rigid, mj = _json(capsys, argv), _json(capsys, argv + ["--engine", "mujoco"])
    assert mj["engine"] == "mujoco" and mj["offset_m"] == [0.03, 0.0]
    assert mj["rest_speed_after_arrival"] == pytest.approx(rigid["rest_speed_after_arrival"], rel=0.25, abs=5e-4)


def test_the_tray_option_is_honoured_on_a_plan(capsys, plans):
    assert _json(capsys, ["simulate", "--plan", plans["static"], "--json"])["mode"] == "static"
    out = _json(capsys, ["simulate", "--plan", plans["static"], "--tray", "hanging", "--json", "--duration", "3"])
    assert out["mode"] == "hanging" and out["swing_deg_max"] > 0.5


@pytest.mark.parametrize("extra, option", [
    (["--conventions", "exact"], "conventions"), (["--conventions", "paper-code"], "conventions"),
    (["--pump"], "pump"), (["--point-mass"], "point-mass"), (["--accel", "1"], "accel"),
    (["--sample", "1"], "sample"), (["--candidate", "lqr"], "candidate"),
    (["--engine", "mujoco", "--solver", "cvxpy"], "solver"),
    (["--engine", "mujoco", "--stop-on-violation"], "stop-on-violation"),
])
def test_options_that_do_not_apply_to_a_plan_are_refused(capsys, tmp_path, plans, extra, option):
    save = tmp_path / "run.npz"
    err = _one_line_error(capsys, ["simulate", "--plan", plans["hanging"], "--save", str(save), *extra])
    assert err.startswith(f"traydesign simulate: error: {option}:")
    assert not save.exists()


@pytest.mark.parametrize("name", ["bogus", "paper-code+bogus", "exact+exact", "closed-phases+closed-phases"])
def test_conventions_are_checked_when_the_command_line_is_read(capsys, plans, name):
    for argv in (["simulate", "--conventions", name], ["simulate", "--plan", plans["hanging"], "--conventions", name]):
        err = _one_line_error(capsys, argv)
        assert "conventions" in err and "choose from" in err


def test_valid_conventions_still_reach_the_experiment(capsys):
    out = _json(capsys, ["simulate", "--tray", "static", "--duration", "2", "--conventions", "closed-phases+strict-switch",
                         "--json"])
    assert out["conventions"] == "closed-phases+strict-switch"
