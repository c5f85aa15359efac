"""Command-line values of the validation commands: comma-separated lists checked by argparse, so that bad input
gets one ``error:`` line and exit 2 (argparse's own)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from rig.model.specs import GRIP_FORCE_RANGE_N


def number_list(kind: type, lo: float, hi: float, what: str) -> Callable[[str], tuple]:
    """An argparse ``type``: ``"a,b,c"`` -> a tuple of ``kind`` values, each finite and within [lo, hi]."""

    def parse(text: str) -> tuple:
        out = []
        for tok in text.split(","):
            try:
                v = kind(tok.strip())
            except ValueError:
                raise argparse.ArgumentTypeError(f"{tok.strip()!r} is not a {what}") from None
            if not (math.isfinite(v) and lo <= v <= hi):
                raise argparse.ArgumentTypeError(f"{what} {tok.strip()} outside {lo:g}..{hi:g}")
            out.append(v)
        return tuple(out)

    return parse


#: grip forces, N, within the 2F-85's range
forces_n = number_list(float, *GRIP_FORCE_RANGE_N, "grip force in N")
#: placement seeds
seeds = number_list(int, 0, 2**63 - 1, "seed")
