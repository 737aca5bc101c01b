"""Output folders that survive concurrent writers, kills and typos.

Every command that writes into a folder (``uavswarm train``, ``adapt``, ``evaluate``,
``render``, ``reproduce``, ``study``) does so under :func:`hold`:

* **one writer per folder.**  ``hold`` takes an exclusive ``fcntl.flock`` on ``OUT/.uavswarm.lock``
  and writes the holder's pid (and host) into it; a second process asking for the same folder
  fails at once with a ``RunFolderBusy`` naming that pid.  The operating system drops the lock
  when its process ends, however it ends (SIGKILL, a crash, a reboot), so a lock file left by
  a dead process is simply taken over: there is no stale lock to clear by hand.  The lock is
  per process and re-entrant (``uavswarm train`` holds its folder, and ``scenarios.train.train``
  inside it asks again).
* **no torn files.**  :func:`replacing` writes a file beside its target under a temporary
  name, ``<name>.<pid>.<random>.tmp``, and renames it over the target (``os.replace``, atomic
  on POSIX): a reader, or a writer killed mid-write, sees the old file or the new one, never a
  mixture.  Temporary files of dead writers (their pid no longer runs; ``agents.checkpoint``
  names its own the same way) are removed when a folder is next held (:func:`clean_stale`).
* **outputs checked first.**  :func:`check_outputs` refuses, before any computation, an
  ``--out`` that is a file, an output name that is a folder, and an output that is one of the
  command's own inputs (``uavswarm adapt D/adapted.pt --out D``).
* **errors that name the path.**  A folder that cannot be created is a ``ConfigError``
  naming it as the ``--out``; a write that fails (a full disk, a file-size limit) is an
  ``OSError`` whose ``filename`` is the file being written, which the command line prints.
* **nothing left by a failed command.**  When the outermost :func:`hold` of a folder ends
  with an exception, the lock file it created is removed, and the folders it created (the
  ``--out`` and its missing parents) if they are left empty.
"""

from __future__ import annotations

import errno
import fcntl
import os
import re
import socket
import tempfile
import threading
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

from uavswarm.config import ConfigError

LOCK_NAME = ".uavswarm.lock"
BUSY = "is in use by another uavswarm process"
"""The words of every :class:`RunFolderBusy` message (how ``uavswarm sweep`` recognises one in
a cell's log, where the command line printed it)."""


class RunFolderBusy(ConfigError):
    """Another process holds the folder's lock: ``folder`` (a Path) and ``holder`` ('pid N',
    and the host when not this one) say which and whose.  A ``ConfigError`` to the command line
    (exit code 2, like every refused input); ``uavswarm sweep`` tells it apart (a cell whose
    folder is busy waits and is retried, it is not a bad input)."""

    def __init__(self, folder: Path, holder: str, lock_path: Path) -> None:
        super().__init__(f"{folder} {BUSY} ({holder}, see "
                         f"{lock_path}); wait for it to finish or choose another --out")
        self.folder, self.holder, self.lock_path = folder, holder, lock_path

    def __reduce__(self):  # picklable (Ray sends a trial's exception to the driver)
        return type(self), (self.folder, self.holder, self.lock_path)


_held: dict[tuple[int, int], list] = {}  # (st_dev, st_ino) of a held folder -> [fd, depth]
_guard = threading.Lock()
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def _holder(lock_path: Path) -> str:
    """'pid N' (and the host, when not this one) from a lock file; the holder writes it just
    after taking the lock, so an empty file is read again for a moment."""
    text = ""
    for _ in range(25):
        try:
            text = lock_path.read_text().strip()
        except OSError:
            text = ""
        if text:
            break
        time.sleep(0.02)
    pid, _, host = text.partition(" ")
    if not pid:
        return "pid unknown"
    return f"pid {pid}" + (f" on {host}" if host and host != socket.gethostname() else "")


def _lock(folder: Path) -> int:
    """An open descriptor of ``folder``'s lock file, flock-ed exclusively, with our pid in it.

    A holder removes the lock file (while it still holds it) when it leaves the folder empty
    (:func:`hold`), so a lock taken on a file that is no longer the one at ``LOCK_NAME`` is
    let go and taken again on the current one."""
    lock_path = folder / LOCK_NAME
    while True:
        fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            os.close(fd)
            if e.errno not in (errno.EAGAIN, errno.EACCES, errno.EWOULDBLOCK):
                raise
            raise RunFolderBusy(folder, _holder(lock_path), lock_path) from None
        try:
            current = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:
            break
        os.close(fd)
        ensure_folder(folder)
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
    return fd


def os_error(e: OSError) -> str:
    """An ``OSError`` in one line that names its file, with a hint for a full disk."""
    where = f"{e.filename}: " if e.filename else ""
    full = e.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
    return (f"{where}{e.strerror or e}"
            + (" (the disk is full, or a file-size or quota limit is reached)" if full else ""))


def _not_a_file(out: str | Path) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} is a file; --out takes a folder")
    return out


def ensure_folder(out: str | Path) -> Path:
    """``out`` as a folder, created if missing; a file there, or a folder that cannot be
    created, is a ``ConfigError`` naming it as the ``--out``."""
    out = _not_a_file(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ConfigError(f"--out {out}: cannot create this folder ({e.strerror}"
                          + (f": {e.filename}" if e.filename and str(e.filename) != str(out)
                             else "") + ")") from None
    return out


def _missing(out: Path) -> list[Path]:
    """``out`` and those of its parents that do not exist, innermost first."""
    missing = []
    for p in (out, *out.parents):
        if p.exists() or p.is_symlink():
            break
        missing.append(p)
    return missing


def _leave(out: Path, fd: int, created: list[Path], drop_lock: bool) -> None:
    """Let go of ``out``'s lock (``fd``).  The lock file is removed first (still holding it)
    when ``drop_lock`` or when nothing else is in the folder; then the folders of ``created``
    that are left empty."""
    lock = out / LOCK_NAME
    try:
        if drop_lock or [p.name for p in out.iterdir()] == [LOCK_NAME]:
            lock.unlink()
        for p in created:
            p.rmdir()
    except OSError:  # another writer came in, or a folder is not empty: leave the rest
        pass
    finally:
        os.close(fd)  # releases the flock


@contextmanager
def hold(out: str | Path, log=print) -> Iterator[Path]:
    """While inside: this process is the only writer of folder ``out`` (created if missing; see
    the module docstring).  On first taking the lock, temporary files of dead writers are
    removed, each one reported through ``log`` (None: silently).  When the outermost
    ``hold`` ends with an exception (a failed command), a lock file it created is removed, and
    so are the folders it created that are left empty; a folder left holding nothing but the
    lock is emptied of it however the command ended."""
    created = _missing(Path(out))
    out = ensure_folder(out)
    st = out.stat()
    key = (st.st_dev, st.st_ino)
    with _guard:
        entry = _held.get(key)
        if entry is None:
            new_lock = not (out / LOCK_NAME).exists()
            entry = _held[key] = [_lock(out), 0, created, new_lock]
            clean_stale(out, log)
        entry[1] += 1
    failed = True
    try:
        yield out
        failed = False
    finally:
        with _guard:
            entry[1] -= 1
            if entry[1] == 0:
                del _held[key]
                _leave(out, entry[0], entry[2], drop_lock=failed and entry[3])


# ------------------------------------------------------------------------------ temp files
def temp_prefix(path: Path) -> str:
    """The prefix of a temporary file beside ``path``: ``<name>.<pid>.`` (then mkstemp's random
    part and ``.tmp``), which tells :func:`clean_stale` whose it is."""
    return f"{path.name}.{os.getpid()}."


@contextmanager
def replacing(path: str | Path) -> Iterator[Path]:
    """A temporary path beside ``path`` to write; when the block ends normally it is flushed to
    disk and renamed over ``path``, otherwise removed.  An ``OSError`` of the write that names
    no file (a full disk, a file-size limit) is raised again naming ``path``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=temp_prefix(path), suffix=".tmp")
    os.fchmod(fd, 0o666 & ~_UMASK)  # mkstemp's 0600 would hide the file from other users
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as e:
        Path(tmp).unlink(missing_ok=True)
        if e.filename is None or str(e.filename) == tmp:
            raise OSError(e.errno, e.strerror, str(path)) from e
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text(path: str | Path, text: str) -> None:
    """``path.write_text(text)``, atomically (:func:`replacing`)."""
    with replacing(path) as tmp:
        tmp.write_text(text)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


def _is_stale(name: str) -> bool:
    """Whether ``name`` is a temporary file of a dead writer: ``<name>.<pid>.<random>.tmp``
    whose pid no longer runs (ours is a live thread's), or a pid-less one of a writer that
    held no lock: ``<name>.pt.<random>.tmp`` (checkpoints of older versions) and
    ``tmp<random>.tmp`` (``uavswarm.save_tasks``, mkstemp's default name)."""
    if re.fullmatch(r"tmp[a-z0-9_]{8}\.tmp", name):
        return True
    parts = name[:-4].rsplit(".", 2) if name.endswith(".tmp") else []
    if len(parts) != 3:
        return False
    if parts[1] == "pt":
        return True
    return parts[1].isdigit() and int(parts[1]) != os.getpid() and not _alive(int(parts[1]))


def clean_stale(out: Path, log=None) -> list[Path]:
    """Remove the temporary files in ``out`` left by writers that died before renaming them
    (see :func:`replacing` and :func:`_is_stale`; the caller holds the folder, so no live
    uavswarm process is writing them).  Returns the removed paths."""
    removed = [p for p in sorted(out.iterdir()) if _is_stale(p.name)]
    for p in removed:
        p.unlink(missing_ok=True)
        if log is not None:
            log(f"removed {p}, a temporary file its writer (killed?) left behind")
    return removed


# ------------------------------------------------------------------------------ checks
def _same_file(a: Path, b: str | Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): nothing to overwrite
        return False


def check_outputs(out: str | Path, names: Iterable[str],
                  inputs: Iterable[str | Path | None] = ()) -> Path:
    """Refuse, before any work, what would fail or destroy at writing time: ``out`` a file,
    an output ``out/<name>`` a folder, or an output that is one of ``inputs`` (the files the
    command reads; None entries are skipped).  Returns ``out`` as a Path."""
    out = _not_a_file(out)
    inputs = [p for p in inputs if p is not None]
    for name in names:
        target = out / name
        if target.is_dir():
            raise ConfigError(f"{target} is a folder; this command writes a file there")
        for src in inputs:
            if _same_file(target, src):
                raise ConfigError(f"--out {out} would overwrite this command's input {src} "
                                  f"with its {name}; choose another --out")
    return out
