"""Study runner: each module in the ``studies`` package is one study.

A study module defines::

    NAME = "param-variation"          # the CLI name
    TITLE = "Friction margin vs a, h and l"
    def config(quick: bool) -> dict    # everything that determines the result (JSON-able)
    def run(config: dict, jobs: int | None, progress: bool | None) -> StudyOutput
    def table(summary: dict) -> str    # a short human table

:func:`run_study` calls it and writes ``summary.json`` and ``series.npz`` into the output
folder (atomically).  Results must be deterministic: the same config gives the same summary.
"""

from __future__ import annotations

import importlib
import pkgutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .io import atomic_savez, atomic_write_json


@dataclass
class StudyOutput:
    """``summary``: the JSON object of the study; ``series``: named arrays for the figures."""

    summary: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict)


def available() -> dict[str, ModuleType]:
    """Study name -> module, for every module of the ``studies`` package that defines NAME."""
    import studies

    found = {}
    for info in sorted(pkgutil.iter_modules(studies.__path__), key=lambda i: i.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"studies.{info.name}")
        if hasattr(mod, "NAME") and hasattr(mod, "run"):
            found[mod.NAME] = mod
    return found


def get(name: str) -> ModuleType:
    studies = available()
    if name not in studies:
        raise ValueError(f"study: unknown study {name!r} (choose from {', '.join(studies)}, all)")
    return studies[name]


def run_study(name: str, out_dir: str | Path | None = None, jobs: int | None = None, quick: bool = False,
              progress: bool | None = None, config: dict | None = None) -> tuple[StudyOutput, float]:
    """Run one study; write ``summary.json`` and ``series.npz`` under ``out_dir`` if given.

    Returns the output and the wall time (s).
    """
    mod = get(name)
    cfg = mod.config(quick) if config is None else config
    t0 = time.perf_counter()
    out = mod.run(cfg, jobs=jobs, progress=progress)
    wall = time.perf_counter() - t0
    if out_dir is not None:
        d = Path(out_dir)
        atomic_write_json(d / "summary.json", out.summary)
        atomic_savez(d / "series.npz", **out.series)
        atomic_write_json(d / "config.json", cfg)
    return out, wall
