"""The README's and the docs' shell examples, run, with their output compared to what the docs show.

Every ``console`` block of README.md and docs/*.md runs in a temporary folder (``docs/`` is linked into
it, so ``docs/examples/...`` paths work), in the order of its file, through the command line in this
process; the output's shape and its deterministic numbers must be what the docs show (the convention is
in :mod:`docexamples` and docs/README.md).  Blocks marked skip are only parsed.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import pytest

from clirun import run_cli
from docexamples import ROOT, Example, argv, blocks, doc_files, output_matches, json_matches, lines_match
from traydesign.cli import Parser, build_parser

DOCS = doc_files()


def _run(ex: Example, cwd: Path) -> tuple[int, str, str]:
    words = argv(ex.command)
    if words[0] == "traydesign":
        r = run_cli(words[1:], cwd=cwd)
        return r.rc, r.out, r.err
    if words[0] == "cat" and len(words) == 2:
        p = cwd / words[1]
        return (0, p.read_text(), "") if p.is_file() else (1, "", f"cat: {words[1]}: no such file")
    raise AssertionError(f"line {ex.line}: only 'traydesign ...' and 'cat FILE' run here; mark the block "
                         f"'<!-- doc-test: skip: REASON -->' for {ex.command!r}")


def _parses(command: str) -> str | None:
    """None if argparse accepts a ``traydesign`` command line (a skipped example's options exist)."""
    words = argv(command)
    if not words or words[0] != "traydesign":
        return None
    err = io.StringIO()
    Parser.argv = words[1:]
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            build_parser().parse_args(words[1:])
        except SystemExit as exc:
            if exc.code not in (0, None):
                return err.getvalue().strip() or f"exit {exc.code}"
    return None


def _check_doc(path: Path, tmp: Path) -> tuple[list[str], int]:
    (tmp / "docs").symlink_to(ROOT / "docs", target_is_directory=True)
    problems, ran = [], 0
    for b in blocks(path):
        if b.file:
            (tmp / b.file).write_text(b.text)
        if b.lang != "console":
            continue
        for ex in b.examples:
            if b.skip:
                why = _parses(ex.command)
                if why:
                    problems.append(f"{b.where} (skipped) {ex.command!r} does not parse: {why}")
                continue
            rc, out, err = _run(ex, tmp)
            ran += 1
            why = output_matches(ex.expected, rc, out, err)
            if why:
                problems.append(f"{path.name}:{ex.line} {ex.command!r}: {why}\n--- printed:\n{out}{err}---")
    return problems, ran


@pytest.mark.parametrize("path", DOCS, ids=[str(p.relative_to(ROOT)) for p in DOCS])
def test_doc_examples_print_what_the_docs_show(path, tmp_path):
    problems, _ = _check_doc(path, tmp_path)
    assert not problems, "\n\n".join(problems)


def test_readme_runs_examples():
    """The README's first ten minutes are run, not skipped: most of its console examples execute."""
    bs = [b for b in blocks(ROOT / "README.md") if b.lang == "console"]
    run = sum(len(b.examples) for b in bs if not b.skip)
    assert run >= 5 and run >= sum(len(b.examples) for b in bs if b.skip)


# --- the comparison itself: it must fail on drift ------------------------------------------------------------
def test_comparison_catches_a_changed_number_and_allows_rewording():
    printed = ["paper / hanging tray, a = 1 m/s^2: 1600 steps of 0.01 s in 0.11 s (clarabel)",
               "  friction margin s_min = +0.063958 N (mu = 0.1): feasible throughout"]
    shown = ["paper / hanging tray, a = 1 m/s^2: 1600 steps of 0.01 s in ~0.2 s (clarabel)",
             "  friction margin s_min = +0.063958 N (mu = 0.1): feasible throughout"]
    assert lines_match(shown, printed) is None
    assert lines_match([shown[0], shown[1].replace("0.063958", "0.063970")], printed)  # number drifted
    assert lines_match([shown[0]], printed)  # a printed line the docs do not show
    assert lines_match([shown[0], "..."], printed) is None
    reworded = [shown[0], "  friction margin s_min = +0.063958 N (mu = 0.1): feasible at every step"]
    assert lines_match(reworded, printed) is None
    assert lines_match(["tray settled from t = 9.43 s"], ["the object fell off the tray at 9.43 s"])  # words
    assert lines_match(["1 0.409375 ... 0.312500"], ["1 0.409375 0.2 0.3 0.312500"]) is None


def test_comparison_of_json_and_errors():
    printed = '{"t_min_s": 2.061746637767261, "tray": "static", "status": "optimal", "solve_s": 0.23}'
    assert json_matches(['{"t_min_s": 2.0617, "tray": "static", "solve_s": ~0.3, ...}'], printed) is None
    assert json_matches(['{"t_min_s": 2.107, "tray": "static"}'], printed)  # the stale value
    assert json_matches(['{"t_min_s": ..., "iterations": ...}'], printed)  # a key the program lost
    err = "traydesign params: error: preset: unknown preset 'teapot' (choose from paper, cup, bottle)\n"
    shown = ["traydesign params: error: preset: no preset called 'teapot'"]
    assert output_matches(shown, 2, "", err) is None  # reworded: same command and field
    assert output_matches(["traydesign params: error: config: ..."], 2, "", err)
    assert output_matches(shown, 1, "", err)
    assert output_matches(shown, 2, "", err + "Traceback (most recent call last):\n")
