"""Options and checks shared by every command.

Argument types (:func:`float_arg`, :func:`count_arg`, :func:`path_arg`) refuse bad values while
parsing, with one line naming the option; :func:`out_dir` / :func:`out_file` refuse an output path
that cannot be written before any work starts (a folder a command replaces as a whole goes through
:func:`traydesign.io.check_owned_folder` and :func:`traydesign.io.replace_folder`);
:func:`print_json` prints one line (``--indent N`` for humans).  Size limits live in :mod:`traydesign.limits`.
"""

from __future__ import annotations

import argparse
import math
import sys

from .. import limits, params
from ..io import check_writable


def add_system_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", default=None, help=f"named configuration ({', '.join(params.PRESETS)}); default paper")
    g.add_argument("--config", type=path_arg("config"), default=None, metavar="FILE", help="TOML configuration file")


def add_tray_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tray", choices=("hanging", "static"), default="hanging",
                   help="hanging tray (the pendulum) or a static tray held rigidly (Table I friction "
                        "of the tray type for the hardware presets); default hanging")


def load_system(args: argparse.Namespace, tray: str = "hanging") -> params.TraySystem:
    """The system named by ``--preset``/``--config`` (``ValueError`` on bad input)."""
    if getattr(args, "config", None) is not None:
        return params.load(args.config)
    return params.preset(getattr(args, "preset", None) or "paper", tray=tray)


def float_arg(name: str, minimum: float | None = None, inclusive: bool = False,
              maximum: float | limits.Limit | None = None):
    """argparse type: a finite float (above ``minimum``, or at least it if ``inclusive``; at most
    ``maximum``, a number or a :class:`~traydesign.limits.Limit` whose reason the error gives),
    with an error naming ``name``."""

    def parse(text: str) -> float:
        try:
            val = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        if not math.isfinite(val):
            raise argparse.ArgumentTypeError(f"{name} must be finite, got {text}")
        if minimum is not None and (val < minimum or (val == minimum and not inclusive)):
            word = "non-negative" if (minimum == 0 and inclusive) else "positive" if minimum == 0 else \
                f"{'>=' if inclusive else '>'} {minimum}"
            raise argparse.ArgumentTypeError(f"{name} must be {word}, got {text}")
        if isinstance(maximum, limits.Limit):
            try:
                limits.check_at_most(name, val, maximum)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
        elif maximum is not None and val > maximum:
            raise argparse.ArgumentTypeError(f"{name} must be at most {maximum:g}, got {text}")
        return val

    return parse


def positive_float(name: str, maximum: float | limits.Limit | None = None):
    """argparse type: a finite positive float (at most ``maximum``)."""
    return float_arg(name, 0.0, maximum=maximum)


def count_arg(name: str, limit: limits.Limit, minimum: int = 1):
    """argparse type: an integer in ``[minimum, limit]`` (:func:`traydesign.limits.check_count`)."""

    def parse(text: str) -> int:
        try:
            val = int(text.strip().replace("_", ""))
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be an integer, got {text!r}") from None
        try:
            return limits.check_count(name, val, limit, minimum)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def path_arg(name: str):
    """argparse type: a path that is not empty (an empty one is never "absent" or "here")."""

    def parse(text: str) -> str:
        if text.strip() == "":
            raise argparse.ArgumentTypeError(f"{name}: empty path")
        return text

    return parse


def out_dir(name: str, path, replace: bool = False):
    """The output folder ``path`` after :func:`traydesign.io.check_writable` (``ValueError``
    naming ``name``); ``replace``: it is swapped in by a rename, so its parent is written too."""
    return check_writable(name, path, folder=True, replace=replace)


def out_file(name: str, path):
    """The output file ``path`` after :func:`traydesign.io.check_writable` (``ValueError``
    naming ``name`` and the path): a regular file or nothing (never a device, FIFO, socket,
    folder or a link to one), not written as a folder (``new/``), in a folder that takes a new
    file.  Call it before any work; the write itself checks again right before its rename."""
    return check_writable(name, path, folder=False)


#: indentation of :func:`print_json` (``--indent``; None: one line), set by the command line
_JSON_INDENT: list[int | None] = [None]


def set_json_indent(indent: int | None) -> None:
    _JSON_INDENT[0] = indent


def print_json(obj) -> None:
    """``obj`` as JSON on stdout: one line, or indented by ``--indent N``."""
    from ..io import dumps

    print(dumps(obj, indent=_JSON_INDENT[0]))


def note(text: str) -> None:
    """A progress note on stderr, on a terminal only (never in the output scripts read)."""
    if sys.stderr.isatty():
        print(text, file=sys.stderr, flush=True)
