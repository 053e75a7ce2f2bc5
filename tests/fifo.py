"""A FIFO with a writer behind it, for the tests that an input file which is a FIFO is refused
unread: if a regression opens it, the writer feeds it and the test fails instead of hanging."""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path


@contextlib.contextmanager
def fed_fifo(path: Path, data: bytes = b"{}"):
    """Make the FIFO ``path`` and feed ``data`` to whoever opens it; on exit release the writer if
    nothing read it."""
    os.mkfifo(path)

    def writer():
        fd = os.open(path, os.O_WRONLY)
        os.write(fd, data)
        os.close(fd)

    t = threading.Thread(target=writer, daemon=True)
    t.start()
    try:
        yield path
    finally:
        if t.is_alive():
            fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)
            t.join(5)
            os.close(fd)
