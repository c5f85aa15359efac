"""The handled-jug recipe: a body of rounded-rectangle sections with a screw cap, and a handle loop at +x,
a tube stitched into two patches of the body's wall (:class:`~rig.model.objects.loft.HandleLoft`). Lengths in
metres, heights ``z`` from the bottom; the handle's path lies in the x-z plane."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.errors import InputError
from rig.model.objects.loft import HandleLoft, Loft, fillet, rounded_rect_loop, rrect_part, union_outline
from rig.model.objects.shape_table import shape_value

#: Points per ring, and ring intervals across each of the handle's rims.
_RING_POINTS, _RIM_INTERVALS = 48, 8

#: A station of the handle's tube: its origin (x, z) on the hole's outline and the outward normal (x, z).
Station = tuple[tuple[float, float], tuple[float, float]]


@dataclass(frozen=True)
class _Jug:
    """The jug's dimensions (the ``[shape]`` keys of the same names, metres)."""

    H: float
    W: float
    D: float
    Wb: float
    rc: float
    rb: float
    z_sh: float
    z_nk: float
    rn: float
    z_cap: float
    ac: float
    hw: float
    z_hb: float
    z_ht: float
    rh: float
    z_top: float
    z_side: float
    r_low: float
    r_edge: float

    @classmethod
    def read(cls, H: float, s: dict) -> _Jug:
        W, D = shape_value(s, "width_m"), shape_value(s, "depth_m")
        Wb = shape_value(s, "body_width_m")
        rc, rb = shape_value(s, "corner_radius_m"), s.get("base_radius_m", 0.005)
        z_sh, z_nk = shape_value(s, "shoulder_z_m"), shape_value(s, "neck_z_m")
        rn = shape_value(s, "neck_diameter_m") / 2
        z_cap, ac = shape_value(s, "cap_z_m"), shape_value(s, "cap_diameter_m") / 2
        hw, z_hb = shape_value(s, "hole_width_m"), shape_value(s, "hole_bottom_z_m")
        z_ht, rh = shape_value(s, "hole_top_z_m"), shape_value(s, "hole_radius_m")
        z_top, z_side = shape_value(s, "handle_top_z_m"), shape_value(s, "handle_shoulder_z_m")
        r_low, r_edge = shape_value(s, "handle_corner_radius_m"), shape_value(s, "handle_edge_radius_m")
        return cls(H, W, D, Wb, rc, rb, z_sh, z_nk, rn, z_cap, ac, hw, z_hb, z_ht, rh, z_top, z_side, r_low, r_edge)

    @property
    def x0(self) -> float:          # the body's left side
        return -self.W / 2

    @property
    def xw(self) -> float:          # the body's right wall (the hole's left)
        return -self.W / 2 + self.Wb

    @property
    def xb(self) -> float:          # the body's centre line
        return (self.x0 + self.xw) / 2

    def check(self) -> None:
        if not (self.rb < self.z_hb < self.z_ht < self.z_top < self.z_sh < self.z_nk < self.z_cap < self.H
                and self.xw + self.hw < self.W / 2 and 2 * self.rh <= self.hw):
            raise InputError("shape: handled_jug heights or widths out of order")


def _body(L: Loft, j: _Jug) -> tuple[int, int, int, int]:
    """The body's rings, shoulder, neck and cap; returns the ring indices of the handle's rims: the lower
    rim's far edge (z = rb) and near edge (the hole's floor), the upper rim's near edge (the hole's top) and
    far edge (``handle_top_z_m``)."""
    Wb, D, rc, m = j.Wb, j.D, j.rc, _RIM_INTERVALS

    def wall(z, a=Wb / 2, b=D / 2, r=rc, part="body"):
        L.add(z, union_outline([rrect_part(j.xb - a, j.xb + a, b, r)]), part=part)

    for dz, inset in fillet(j.rb, 3, bottom=True):
        wall(dz, Wb / 2 - inset, D / 2 - inset, max(rc - inset, 0.0005))
    i_low0 = len(L.rings) - 1                      # ring at z = rb: the lower rim's far edge
    for z in np.linspace(j.rb, j.z_hb, m + 1)[1:]:
        wall(float(z))
    i_low1 = len(L.rings) - 1                      # ring at the hole's floor
    for z in np.linspace(j.z_ht, j.z_top, m + 1):
        wall(float(z))
    i_up0, i_up1 = i_low1 + 1, len(L.rings) - 1
    wall(j.z_sh)
    rn = j.rn
    for phi in np.linspace(0, np.pi / 2, 7)[1:]:
        c = math.cos(phi)
        wall(j.z_sh + (j.z_nk - j.z_sh) * math.sin(phi), rn + (Wb / 2 - rn) * c, rn + (D / 2 - rn) * c,
             rn + (rc - rn) * c)
    L.ellipse(j.z_cap, rn, cx=j.xb)
    fb = 0.001
    L.ellipse(j.z_cap, j.ac - fb, cx=j.xb, part="cap")
    for dz, inset in fillet(fb, 2, bottom=True)[1:]:
        L.ellipse(j.z_cap + dz, j.ac - inset, cx=j.xb, part="cap")
    for dz, inset in fillet(0.0015, 3, bottom=False):
        L.ellipse(j.H + dz, j.ac - inset, cx=j.xb, part="cap")
    return i_low0, i_low1, i_up0, i_up1


def _outer_outline(j: _Jug) -> np.ndarray:
    """The outer outline of the handle (x, z), for the tube's outer side: a dense polyline that rays from
    the hole cross once."""
    xw = j.xw
    t = np.linspace(0, np.pi / 2, 60)
    ell = np.column_stack([xw + (j.W / 2 - xw) * np.sin(t), j.z_side + (j.z_top - j.z_side) * np.cos(t)])
    t = np.linspace(0, np.pi / 2, 20)
    arc = np.column_stack([j.W / 2 - j.r_low + j.r_low * np.cos(t), j.r_low - j.r_low * np.sin(t)])
    return np.concatenate([ell, arc, [[xw - 0.05, 0.0]]])


def _reach(outline: np.ndarray, o: np.ndarray, d: np.ndarray) -> float:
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


def _stations(j: _Jug) -> list[Station]:
    """The tube's path: the hole's outline from its top-left corner round the right side to its bottom-left."""
    xw, rh, z_ht, z_hb = j.xw, j.rh, j.z_ht, j.z_hb
    xr = xw + j.hw
    stations: list[Station] = []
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
    return stations


def _tube(j: _Jug, stations: list[Station], uv: np.ndarray, b: float) -> list[np.ndarray]:
    """The tube's rings along ``stations``: rounded rectangles through the rim points ``uv`` (the rims'
    normalised coordinates), ``b`` deep, reaching the outer outline and rounded less near the wall."""
    outline = _outer_outline(j)
    xw = j.xw
    lengths = np.concatenate([[0.0], np.cumsum([math.dist(a[0], c[0]) for a, c in zip(stations[:-1], stations[1:])])])
    lengths += math.dist((xw, j.z_ht), stations[0][0])
    total = lengths[-1] + math.dist(stations[-1][0], (xw, j.z_hb))
    tube = []
    for ((ox, oz), (nx, nz)), sl in zip(stations, lengths):
        o, d = np.array([ox, oz]), np.array([nx, nz])
        T = _reach(outline, o, d)
        r = j.r_edge * min(1.0, min(sl, total - sl) / j.r_edge)
        q = rounded_rect_loop(uv, T, b, r)
        tube.append(np.column_stack([ox + q[:, 0] * nx, q[:, 1], oz + q[:, 0] * nz]))
    return tube


def recipe_handled_jug(H: float, s: dict) -> HandleLoft:
    """A jug with a handle at one side (+x): a body of rounded-rectangle sections (a flat right wall, a
    rounded base) whose shoulder rounds into a round neck and screw cap, and a handle loop: a tube swept
    around the right half of the through-hole (a rounded rectangle in the x-z plane, open front to back)
    from the body's wall above the hole to the wall below it. The tube's outer side follows the handle's
    front-view outline: a quarter ellipse from the wall at ``handle_top_z_m`` down to the grip's outer side
    at ``handle_shoulder_z_m``, the grip's outer side at x = width_m / 2, a rounded corner, and the floor
    (the part under the hole stands on the table with the body). The handle is as deep as the body's wall
    points nearest ``handle_depth_m`` allow (the tube's rims are points of the body's rings)."""
    j = _Jug.read(H, s)
    j.check()
    L = Loft(_RING_POINTS)
    i_low0, i_low1, i_up0, i_up1 = _body(L, j)

    # the rims: ring points -k..k of the flat right wall, as near the wanted handle depth as they fall
    ring0 = L.rings[i_low1]
    k = max(1, int(round(shape_value(s, "handle_depth_m") / 2 / abs(ring0[1, 1] - ring0[0, 1]))))
    if abs(ring0[k, 0] - j.xw) > 1e-6:
        raise InputError("shape.handle_depth_m: deeper than the flat part of the body's right wall")
    up, low = (i_up0, i_up1, k), (i_low1, i_low0, k)
    rim = HandleLoft(L, up, low, []).rim_points(up)
    uv = np.column_stack([(rim[:, 2] - j.z_ht) / (j.z_top - j.z_ht), rim[:, 1] / rim[:, 1].max()])
    b = float(rim[:, 1].max())
    return HandleLoft(L, up, low, _tube(j, _stations(j), uv, b))
