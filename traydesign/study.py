"""Study runner: each module in the repository's ``studies/`` folder is one study.

The folder is installed as the package ``traydesign.studies`` (see setup.py), so a study module
is imported as ``traydesign.studies.<module>``; a new module file there is found without any
other edit.

A study module defines::

    NAME = "param-variation"          # the CLI name
    TITLE = "Friction margin vs a, h and l"
    GROUP = "paper"                    # optional: 'traydesign study all' runs the "paper" group
    ORDER = 1                          # optional: position within the group
    def config(quick: bool) -> dict    # everything that determines the result (JSON-able)
    def run(config: dict, jobs: int | None, progress: bool | None) -> StudyOutput
    def table(summary: dict) -> str    # a short human table

:func:`run_study` calls it and writes ``summary.json`` and ``series.npz`` into the output
folder (atomically).  Results must be deterministic: the same config gives the same summary,
except for measured times, which go in keys the report recognises (``wall_s``, ``*_wall_s``, or
with an ``ns``/``us`` word such as ``compute_us``; see :mod:`traydesign.report.timings`) and keeps
out of ``data/<study>.json``.  A paper study's summary carries ``"claims"``: a list of
``{"claim": text, "paper": value, "measured": value, "holds": bool or None}`` (``None``: the grid
cannot tell).  A new study is one new module in ``studies/``; modules starting with ``_`` are
helpers.  A study whose config has a ``"conventions"`` entry (the paper studies) runs under
either sampling convention (:mod:`traydesign.conventions`); :func:`configure` sets it and
:func:`run_study` records it in the summary.
"""

from __future__ import annotations

import importlib
import importlib.util
import inspect
import pkgutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from .conventions import Conventions
from .io import atomic_savez, atomic_write_json

if TYPE_CHECKING:
    from .scoreboard import PlanStore


@dataclass
class StudyOutput:
    """``summary``: the JSON object of the study; ``series``: named arrays for the figures."""

    summary: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict)


REQUIRED = ("NAME", "config", "run", "table")
#: the package the ``studies/`` folder is installed as
PACKAGE = "traydesign.studies"


def available() -> dict[str, ModuleType]:
    """Study name -> module, for every module of ``traydesign.studies`` that defines NAME.

    A module that fails to import is skipped with a warning (so one broken study does not
    stop the others); :func:`get` on its file name re-raises the error.
    """
    from . import studies

    found = {}
    for info in sorted(pkgutil.iter_modules(studies.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        try:
            mod = importlib.import_module(f"{PACKAGE}.{info.name}")
        except Exception as exc:  # noqa: BLE001 - reported, and re-raised by get()
            warnings.warn(f"study module {PACKAGE}.{info.name} failed to import: {exc}", stacklevel=2)
            continue
        if all(hasattr(mod, a) for a in REQUIRED):
            if mod.NAME in found:
                raise RuntimeError(f"two study modules define NAME {mod.NAME!r}")
            found[mod.NAME] = mod
    return found


def group(name: str = "paper") -> list[str]:
    """Names of the studies whose ``GROUP`` is ``name``, ordered by their ``ORDER`` (then name)."""
    mods = [(getattr(mod, "ORDER", 1000), n) for n, mod in available().items() if getattr(mod, "GROUP", None) == name]
    return [n for _, n in sorted(mods)]


def get(name: str) -> ModuleType:
    """The study module called ``name`` (``ValueError`` naming the choices if unknown)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        studies = available()
    if name in studies:
        return studies[name]
    modname = str(name).replace("-", "_")
    if modname.isidentifier() and not modname.startswith("_") \
            and importlib.util.find_spec(f"{PACKAGE}.{modname}") is not None:
        importlib.import_module(f"{PACKAGE}.{modname}")  # surfaces the import error
    raise ValueError(f"study: unknown study {name!r} (choose from {', '.join(studies)}, all, list)")


def configure(mod: ModuleType, quick: bool = False, conventions: "str | Conventions | None" = None) -> dict:
    """The study's config (``mod.config(quick)``) under ``conventions`` (``None``: the study's own,
    exact).  ``ValueError`` if the study has no such setting (only the paper studies have it)."""
    cfg = mod.config(quick)
    if conventions is None:
        return cfg
    conv = Conventions.parse(conventions)
    if "conventions" not in cfg:
        if conv.name == "exact":
            return cfg
        with_it = ", ".join(n for n, m in available().items() if "conventions" in m.config(True))
        raise ValueError(f"conventions: the study {mod.NAME!r} has no conventions setting (studies with one: "
                         f"{with_it})")
    return {**cfg, "conventions": conv.name}


def solves_plans(mod: ModuleType) -> bool:
    """Whether the study ``mod`` solves planned moves and keeps them in a plan store (its ``run``
    takes ``plans``: a :class:`~traydesign.scoreboard.PlanStore`)."""
    return "plans" in inspect.signature(mod.run).parameters


def run_study(name: str, out_dir: str | Path | None = None, jobs: int | None = None, quick: bool = False,
              progress: bool | None = None, config: dict | None = None,
              conventions: "str | Conventions | None" = None,
              plans: "PlanStore | None" = None) -> tuple[StudyOutput, float]:
    """Run one study; write ``summary.json`` and ``series.npz`` under ``out_dir`` if given.

    ``config`` replaces the study's own (then ``quick`` and ``conventions`` are ignored).
    ``plans``: a :class:`~traydesign.scoreboard.PlanStore` for the studies that solve plans (those
    whose ``run`` takes ``plans``; the others ignore it).  Returns the output and the wall time (s).
    """
    mod = get(name)
    cfg = configure(mod, quick, conventions) if config is None else config
    kw = {"plans": plans} if plans is not None and solves_plans(mod) else {}
    t0 = time.perf_counter()
    out = mod.run(cfg, jobs=jobs, progress=progress, **kw)
    wall = time.perf_counter() - t0
    if "conventions" in cfg:  # which sampling produced these numbers
        out.summary["conventions"] = Conventions.parse(cfg["conventions"]).name
    if out_dir is not None:
        d = Path(out_dir)
        atomic_write_json(d / "summary.json", out.summary)
        atomic_savez(d / "series.npz", **out.series)
        atomic_write_json(d / "config.json", cfg)
    return out, wall
