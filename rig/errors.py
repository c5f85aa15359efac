"""The rig's errors: one base class, and the subclasses a caller can act on.

- :class:`InputError`: bad input from the user (the command line's exit 2, one ``error:`` line naming the
  offending value); nothing was written.
- :class:`AttemptError`: an attempt that cannot be run to its labels (the episode is invalid, its reason recorded
  in ``invalid``: :class:`rig.episode.context.EpisodeInvalid`, the arm refusing a motion
  :class:`rig.robot.arm.MotionError`, a degenerate cloud :class:`rig.sensing.cloud.CloudError`); a campaign
  tries it again with the next retry's seed. It is the only error that makes an attempt invalid: any other
  exception raised in an episode is a bug and propagates (the campaign stops).
- :class:`WorkerFailed`: such a bug, or a worker's death, stopped a campaign; one line, the traceback in the
  campaign's log file it names (exit 1, every finished episode kept).
- :class:`Interrupted`: a stop signal (SIGINT, SIGTERM, SIGHUP) ended the command (:mod:`rig.signals`); it takes
  the path of Ctrl-C (exit 1, every finished episode kept).

Each is also the built-in exception it stands for (a ``ValueError``, an ``Exception``, a ``RuntimeError``, a
``KeyboardInterrupt``), so a handler of those treats it as before; ``except RigError`` catches all four.
Anything else that escapes a command is exit 1.
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

__all__ = ["MAX_SEED", "AttemptError", "InputError", "Interrupted", "RigError", "WorkerFailed", "say"]


class RigError(BaseException):
    """The base of the rig's own errors (a ``BaseException``: an interruption is one, and must not be caught by
    ``except Exception``; the others are ``Exception`` subclasses too)."""


class InputError(RigError, ValueError):
    """Bad input: an unknown object, a malformed mesh, a bad config value, a bad pose (exit 2)."""


class AttemptError(RigError, Exception):
    """An attempt that cannot be run to its labels: the episode is invalid, with this reason."""


class WorkerFailed(RigError, RuntimeError):
    """A campaign's attempt failed on a bug (an exception that is not bad input, a machine error or an
    :class:`AttemptError`), or its worker died: the message is one line, the details (the traceback) are in
    ``log_file``, so the command line prints no traceback of its own (exit 1)."""

    def __init__(self, message: str, log_file: Path):
        super().__init__(message)
        self.log_file = log_file


class Interrupted(RigError, KeyboardInterrupt):
    """A stop signal ended the command; it takes the path of Ctrl-C."""

    def __init__(self, signum: int):
        self.signal_name = signal.Signals(signum).name
        super().__init__(self.signal_name)


#: The largest seed: TOML integers are signed 64-bit, and a campaign's seed is stored in its config.toml.
MAX_SEED = 2**63 - 1


def say(text: str) -> None:
    """One line on stderr, flushed; nothing when stderr is gone (a closed terminal after SIGHUP)."""
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass
