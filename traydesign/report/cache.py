"""Cache of study results, keyed by what determines them.

A study's result depends on its configuration (``module.config(quick)``), the package version
and the code that computes it.  The key is the SHA-256 of those three, so a second report with
nothing changed reuses every result, and editing a study or the simulator invalidates it.

Layout (one folder per result, written atomically by renaming a finished temporary folder)::

    <cache>/<study-name>/<key[:16]>/summary.json  series.npz  config.json  meta.json
    <cache>/.plans/<code[:16]>/<request[:32]>.json    (the solved plans the studies share)
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import shutil
import tempfile
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np

from ..io import atomic_write_json, jsonable

if TYPE_CHECKING:
    from ..scoreboard import PlanStore

#: subpackages of traydesign whose code cannot change a study's numbers
_NOT_RESULT_CODE = ("report", "cli", "codegen")
#: modules of traydesign that no study imports: the benchmarks and the package's entry point
_NOT_RESULT_FILES = ("bench.py", "__main__.py")
#: the folder of the cache that holds the solved plans (:attr:`StudyCache.plans`)
PLANS_DIRNAME = ".plans"
#: how many results to keep per study (e.g. a quick and a full one, plus a spare)
KEEP_PER_STUDY = 3


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def code_hash(module: ModuleType) -> str:
    """Hash of the code a study's result depends on.

    The study's own source, the shared helpers of the ``studies`` package (files starting with
    ``_``) and every module of ``traydesign`` except the report, CLI, code generation and benchmarks.
    """
    files: list[Path] = []
    mod_file = getattr(module, "__file__", None)
    if mod_file:
        mod_path = Path(mod_file)
        files.append(mod_path)
        files += sorted(p for p in mod_path.parent.glob("_*.py"))
    return _files_hash(files + _result_files())


#: the packages behind the planners whose versions a solved plan depends on (CasADi with its IPOPT)
PLAN_PACKAGES = ("casadi", "numpy", "scipy", "clarabel")


def plan_code_hash() -> str:
    """Hash of what a solved plan depends on: every module of ``traydesign`` whose code can
    change a result (all but the report, CLI, code generation and benchmarks), the package's
    version and the versions of :data:`PLAN_PACKAGES`."""
    from .. import __version__

    versions = [f"{p} {v}" for p, v in package_versions(PLAN_PACKAGES).items()]
    return _sha("\0".join([_files_hash(_result_files()), f"traydesign {__version__}", *versions]).encode())


def plan_store(folder: str | Path) -> PlanStore:
    """The solved plans in ``folder`` for the code as it is now (:class:`PlanStore` keyed by
    :func:`plan_code_hash`): the report's cache, ``traydesign study --plans`` and the bench."""
    from ..scoreboard import PlanStore

    return PlanStore(Path(folder), plan_code_hash())


def package_versions(names) -> dict[str, str | None]:
    """The installed version of each package of ``names`` (``None``: not installed)."""
    from importlib import metadata

    versions: dict[str, str | None] = {}
    for name in names:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def _result_files() -> list[Path]:
    import traydesign

    root = Path(traydesign.__file__).parent
    return [p for p in sorted(root.rglob("*.py"))
            if p.relative_to(root).parts[0] not in _NOT_RESULT_CODE and str(p.relative_to(root)) not in _NOT_RESULT_FILES]


def _files_hash(files: list[Path]) -> str:
    h = hashlib.sha256()
    for p in files:
        h.update(p.name.encode())
        h.update(b"\0")
        h.update(p.read_bytes())
        h.update(b"\0")
    return h.hexdigest()


def cache_key(name: str, config: dict[str, Any], version: str, code: str) -> str:
    """SHA-256 (hex) of the study name, its JSON configuration, the package version and code hash."""
    blob = json.dumps({"study": name, "config": jsonable(config), "version": version, "code": code},
                      sort_keys=True, separators=(",", ":"))
    return _sha(blob.encode())


@dataclass(frozen=True)
class CachedResult:
    """One study result as stored on disk (what the report renders, cached or fresh).

    ``summary`` is the JSON object read back from ``summary.json`` (so a fresh and a cached
    result look exactly alike), ``series`` the arrays of ``series.npz``, ``meta`` holds
    ``wall_s`` (the wall time of the run that computed it), ``key``, ``version``, ``created``.
    """

    name: str
    summary: dict[str, Any]
    series: dict[str, np.ndarray]
    config: dict[str, Any]
    meta: dict[str, Any]
    path: Path


class StudyCache:
    """Results of studies under ``root`` (created on first write), and the plans they solved
    (:attr:`plans`)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @functools.cached_property
    def plans(self) -> PlanStore:
        """The solved plans the studies share, under ``root/.plans`` (:class:`PlanStore`, keyed by
        :func:`plan_code_hash` as it is now), so a plan the scoreboard and both Monte Carlo runs need is
        solved once."""
        return plan_store(self.root / PLANS_DIRNAME)

    def entry(self, name: str, key: str) -> Path:
        return self.root / name / key[:16]

    def load(self, name: str, key: str) -> CachedResult | None:
        """The stored result for ``key``, or ``None`` if absent or unreadable (then it is recomputed)."""
        d = self.entry(name, key)
        try:
            meta = json.loads((d / "meta.json").read_text())
            if meta.get("key") != key:
                return None
            summary = json.loads((d / "summary.json").read_text())
            config = json.loads((d / "config.json").read_text())
            with np.load(d / "series.npz", allow_pickle=False) as z:
                series = {k: z[k] for k in z.files}
        except (OSError, ValueError, KeyError, zipfile.BadZipFile):
            return None
        os.utime(d)  # most recently used survives pruning
        return CachedResult(name, summary, series, config, meta, d)

    def store(self, name: str, key: str, compute, meta: dict[str, Any]) -> CachedResult:
        """Run ``compute(folder)`` (which writes summary.json, series.npz, config.json into
        ``folder`` and returns the wall time in s), then publish the folder under ``key``.

        The folder appears under its final name only once complete, so an interrupted run
        never leaves a half-written entry.
        """
        parent = self.root / name
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(dir=parent, prefix=".tmp-"))
        try:
            wall = compute(tmp)
            atomic_write_json(tmp / "meta.json", {**meta, "key": key, "wall_s": wall,
                                                   "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
            final = self.entry(name, key)
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        self._prune(parent, keep=final)
        result = self.load(name, key)
        if result is None:  # pragma: no cover - we just wrote it
            raise RuntimeError(f"cache entry {final} unreadable right after writing it")
        return result

    def _prune(self, parent: Path, keep: Path) -> None:
        """Keep the ``KEEP_PER_STUDY`` most recent results of one study."""
        entries = [p for p in parent.iterdir() if p.is_dir() and not p.name.startswith(".")]
        entries.sort(key=lambda p: p.stat().st_mtime, reverse=True)
        for p in entries[KEEP_PER_STUDY:]:
            if p != keep:
                shutil.rmtree(p, ignore_errors=True)
