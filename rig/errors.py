"""Errors that the command line turns into exit codes.

`InputError` is bad input from the user (exit 2, one ``error:`` line naming the offending value);
anything else that escapes a command is exit 1.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: an unknown object, a malformed mesh, a bad config value, a bad pose (exit 2)."""


#: The largest seed: TOML integers are signed 64-bit, and a campaign's seed is stored in its config.toml.
MAX_SEED = 2**63 - 1


def say(text: str) -> None:
    """One line on stderr, flushed; nothing when stderr is gone (a closed terminal after SIGHUP)."""
    import sys
    try:
        print(text, file=sys.stderr, flush=True)
    except (OSError, ValueError):
        pass
