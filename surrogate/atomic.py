"""Writing stored files so that a crash never loses them: atomic replacement, folder swaps, locks.

The rules every writer of stored data in railtwin follows (model pairs, training chunks, and the
jobs above them):

- A file is written to a temporary file in the same folder, flushed and ``fsync``-ed, then
  renamed over its final name (``os.replace``, atomic on POSIX), and the folder is ``fsync``-ed
  so that the rename itself survives a power cut. A reader sees the old file or the new one,
  never a part of either.
- A whole folder is replaced by building the new one beside it and swapping the two names in
  one step (Linux ``renameat2(RENAME_EXCHANGE)``; elsewhere two renames with a recovery rule,
  see :func:`swap_folders`).
- A folder being written is locked (``flock`` on a lock file beside it): a second writer gets a
  one-line error at once instead of mixing the folder; readers take a shared lock and are
  refused while a writer works. Locks are released by the kernel when their process dies, so a
  crash never leaves a folder locked.

Temporary files are named ``.NAME.PID.tmp`` (hidden, next to ``NAME``);
:func:`remove_stale_temporaries` removes those left by killed processes.
"""

from __future__ import annotations

import ctypes
import errno
import fcntl
import logging
import os
import re
import shutil
from contextlib import contextmanager
from pathlib import Path

from physics.errors import InputError

log = logging.getLogger(__name__)

_TMP = re.compile(r"^\..+\.(\d+)\.tmp$")


def temporary_path(path) -> Path:
    """The temporary name of ``path`` for this process (same folder, hidden)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def fsync_dir(folder) -> None:
    """``fsync`` a folder so that renames and deletions in it are durable."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_file(path) -> None:
    """``fsync`` a file's content to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_durably(tmp, path) -> None:
    """Rename ``tmp`` over ``path`` (atomic) and ``fsync`` the folder."""
    os.replace(tmp, path)
    fsync_dir(Path(path).parent)


def write_bytes_atomic(path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically and durably (temporary file, fsync, rename).

    Raises
    ------
    InputError
        The file cannot be written (no permission, disk full, ...): one line naming it; the
        file as it was is untouched and the temporary file removed.
    """
    path = Path(path)
    tmp = temporary_path(path)
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        replace_durably(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise cannot_write(path, exc) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path


def cannot_write(path, exc: OSError) -> InputError:
    """The one-line error for a stored file or folder that cannot be written."""
    return InputError(f"cannot be written ({exc.strerror or exc}); what was stored there is "
                      "unchanged", file=path)


def make_folder(folder) -> Path:
    """``mkdir -p`` with a one-line error."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise cannot_write(folder, exc) from None
    return folder


def remove_stale_temporaries(folder, stem: str | None = None) -> int:
    """Delete ``.NAME.PID.tmp`` files in ``folder`` whose process is gone; returns how many.

    ``stem`` restricts it to temporaries of names starting with ``stem``.
    """
    n = 0
    for p in Path(folder).glob(".*.tmp"):
        m = _TMP.match(p.name)
        if m is None or (stem is not None and not p.name[1:].startswith(stem)):
            continue
        if _pid_alive(int(m.group(1))):
            continue
        p.unlink(missing_ok=True)
        n += 1
    return n


def is_temporary(name: str) -> bool:
    """Whether ``name`` is a temporary file written by :func:`temporary_path`."""
    return _TMP.match(name) is not None


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


# -- locks ---------------------------------------------------------------------------------

def lock_path(target) -> Path:
    """The lock file of a folder or file ``target``: ``.NAME.lock`` beside it.

    Beside, not inside: the lock stays valid while :func:`swap_folders` moves the folder.
    """
    target = Path(target).absolute()
    return target.with_name(f".{target.name}.lock")


@contextmanager
def locked(target, *, shared: bool = False, wait: bool = False, what: str = "folder"):
    """Hold a lock on ``target`` (a folder or file path) for the ``with`` block.

    Parameters
    ----------
    target : path
        What is locked; the lock file is :func:`lock_path` ``(target)`` (its parent must exist).
    shared : bool
        A reader's lock (any number at once, none while a writer holds it); else a writer's.
    wait : bool
        Wait for the lock instead of failing at once.
    what : str
        What ``target`` is, for the message.

    Raises
    ------
    InputError
        The lock is held by another process (and ``wait`` is False): one line naming
        ``target`` and the holder's pid.

    Notes
    -----
    ``flock`` on ``.NAME.lock``; the writer deletes the file when it is done. A process that
    opened the file before it was deleted notices (its descriptor's inode is no longer the
    path's) and opens it again, so two holders never lock two different files.
    """
    path = lock_path(target)
    mode = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
    while True:
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            if shared:
                raise  # a reader may go on without a lock (see the callers)
            raise cannot_write(path, exc) from None
        try:
            fcntl.flock(fd, mode | (0 if wait else fcntl.LOCK_NB))
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            verb = "is being written" if shared else "is in use"
            raise InputError(f"{what} {verb} by another railtwin process"
                             f"{f' (pid {holder})' if holder else ''}: wait for it to finish "
                             "or use another path", file=target) from None
        except BaseException:
            os.close(fd)
            raise
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)  # deleted by its last holder meanwhile: lock the new one
    try:
        if not shared:
            os.ftruncate(fd, 0)
            os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        _release(fd, path)


def _read_holder(fd) -> str:
    try:
        return os.pread(fd, 32, 0).decode(errors="replace").strip()
    except OSError:
        return ""


def _release(fd, path: Path) -> None:
    try:
        # delete the file only when nobody else holds it (an exclusive lock proves it)
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        try:
            if os.fstat(fd).st_ino == os.stat(path).st_ino:
                path.unlink()
        except FileNotFoundError:
            pass
    except BlockingIOError:
        pass
    finally:
        os.close(fd)


# -- folder swaps --------------------------------------------------------------------------

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux renameat2 RENAME_EXCHANGE); False if unsupported."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p,
                          ctypes.c_uint]
    if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EPERM):
        return False
    raise OSError(err, os.strerror(err), str(a))


def trash_path(folder) -> Path:
    """Where :func:`swap_folders` puts the replaced folder until it is deleted."""
    folder = Path(folder).absolute()
    return folder.with_name(f"{folder.name}.replaced")


def swap_folders(folder, new) -> None:
    """Put the complete folder ``new`` in place of ``folder``, then delete the old one.

    On Linux the two names are exchanged in one ``renameat2(RENAME_EXCHANGE)`` call: at every
    moment ``folder`` is the old set or the new one. Where that call does not exist, ``folder``
    is renamed to :func:`trash_path` first and ``new`` to ``folder`` second; a crash between the
    two leaves ``folder`` missing and the old set in the trash, which
    :func:`recover_swap` (called by the next writer) puts back. The caller holds the lock of
    ``folder``.
    """
    folder, new = Path(folder).absolute(), Path(new).absolute()
    trash = trash_path(folder)
    if trash.exists():
        shutil.rmtree(trash)
    if _exchange(folder, new):
        fsync_dir(folder.parent)
        os.rename(new, trash)
    else:
        os.rename(folder, trash)
        os.rename(new, folder)
    fsync_dir(folder.parent)
    shutil.rmtree(trash)


def recover_swap(folder) -> None:
    """Finish or undo a :func:`swap_folders` that a crash interrupted (caller holds the lock).

    ``folder`` missing and its trash present: the crash fell between the two renames of the
    fallback; the old set goes back in place. Both present: the swap was complete; the trash is
    deleted.
    """
    folder = Path(folder).absolute()
    trash = trash_path(folder)
    if not trash.exists():
        return
    if folder.exists():
        log.info("removing %s, left by an interrupted replacement", trash)
        shutil.rmtree(trash)
    else:
        log.warning("restoring %s from %s (a replacement was interrupted)", folder, trash)
        os.rename(trash, folder)
        fsync_dir(folder.parent)
