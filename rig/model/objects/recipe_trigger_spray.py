"""The trigger-spray recipe: a flat oval body (or its measured front view), shoulder, neck and screw closure,
and the sprayer head drawn as sections of a shroud, a trigger and a nozzle block. Lengths in metres, heights
``z`` from the bottom, x toward the nozzle."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.errors import InputError
from rig.model.objects.loft import Loft, fillet, rrect_part, union_outline
from rig.model.objects.shape_table import profile_heights, shape_profile, shape_value


@dataclass(frozen=True)
class _Shoulder:
    """Where the body ends: the shoulder height ``z_sh``, the neck height ``z_nk``, the nozzle tip's x
    ``x_tip`` and the shoulder ring's half-axes ``a_sh``, ``b_sh`` and centre ``cx_sh``."""

    z_sh: float
    z_nk: float
    x_tip: float
    a_sh: float
    b_sh: float
    cx_sh: float


def _profiled_body(L: Loft, s: dict, n: float) -> _Shoulder:
    """The front view measured on the product photo: [z, x_back, x_front] about the neck axis (x = 0,
    +x toward the nozzle); the depth is depth_m where the body is wider than that, else round."""
    bd = shape_value(s, "depth_m") / 2
    z_knots, prof = shape_profile(s, "profile_m", 2)
    z_sh = float(z_knots[-1])
    z_nk = shape_value(s, "neck_z_m")
    x_tip = shape_value(s, "nozzle_x_m")
    rbase = s.get("base_radius_m", 0.005)
    widest = max(float(prof(z)[1] - prof(z)[0]) for z in z_knots)
    if abs(widest - shape_value(s, "width_m")) > 1e-4:
        raise InputError(f"shape.width_m = {s['width_m']}: the profile's widest knot is {widest:.4f} m")

    def ring(z):
        back, front = (float(v) for v in prof(z))
        a = (front - back) / 2
        return a, min(bd, a), (front + back) / 2

    for dz, inset in fillet(rbase, 3, bottom=True):
        a, b, cx = ring(dz)
        L.ellipse(dz, a - inset, b - inset, n, cx=cx)
    for z in profile_heights(z_knots, rbase, long_m=0.04):     # the head needs the faces
        a, b, cx = ring(z)
        L.ellipse(z, a, b, n, cx=cx)
    a_sh, b_sh, cx_sh = ring(z_sh)
    return _Shoulder(z_sh, z_nk, x_tip, a_sh, b_sh, cx_sh)


def _waisted_body(L: Loft, s: dict, H: float, n: float) -> _Shoulder:
    """A flat oval body ``body_width_m`` wide with a grip waist, proportions of the 257 mm bottle."""
    x_total = shape_value(s, "width_m")
    bw, bd = shape_value(s, "body_width_m") / 2, shape_value(s, "depth_m") / 2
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
    return _Shoulder(z_sh, z_nk, x_tip, bw, bd, 0.0)


@dataclass(frozen=True)
class _Head:
    """The sprayer head in the neck's frame (neck axis at x = 0) from its base ``z_h`` to the top ``H``;
    its lengths are drawn for the 257 mm bottle and scaled by ``u``."""

    H: float
    u: float
    z_h: float
    x_tip: float

    @property
    def z_nz0(self) -> float:        # the nozzle block's underside slopes between z_nz0 and z_nz1
        return self.z_h + 0.022 * self.u

    @property
    def z_nz1(self) -> float:
        return self.z_h + 0.028 * self.u

    @property
    def z_slope(self) -> float:      # the top slopes down toward the nozzle above this
        return self.H - 0.009 * self.u

    def shroud_front(self, z: float) -> float:
        return 0.015 * self.u + 0.25 * (z - self.z_h)

    def trigger(self, z: float) -> tuple[float, float, float] | None:
        """x-range and half-width of the trigger at height z (None where there is none)."""
        u = self.u
        t0, t1 = self.z_h + 0.003 * u, self.z_h + 0.026 * u
        if z < t0 or z > t1:
            return None
        f = (z - t0) / (t1 - t0)
        back = self.shroud_front(t0) - 0.001 + f * (0.030 * u - self.shroud_front(t0) + 0.001)
        hw = 0.008 * u * math.sqrt(max(0.05, min(1.0, (z - t0) / (0.004 * u))))
        return back, back + 0.009 * u, hw

    def nozzle_front(self, z: float) -> float | None:
        z_nz0, z_nz1, z_slope, x_tip = self.z_nz0, self.z_nz1, self.z_slope, self.x_tip
        if z < z_nz0:
            return None
        if z < z_nz1:
            return self.shroud_front(z) + (x_tip - self.shroud_front(z)) * (z - z_nz0) / (z_nz1 - z_nz0)
        if z <= z_slope:
            return x_tip
        return x_tip - (x_tip - 0.004 * self.u) * (z - z_slope) / (self.H - z_slope)

    def section(self, z: float) -> np.ndarray:
        u, H = self.u, self.H
        hw_shroud, hw_head, hw_nozzle = 0.0135 * u, 0.0150 * u, 0.0065 * u
        x_rear = -0.019 * u
        parts = [rrect_part(-0.017 * u, self.shroud_front(z), hw_shroud, 0.006 * u)]
        tr = self.trigger(z)
        if tr is not None:
            back, front, hw = tr
            parts.append(rrect_part(back, front, hw, min(hw, 0.003 * u)))
            if back > self.shroud_front(z) - 0.002 * u:
                parts.append(rrect_part(self.shroud_front(z) - 0.003 * u, back + 0.002 * u, 0.0022 * u,
                                         0.001 * u))
        xf = self.nozzle_front(z)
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

    def add_to(self, L: Loft) -> None:
        u, z_h = self.u, self.z_h
        zs = np.concatenate([np.linspace(z_h, z_h + 0.004 * u, 3)[1:],
                             np.linspace(z_h + 0.0045 * u, self.z_nz0, 7),
                             np.linspace(self.z_nz0 + 0.001 * u, self.z_nz1, 4),
                             np.linspace(self.z_nz1 + 0.002 * u, self.z_slope, 3),
                             np.linspace(self.z_slope, self.H, 5)[1:]])
        L.add(z_h, union_outline([rrect_part(-0.017 * u, self.shroud_front(z_h), 0.0135 * u, 0.006 * u)]),
              part="head")
        for z in zs:
            L.add(float(z), self.section(float(z)), part="head")


def recipe_trigger_spray(H: float, s: dict) -> Loft:
    """A trigger-spray bottle: flat oval body with a grip waist (or the front view measured on its photo,
    ``profile_m`` = [z, x_back, x_front] about the neck axis, with the nozzle tip at ``nozzle_x_m``), shoulder
    and neck, a screw closure, and the sprayer head: a shroud, a trigger hanging under the nozzle (joined to
    the shroud by a thin web, the trigger's pivot housing), and the nozzle block whose top slopes down toward
    the nozzle."""
    n = s.get("exponent", 2.5)
    u = H / 0.257            # head proportions are drawn for the 257 mm bottle (facts §2) and scale with H
    rn, rcl = 0.0135 * u, 0.017 * u
    L = Loft()
    sh = _profiled_body(L, s, n) if "profile_m" in s else _waisted_body(L, s, H, n)
    z_cl0 = sh.z_nk + 0.006 * u
    z_cl1 = z_cl0 + 0.016 * u
    for phi in np.linspace(0, np.pi / 2, 6)[1:]:
        c = math.cos(phi)
        L.ellipse(sh.z_sh + (sh.z_nk - sh.z_sh) * math.sin(phi), rn + (sh.a_sh - rn) * c, rn + (sh.b_sh - rn) * c,
                  2.0 + (n - 2.0) * c, cx=sh.cx_sh * c)
    L.ellipse(z_cl0, rn)
    L.ellipse(z_cl0, rcl - 0.001, part="head")
    L.ellipse(z_cl0 + 0.001, rcl, part="head")
    L.ellipse(z_cl1, rcl, part="head")
    _Head(H, u, z_cl1, sh.x_tip).add_to(L)
    return L
