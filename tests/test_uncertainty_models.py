"""The built-in uncertainty models by name (``hardware``, ``design-point``): each loads as its
TOML says, wherever an uncertainty is accepted (the API, the study's config, the command line);
a name that is neither a built-in model nor a file is refused in one line; the design-point model
is the paper's Sec. VI friction; and the report shows the robustness study under both models."""

from __future__ import annotations

import re
import tomllib
import types

import numpy as np
import pytest

from traydesign import params, uncertainty as unc
from traydesign.report import render
from traydesign.report.cache import CachedResult, StudyCache
from traydesign.report.document import Doc
from traydesign.studies import robustness as R

from clirun import assert_one_line_error, run_cli
from test_report import INTERNAL_WORDS, _visible_text


# --------------------------------------------------------------------------- the models
@pytest.mark.parametrize("name", list(unc.MODELS))
def test_each_named_model_is_its_toml_everywhere(name, tmp_path):
    from_toml = unc.parse(tomllib.loads(unc.MODELS[name]))
    assert unc.builtin(name) == unc.load(name) == from_toml
    f = tmp_path / "model.toml"  # the same text as a file: a path still works, and reads the same
    f.write_text(unc.MODELS[name])
    assert unc.load(f) == unc.load(str(f)) == from_toml
    assert R.config(samples=2, uncertainty=name)["uncertainty"] == from_toml.as_dict()
    assert unc.name_of(from_toml) == unc.name_of(from_toml.as_dict()) == name
    # the fields it writes are as written; the others are the default model's
    written = tomllib.loads(unc.MODELS[name])
    default = unc.builtin(unc.DEFAULT_MODEL).as_dict()
    assert from_toml.as_dict() == {**default, **written}


def test_the_default_is_hardware_and_the_models_differ():
    assert unc.DEFAULT_MODEL == "hardware" and unc.MODELS["hardware"] is unc.DEFAULT_TOML
    assert unc.load(None) == unc.default() == unc.builtin("hardware") == unc.parse({})
    assert R.config()["uncertainty"] == unc.builtin("hardware").as_dict()
    assert unc.builtin("hardware") != unc.builtin("design-point")
    assert set(unc.ABOUT) == set(unc.MODELS)
    # a model that is no built-in one has no name
    other = unc.parse({"mu": {"dist": "fixed", "value": 0.2}})
    assert unc.name_of(other) is None


def test_design_point_friction_is_what_its_file_says():
    text = unc.MODELS["design-point"]
    written = tomllib.loads(text)["mu"]
    model = unc.builtin("design-point")
    assert dict(dict(model.fields)["mu"]) == written
    lo, hi = written["low"], written["high"]
    # the paper's Sec. VI point: the friction the controllers believe (mu = 0.1) at the centre,
    # below Table I's measured friction (the hardware model's lowest value)
    assert written["dist"] == "uniform" and np.isclose((lo + hi) / 2, params.preset("paper").mu)
    assert hi < unc.support(dict(dict(unc.builtin("hardware").fields)["mu"]))[0]
    mus = np.array([model.sample(R.sample_seed(0, i))["mu"] for i in range(400)])
    assert lo <= mus.min() and mus.max() <= hi
    assert mus.min() < lo + 0.02 * (hi - lo) and mus.max() > hi - 0.02 * (hi - lo)  # it spans the range
    # every other field is the hardware model's, drawn identically (one stream per field)
    hw = unc.builtin("hardware")
    assert {k: v for k, v in model.as_dict().items() if k != "mu"} == {k: v for k, v in hw.as_dict().items()
                                                                        if k != "mu"}
    for i in range(20):
        a, b = hw.sample(i), model.sample(i)
        assert {k: v for k, v in a.items() if k != "mu"} == {k: v for k, v in b.items() if k != "mu"}
        assert a["mu"] != b["mu"]


@pytest.mark.parametrize("bad", ["teapot", "design_point", "Hardware", "no/such/model.toml"])
def test_unknown_name_is_refused_in_one_line(bad, tmp_path):
    with pytest.raises(ValueError, match=rf"^uncertainty: {re.escape(repr(bad))} is neither a built-in model "
                                         r"\(hardware, design-point\) nor a file$"):
        unc.load(bad)
    with pytest.raises(ValueError, match="^uncertainty: "):
        R.config(uncertainty=bad)
    with pytest.raises(ValueError, match="^uncertainty: unknown built-in model"):
        unc.builtin(bad)
    r = run_cli(["study", "robustness", "--uncertainty", bad, "--samples", "1", "--out", tmp_path / "o"])
    assert_one_line_error(r, "uncertainty", bad, "hardware, design-point")
    assert not (tmp_path / "o").exists()


def test_a_file_named_like_a_model_is_read_as_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "design-point").write_text("[mu]\ndist = 'fixed'\nvalue = 0.5\n")
    assert unc.load("design-point") == unc.builtin("design-point")  # the name wins
    by_path = unc.load("./design-point")
    assert dict(dict(by_path.fields)["mu"]) == {"dist": "fixed", "value": 0.5}
    r = run_cli(["study", "robustness", "--uncertainty", str(tmp_path), "--samples", "1"])
    assert_one_line_error(r, "uncertainty", "folder")  # an existing path that is no file: as before


def test_cli_help_lists_the_models_and_the_sample_default():
    r = run_cli(["study", "--help"])
    text = " ".join(r.out.split())
    assert r.rc == 0 and "--uncertainty NAME|FILE" in text
    for name, about in unc.ABOUT.items():
        assert f"{name} ({' '.join(about.split())}" in text, name
    assert f"{unc.DEFAULT_MODEL} ({unc.ABOUT[unc.DEFAULT_MODEL]}, the default)" in text
    assert f"(default {R.REPORT_SAMPLES}, --quick {R.QUICK_SAMPLES};" in text


def test_the_cli_runs_a_named_model(tmp_path):
    import json

    r = run_cli(["study", "robustness", "--uncertainty", "design-point", "--samples", "1", "--candidates", "lqr",
                 "--duration", "1", "--jobs", "1", "--no-progress", "--out", tmp_path / "o"])
    assert r.rc == 0, r.err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert s["uncertainty"] == unc.builtin("design-point").as_dict()
    assert "uncertainty model design-point" in r.out


# --------------------------------------------------------------------------- the report
@pytest.fixture(scope="module")
def both():
    """The study under each model, 4 samples of lqr, 3 s (too short to settle: the shape only)."""
    out = []
    for name in unc.MODELS:
        cfg = R.config(True, samples=4, candidates=["lqr"], duration=3.0, uncertainty=name)
        res = R.run(cfg, jobs=1, progress=False)
        slot = R.NAME if name == unc.DEFAULT_MODEL else f"{R.NAME}.{name}"
        out.append(CachedResult(slot, res.summary, res.series, cfg, {}, None))
    return out


def test_report_section_shows_both_models_side_by_side(both):
    from traydesign.report.robustness import section

    doc = Doc()
    section(doc, both)
    assert [f.stem for f in doc.figures] == ["robustness_rates", "robustness_task_times", "robustness_sensitivity"]
    assert doc.warnings == []
    tables = [b for b in doc.blocks if isinstance(b, render.Table)]
    rates = tables[0]
    assert [row[:2] for row in rates.rows] == [["lqr", "hardware"], ["lqr", "design-point"]]
    for row, r in zip(rates.rows, both):
        res = r.summary["results"]["lqr"]
        for cell, key in zip(row[2:5], ("p_slide", "p_unsettled", "p_fail")):
            lo, hi = res[key + "_ci95"]
            assert cell == f"{res[key]:.3f} [{lo:.3f}, {hi:.3f}]"
    worst = tables[1]
    assert [row[:2] for row in worst.rows] == [["lqr", "hardware"], ["lqr", "design-point"]]
    for row, r in zip(worst.rows, both):
        idx = [w["index"] for w in r.summary["results"]["lqr"]["worst_samples"]]
        assert [int(m) for m in re.findall(r"(\d+) \(", row[2])] == idx
    md = render.to_markdown(doc.blocks)
    for f in ("data/robustness.json", "data/robustness.design-point.json"):
        assert f"traydesign simulate --from-sample {f} --sample I" in md
    assert "μ 0.08–0.12" in md and "μ 0.19–0.34" in md
    text = _visible_text(render.to_html("t", doc.blocks))
    assert [what for what, pat in INTERNAL_WORDS if re.search(pat, text)] == []


def test_the_report_registry_runs_and_shows_both(both, tmp_path, monkeypatch):
    from traydesign.report import contents as C
    from traydesign.report.runs import obtain_all

    sec = next(s for s in C.SECTIONS if s.study == C.ROBUSTNESS)
    assert sec.shows == ("robustness.design-point",) == C.ROBUSTNESS_RUNS[1:]
    # the study's further runs are the report's, each under the built-in model of its name
    assert C.ROBUSTNESS_RUNS[1:] == tuple(f"{R.NAME}.{v}" for v in R.REPORT_RUNS)
    assert all(opts == {"uncertainty": v} and v in unc.MODELS for v, opts in R.REPORT_RUNS.items())
    ctx = types.SimpleNamespace(runs={r.name: None for r in both}, result={r.name: r for r in both}.get)
    doc = Doc()
    sec.put(doc, ctx)
    md = render.to_markdown(doc.blocks)
    assert md.count("data/robustness.design-point.json") >= 2 and "| lqr | design-point |" in md
    # the kernel runs the study's variants as their own cache entries, one config each
    calls = []
    mod = types.ModuleType("fake_rob")
    mod.__file__, mod.NAME, mod.REPORT_RUNS = __file__, "fake", {"v": {"uncertainty": "design-point"}}

    def config(quick=False, uncertainty=None):
        return {"quick": quick, "uncertainty": uncertainty}

    def run(cfg, jobs=None, progress=None):
        calls.append(cfg)
        from traydesign.study import StudyOutput

        return StudyOutput({"uncertainty": cfg["uncertainty"]})

    mod.config, mod.run, mod.table = config, run, lambda s: ""
    from traydesign import study

    orig = study.get
    monkeypatch.setattr(study, "get", lambda name: mod if name == "fake" else orig(name))
    cache = StudyCache(tmp_path / "cache")
    runs = obtain_all(["fake"], {"fake": mod}, cache, True, False, 1, False, lambda m: None)
    again = obtain_all(["fake"], {"fake": mod}, cache, True, False, 1, False, lambda m: None)
    assert list(runs) == ["fake", "fake.v"]
    assert runs["fake.v"].result.summary == {"uncertainty": "design-point"} and not runs["fake.v"].cached
    assert runs["fake"].result.summary == {"uncertainty": None}
    assert [c["uncertainty"] for c in calls] == [None, "design-point"]  # the second build ran nothing
    assert again["fake.v"].cached and again["fake"].cached


def test_summary_gives_the_winners_numbers_under_each_model(both):
    from traydesign.report.summary import build_summary, lookup

    board = {"winner": "lqr", "scenarios": ["nominal 1 m"], "rule": "the rule",
             "results": {"lqr": {"nominal 1 m": {"ratio_to_bound": 1.25}}}}
    data = {"controllers": board, **{r.name: r.summary for r in both}}
    summ = build_summary(data, {}, [])
    text = " ".join(summ.deploy)
    line = next(t for t in summ.deploy if t.startswith("Under uncertainty"))
    assert line.index("`hardware`") < line.index("`design-point`")
    for r in both:
        model = unc.name_of(r.summary["uncertainty"])
        res = r.summary["results"]["lqr"]
        facts = {f.key: f for f in summ.facts if f.key.endswith(f"[{model}]")}
        assert set(facts) == {f"{k}[{model}]" for k in ("p_slide", "p_slide_ci95", "p_fail", "p_fail_ci95",
                                                         "samples")}
        for f in facts.values():
            assert f.source == r.name and lookup(data[f.source], f.path) == f.value
        assert facts[f"p_slide[{model}]"].value == res["p_slide"] and f"`{model}` uncertainty model" in text


# --------------------------------------------------------------------------- the bench
def test_bench_times_the_study_under_each_model(monkeypatch):
    """The studies section times the robustness study once per built-in model, with that model and
    the stated sample count, the studies sharing one plan store as the report's do, then the last
    model again on a store of its own, and prints one line per run (the studies themselves stubbed
    out: each "solves" its plans by writing files into the store)."""
    from traydesign import bench

    seen, solves = [], iter([4, 10, 0, 14])

    def fake_time(name, config=None, plans=None):
        seen.append((name, config, plans))
        for i in range(next(solves)):
            plans.here.mkdir(parents=True, exist_ok=True)
            (plans.here / f"{len(seen)}-{i}.json").write_text("{}")
        return 10.0 + len(seen), 20.0

    monkeypatch.setattr(bench, "_time_study", fake_time)
    res = dict(bench.bench_studies_section(bench.BenchConfig()))
    assert [n for n, _, _ in seen] == ["controllers"] + ["robustness"] * (len(unc.MODELS) + 1)
    stores = [p for _, _, p in seen]
    assert stores[0] is stores[1] is stores[2] and stores[3] is not stores[0] and stores[3].code == stores[0].code
    assert not stores[0].folder.exists() and not stores[3].folder.exists()  # temporary
    assert res["controllers_plans_solved"] == 4 and res["robustness_own_plans_solved"] == 14
    assert [res[f"robustness_{m.replace('-', '_')}_plans_solved"] for m in unc.MODELS] == [10, 0]
    assert seen[3][1] == seen[2][1] and res["robustness_own_plans_model"] == list(unc.MODELS)[-1]
    assert res["robustness_own_plans_ratio_wall_over_shared"] == pytest.approx(14.0 / 13.0)
    for (_, cfg, _), model, wall in zip(seen[1:], unc.MODELS, (12.0, 13.0)):
        assert cfg["uncertainty"] == unc.builtin(model).as_dict()
        assert cfg["samples"] == bench.ROBUSTNESS_BENCH_SAMPLES and cfg["candidates"] == list(R.DEFAULT_CANDIDATES)
        pre = f"robustness_{model.replace('-', '_')}_"
        assert res[pre + "study_s"] == wall and res[pre + "samples"] == bench.ROBUSTNESS_BENCH_SAMPLES
        per = res[pre + "s_per_100_samples_per_candidate"]
        assert per == pytest.approx(wall * 100 / bench.ROBUSTNESS_BENCH_SAMPLES / len(R.DEFAULT_CANDIDATES))
    text = bench.format_text({**res, "sections": ["studies"]})
    for model in unc.MODELS:
        assert f"study robustness under {model}: {bench.ROBUSTNESS_BENCH_SAMPLES} samples x " \
               f"{len(R.DEFAULT_CANDIDATES)} candidates" in text
