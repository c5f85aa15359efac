"""The angled-neck recipe: a toilet-cleaner bottle whose neck bends forward over its body. Lengths in
metres, heights ``z`` from the bottom, x toward the neck's tilt; the neck and cap rings are perpendicular to
the neck's axis."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.errors import InputError
from rig.model.objects.loft import Loft, fillet, rot_y, superellipse
from rig.model.objects.shape_table import Profile, profile_heights, shape_profile, shape_value


@dataclass(frozen=True)
class _AngledNeck:
    """The bottle's dimensions: body half-width ``bw`` and half-depth ``bd`` (or the measured front view
    ``prof`` with its knots ``z_knots``), exponent ``n``, neck ``angle`` (rad) and radius ``rn``, cap radius
    ``rc``, nozzle radius ``rz``, the bend's radius and the neck, cap and nozzle lengths."""

    s: dict
    bw: float
    bd: float
    n: float
    angle: float
    rn: float
    rc: float
    rz: float
    bend_r: float
    l_neck: float
    l_cap: float
    l_noz: float
    prof: Profile | None
    z_knots: np.ndarray | None

    def ring(self, z: float) -> tuple[float, float, float]:
        """Half-width, half-depth and centre of the body at height z."""
        if self.prof is None:
            return self.bw, self.bd, 0.0
        back, front = (float(v) for v in self.prof(z))
        return (front - back) / 2, self.bd, (front + back) / 2

    def _body(self, L: Loft, z_sh: float, z_nk: float) -> float:
        """The body up to the shoulder ``z_sh`` and the shoulder rising to the neck at ``z_nk``; returns the
        neck's x."""
        n, rn = self.n, self.rn
        a_sh, b_sh, cx_sh = self.ring(z_sh)
        x_neck = cx_sh - a_sh + rn + self.s.get("neck_back_m", 0.010)
        for dz, inset in fillet(0.005, 3, bottom=True):
            a, b, cx = self.ring(dz)
            L.ellipse(dz, a - inset, b - inset, n, cx=cx)
        if self.z_knots is not None:
            for z in profile_heights(self.z_knots, 0.005):
                if z < z_sh - 0.003:
                    a, b, cx = self.ring(z)
                    L.ellipse(z, a, b, n, cx=cx)
        L.ellipse(z_sh, a_sh * 0.98, b_sh * 0.98, n, cx=cx_sh)
        for phi in np.linspace(0, np.pi / 2, 7)[1:]:
            c = math.cos(phi)
            L.ellipse(z_sh + (z_nk - z_sh) * math.sin(phi), rn + (0.98 * a_sh - rn) * c,
                      rn + (0.98 * b_sh - rn) * c, 2.0 + (n - 2.0) * c, cx=cx_sh * c + x_neck * (1 - c))
        return x_neck

    def _neck_and_cap(self, L: Loft, o0: np.ndarray) -> None:
        """The bend from the neck's base ``o0`` (x, y, z), the straight neck, the cap and its nozzle."""
        angle, bend_r, rc, rz = self.angle, self.bend_r, self.rc, self.rz
        circle = superellipse(self.rn, self.rn)
        for th in np.linspace(0, angle, 7)[1:]:
            o = o0 + bend_r * np.array([1 - math.cos(th), 0.0, math.sin(th)])
            L.add(0.0, circle, origin=o, R=rot_y(th))
        R = rot_y(angle)
        axis = R[:, 2]
        ob = o0 + bend_r * np.array([1 - math.cos(angle), 0.0, math.sin(angle)])
        oc = ob + axis * self.l_neck
        L.add(0.0, circle, origin=oc, R=R)
        L.add(0.0, superellipse(rc - 0.001, rc - 0.001), origin=oc, R=R, part="cap")
        L.add(0.0, superellipse(rc, rc), origin=oc + axis * 0.001, R=R, part="cap")
        for dz, inset in fillet(0.0015, 2, bottom=False):
            L.add(0.0, superellipse(rc - inset, rc - inset), origin=oc + axis * (self.l_cap + dz), R=R, part="cap")
        on = oc + axis * self.l_cap
        L.add(0.0, superellipse(rz, rz), origin=on, R=R, part="cap")
        for dz, inset in fillet(0.002, 2, bottom=False):
            L.add(0.0, superellipse(rz - inset, rz - inset), origin=on + axis * (self.l_noz + dz), R=R, part="cap")

    def build(self, z_top_body: float) -> Loft:
        """The bottle with its body's top (the shoulder) at ``z_top_body``."""
        z_sh = z_top_body
        z_nk = z_sh + self.s.get("shoulder_m", 0.038)
        L = Loft()
        x_neck = self._body(L, z_sh, z_nk)
        self._neck_and_cap(L, np.array([x_neck, 0.0, z_nk]))
        return L


def recipe_angled_neck(H: float, s: dict) -> Loft:
    """A toilet-cleaner bottle: an oval body (constant, or the front view measured on its photo: ``profile_m``
    = [z, x_back, x_front]) whose shoulder rises to the back and bends into a neck angled forward over the
    body, ending in a cap with a short nozzle (all rings perpendicular to the neck)."""
    bw, bd = shape_value(s, "body_width_m") / 2, shape_value(s, "depth_m") / 2
    n = s.get("exponent", 2.4)
    angle = math.radians(shape_value(s, "neck_angle_deg"))
    rn, rc, rz = shape_value(s, "neck_diameter_m") / 2, shape_value(s, "cap_diameter_m") / 2, 0.0055
    bend_r = s.get("bend_radius_m", 0.032)
    l_neck, l_cap, l_noz = s.get("neck_length_m", 0.018), s.get("cap_length_m", 0.022), 0.008
    prof, z_knots = None, None
    if "profile_m" in s:
        # the front view measured on the product photo: [z, x_back, x_front] about the body's centre line
        z_knots, prof = shape_profile(s, "profile_m", 2)
        widest = max(float(prof(z)[1] - prof(z)[0]) for z in z_knots)
        if abs(widest - 2 * bw) > 1e-4:
            raise InputError(f"shape.body_width_m = {2 * bw}: the profile's widest knot is {widest:.4f} m")
    bottle = _AngledNeck(s, bw, bd, n, angle, rn, rc, rz, bend_r, l_neck, l_cap, l_noz, prof, z_knots)
    guess = 0.62 * H
    L = bottle.build(guess)
    zmax = max(r[:, 2].max() for r in L.rings)
    return bottle.build(guess + (H - zmax))
