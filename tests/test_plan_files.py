"""Plan files as input: read as bounded regular UTF-8 files, checked for type, limits and sense."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clirun import one_line_error
from fifo import fed_fifo
from traydesign.params import preset
from traydesign.planner import PlanRequest, TrayKind, load_plan, pivot_end, plan
from traydesign.planner.files import MAX_PLAN_BYTES

STATIC = preset("paper", tray="static")


@pytest.fixture(scope="module")
def plan_data(tmp_path_factory):
    path = tmp_path_factory.mktemp("plan") / "good.json"
    plan(PlanRequest(STATIC, 0.2, TrayKind.STATIC, a_max=0.5, n=10, accept=False)).save(path)
    return json.loads(path.read_text())


def _write(tmp_path, data, name="bad.json"):
    path = tmp_path / name
    path.write_text(json.dumps(data))
    return path


def test_a_saved_plan_round_trips_and_ends_at_rest(tmp_path, plan_data):
    saved = load_plan(_write(tmp_path, plan_data, "good.json"))
    assert saved.tray is TrayKind.STATIC and plan_data["tray"] == "static"  # the enum in, the name in the file
    p_end, v_end = pivot_end(saved.accel, saved.interval)
    assert abs(v_end) < 1e-9 and p_end == pytest.approx(0.2, abs=1e-8)
    # the integration is exact for a piecewise-constant input: bang-bang at a over 2 t_half
    a, h = 0.5, 0.1
    p, v = pivot_end(np.array([a] * 5 + [-a] * 5), h)
    assert v == pytest.approx(0.0, abs=1e-15) and p == pytest.approx(a * (5 * h) ** 2, rel=1e-12)


@pytest.mark.parametrize("key, val", [("interval_s", "0.03"), ("interval_s", True), ("distance_m", "0.2"),
                                      ("accel_mps2", "1,2"), ("direction", [True, 0.0]), ("tray", ["static"]),
                                      ("system_params", [])])
def test_fields_have_their_json_type(tmp_path, plan_data, key, val):
    path = _write(tmp_path, {**plan_data, key: val})
    with pytest.raises(ValueError, match=f"plan: {path}: {key}"):
        load_plan(path)


def test_accelerations_as_strings_are_refused(tmp_path, plan_data):
    path = _write(tmp_path, {**plan_data, "accel_mps2": [str(a) for a in plan_data["accel_mps2"]]})
    with pytest.raises(ValueError, match=r"accel_mps2\[0\] must be a finite number"):
        load_plan(path)


def test_the_input_must_be_a_rest_to_rest_move_over_distance(tmp_path, plan_data):
    accel = np.array(plan_data["accel_mps2"])
    moving = accel.copy()
    moving[0] += 0.5  # the pivot keeps 0.5 * interval m/s at the end
    with pytest.raises(ValueError, match="does not return the pivot to rest"):
        load_plan(_write(tmp_path, {**plan_data, "accel_mps2": moving.tolist()}))
    with pytest.raises(ValueError, match="moves the pivot .* not distance_m"):  # 1 % longer: 2 mm
        load_plan(_write(tmp_path, {**plan_data, "accel_mps2": (1.01 * accel).tolist()}))
    with pytest.raises(ValueError, match="not distance_m"):
        load_plan(_write(tmp_path, {**plan_data, "distance_m": 0.25}))
    # a 15 s interval (the same input 150x longer in time) is beyond the planner's control periods
    with pytest.raises(ValueError, match=r"interval_s must be in \(0, 1\] s"):
        load_plan(_write(tmp_path, {**plan_data, "interval_s": 15}))


def test_a_binary_plan_file_is_named(tmp_path, capsys):
    path = tmp_path / "binary.json"
    path.write_bytes(b'{"format": "\xff\xfe\x00traydesign-plan"}')
    with pytest.raises(ValueError, match=f"plan: '{path}' is not UTF-8"):
        load_plan(path)
    assert str(path) in one_line_error(["simulate", "--plan", str(path)])


def test_a_large_or_deeply_nested_plan_file_is_refused_unparsed(tmp_path, capsys):
    big = tmp_path / "big.json"
    big.write_text(" " * (MAX_PLAN_BYTES + 1) + "{}")
    with pytest.raises(ValueError, match="plan: .* above the limit"):
        load_plan(big)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 200_000 + "]" * 200_000)
    with pytest.raises(ValueError, match="nested too deeply"):
        load_plan(deep)
    assert "above the limit" in one_line_error(["simulate", "--plan", str(big)])
    huge = tmp_path / "huge.json"
    huge.write_text("1" * 5000)  # beyond Python's integer digit limit
    with pytest.raises(ValueError, match=f"plan: {huge}: malformed JSON: .*4300 digits"):
        load_plan(huge)


def test_a_fifo_is_not_read(tmp_path, capsys):
    with fed_fifo(tmp_path / "plan.fifo") as fifo:
        with pytest.raises(ValueError, match="plan: .* not a regular file"):
            load_plan(fifo)
        assert "not a regular file" in one_line_error(["simulate", "--plan", str(fifo)])
