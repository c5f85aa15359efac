"""The simple recipes: cans and drums, cartons, the squeeze tube and the glow-stick pack, each a loft of
plain sections. Lengths in metres, heights ``z`` from the bottom."""

from __future__ import annotations

import math

import numpy as np

from rig.model.objects.loft import Loft, ellipse_part, fillet, rrect_part, union_outline
from rig.model.objects.shape_table import shape_value


def recipe_can(H: float, s: dict) -> Loft:
    """Cans and drums: seamed rims at both ends (the ends recessed inside them), a label body with
    optional beads, and an optional raised pour spout on the lid (a circular segment at +x)."""
    R = shape_value(s, "diameter_m") / 2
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


def recipe_box(H: float, s: dict) -> Loft:
    """Cartons: a box with rounded vertical edges and rounded top and bottom edges."""
    a, b = shape_value(s, "width_m") / 2, shape_value(s, "depth_m") / 2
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


def recipe_tube(H: float, s: dict) -> Loft:
    """A squeeze tube standing on its flip cap: oval cap, shoulder, a body flattening upward from an oval
    into a thin sheet, and a crimped seal at the top."""
    ac, bc = shape_value(s, "cap_width_m") / 2, shape_value(s, "cap_depth_m") / 2
    hc = shape_value(s, "cap_height_m")
    wt = shape_value(s, "width_m") / 2          # half-width at the crimp (the widest)
    dt = shape_value(s, "depth_m") / 2          # half-thickness at the shoulder (the thickest)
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


def recipe_glow_pack(H: float, s: dict) -> Loft:
    """A pack of glow sticks: sticks side by side in a clear bag (a scalloped outline), sealed at the
    bottom, under a thin printed header card."""
    w = shape_value(s, "width_m") / 2
    k = int(shape_value(s, "sticks"))
    r = shape_value(s, "stick_diameter_m") / 2
    bag = s.get("bag_m", 0.001)
    card_h = shape_value(s, "card_height_m")
    card_t = s.get("card_thickness_m", 0.002) / 2
    d = shape_value(s, "depth_m") / 2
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

