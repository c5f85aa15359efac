"""One writer per campaign directory: an advisory lock on ``DIR/.lock``.

``run`` (fresh or ``--resume``) takes an exclusive ``fcntl.flock`` on ``DIR/.lock`` before it reads or writes
anything of the campaign and holds it for its whole life; the operating system releases it when the process
ends, however it ends (a kill -9 included), so a lock is never stale. The holder's pid is written into the
file, for the messages. A second writer is refused (:class:`rig.errors.InputError`, exit 2) naming that pid;
``check``, ``report`` and ``export`` refuse a campaign whose lock is held, because it is still being written
(:func:`refuse_if_running`). They only probe the lock (a shared lock taken and dropped at once) and never create
the file, so they work on a read-only copy of a campaign.

The file stays after the run: removing a lock file races with a process that has just opened it.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from rig.errors import InputError

LOCK = ".lock"


def _pid_in(fd: int) -> int | None:
    try:
        text = os.pread(fd, 64, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


def _same_file(fd: int, p: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(p)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _holder_text(pid: int | None) -> str:
    return f"pid {pid}" if pid is not None else "a process whose pid is not yet written"


def _busy(what: str, directory: Path, pid: int | None) -> InputError:
    return InputError(f"{what} {directory}: the campaign is being written by another run ({_holder_text(pid)} "
                      f"holds {directory / LOCK}); one writer per campaign: wait for it to end or stop it")


class CampaignLock:
    """The exclusive lock of one campaign directory, held until :meth:`release` (or the process ends)."""

    def __init__(self, directory: Path, fd: int):
        self.directory = Path(directory)
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, directory: str | os.PathLike, what: str = "--out") -> CampaignLock:
        """Lock ``directory`` (which must exist) for writing; InputError naming the holder if another
        process has it."""
        d = Path(directory)
        p = d / LOCK
        try:
            fd = os.open(p, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except IsADirectoryError:
            raise InputError(f"{what} {d}: {p} is a directory, not a lock file") from None
        except OSError as e:
            raise InputError(f"{what} {d}: cannot open the lock file {p} ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _pid_in(fd)
            os.close(fd)
            raise _busy(what, d, pid) from None
        except OSError as e:
            os.close(fd)
            raise InputError(f"{what} {d}: cannot lock {p} ({e.strerror})") from None
        if not _same_file(fd, p):      # removed or replaced between our open and our lock: another run's now
            os.close(fd)
            raise InputError(f"{what} {d}: the lock file {p} changed while it was being taken (another run is "
                             f"starting here)")
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        except OSError:
            pass          # the pid is only for messages; the lock itself is held
        return cls(d, fd)

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> CampaignLock:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def holder(directory: str | os.PathLike) -> int | None | bool:
    """The pid of the process writing the campaign in ``directory`` (True when the lock is held but the pid is
    unknown), or None when no process holds its lock."""
    p = Path(directory) / LOCK
    try:
        fd = os.open(p, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return None           # no lock file (an older campaign, or never run): nobody holds it
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _pid_in(fd)
            return pid if pid is not None else True
        except OSError:
            return None
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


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
        raise InputError(f"{directory}: the campaign is still running ({_holder_text(pid)} holds "
                         f"{Path(directory) / LOCK}); `{command}` reads a campaign once its run has ended")
