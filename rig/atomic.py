"""Atomic file writes: a file (or folder) with its final name is always whole.

Everything the rig writes for others to read (episode MCAP files, the journal rewrite, ``config.toml``,
``summary.json``, reports, PCD files, object folders, exports) goes through here. The data is written under a
temporary name unique to this process in the same directory, flushed and fsynced, then renamed over the final
name (``os.replace`` is atomic on POSIX within one file system). On any error the temporary file is removed and
the final name is left as it was. Temporary files and folders are created with the usual permissions (0o666 and
0o777 less the process umask, as ``open`` and ``mkdir`` give), so the renamed result is readable like any other
file the rig writes (``tempfile.mkstemp`` / ``mkdtemp`` would make them private to the user).
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from pathlib import Path

from rig.errors import InputError


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


_TEMPORARY = re.compile(r"^\..+\.[0-9a-f]{12}\.tmp$")


def is_temporary(name: str) -> bool:
    """Whether a file name is one of :func:`_fresh`'s temporary names (``.<name>.<12 hex digits>.tmp``)."""
    return _TEMPORARY.match(name) is not None


def _fresh(final: Path, make) -> Path:
    """A new ``.<name>.<random>.tmp`` beside ``final``, created by ``make(path)`` (which fails if it exists)."""
    for _ in range(100):
        tmp = final.with_name(f".{final.name}.{secrets.token_hex(6)}.tmp")
        try:
            make(tmp)
        except FileExistsError:
            continue
        return tmp
    raise FileExistsError(f"no free temporary name beside {final}")


def _new_file(path: Path) -> None:
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends without error, fsync it and rename it to
    ``path``. The caller writes the temporary path by any means (a library's own writer)."""
    final = Path(path)
    try:
        tmp = _fresh(final, _new_file)
    except OSError as e:
        raise _named(e, final) from None
    try:
        yield tmp
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, final)
    except OSError as e:
        tmp.unlink(missing_ok=True)
        raise _named(e, final) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(final.parent)


def _named(e: OSError, final: Path) -> OSError:
    """``e`` naming the file being written (a write to a full disk says only "No space left on device")."""
    if e.errno is None or (e.filename is not None and not str(e.filename).endswith(".tmp")):
        return e
    return OSError(e.errno, e.strerror, str(final))


def atomic_write(path: str | os.PathLike, data: bytes | str) -> None:
    """Write ``data`` (text is UTF-8) to ``path`` atomically."""
    payload = data.encode("utf-8") if isinstance(data, str) else bytes(data)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(payload)
            f.flush()


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``path``; when the block ends without error, it replaces
    ``path`` (an existing folder of that name is moved aside first and removed after the rename). On an
    error the temporary folder is removed and ``path`` is left as it was."""
    final = Path(path)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = _fresh(final, lambda p: p.mkdir(0o777))
    old = None
    try:
        yield tmp
        if final.exists():
            old = final.with_name(f".{final.name}.old-{tmp.name}")
            final.rename(old)
        tmp.rename(final)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists() and not final.exists():
            old.rename(final)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
    _fsync_dir(final.parent)


def make_dirs(path: Path, flag: str) -> list[Path]:
    """Create ``path`` and its missing parents; returns the folders created, deepest first (for taking them back).
    A folder that cannot be made is bad input naming ``flag`` (the command-line option that gave ``path``)."""
    made, p = [], path
    while not (p.exists() or p.is_symlink()):
        made.append(p)
        p = p.parent
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"{flag} {path}: cannot create: {e.strerror}") from None
    return made
