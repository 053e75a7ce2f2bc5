"""Robustness study: executors give the same summary bit for bit, failures name the sample,
the statistics against known values, the analytic static-tray cases, re-running one sample."""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from traydesign.studies import robustness as R
from traydesign import parallel, study, uncertainty as unc
from traydesign.cli import main
from traydesign.controllers.base import Observation
from traydesign.controllers.measurement import Delayed

N = 20
DURATION = 3.0  # s: the move (2.2 s) and some of the LQR; enough to compare executors
CLI = ["study", "robustness", "--quick", "--samples", str(N), "--candidates", "lqr", "--duration", str(DURATION),
       "--no-progress"]


def _body(summary: dict) -> dict:
    """Everything but the executor's name (which says where it ran)."""
    return {k: v for k, v in summary.items() if k != "executor"}


@pytest.fixture(scope="module")
def reference_dir(tmp_path_factory):
    """The 20-sample study on one local process, through the CLI."""
    out = tmp_path_factory.mktemp("rob") / "jobs1"
    assert main(CLI + ["--jobs", "1", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def reference(reference_dir):
    return json.loads((reference_dir / "summary.json").read_text())


def test_report_section_draws_its_figures(reference_dir, reference):
    from traydesign.report.document import Doc
    from traydesign.report.cache import CachedResult

    with np.load(reference_dir / "series.npz") as z:
        series = {k: z[k] for k in z.files}
    doc = Doc()
    from traydesign.report.robustness import section

    section(doc, [CachedResult("robustness", reference, series, {}, {}, reference_dir)])
    assert [f.stem for f in doc.figures] == ["robustness_rates", "robustness_task_times", "robustness_sensitivity"]
    assert doc.warnings == []
    assert all(f.png.startswith(b"\x89PNG") for f in doc.figures)


def test_summary_fields(reference):
    s = reference
    assert s["samples"] == N and s["seed"] == 0 and s["executor"] == "local" and s["candidates"] == ["lqr"]
    assert s["uncertainty"] == unc.default().as_dict()
    r = s["results"]["lqr"]
    for key in ("p_slide", "p_unsettled"):
        lo, hi = r[key + "_ci95"]
        assert 0 <= lo <= r[key] <= hi <= 1
    assert set(r["task_time_s"]) == set(r["final_error_m"]) == {"p50", "p95", "max"}
    assert r["final_error_m"]["p50"] <= r["final_error_m"]["p95"] <= r["final_error_m"]["max"]
    worst = r["worst_samples"]
    assert [w["s_min"] for w in worst] == sorted(w["s_min"] for w in worst)
    assert all(set(w) == {"index", "seed", "params", "s_min", "task_time_s"} for w in worst)
    assert set(s["sensitivity"]["lqr"]) == set(R.SENSITIVITY_PARAMS)
    assert all(v is None or -1 <= v <= 1 for v in s["sensitivity"]["lqr"].values())


def test_local_two_jobs_identical(reference, tmp_path):
    assert main(CLI + ["--jobs", "2", "--out", str(tmp_path)]) == 0
    assert json.loads((tmp_path / "summary.json").read_text()) == reference


def test_dask_localcluster_identical(reference):
    cfg = R.config(True, samples=N, candidates=["lqr"], duration=DURATION)
    with parallel.executor("dask", jobs=2, processes=False) as ex:
        assert len(ex.client.scheduler_info()["workers"]) == 2
        out, _ = study.run_study("robustness", None, quick=True, progress=False, config=cfg)
    assert out.summary["executor"] == "dask"
    assert _body(json.loads(json.dumps(out.summary))) == _body(reference)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(procs) -> None:
    # the worker first, then the scheduler (a worker whose scheduler went first waits to reconnect)
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=5)  # a graceful stop, else killed
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=30)


@pytest.fixture
def dask_cluster(tmp_path):
    """A scheduler and one worker started with Dask's command-line tools on 127.0.0.1; both are
    stopped afterwards whatever happens."""
    dask_cli = str(Path(sys.executable).parent / "dask")
    addr = f"tcp://127.0.0.1:{_free_port()}"
    port = addr.rsplit(":", 1)[1]
    logs = [open(tmp_path / f"{n}.log", "w") for n in ("scheduler", "worker")]
    procs = []
    try:
        # if pytest itself is killed (no finally), the idle scheduler exits after 5 min, then its worker
        procs.append(subprocess.Popen([dask_cli, "scheduler", "--host", "127.0.0.1", "--port", port,
                                       "--no-dashboard", "--idle-timeout", "300s"],
                                      stdout=logs[0], stderr=subprocess.STDOUT))
        procs.append(subprocess.Popen([dask_cli, "worker", addr, "--host", "127.0.0.1", "--nthreads", "1",
                                       "--no-nanny", "--no-dashboard", "--death-timeout", "60"],
                                      stdout=logs[1], stderr=subprocess.STDOUT))
        from dask.distributed import Client

        with Client(addr, timeout=60) as c:
            c.wait_for_workers(1, timeout=120)
        yield addr
    finally:
        _stop(procs)
        for f in logs:
            f.close()


def test_dask_cli_cluster_identical(reference, dask_cluster, tmp_path):
    assert main(CLI + ["--executor", "dask", "--scheduler", dask_cluster, "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["executor"] == "dask" and _body(s) == _body(reference)


def test_raising_sample_is_named_and_nothing_written(monkeypatch, tmp_path, capsys):
    real = R.config
    # the study's failure hook rides in the config, so it reaches the workers under any start method
    monkeypatch.setattr(R, "config", lambda *a, **k: {**real(*a, **k), "raise_in_samples": [3]})
    code = main(CLI + ["--samples", "6", "--jobs", "2", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 1
    assert len(err.strip().splitlines()) == 1
    assert "sample 3," in err and f"seed {R.sample_seed(0, 3)}" in err and "mu:" in err
    assert "raises as configured" in err
    assert not (tmp_path / "out").exists()
    # the same through Dask's workers
    cfg = R.config(True, samples=6, candidates=["lqr"], duration=DURATION)  # patched: with the hook
    with parallel.executor("dask", jobs=2, processes=False):
        with pytest.raises(parallel.TaskFailed, match=rf"sample 3, seed {R.sample_seed(0, 3)}, params .*mu: "):
            study.run_study("robustness", tmp_path / "dask", progress=False, config=cfg)
    assert not (tmp_path / "dask").exists()


def _boom(x):
    if x == 3:
        raise ValueError("three")
    return x * x


def test_pmap_orders_and_names_failures_on_both_executors():
    assert parallel.pmap(_boom, [0, 1, 2], jobs=2) == [0, 1, 4]
    with parallel.executor("dask", jobs=2, processes=False):
        assert parallel.current_executor() == "dask"
        assert parallel.pmap(_boom, range(3), desc="sq") == [0, 1, 4]
        with pytest.raises(parallel.TaskFailed, match=r"sq task 3 failed \(item 3\): ValueError: three"):
            parallel.pmap(_boom, range(6), desc="sq", describe=lambda t: f"item {t}")
    assert parallel.current_executor() == "local"
    with pytest.raises(parallel.TaskFailed, match="task 3"):
        parallel.pmap(_boom, range(5), jobs=2)


def _blas_threads(_):
    from threadpoolctl import threadpool_info

    return max((p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"), default=1)


def test_local_workers_run_blas_on_one_thread():
    """Workers of a map share the cores with each other: their BLAS must not add threads."""
    assert parallel.pmap(_blas_threads, range(2), jobs=2) == [1, 1]


def test_dask_reruns_the_task_of_a_worker_that_died(tmp_path):
    from _worker_tasks import die_once

    marker = str(tmp_path / "died")
    with parallel.executor("dask", jobs=1):  # a real worker process, restarted by its nanny
        assert parallel.pmap(die_once, [(marker, x) for x in range(4)]) == [0, 10, 20, 30]
    assert os.path.exists(marker)


def test_executor_options_are_checked():
    for kwargs, msg in (({"kind": "spark"}, "executor"), ({"kind": "local", "scheduler": "tcp://h:1"}, "scheduler"),
                        ({"kind": "dask", "scheduler": "h:1"}, "scheduler"), ({"kind": "dask", "jobs": 0}, "jobs")):
        with pytest.raises(ValueError, match=msg):
            parallel.check_executor(**kwargs)


# --------------------------------------------------------------------------- statistics
def test_wilson_interval_known_values():
    # Newcombe (1998), Table I, method 3 (Wilson score, no continuity correction)
    for k, n, lo, hi in ((81, 263, 0.2553, 0.3662), (15, 148, 0.0624, 0.1605), (0, 20, 0.0, 0.1611),
                         (1, 29, 0.0061, 0.1718)):
        got = R.wilson_interval(k, n)
        assert got == pytest.approx((lo, hi), abs=6e-5)
    from scipy.stats import binomtest

    for k, n in ((0, 7), (3, 20), (20, 20), (517, 1000)):
        ci = binomtest(k, n).proportion_ci(method="wilson")
        assert R.wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert R.wilson_interval(0, 100)[0] == 0.0 and R.wilson_interval(100, 100)[1] == 1.0
    with pytest.raises(ValueError):
        R.wilson_interval(3, 2)


def test_percentiles_and_spearman():
    p = R.percentiles(np.array([3.0, 1.0, 2.0, math.inf]))
    assert p == {"p50": 2.0, "p95": None, "max": None}
    x = np.arange(10.0)
    assert R.spearman(x, x**3) == pytest.approx(1.0) and R.spearman(x, -x) == pytest.approx(-1.0)
    assert R.spearman(np.ones(10), x) is None
    # a run without a contact solve (s_min -inf) is the worst margin: it keeps its rank
    y = x.copy()
    y[9] = -math.inf
    assert R.spearman(x, y) == pytest.approx(1 - 6 * 90 / (10 * 99))  # rank 10 -> 1, others up by one
    y[0] = math.nan
    assert R.spearman(x, y) == pytest.approx(R.spearman(x[1:], y[1:]))


N_STATIC = 8


@pytest.fixture(scope="module")
def static_runs() -> dict[float, dict]:
    """mu -> summary of the ruckig move on a rigidly held tray (every sample settles)."""
    out = {}
    for mu in (0.5, 0.05):
        cfg = R.config(True, samples=N_STATIC, candidates=["ruckig"], duration=3.0,
                       uncertainty={"mu": {"dist": "fixed", "value": mu}})
        cfg["mode"] = "static"
        out[mu] = study.run_study("robustness", None, jobs=2, progress=False, config=cfg)[0].summary
    return out


def test_p_slide_analytic_static_tray(static_runs):
    """Rigidly held tray: the object slides iff the base's acceleration exceeds mu g.  The ruckig
    move accelerates at 1 m/s^2, clamped by the base's sampled limit a_max in [0.8, 1.2]: its peak
    lies in [0.8, 1] m/s^2."""
    r = static_runs[0.5]["results"]["ruckig"]
    assert r["p_slide"] == 0.0 and r["p_slide_ci95"][0] == 0.0        # mu g = 4.9 > 1.2
    assert all(w["s_min"] > 0 for w in r["worst_samples"])
    r = static_runs[0.05]["results"]["ruckig"]
    assert r["p_slide"] == 1.0 and r["p_slide_ci95"][1] == 1.0       # mu g = 0.49 < 0.8
    assert all(w["s_min"] < 0 for w in r["worst_samples"])


def test_common_random_numbers(monkeypatch):
    """Every candidate runs sample i with the same seed (measurement noise) and parameters, and
    every sample gets the same solved plans as an argument (one minimum-time plan, for the
    nominal belief, shared by the two ``mintime`` candidates)."""
    from traydesign.controllers.shaping import GridMove
    from traydesign.scoreboard import MinTimeRequest

    seen, plans_seen = [], []

    def record(cfg, cand, sseed, values, plans):
        seen.append((cand, sseed, values))
        plans_seen.append(plans)
        return {"s_min": 0.1, "slid": False, "unsettled": False, "passes": True, "task_time": 3.0,
                "final_pivot_error": 0.001}

    monkeypatch.setattr(R, "run_candidate", record)
    cands = ["lqr", "mintime", "ruckig", "mintime+mpc"]
    cfg = R.config(True, samples=4, candidates=cands)
    R.run(cfg, jobs=1, progress=False)
    assert [c for c, _, _ in seen] == cands * 4
    for i in range(4):
        assert all((s, v) == R.sample(cfg, i) for _, s, v in seen[4 * i:4 * i + 4])
    assert len({s for _, s, _ in seen}) == 4  # and the samples differ
    (request, plan), = plans_seen[0].items()
    assert isinstance(request, MinTimeRequest) and isinstance(plan, GridMove) and request.distance == 1.0
    assert all(p is plans_seen[0] for p in plans_seen)


def test_rerun_one_sample_reproduces(reference, static_runs, tmp_path, capsys):
    # the hanging runs are too short to settle; the static ones settle: a task time to reproduce
    for summary, cand in ((reference, "lqr"), (static_runs[0.5], "ruckig")):
        worst = summary["results"][cand]["worst_samples"][0]
        again = R.rerun(summary, worst["index"])
        assert again["seed"] == worst["seed"] and again["params"] == worst["params"]
        assert again["results"][cand]["s_min"] == worst["s_min"]
        assert again["results"][cand]["task_time"] == worst["task_time_s"]
    assert worst["task_time_s"] is not None
    path = tmp_path / "summary.json"
    path.write_text(json.dumps(static_runs[0.5]))  # through JSON, as the CLI reads it
    assert main(["simulate", "--from-sample", str(path), "--sample", str(worst["index"]), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)["results"]["ruckig"]
    assert (out["s_min"], out["task_time"]) == (worst["s_min"], worst["task_time_s"])
    assert main(["simulate", "--from-sample", str(path), "--sample", "99"]) == 2


# --------------------------------------------------------------------------- uncertainty model
@pytest.mark.parametrize("text, field", [
    ("colour = 3", "colour"),
    ("[noise_sigma]\ndist = 'normal'\nmean = 0.001\nsigma = -1\nlow = 0\n", "noise_sigma.sigma"),
    ("[com_offset]\ndist = 'disk'\nradius = 0.17\n", "com_offset"),
    ("[mu]\ndist = 'uniform'\nlow = 0.3\nhigh = 0.2\n", "mu"),
    ("[object_mass]\ndist = 'normal'\nmean = 0.5\nsigma = 0.1\n", "object_mass"),
    ("[latency_periods]\ndist = 'integers'\nlow = 0\nhigh = 1.5\n", "latency_periods.high"),
    ("[mu]\ndist = 'uniform'\nlow = 0.3\n", "mu"),
    ("[mu]\ndist = 'uniform'\nlow = 0.3\nhigh = 0.4\nmode = 1\n", "mu"),
    ("preset = 'moon'", "uncertainty: preset"),
])
def test_bad_uncertainty_is_one_line_exit_2(tmp_path, capsys, text, field):
    f = tmp_path / "u.toml"
    f.write_text(text)
    assert main(["study", "robustness", "--uncertainty", str(f), "--samples", "2"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and field in err


def test_cli_limits(capsys):
    assert main(["study", "robustness", "--samples", str(R.MAX_SAMPLES + 1)]) == 2
    assert main(["study", "robustness", "--candidates", "lqr,teapot", "--samples", "2"]) == 2
    assert main(["study", "pump-failure", "--samples", "3"]) == 2
    assert main(["study", "robustness", "--scheduler", "tcp://127.0.0.1:1", "--samples", "2"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and "samples" in err[0] and "teapot" in err[1] and "scheduler" in err[3]


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_samples_stay_in_their_supports(seed):
    m = unc.default()
    v = m.sample(seed)
    assert v == m.sample(seed)  # a pure function of the seed
    d = m.as_dict()
    assert math.hypot(v["com_offset_x"], v["com_offset_y"]) <= d["com_offset"]["radius"]
    for name in unc.FIELDS:
        if name != "com_offset":
            lo, hi = unc.support(d[name])
            assert lo <= v[name] <= hi
    assert isinstance(v["latency_periods"], int)
    # changing one field leaves the others' draws alone
    other = unc.parse({"mu": {"dist": "fixed", "value": 0.3}}).sample(seed)
    assert other["mu"] == 0.3 and {k: x for k, x in other.items() if k != "mu"} == \
        {k: x for k, x in v.items() if k != "mu"}


def test_truncated_normal_stays_inside():
    m = unc.parse({"object_mass": {"dist": "normal", "mean": 0.5, "sigma": 0.3, "low": 0.45, "high": 0.55}})
    xs = [m.sample(s)["object_mass"] for s in range(200)]
    assert min(xs) >= 0.45 and max(xs) <= 0.55 and np.std(xs) > 0.02
    # a window 100 sigma out in either tail: draws inside it, next to its inner edge
    for low, high in ((0.6, 0.7), (0.3, 0.4)):
        m = unc.parse({"object_mass": {"dist": "normal", "mean": 0.5, "sigma": 0.001, "low": low, "high": high}})
        xs = [m.sample(s)["object_mass"] for s in range(20)]
        assert all(low <= x <= high for x in xs) and min(abs(x - 0.5) for x in xs) < 0.1 + 1e-4


def test_delayed_measurement():
    seen = []

    class Probe:
        def reset(self):
            pass

        def __call__(self, t, obs):
            seen.append(float(obs.r_tray_world[0]))
            return np.zeros(3)

    d = Delayed(Probe(), 2)
    for k in range(5):
        z = np.zeros(3)
        d(0.04 * k, Observation(0.04 * k, z, z, np.array([float(k), 0, 0]), z))
    assert seen == [0.0, 0.0, 0.0, 1.0, 2.0]
    with pytest.raises(ValueError):
        Delayed(Probe(), -1)


def test_near_rest_schedule_settles_a_sample_the_fast_weights_keep_jittering(monkeypatch):
    """Sample 7 of the default study (1.8 mm noise, two periods late): with the fast weights alone the
    settled tray is kept over the 1 cm/s settle speed by the noise fed back; with the near-rest
    schedule (what the study runs) it settles."""
    cfg = R.config(candidates=["ruckig-zv+mpc"])
    seed, values = R.sample(cfg, 7)
    assert values["noise_sigma"] == pytest.approx(1.79e-3, abs=1e-5) and values["latency_periods"] == 2
    scheduled = R.run_candidate(cfg, "ruckig-zv+mpc", seed, values, {})
    monkeypatch.setattr(R, "loop_mpc_options", lambda *args: {})
    fast_only = R.run_candidate(cfg, "ruckig-zv+mpc", seed, values, {})
    assert scheduled["passes"] and scheduled["task_time"] is not None
    assert fast_only["unsettled"] and not fast_only["passes"]
    assert fast_only["s_min"] == pytest.approx(scheduled["s_min"], rel=0.2)  # the move is the same


def test_slid_safe_rest_margin_counts_the_samples_that_held_with_more():
    """The margin at rest of the samples that slid although the object held at rest: median and
    largest, and how many samples had more (stand-in runs: which samples slide is given)."""
    rest = [0.03, -0.01, 0.002, 0.05, 0.004, 0.2]
    slid = [False, True, True, False, True, False]
    outs = [{"rest_margin": r, "runs": {"c": {"slid": s, "unsettled": False, "passes": not s, "task_time": 3.0,
                                              "final_pivot_error": 1e-3, "s_min": -0.01 if s else 0.1}}}
            for r, s in zip(rest, slid)]
    values = [dict(unc.parse(R.config()["uncertainty"]).sample(i)) for i in range(len(rest))]
    res, _ = R._summarize(outs, "c", list(range(len(rest))), values)
    assert res["slid_at_rest"] == 1 and res["slid_safe_at_rest"] == 2
    t = res["slid_safe_rest_margin"]
    assert t["max_N"] == 0.004 and t["median_N"] == pytest.approx(0.003) and t["samples_with_more"] == 3
    outs2 = [{**o, "runs": {"c": {**o["runs"]["c"], "slid": False, "passes": True}}} for o in outs]
    assert R._summarize(outs2, "c", list(range(len(rest))), values)[0]["slid_safe_rest_margin"] is None


def test_report_sentence_on_slides_where_the_object_held_at_rest():
    from traydesign.report.robustness import slides_held_at_rest

    base = json.loads((Path(__file__).parent.parent / "reports" / "data" / "robustness.design-point.json").read_text())
    res = {"a": {"slid_safe_rest_margin": {"median_N": 0.0073, "max_N": 0.0254, "samples_with_more": 289}},
           "b": {"slid_safe_rest_margin": {"median_N": 0.01, "max_N": 0.2, "samples_with_more": 0}},
           "c": {"slid_safe_rest_margin": None}, "old": {}}
    text = slides_held_at_rest([{**base, "results": res, "rest_margin_median_N": 0.0437}])
    assert "`a` under design-point: median 0.0073 N, at most 0.0254 N (none of the 289 samples with more slid)" in text
    assert "`b` under design-point" in text and "(no sample had more)" in text
    assert "`c`" not in text and "`old`" not in text and text.count("0.0437 N for the median sample") == 2
    assert slides_held_at_rest([{**base, "results": {"c": {"slid_safe_rest_margin": None}}}]) is None
