"""Run independent simulations in worker processes, in order, with a progress bar."""

from __future__ import annotations

import os
import sys
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Callable, Iterable, Sequence

from tqdm import tqdm


def default_jobs() -> int:
    return os.cpu_count() or 1


def pmap(fn: Callable[[Any], Any], tasks: Sequence[Any] | Iterable[Any], jobs: int | None = None,
         desc: str = "", progress: bool | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]`` over ``jobs`` processes (all cores by default).

    Results keep the order of ``tasks`` whatever the finishing order, so a study gives the
    same numbers on any number of cores.  ``fn`` and the tasks must be picklable (module-level
    functions, plain data).  The bar shows on a terminal only (``progress=None``).
    """
    tasks = list(tasks)
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    show = sys.stderr.isatty() if progress is None else progress
    bar = tqdm(total=len(tasks), desc=desc, disable=not show, leave=False, file=sys.stderr)
    try:
        if jobs == 1 or len(tasks) <= 1:
            out = []
            for t in tasks:
                out.append(fn(t))
                bar.update()
            return out
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks))) as ex:
            futures = [ex.submit(fn, t) for t in tasks]
            for f in futures:
                f.add_done_callback(lambda _f: bar.update())
            return [f.result() for f in futures]
    finally:
        bar.close()
