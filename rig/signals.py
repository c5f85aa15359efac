"""Stop signals as Ctrl-C: SIGINT, SIGTERM (what ``timeout``, batch schedulers and Ray send) and SIGHUP (a closed
terminal) raise :class:`Interrupted`, a ``KeyboardInterrupt``, so every command stops the same way: temporary
files removed by the atomic writers (:mod:`rig.atomic`), worker processes ended, exit 1 with
``error: interrupted by SIGTERM`` (the command line, :mod:`rig.cli`).

What must be done when a command's work is done (the live view's servers stopped, :mod:`rig.io.live`) is done
at the end of the outermost block, before its handlers are restored (:func:`at_command_end`): a stop signal
then still takes the command's path, where at interpreter exit it would end the process without a word."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

from rig.errors import Interrupted

__all__ = ["STOP_SIGNALS", "Interrupted", "at_command_end", "deferred", "stop_on_signals"]

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: The name of the last stop signal received (a library that turns our exception into its own
#: ``KeyboardInterrupt``, as Ray's blocking calls may, loses the name the message needs).
last_signal: str | None = None


#: A signal's disposition as ``signal.signal`` takes and returns it: a handler, SIG_DFL / SIG_IGN, or None.
_Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None

#: The handlers each active :func:`stop_on_signals` block replaced, outermost first (in the process that entered them).
_replaced: list[dict[int, _Handler]] = []
#: What the outermost active block runs as it ends (:func:`at_command_end`), in order of registration.
_at_end: list[Callable[[], None]] = []


def at_command_end(fn: Callable[[], None]) -> bool:
    """Run ``fn`` when the outermost :func:`stop_on_signals` block of this process ends (however it ends), with
    the block's handlers still in place: a stop signal during ``fn`` raises :class:`Interrupted` there, and the
    command reports it as any other. Whether a block is active (if not, ``fn`` is not kept: the caller's own
    fallback, e.g. ``atexit``, applies). ``fn`` is kept once however often it is given."""
    if not _replaced:
        return False
    if fn not in _at_end:
        _at_end.append(fn)
    return True


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """The stop signals that come while the block runs are held back and taken as it ends (the handlers in
    place then run, in the order the signals came): for a step that must not be cut in two, such as writing a
    child process's start-up data (a ``pthread_sigmask`` of the main thread is not enough: another thread of
    the process may take the signal, and Python then runs the handler in the main thread all the same). Only in
    the main thread (elsewhere the block runs unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    came: list[int] = []
    old: dict[int, _Handler] = {}
    for sig in STOP_SIGNALS:
        with contextlib.suppress(ValueError, OSError):
            if signal.getsignal(sig) is not signal.SIG_IGN:
                old[sig] = signal.signal(sig, lambda signum, frame: came.append(signum))
    try:
        yield
    finally:
        for signum, h in old.items():
            signal.signal(signum, h)
        for signum in came:
            signal.raise_signal(signum)


def _run_at_end() -> None:
    """The outermost block ends: everything :func:`at_command_end` was given, each even if one before raised
    (the first exception is raised after the rest have run)."""
    error: BaseException | None = None
    while _at_end:
        fn = _at_end.pop(0)
        try:
            fn()
        except BaseException as e:
            error = error or e
    if error is not None:
        raise error


def _restore_in_child() -> None:
    """After a fork: the child takes every stop signal as it was before the blocks it inherited (the default ends
    it, Python's SIGINT handler raises ``KeyboardInterrupt``), and owns none of them."""
    before: dict[int, _Handler] = {}
    for old in _replaced:
        for sig, h in old.items():
            before.setdefault(sig, h)
    _replaced.clear()
    _at_end.clear()                  # the parent's to run, not the child's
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
        try:
            if _replaced and _replaced[0] is old:
                _run_at_end()
        finally:
            _replaced[:] = [o for o in _replaced if o is not old]
            for signum, h in old.items():
                signal.signal(signum, h)
