"""The Foxglove SDK's write failures as one ``OSError`` naming the file.

The SDK's MCAP writer does not raise when a message fails to be written (a full disk): it logs
``error logging message: McapError(Io(Os { code: 28, ... }))`` on the ``foxglove.log_sink_set`` logger for every
message after that (hundreds of lines, with no file name) and fails only later, with a generic error. Inside
:func:`raise_write_errors` those records are collected instead of printed, and the first one becomes an
``OSError`` with its errno (``ENOSPC`` for a full disk) and the file's name, so the file is not renamed to its
final name (:func:`rig.atomic.atomic_path`) and the command prints one line.
"""

from __future__ import annotations

import contextlib
import errno
import logging
import re
from collections.abc import Iterator

SDK_LOGGER = "foxglove.log_sink_set"
_OS_ERROR = re.compile(r"code: (\d+)(?:.*?message: \"([^\"]*)\")?")


class _Collect(logging.Filter):
    def __init__(self):
        super().__init__()
        self.messages: list[str] = []

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage()
        if text.startswith("error logging message") and "McapError" in text:   # an MCAP sink's, not a live view's
            self.messages.append(text)
            return False
        return True


def _os_error(messages: list[str], path: str, cause: BaseException | None) -> OSError:
    for text in messages + ([str(cause)] if cause is not None else []):
        m = _OS_ERROR.search(text)
        if m:
            code = int(m.group(1))
            return OSError(code, m.group(2) or errno.errorcode.get(code, "I/O error"), path)
    what = messages[0] if messages else str(cause)
    return OSError(errno.EIO, f"the MCAP writer failed ({what})", path)


@contextlib.contextmanager
def raise_write_errors(path) -> Iterator[None]:
    """Run an SDK write of ``path``: its logged write failures raise one OSError naming ``path``."""
    logger = logging.getLogger(SDK_LOGGER)
    collect = _Collect()
    logger.addFilter(collect)
    try:
        try:
            yield
        except RuntimeError as e:          # the SDK's FoxgloveError after a failed write
            if collect.messages or "I/O error" in str(e) or "write" in str(e).lower():
                raise _os_error(collect.messages, str(path), e) from None
            raise
        if collect.messages:
            raise _os_error(collect.messages, str(path), None)
    finally:
        logger.removeFilter(collect)
