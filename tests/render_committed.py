"""Render the report from the committed study results, without running a study, and compare it
with the committed report.

    .venv/bin/python tests/render_committed.py OUT [--reports reports]

Each result is read from ``REPORTS/.cache`` under the cache key that ``REPORTS/data/build.json``
records for it, whatever the code hash is now; the page, the figures and ``data/`` are then made by
the current report code.  A change to the report code (or to what the sections read from the study
modules) that leaves the output alone gives a folder byte-identical to ``REPORTS`` (same machine
and packages: ``data/build.json`` and the build table record them).  Exit status 1 and the
differing files when it is not; 2 when a recorded result is missing from the cache.
"""

from __future__ import annotations

import argparse
import filecmp
import json
import sys
from pathlib import Path


def _differing(a: Path, b: Path, skip: tuple[str, ...] = (".cache",)) -> list[str]:
    """Files that differ between the folders ``a`` and ``b`` (or exist in one only), relative paths."""
    cmp = filecmp.dircmp(a, b, ignore=list(skip))
    out = []

    def walk(c: filecmp.dircmp, rel: str) -> None:
        out.extend(rel + n for n in c.left_only + c.right_only + c.funny_files)
        for n in c.common_files:
            if (Path(c.left) / n).read_bytes() != (Path(c.right) / n).read_bytes():
                out.append(rel + n)
        for n, sub in c.subdirs.items():
            walk(sub, f"{rel}{n}/")

    walk(cmp, "")
    return sorted(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", type=Path, help="folder to render into (replaced; not the committed report)")
    ap.add_argument("--reports", type=Path, default=Path("reports"), help="the committed report (default reports)")
    args = ap.parse_args(argv)
    if args.out.absolute() == args.reports.absolute():
        ap.error("out must not be the committed report")

    import traydesign.report.build as B
    import traydesign.report.comparison as C
    import traydesign.report.runs as R
    from traydesign.report.cache import StudyCache
    from traydesign.report.codegen_run import NAME, TITLE

    recorded = json.loads((args.reports / "data" / "build.json").read_text())
    keys = {n: s["key"] for n, s in recorded["studies"].items() if s}
    cache = StudyCache(args.reports / ".cache")

    def load(slot: str):
        res = cache.load(slot, keys[slot])
        if res is None:
            print(f"render_committed: the result of {slot} (key {keys[slot][:16]}) is not in {cache.root}",
                  file=sys.stderr)
            raise SystemExit(2)
        return res

    def obtain(name, mod, cache_, quick, force, jobs, progress, log, conventions=None, variant=None):
        if variant is not None:
            return load(R.variant_slot(name, variant)), True
        return load(name if conventions in (None, "exact") else f"{name}.{conventions}"), True

    def codegen_summary(cache_, quick, force, log, winner=None):
        return (R.StudyRun(NAME, TITLE, load(NAME), True), None) if NAME in keys else (None, None)

    R.obtain = C.obtain = obtain
    B.codegen_summary = codegen_summary
    B.build_report(args.out, quick=recorded["quick"], log=lambda msg: None)  # its cache stays empty
    diff = _differing(args.out, args.reports)
    for d in diff:
        print(f"differs: {d}")
    print(f"{'identical' if not diff else f'{len(diff)} files differ'}: {args.out} vs {args.reports}")
    return 1 if diff else 0


if __name__ == "__main__":
    sys.exit(main())
