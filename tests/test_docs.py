"""The docs are true to the code: the generated command reference is current, the README's import rule
holds for every module, links and paths exist, and no example is left out of the example test silently."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from docexamples import ROOT, argv, blocks, doc_files
from traydesign.cli import build_parser, docs, iter_parsers

README = ROOT / "README.md"


def test_commands_md_is_generated_from_the_current_parsers():
    current = (ROOT / docs.DEFAULT_OUT).read_text(encoding="utf-8")
    assert current == docs.render(), "docs/commands.md is out of date: run 'make docs'"


def test_commands_md_covers_every_command_and_option():
    text = docs.render()
    for words, p in iter_parsers(build_parser()):
        assert f"\n## {' '.join(('traydesign',) + words)}\n" in text
        for a in p._actions:
            for opt in a.option_strings:
                assert re.search(rf"(?<![\w-]){re.escape(opt)}(?![\w-])", text), (words, opt)


def test_generated_help_does_not_depend_on_the_terminal(monkeypatch):
    monkeypatch.setenv("COLUMNS", "37")
    narrow = docs.render()
    monkeypatch.setenv("COLUMNS", "250")
    assert docs.render() == narrow


def test_docs_check_mode_fails_on_a_stale_file(tmp_path):
    f = tmp_path / "commands.md"
    f.write_text(docs.render().replace("--json", "--jsn", 1))
    assert docs.main(["--out", str(f), "--check"]) == 1
    assert docs.main(["--out", str(f)]) == 0
    assert docs.main(["--out", str(f), "--check"]) == 0 and f.read_text() == docs.render()


def test_readme_is_a_front_door():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) < 250
    text = "\n".join(lines)
    assert "make test" in text and "make test" in (ROOT / ".ci" / "run").read_text()
    for name in ("commands", "studies", "codegen", "robustness", "architecture"):
        assert f"docs/{name}.md" in text and (ROOT / "docs" / f"{name}.md").is_file()


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_docs_never_mention_issues_or_how_work_is_organised(path):
    text = path.read_text(encoding="utf-8")
    assert not re.search(r"(?i)\bissues?\s*#?\d+|(?<![\w&])#\d+\b|\bhelper\b|\bticket\b", text)


def _anchors(path: Path) -> set[str]:
    """The heading anchors a code host makes: lower case, punctuation but '-' dropped, spaces to '-'."""
    heads = re.findall(r"(?m)^#+ (.+)$", re.sub(r"(?ms)^```.*?^```", "", path.read_text(encoding="utf-8")))
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_relative_links_and_repository_paths_exist(path):
    text = path.read_text(encoding="utf-8")
    for target, anchor in re.findall(r"\]\(([^)#\s]*)(?:#([^)]*))?\)", text):
        if re.match(r"\w+://", target):
            continue
        dest = path.parent / target if target else path
        assert dest.exists(), (path.name, target)
        if anchor:
            assert anchor in _anchors(dest), (path.name, target, anchor)
    for p in re.findall(r"`((?:traydesign|tests|docs|studies)/[\w./-]+)`", text):
        if not re.search(r"[<*]|\.\.\.", p):
            assert (ROOT / p).exists(), (path.name, p)


@pytest.mark.parametrize("path", doc_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_prompted_command_is_in_a_console_block(path):
    """A ``$ traydesign`` example outside a console block (indented, or in another fenced block) would never
    be run or parsed by the tests."""
    bs = blocks(path)
    console = {b.line + 1 + k for b in bs if b.lang == "console" for k in range(b.text.count("\n"))}
    lines = path.read_text(encoding="utf-8").splitlines()
    stray = [n for n, ln in enumerate(lines, 1) if re.match(r"\s*\$ traydesign\b", ln) and n not in console]
    assert not stray, f"{path.name}: lines {stray} show a command outside a ```console block"
    for b in bs:
        for ex in b.examples:
            words = argv(ex.command)
            assert words, f"{b.where}: empty command"
            if not b.skip:
                assert words[0] in ("traydesign", "cat"), f"{b.where}: mark {ex.command!r} skip or run it"


def test_bench_sections_are_documented():
    from traydesign.bench import SECTIONS

    text = (ROOT / "docs" / "architecture.md").read_text(encoding="utf-8")
    para = text[text.index("## Benchmarks"):]
    for name, _ in SECTIONS:
        assert f"`{name}`" in para, name


def test_the_readme_example_coco_file_ships():
    f = ROOT / "docs" / "examples" / "person_keypoints_small.json"
    assert f.is_file() and f.stat().st_size < 10_000
    assert "docs/examples/person_keypoints_small.json" in README.read_text()
