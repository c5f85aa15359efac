"""One writer per campaign directory: an advisory lock on the directory itself, and on ``DIR/.lock``.

``run`` (fresh or ``--resume``) takes an exclusive ``fcntl.flock`` on the campaign directory (a descriptor of the
directory itself, opened read-only) before it reads or writes anything of the campaign and holds it for its whole
life; the operating system releases it when the process ends, however it ends (a kill -9 included), so a lock is
never stale. No name can be taken away from under that lock: removing or replacing any file in the directory
(``DIR/.lock`` included) leaves it held. The writer also locks ``DIR/.lock`` and writes its pid into it, for the
messages and for a file system that cannot lock a directory (NFS emulates ``flock`` with locks that need a file
open for writing: there the file's lock alone holds, as it did before the directory's). A second writer is
refused (:class:`rig.errors.InputError`, exit 2) naming that pid (or saying it is not known, when ``.lock`` was
removed); ``check``, ``report`` and ``export`` refuse a campaign whose lock is held, because it is still being
written (:func:`refuse_if_running`). They only probe the locks (a shared lock taken and dropped at once) and
write nothing, so they work on a read-only copy of a campaign.

``.lock`` stays after the run (the pid of the last writer): removing a lock file races with a process that has
just opened it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

from rig.errors import InputError

LOCK = ".lock"


def _open_dir(directory: Path) -> int:
    """A read-only descriptor of the directory itself (the lock is taken on it)."""
    return os.open(directory, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)


def _pid_in(directory: Path) -> int | None:
    """The pid the holder wrote into ``directory/.lock`` (None: no such file, or no pid in it)."""
    try:
        fd = os.open(directory / LOCK, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError:
        return None
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    finally:
        os.close(fd)
    return int(text) if text.isdigit() else None


def _same_file(fd: int, p: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(p)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _flock_or_close(fd: int) -> OSError | None:
    """Take an exclusive lock on ``fd`` without waiting: None when taken; else ``fd`` is closed and the error
    returned (BlockingIOError, another process holding the lock, is raised instead)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise
    except OSError as e:
        os.close(fd)
        return e
    return None


def _lock_dir(d: Path, what: str) -> int | None:
    """An exclusive lock on the directory ``d`` itself: its descriptor, None when the file system cannot lock a
    directory; BlockingIOError when another process holds it."""
    try:
        fd = _open_dir(d)
    except NotADirectoryError:
        raise InputError(f"{what} {d}: not a directory") from None
    except OSError as e:
        raise InputError(f"{what} {d}: cannot open it to lock it ({e.strerror})") from None
    if _flock_or_close(fd) is not None:
        return None           # no directory locks here (NFS): the lock file's lock holds alone
    return fd


def _lock_file(d: Path, what: str) -> int:
    """An exclusive lock on ``d/.lock`` (created), with this process's pid written into it: its descriptor;
    BlockingIOError when another process holds it."""
    p = d / LOCK
    try:
        fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC, 0o666)
    except IsADirectoryError:
        raise InputError(f"{what} {d}: {p} is a directory, not a lock file") from None
    except OSError as e:
        raise InputError(f"{what} {d}: cannot open the lock file {p} ({e.strerror})") from None
    failed = _flock_or_close(fd)
    if failed is not None:
        raise InputError(f"{what} {d}: cannot lock {p} ({failed.strerror})")
    if not _same_file(fd, p):      # removed or replaced between our open and our lock: another run's now
        os.close(fd)
        raise InputError(f"{what} {d}: the lock file {p} changed while it was being taken (another run is "
                         f"starting here)")
    with contextlib.suppress(OSError):       # the pid is only for messages; the lock itself is held
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    return fd


def _probe(fd: int) -> bool:
    """Whether another process holds an exclusive lock on ``fd``'s file (a shared lock taken and dropped)."""
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    fcntl.flock(fd, fcntl.LOCK_UN)
    return False


def _holder_text(pid: int | None) -> str:
    return f"pid {pid}" if pid is not None else "a process whose pid is not known"


def _busy(what: str, directory: Path, pid: int | None) -> InputError:
    return InputError(f"{what} {directory}: the campaign is being written by another run ({_holder_text(pid)} "
                      f"holds the lock of {directory}); one writer per campaign: wait for it to end or stop it")


class CampaignLock:
    """The exclusive lock of one campaign directory, held until :meth:`release` (or the process ends)."""

    def __init__(self, directory: Path, fds: list[int]):
        self.directory = Path(directory)
        self._fds: list[int] = list(fds)

    @classmethod
    def acquire(cls, directory: str | os.PathLike, what: str = "--out", busy: str | None = None) -> CampaignLock:
        """Lock ``directory`` (which must exist) for writing; InputError naming the holder if another
        process has it. ``busy``: the refusal's text instead of the campaign's, for a lock that is not a
        campaign's (the directory's lock only: no ``.lock`` is added to the directory)."""
        d = Path(directory)
        fds: list[int] = []
        try:
            fd = _lock_dir(d, what)
            if fd is not None:
                fds.append(fd)
            if busy is None:
                fds.append(_lock_file(d, what))
        except BlockingIOError:
            for fd in fds:
                os.close(fd)
            if busy is not None:
                raise InputError(f"{what} {d}: {busy}") from None
            raise _busy(what, d, _pid_in(d)) from None
        except BaseException:
            for fd in fds:
                os.close(fd)
            raise
        return cls(d, fds)

    def release(self) -> None:
        while self._fds:
            fd = self._fds.pop()
            try:
                fcntl.flock(fd, fcntl.LOCK_UN)
            finally:
                os.close(fd)

    def __enter__(self) -> CampaignLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def holder(directory: str | os.PathLike) -> int | None | bool:
    """The pid of the process writing the campaign in ``directory`` (True when the lock is held but the pid is
    unknown), or None when no process holds its lock."""
    d = Path(directory)
    held = False
    for path, flags in ((d, os.O_RDONLY | os.O_DIRECTORY), (d / LOCK, os.O_RDONLY | os.O_NONBLOCK)):
        try:
            fd = os.open(path, flags | os.O_CLOEXEC)
        except OSError:
            continue              # no such directory or lock file: nobody holds that one
        try:
            held = _probe(fd)
        finally:
            os.close(fd)
        if held:
            break
    if not held:
        return None
    pid = _pid_in(d)
    return pid if pid is not None else True


def refuse_if_written(directory: str | os.PathLike, what: str = "--out") -> None:
    """InputError naming the holder if a run holds the lock of ``directory`` (the refusal :meth:`CampaignLock.acquire`
    gives), before anything else is said about what the directory holds."""
    h = holder(directory)
    if h is not None:
        raise _busy(what, Path(directory), None if h is True else h)


def refuse_if_running(directory: str | os.PathLike, command: str) -> None:
    """InputError if a run is writing the campaign in ``directory`` (``command`` would read partial data)."""
    h = holder(directory)
    if h is not None:
        pid = None if h is True else h
        raise InputError(f"{directory}: the campaign is still running ({_holder_text(pid)} holds its lock); "
                         f"`{command}` reads a campaign once its run has ended")
