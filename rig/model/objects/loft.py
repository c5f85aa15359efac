"""Lofts: watertight meshes from a stack of closed cross-sections, and the outlines the recipes draw.

A shape is a loft: a stack of closed cross-sections ("rings", RING_POINTS points each, counter-clockwise
seen from above their plane) joined by quads and closed by two flat fans, so every mesh is watertight by
construction. Each cross-section is a closed polygon resampled uniformly by arc length from its +x point on
the symmetry line y = 0, so neighbouring rings of similar shape correspond point to point. Every product
here is mirror-symmetric about the x-z plane; that is what lets a union of parts be drawn as one outline
(the half-width h(x) of the union, :func:`union_outline`). A handle loop (:class:`HandleLoft`) cuts two
rectangular patches out of a loft's wall and joins their rims by a swept tube: still watertight, with one
through-hole.

Lengths in metres, angles in radians; outlines are (k, 2) arrays of (x, y) in the ring's plane.
"""

from __future__ import annotations

import math

import numpy as np

RING_POINTS = 64
_DENSE = 1024


def superellipse(a: float, b: float, n: float = 2.0, cx: float = 0.0) -> np.ndarray:
    """|x/a|^n + |y/b|^n = 1 centred at (cx, 0): n = 2 an ellipse, larger n squarer."""
    t = np.linspace(0.0, 2.0 * np.pi, _DENSE, endpoint=False)
    c, s = np.cos(t), np.sin(t)
    e = 2.0 / n
    return np.stack([cx + a * np.sign(c) * np.abs(c) ** e, b * np.sign(s) * np.abs(s) ** e], axis=1)


def rrect_part(x0: float, x1: float, b: float, r: float):
    """A rounded rectangle [x0, x1] x [-b, b] with corner radius r, as a part ``(x0, x1, h(x))``."""
    r = float(min(r, b, (x1 - x0) / 2.0))

    def h(x):
        d = np.maximum(0.0, np.maximum(x - (x1 - r), (x0 + r) - x))
        return b - r + np.sqrt(np.maximum(r * r - d * d, 0.0))

    return (x0, x1, h)


def ellipse_part(cx: float, a: float, b: float):
    """An ellipse of half-axes a (x) and b (y) centred at (cx, 0), as a part."""
    def h(x):
        return b * np.sqrt(np.maximum(0.0, 1.0 - ((x - cx) / a) ** 2))

    return (cx - a, cx + a, h)


def union_outline(parts) -> np.ndarray:
    """Outline of the union of y-symmetric parts ``(x0, x1, h)`` whose x-ranges overlap into one interval."""
    x0 = min(p[0] for p in parts)
    x1 = max(p[1] for p in parts)
    xs = np.linspace(x0, x1, 1600)
    xs = np.unique(np.concatenate([xs] + [np.array([p[0], p[1]]) for p in parts]))
    h = np.zeros_like(xs)
    for a0, a1, f in parts:
        m = (xs >= a0 - 1e-12) & (xs <= a1 + 1e-12)
        h[m] = np.maximum(h[m], f(xs[m]))
    if np.any(h[1:-1] <= 1e-7):
        raise ValueError("shape parts do not join into one outline")
    upper = np.stack([xs[::-1], h[::-1]], axis=1)
    lower = np.stack([xs, -h], axis=1)
    return np.concatenate([[[x1, 0.0]], upper, [[x0, 0.0]], lower])


def resample(poly: np.ndarray, n: int = RING_POINTS) -> np.ndarray:
    """n points uniformly spaced by arc length along a closed polygon, from its first point, CCW."""
    p = np.asarray(poly, float)
    keep = np.ones(len(p), bool)
    keep[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) > 1e-12
    p = p[keep]
    if np.linalg.norm(p[-1] - p[0]) < 1e-12:
        p = p[:-1]
    area = 0.5 * np.sum(p[:, 0] * np.roll(p[:, 1], -1) - np.roll(p[:, 0], -1) * p[:, 1])
    if area < 0:
        p = np.concatenate([p[:1], p[1:][::-1]])
    closed = np.vstack([p, p[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    t = np.arange(n) * s[-1] / n
    return np.stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])], axis=1)


def rot_y(theta: float) -> np.ndarray:
    """Rotation about +y by theta (rad): a ring's normal tilts from +z toward +x."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


class Loft:
    """Builds a watertight mesh from a bottom-to-top sequence of cross-sections, each tagged with a part."""

    def __init__(self, n: int = RING_POINTS):
        self.n = n
        self.rings: list[np.ndarray] = []
        self.parts: list[str] = []

    def add(self, z: float, poly: np.ndarray, part: str = "body", origin=None, R=None) -> Loft:
        """Add a cross-section: ``poly`` (k, 2) in its plane, placed horizontally at height ``z`` or, with
        ``R`` (3x3) and ``origin`` (3,), in the plane spanned by R's first two columns through ``origin``."""
        q = resample(poly, self.n)
        P = np.column_stack([q, np.zeros(len(q))])
        if R is not None:
            P = P @ np.asarray(R, float).T
        o = np.array([0.0, 0.0, z]) if origin is None else np.asarray(origin, float)
        self.rings.append(P + o)
        self.parts.append(part)
        return self

    def ellipse(self, z: float, a: float, b: float | None = None, n: float = 2.0, cx: float = 0.0,
                part: str = "body") -> Loft:
        return self.add(z, superellipse(a, a if b is None else b, n, cx), part)

    def mesh(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        """Vertices (V, 3), faces (F, 3) int32 with outward normals, and each face's part name."""
        n, S = self.n, len(self.rings)
        V = np.concatenate(self.rings + [self.rings[0].mean(axis=0)[None], self.rings[-1].mean(axis=0)[None]])
        ib, it = S * n, S * n + 1
        j = np.arange(n)
        jn = (j + 1) % n
        F, P = [], []
        for i in range(S - 1):
            a, b, c, d = i * n + j, i * n + jn, (i + 1) * n + jn, (i + 1) * n + j
            F += [np.stack([a, b, c], 1), np.stack([a, c, d], 1)]
            P += [self.parts[i + 1]] * (2 * n)
        F.append(np.stack([np.full(n, ib), jn, j], 1))
        P += [self.parts[0]] * n
        top = (S - 1) * n
        F.append(np.stack([np.full(n, it), top + j, top + jn], 1))
        P += [self.parts[-1]] * n
        return V, np.concatenate(F).astype(np.int32), P


def fillet(rho: float, steps: int, bottom: bool):
    """Quarter-circle edge: ``[(dz, inset), ...]`` from the end face (inset rho) to the wall (inset 0).

    For a bottom edge dz runs 0..rho upward; for a top edge it runs -rho..0 (listed from the wall up)."""
    phis = np.linspace(0.0, np.pi / 2, steps + 1)
    pts = [(rho - rho * math.cos(p), rho - rho * math.sin(p)) for p in phis]
    if bottom:
        return pts
    return [(-dz, inset) for dz, inset in reversed(pts)]


def rounded_rect_loop(uv: np.ndarray, T: float, b: float, r: float) -> np.ndarray:
    """Points ``uv`` (k, 2) on the boundary of the rectangle [0, 1] x [-1, 1], scaled to [0, T] x [-b, b]
    and pulled onto the rectangle with its corners rounded by radius ``r`` (points on the straight parts
    stay where they are; points near a corner move onto its arc, radially from the arc's centre)."""
    p = np.column_stack([uv[:, 0] * T, uv[:, 1] * b])
    r = float(min(r, 0.5 * T, b) * 0.999)
    if r <= 0:
        return p
    q = np.column_stack([np.clip(p[:, 0], r, T - r), np.clip(p[:, 1], -b + r, b - r)])
    d = p - q
    L = np.linalg.norm(d, axis=1)
    corner = L > r * (1 + 1e-9)          # only points beyond the arc: the corner zones
    p[corner] = q[corner] + r * d[corner] / L[corner, None]
    return p


class HandleLoft:
    """A loft with a handle: a tube swept through ``tube_rings`` whose two ends are two rectangular patches
    of the loft's wall, cut out of it. Removing two discs from a closed surface and joining their rims by a
    tube gives a closed surface with one through-hole, so the mesh is watertight (genus 1) by construction.

    A patch is ``(i_u0, i_u1, k)``: the wall between body rings ``i_u0`` and ``i_u1`` (either order) and
    ring points ``-k..k`` around point 0 (the ring's +x point). Its rim, as a loop, runs along ring
    ``i_u0`` through points -k..k, along point k to ring ``i_u1``, back along ring ``i_u1``, and along point
    -k to the start: ``4k + 2m`` points for ``m`` ring intervals; both patches need the same ``k`` and ``m``.
    ``tube_rings`` are the tube's cross-sections between the two rims, each ``(4k + 2m, 3)`` with its points
    in the same order (the rim's first point is the corner at ring ``i_u0``, point -k).
    """

    def __init__(self, body: Loft, patch_a: tuple, patch_b: tuple, tube_rings: list, part: str = "body"):
        self.body, self.patch_a, self.patch_b = body, patch_a, patch_b
        self.tube_rings = [np.asarray(r, float) for r in tube_rings]
        self.part = part

    @staticmethod
    def rim(patch: tuple, n: int) -> list[int]:
        """Vertex indices (into the body loft's vertices) of a patch's rim, in loop order."""
        i0, i1, k = patch
        step = 1 if i1 > i0 else -1
        rings = list(range(i0, i1 + step, step))
        js = [j % n for j in range(-k, k + 1)]
        loop = [rings[0] * n + j for j in js]
        loop += [r * n + js[-1] for r in rings[1:]]
        loop += [rings[-1] * n + j for j in reversed(js[:-1])]
        loop += [r * n + js[0] for r in reversed(rings[1:-1])]
        return loop

    @staticmethod
    def patch_faces(patch: tuple, n: int) -> list[int]:
        """Indices, in the order :meth:`Loft.mesh` writes faces, of the body faces a patch removes."""
        i0, i1, k = patch
        out = []
        for i in range(min(i0, i1), max(i0, i1)):
            for j in range(-k, k):
                jj = j % n
                out += [2 * n * i + jj, 2 * n * i + n + jj]
        return out

    def rim_points(self, patch: tuple) -> np.ndarray:
        """The body vertices of a patch's rim, in loop order."""
        V = np.concatenate(self.body.rings)
        return V[self.rim(patch, self.body.n)]

    def mesh(self) -> tuple[np.ndarray, np.ndarray, list[str]]:
        import trimesh

        n = self.body.n
        Vb, Fb, Pb = self.body.mesh()
        rim_a, rim_b = self.rim(self.patch_a, n), self.rim(self.patch_b, n)
        if len(rim_a) != len(rim_b) or any(len(r) != len(rim_a) for r in self.tube_rings):
            raise ValueError("the handle's rims and tube rings need the same number of points")
        drop = set(self.patch_faces(self.patch_a, n)) | set(self.patch_faces(self.patch_b, n))
        keep = np.array([i for i in range(len(Fb)) if i not in drop])
        F = [Fb[keep]]
        parts = [Pb[i] for i in keep]
        rings = [np.array(rim_a)]
        vertex_blocks = [Vb]
        nv = len(Vb)
        for r in self.tube_rings:
            rings.append(np.arange(nv, nv + len(r)))
            vertex_blocks.append(r)
            nv += len(r)
        rings.append(np.array(rim_b))
        m = len(rim_a)
        p = np.arange(m)
        pn = (p + 1) % m
        tube_blocks = []
        for a, b in zip(rings[:-1], rings[1:]):
            tube_blocks += [np.stack([a[p], a[pn], b[pn]], 1), np.stack([a[p], b[pn], b[p]], 1)]
        tube = np.concatenate(tube_blocks)
        V = np.concatenate(vertex_blocks)
        for flip in (False, True):
            T = tube[:, ::-1] if flip else tube
            FF = np.concatenate(F + [T]).astype(np.int32)
            mesh = trimesh.Trimesh(V, FF, process=False)
            if mesh.is_winding_consistent:
                break
        else:
            raise ValueError("the handle's tube does not join the body consistently")
        if not mesh.is_watertight or mesh.volume <= 0:
            raise ValueError("the handled loft is not a closed solid")
        return V, FF, parts + [self.part] * len(T)
