"""The report kernel's study runs: each study's result, from the cache or computed, and the machine
it was built on.

:func:`obtain` is the one way the report gets a study's result (:mod:`.cache` decides whether it
is still valid); :func:`environment` records the package versions and the machine for "how this
report was built".  The code generation, which the report runs like a study, is
:mod:`.codegen_run`.
"""

from __future__ import annotations

import os
import platform
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from types import ModuleType
from typing import Any, Callable

from .. import __version__
from .. import study as study_mod
from .cache import CachedResult, StudyCache, cache_key, code_hash, package_versions

#: packages whose versions the report records
PACKAGES = ("traydesign", "numpy", "scipy", "casadi", "clarabel", "cvxpy", "control", "matplotlib", "ruckig",
            "tqdm", "mujoco")


@dataclass(frozen=True)
class StudyRun:
    """How one study's result was obtained for the report: ``result`` is ``None`` when the study
    is not built (no module in ``studies/`` defines it); ``cached`` when it was reused."""

    name: str
    title: str
    result: CachedResult | None
    cached: bool = False


def variant_slot(name: str, variant: str) -> str:
    """Name of a study's run ``variant`` (its data file, cache folder, build row): ``NAME.VARIANT``."""
    return f"{name}.{variant}"


def obtain(name: str, mod: ModuleType, cache: StudyCache, quick: bool, force: bool, jobs: int | None,
           progress: bool | None, log: Callable[[str], None],
           conventions: str | None = None, variant: str | None = None) -> tuple[CachedResult, bool]:
    """The study's result from the cache, or run it (via :func:`traydesign.study.run_study`) and
    store it (a study that solves plans keeps them in the cache's :attr:`~.cache.StudyCache.plans`,
    and finds there those another study solved).  Returns ``(result, cached)``.  ``conventions`` (a paper study's sampling, see
    :mod:`traydesign.conventions`) changes the config and so the key; results other than exact are
    kept in their own cache folder ``NAME.CONVENTIONS``, pruned separately.  ``variant``: one of the
    study's ``REPORT_RUNS`` (name -> options of its ``config``), kept as ``NAME.VARIANT`` the same way."""
    if variant is None:
        cfg = study_mod.configure(mod, quick, conventions)
    else:
        cfg = mod.config(quick, **mod.REPORT_RUNS[variant])
    key = cache_key(name, cfg, __version__, code_hash(mod))
    conv = cfg.get("conventions", "exact")
    slot = variant_slot(name, variant) if variant is not None else (name if conv == "exact" else f"{name}.{conv}")
    if not force:
        hit = cache.load(slot, key)
        if hit is not None:
            log(f"  {slot:20s} cached (computed in {hit.meta.get('wall_s', float('nan')):.1f} s)")
            return hit, True
    log(f"  {slot:20s} running{' (quick grids)' if quick else ''} ...")

    def compute(folder: Path) -> float:
        _, wall = study_mod.run_study(name, folder, jobs=jobs, quick=quick, progress=progress, config=cfg,
                                      plans=cache.plans)
        return wall

    res = cache.store(slot, key, compute, {"study": name, "version": __version__, "quick": quick,
                                           "conventions": conv})
    log(f"  {slot:20s} done in {res.meta['wall_s']:.1f} s")
    return res, False


def obtain_all(order: list[str], available: dict[str, ModuleType], cache: StudyCache, quick: bool, force: bool,
               jobs: int | None, progress: bool | None, log: Callable[[str], None]) -> dict[str, StudyRun]:
    """Every study of ``order`` (name -> run, in that order), each followed by its module's
    ``REPORT_RUNS`` (the same study under other options, as ``NAME.VARIANT``); a name no module
    defines is a run without result."""
    runs: dict[str, StudyRun] = {}
    for name in order:
        mod = available.get(name)
        if mod is None:
            runs[name] = StudyRun(name, name, None)
            log(f"  {name:20s} not built (no such study in studies/)")
            continue
        res, cached = obtain(name, mod, cache, quick, force, jobs, progress, log)
        runs[name] = StudyRun(name, getattr(mod, "TITLE", name), res, cached)
        for v in getattr(mod, "REPORT_RUNS", {}):
            res, cached = obtain(name, mod, cache, quick, force, jobs, progress, log, variant=v)
            runs[variant_slot(name, v)] = StudyRun(variant_slot(name, v), f"{getattr(mod, 'TITLE', name)} ({v})",
                                                   res, cached)
    return runs


def environment() -> dict[str, Any]:
    """Package versions and the machine (for "how it was built")."""
    versions = package_versions(PACKAGES)
    versions["traydesign"] = __version__
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gb = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gb = round(int(line.split()[1]) / 1024 ** 2, 1)
    except (OSError, ValueError):
        pass
    # every installed distribution, to compare with constraints.txt (what make setup pins)
    installed = {}
    for d in metadata.distributions():
        name = d.metadata["Name"]
        if name:
            installed[name] = d.version
    return {"python": platform.python_version(), "packages": versions, "platform": platform.platform(),
            "cpu": cpu, "cores": os.cpu_count(), "memory_gb": mem_gb,
            "installed": dict(sorted(installed.items(), key=lambda kv: kv[0].lower()))}
