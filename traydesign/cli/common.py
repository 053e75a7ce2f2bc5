"""Options shared by several commands."""

from __future__ import annotations

import argparse
import math

from .. import params


def add_system_args(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--preset", default=None, help=f"named configuration ({', '.join(params.PRESETS)}); default paper")
    g.add_argument("--config", default=None, metavar="FILE", help="TOML configuration file")


def load_system(args: argparse.Namespace, tray: str = "hanging") -> params.TraySystem:
    """The system named by ``--preset``/``--config`` (``ValueError`` on bad input)."""
    if getattr(args, "config", None):
        return params.load(args.config)
    return params.preset(getattr(args, "preset", None) or "paper", tray=tray)


def float_arg(name: str, minimum: float | None = None, inclusive: bool = False):
    """argparse type: a finite float (above ``minimum``, or at least it if ``inclusive``), with
    an error naming ``name``."""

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
        return val

    return parse


def positive_float(name: str):
    """argparse type: a finite positive float."""
    return float_arg(name, 0.0)


def print_json(obj) -> None:
    from ..io import dumps

    print(dumps(obj))
