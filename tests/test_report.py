"""``traydesign report``: a quick build, the cache, atomic replacement, figures and claims."""

from __future__ import annotations

import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from traydesign import study
from traydesign.cli import main
from traydesign.report import PAPER_STUDIES, SCOREBOARD, build_report, figures as F, output, render
from traydesign.report import build as B
from traydesign.report.cache import StudyCache, cache_key
from traydesign.report.document import Doc
from traydesign.report.runs import StudyRun
from traydesign.report.timings import split_timings

#: figure stem each paper study draws
STEMS = {"swing-attenuation": "swing_attenuation", "param-variation": "param_variation",
         "integral-term": "integral_term", "pump-failure": "pump_failure", "hardware-profiles": "hardware_profiles",
         "controllers": "scoreboard"}


def _quiet(msg: str) -> None:
    pass


class CountingRunStudy:
    """Wraps :func:`traydesign.study.run_study` and counts the simulations it starts."""

    def __init__(self, inner, fail: str | None = None):
        self.inner, self.fail, self.calls = inner, fail, []

    def __call__(self, name, *args, **kw):
        self.calls.append(name)
        if self.fail is not None and name == self.fail:
            raise RuntimeError(f"simulated failure of study {name}")
        return self.inner(name, *args, **kw)


@pytest.fixture(scope="module")
def built():
    """One quick build shared by the tests (the expensive part: every study on reduced grids), the
    same one the browser tests read (:mod:`quickreport`)."""
    from quickreport import quick_report

    return quick_report()


def _snapshot(folder: Path) -> dict[str, bytes]:
    """Every file of a report except its cache, as bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and ".cache" not in p.relative_to(folder).parts}


class Collect(HTMLParser):
    """Images, figure ids, external references and the claims table's cells."""

    def __init__(self):
        super().__init__()
        self.imgs, self.figure_ids, self.external = [], [], []
        self.claim_rows: list[list[str]] = []
        self._in_claims = self._in_td = False
        self._row: list[str] | None = None
        self._text = ""

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        for k in ("src", "href"):
            v = a.get(k) or ""
            if re.match(r"(https?:)?//", v):
                self.external.append(v)
        if tag == "img":
            self.imgs.append(a.get("src", ""))
        if tag == "figure":
            self.figure_ids.append(a.get("id", ""))
        if tag == "table" and "claims" in (a.get("class") or ""):
            self._in_claims = True
        if self._in_claims and tag == "tr":
            self._row = []
        if self._in_claims and tag == "td":
            self._in_td, self._text = True, ""
        if tag in ("link", "script") and (a.get("src") or a.get("href")):
            self.external.append(a.get("src") or a.get("href"))

    def handle_endtag(self, tag):
        if tag == "td" and self._in_td:
            self._row.append(self._text.strip())
            self._in_td = False
        if tag == "tr" and self._in_claims and self._row:
            self.claim_rows.append(self._row)
            self._row = None
        if tag == "table":
            self._in_claims = False

    def handle_data(self, data):
        if self._in_td:
            self._text += data


# --------------------------------------------------------------------------- the quick build
def test_quick_build_writes_every_file(built):
    out, res = built
    assert (out / "index.html").is_file() and (out / "README.md").is_file()
    assert (out / output.MARKER).is_file() and ".cache/" in (out / ".gitignore").read_text()
    built_studies = [n for n, r in res.runs.items() if r.result is not None]
    assert set(built_studies) >= set(PAPER_STUDIES) & set(study.available())
    for name in built_studies:
        if name in STEMS:
            assert STEMS[name] in res.figures, name
        data = json.loads((out / "data" / f"{name}.json").read_text())
        assert data == split_timings(res.runs[name].result.summary)[0]
    for stem in res.figures:
        png = (out / "figures" / f"{stem}.png").read_bytes()
        svg = (out / "figures" / f"{stem}.svg").read_text()
        assert png.startswith(b"\x89PNG\r\n\x1a\n") and "<svg" in svg
    info = json.loads((out / "data" / "build.json").read_text())
    assert info["quick"] is True and set(info["studies"]) >= set(res.runs)
    # nothing left behind next to the report
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    assert res.warnings == []


def test_the_studies_share_their_plans_through_the_cache(built, monkeypatch):
    """The scoreboard keeps its plans in the report's cache; a Monte Carlo run of a planned
    candidate finds its plan there (the same request) and solves none."""
    from traydesign.studies import robustness as R

    out, _ = built
    store = StudyCache(out / ".cache").plans
    assert store.here.is_dir() and len(list(store.here.glob("*.json"))) == 2  # the quick board's two plans
    cfg = R.config(quick=True, samples=1, candidates=["mintime+mpc"])
    monkeypatch.setattr(R, "solve_plan", lambda request: pytest.fail(f"solved {request} again"))
    plans = R.sample_plans(cfg, cfg["candidates"], [R.situation(cfg, R.sample(cfg, 0)[1]).belief], jobs=1,
                           progress=False, store=store)
    assert len(plans) == 1 and all(np.isfinite(p.accel).all() for p in plans.values())


def test_html_is_self_contained_with_figures_and_claims(built):
    out, res = built
    p = Collect()
    p.feed((out / "index.html").read_text(encoding="utf-8"))
    p.close()
    assert p.external == []
    assert [f"fig-{s}" for s in res.figures] == p.figure_ids
    assert len(p.imgs) == len(res.figures)
    for src in p.imgs:
        assert src.startswith("data:image/png;base64,")
        assert base64.b64decode(src.split(",", 1)[1]).startswith(b"\x89PNG")
    assert res.claims and len(p.claim_rows) == len(res.claims)
    for row in p.claim_rows:
        claim, paper, measured, holds, section = row
        assert re.search(r"\d|none", measured), f"no measured value for claim {claim!r}: {measured!r}"
        assert re.fullmatch(r"Sec\.\sVII?-[ABC]", section), section
        assert holds in ("yes ✓", "NO ✗", "n/a")


#: every quantitative claim of the paper's Sec. VI the claims table must carry: (study, pattern)
SEC_VI_CLAIMS = {
    "static violation threshold mu|g|": ("param-variation", r"static.*(mu|μ) ?\|g\|"),
    "hanging tray first violates at a = 3": ("param-variation", r"a = 3"),
    "positive margin at h = 0.3": ("param-variation", r"h = 0\.30?\b"),
    "margin vs pendulum length": ("param-variation", r"pendulum|length"),
    "LQR's small effect on the margin": ("param-variation", r"(swing attenuation|lqr).*margin.*(little|minimal)"),
    "> 25 cm error without gamma at 5 cm": ("integral-term", r"25 cm"),
    "~0 error with gamma": ("integral-term", r"gamma|γ"),
    "pumping failure at 4.69 s": ("pump-failure", r"4\.69"),
}


def test_claims_table_covers_every_sec_vi_claim(built):
    _, res = built
    for what, (name, pattern) in SEC_VI_CLAIMS.items():
        if res.runs[name].result is None:
            continue
        texts = [c["claim"] for c in res.claims if c["study"] == name]
        assert any(re.search(pattern, t, flags=re.I) for t in texts), f"claims table lacks: {what}"


def test_codegen_section_when_codegen_exists(built):
    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    try:
        from traydesign import codegen  # noqa: F401
    except ImportError:
        assert "Not built" in html
        return
    data = json.loads((out / "data" / "codegen.json").read_text())
    assert data["verified"] is True and data["verified_max_abs_err"] <= 1e-12
    assert "max |C − Python|" in html and data["controller"] in html


def test_codegen_failure_is_reported_not_fatal(monkeypatch, tmp_path):
    codegen = pytest.importorskip("traydesign.codegen")

    def no_compiler(*args, **kw):
        raise RuntimeError("make: gcc: command not found")

    monkeypatch.setattr(codegen, "codegen", no_compiler)
    monkeypatch.setattr(study, "available", lambda: {})
    res = build_report(tmp_path / "r", quick=True, log=_quiet, cache_dir=tmp_path / "cache")
    assert any("gcc: command not found" in w for w in res.warnings)
    html = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert "code generation failed" in html and "Not built" in html  # and the studies are listed as not built
    assert not (tmp_path / "cache" / "codegen").exists() or not any((tmp_path / "cache" / "codegen").iterdir())


def test_readme_has_same_sections_and_links_existing_figures(built):
    out, res = built
    md = (out / "README.md").read_text(encoding="utf-8")
    html = (out / "index.html").read_text(encoding="utf-8")
    links = re.findall(r"\]\((figures/[^)]+)\)", md)
    assert {f"figures/{s}.png" for s in res.figures} <= set(links)
    for link in links:
        assert (out / link).is_file(), link
    for h in re.findall(r"^## (.+)$", md, flags=re.M):
        assert h.replace("&", "&amp;") in html
    assert md.count("\n| ") > len(res.claims)  # the claims table rows are there


def test_study_not_available_is_listed_not_built(built):
    _, res = built
    for name in PAPER_STUDIES + (SCOREBOARD,):
        if name not in study.available():
            assert res.runs[name].result is None  # not built
    html = (built[0] / "index.html").read_text(encoding="utf-8")
    if SCOREBOARD not in study.available():
        assert "Not built" in html


# --------------------------------------------------------------------------- cache
def test_second_build_runs_no_simulation(built, monkeypatch, capsys):
    """A second build, from the command line, over the first: every result from the cache (no
    study runs), the cache carried into the new folder unchanged, and (same results) a
    byte-identical report (figures, data, pages)."""
    out, first = built
    assert all(not r.cached for r in first.runs.values() if r.result is not None)  # the first build computed
    before, cached = _snapshot(out), _cached_files(out / ".cache")
    counter = CountingRunStudy(study.run_study)
    monkeypatch.setattr(study, "run_study", counter)
    assert main(["report", "--out", str(out), "--quick", "--jobs", "1"]) == 0
    assert counter.calls == []
    assert _cached_files(out / ".cache") == cached
    assert _snapshot(out) == before


def test_force_and_config_change_rerun(built, monkeypatch, tmp_path):
    out, _ = built
    mod = study.get("pump-failure") if "pump-failure" in study.available() else None
    if mod is None:
        pytest.skip("pump-failure study not available")
    monkeypatch.setattr(study, "available", lambda: {"pump-failure": mod})
    counter = CountingRunStudy(study.run_study)
    monkeypatch.setattr(study, "run_study", counter)
    kw = dict(quick=True, progress=False, log=_quiet, cache_dir=out / ".cache")
    res = build_report(tmp_path / "r", **kw)
    assert counter.calls == []
    assert res.runs["param-variation"].result is None  # not built
    assert "Not built" in (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    build_report(tmp_path / "r", force=True, **kw)
    assert counter.calls == ["pump-failure"] * 2  # exact, and paper-code for the comparison section
    base = mod.config(True)
    monkeypatch.setattr(mod, "config", lambda quick=False: {**base, "duration": base["duration"] - 1.0})
    build_report(tmp_path / "r", **kw)
    assert counter.calls == ["pump-failure"] * 4


def test_comparison_section_puts_both_conventions_side_by_side(built):
    out, res = built
    md = (out / "README.md").read_text(encoding="utf-8")
    assert "## Published numbers vs exact simulation" in md
    info = json.loads((out / "data" / "build.json").read_text())
    for name in ("param-variation", "swing-attenuation", "integral-term", "pump-failure"):
        if res.runs[name].result is None:
            continue
        other = json.loads((out / "data" / f"{name}.paper-code.json").read_text())
        assert other["conventions"] == "paper-code" and res.runs[name].result.summary["conventions"] == "exact"
        assert info["studies"][f"{name}.paper-code"]["config"]["conventions"] == "paper-code"
        assert info["studies"][f"{name}.paper-code"]["key"] != info["studies"][name]["key"]
    section = md.split("## Published numbers vs exact simulation", 1)[1].split("\n## ", 1)[0]
    pump = json.loads((out / "data" / "pump-failure.paper-code.json").read_text())
    assert f"{pump['t_fail']:.4g} s" in section and "Which convention follows" in section
    if res.runs["conventions"].result is not None:
        for flag in ("closed-phases", "strict-switch", "planned-target", "unnormalized-swing", "integral-first"):
            assert f"| {flag} |" in section
    # the figures stay exact: the per-choice study is in the section, not under "Other studies"
    assert "### conventions:" not in md


def test_cache_key_depends_on_config_version_and_code():
    k = cache_key("s", {"a": 1.0, "b": [1, 2]}, "0.1.0", "abc")
    assert k == cache_key("s", {"b": [1, 2], "a": 1.0}, "0.1.0", "abc")
    assert len({k, cache_key("s", {"a": 2.0, "b": [1, 2]}, "0.1.0", "abc"),
                cache_key("s", {"a": 1.0, "b": [1, 2]}, "0.2.0", "abc"),
                cache_key("s", {"a": 1.0, "b": [1, 2]}, "0.1.0", "abd"),
                cache_key("t", {"a": 1.0, "b": [1, 2]}, "0.1.0", "abc")}) == 5


def test_the_code_generations_key_covers_its_templates_not_compiled_python(tmp_path):
    from traydesign.report.codegen_run import folder_hash

    (tmp_path / "templates").mkdir()
    (tmp_path / "step.py").write_text("X = 1\n")
    (tmp_path / "templates" / "step.c.in").write_text("int x;\n")
    first = folder_hash(tmp_path, "seed")
    (tmp_path / "__pycache__").mkdir()
    (tmp_path / "__pycache__" / "step.cpython.pyc").write_bytes(b"\0")
    assert folder_hash(tmp_path, "seed") == first
    (tmp_path / "templates" / "step.c.in").write_text("int y;\n")
    second = folder_hash(tmp_path, "seed")
    assert second != first and second != folder_hash(tmp_path, "other seed")
    (tmp_path / "templates" / "step.c.in").rename(tmp_path / "templates" / "main.c.in")  # same bytes, new name
    assert folder_hash(tmp_path, "seed") != second


def test_cache_roundtrip_and_interrupted_store(tmp_path):
    cache = StudyCache(tmp_path)

    def compute(folder):
        (folder / "summary.json").write_text(json.dumps({"x": 1.5}))
        (folder / "config.json").write_text("{}")
        np.savez(folder / "series.npz", t=np.arange(3.0))
        return 0.25

    res = cache.store("s", "k" * 64, compute, {"study": "s"})
    back = cache.load("s", "k" * 64)
    assert back.summary == {"x": 1.5} and back.meta["wall_s"] == 0.25
    np.testing.assert_array_equal(back.series["t"], np.arange(3.0))
    assert res.summary == back.summary

    def broken(folder):
        (folder / "summary.json").write_text("{}")
        raise RuntimeError("interrupted")

    with pytest.raises(RuntimeError):
        cache.store("s", "j" * 64, broken, {})
    assert cache.load("s", "j" * 64) is None
    assert [p.name for p in (tmp_path / "s").iterdir()] == ["k" * 16]


# --------------------------------------------------------------------------- atomic replacement
def test_failing_study_leaves_previous_report_intact(built, monkeypatch):
    out, res = built
    before = _snapshot(out)
    victim = next(n for n, r in res.runs.items() if r.result is not None)
    monkeypatch.setattr(study, "run_study", CountingRunStudy(study.run_study, fail=victim))
    with pytest.raises(RuntimeError, match="simulated failure"):
        build_report(out, quick=True, force=True, progress=False, log=_quiet)
    assert _snapshot(out) == before
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def _figures_unrendered(monkeypatch) -> None:
    """Every figure still drawn, but saved as a one-pixel PNG and an empty SVG: for the tests of
    where a build fails, which read no figure (the rendering is most of a cached rebuild's time)."""
    import matplotlib.pyplot as plt

    def placeholder(fig, stem, title, caption):
        plt.close(fig)
        return F.RenderedFigure(stem, title, caption, PIXEL_PNG, b"<svg xmlns='http://www.w3.org/2000/svg'/>")

    monkeypatch.setattr(F, "render", placeholder)


#: a valid 1 x 1 PNG
PIXEL_PNG = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR4nGNgYGD4DwABBAEAwS2OUAAAAABJRU5ErkJggg==")


def test_failure_while_writing_leaves_previous_report_intact(built, monkeypatch):
    out, _ = built
    before = _snapshot(out)
    _figures_unrendered(monkeypatch)

    def boom(blocks):
        raise RuntimeError("disk full")

    monkeypatch.setattr(output, "to_markdown", boom)  # fails after figures and index.html are in the temp folder
    with pytest.raises(RuntimeError, match="disk full"):
        build_report(out, quick=True, progress=False, log=_quiet)
    assert _snapshot(out) == before
    assert (out / ".cache").is_dir()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def _cached_files(cache: Path) -> dict[str, bytes]:
    return {str(p.relative_to(cache)): p.read_bytes() for p in sorted(cache.rglob("*")) if p.is_file()}


def test_the_cache_survives_the_swap_and_a_swap_that_fails(built, monkeypatch):
    """The cache inside the report goes into the new folder; when the swap itself fails (after the
    new folder, cache included, is complete) the old report keeps every cached result."""
    import traydesign.io

    out, _ = built
    cached = _cached_files(out / ".cache")  # a normal swap carries it over: test_second_build_runs_no_simulation
    assert cached
    before = _snapshot(out)
    _figures_unrendered(monkeypatch)

    def refuse(new, target):
        assert _cached_files(new / ".cache") == cached  # carried over before the swap
        raise OSError(5, "simulated failure of the swap")

    monkeypatch.setattr(traydesign.io, "_swap", refuse)
    with pytest.raises(OSError, match="simulated failure of the swap"):
        build_report(out, quick=True, progress=False, log=_quiet)
    assert _snapshot(out) == before and _cached_files(out / ".cache") == cached
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]


def test_refuses_to_replace_a_folder_that_is_not_a_report(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("keep me")
    with pytest.raises(ValueError, match="out:"):
        build_report(d, quick=True, log=_quiet)
    assert (d / "thesis.tex").read_text() == "keep me"


# --------------------------------------------------------------------------- CLI
def test_cli_report_rejects_bad_jobs(built, capsys):
    out, _ = built  # (the command line's cached rebuild: test_second_build_runs_no_simulation)
    assert main(["report", "--out", str(out), "--jobs", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("traydesign report: error:") and "jobs" in err[-1]


def test_cli_failure_exits_1_and_keeps_report(built, monkeypatch, capsys):
    out, res = built
    before = _snapshot(out)
    victim = next(n for n, r in res.runs.items() if r.result is not None)
    monkeypatch.setattr(study, "run_study", CountingRunStudy(study.run_study, fail=victim))
    assert main(["report", "--out", str(out), "--quick", "--force"]) == 1
    assert "left as it was" in capsys.readouterr().err
    assert _snapshot(out) == before


# --------------------------------------------------------------------------- figures
def _draw_all(res):
    """(stem, matplotlib figure) for every study of the build, drawn again from its results."""
    draw = {"swing-attenuation": lambda r: F.swing_attenuation(r.summary, r.series),
            "param-variation": lambda r: F.param_variation(r.summary, r.series, mu_g=r.summary.get("mu_g")),
            "integral-term": lambda r: F.integral_term(r.summary, r.series),
            "pump-failure": lambda r: F.pump_failure(r.summary, r.series),
            "hardware-profiles": lambda r: F.hardware_profiles(r.summary, r.series),
            "controllers": lambda r: F.scoreboard(r.summary, r.series)}
    out = [(n, draw[n](r.result)) for n, r in res.runs.items() if r.result is not None and n in draw]
    board = res.runs.get("controllers")
    if board is not None and board.result is not None and F.runs_scenarios(board.result.summary,
                                                                            board.result.series):
        out.append(("controllers", F.controller_runs(board.result.summary, board.result.series)))
    return out


def test_figures_are_labelled_and_use_one_palette(built):
    import matplotlib.colors as mc
    import matplotlib.pyplot as plt

    _, res = built
    seen = 0
    for name, fig in _draw_all(res):
        title = fig.get_suptitle()
        for ax in fig.axes:
            if getattr(ax, "_colorbar", None) is not None:
                assert "(" in ax.get_ylabel(), name  # a colour bar says what and in which unit
                continue
            # labelled with units (a shared x axis is labelled once, under the bottom panel)
            assert any(a.get_xlabel() for a in ax.get_shared_x_axes().get_siblings(ax)), (name, ax.get_title())
            assert any("(" in a.get_ylabel() for a in ax.get_shared_y_axes().get_siblings(ax)), name
            assert title or ax.get_title(), name
            if any(not ln.get_label().startswith("_") for ln in ax.get_lines()):
                assert ax.get_legend() is not None or fig.legends, name
            for line in ax.get_lines():
                for var, lab in F.LABELS.items():
                    if line.get_label() == lab:  # a variant line: its palette colour, in every figure
                        assert mc.to_hex(line.get_color()) == mc.to_hex(F.PALETTE[var]), (name, lab)
                        seen += 1
        plt.close(fig)
    if set(res.runs) & {"param-variation", "integral-term"}:
        assert seen > 0


def test_palette_variants_are_distinct():
    cols = [c for k, c in F.PALETTE.items() if k != "lqr"]
    assert len(set(cols)) == len(cols)  # one colour, one variant
    assert not set(F.EXTRA) & set(cols)
    assert F.PALETTE["lqr"] == F.PALETTE["hanging_lqr"]  # the same controller, the same colour
    others = ("ruckig-zv", "ruckig-zvd", "ruckig")
    assert F.color("ruckig-zv", others) == F.color("ruckig-zv", others)
    assert len({F.color(c, others) for c in others}) == 3


def test_render_escapes_and_links():
    fig = F.RenderedFigure("x", "A <b> title", "cap & more", b"\x89PNGfake", b"<svg/>")
    blocks = [render.Heading(1, "T"), render.Heading(2, "Sec | one"), render.Para("a `code` and **bold** <i>"),
              render.Table(["h", "holds?"], [["1 | 2", "yes ✓"]], cls="claims", row_cls=["pass"]), render.Fig(fig, 1)]
    html = render.to_html("T", blocks)
    assert "&lt;i&gt;" in html and "<code>code</code>" in html and "<b>bold</b>" in html
    assert "A &lt;b&gt; title" in html and 'href="#sec-one"' in html
    md = render.to_markdown(blocks)
    assert "1 \\| 2" in md and "](figures/x.png)" in md and "(figures/x.svg)" in md


# --------------------------------------------------------------------------- claims
def test_claims_come_from_the_studies_in_paper_order():
    from traydesign.report.claims import collect_claims

    own = [{"claim": "x", "paper": 1, "measured": 2, "holds": False}]
    got = collect_claims({"pump-failure": {"claims": own}, "param-variation": {"claims": own * 2},
                          "controllers": {"winner": "lqr"}})
    assert [c["study"] for c in got] == ["param-variation", "param-variation", "pump-failure"]
    assert got[-1] == {"study": "pump-failure", **own[0]}


# --------------------------------------------------------------------------- scoreboard rendering
def _scoreboard_module(n_candidates: int = 4, n_scenarios: int = 3, compute_us: float = 10.0):
    """A study module shaped like the ``controllers`` study (its JSON layout, made-up numbers), to
    check the scoreboard section renders independently of the real study."""
    import types

    from traydesign.study import StudyOutput

    mod = types.ModuleType("fake_controllers")
    mod.__file__ = __file__
    mod.NAME, mod.TITLE = "controllers", "scoreboard (test double)"
    cands, scens = ["lqr", "lqr-noint", "mpc", "ruckig-zvd"], ["nominal-1m", "nominal-3m", "offset-5cm"]
    if n_candidates > len(cands):
        cands += [f"candidate-{i}" for i in range(n_candidates - len(cands))]
    if n_scenarios > len(scens):
        kinds = ["nominal", "offset-5cm", "length-20pct", "length+20pct", "height-30cm", "disturbed-10deg",
                 "hardware"]
        scens = [f"{k}-{d}m" for d in (1, 3) for k in kinds][:n_scenarios]

    def run(cfg, jobs=None, progress=None):
        results = {c: {s: {"task_time": 4.0 + i + j, "ratio_to_bound": 1.1 + 0.2 * i, "peak_swing_deg": 3.0,
                           "s_min": 0.05 - 0.04 * (c == "lqr-noint"), "peak_accel": 1.0,
                           "final_pivot_error": 0.3 if (c == "lqr-noint" and s == scens[-1]) else 0.001,
                           "compute_us": compute_us * (i + 1)}
                       for j, s in enumerate(scens)} for i, c in enumerate(cands)}
        results["ruckig-zvd"][scens[-1]]["ratio_to_bound"] = None  # task not completed
        return StudyOutput({"bounds": {s: 3.5 for s in scens}, "candidates": cands, "scenarios": scens,
                            "results": results, "winner": "lqr", "rule": "feasible everywhere, then lowest ratio"})

    mod.config = lambda quick=False: {"quick": quick}
    mod.run = run
    mod.table = lambda summary: "table"
    return mod


def test_scoreboard_and_other_studies_render(monkeypatch, tmp_path):
    import types

    from traydesign.study import StudyOutput

    mod = _scoreboard_module()
    extra = types.ModuleType("fake_extra")  # a new study the report knows nothing about
    extra.__file__, extra.NAME, extra.TITLE = __file__, "my-new-study", "a new study"
    extra.config = lambda quick=False: {"n": 1}
    extra.run = lambda cfg, jobs=None, progress=None: StudyOutput({"answer": 42.0})
    extra.table = lambda summary: f"answer = {summary['answer']}"
    monkeypatch.setattr(study, "available", lambda: {"controllers": mod, "my-new-study": extra})
    res = build_report(tmp_path / "r", quick=True, progress=False, log=_quiet, cache_dir=tmp_path / "cache")
    assert "scoreboard" in res.figures and res.warnings == []
    html = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert "Winner: <b>lqr</b>" in html and "lqr (winner)" in html
    assert "minimum-time bound" in html and 'id="fig-scoreboard"' in html
    assert json.loads((tmp_path / "r" / "data" / "controllers.json").read_text())["winner"] == "lqr"
    assert "Other studies" in html and "answer = 42.0" in html
    assert json.loads((tmp_path / "r" / "data" / "my-new-study.json").read_text()) == {"answer": 42.0}


def _effects_summary(alone: dict[str, float]) -> dict:
    """A ``conventions`` study summary with made-up numbers: ``alone[flag]`` the change of s_min of
    each choice alone at both accelerations."""
    from traydesign.studies.conventions import FLAGS, settings

    def metrics(s_min):
        return {"s_min": s_min, "t_s_min": 8.0, "pivot_error_final": 1e-4, "settling_time": 9.5,
                "v_pivot_at_stabilize": -3.1e-16, "pivot_past_end_at_stabilize": -3.9e-14}

    runs = {a: {lab: metrics(0.06) for lab in settings()} for a in ("1.0", "3.0")}
    effects = {a: {f: {"alone": alone[f], "removed": 0.001} for f in FLAGS} for a in runs}
    return {"accels": [1.0, 3.0], "flags": list(FLAGS), "t_stabilize": 8.0, "runs": runs, "effects": effects,
            "replay_max_abs_ds": {a: 0.0 for a in runs}}


def test_comparison_explains_only_the_choices_measured_negligible():
    from traydesign.report import comparison as C
    from traydesign.report.cache import CachedResult

    def text(alone):
        doc = Doc()
        res = CachedResult(C.EFFECTS, _effects_summary(alone), {}, {}, {}, Path("."))
        C._effects(doc, StudyRun(C.EFFECTS, "", res))
        return " ".join(b.text for b in doc.blocks if isinstance(b, render.Para))

    big = dict.fromkeys(C.DESCRIPTIONS, 0.01)
    only_integral = text({**big, "integral_first": 0.0})
    assert "`integral-first` change s_min by less than" in only_integral
    assert C.WHY_QUIET["integral_first"] in only_integral
    assert C.WHY_QUIET["unnormalized_swing"] not in only_integral
    assert C.WHY_QUIET["planned_target"] not in only_integral
    assert "by less than" not in text(big)
    assert "(speed 0 m/s, 0 cm past it)" in only_integral  # round-off is not quoted as a speed


# --------------------------------------------------------------------------- timings in one place
def test_recomputed_timings_change_only_the_timings_table(monkeypatch, tmp_path):
    """A recomputation that measures other times but gets the same results rewrites only the
    timings table (index.html, README.md) and data/build.json; data/<study>.json has no timing."""
    monkeypatch.setattr(B, "codegen_summary", lambda *a, **k: (None, None))
    snaps, readmes = [], []
    for i, us in enumerate((10.0, 37.5)):
        monkeypatch.setattr(study, "available", lambda us=us: {"controllers": _scoreboard_module(compute_us=us)})
        out = tmp_path / f"r{i}"
        build_report(out, quick=True, force=True, progress=False, log=_quiet, cache_dir=tmp_path / "cache")
        snaps.append(_snapshot(out))
        readmes.append((out / "README.md").read_text(encoding="utf-8").splitlines())
    changed = sorted(k for k in snaps[0] if snaps[0][k] != snaps[1].get(k))
    assert changed == ["README.md", "data/build.json", "index.html"]
    diff = [a for a, b in zip(*readmes) if a != b]
    timings = readmes[0][readmes[0].index("*Timings (machine-dependent)*"):]
    assert diff and all(line in timings for line in diff)
    data = json.loads(snaps[0]["data/controllers.json"])
    assert "compute_us" not in json.dumps(data)
    info = json.loads(snaps[1]["data/build.json"])
    assert info["timings"]["measured"]["controllers"]["results"]["lqr"]["nominal-1m"]["compute_us"] == 37.5


def test_split_timings_moves_only_timing_keys():
    summary = {"wall_s": 1.0, "s_min": 0.1, "results": {"a": {"compute_us": 3.0, "task_time": 2.0}},
               "bench_c": {"ns_per_call": 5.0, "calls": 10}, "ns_per_call_c": None, "t_arrival": 1.5,
               "lists": [1, 2], "solve_us_fast": 2.0, "usage": "kept", "plan_wall_s": 4.0,
               "plans": [{"solve_s": 1.5, "t_min_s": 2.0}], "nominal_solve_s": 3.0}
    kept, timings = split_timings(summary)
    assert kept == {"s_min": 0.1, "results": {"a": {"task_time": 2.0}}, "bench_c": {"calls": 10},
                    "t_arrival": 1.5, "lists": [1, 2], "usage": "kept", "plans": [{"t_min_s": 2.0}]}
    assert timings == {"wall_s": 1.0, "results": {"a": {"compute_us": 3.0}}, "bench_c": {"ns_per_call": 5.0},
                       "ns_per_call_c": None, "solve_us_fast": 2.0, "plan_wall_s": 4.0,
                       "plans": [{"solve_s": 1.5}], "nominal_solve_s": 3.0}
    assert split_timings({"s": 1})[1] is None


# --------------------------------------------------------------------------- numbers
def test_numbers_are_positional_with_units_and_resolution():
    from traydesign.report.numbers import fmt, fmt_fixed, fmt_time

    assert fmt(1131.7, 3) == "1130" and fmt(0.0005192) == "0.0005192" and fmt(2.0) == "2"
    assert fmt(1.609e-9, 3, "m") == "1.61×10⁻⁹ m" and fmt(2.5e6) == "2.5×10⁶"
    assert fmt(0.0641, 3, signed=True) == "+0.0641" and fmt(-0.002375, 4) == "-0.002375"
    assert fmt(None) == fmt(float("nan")) == "–" and fmt(True) == "yes" and fmt("text") == "text"
    assert fmt(9.9996, 4) == "10"
    assert fmt_fixed(2.2e-16, 2, "mm") == "< 0.01 mm" and fmt_fixed(-1e-9, 2) == "> -0.01"
    assert fmt_fixed(0.0, 2) == "0.00" and fmt_fixed(276.31, 2, "mm") == "276.31 mm"
    assert fmt_time(505855e-9) == "506 µs" and fmt_time(150e-9) == "0.15 µs" and fmt_time(84.8, "s") == "84.8 s"
    with pytest.raises(ValueError, match="unit"):
        fmt_time(1.0, "min")


def test_fmt_round_trips_within_its_precision():
    from hypothesis import given, settings, strategies as st

    from traydesign.report.numbers import fmt

    @settings(max_examples=300, deadline=None)
    @given(st.floats(allow_nan=False, allow_infinity=False, min_value=-1e12, max_value=1e12), st.integers(1, 6))
    def check(x, digits):
        s = fmt(x, digits)
        assert "e" not in s and " " not in s
        if "×10" in s:
            mant, exp = s.split("×10")
            exp = int(exp.translate(str.maketrans("⁻⁰¹²³⁴⁵⁶⁷⁸⁹", "-0123456789")))
            back = float(mant) * 10.0 ** exp
        else:
            back = float(s)
        assert abs(back - x) <= 0.5 * 10 ** (1 - digits) * abs(x) * 1.0000001 + 1e-300

    check()


# --------------------------------------------------------------------------- the project speaks of itself
def test_no_work_tracker_references_in_report_or_sources(built):
    """Headings, text and code name what the project does, never an issue number."""
    pattern = re.compile(r"\bissues? ?#?\d+|\(#\d+\)", re.I)
    out, _ = built
    for name in ("index.html", "README.md"):
        text = (out / name).read_text(encoding="utf-8")
        text = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", text)
        assert not pattern.search(text), (name, pattern.search(text))
    root = Path(__file__).resolve().parents[1]
    sources = [root / "README.md", *sorted((root / "traydesign").rglob("*.py")),
               *sorted((root / "studies").glob("*.py"))]
    hits = [f"{p.relative_to(root)}: {m.group(0)}" for p in sources for m in [pattern.search(p.read_text())] if m]
    assert hits == []


# --------------------------------------------------------------------------- the first screen
def _section_text(html: str, anchor: str) -> str:
    """The visible text of one h2 section of ``html`` (from its heading to the next h2)."""
    import html as html_mod

    part = html.split(f'<h2 id="{anchor}">', 1)[1].split("<h2 ", 1)[0]
    return html_mod.unescape(re.sub(r"<[^>]+>", "", part))


def test_summary_comes_first_and_its_numbers_are_the_sections_json(built):
    """Every number of the summary is listed in data/summary.json with the data file and keys it
    comes from; each equals that file's value and appears, as printed, in the summary."""
    from traydesign.report.claims import PAPER_CLAIM_STUDIES
    from traydesign.report.numbers import fmt
    from traydesign.report.summary import lookup

    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    headings = re.findall(r'<h2 id="([^"]+)"', html)
    assert headings[:2] == ["summary", "claims"]
    text = _section_text(html, "summary")
    facts = json.loads((out / "data" / "summary.json").read_text())["facts"]
    assert facts
    data = {p.stem: json.loads(p.read_text()) for p in (out / "data").glob("*.json")}
    keys = {f["key"] for f in facts}
    board = res.runs.get("controllers")
    if board is not None and board.result is not None:
        assert {"winner", "rule", "worst_ratio"} <= keys
        assert f"Deploy {board.result.summary['winner']}" in text
    for f in facts:
        if f["key"].startswith("claims_"):
            continue
        assert lookup(data[f["source"]], f["path"]) == f["value"], f
        v = f["value"]
        shown = ([fmt(x, 3) for x in v] if isinstance(v, list) else
                 [fmt(1e-3 * v, 3)] if f["key"] == "step_ns" else [str(v)] if isinstance(v, str) else [fmt(v, 3)])
        for s in shown:
            assert s in text, (f["key"], s)
    paper = [c for c in data["build"]["claims"] if c["study"] in PAPER_CLAIM_STUDIES]
    held = sum(c["holds"] is True for c in paper)
    assert f"{held} of {len(paper)} checked claims hold" in text
    assert {c["study"] for c in paper} >= {"param-variation", "hardware-profiles"} & set(res.runs)


def test_every_claim_that_does_not_hold_says_why(built):
    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    failing = [c for c in res.claims if c["holds"] is False]
    items = re.findall(r'<ul class="why">(.*?)</ul>', html, flags=re.S)
    n_items = len(re.findall(r"<li>", items[0])) if items else 0
    assert n_items == len(failing)


def test_sec_vii_a_is_one_section_with_its_three_parts(built):
    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    part = html.split('<h2 id="hardware">', 1)[1].split("<h2 ", 1)[0]
    for name in ("hardware-profiles", "hardware-slip", "liquid-handling"):
        if name in res.runs:
            assert f'<h3 id="{name}">' in part, name
            if res.runs[name].result is not None:
                assert f"data/{name}.json" in part, name
    assert 'href="#hardware"' in html.split("</nav>", 1)[0]  # in the table of contents


#: what a reader of the report must never see: (what, pattern)
INTERNAL_WORDS = (
    ("a variant's code name", r"\bhanging_lqr\b|\bpoint_mass\b"),
    ("the build speaking of itself", r"\bthis build\b"),
    ("cache keys", r"\bcache keys?\b"),
    ("a placeholder scheduler address", r"tcp://"),
    ("object files", r"\b\w+\.o\b"),
    ("a cache-variant name outside a data file name", r"\b[a-z-]+\.paper-code\b(?!\.json)"),
    ("a Python list repr", r"\['"),
    ("a LaTeX label as a figure reference", r"Fig\. [a-z]+_[a-z_]+"),
)


def _visible_text(html: str) -> str:
    import html as html_mod

    html = re.sub(r"data:image/png;base64,[A-Za-z0-9+/=]+", "", html)
    html = re.sub(r"<style>.*?</style>", "", html, flags=re.S)
    return html_mod.unescape(re.sub(r"<[^>]+>", " ", html))


def test_no_internal_identifiers_in_the_page(built):
    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    text = _visible_text(html)
    hits = [(what, text[max(0, m.start() - 60):m.end() + 20].replace("\n", " "))
            for what, pat in INTERNAL_WORDS for m in re.finditer(pat, text)]
    assert hits == []
    names = set(res.runs) | {f"{n}.paper-code" for n in res.runs}
    for h in re.findall(r"<h[23][^>]*>(.*?)</h[23]>", html):
        assert not any(h.startswith(n + ":") or h == n for n in names), h


def test_internal_words_test_catches_each_word():
    """The patterns above find what they are for (so the page test can fail)."""
    samples = ["the hanging_lqr margin", "value in this build", "their own cache keys", "tcp://HOST:8786",
               "daqp/obj/api.o, bnb.o", "param-variation.paper-code: computing", "['5.0'] / ['5.0']",
               "as the paper's Fig. object_error"]
    for (what, pat), sample in zip(INTERNAL_WORDS, samples):
        assert re.search(pat, sample), what
    assert not re.search(INTERNAL_WORDS[5][1], "`data/param-variation.paper-code.json`")


def test_every_section_links_its_data(built):
    out, res = built
    html = (out / "index.html").read_text(encoding="utf-8")
    for anchor in re.findall(r'<h2 id="([^"]+)"', html):
        if anchor in ("build", "other"):
            continue
        assert "data/" in _section_text(html, anchor), anchor


# --------------------------------------------------------------------------- figures checked at save time
def test_built_figures_pass_the_save_time_checks(built):
    _, res = built
    assert not [w for w in res.warnings if w.startswith("figure ")]


def _line_fig(width_in: float = 5.0):
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width_in, 3.0))
    x = np.linspace(0.0, 1.0, 50)
    ax.plot(x, x, label="diagonal")  # passes through the upper-right corner
    return fig, ax


def test_legend_over_a_line_is_found_and_moved_clear():
    import matplotlib.pyplot as plt

    from traydesign.report import figcheck

    fig, ax = _line_fig()
    ax.legend(loc="upper right")
    assert figcheck.legend_overlaps(fig)
    figcheck.place_legends(fig)
    assert figcheck.legend_overlaps(fig) == []
    plt.close(fig)
    # nowhere free inside the axes: the legend goes outside, to the right
    fig, ax = _line_fig()
    for y in np.linspace(0.0, 1.0, 41):
        ax.axhline(y, color="0.5", linewidth=0.5)
    ax.legend(loc="upper right")
    figcheck.place_legends(fig)
    assert figcheck.legend_overlaps(fig) == []
    box = ax.get_legend().get_window_extent()
    assert box.x0 >= ax.get_window_extent().x1
    plt.close(fig)


def test_legend_clear_of_data_is_not_flagged():
    import matplotlib.pyplot as plt

    from traydesign.report import figcheck

    fig, ax = _line_fig()
    ax.legend(loc="upper left")
    assert figcheck.legend_overlaps(fig) == []
    plt.close(fig)


def test_text_size_is_measured_at_the_embedded_scale():
    """A PNG wider than the column is shown shrunk: 7 pt text at 150 dpi in a PNG w px wide shows at
    7 / 72 * 150 * min(1, 1098 / w) px; in a 20 in figure that is below 9 px, in a 5 in one above."""
    import matplotlib.pyplot as plt

    from traydesign.report import figcheck

    for width_in, small in ((20.0, True), (5.0, False)):
        fig, ax = _line_fig(width_in)
        ax.set_title("seven points", fontsize=7)
        ax.tick_params(labelsize=12)
        ax.set_xlabel("x (m)", fontsize=12)
        ax.set_ylabel("y (m)", fontsize=12)
        nominal_px = int(round(width_in * F.PNG_DPI))
        px, text = figcheck.smallest_text_px(fig, F.PNG_DPI, nominal_px)
        assert text == "seven points"
        assert px == pytest.approx(7 / 72 * F.PNG_DPI * min(1.0, figcheck.COLUMN_PX / nominal_px))
        rf = F.render(fig, "t", "t", "")
        shown = 7 / 72 * F.PNG_DPI * figcheck.shown_scale(figcheck.png_width(rf.png))  # the saved, cropped PNG
        assert (shown < figcheck.MIN_TEXT_PX) is small
        assert any("seven points" in p for p in rf.problems) is small
        plt.close(fig)


# --------------------------------------------------------------------------- claims as shown
def test_claim_units_and_values():
    from traydesign.report import claims as CL

    assert CL.unit_of("x (measured: smallest violating a of the grid, m/s^2)") == "m/s^2"
    assert CL.unit_of("x (measured: settling time after switch-on, s, relative tray speed < 0.01 m/s)") == "s"
    assert CL.unit_of("x (measured: spilled ml)") == "ml"
    assert CL.unit_of("x (measured: fraction of pairs; holds: > 1/2)") is None
    assert CL.value_cell(0.003, "m") == "3 mm" and CL.value_cell("<= 0.003", "m") == "≤ 3 mm"
    assert CL.value_cell(">= 0", "N") == "≥ 0 N" and CL.value_cell("typically", None) == "typically"
    assert CL.value_cell("['5.0'] / ['5.0']", "m/s^2") == "5 m/s² / 5 m/s²"
    assert CL.value_cell([], "m") == "none" and CL.value_cell(None, "m") == "–"
    text, how = CL.statement("hanging_lqr margin decreases as h increases (measured: s_min(h_max), N; holds: x)")
    assert text == "hanging tray + LQR margin decreases as h increases" and how.startswith("measured: s_min(h_max)")
    assert CL.pretty("a > mu|g| = 0.981 m/s^2, gamma, sigma") == "a > μ|g| = 0.981 m/s², γ, σ"


def test_why_a_claim_does_not_hold_comes_from_the_data():
    from traydesign.report import claims as CL

    rows = {"0.1": {"hanging": 0.08, "hanging_lqr": 0.06}, "0.15": {"hanging": 0.07, "hanging_lqr": 0.07},
            "0.2": {"hanging": 0.05, "hanging_lqr": 0.05}}
    claim = {"claim": "hanging_lqr margin decreases as h increases (measured: x, N)", "paper": "< 0",
             "measured": -0.01, "holds": False}
    why = CL.why_not("param-variation", claim, {"height": rows})
    assert "From h = 0.1 m to 0.15 m the margin rises (0.06 N → 0.07 N)" in why
    assert "0.02 N below the unstabilized run" in why and "decreases with h at every step" in why
    # the data of another study, or data that does not show the pattern: the plain comparison
    assert CL.why_not("param-variation", claim, {}) == "Measured -0.01 N where the paper has < 0 N."
    spill = {"profiles": {"fast": {"static": {"peak_height_m": 0.01, "freeboard_m": 0.04, "spilled_ml": 0.0}}}}
    why = CL.why_not("liquid-handling", {"claim": "fast profile: a considerable amount spilled from the cup on "
                                                  "the static tray (measured: spilled ml)"}, spill)
    assert "rises 10 mm" in why and "25 % of the 40 mm freeboard" in why


# --------------------------------------------------------------------------- tables fit the column
def test_wide_tables_are_split_keeping_the_row_names():
    t = render.Table(["profile", "tray"] + [f"σ = {i} m/s² (mm)" for i in range(14)],
                     [["slow", "static"] + [f"{0.1 * i:.4f}" for i in range(14)],
                      ["fast", "hanging"] + [f"{1000 + i:.1f}" for i in range(14)]], caption="vibration")
    parts = render.split_wide(t)
    assert len(parts) > 1
    for p in parts:
        assert p.header[:2] == ["profile", "tray"] and [r[:2] for r in p.rows] == [["slow", "static"],
                                                                                    ["fast", "hanging"]]
        assert sum(render._col_px(h, c) for h, c in zip(p.header, zip(*p.rows))) <= render.COLUMN_PX
    assert [h for p in parts for h in p.header[2:]] == t.header[2:]
    narrow = render.Table(["a", "b"], [["1", "2"]])
    assert render.split_wide(narrow) == [narrow]
