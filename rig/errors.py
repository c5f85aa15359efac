"""The rig's errors: one base class, and the subclasses a caller can act on.

- :class:`InputError`: bad input from the user (the command line's exit 2, one ``error:`` line naming the
  offending value); nothing was written.
- :class:`AttemptError`: an attempt that cannot be run to its labels (the episode is invalid, its reason recorded
  in ``invalid``: :class:`rig.episode.context.EpisodeInvalid`, the arm refusing a motion
  :class:`rig.robot.arm.MotionError`, a degenerate cloud :class:`rig.sensing.cloud.CloudError`); a campaign
  tries it again with the next retry's seed. It is the only error that makes an attempt invalid: any other
  exception raised in an episode is a bug and propagates (the campaign stops).
- :class:`Interrupted`: a stop signal (SIGINT, SIGTERM, SIGHUP) ended the command (:mod:`rig.signals`); it takes
  the path of Ctrl-C (exit 1, every finished episode kept).

Each is also the built-in exception it stands for (a ``ValueError``, an ``Exception``, a ``KeyboardInterrupt``),
so a handler of those treats it as before; ``except RigError`` catches all three. Anything else that escapes a
command is exit 1.
"""

from __future__ import annotations

import signal
import sys

__all__ = ["MAX_SEED", "AttemptError", "InputError", "Interrupted", "RigError", "say"]


class RigError(BaseException):
    """The base of the rig's own errors (a ``BaseException``: an interruption is one, and must not be caught by
    ``except Exception``; the others are ``Exception`` subclasses too)."""


class InputError(RigError, ValueError):
    """Bad input: an unknown object, a malformed mesh, a bad config value, a bad pose (exit 2)."""


class AttemptError(RigError, Exception):
    """An attempt that cannot be run to its labels: the episode is invalid, with this reason."""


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
