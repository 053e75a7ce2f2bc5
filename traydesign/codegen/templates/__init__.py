"""The emitted folder's hand-written sources, build files and docs, as template files.

Each ``NAME.in`` in this package is the text of a file of the generated folder (``Makefile.in``
-> ``Makefile``) or of a part of one, ``<file>.<part>.<ext>.in`` (``README.daqp.md.in``, the
solver section of the README; ``traydesign_ctrl.plan_defines.h.in``, the header's defines of a
planned move; ``traydesign_qp_problem.c.in``, one QP of ``traydesign_qp.c``; ``bench_mpc.c.in`` is the harness
of the MPC benchmark, :func:`traydesign.codegen.bench.bench_mpc_paths`).  :func:`render` fills it by
``string.Template`` substitution: ``$name`` or ``${name}`` is a placeholder, ``$$`` a literal
``$`` (the Makefile's variables); the C code itself never uses ``$``.  Every placeholder must
get a value: a missing one is a ``ValueError`` naming the template and the placeholder, so a
template and the code that fills it cannot drift apart unnoticed.  The files are package data
(``pyproject.toml``), read through :mod:`importlib.resources`, so an installed package finds
them as a source checkout does.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from importlib import resources
from string import Template
from typing import Any

SUFFIX = ".in"  #: every template's name ends with it


@cache
def template(name: str) -> Template:
    """The template ``name`` (e.g. ``"Makefile.in"``) of this package, read once.

    ``ValueError`` for a name that is not a template here or a template with a malformed
    placeholder (a ``$`` followed by neither a name, ``{name}`` nor ``$``)."""
    path = resources.files(__package__) / name
    if not name.endswith(SUFFIX) or "/" in name or not path.is_file():
        raise ValueError(f"template: no template {name!r} in {__package__}")
    tmpl = Template(path.read_bytes().decode("utf-8"))
    if not tmpl.is_valid():
        raise ValueError(f"template: {name} has a malformed placeholder (write $$ for a literal $)")
    return tmpl


def names() -> tuple[str, ...]:
    """Every template of the package, sorted."""
    return tuple(sorted(p.name for p in resources.files(__package__).iterdir() if p.name.endswith(SUFFIX)))


def placeholders(name: str) -> frozenset[str]:
    """The placeholders of template ``name``."""
    return frozenset(template(name).get_identifiers())


def render(name: str, values: Mapping[str, Any]) -> str:
    """Template ``name`` with every placeholder replaced by ``str(values[placeholder])``.

    ``values`` may hold more than the template uses (one table serves every file of a folder);
    a placeholder without a value is a ``ValueError`` naming it and the template."""
    missing = sorted(placeholders(name) - set(values))
    if missing:
        raise ValueError(f"template: {name} needs a value for ${missing[0]}"
                         + (f" (and {', '.join('$' + m for m in missing[1:])})" if missing[1:] else ""))
    return template(name).substitute(values)


__all__ = ["SUFFIX", "names", "placeholders", "render", "template"]
