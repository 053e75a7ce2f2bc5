"""The report's one door to :mod:`traydesign.codegen`: the code generation run like a study, and
the control law the generated step implements for a scoreboard candidate.

No other module of the report imports the code generator.
"""

from __future__ import annotations

import hashlib
import subprocess
import time
from pathlib import Path
from typing import Callable

from .. import __version__
from ..io import atomic_write_json
from .cache import CachedResult, StudyCache, cache_key, code_hash
from .runs import StudyRun

#: controller the report generates when the scoreboard has no (generatable) winner
DEFAULT_CODEGEN = "lqr"
#: the report's name for the run (its data file, cache folder and timings row)
NAME = "codegen"
TITLE = "Code generation of the controller's base-loop step"


def planned_law(candidate: str) -> str:
    """The control law the code generator emits for a scoreboard candidate (the candidate itself
    when it is a law)."""
    from ..codegen.step import PLANNED

    return PLANNED.get(candidate, candidate)


def folder_hash(root: Path, seed: str = "") -> str:
    """SHA-256 (hex) of ``seed`` and every file below ``root`` (its path and bytes: sources and
    templates alike), compiled Python (``__pycache__``) left out."""
    h = hashlib.sha256(seed.encode())
    for p in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def codegen_summary(cache: StudyCache, quick: bool, force: bool, log: Callable[[str], None],
                    winner: str | None = None) -> tuple[StudyRun | None, str | None]:
    """The code-generation result (its summary is the JSON of ``traydesign codegen --json``), or
    ``(None, reason)`` when ``traydesign.codegen`` is absent.

    Calls the function behind ``traydesign codegen --json`` (:func:`traydesign.codegen.codegen`) for
    the scoreboard's winner (falling back to the LQR when the winner has no code generator) on the
    paper preset: quick builds verify on 1,000 random inputs without timing, full builds on 10,000
    with timing.  Cached like a study, keyed by the code generator's files (its sources and
    templates) and the controllers' source.
    """
    try:
        from .. import codegen
    except ImportError:
        return None, None
    fn = getattr(codegen, "codegen", None)
    if fn is None:
        return None, "`traydesign.codegen` does not expose codegen() yet"
    from ..params import preset

    code = folder_hash(Path(codegen.__file__).parent, code_hash(codegen))
    cfg = {"preset": "paper", "n_verify": 1000 if quick else 10_000, "bench": not quick}
    note = None
    for controller in dict.fromkeys([winner or DEFAULT_CODEGEN, DEFAULT_CODEGEN]):
        key = cache_key(NAME, {**cfg, "controller": controller}, __version__, code)
        hit = None if force else cache.load(NAME, key)
        if hit is not None:
            log(f"  {NAME:20s} cached ({controller})")
            return _cg_run(hit, True, note), None
        log(f"  {NAME:20s} running ({controller}) ...")

        def compute(folder: Path) -> float:
            t0 = time.perf_counter()
            res = fn(controller, preset(cfg["preset"]), folder / "generated", n_verify=cfg["n_verify"],
                     bench=cfg["bench"])
            wall = time.perf_counter() - t0
            # paths into the cache mean nothing to a reader of the report
            res = {**res, "out": "generated", "library": Path(res.get("library") or "").name or None}
            atomic_write_json(folder / "summary.json", res)
            atomic_write_json(folder / "config.json", {**cfg, "controller": controller})
            import numpy as np

            with open(folder / "series.npz", "wb") as fh:
                np.savez(fh)
            return wall

        try:
            res = cache.store(NAME, key, compute, {"study": NAME, "version": __version__, "quick": quick})
        except ValueError as exc:
            if controller == DEFAULT_CODEGEN:
                raise
            note = f"the winner {controller!r} has no code generator ({exc}); generated {DEFAULT_CODEGEN!r}"
            log(f"  {NAME:20s} {note}")
            continue
        except (RuntimeError, OSError, subprocess.SubprocessError) as exc:
            # a missing or failing C toolchain must not take the paper's results down with it: the
            # section says what failed (not cached, so the next build tries again)
            msg = f"code generation failed for {controller!r}: {type(exc).__name__}: {str(exc).splitlines()[0]}"
            log(f"  {NAME:20s} {msg}")
            return None, msg
        log(f"  {NAME:20s} done in {res.meta['wall_s']:.1f} s")
        return _cg_run(res, False, note), None
    return None, note  # pragma: no cover - the loop returns or raises


def _cg_run(res: CachedResult, cached: bool, note: str | None) -> StudyRun:
    if note:
        res = CachedResult(res.name, {**res.summary, "note": note}, res.series, res.config, res.meta, res.path)
    return StudyRun(NAME, TITLE, res, cached)


def failed(note: str | None) -> bool:
    """Whether ``note`` (the second value of :func:`codegen_summary`) says the generation failed
    (rather than that the code generator is absent)."""
    return note is not None and note.startswith("code generation failed")
