"""The one ordered map every study uses: a local process pool, or a Dask cluster.

:func:`pmap` is ``[fn(t) for t in tasks]``.  Where the tasks run is chosen once around a whole
run with :func:`executor` (the CLI's ``--executor local|dask``, ``--scheduler``, ``--jobs``)::

    with executor("dask", scheduler="tcp://10.0.0.5:8786"):
        run_study("robustness", ...)          # every pmap inside goes to the cluster

* ``local`` (the default, also outside any ``with``): a ``ProcessPoolExecutor`` of ``jobs``
  processes per call (all cores by default), or a plain loop for one job.
* ``dask``: ``dask.distributed``.  Without a scheduler address an in-process ``LocalCluster``
  of ``jobs`` single-threaded workers is started on 127.0.0.1 (no dashboard); with one, the
  client connects to a running cluster (``dask scheduler`` / ``dask worker``).  Client and
  cluster live for the whole ``with`` block and are closed by it.  The workers must be able to
  import ``traydesign`` (the same installation, which holds ``traydesign.studies``).

Results come back in task order whatever the finishing order, so a study whose tasks carry
their own seeds gives the same numbers bit for bit on any executor and number of workers.
Tasks of workers that die are rescheduled by Dask's scheduler (``distributed.scheduler.
allowed-failures``, 3 by default, then the task counts as failed).  A task that raises stops the
map: the others are cancelled and :class:`TaskFailed` names the task (its index and, through
``describe``, whatever identifies it).  Progress: a tqdm bar on stderr, on a terminal only
unless ``progress`` says otherwise, for both executors.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import sys
import uuid
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Sequence

from tqdm import tqdm

EXECUTORS = ("local", "dask")
CONNECT_TIMEOUT_S = 30  #: seconds to wait for a scheduler (``--scheduler``) before giving up


class TaskFailed(RuntimeError):
    """A task of :func:`pmap` raised: ``index`` (position in ``tasks``), ``label`` (from
    ``describe``), ``error`` (``"Type: message"`` of the original exception)."""

    def __init__(self, desc: str, index: int, label: str, error: str):
        self.desc, self.index, self.label, self.error = desc, index, label, error
        what = f"{desc} task {index}" if desc else f"task {index}"
        super().__init__(f"{what} failed ({label}): {error}" if label else f"{what} failed: {error}")

    def __reduce__(self):
        return TaskFailed, (self.desc, self.index, self.label, self.error)


@dataclass
class _Backend:
    kind: str = "local"
    jobs: int | None = None
    client: Any = None  # dask.distributed.Client for kind "dask"


_ACTIVE: contextvars.ContextVar[_Backend | None] = contextvars.ContextVar("traydesign_executor", default=None)


def default_jobs() -> int:
    return os.cpu_count() or 1


def single_threaded_blas() -> None:
    """Limit BLAS/OpenMP to one thread in this process.  Every matrix here is small (the largest,
    an MPC condensation, is 1,088 x 38), so threads only contend with each other and with the
    other workers of a map: a condensed MPC QP builds in 10 ms on one thread and 35-130 ms on two."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def current_executor() -> str:
    """``"local"`` or ``"dask"``: where :func:`pmap` sends tasks right now."""
    b = _ACTIVE.get()
    return "local" if b is None else b.kind


def check_executor(kind: str, scheduler: str | None = None, jobs: int | None = None) -> None:
    """``ValueError`` naming the bad option (before anything starts)."""
    if kind not in EXECUTORS:
        raise ValueError(f"executor: unknown executor {kind!r} (choose from {', '.join(EXECUTORS)})")
    if jobs is not None and (isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1):
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    if scheduler is not None:
        if kind != "dask":
            raise ValueError("scheduler: --scheduler needs --executor dask")
        if "://" not in scheduler or not scheduler.split("://", 1)[1]:
            raise ValueError(f"scheduler: expected an address like tcp://HOST:PORT, got {scheduler!r}")


@contextlib.contextmanager
def executor(kind: str = "local", scheduler: str | None = None, jobs: int | None = None,
             processes: bool = True) -> Iterator[_Backend]:
    """Make every :func:`pmap` inside the block run on ``kind`` (see the module docstring).

    ``jobs``: local processes per map, or LocalCluster workers (default: all cores);
    ignored with ``scheduler`` (the cluster has the workers it has).  ``processes=False``
    runs the LocalCluster's workers as threads of this process (for tests).
    """
    check_executor(kind, scheduler, jobs)
    if kind == "local":
        token = _ACTIVE.set(_Backend("local", jobs))
        try:
            yield _ACTIVE.get()
        finally:
            _ACTIVE.reset(token)
        return
    from dask.distributed import Client, LocalCluster

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            n = default_jobs() if jobs is None else jobs
            where = {"host": "127.0.0.1"} if processes else {}  # threads talk in-process (inproc://)
            cluster = stack.enter_context(LocalCluster(n_workers=n, threads_per_worker=1, processes=processes,
                                                       dashboard_address=None, silence_logs=40, **where))
            client = stack.enter_context(Client(cluster))
            if processes:
                client.run(single_threaded_blas)
        else:
            try:
                client = stack.enter_context(Client(scheduler, timeout=CONNECT_TIMEOUT_S))
            except OSError as exc:
                raise ValueError(f"scheduler: cannot connect to {scheduler} within {CONNECT_TIMEOUT_S} s "
                                 f"({exc})") from None
        token = _ACTIVE.set(_Backend("dask", jobs, client))
        try:
            yield _ACTIVE.get()
        finally:
            _ACTIVE.reset(token)


def _bar(n: int, desc: str, progress: bool | None):
    show = sys.stderr.isatty() if progress is None else progress
    return tqdm(total=n, desc=desc, disable=not show, leave=False, file=sys.stderr)


def _failed(desc: str, i: int, task: Any, exc: BaseException, describe: Callable[[Any], str] | None):
    label = describe(task) if describe is not None else ""
    if isinstance(exc, TaskFailed):  # a nested map already named its task
        return TaskFailed(desc, i, label, str(exc))
    return TaskFailed(desc, i, label, f"{type(exc).__name__}: {exc}")


def pmap(fn: Callable[[Any], Any], tasks: Sequence[Any] | Iterable[Any], jobs: int | None = None,
         desc: str = "", progress: bool | None = None,
         describe: Callable[[Any], str] | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]`` on the active executor (:func:`executor`; local by default).

    Results keep the order of ``tasks``.  ``fn`` and the tasks must be picklable (module-level
    functions, plain data).  ``jobs``: local processes (default: the executor's ``jobs``, else all
    cores); a Dask cluster uses its own workers.  ``describe(task)`` labels a failing task in
    :class:`TaskFailed`.  The bar shows on a terminal only (``progress=None``).
    """
    tasks = list(tasks)
    backend = _ACTIVE.get() or _Backend()
    if jobs is None:
        jobs = backend.jobs
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise ValueError(f"jobs must be >= 1, got {jobs}")
    bar = _bar(len(tasks), desc, progress)
    try:
        if backend.kind == "dask" and tasks:
            return _dask_map(backend.client, fn, tasks, desc, bar, describe)
        if jobs == 1 or len(tasks) <= 1:
            out = []
            for i, t in enumerate(tasks):
                try:
                    out.append(fn(t))
                except Exception as exc:  # noqa: BLE001 - re-raised naming the task
                    raise _failed(desc, i, t, exc, describe) from exc
                bar.update()
            return out
        with ProcessPoolExecutor(max_workers=min(jobs, len(tasks)), initializer=single_threaded_blas) as ex:
            futures = [ex.submit(fn, t) for t in tasks]
            for f in futures:
                f.add_done_callback(lambda _f: bar.update())
            out = []
            for i, f in enumerate(futures):
                try:
                    out.append(f.result())
                except Exception as exc:  # noqa: BLE001 - re-raised naming the task
                    for g in futures:
                        g.cancel()
                    raise _failed(desc, i, tasks[i], exc, describe) from exc
            return out
    finally:
        bar.close()


def _dask_map(client, fn, tasks: list, desc: str, bar, describe) -> list[Any]:
    from dask.distributed import as_completed

    run = uuid.uuid4().hex[:12]  # unique keys: the same task twice in one session is run twice
    keys = [f"{desc or 'task'}-{run}-{i}" for i in range(len(tasks))]
    futures = client.map(fn, tasks, key=keys, pure=False)
    index = {f.key: i for i, f in enumerate(futures)}
    try:
        for f in as_completed(futures):
            if f.status == "error":
                i = index[f.key]
                raise _failed(desc, i, tasks[i], f.exception(), describe)
            bar.update()
        return client.gather(futures)  # in task order
    finally:
        client.cancel(futures)
