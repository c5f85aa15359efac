"""Reading a recipe's ``[shape]`` table: required keys, measured width profiles and the ring heights they need.

Lengths in metres (the ``_m`` keys), heights ``z`` from the object's bottom; shared by every recipe module.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from rig.errors import InputError

#: A measured profile: the interpolated knot columns (metres) at a height z (metres).
Profile = Callable[[float], np.ndarray]


def shape_value(shape: dict, key: str, default: Any = None) -> Any:
    """``shape[key]``; ``default`` when the key is absent, InputError naming the key when there is no default."""
    if key in shape:
        return shape[key]
    if default is None:
        raise InputError(f"shape.{key}: missing for kind {shape.get('kind')!r}")
    return default


def shape_profile(s: dict, key: str, columns: int, z_end: float | None = None) -> tuple[np.ndarray, Profile]:
    """The ``key`` profile of a shape table: knots ``[[z, v1, ...], ...]`` (metres) with z increasing from 0,
    as ``(z_knots, f)`` where ``f(z)`` interpolates every column (monotone cubic, PCHIP: no overshoot
    between knots) and holds the end values outside them. ``z_end``: the height the last knot must be at."""
    from scipy.interpolate import PchipInterpolator

    knots = s[key]
    if (not isinstance(knots, list) or len(knots) < 2
            or not all(isinstance(k, list) and len(k) == columns + 1
                       and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in k)
                       for k in knots)):
        raise InputError(f"shape.{key} = {knots!r}: expected at least two [z, {', '.join(['v'] * columns)}] knots")
    arr = np.array(knots, float)
    z = arr[:, 0]
    if abs(z[0]) > 1e-9 or np.any(np.diff(z) <= 0):
        raise InputError(f"shape.{key}: knot heights must start at 0 and increase")
    if z_end is not None and abs(z[-1] - z_end) > 1e-6:
        raise InputError(f"shape.{key}: the last knot is at {z[-1]} m, expected {z_end} m")
    f = PchipInterpolator(z, arr[:, 1:], axis=0)

    def at(zz: float) -> np.ndarray:
        return f(min(max(zz, z[0]), z[-1]))

    return z, at


def profile_heights(z_knots: np.ndarray, z_from: float, long_m: float = 0.02) -> list[float]:
    """Ring heights for a profiled body: every knot above ``z_from``, and the midpoint of each interval
    longer than ``long_m`` (the knots are the measured widths: rings there keep the faces few)."""
    mids = [0.5 * (a + b) for a, b in zip(z_knots[:-1], z_knots[1:]) if b - a > long_m]
    return sorted(float(z) for z in {*z_knots.tolist(), *mids} if z > z_from + 1e-6)
