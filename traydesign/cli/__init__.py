"""The ``traydesign`` command line: one module per command, each with ``register(subparsers)``.

User errors (bad values, unknown names, missing files) print one line and exit with code 2;
no traceback.  Heavy imports happen inside each command, so ``--help`` is instant.
"""

from __future__ import annotations

import argparse
import errno
import importlib
import importlib.util
import re
import sys
from typing import Iterator

#: command modules, in the order ``--help`` lists them
COMMANDS = ("params", "model", "simulate", "validate", "plan", "study", "bench", "codegen", "report", "demo",
            "waiter")


class Parser(argparse.ArgumentParser):
    """argparse with a one-line error and exit code 2."""

    argv: list[str] = []  #: the command line being parsed (set by main)

    def error(self, message: str):  # noqa: D401 - argparse API
        if message.startswith("the following arguments are required"):
            known = {o for a in self._actions for o in a.option_strings}
            bogus = [t for t in Parser.argv if t.startswith("-") and t.split("=")[0] not in known]
            if bogus:  # name the real problem rather than the sub-command argparse did not reach
                message = f"unrecognized option {bogus[0]!r} (see {self.prog} --help)"
        m = re.match(r"argument ([^:]+): (.*)", message, flags=re.S)
        if m and m.group(2).startswith(m.group(1).split("/")[-1].lstrip("-")):
            message = m.group(2)  # our types name the option already
        self.exit(2, f"{self.prog}: error: {message.splitlines()[0] if message else message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(prog="traydesign",
                    description="Design, compare and deploy swing controllers for a hanging tray.")
    from .. import __version__

    parser.add_argument("--version", action="version", version=f"traydesign {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=Parser)
    for name in COMMANDS:
        mod = f"{__package__}.{name}_cmd"
        if importlib.util.find_spec(mod) is not None:
            importlib.import_module(mod).register(sub)
    from .common import count_arg
    from ..limits import INDENT

    for _, p in iter_parsers(parser):  # every command with --json gets --indent
        opts = {o for a in p._actions for o in a.option_strings}
        if "--json" in opts and "--indent" not in opts:
            p.add_argument("--indent", type=count_arg("indent", INDENT, minimum=0), default=None, metavar="N",
                           help="with --json: indent by N spaces (default: one line)")
    return parser


def iter_parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ()) \
        -> Iterator[tuple[tuple[str, ...], argparse.ArgumentParser]]:
    """Every command's parser, as ``(("params", "show"), parser)``: the leaves a user runs."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield path, parser
    for a in subs:
        for name, p in a.choices.items():
            yield from iter_parsers(p, path + (name,))


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """What argparse lets through: an empty value, --indent without --json."""
    for key, val in vars(args).items():
        if isinstance(val, str) and val.strip() == "":
            parser.exit(2, f"traydesign {args.command}: error: {key.replace('_', '-')}: empty value\n")
    if getattr(args, "indent", None) is not None and not getattr(args, "json", False):
        parser.exit(2, f"traydesign {args.command}: error: indent: only with --json\n")


def main(argv: list[str] | None = None) -> int:
    from ..parallel import single_threaded_blas
    from .common import set_json_indent

    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    Parser.argv = argv
    try:  # argparse exits on --help and on its errors: return the code like every other outcome
        args = parser.parse_args(argv)
        _check_args(parser, args)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    set_json_indent(getattr(args, "indent", None))
    single_threaded_blas()
    try:
        return int(args.func(args) or 0)
    except ValueError as exc:
        print(f"traydesign {args.command}: error: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # output piped into e.g. `head`
        sys.stderr.close()
        return 0
    except OSError as exc:  # a file or folder that cannot be read or written
        print(f"traydesign {args.command}: error: {_os_error(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("traydesign: interrupted", file=sys.stderr)
        return 130


def _os_error(exc: OSError) -> str:
    """One line for a file-system error, saying what the path is rather than the errno's name."""
    name = exc.filename or ""
    if exc.errno == errno.ENOTDIR or (exc.errno == errno.EEXIST and name):
        return f"{name}: a file is in the way where a folder is needed ({exc.strerror})"
    return f"{exc.strerror or exc}: {name}".rstrip(": ")


if __name__ == "__main__":
    sys.exit(main())
