"""Stop signals as Ctrl-C: SIGINT, SIGTERM (what ``timeout``, batch schedulers and Ray send) and SIGHUP (a closed
terminal) raise :class:`Interrupted`, a ``KeyboardInterrupt``, so every command stops the same way: temporary
files removed by the atomic writers (:mod:`rig.atomic`), worker processes ended, exit 1 with
``error: interrupted by SIGTERM`` (the command line, :mod:`rig.cli`)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

from rig.errors import Interrupted

__all__ = ["STOP_SIGNALS", "Interrupted", "stop_on_signals"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: The name of the last stop signal received (a library that turns our exception into its own
#: ``KeyboardInterrupt``, as Ray's blocking calls may, loses the name the message needs).
last_signal: str | None = None


#: A signal's disposition as ``signal.signal`` takes and returns it: a handler, SIG_DFL / SIG_IGN, or None.
_Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None

#: The handlers each active :func:`stop_on_signals` block replaced, outermost first (in the process that entered them).
_replaced: list[dict[int, _Handler]] = []


def _restore_in_child() -> None:
    """After a fork: the child takes every stop signal as it was before the blocks it inherited (the default ends
    it, Python's SIGINT handler raises ``KeyboardInterrupt``), and owns none of them."""
    before: dict[int, _Handler] = {}
    for old in _replaced:
        for sig, h in old.items():
            before.setdefault(sig, h)
    _replaced.clear()
    for sig, h in before.items():
        with contextlib.suppress(ValueError, OSError, TypeError):
            signal.signal(sig, h if h is not None else signal.SIG_DFL)


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_restore_in_child)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (once: later signals are
    ignored while the command cleans up). A signal ignored when the block starts stays ignored (``nohup``). Only
    in the main thread (elsewhere the block runs unchanged).

    Only in the process that entered the block: a process forked inside it (a ``multiprocessing`` worker) starts
    with the handlers of before the block (:func:`_restore_in_child`). A forked worker that kept "later signals
    are ignored" would survive its pool's ``terminate`` and hang the join."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    state = {"raised": False}

    def handler(signum, frame):
        global last_signal
        if state["raised"]:
            return
        state["raised"] = True
        last_signal = signal.Signals(signum).name
        raise Interrupted(signum)

    old: dict[int, _Handler] = {}
    _replaced.append(old)
    for sig in STOP_SIGNALS:
        try:
            if signal.getsignal(sig) is signal.SIG_IGN:
                continue
            old[sig] = signal.signal(sig, handler)
        except (ValueError, OSError):
            pass
    try:
        yield
    finally:
        _replaced[:] = [o for o in _replaced if o is not old]
        for signum, h in old.items():
            signal.signal(signum, h)
