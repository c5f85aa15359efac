"""Shape recipes: one per product kind, from the ``[shape]`` table of a catalogue entry to a visual mesh.

Each recipe (:data:`RECIPES`) draws a product as a :class:`~rig.model.objects.loft.Loft` of horizontal (or,
for a tilted neck, tilted) cross-sections tagged with colour parts (body, cap, rim, ...); the handled jug adds
a handle loop, a tube stitched into two patches of its wall (:class:`~rig.model.objects.loft.HandleLoft`).
Bodies can follow a front-view profile measured on a product photo (``profile_m``: knots of width, or of back
and front edges, against height; the depth estimated). :func:`generate_shape` runs the recipe of an entry and
puts the mesh into the object frame at the catalogued height, turned over when the shape says
``inverted`` (a bottle standing on its cap). Pure geometry: no randomness, no files. Lengths in metres (the
``_m`` keys of the table), angles in degrees where a key says ``_deg``; :data:`SHAPE_KEYS` lists each recipe's
keys, and ``objects/catalog.toml`` gives every dimension's source (facts §2).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from rig.errors import InputError
from rig.model.objects.loft import (
    HandleLoft,
    Loft,
    ellipse_part,
    fillet,
    rot_y,
    rounded_rect_loop,
    rrect_part,
    superellipse,
    union_outline,
)


def _get(shape: dict, key: str, default=None):
    if key in shape:
        return shape[key]
    if default is None:
        raise InputError(f"shape.{key}: missing for kind {shape.get('kind')!r}")
    return default


def _profile(s: dict, key: str, columns: int, z_end: float | None = None):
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


def _profile_heights(z_knots: np.ndarray, z_from: float, long_m: float = 0.02) -> list[float]:
    """Ring heights for a profiled body: every knot above ``z_from``, and the midpoint of each interval
    longer than ``long_m`` (the knots are the measured widths: rings there keep the faces few)."""
    mids = [0.5 * (a + b) for a, b in zip(z_knots[:-1], z_knots[1:]) if b - a > long_m]
    return sorted(float(z) for z in {*z_knots.tolist(), *mids} if z > z_from + 1e-6)


CAP_STYLES = ("flat", "dome", "flip", "pushpull", "nozzle")


def _recipe_bottle(H: float, s: dict) -> Loft:
    """Bottles, jars and tubs: a (super)elliptic body with a rounded base, an optional grip waist and taper
    or a measured width profile, a rounded shoulder into a round neck, and a cap (flat, dome, flip,
    push-pull or a conical nozzle) in its own colour. ``inverted`` (generate_shape) stands it on its cap."""
    a0 = _get(s, "width_m") / 2
    b0 = s.get("depth_m", 2 * a0) / 2
    n = s.get("exponent", 2.0)
    rb = s.get("base_radius_m", 0.004)
    z_sh, z_nk = _get(s, "shoulder_z_m"), _get(s, "neck_z_m")
    rn = _get(s, "neck_diameter_m") / 2
    z_cap = _get(s, "cap_z_m")
    ac = _get(s, "cap_diameter_m") / 2
    bc = s.get("cap_depth_m", 2 * ac) / 2
    nc = s.get("cap_exponent", 2.0)
    style = s.get("cap_style", "flat")
    taper = s.get("top_scale", 1.0)
    waist, zw, hw = s.get("waist_m", 0.0), s.get("waist_z_m", 0.5 * z_sh), s.get("waist_half_m", 0.02)
    profile = None
    if "profile_m" in s:
        # body width against height, measured on the product photo; the depth keeps depth_m / width_m
        if waist or taper != 1.0:
            raise InputError("shape.profile_m: give either a width profile or waist_m / top_scale, not both")
        z_knots, profile = _profile(s, "profile_m", 1, z_end=z_sh)
        w_max = max(float(profile(z)[0]) for z in z_knots)
        if abs(w_max - 2 * a0) > 1e-4:
            raise InputError(f"shape.width_m = {2 * a0}: the profile's widest knot is {w_max:.4f} m")

    def body(z):
        if profile is not None:
            a = float(profile(z)[0]) / 2
            return a, a * b0 / a0
        k = 1.0 + (taper - 1.0) * z / z_sh
        inset = 0.0
        if waist and abs(z - zw) < hw:
            inset = waist * 0.5 * (1.0 + math.cos(math.pi * (z - zw) / hw))
        return a0 * k - inset, b0 * k - inset

    L = Loft()
    for dz, inset in fillet(rb, 3, bottom=True):
        a, b = body(dz)
        L.ellipse(dz, a - inset, b - inset, n)
    if profile is not None:
        zs = [rb] + _profile_heights(z_knots, rb)
    else:
        zs = sorted({*np.linspace(rb, z_sh, 2).tolist(),
                     *([zw + hw * t for t in np.linspace(-1, 1, 7)] if waist else [])})
    for z in zs[1:]:
        a, b = body(z)
        L.ellipse(z, a, b, n)
    a_sh, b_sh = body(z_sh)
    if z_nk > z_sh:
        for phi in np.linspace(0, np.pi / 2, 6)[1:]:
            c = math.cos(phi)
            L.ellipse(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (a_sh - rn) * c, rn + (b_sh - rn) * c,
                      2.0 + (n - 2.0) * c)
    if z_cap > z_nk + 1e-6:
        L.ellipse(z_cap, rn)
    # cap: flat underside out to the cap wall (1 mm round), wall, then the top by style
    fb = min(0.001, 0.2 * (H - z_cap))
    L.ellipse(z_cap, ac - fb, bc - fb, nc, part="cap")
    for dz, inset in fillet(fb, 2, bottom=True)[1:]:
        L.ellipse(z_cap + dz, ac - inset, bc - inset, nc, part="cap")
    if style == "dome":
        hd = s.get("dome_m", 0.4 * min(ac, bc))
        L.ellipse(H - hd, ac, bc, nc, part="cap")
        for phi in np.linspace(0, np.radians(78), 6)[1:]:
            L.ellipse(H - hd + hd * math.sin(phi), ac * math.cos(phi), bc * math.cos(phi), nc, part="cap")
    elif style == "pushpull":
        z_pp = z_cap + 0.55 * (H - z_cap)
        rs = s.get("spout_diameter_m", min(ac, bc)) / 2
        ft = 0.0015
        for dz, inset in fillet(ft, 2, bottom=False):
            L.ellipse(z_pp + dz, ac - inset, bc - inset, nc, part="cap")
        L.ellipse(z_pp, rs, part="cap")
        for dz, inset in fillet(ft, 2, bottom=False):
            L.ellipse(H + dz, rs - inset, part="cap")
    elif style == "nozzle":
        # a squeeze-bottle nozzle cap: the cap's skirt up to nozzle_z_m, a shoulder, then a cone to the tip
        z_nz = _get(s, "nozzle_z_m")
        rz0, rz1 = _get(s, "nozzle_diameter_m") / 2, _get(s, "nozzle_tip_m") / 2
        for dz, inset in fillet(0.0015, 2, bottom=False):
            L.ellipse(z_nz + dz, ac - inset, bc - inset, nc, part="cap")
        L.ellipse(z_nz, rz0, part="cap")
        for dz, inset in fillet(0.001, 2, bottom=False):
            L.ellipse(H + dz, rz1 - inset, part="cap")
    elif style in ("flat", "flip"):
        ft = 0.3 * min(ac, bc) if style == "flip" else min(0.0015, 0.1 * (H - z_cap))
        z_top_wall = H - ft
        if style == "flip":  # the lid line of a flip cap: a shallow groove
            zg = z_cap + 0.6 * (z_top_wall - z_cap)
            for dz, inset in ((-0.0008, 0.0), (0.0, 0.0006), (0.0008, 0.0)):
                L.ellipse(zg + dz, ac - inset, bc - inset, nc, part="cap")
        for dz, inset in fillet(ft, 3, bottom=False):
            L.ellipse(H + dz, ac - inset, bc - inset, nc, part="cap")
    else:
        raise InputError(f"shape.cap_style = {style!r}: expected one of {', '.join(CAP_STYLES)}")
    return L


def _recipe_can(H: float, s: dict) -> Loft:
    """Cans and drums: seamed rims at both ends (the ends recessed inside them), a label body with
    optional beads, and an optional raised pour spout on the lid (a circular segment at +x)."""
    R = _get(s, "diameter_m") / 2
    rb = R - s.get("body_inset_m", 0.0008)
    seam = s.get("seam_m", 0.003)
    rec_b, rec_t = s.get("bottom_recess_m", 0.002), s.get("top_recess_m", 0.0025)
    beads = int(s.get("beads", 0))
    spout = s.get("spout_m", 0.0)
    L = Loft()
    L.ellipse(rec_b, R - 0.005, part="rim")
    L.ellipse(0.3 * rec_b, R - 0.0035, part="rim")
    L.ellipse(0.0, R - 0.0025, part="rim")
    L.ellipse(0.0, R - 0.0012, part="rim")
    L.ellipse(0.0008, R - 0.0002, part="rim")
    L.ellipse(0.0016, R, part="rim")
    L.ellipse(seam, R, part="rim")
    L.ellipse(seam + 0.0015, rb, part="body")
    if beads:
        span0, span1 = seam + 0.012, H - seam - 0.012
        for zc in np.linspace(span0, span1, beads):
            for dz, inset in ((-0.002, 0.0), (0.0, 0.0007), (0.002, 0.0)):
                L.ellipse(zc + dz, rb - inset, part="body")
    L.ellipse(H - seam - 0.0015, rb, part="body")
    L.ellipse(H - seam, R, part="rim")
    L.ellipse(H - 0.0008, R, part="rim")
    L.ellipse(H, R - 0.0008, part="rim")
    L.ellipse(H, R - 0.002, part="rim")
    lid_r = R - 0.0035
    z_lid = H - rec_t
    if spout:
        # lid, then a raised circular segment {x > lid_r - spout} standing spout_height above the lid
        L.ellipse(z_lid, lid_r, part="rim")
        # (the rims stand rec_t above the lid: keep spout_height_m below it)
        hs = s.get("spout_height_m", 0.0015)
        xs = lid_r - spout
        L.add(z_lid, _segment(lid_r - 0.0015, xs), part="spout")
        L.add(z_lid + hs, _segment(lid_r - 0.0025, xs + 0.001), part="spout")
    else:
        L.ellipse(z_lid, lid_r, part="rim")
    return L


def _segment(r: float, xs: float) -> np.ndarray:
    """The circular segment {x >= xs} of a disc of radius r, outline from (r, 0), CCW."""
    alpha = math.acos(max(-1.0, min(1.0, xs / r)))
    t = np.linspace(0.0, alpha, 200)
    arc_up = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    y = r * math.sin(alpha)
    chord = np.stack([np.full(100, xs), np.linspace(y, -y, 100)], 1)
    arc_lo = np.stack([r * np.cos(t[::-1]), -r * np.sin(t[::-1])], 1)
    return np.concatenate([arc_up, chord, arc_lo])


def _recipe_box(H: float, s: dict) -> Loft:
    """Cartons: a box with rounded vertical edges and rounded top and bottom edges."""
    a, b = _get(s, "width_m") / 2, _get(s, "depth_m") / 2
    rv = s.get("corner_radius_m", 0.003)
    re_ = s.get("edge_radius_m", 0.002)
    L = Loft()

    def ring(z, inset):
        L.add(z, union_outline([rrect_part(-a + inset, a - inset, b - inset, max(rv - inset, 0.0003))]))

    for dz, inset in fillet(re_, 3, bottom=True):
        ring(dz, inset)
    for dz, inset in fillet(re_, 3, bottom=False):
        ring(H + dz, inset)
    return L


def _recipe_tube(H: float, s: dict) -> Loft:
    """A squeeze tube standing on its flip cap: oval cap, shoulder, a body flattening upward from an oval
    into a thin sheet, and a crimped seal at the top."""
    ac, bc = _get(s, "cap_width_m") / 2, _get(s, "cap_depth_m") / 2
    hc = _get(s, "cap_height_m")
    wt = _get(s, "width_m") / 2          # half-width at the crimp (the widest)
    dt = _get(s, "depth_m") / 2          # half-thickness at the shoulder (the thickest)
    hcr = s.get("crimp_height_m", 0.011)
    tc = s.get("crimp_thickness_m", 0.0024) / 2
    L = Loft()
    for dz, inset in fillet(0.0015, 2, bottom=True):
        L.ellipse(dz, ac - inset, bc - inset, 2.4, part="cap")
    zg = 0.65 * hc
    for dz, inset in ((-0.0008, 0.0), (0.0, 0.0006), (0.0008, 0.0)):
        L.ellipse(zg + dz, ac - inset, bc - inset, 2.4, part="cap")
    L.ellipse(hc, ac, bc, 2.4, part="cap")
    # shoulder: a flat step out to the tube and a short taper
    a1, b1 = 0.8 * wt, dt - 0.0015
    L.ellipse(hc, a1 - 0.002, b1 - 0.002, part="body")
    L.ellipse(hc + 0.004, a1, b1, part="body")
    z0, z1 = hc + 0.008, H - hcr
    for t in np.linspace(0.0, 1.0, 9):
        a = a1 + (wt - a1) * t ** 0.6
        b = tc + (dt - tc) * (1.0 - t) ** 1.3
        if t == 0.0:
            b = dt
        L.ellipse(z0 + (z1 - z0) * t, a, b, part="body")
    for z in (z1 + 0.0005, H - 0.001):
        L.add(z, union_outline([rrect_part(-wt, wt, tc, tc)]), part="body")
    L.add(H, union_outline([rrect_part(-wt + 0.001, wt - 0.001, tc * 0.8, tc * 0.8)]), part="body")
    return L


def _recipe_glow_pack(H: float, s: dict) -> Loft:
    """A pack of glow sticks: sticks side by side in a clear bag (a scalloped outline), sealed at the
    bottom, under a thin printed header card."""
    w = _get(s, "width_m") / 2
    k = int(_get(s, "sticks"))
    r = _get(s, "stick_diameter_m") / 2
    bag = s.get("bag_m", 0.001)
    card_h = _get(s, "card_height_m")
    card_t = s.get("card_thickness_m", 0.002) / 2
    d = _get(s, "depth_m") / 2
    centres = np.linspace(-w + r + bag, w - r - bag, k)
    web = d - r - bag + r * 0.6 if d > r + bag else 0.7 * r

    def outline(scale_y: float) -> np.ndarray:
        parts = [ellipse_part(c, r + bag, (r + bag) * scale_y) for c in centres]
        parts.append(rrect_part(-w, w, min(web, 0.75 * (r + bag)) * scale_y, 0.002 * scale_y))
        return union_outline(parts)

    L = Loft()
    for dz, sy in ((0.0, 0.55), (0.0007, 0.8), (0.002, 0.95), (0.004, 1.0)):
        L.add(dz, outline(sy), part="body")
    z_seal = H - card_h
    L.add(z_seal - 0.006, outline(1.0), part="body")
    L.add(z_seal - 0.002, outline(0.45), part="body")
    L.add(z_seal, union_outline([rrect_part(-w, w, 1.6 * card_t, card_t)]), part="card")
    L.add(z_seal + 0.001, union_outline([rrect_part(-w, w, card_t, card_t)]), part="card")
    rc = 0.004
    for phi in np.linspace(0, np.pi / 2, 4):
        inset = rc - rc * math.cos(phi)
        L.add(H - rc + rc * math.sin(phi), union_outline([rrect_part(-w + inset, w - inset, card_t, card_t)]),
              part="card")
    return L


def _recipe_trigger_spray(H: float, s: dict) -> Loft:
    """A trigger-spray bottle: flat oval body with a grip waist (or the front view measured on its photo,
    ``profile_m`` = [z, x_back, x_front] about the neck axis, with the nozzle tip at ``nozzle_x_m``), shoulder
    and neck, a screw closure, and the sprayer head: a shroud, a trigger hanging under the nozzle (joined to
    the shroud by a thin web, the trigger's pivot housing), and the nozzle block whose top slopes down toward
    the nozzle."""
    n = s.get("exponent", 2.5)
    u = H / 0.257            # head proportions are drawn for the 257 mm bottle (facts §2) and scale with H
    rn, rcl = 0.0135 * u, 0.017 * u
    L = Loft()
    if "profile_m" in s:
        # the front view measured on the product photo: [z, x_back, x_front] about the neck axis (x = 0,
        # +x toward the nozzle); the depth is depth_m where the body is wider than that, else round
        bd = _get(s, "depth_m") / 2
        z_knots, prof = _profile(s, "profile_m", 2)
        z_sh = float(z_knots[-1])
        z_nk = _get(s, "neck_z_m")
        x_tip = _get(s, "nozzle_x_m")
        rbase = s.get("base_radius_m", 0.005)
        widest = max(float(prof(z)[1] - prof(z)[0]) for z in z_knots)
        if abs(widest - _get(s, "width_m")) > 1e-4:
            raise InputError(f"shape.width_m = {s['width_m']}: the profile's widest knot is {widest:.4f} m")

        def ring(z):
            back, front = (float(v) for v in prof(z))
            a = (front - back) / 2
            return a, min(bd, a), (front + back) / 2

        for dz, inset in fillet(rbase, 3, bottom=True):
            a, b, cx = ring(dz)
            L.ellipse(dz, a - inset, b - inset, n, cx=cx)
        for z in _profile_heights(z_knots, rbase, long_m=0.04):     # the head needs the faces
            a, b, cx = ring(z)
            L.ellipse(z, a, b, n, cx=cx)
        a_sh, b_sh, cx_sh = ring(z_sh)
    else:
        x_total = _get(s, "width_m")
        bw, bd = _get(s, "body_width_m") / 2, _get(s, "depth_m") / 2
        z_sh, z_nk = 0.62 * H, 0.725 * H
        x_tip = -bw + x_total      # the nozzle tip: the footprint's x extent from the body's back
        waist_z, waist_half, waist = 0.42 * H, 0.09 * H, 0.005

        def body(z):
            inset = waist * 0.5 * (1 + math.cos(math.pi * (z - waist_z) / waist_half)) \
                if abs(z - waist_z) < waist_half else 0.0
            return bw - inset, bd - inset

        for dz, inset in fillet(0.005, 3, bottom=True):
            a, b = body(dz)
            L.ellipse(dz, a - inset, b - inset, n)
        for z in [waist_z + waist_half * t for t in np.linspace(-1, 1, 7)] + [z_sh]:
            a, b = body(z)
            L.ellipse(z, a, b, n)
        a_sh, b_sh, cx_sh = bw, bd, 0.0
    z_cl0 = z_nk + 0.006 * u
    z_cl1 = z_cl0 + 0.016 * u
    for phi in np.linspace(0, np.pi / 2, 6)[1:]:
        c = math.cos(phi)
        L.ellipse(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (a_sh - rn) * c, rn + (b_sh - rn) * c,
                  2.0 + (n - 2.0) * c, cx=cx_sh * c)
    L.ellipse(z_cl0, rn)
    L.ellipse(z_cl0, rcl - 0.001, part="head")
    L.ellipse(z_cl0 + 0.001, rcl, part="head")
    L.ellipse(z_cl1, rcl, part="head")
    # head, in the neck's frame (neck axis at x = 0), lengths in metres scaled by u
    z_h = z_cl1
    z_nz0, z_nz1 = z_h + 0.022 * u, z_h + 0.028 * u   # nozzle block underside slopes between these
    z_slope = H - 0.009 * u                            # the top slopes down toward the nozzle above this
    x_rear = -0.019 * u
    hw_shroud, hw_head, hw_nozzle = 0.0135 * u, 0.0150 * u, 0.0065 * u

    def shroud_front(z):
        return 0.015 * u + 0.25 * (z - z_h)

    def trigger(z):
        """x-range and half-width of the trigger at height z (None where there is none)."""
        t0, t1 = z_h + 0.003 * u, z_h + 0.026 * u
        if z < t0 or z > t1:
            return None
        f = (z - t0) / (t1 - t0)
        back = shroud_front(t0) - 0.001 + f * (0.030 * u - shroud_front(t0) + 0.001)
        hw = 0.008 * u * math.sqrt(max(0.05, min(1.0, (z - t0) / (0.004 * u))))
        return back, back + 0.009 * u, hw

    def nozzle_front(z):
        if z < z_nz0:
            return None
        if z < z_nz1:
            return shroud_front(z) + (x_tip - shroud_front(z)) * (z - z_nz0) / (z_nz1 - z_nz0)
        if z <= z_slope:
            return x_tip
        return x_tip - (x_tip - 0.004 * u) * (z - z_slope) / (H - z_slope)

    def section(z):
        parts = [rrect_part(-0.017 * u, shroud_front(z), hw_shroud, 0.006 * u)]
        tr = trigger(z)
        if tr is not None:
            back, front, hw = tr
            parts.append(rrect_part(back, front, hw, min(hw, 0.003 * u)))
            if back > shroud_front(z) - 0.002 * u:
                parts.append(rrect_part(shroud_front(z) - 0.003 * u, back + 0.002 * u, 0.0022 * u,
                                         0.001 * u))
        xf = nozzle_front(z)
        if xf is not None:
            xr = x_rear + (0.006 * u if z > H - 0.003 * u else 0.0) * (z - (H - 0.003 * u)) / (0.003 * u)
            nose = max(xf - 0.018 * u, xr + 0.004 * u)

            def hn(x, xr=xr, xf=xf, nose=nose):
                base = np.where(x < nose, hw_head, hw_head + (hw_nozzle - hw_head) * (x - nose) / (xf - nose))
                r = 0.004 * u
                d = np.maximum(0.0, np.maximum(x - (xf - r), (xr + r) - x))
                return base - r + np.sqrt(np.maximum(r * r - d * d, 0.0))

            parts.append((xr, xf, hn))
        return union_outline(parts)

    zs = np.concatenate([np.linspace(z_h, z_h + 0.004 * u, 3)[1:],
                         np.linspace(z_h + 0.0045 * u, z_nz0, 7),
                         np.linspace(z_nz0 + 0.001 * u, z_nz1, 4),
                         np.linspace(z_nz1 + 0.002 * u, z_slope, 3),
                         np.linspace(z_slope, H, 5)[1:]])
    L.add(z_h, union_outline([rrect_part(-0.017 * u, shroud_front(z_h), hw_shroud, 0.006 * u)]), part="head")
    for z in zs:
        L.add(float(z), section(float(z)), part="head")
    return L


def _recipe_angled_neck(H: float, s: dict) -> Loft:
    """A toilet-cleaner bottle: an oval body (constant, or the front view measured on its photo: ``profile_m``
    = [z, x_back, x_front]) whose shoulder rises to the back and bends into a neck angled forward over the
    body, ending in a cap with a short nozzle (all rings perpendicular to the neck)."""
    bw, bd = _get(s, "body_width_m") / 2, _get(s, "depth_m") / 2
    n = s.get("exponent", 2.4)
    angle = math.radians(_get(s, "neck_angle_deg"))
    rn, rc, rz = _get(s, "neck_diameter_m") / 2, _get(s, "cap_diameter_m") / 2, 0.0055
    bend_r = s.get("bend_radius_m", 0.032)
    l_neck, l_cap, l_noz = s.get("neck_length_m", 0.018), s.get("cap_length_m", 0.022), 0.008
    prof = None
    if "profile_m" in s:
        # the front view measured on the product photo: [z, x_back, x_front] about the body's centre line
        z_knots, prof = _profile(s, "profile_m", 2)
        widest = max(float(prof(z)[1] - prof(z)[0]) for z in z_knots)
        if abs(widest - 2 * bw) > 1e-4:
            raise InputError(f"shape.body_width_m = {2 * bw}: the profile's widest knot is {widest:.4f} m")

    def ring(z):
        """Half-width, half-depth and centre of the body at height z."""
        if prof is None:
            return bw, bd, 0.0
        back, front = (float(v) for v in prof(z))
        return (front - back) / 2, bd, (front + back) / 2

    def build(z_top_body: float) -> Loft:
        z_sh = z_top_body
        z_nk = z_sh + s.get("shoulder_m", 0.038)
        a_sh, b_sh, cx_sh = ring(z_sh)
        x_neck = cx_sh - a_sh + rn + s.get("neck_back_m", 0.010)
        L = Loft()
        for dz, inset in fillet(0.005, 3, bottom=True):
            a, b, cx = ring(dz)
            L.ellipse(dz, a - inset, b - inset, n, cx=cx)
        if prof is not None:
            for z in _profile_heights(z_knots, 0.005):
                if z < z_sh - 0.003:
                    a, b, cx = ring(z)
                    L.ellipse(z, a, b, n, cx=cx)
        L.ellipse(z_sh, a_sh * 0.98, b_sh * 0.98, n, cx=cx_sh)
        for phi in np.linspace(0, np.pi / 2, 7)[1:]:
            c = math.cos(phi)
            L.ellipse(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (0.98 * a_sh - rn) * c,
                      rn + (0.98 * b_sh - rn) * c, 2.0 + (n - 2.0) * c, cx=cx_sh * c + x_neck * (1 - c))
        o0 = np.array([x_neck, 0.0, z_nk])
        circle = superellipse(rn, rn)
        for th in np.linspace(0, angle, 7)[1:]:
            o = o0 + bend_r * np.array([1 - math.cos(th), 0.0, math.sin(th)])
            L.add(0.0, circle, origin=o, R=rot_y(th))
        R = rot_y(angle)
        axis = R[:, 2]
        ob = o0 + bend_r * np.array([1 - math.cos(angle), 0.0, math.sin(angle)])
        oc = ob + axis * l_neck
        L.add(0.0, circle, origin=oc, R=R)
        L.add(0.0, superellipse(rc - 0.001, rc - 0.001), origin=oc, R=R, part="cap")
        L.add(0.0, superellipse(rc, rc), origin=oc + axis * 0.001, R=R, part="cap")
        for dz, inset in fillet(0.0015, 2, bottom=False):
            L.add(0.0, superellipse(rc - inset, rc - inset), origin=oc + axis * (l_cap + dz), R=R, part="cap")
        on = oc + axis * l_cap
        L.add(0.0, superellipse(rz, rz), origin=on, R=R, part="cap")
        for dz, inset in fillet(0.002, 2, bottom=False):
            L.add(0.0, superellipse(rz - inset, rz - inset), origin=on + axis * (l_noz + dz), R=R, part="cap")
        return L

    guess = 0.62 * H
    L = build(guess)
    zmax = max(r[:, 2].max() for r in L.rings)
    return build(guess + (H - zmax))


def _recipe_handled_jug(H: float, s: dict) -> HandleLoft:
    """A jug with a handle at one side (+x): a body of rounded-rectangle sections (a flat right wall, a
    rounded base) whose shoulder rounds into a round neck and screw cap, and a handle loop: a tube swept
    around the right half of the through-hole (a rounded rectangle in the x-z plane, open front to back)
    from the body's wall above the hole to the wall below it. The tube's outer side follows the handle's
    front-view outline: a quarter ellipse from the wall at ``handle_top_z_m`` down to the grip's outer side
    at ``handle_shoulder_z_m``, the grip's outer side at x = width_m / 2, a rounded corner, and the floor
    (the part under the hole stands on the table with the body). The handle is as deep as the body's wall
    points nearest ``handle_depth_m`` allow (the tube's rims are points of the body's rings)."""
    W, D = _get(s, "width_m"), _get(s, "depth_m")
    Wb = _get(s, "body_width_m")
    rc, rb = _get(s, "corner_radius_m"), s.get("base_radius_m", 0.005)
    z_sh, z_nk = _get(s, "shoulder_z_m"), _get(s, "neck_z_m")
    rn = _get(s, "neck_diameter_m") / 2
    z_cap, ac = _get(s, "cap_z_m"), _get(s, "cap_diameter_m") / 2
    hw, z_hb, z_ht = _get(s, "hole_width_m"), _get(s, "hole_bottom_z_m"), _get(s, "hole_top_z_m")
    rh = _get(s, "hole_radius_m")
    z_top, z_side = _get(s, "handle_top_z_m"), _get(s, "handle_shoulder_z_m")
    r_low, r_edge = _get(s, "handle_corner_radius_m"), _get(s, "handle_edge_radius_m")
    x0, xw = -W / 2, -W / 2 + Wb                # the body's left side and its right wall (the hole's left)
    xb = (x0 + xw) / 2
    if not (rb < z_hb < z_ht < z_top < z_sh < z_nk < z_cap < H and xw + hw < W / 2 and 2 * rh <= hw):
        raise InputError("shape: handled_jug heights or widths out of order")
    n, m = 48, 8                                  # ring points; ring intervals across each rim
    L = Loft(n)

    def wall(z, a=Wb / 2, b=D / 2, r=rc, part="body"):
        L.add(z, union_outline([rrect_part(xb - a, xb + a, b, r)]), part=part)

    for dz, inset in fillet(rb, 3, bottom=True):
        wall(dz, Wb / 2 - inset, D / 2 - inset, max(rc - inset, 0.0005))
    i_low0 = len(L.rings) - 1                      # ring at z = rb: the lower rim's far edge
    for z in np.linspace(rb, z_hb, m + 1)[1:]:
        wall(float(z))
    i_low1 = len(L.rings) - 1                      # ring at the hole's floor
    for z in np.linspace(z_ht, z_top, m + 1):
        wall(float(z))
    i_up0, i_up1 = i_low1 + 1, len(L.rings) - 1
    wall(z_sh)
    for phi in np.linspace(0, np.pi / 2, 7)[1:]:
        c = math.cos(phi)
        wall(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (Wb / 2 - rn) * c, rn + (D / 2 - rn) * c,
             rn + (rc - rn) * c)
    L.ellipse(z_cap, rn, cx=xb)
    fb = 0.001
    L.ellipse(z_cap, ac - fb, cx=xb, part="cap")
    for dz, inset in fillet(fb, 2, bottom=True)[1:]:
        L.ellipse(z_cap + dz, ac - inset, cx=xb, part="cap")
    for dz, inset in fillet(0.0015, 3, bottom=False):
        L.ellipse(H + dz, ac - inset, cx=xb, part="cap")

    # the rims: ring points -k..k of the flat right wall, as near the wanted handle depth as they fall
    ring0 = L.rings[i_low1]
    k = max(1, int(round(_get(s, "handle_depth_m") / 2 / abs(ring0[1, 1] - ring0[0, 1]))))
    if abs(ring0[k, 0] - xw) > 1e-6:
        raise InputError("shape.handle_depth_m: deeper than the flat part of the body's right wall")
    up, low = (i_up0, i_up1, k), (i_low1, i_low0, k)
    H_loft = HandleLoft(L, up, low, [])
    rim = H_loft.rim_points(up)
    uv = np.column_stack([(rim[:, 2] - z_ht) / (z_top - z_ht), rim[:, 1] / rim[:, 1].max()])
    b = float(rim[:, 1].max())

    # the outer outline of the handle, for the tube's outer side (a dense polyline, rays cross it once)
    t = np.linspace(0, np.pi / 2, 60)
    ell = np.column_stack([xw + (W / 2 - xw) * np.sin(t), z_side + (z_top - z_side) * np.cos(t)])
    t = np.linspace(0, np.pi / 2, 20)
    arc = np.column_stack([W / 2 - r_low + r_low * np.cos(t), r_low - r_low * np.sin(t)])
    outline = np.concatenate([ell, arc, [[xw - 0.05, 0.0]]])

    def reach(o, d):
        """Distance along the ray o + t d (x-z plane) to the outer outline."""
        p0, p1 = outline[:-1], outline[1:]
        e = p1 - p0
        den = d[0] * e[:, 1] - d[1] * e[:, 0]
        w = p0 - o
        with np.errstate(divide="ignore", invalid="ignore"):
            tt = (w[:, 0] * e[:, 1] - w[:, 1] * e[:, 0]) / den
            ss = (w[:, 0] * d[1] - w[:, 1] * d[0]) / den
        ok = (np.abs(den) > 1e-12) & (ss >= -1e-9) & (ss <= 1 + 1e-9) & (tt > 0)
        return float(tt[ok].min())

    # the tube's path: the hole's outline from its top-left corner round the right side to its bottom-left
    xr = xw + hw
    stations = []                                   # (origin (x, z), outward normal (x, z))
    for x in np.linspace(xw, xr - rh, 5)[1:]:
        stations.append(((x, z_ht), (0.0, 1.0)))
    for th in np.linspace(np.pi / 2, 0, 6)[1:]:
        stations.append(((xr - rh + rh * math.cos(th), z_ht - rh + rh * math.sin(th)), (math.cos(th), math.sin(th))))
    for z in np.linspace(z_ht - rh, z_hb + rh, 6)[1:-1]:
        stations.append(((xr, z), (1.0, 0.0)))
    for th in np.linspace(0, -np.pi / 2, 6):
        stations.append(((xr - rh + rh * math.cos(th), z_hb + rh + rh * math.sin(th)), (math.cos(th), math.sin(th))))
    for x in np.linspace(xr - rh, xw, 5)[1:-1]:
        stations.append(((x, z_hb), (0.0, -1.0)))
    lengths = np.concatenate([[0.0], np.cumsum([math.dist(a[0], c[0]) for a, c in zip(stations[:-1], stations[1:])])])
    lengths += math.dist((xw, z_ht), stations[0][0])
    total = lengths[-1] + math.dist(stations[-1][0], (xw, z_hb))
    tube = []
    for ((ox, oz), (nx, nz)), sl in zip(stations, lengths):
        o, d = np.array([ox, oz]), np.array([nx, nz])
        T = reach(o, d)
        r = r_edge * min(1.0, min(sl, total - sl) / r_edge)
        q = rounded_rect_loop(uv, T, b, r)
        tube.append(np.column_stack([ox + q[:, 0] * nx, q[:, 1], oz + q[:, 0] * nz]))
    return HandleLoft(L, up, low, tube)


Recipe = Callable[[float, dict], Loft]
RECIPES: dict[str, Recipe] = {
    "bottle": _recipe_bottle,
    "can": _recipe_can,
    "box": _recipe_box,
    "tube": _recipe_tube,
    "glow_pack": _recipe_glow_pack,
    "trigger_spray": _recipe_trigger_spray,
    "angled_neck": _recipe_angled_neck,
    "handled_jug": _recipe_handled_jug,
}

# The keys each recipe reads from its [shape] table (besides kind, shape_note, inverted and the *_source
# keys): the catalogue refuses any other, so a misspelt dimension cannot fall back to a default unseen.
SHAPE_KEYS: dict[str, frozenset] = {
    "bottle": frozenset({
        "width_m", "depth_m", "exponent", "base_radius_m", "profile_m", "top_scale", "waist_m", "waist_z_m",
        "waist_half_m", "shoulder_z_m", "neck_z_m", "neck_diameter_m", "cap_z_m", "cap_diameter_m",
        "cap_depth_m", "cap_exponent", "cap_style", "dome_m", "spout_diameter_m", "nozzle_z_m",
        "nozzle_diameter_m", "nozzle_tip_m"}),
    "can": frozenset({"diameter_m", "body_inset_m", "seam_m", "bottom_recess_m", "top_recess_m", "beads",
                      "spout_m", "spout_height_m"}),
    "box": frozenset({"width_m", "depth_m", "corner_radius_m", "edge_radius_m"}),
    "tube": frozenset({"width_m", "depth_m", "cap_width_m", "cap_depth_m", "cap_height_m", "crimp_height_m",
                       "crimp_thickness_m"}),
    "glow_pack": frozenset({"width_m", "depth_m", "sticks", "stick_diameter_m", "bag_m", "card_height_m",
                            "card_thickness_m"}),
    "trigger_spray": frozenset({"width_m", "body_width_m", "depth_m", "exponent", "profile_m", "base_radius_m",
                                "neck_z_m", "nozzle_x_m"}),
    "angled_neck": frozenset({"body_width_m", "depth_m", "exponent", "profile_m", "neck_angle_deg",
                              "neck_diameter_m", "cap_diameter_m", "bend_radius_m", "neck_length_m",
                              "cap_length_m", "neck_back_m", "shoulder_m"}),
    "handled_jug": frozenset({
        "width_m", "depth_m", "body_width_m", "corner_radius_m", "base_radius_m", "shoulder_z_m", "neck_z_m",
        "neck_diameter_m", "cap_z_m", "cap_diameter_m", "hole_width_m", "hole_bottom_z_m", "hole_top_z_m",
        "hole_radius_m", "handle_top_z_m", "handle_shoulder_z_m", "handle_corner_radius_m",
        "handle_edge_radius_m", "handle_depth_m"}),
}
COMMON_SHAPE_KEYS = frozenset({"kind", "shape_note", "inverted"})


def is_dimension(key: str) -> bool:
    """A shape key holding a length (``_m``, also a profile of lengths) or an angle (``_deg``)."""
    return key.endswith("_m") or key.endswith("_deg")


def source_key(key: str) -> str:
    """The key recording where a dimension comes from: ``width_m`` -> ``width_source``."""
    return key[: key.rindex("_")] + "_source"


def generate_shape(entry: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The visual mesh of a catalogue entry in the object frame: ``(V, F, face_part, part_names)``.

    The loft is moved so the bounding box's bottom centre is the origin and scaled along z (by at most a
    few per cent, for the tilted neck) to the catalogued height exactly.
    """
    shape = entry["shape"]
    H = float(entry["height_m"])
    V, F, parts = RECIPES[shape["kind"]](H, shape).mesh()
    if shape.get("inverted", False):
        V = V * np.array([1.0, -1.0, -1.0])       # turned 180 deg about x: it stands on its cap
    lo, hi = V.min(axis=0), V.max(axis=0)
    V = V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    scale_z = H / (hi[2] - lo[2])
    if abs(scale_z - 1.0) > 0.05:
        raise RuntimeError(f"{entry['name']}: recipe height {hi[2] - lo[2]:.4f} m far from {H} m")
    V[:, 2] *= scale_z
    ext = V.max(axis=0) - V.min(axis=0)
    if ext[1] > ext[0] * (1 + 1e-9):
        V = V[:, [1, 0, 2]] * np.array([-1.0, 1.0, 1.0])   # -90 deg about z: x along the longest extent
    names = list(dict.fromkeys(parts))
    if "body" in names:
        names.remove("body")
        names.insert(0, "body")
    pid = np.array([names.index(p) for p in parts], np.int32)
    return V, F, pid, names
