"""One quick report per test session, shared by the report tests and the browser tests.

Building it runs every study on its reduced grid (the expensive part of the report tests), so it
is built once, into a temporary folder removed at exit.  Tests that rebuild over it must leave it
as it was (the report tests check exactly that)."""

from __future__ import annotations

import atexit
import functools
import shutil
import tempfile
from pathlib import Path


def _quiet(msg: str) -> None:
    pass


@functools.lru_cache(maxsize=1)
def quick_report():
    """``(out, BuildResult)`` of ``build_report(out, quick=True)`` in a session-wide temporary folder."""
    from traydesign.report import build_report

    root = Path(tempfile.mkdtemp(prefix="traydesign-report-"))
    atexit.register(shutil.rmtree, root, True)
    out = root / "reports"
    return out, build_report(out, quick=True, progress=False, log=_quiet)
