"""The shell examples of README.md and docs/*.md, and how their printed output is compared.

The convention (described for contributors in docs/README.md):

- a fenced ```` ```console ```` block is an example that is run: ``$ COMMAND`` lines are commands, the
  lines under one are what it prints (stdout, then stderr);
- ``...`` on a line of its own stands for any number of lines; inside a line it stands for any text;
- ``~NUMBER`` is a measured value (a time): any number matches it;
- other numbers are compared (to one unit in their last printed digit); words are compared loosely
  (most of the shown words must be there), so a reworded line still matches while a changed number,
  a missing line or a missing JSON key does not;
- output starting with ``{`` is JSON: every ``"key": value`` shown must be in the printed object
  (at any depth), with that value unless the value is ``...`` or ``~NUMBER``;
- output containing ``: error:`` is a refusal: exit code 2, one line on stderr, the same command and
  the same first field name;
- ``<!-- doc-test: skip: REASON -->`` on the line before a block: not run (too slow for ``make test``);
  its ``traydesign`` commands are still parsed, so their options exist;
- ``<!-- doc-test: file NAME -->`` before any fenced block: its text is written to NAME in the example's
  folder before the commands after it run.

Every ``$ traydesign`` line of the docs must be in a ``console`` block, so none is left out silently.
"""

from __future__ import annotations

import json
import math
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARKER = re.compile(r"^\s*<!--\s*doc-test:\s*(skip|file)\s*:?\s*(.*?)\s*-->\s*$")
FENCE = re.compile(r"^(\s*)(```+)\s*([\w+-]*)")
NUMBER = re.compile(r"(~?)(?<![\w.])([-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?)(?![\w])")
WORD = re.compile(r"[A-Za-z][A-Za-z_]+")


def doc_files() -> list[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))


@dataclass
class Example:
    """One ``$`` command of a console block and the output shown under it."""

    command: str
    expected: list[str]
    line: int  # 1-based line of the command in its file


@dataclass
class Block:
    """A fenced block of a doc file."""

    path: Path
    line: int  # 1-based line of the opening fence
    lang: str
    text: str
    skip: str | None = None  # the reason, when marked skip
    file: str | None = None  # the file name, when marked file
    examples: list[Example] = field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.path.relative_to(ROOT)}:{self.line}"


def blocks(path: Path) -> list[Block]:
    """The fenced blocks of ``path``, with their markers and, for console blocks, their examples."""
    lines = path.read_text(encoding="utf-8").splitlines()
    out: list[Block] = []
    i, marker = 0, None
    while i < len(lines):
        m = MARKER.match(lines[i])
        if m:
            marker = m
            i += 1
            continue
        f = FENCE.match(lines[i])
        if f:
            indent, ticks, lang = f.groups()
            body, j = [], i + 1
            while j < len(lines) and not lines[j].strip().startswith(ticks):
                body.append(lines[j][len(indent):] if lines[j].startswith(indent) else lines[j].lstrip())
                j += 1
            b = Block(path, i + 1, lang, "\n".join(body) + "\n")
            if marker is not None:
                kind, arg = marker.groups()
                if kind == "skip":
                    b.skip = arg or "unspecified"
                else:
                    b.file = arg
            if lang == "console":
                b.examples = _examples(body, i + 2)
            out.append(b)
            marker, i = None, j + 1
            continue
        if lines[i].strip():
            marker = None  # a marker applies to the block right after it
        i += 1
    return out


def _examples(body: list[str], first_line: int) -> list[Example]:
    ex: list[Example] = []
    for k, ln in enumerate(body):
        if ln.startswith("$ "):
            ex.append(Example(ln[2:].strip(), [], first_line + k))
        elif ex:
            ex[-1].expected.append(ln)
    return ex


def argv(command: str) -> list[str]:
    """The words of ``command`` without its ``# comment``."""
    return shlex.split(command, comments=True)


# --- comparing output ----------------------------------------------------------------------------------------
def _num_ok(shown: str, value: float) -> bool:
    """``value`` equals the printed ``shown`` to one unit in its last digit."""
    e = float(shown)
    mant = re.split(r"[eE]", shown.lstrip("+-"))[0]
    decimals = len(mant.split(".")[1]) if "." in mant else 0
    ulp = 10.0 ** -decimals
    if re.search(r"[eE]", shown):
        ulp *= 10.0 ** int(re.split(r"[eE]", shown)[1])
        return abs(value - e) <= 1.01 * ulp
    if decimals == 0:
        return value == e
    return abs(value - e) <= 1.01 * ulp


def _items(text: str) -> list[tuple[str, str]]:
    """A line as items: ("num", text), ("any", "") for ``~NUMBER`` and ("gap", "") for ``...``."""
    items: list[tuple[str, str]] = []
    for part in re.split(r"(\.\.\.)", text):
        if part == "...":
            items.append(("gap", ""))
            continue
        for m in NUMBER.finditer(part):
            items.append(("any", "") if m.group(1) else ("num", m.group(2)))
    return items


def _numbers_match(items: list[tuple[str, str]], values: list[str]) -> bool:
    def go(i: int, j: int) -> bool:
        if i == len(items):
            return j == len(values)
        kind, shown = items[i]
        if kind == "gap":
            return any(go(i + 1, k) for k in range(j, len(values) + 1))
        if j == len(values):
            return False
        if kind == "any" or _num_ok(shown, float(values[j])):
            return go(i + 1, j + 1)
        return False

    return go(0, 0)


def line_matches(shown: str, printed: str) -> bool:
    """One shown line against one printed line: its numbers in order, and most of its words."""
    values = [m.group(2) for m in NUMBER.finditer(printed)]
    if not _numbers_match(_items(shown), values):
        return False
    words = WORD.findall(shown.replace("...", " "))
    if not words:
        return True
    have = set(WORD.findall(printed))
    return sum(w in have for w in words) >= 0.6 * len(words)


def lines_match(shown: list[str], printed: list[str]) -> str | None:
    """None if the shown lines (``...`` lines: any number of lines) match the printed ones; else why not."""
    shown = [s for s in shown if s.strip()]
    printed = [p for p in printed if p.strip()]
    memo: dict[tuple[int, int], bool] = {}

    def go(i: int, j: int) -> bool:
        key = (i, j)
        if key not in memo:
            if i == len(shown):
                memo[key] = j == len(printed)
            elif shown[i].strip() == "...":
                memo[key] = any(go(i + 1, k) for k in range(j, len(printed) + 1))
            else:
                memo[key] = j < len(printed) and line_matches(shown[i].strip(), printed[j].strip()) and go(i + 1, j + 1)
        return memo[key]

    if go(0, 0):
        return None
    # the first shown line that matches nowhere is the useful message
    for s in shown:
        if s.strip() != "..." and not any(line_matches(s.strip(), p.strip()) for p in printed):
            return f"no printed line matches {s.strip()!r}"
    extra = [p.strip() for p in printed if not any(s.strip() != "..." and line_matches(s.strip(), p.strip())
                                                   for s in shown)]
    if extra and not any(s.strip() == "..." for s in shown):
        return f"printed lines the docs do not show (add them, or '...'): {extra[:3]}"
    return "the shown lines are printed, but not in this order"


JSON_PAIR = re.compile(r'"([^"]+)":\s*(\.\.\.|~?-?[\d.]+(?:[eE][-+]?\d+)?|"[^"]*"|null|true|false|[\[{])')


def _find(obj, key: str, found: list) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            if k == key:
                found.append(v)
            _find(v, key, found)
    elif isinstance(obj, list):
        for v in obj:
            _find(v, key, found)


def json_matches(shown: list[str], printed: str) -> str | None:
    """None if every ``"key": value`` shown is in the printed JSON object (``...``/``~x``: any value)."""
    try:
        obj = json.loads(printed)
    except ValueError as exc:
        return f"not JSON: {exc}"
    if printed.strip().count("\n"):
        return "JSON output is not one line"
    for key, val in JSON_PAIR.findall(" ".join(shown)):
        found: list = []
        _find(obj, key, found)
        if not found:
            return f"key {key!r} missing"
        if val in ("...", "[", "{") or val.startswith("~"):
            continue
        want = json.loads(val)
        if isinstance(want, (int, float)) and not isinstance(want, bool):
            if not any(isinstance(f, (int, float)) and not isinstance(f, bool) and math.isfinite(f)
                       and _num_ok(val, f) for f in found):
                return f"{key}: shown {val}, printed {found[0]!r}"
        elif want not in found:
            return f"{key}: shown {val}, printed {found[0]!r}"
    return None


def error_matches(shown: list[str], rc: int, out: str, err: str) -> str | None:
    """A refusal: exit 2, nothing on stdout, one line on stderr with the shown command and first field."""
    want = next(s.strip() for s in shown if ": error:" in s)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if rc != 2 or out.strip() or len(lines) != 1 or "Traceback" in err:
        return f"expected one error line and exit 2, got rc {rc}, stdout {out[-200:]!r}, stderr {err[-500:]!r}"
    head = lambda s: re.match(r"(.*?: error: [^:]*)", s).group(1) if re.match(r"(.*?: error: [^:]*)", s) else s
    if head(lines[0]).split(": error: ")[0] != head(want).split(": error: ")[0]:
        return f"printed {lines[0]!r}, shown {want!r}"
    first = lambda s: re.split(r"[:\s]", s.split(": error: ", 1)[1].strip())[0]
    if first(lines[0]) != first(want):
        return f"field: printed {lines[0]!r}, shown {want!r}"
    return None


def output_matches(shown: list[str], rc: int, out: str, err: str) -> str | None:
    """None if the printed output has the shape (and the deterministic numbers) the docs show."""
    text = [s for s in shown if s.strip()]
    if any(": error:" in s for s in text):
        return error_matches(shown, rc, out, err)
    if rc != 0:
        return f"exit code {rc}: {err[-1500:]}"
    if text and text[0].lstrip().startswith("{"):
        return json_matches(text, out)
    return lines_match(text, out.splitlines() + err.splitlines())
