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

Connecting to ``--scheduler`` is bounded as a whole by one deadline (:data:`SCHEDULER_TIMEOUT_S`,
30 s, or ``$TRAYDESIGN_SCHEDULER_TIMEOUT`` seconds): the TCP connect, the handshake and the wait
for at least one worker.  Before Dask's client is created, :func:`probe_scheduler` exchanges the
handshake itself and reads at most :data:`MAX_HANDSHAKE_BYTES`, so a peer that is not a Dask
scheduler (a web server, a silent port, random bytes) is named in one line instead of hanging the
client or making it allocate whatever length the peer's first eight bytes spell.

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
import pickle
import socket
import struct
import sys
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, Sequence
from urllib.parse import urlsplit

from tqdm import tqdm

from . import limits

EXECUTORS = ("local", "dask")
#: seconds from the first connect to a ``--scheduler`` until it must have given a worker
SCHEDULER_TIMEOUT_S = 30.0
#: environment variable that overrides :data:`SCHEDULER_TIMEOUT_S` (seconds)
SCHEDULER_TIMEOUT_ENV = "TRAYDESIGN_SCHEDULER_TIMEOUT"
#: largest handshake read from a scheduler (a real one is under 100 bytes)
MAX_HANDSHAKE_BYTES = 64 * 1024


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
    """Limit BLAS/OpenMP to one thread in this process (numpy's and CasADi's,
    :mod:`traydesign.threads`).  Every matrix here is small (the largest, an MPC condensation, is
    1,088 x 38), so threads only contend with each other and with the other workers of a map: a
    condensed MPC QP builds in 10 ms on one thread and 35-130 ms on two."""
    from threadpoolctl import threadpool_limits

    from .threads import casadi_single_threaded

    threadpool_limits(1)
    casadi_single_threaded()  # CasADi's own OpenBLAS, which threadpoolctl does not see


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
        scheduler_host_port(scheduler)
        scheduler_timeout()


def scheduler_host_port(address: str) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://HOST:PORT`` address; ``ValueError`` naming ``scheduler``."""
    bad = ValueError(f"scheduler: expected an address like tcp://HOST:PORT, got {address!r}")
    if not isinstance(address, str) or "://" not in address:
        raise bad
    try:
        parts = urlsplit(address)
        port = parts.port
    except ValueError:
        raise bad from None
    if parts.scheme != "tcp":
        raise ValueError(f"scheduler: only tcp:// addresses are supported, got {address!r}")
    if not parts.hostname or port is None or port == 0 or parts.path not in ("", "/") or parts.query \
            or parts.fragment or parts.username is not None:
        raise bad
    return parts.hostname, port


def scheduler_timeout(timeout_s: float | None = None) -> float:
    """The deadline (s) of connecting to a scheduler: ``timeout_s``, else ``$TRAYDESIGN_SCHEDULER_TIMEOUT``,
    else :data:`SCHEDULER_TIMEOUT_S`; ``ValueError`` naming the source of a bad value."""
    name, value = "scheduler timeout", timeout_s
    if value is None:
        raw = os.environ.get(SCHEDULER_TIMEOUT_ENV)
        if raw is None or raw.strip() == "":
            return SCHEDULER_TIMEOUT_S
        name = SCHEDULER_TIMEOUT_ENV
        try:
            value = float(raw)
        except ValueError:
            raise ValueError(f"{name}: expected a number of seconds, got {raw!r}") from None
    f = limits.check_at_most(name, value, limits.SCHEDULER_TIMEOUT)
    if not f > 0:
        raise ValueError(f"{name}: must be a positive number of seconds, got {value!r}")
    return f


def _handshake_bytes() -> bytes:
    """What a Dask client sends first: its handshake (distributed's TCP framing: the byte count
    of the packed frames, then the frames)."""
    from distributed.protocol import dumps
    from distributed.protocol.utils import pack_frames

    packed = pack_frames(dumps({"compression": None, "python": tuple(sys.version_info)[:3],
                                "pickle-protocol": pickle.HIGHEST_PROTOCOL}))
    return struct.pack("Q", len(packed)) + packed


def _recv_exactly(sock: socket.socket, n: int, deadline: float, address: str, what: str) -> bytes:
    buf = bytearray()
    while len(buf) < n:
        left = deadline - time.monotonic()
        if left <= 0:
            raise TimeoutError
        sock.settimeout(left)
        chunk = sock.recv(n - len(buf))
        if not chunk:
            got = f" after {bytes(buf[:16])!r}" if buf else ""
            raise ValueError(f"scheduler: {address} closed the connection during the handshake ({what}{got}): "
                             f"not a Dask scheduler?")
        buf += chunk
    return bytes(buf)


def probe_scheduler(address: str, deadline: float, timeout_s: float) -> dict:
    """Exchange Dask's handshake with ``address`` before ``time.monotonic()`` reaches ``deadline``;
    returns the scheduler's handshake (a dict).  Reads at most :data:`MAX_HANDSHAKE_BYTES`.

    ``ValueError`` naming ``scheduler`` if nothing listens, the peer stays silent or closes, or
    what it sends is not a Dask handshake (an HTTP reply, random bytes, a length beyond the cap).
    """
    from distributed.protocol import loads
    from distributed.protocol.utils import unpack_frames

    host, port = scheduler_host_port(address)
    within = f"within {timeout_s:g} s"
    try:
        left = max(deadline - time.monotonic(), 1e-3)
        with socket.create_connection((host, port), timeout=left) as sock:
            sock.settimeout(max(deadline - time.monotonic(), 1e-3))
            sock.sendall(_handshake_bytes())
            head = _recv_exactly(sock, 8, deadline, address, "no reply")
            (n,) = struct.unpack("Q", head)
            if not 8 <= n <= MAX_HANDSHAKE_BYTES:
                raise ValueError(f"scheduler: {address} is not a Dask scheduler: it replied {head!r}, not a Dask "
                                 f"handshake")
            body = _recv_exactly(sock, n, deadline, address, f"{n} bytes announced")
    except (TimeoutError, socket.timeout):
        raise ValueError(f"scheduler: {address} gave no Dask handshake {within} (a Dask scheduler replies at "
                         f"once; is this its port?)") from None
    except OSError as exc:
        raise ValueError(f"scheduler: cannot connect to {address} {within} "
                         f"({exc.strerror or type(exc).__name__})") from None
    try:
        msg = loads(unpack_frames(body), deserialize=False)
    except Exception:  # noqa: BLE001 - whatever the bytes make the decoder raise
        msg = None
    if not isinstance(msg, dict) or not {"python", "pickle-protocol"} <= set(msg):
        raise ValueError(f"scheduler: {address} is not a Dask scheduler: its reply {body[:24]!r} is not a Dask "
                         f"handshake")
    return msg


#: s the caller waits past the deadline for the helper's own, more specific, timeout message
_GRACE_S = 0.25


def connect_scheduler(address: str, timeout_s: float | None = None):
    """A ``dask.distributed.Client`` of the scheduler at ``address`` with at least one worker,
    all within one deadline of ``timeout_s`` seconds (default :func:`scheduler_timeout`).

    Steps: :func:`probe_scheduler` and Dask's client, both in a helper thread (so that the
    deadline holds whatever a name lookup or the client's own handshake does: Dask's client
    waits for a handshake without a limit), then the wait for a worker.  ``ValueError`` naming
    ``scheduler`` and the deadline if a step fails or runs out of time; a client the helper
    gets after the deadline is closed by it.
    """
    from dask.distributed import Client

    timeout_s = scheduler_timeout(timeout_s)
    deadline = time.monotonic() + timeout_s
    box: dict[str, Any] = {"stage": "probe"}
    lock = threading.Lock()

    def connect() -> None:
        try:
            probe_scheduler(address, deadline, timeout_s)
            with lock:
                box["stage"] = "client"
            client = Client(address, timeout=max(deadline - time.monotonic(), 1e-3))
        except BaseException as exc:  # noqa: BLE001 - raised again in the caller's thread
            with lock:
                box["error"] = exc
            return
        with lock:
            if box.get("abandoned"):
                client.close()
            else:
                box["client"] = client

    helper = threading.Thread(target=connect, name="traydesign-dask-connect", daemon=True)
    helper.start()
    helper.join(max(deadline - time.monotonic(), 0.0) + _GRACE_S)
    with lock:
        client, error, stage = box.get("client"), box.get("error"), box["stage"]
        if client is None and error is None:
            box["abandoned"] = True
    if isinstance(error, ValueError):  # the probe's own one-line message
        raise ValueError(str(error)) from None
    if error is not None:
        text = str(error).splitlines()[0] if str(error) else ""
        raise ValueError(f"scheduler: cannot connect to {address} within {timeout_s:g} s "
                         f"({type(error).__name__}{': ' + text if text else ''})") from None
    if client is None:
        what = "no Dask handshake arrived" if stage == "probe" else "the Dask client did not connect"
        raise ValueError(f"scheduler: {address}: {what} within {timeout_s:g} s")
    try:
        client.wait_for_workers(1, timeout=max(deadline - time.monotonic(), 1e-3))
    except BaseException as exc:
        client.close()
        if isinstance(exc, (TimeoutError, OSError)) or type(exc).__name__ == "TimeoutError":
            raise ValueError(f"scheduler: {address} has no worker: none joined within {timeout_s:g} s (start one "
                             f"with 'dask worker {address}')") from None
        raise
    return client


@contextlib.contextmanager
def executor(kind: str = "local", scheduler: str | None = None, jobs: int | None = None,
             processes: bool = True, timeout_s: float | None = None) -> Iterator[_Backend]:
    """Make every :func:`pmap` inside the block run on ``kind`` (see the module docstring).

    ``jobs``: local processes per map, or LocalCluster workers (default: all cores);
    ignored with ``scheduler`` (the cluster has the workers it has).  ``processes=False``
    runs the LocalCluster's workers as threads of this process (for tests).  ``timeout_s``:
    the deadline of connecting to ``scheduler`` (:func:`connect_scheduler`).
    """
    check_executor(kind, scheduler, jobs)
    if scheduler is not None:
        scheduler_timeout(timeout_s)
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
            client = stack.enter_context(connect_scheduler(scheduler, timeout_s))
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
