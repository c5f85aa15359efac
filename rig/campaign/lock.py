"""One writer per campaign directory: an advisory lock on the directory itself.

``run`` (fresh or ``--resume``) takes an exclusive ``fcntl.flock`` on the campaign directory (a descriptor of the
directory itself, opened read-only) before it reads or writes anything of the campaign and holds it for its whole
life; the operating system releases it when the process ends, however it ends (a kill -9 included), so a lock is
never stale. No name can be taken away from under the lock: removing or replacing any file in the directory
(``DIR/.lock`` included) leaves it held. The holder writes its pid into ``DIR/.lock``, for the messages only. A
second writer is refused (:class:`rig.errors.InputError`, exit 2) naming that pid (or saying it is not known, when
``.lock`` was removed); ``check``, ``report`` and ``export`` refuse a campaign whose lock is held, because it is
still being written (:func:`refuse_if_running`). They only probe the lock (a shared lock taken and dropped at
once) and write nothing, so they work on a read-only copy of a campaign.

``.lock`` stays after the run (the pid of the last writer).
"""

from __future__ import annotations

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


def _write_pid(directory: Path) -> None:
    """Write this process's pid into ``directory/.lock`` (for the messages; the lock does not depend on it)."""
    try:
        fd = os.open(directory / LOCK, os.O_WRONLY | os.O_CREAT | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC,
                     0o666)
    except OSError:
        return
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
    except OSError:
        pass
    finally:
        os.close(fd)


def _holder_text(pid: int | None) -> str:
    return f"pid {pid}" if pid is not None else "a process whose pid is not known"


def _busy(what: str, directory: Path, pid: int | None) -> InputError:
    return InputError(f"{what} {directory}: the campaign is being written by another run ({_holder_text(pid)} "
                      f"holds the lock of {directory}); one writer per campaign: wait for it to end or stop it")


class CampaignLock:
    """The exclusive lock of one campaign directory, held until :meth:`release` (or the process ends)."""

    def __init__(self, directory: Path, fd: int):
        self.directory = Path(directory)
        self._fd: int | None = fd

    @classmethod
    def acquire(cls, directory: str | os.PathLike, what: str = "--out", busy: str | None = None) -> CampaignLock:
        """Lock ``directory`` (which must exist) for writing; InputError naming the holder if another
        process has it. ``busy``: the refusal's text instead of the campaign's (a lock that is not a campaign's:
        no pid is written, so nothing is added to the directory)."""
        d = Path(directory)
        try:
            fd = _open_dir(d)
        except NotADirectoryError:
            raise InputError(f"{what} {d}: not a directory") from None
        except OSError as e:
            raise InputError(f"{what} {d}: cannot open it to lock it ({e.strerror})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            if busy is not None:
                raise InputError(f"{what} {d}: {busy}") from None
            raise _busy(what, d, _pid_in(d)) from None
        except OSError as e:
            os.close(fd)
            raise InputError(f"{what} {d}: cannot lock it ({e.strerror})") from None
        if busy is None:
            _write_pid(d)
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
    d = Path(directory)
    try:
        fd = _open_dir(d)
    except OSError:
        return None           # no such directory (or not one): nobody holds it
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _pid_in(d)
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
        raise InputError(f"{directory}: the campaign is still running ({_holder_text(pid)} holds its lock); "
                         f"`{command}` reads a campaign once its run has ended")
