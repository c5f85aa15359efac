"""Stop signals as Ctrl-C: SIGINT, SIGTERM (what ``timeout``, batch schedulers and Ray send) and SIGHUP (a closed
terminal) raise :class:`Interrupted`, a ``KeyboardInterrupt``, so every command stops the same way: temporary
files removed by the atomic writers (:mod:`rig.io.atomic`), worker processes ended, exit 1 with
``error: interrupted by SIGTERM`` (the command line, :mod:`rig.cli`)."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from typing import Iterator

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

#: The name of the last stop signal received (a library that turns our exception into its own
#: ``KeyboardInterrupt``, as Ray's blocking calls may, loses the name the message needs).
last_signal: str | None = None


class Interrupted(KeyboardInterrupt):
    """A stop signal ended the command; it takes the path of Ctrl-C."""

    def __init__(self, signum: int):
        self.signal_name = signal.Signals(signum).name
        super().__init__(self.signal_name)


@contextlib.contextmanager
def stop_on_signals() -> Iterator[None]:
    """While the block runs, SIGINT, SIGTERM and SIGHUP raise :class:`Interrupted` (once: later signals are
    ignored while the command cleans up). A signal ignored when the block starts stays ignored (``nohup``). Only
    in the main thread (elsewhere the block runs unchanged).

    Only in the process that entered the block: a process forked inside it (a ``multiprocessing`` worker) inherits
    the handler, and there a signal takes the path it had before the block (the default ends the process, Python's
    SIGINT handler raises ``KeyboardInterrupt``). A forked worker that kept "later signals are ignored" would
    survive its pool's ``terminate`` and hang the join."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    state = {"raised": False}
    owner_pid = os.getpid()
    old: dict[int, object] = {}

    def handler(signum, frame):
        global last_signal
        if os.getpid() != owner_pid:
            _as_before(signum, frame, old.get(signum, signal.SIG_DFL))
            return
        if state["raised"]:
            return
        state["raised"] = True
        last_signal = signal.Signals(signum).name
        raise Interrupted(signum)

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
        for sig, h in old.items():
            signal.signal(sig, h)


def _as_before(signum: int, frame, before) -> None:
    """In a process forked under :func:`stop_on_signals`: the signal takes the disposition it had before the block
    (``before``): the default is restored and the signal sent again, so the process ends as the signal means; a
    Python handler (SIGINT's ``KeyboardInterrupt``) is called."""
    if callable(before):
        before(signum, frame)
        return
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)
