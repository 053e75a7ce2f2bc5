"""``docs/commands.md``, generated from the command line's own argparse parsers.

The reference is what ``traydesign COMMAND --help`` prints, for every command, at a fixed width (so the
file does not depend on the terminal it was made in), after an index of the commands and a table of
the size limits of :mod:`traydesign.limits`.  The parsers are only read.

Run ``python -m traydesign.cli.docs --out docs/commands.md`` (``make docs``) to rewrite the file and
``--check`` to exit 1 when the file differs from what the parsers give (the tests do the same).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

from .. import limits
from . import build_parser, iter_parsers

#: columns of the generated ``--help`` text
WIDTH = 100
#: the file this module generates, relative to the repository root
DEFAULT_OUT = Path("docs") / "commands.md"

PREAMBLE = """\
# Command reference

<!-- Generated from the argparse parsers by `make docs` (python -m traydesign.cli.docs); do not edit by hand. -->

Every command is `traydesign COMMAND ...` (after `source .venv/bin/activate`, or as `.venv/bin/traydesign`);
each section below is exactly what `traydesign COMMAND --help` prints. Worked examples with their output are in
the [README](../README.md) and the other [docs](README.md).

## Conventions shared by every command

- **Exit codes**: 0 success; 2 bad input (one line on stderr naming the option, field or file; no traceback,
  nothing written); 1 a run that ran but did not answer (a simulation whose contact solves failed, a code
  generation whose verification failed, a report whose study failed, a plan IPOPT did not solve; the
  traceback or the status is shown).
- **Input files** (configurations, scenes, plans, uncertainty models, COCO annotations) are checked when
  read, with the same one-line errors naming the file and the key.
- **Output paths** (`--out`, `--save`, `--cache-dir`, `--plans`) are checked before any work starts: an empty path, a
  file where a folder is wanted (or the reverse), a path under a file or a folder that cannot be written is
  refused and nothing is touched.
- **Empty values** (`--config ''`) are errors, never "absent" or "the current folder".
- **`--json`** prints one line for scripts (`--indent N` indents it); the text output is for people.
- **stdout and stderr**: results go to stdout. Progress bars go to stderr and only when it is a terminal;
  notes about files written by a `--json` run, and everything `traydesign report` prints (its per-study
  lines and the final `report written to ...`), go to stderr.
"""


@dataclass(frozen=True)
class Command:
    """One command a user runs: its words after ``traydesign``, one-line help and parser."""

    words: tuple[str, ...]
    summary: str
    parser: argparse.ArgumentParser

    @property
    def name(self) -> str:
        return " ".join(("traydesign",) + self.words)

    @property
    def anchor(self) -> str:
        """The heading's anchor as code hosts make it (lower case, spaces to dashes)."""
        return "-".join(self.name.split()).lower()


def commands(parser: argparse.ArgumentParser | None = None) -> list[Command]:
    """Every leaf command of the ``traydesign`` parser, in ``--help`` order, with its one-line help."""
    parser = build_parser() if parser is None else parser
    helps: dict[tuple[str, ...], str] = {}

    def collect(p: argparse.ArgumentParser, path: tuple[str, ...]) -> None:
        for a in p._actions:
            if isinstance(a, argparse._SubParsersAction):
                for choice in a._choices_actions:
                    helps[path + (choice.dest,)] = choice.help or ""
                for name, sub in a.choices.items():
                    collect(sub, path + (name,))

    collect(parser, ())
    return [Command(words, helps.get(words, ""), p) for words, p in iter_parsers(parser)]


def help_text(parser: argparse.ArgumentParser, width: int = WIDTH) -> str:
    """What ``parser.format_help()`` prints, formatted at ``width`` columns whatever the terminal."""
    fmt = parser.formatter_class(prog=parser.prog, width=width)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    fmt.add_text(parser.description)
    for group in parser._action_groups:
        fmt.start_section(group.title)
        fmt.add_text(group.description)
        fmt.add_arguments(group._group_actions)
        fmt.end_section()
    fmt.add_text(parser.epilog)
    return fmt.format_help()


def limits_table() -> str:
    """A markdown table of every :class:`traydesign.limits.Limit` and physical range, with its reason."""
    rows = ["| limit | value | why |", "| --- | --- | --- |"]
    for name in dir(limits):
        val = getattr(limits, name)
        if isinstance(val, limits.Limit):
            rows.append(f"| `{name}` | {val.text()} | {val.why} |")
    for kind, (lo, hi, unit, why) in limits.PARAM_RANGES.items():
        u = f" {unit}" if unit else ""
        rows.append(f"| configuration `{kind}` | {lo:g}{u} to {hi:g}{u} | {why} |")
    return "\n".join(rows)


def render() -> str:
    """The whole of ``docs/commands.md``."""
    cmds = commands()
    parts = [PREAMBLE, "## Limits", "",
             "Every size a user can set has an upper limit, checked before any work starts; the error gives the "
             "limit and its reason. They live in `traydesign/limits.py`:", "", limits_table(), "",
             "## Commands", ""]
    parts += [f"- [`{c.name}`](#{c.anchor}): {c.summary}" for c in cmds]
    parts.append("")
    for c in cmds:
        parts += [f"## {c.name}", "", "```text", help_text(c.parser).rstrip("\n"), "```", ""]
    return "\n".join(parts)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m traydesign.cli.docs", description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"file to write or check (default {DEFAULT_OUT})")
    ap.add_argument("--check", action="store_true", help="do not write: exit 1 if the file is out of date")
    args = ap.parse_args(argv)
    text = render()
    if args.check:
        current = args.out.read_text(encoding="utf-8") if args.out.is_file() else None
        if current != text:
            print(f"{args.out} is out of date: run 'make docs'", file=sys.stderr)
            return 1
        return 0
    from ..io import atomic_write_text

    atomic_write_text(args.out, text)
    print(f"wrote {args.out} ({len(text.splitlines())} lines)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
