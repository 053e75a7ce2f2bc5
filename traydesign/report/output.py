"""The report kernel's output: the finished document and the studies' data written as one folder,
put in place of the previous report at once.

Layout of the folder::

    index.html   self-contained (figures embedded as base64 PNG; no network needed)
    README.md    the same content as Markdown, figures linked from figures/
    figures/     <stem>.png and <stem>.svg
    data/        <study>.json (each study's summary without measured times), build.json (how it was
                 built, and every measured time), summary.json (the first screen's facts)

The folder is written beside ``out`` and swapped in by :func:`traydesign.io.replace_folder`, so a
build that fails midway leaves the previous report as it was.  A cache inside ``out``
(``out/.cache``) is carried into the new folder as hard links before the swap: the old folder
keeps its own cache until the swap has succeeded, so a failed build loses no result.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any, Mapping

from .. import __version__
from ..io import check_owned_folder, dumps, jsonable, replace_folder
from .document import Doc
from .render import to_html, to_markdown
from .summary import Summary
from .timings import split_timings

#: a file that marks a folder as a traydesign report (so the swap never replaces anything else)
MARKER = ".traydesign-report"
CACHE_DIRNAME = ".cache"
#: what a folder the report may replace holds, for the error that refuses another
OURS = f"no {MARKER} of traydesign report"


def is_report(folder: Path) -> bool:
    """An earlier report, or a folder holding only a cache (and a ``.gitkeep``)."""
    names = {p.name for p in folder.iterdir()}
    return MARKER in names or not names - {CACHE_DIRNAME, ".gitkeep"}


def check_out(out: Path) -> Path:
    """Refuse, before any work, an ``out`` the swap could not replace (see :func:`traydesign.io.check_owned_folder`)."""
    return check_owned_folder("out", out, is_report, OURS)


def _carry_cache(cache_root: Path, out: Path, new: Path) -> None:
    """Hard-link the cache at ``out/.cache`` into the new folder (directory times kept, which the
    cache's pruning orders by); a file system without hard links gets the cache moved instead."""
    if cache_root.parent != out or not cache_root.is_dir():
        return
    try:
        shutil.copytree(cache_root, new / cache_root.name, copy_function=os.link)
    except OSError:
        shutil.rmtree(new / cache_root.name, ignore_errors=True)
        os.rename(cache_root, new / cache_root.name)


def write_report(out: Path, cache_root: Path, title: str, doc: Doc, data: Mapping[str, Any],
                 build_info: Mapping[str, Any], summ: Summary) -> None:
    """Write the report folder and put it in place of ``out``.

    ``data`` maps a data file's name to its summary (measured times go to ``build.json`` only,
    see :func:`.timings.split_timings`)."""
    with replace_folder("out", out, is_report, OURS) as new:
        (new / "figures").mkdir()
        (new / "data").mkdir()
        for f in doc.figures:
            (new / "figures" / f"{f.stem}.png").write_bytes(f.png)
            (new / "figures" / f"{f.stem}.svg").write_bytes(f.svg)
        for n, s in data.items():
            (new / "data" / f"{n}.json").write_text(dumps(split_timings(s)[0]) + "\n")
        (new / "data" / "build.json").write_text(dumps(jsonable(build_info)) + "\n")
        (new / "data" / "summary.json").write_text(dumps(jsonable(
            {"facts": [{"key": f.key, "value": f.value, "source": f.source, "path": list(f.path)}
                       for f in summ.facts], "text": summ.deploy + summ.verdict})) + "\n")
        (new / "index.html").write_text(to_html(title, doc.blocks), encoding="utf-8")
        (new / "README.md").write_text(to_markdown(doc.blocks), encoding="utf-8")
        (new / ".gitignore").write_text(f"{CACHE_DIRNAME}/\n")
        (new / MARKER).write_text(json.dumps({"generator": "traydesign report", "version": __version__}) + "\n")
        _carry_cache(cache_root, out, new)
