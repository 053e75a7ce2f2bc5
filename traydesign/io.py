"""Small I/O helpers: checked output paths, atomic writes, folders replaced as a whole, capped
reads, and JSON that never holds NaN or inf.

Every output goes through a temporary name and a rename, so nothing is ever half-written:
:func:`atomic_write_text` and friends for one file (only ever over a regular file: a device,
FIFO, socket or folder in the way is refused, never renamed over), :func:`replace_folder` for a
folder a command owns (built beside the target, swapped in, the old one removed).
:func:`check_writable` refuses, before any work, a path these could not write.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import errno
import glob
import json
import math
import os
import re
import shutil
import stat
import tempfile
import uuid
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

#: longest name of one path component, bytes (Linux file systems: ext4, xfs, btrfs, tmpfs)
NAME_MAX = 255
#: longest path the kernel takes, bytes
PATH_MAX = 4096
#: bytes of the target's name kept in a temporary name (so a 255-byte name still has a temporary one)
_TMP_NAME_BYTES = 64


def jsonable(obj: Any) -> Any:
    """Convert numpy scalars/arrays to plain Python; non-finite floats become ``None``."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist())
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if isinstance(obj, np.bool_):
        return bool(obj)
    return obj


def dumps(obj: Any, indent: int | None = 2) -> str:
    """JSON text of ``obj`` (``indent=None``: one line)."""
    return json.dumps(jsonable(obj), indent=indent, sort_keys=False)


# --------------------------------------------------------------------------- what a path is
def file_kind(path: str | Path) -> str | None:
    """What stands at ``path`` when it is not a regular file: ``"folder"``, ``"FIFO"``,
    ``"socket"``, ``"character device"``, ``"block device"``, prefixed ``"symbolic link to a "``
    when a link leads there; ``None`` for a regular file, a link to one, or nothing (a dangling
    link included: a rename replaces the link itself)."""
    try:
        st = os.stat(path)
    except OSError:  # nothing there (or a component is not a folder): nothing to refuse here
        return None
    mode = st.st_mode
    kind = ("folder" if stat.S_ISDIR(mode) else "FIFO" if stat.S_ISFIFO(mode) else "socket" if stat.S_ISSOCK(mode)
            else "character device" if stat.S_ISCHR(mode) else "block device" if stat.S_ISBLK(mode)
            else None if stat.S_ISREG(mode) else "special file")
    if kind is not None and os.path.islink(path):
        return f"symbolic link to a {kind}"
    return kind


def _check_text(name: str, text: str) -> None:
    """A path given at all: not empty, no NUL (which no system call takes)."""
    if text.strip() == "":
        raise ValueError(f"{name}: empty path")
    if "\x00" in text:
        raise ValueError(f"{name}: the path {text.split(chr(0))[0]!r}... holds a NUL byte")


def _check_name(name: str, text: str) -> None:
    """The path's text: not empty, no NUL, every component and the whole within the kernel's limits."""
    _check_text(name, text)
    if len(os.fsencode(text)) > PATH_MAX:
        raise ValueError(f"{name}: the path is {len(os.fsencode(text)):,} bytes long, above the limit of "
                         f"{PATH_MAX:,} bytes")
    for part in Path(text).parts:
        n = len(os.fsencode(part))
        if n > NAME_MAX:
            raise ValueError(f"{name}: the name {part[:24]}... is {n} bytes long, above the file system's limit of "
                             f"{NAME_MAX} bytes per name")


def _looks_like_folder(text: str) -> bool:
    """``dir/``, ``.``, ``..``, ``x/.``: a path written as a folder (``Path`` would drop the slash)."""
    t = text.rstrip()
    return t.endswith(("/", os.sep)) or t in (".", "..") or t.endswith(("/.", "/.."))


def check_writable(name: str, path: str | Path, folder: bool, replace: bool = False) -> Path:
    """Refuse, before any work, an output path that cannot be written; returns it as a ``Path``.

    ``folder``: the path is a folder to create or write into (else a file, written through a
    temporary file in its folder).  ``replace``: the folder is swapped in by a rename, so its
    parent must be writable too.  ``ValueError`` naming ``name`` and the path when the path is
    empty, holds a NUL or a name longer than the file system takes, is a file where a folder is
    wanted, is written as a folder (``new/``) or is anything but a regular file where a file is
    wanted (a folder, FIFO, socket, device, or a link to one), lies under a file, or when the
    folder that would be written (the path, or its nearest existing parent) refuses a file: the
    check creates one uniquely named empty file there and removes it at once, which also finds
    what permission bits do not tell (a read-only file system, a pseudo file system, root's
    bypass).  Nothing else is created or changed.
    """
    text = os.fspath(path) if not isinstance(path, str) else path
    _check_name(name, text)
    if not folder and _looks_like_folder(text):
        raise ValueError(f"{name}: {text} is written as a folder, expected a file name")
    p = Path(text)
    full = p.absolute()
    for q in reversed(full.parents):  # every existing component above must be a folder
        if os.path.lexists(q) and not q.is_dir():
            raise ValueError(f"{name}: {q} is a file, so {p} cannot be created inside it")
    if os.path.lexists(full):
        if folder and not full.is_dir():
            raise ValueError(f"{name}: {p} is a file, expected a folder")
        kind = None if folder else file_kind(full)
        if kind is not None and kind.endswith("folder"):
            raise ValueError(f"{name}: {p} is a {kind}, expected a file name")
        if kind is not None:
            raise ValueError(f"{name}: {p} is a {kind}, not a regular file; refusing to replace it")
    targets = []
    if folder and full.is_dir():
        targets.append(full)
    if not (folder and full.is_dir()) or replace:
        q = full.parent
        while not q.exists():
            q = q.parent
        targets.append(q)
    if not folder and full.exists() and not os.access(full, os.W_OK):
        raise ValueError(f"{name}: {p} is read-only ({_why_readonly(full)})")
    for d in targets:
        if not os.access(d, os.W_OK | os.X_OK):
            raise ValueError(f"{name}: cannot write into {d} ({_why_readonly(d)})")
        _probe(name, p, d)
    return p


def _probe(name: str, path: Path, folder: Path) -> None:
    """Create and remove an empty file in ``folder``; ``ValueError`` naming ``name`` and ``path`` if it cannot be."""
    try:
        fd, tmp = tempfile.mkstemp(dir=folder, prefix=".traydesign-probe-")
    except OSError as exc:
        where = "" if folder == path.absolute() else f" ({folder} refuses new files)"
        raise ValueError(f"{name}: cannot write {path}{where}: {exc.strerror or exc}") from None
    os.close(fd)
    os.unlink(tmp)


def _why_readonly(path: Path) -> str:
    try:
        if os.statvfs(path).f_flag & os.ST_RDONLY:
            return "read-only file system"
    except OSError:
        pass
    return "permission denied"


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    umask = os.umask(0)
    os.umask(umask)
    return umask


def _short(name: str) -> str:
    """``name`` cut to at most :data:`_TMP_NAME_BYTES` bytes (for a temporary name beside it)."""
    while len(os.fsencode(name)) > _TMP_NAME_BYTES:
        name = name[:-1]
    return name


# --------------------------------------------------------------------------- one file
def _check_replaceable(path: Path) -> None:
    kind = file_kind(path) if os.path.lexists(path) else None
    if kind is not None and kind.endswith("folder"):
        raise ValueError(f"{path}: is a {kind}, expected a file name")
    if kind is not None:
        raise ValueError(f"{path}: is a {kind}, not a regular file; not replaced")


def _atomic(path: Path, write) -> None:
    """Write ``path`` through ``write(binary file)`` into a temporary file beside it and a rename.

    Only a regular file (or nothing) at ``path`` is ever replaced: the check runs before the
    write and again right before the rename (``ValueError``).  A file-system error names
    ``path``, never the temporary file."""
    path = Path(path)
    _check_replaceable(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{_short(path.name)}.", suffix=".tmp")
    except OSError as exc:
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; results are ordinary files
        _check_replaceable(path)  # again: something may have appeared there meanwhile
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename in (None, tmp):  # e.g. ENOSPC while writing
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file and rename: never half-written."""
    _atomic(path, lambda fh: fh.write(text.encode()))


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` via a temporary file and rename: never half-written."""
    _atomic(path, lambda fh: fh.write(data))


def atomic_write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, dumps(obj) + "\n")


def atomic_savez(path: Path, **arrays) -> None:
    """``numpy.savez_compressed`` through a temporary file."""
    _atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


# --------------------------------------------------------------------------- a folder a command owns
def check_owned_folder(name: str, path: str | Path, is_ours: Callable[[Path], bool], what: str) -> Path:
    """Refuse, before any work, an output folder that :func:`replace_folder` could not replace.

    The folder must be new, empty, or ``is_ours(folder)`` (an earlier output of the command):
    the swap removes everything it held.  ``what`` says what an earlier output holds, for the
    error (``"no controller.json of traydesign codegen"``).  Also refused: a mount point (it
    cannot be renamed) and what :func:`check_writable` refuses with ``replace``.
    """
    p = check_writable(name, path, folder=True, replace=True)
    _check_replace(name, p, is_ours, what)
    return p


def _check_replace(name: str, p: Path, is_ours: Callable[[Path], bool], what: str) -> None:
    if not os.path.lexists(p):
        return
    if not p.is_dir():
        raise ValueError(f"{name}: {p} is a file, expected a folder")
    if os.path.ismount(p):
        raise ValueError(f"{name}: {p} is a mount point, which cannot be replaced; choose a folder inside it")
    if any(p.iterdir()) and not is_ours(p):
        raise ValueError(f"{name}: {p} is not empty and was not written by this command ({what}); it is replaced "
                         "as a whole, so choose a new or empty folder")


@contextlib.contextmanager
def replace_folder(name: str, target: str | Path, is_ours: Callable[[Path], bool], what: str) -> Iterator[Path]:
    """A new empty folder beside ``target`` to build the output in, put in place of ``target``
    when the block ends without an error.

    On success the old ``target`` (new, empty or ``is_ours``: checked again here, as in
    :func:`check_owned_folder`) is gone and the new folder is in its place: exchanged in one
    ``renameat2(RENAME_EXCHANGE)`` where the file system has it, else renamed away, the new one
    renamed in (the old one renamed back if that fails) and the old one removed; a run killed
    between the two renames leaves the old folder as ``.NAME.old-*`` beside it.  On an error
    the scratch folder and any parent this created are removed and ``target`` is as it was.
    A ``target`` that is a symbolic link to a folder: the folder it leads to is replaced.
    """
    target = Path(os.path.realpath(target)) if os.path.islink(target) else Path(target).absolute()
    _check_replace(name, target, is_ours, what)
    for stale in target.parent.glob(f".{glob.escape(_short(target.name))}.old-*"):  # a run killed mid-swap
        if re.fullmatch(r"[0-9a-f]{8}", stale.name.rsplit(".old-", 1)[1]) and stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
    created = _missing_parents(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    scratch = None
    try:
        scratch = Path(tempfile.mkdtemp(dir=target.parent, prefix=f".{_short(target.name)}.new-"))
        yield scratch
        os.chmod(scratch, stat.S_IMODE(os.stat(target).st_mode) if target.is_dir() else 0o777 & ~_umask())
        _check_replace(name, target, is_ours, what)  # again: the block may have run for minutes
        _swap(scratch, target)
    except BaseException:
        if scratch is not None:
            shutil.rmtree(scratch, ignore_errors=True)
        for d in created:  # deepest first; only if still empty
            with contextlib.suppress(OSError):
                d.rmdir()
        raise


def _missing_parents(target: Path) -> list[Path]:
    """The parents of ``target`` that do not exist yet, deepest first."""
    out, q = [], target.parent
    while not q.exists():
        out.append(q)
        q = q.parent
    return out


def _swap(new: Path, target: Path) -> None:
    """Put the folder ``new`` in the place of ``target`` (a folder or nothing), then remove the old one."""
    if not os.path.lexists(target):
        os.rename(new, target)
        return
    if _exchange(new, target):  # new now holds the old contents
        shutil.rmtree(new, ignore_errors=True)
        return
    old = target.parent / f".{_short(target.name)}.old-{uuid.uuid4().hex[:8]}"
    os.rename(target, old)
    try:
        os.rename(new, target)
    except BaseException:
        os.rename(old, target)
        raise
    shutil.rmtree(old, ignore_errors=True)


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap the entries ``a`` and ``b`` in one step (Linux ``renameat2``); ``False`` where the
    C library or the file system does not offer it."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    fn.restype = ctypes.c_int
    if fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.EOPNOTSUPP, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(b))


# --------------------------------------------------------------------------- reading input files
def read_regular(name: str, path: str | Path, max_bytes: int, why: str = "") -> bytes:
    """The bytes of the input file ``path``: a regular file (or a link to one) of at most
    ``max_bytes``.  ``ValueError`` naming ``name`` and the path for a missing file, a folder,
    FIFO, device or socket (opened without blocking, then checked), or a larger file (``why``:
    the reason of the cap, for the error).  Reads at most ``max_bytes + 1`` bytes, so a file
    growing meanwhile is refused too."""
    text = os.fspath(path)
    _check_text(name, text)
    kind = file_kind(text) if os.path.lexists(text) else None
    if kind is not None:  # a socket cannot be opened at all, a FIFO would block: say what it is
        raise ValueError(f"{name}: {text} is a {kind}, not a regular file")
    try:
        fd = os.open(text, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise ValueError(f"{name}: no such file {text!r}") from None
    except OSError as exc:
        raise ValueError(f"{name}: cannot read {text} ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{name}: {text} is a {file_kind(text) or 'special file'}, not a regular file")
        limit = f"the limit of {max_bytes:,} bytes" + (f" ({why})" if why else "")
        if st.st_size > max_bytes:
            raise ValueError(f"{name}: {text} is {st.st_size:,} bytes, above {limit}")
        want = min(st.st_size, max_bytes) + 1  # one read of the stated size: no copy of a large file
        parts, total = [], 0
        while total <= max_bytes:
            b = os.read(fd, want - total if total < want else 1 << 20)
            if not b:
                break
            parts.append(b)
            total += len(b)
        if total > max_bytes:
            raise ValueError(f"{name}: {text} grew above {limit} while it was read")
        return parts[0] if len(parts) == 1 else b"".join(parts)
    except OSError as exc:
        raise ValueError(f"{name}: cannot read {text} ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
