"""The bottle recipe: bottles, jars and tubs, a body of (super)elliptic sections closed by a cap of one of
:data:`CAP_STYLES`. Lengths in metres, heights ``z`` from the bottom of the upright bottle."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rig.errors import InputError
from rig.model.objects.loft import Loft, fillet
from rig.model.objects.shape_table import Profile, profile_heights, shape_profile, shape_value

CAP_STYLES = ("flat", "dome", "flip", "pushpull", "nozzle")


@dataclass(frozen=True)
class _Body:
    """The body's half-width and half-depth against height: a measured width ``profile`` (the depth keeping
    the ratio ``b0 / a0``), or the half-axes ``a0``, ``b0`` scaled linearly to ``taper`` at ``z_sh`` with a
    grip waist of depth ``waist`` and half-height ``hw`` around ``zw``."""

    a0: float
    b0: float
    z_sh: float
    taper: float
    waist: float
    zw: float
    hw: float
    profile: Profile | None
    z_knots: np.ndarray | None

    def at(self, z: float) -> tuple[float, float]:
        if self.profile is not None:
            a = float(self.profile(z)[0]) / 2
            return a, a * self.b0 / self.a0
        k = 1.0 + (self.taper - 1.0) * z / self.z_sh
        inset = 0.0
        if self.waist and abs(z - self.zw) < self.hw:
            inset = self.waist * 0.5 * (1.0 + math.cos(math.pi * (z - self.zw) / self.hw))
        return self.a0 * k - inset, self.b0 * k - inset

    def ring_heights(self, rb: float) -> list[float]:
        """The heights of the body's rings from the top of the base fillet ``rb`` to the shoulder."""
        if self.z_knots is not None:
            return [rb] + profile_heights(self.z_knots, rb)
        return sorted({*np.linspace(rb, self.z_sh, 2).tolist(),
                       *([self.zw + self.hw * t for t in np.linspace(-1, 1, 7)] if self.waist else [])})


@dataclass(frozen=True)
class _Cap:
    """A cap from ``z`` (its underside) to the bottle's height ``H``: half-axes ``a``, ``b``, exponent ``n``."""

    H: float
    z: float
    a: float
    b: float
    n: float


def _body(s: dict, a0: float, b0: float, z_sh: float) -> _Body:
    taper = s.get("top_scale", 1.0)
    waist, zw, hw = s.get("waist_m", 0.0), s.get("waist_z_m", 0.5 * z_sh), s.get("waist_half_m", 0.02)
    profile, z_knots = None, None
    if "profile_m" in s:
        # body width against height, measured on the product photo; the depth keeps depth_m / width_m
        if waist or taper != 1.0:
            raise InputError("shape.profile_m: give either a width profile or waist_m / top_scale, not both")
        z_knots, profile = shape_profile(s, "profile_m", 1, z_end=z_sh)
        w_max = max(float(profile(z)[0]) for z in z_knots)
        if abs(w_max - 2 * a0) > 1e-4:
            raise InputError(f"shape.width_m = {2 * a0}: the profile's widest knot is {w_max:.4f} m")
    return _Body(a0, b0, z_sh, taper, waist, zw, hw, profile, z_knots)


def _cap_dome(L: Loft, s: dict, c: _Cap) -> None:
    hd = s.get("dome_m", 0.4 * min(c.a, c.b))
    L.ellipse(c.H - hd, c.a, c.b, c.n, part="cap")
    for phi in np.linspace(0, np.radians(78), 6)[1:]:
        L.ellipse(c.H - hd + hd * math.sin(phi), c.a * math.cos(phi), c.b * math.cos(phi), c.n, part="cap")


def _cap_pushpull(L: Loft, s: dict, c: _Cap) -> None:
    z_pp = c.z + 0.55 * (c.H - c.z)
    rs = s.get("spout_diameter_m", min(c.a, c.b)) / 2
    ft = 0.0015
    for dz, inset in fillet(ft, 2, bottom=False):
        L.ellipse(z_pp + dz, c.a - inset, c.b - inset, c.n, part="cap")
    L.ellipse(z_pp, rs, part="cap")
    for dz, inset in fillet(ft, 2, bottom=False):
        L.ellipse(c.H + dz, rs - inset, part="cap")


def _cap_nozzle(L: Loft, s: dict, c: _Cap) -> None:
    # a squeeze-bottle nozzle cap: the cap's skirt up to nozzle_z_m, a shoulder, then a cone to the tip
    z_nz = shape_value(s, "nozzle_z_m")
    rz0, rz1 = shape_value(s, "nozzle_diameter_m") / 2, shape_value(s, "nozzle_tip_m") / 2
    for dz, inset in fillet(0.0015, 2, bottom=False):
        L.ellipse(z_nz + dz, c.a - inset, c.b - inset, c.n, part="cap")
    L.ellipse(z_nz, rz0, part="cap")
    for dz, inset in fillet(0.001, 2, bottom=False):
        L.ellipse(c.H + dz, rz1 - inset, part="cap")


def _cap_flat_or_flip(L: Loft, c: _Cap, flip: bool) -> None:
    ft = 0.3 * min(c.a, c.b) if flip else min(0.0015, 0.1 * (c.H - c.z))
    z_top_wall = c.H - ft
    if flip:  # the lid line of a flip cap: a shallow groove
        zg = c.z + 0.6 * (z_top_wall - c.z)
        for dz, inset in ((-0.0008, 0.0), (0.0, 0.0006), (0.0008, 0.0)):
            L.ellipse(zg + dz, c.a - inset, c.b - inset, c.n, part="cap")
    for dz, inset in fillet(ft, 3, bottom=False):
        L.ellipse(c.H + dz, c.a - inset, c.b - inset, c.n, part="cap")


_CAP_TOPS: dict[str, Callable[[Loft, dict, _Cap], None]] = {
    "dome": _cap_dome,
    "pushpull": _cap_pushpull,
    "nozzle": _cap_nozzle,
    "flat": lambda L, s, c: _cap_flat_or_flip(L, c, flip=False),
    "flip": lambda L, s, c: _cap_flat_or_flip(L, c, flip=True),
}


def _add_cap(L: Loft, s: dict, c: _Cap, style: str) -> None:
    """The cap: a flat underside out to the cap wall (1 mm round), the wall, then the top by ``style``."""
    fb = min(0.001, 0.2 * (c.H - c.z))
    L.ellipse(c.z, c.a - fb, c.b - fb, c.n, part="cap")
    for dz, inset in fillet(fb, 2, bottom=True)[1:]:
        L.ellipse(c.z + dz, c.a - inset, c.b - inset, c.n, part="cap")
    top = _CAP_TOPS.get(style)
    if top is None:
        raise InputError(f"shape.cap_style = {style!r}: expected one of {', '.join(CAP_STYLES)}")
    top(L, s, c)


def recipe_bottle(H: float, s: dict) -> Loft:
    """Bottles, jars and tubs: a (super)elliptic body with a rounded base, an optional grip waist and taper
    or a measured width profile, a rounded shoulder into a round neck, and a cap (flat, dome, flip,
    push-pull or a conical nozzle) in its own colour. ``inverted`` (generate_shape) stands it on its cap."""
    a0 = shape_value(s, "width_m") / 2
    b0 = s.get("depth_m", 2 * a0) / 2
    n = s.get("exponent", 2.0)
    rb = s.get("base_radius_m", 0.004)
    z_sh, z_nk = shape_value(s, "shoulder_z_m"), shape_value(s, "neck_z_m")
    rn = shape_value(s, "neck_diameter_m") / 2
    z_cap = shape_value(s, "cap_z_m")
    ac = shape_value(s, "cap_diameter_m") / 2
    cap = _Cap(H, z_cap, ac, s.get("cap_depth_m", 2 * ac) / 2, s.get("cap_exponent", 2.0))
    style = s.get("cap_style", "flat")
    body = _body(s, a0, b0, z_sh)

    L = Loft()
    for dz, inset in fillet(rb, 3, bottom=True):
        a, b = body.at(dz)
        L.ellipse(dz, a - inset, b - inset, n)
    for z in body.ring_heights(rb)[1:]:
        a, b = body.at(z)
        L.ellipse(z, a, b, n)
    a_sh, b_sh = body.at(z_sh)
    if z_nk > z_sh:
        for phi in np.linspace(0, np.pi / 2, 6)[1:]:
            c = math.cos(phi)
            L.ellipse(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (a_sh - rn) * c, rn + (b_sh - rn) * c,
                      2.0 + (n - 2.0) * c)
    if z_cap > z_nk + 1e-6:
        L.ellipse(z_cap, rn)
    _add_cap(L, s, cap, style)
    return L
