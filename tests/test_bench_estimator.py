"""The bench's estimator section: the tray estimators on the same recorded hardware-loop runs and noise."""

import math

import pytest

from traydesign.bench import (ESTIMATOR_CASES, ESTIMATOR_LATENCY, SECTIONS, BenchConfig, EstimatorCase,
                              bench_estimator, format_text)

FIXED = ("rule", "holt_previous", "holt_rule_best")
METRICS = ("velocity_rms_mm_s", "lag_ms", "gain")
#: a 10 deg swing measured late: its estimates are the free10 ones shifted by the latency (the
#: noise is small against the swing, so the phase difference is the delay alone)
FREE10_LATE = EstimatorCase("free10late", 10.0, late=True)


@pytest.fixture(scope="module")
def res():
    return bench_estimator(BenchConfig(), seeds=1, duration=6.0, cases=ESTIMATOR_CASES + (FREE10_LATE,))


def test_every_case_reports_every_estimator(res):
    for key in ("estimator_rule_choice", "estimator_rule_late", "estimator_holt_rule_best"):
        assert isinstance(res[key], str) and res[key]
    assert res["estimator_rule_choice"].startswith("kalman(")
    assert "latency 2" in res["estimator_rule_late"]
    for case in ESTIMATOR_CASES:
        pre = f"estimator_{case.name}_"
        for name in FIXED + (("rule_late",) if case.late else ()):
            for m in METRICS:
                assert math.isfinite(res[pre + name + "_" + m]), pre + name + "_" + m
        assert res[pre + "ratio_holt_over_rule_velocity_rms"] == pytest.approx(
            res[pre + "holt_previous_velocity_rms_mm_s"] / res[pre + "rule_velocity_rms_mm_s"])
        if case.move:
            for name in FIXED:
                assert res[pre + name + "_unsettled_runs"] == 0
                assert 0 < res[pre + name + "_settle_s"] < 6.0
    assert "estimator_free03_rule_late_velocity_rms_mm_s" not in res


def test_the_rule_beats_the_previous_holt_on_a_large_swing(res):
    pre = "estimator_free10_"
    assert res[pre + "rule_velocity_rms_mm_s"] < res[pre + "holt_previous_velocity_rms_mm_s"]
    assert abs(res[pre + "rule_lag_ms"]) < abs(res[pre + "holt_previous_lag_ms"])
    # the previous holt's lag is a sizeable part of the 1.1 s swing period; the filter's is a few ms
    assert res[pre + "holt_previous_lag_ms"] > 50 and abs(res[pre + "rule_lag_ms"]) < 20


def test_swing_frequency_is_read_from_the_true_motion(res):
    """The model's frequency on the modelled rope, ``1 / sqrt(1.2)`` of it on the longer one."""
    w0 = res["estimator_free03_swing_frequency_rad_s"]
    assert res["estimator_free10_swing_frequency_rad_s"] == pytest.approx(w0, rel=5e-3)
    assert res["estimator_free03long_swing_frequency_rad_s"] == pytest.approx(w0 / math.sqrt(1.2), rel=2e-2)


def test_a_late_measurement_adds_its_delay_to_every_fixed_estimator_and_the_late_filter_removes_it(res):
    delay_ms = 1e3 * ESTIMATOR_LATENCY * 0.04
    for name in FIXED:
        lag = res[f"estimator_free10late_{name}_lag_ms"] - res[f"estimator_free10_{name}_lag_ms"]
        assert lag == pytest.approx(delay_ms, abs=3.0), name
    late = res["estimator_free10late_rule_late_lag_ms"]
    assert abs(late) < 20 and abs(late) < res["estimator_free10late_rule_lag_ms"] - 40
    assert (res["estimator_free03late2_rule_late_velocity_rms_mm_s"]
            < res["estimator_free03late2_rule_velocity_rms_mm_s"])


def test_format_text_prints_a_line_per_case(res):
    text = format_text({**res, "sections": ["estimator"], "bench_wall_s": 1.0})
    lines = text.splitlines()
    assert lines[0].startswith("tray estimators")
    for case in ESTIMATOR_CASES:
        (line,) = [ln for ln in lines if ln.split()[0] == case.name]
        assert "holt_previous / rule" in line
        assert ("settled after" in line) == bool(case.move)
    assert "other sections" not in text


def test_the_section_follows_fastest_and_bad_arguments_are_value_errors():
    names = [n for n, _ in SECTIONS]
    assert names.index("estimator") == names.index("fastest") + 1
    with pytest.raises(ValueError, match="seeds"):
        bench_estimator(BenchConfig(), seeds=0)
    with pytest.raises(ValueError, match="duration"):
        bench_estimator(BenchConfig(), duration=1.0)
    with pytest.raises(ValueError, match="duration"):
        bench_estimator(BenchConfig(), duration=math.nan)
