"""The report in a real browser: headless Chromium at 1280 px.

Chromium is required, not optional: CI (``.ci/run``) installs Debian's ``chromium`` package when
it is missing, and so does this module's set-up when it runs as root on a machine with apt-get.
Without a Chromium the tests fail, they never skip.
"""

from __future__ import annotations

import html as html_mod
import json
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from traydesign import study
from traydesign.report import build as B
from traydesign.report import build_report, figcheck, figures as F

#: the narrowest desktop width the page is designed for
VIEWPORT_PX = 1280
NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


def _find() -> str | None:
    return next((p for p in map(shutil.which, NAMES) if p), None)


def _install() -> None:
    """``apt-get install chromium`` (Debian's package) when running as root with apt-get."""
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        return
    env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
    for cmd in (["apt-get", "update", "-qq"], ["apt-get", "install", "-y", "-qq", "chromium"]):
        subprocess.run(cmd, env=env, stdin=subprocess.DEVNULL, capture_output=True, timeout=1800, check=False)


@pytest.fixture(scope="module")
def chromium() -> str:
    path = _find()
    if path is None:
        _install()
        path = _find()
    if path is None:
        pytest.fail("no Chromium: install Debian's `chromium` package (apt-get install chromium); "
                    ".ci/run does it in CI")
    return path


@pytest.fixture(scope="module")
def built():
    from quickreport import quick_report

    return quick_report()


def _quiet(msg: str) -> None:
    pass


def _run(chromium: str, tmp_path: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                           "--no-first-run", "--hide-scrollbars", f"--user-data-dir={tmp_path / 'profile'}", *args],
                          check=True, capture_output=True, text=True, timeout=180, stdin=subprocess.DEVNULL)


#: run in the page after load; writes what the tests check into an attribute of <html>
PROBE = """<script>window.addEventListener("load", function () {
  var d = document.documentElement, body = document.body, cs = getComputedStyle(body);
  var br = body.getBoundingClientRect();
  var left = br.left + parseFloat(cs.paddingLeft), right = br.right - parseFloat(cs.paddingRight);
  var wide = [], scrolls = [], imgs = [];
  function name(e) {
    return e.tagName.toLowerCase() + (e.id ? "#" + e.id : "") + (e.className ? "." + e.className : "") + ": "
      + (e.textContent || e.getAttribute("alt") || "").trim().slice(0, 60);
  }
  body.querySelectorAll("*").forEach(function (e) {
    var r = e.getBoundingClientRect();
    if (r.width === 0 && r.height === 0) return;
    if (r.left < left - 1 || r.right > right + 1) wide.push([name(e), r.left, r.right]);
    var ox = getComputedStyle(e).overflowX;
    if ((ox === "auto" || ox === "scroll") && e.scrollWidth > e.clientWidth + 1)
      scrolls.push([name(e), e.scrollWidth, e.clientWidth]);
  });
  document.querySelectorAll("figure img").forEach(function (img) {
    imgs.push([img.closest("figure").id, img.getBoundingClientRect().width, img.naturalWidth]);
  });
  d.setAttribute("data-probe", JSON.stringify({
    scrollWidth: d.scrollWidth, clientWidth: d.clientWidth, column: [left, right], wide: wide,
    scrolls: scrolls, imgs: imgs, bodyFontPx: parseFloat(cs.fontSize)}));
});</script>"""


def _probe(chromium: str, page: Path, tmp_path: Path) -> dict:
    """Layout facts of ``page`` rendered at VIEWPORT_PX by Chromium (its DOM after the probe ran)."""
    probed = tmp_path / "probed.html"
    probed.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "</body>"), encoding="utf-8")
    dom = _run(chromium, tmp_path, f"--window-size={VIEWPORT_PX},900", "--virtual-time-budget=10000", "--dump-dom",
               probed.as_uri()).stdout
    m = re.search(r'data-probe="([^"]*)"', dom)
    assert m, "the probe script did not run"
    return json.loads(html_mod.unescape(m.group(1)))


def _assert_fits(info: dict) -> None:
    assert info["scrollWidth"] <= info["clientWidth"], "the page scrolls sideways"
    left, right = info["column"]
    assert right - left == pytest.approx(1100, abs=1), info["column"]
    assert info["wide"] == [], "elements wider than the column"
    assert info["scrolls"] == [], "boxes that scroll sideways"
    for stem, shown, natural in info["imgs"]:
        # the save-time text check assumes this scale (figcheck.shown_scale; the 1 px border inside)
        assert shown - 2 == pytest.approx(natural * figcheck.shown_scale(natural), abs=1.5), stem


def test_page_at_1280_px_fits_its_column(chromium, built, tmp_path):
    out, res = built
    info = _probe(chromium, out / "index.html", tmp_path)
    _assert_fits(info)
    assert len(info["imgs"]) == len(res.figures)


def test_headless_screenshot_is_not_blank(chromium, built, tmp_path):
    out, _ = built
    png = tmp_path / "shot.png"
    _run(chromium, tmp_path, f"--screenshot={png}", f"--window-size={VIEWPORT_PX},2400", (out / "index.html").as_uri())
    import matplotlib.image as mpimg

    img = mpimg.imread(png)
    assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] == VIEWPORT_PX
    assert float(np.std(img[..., :3])) > 0.02  # text, tables and figures, not a blank page


def test_full_size_scoreboard_fits_and_reads_at_body_size(chromium, monkeypatch, tmp_path):
    """13 candidates x 14 scenarios, as the full build has: nothing wider than the column, and the
    heat map's labels at least as large as the body text."""
    from test_report import _scoreboard_module

    mod = _scoreboard_module(n_candidates=13, n_scenarios=14)
    monkeypatch.setattr(study, "available", lambda: {"controllers": mod})
    monkeypatch.setattr(B, "codegen_summary", lambda *a, **k: (None, None))
    build_report(tmp_path / "r", quick=True, progress=False, log=_quiet, cache_dir=tmp_path / "cache")
    info = _probe(chromium, tmp_path / "r" / "index.html", tmp_path)
    _assert_fits(info)
    board = [i for i in info["imgs"] if i[0] == "fig-scoreboard"]
    assert board
    _, shown, natural = board[0]
    label_px = F.SCOREBOARD_FONT_PT / 72 * F.PNG_DPI * (shown - 2) / natural
    assert label_px >= info["bodyFontPx"], f"heat-map labels {label_px:.1f} px < body text {info['bodyFontPx']}"
