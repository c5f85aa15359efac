"""Mesh files and preparing a mesh for the object set: reading, repair, the object frame, PLY bytes.

Everything a mesh goes through between a file (or a shape recipe) and an object folder, before its collision
hulls (:mod:`rig.model.objects.hulls`):

- :func:`read_mesh_file` reads ``.ply``, ``.obj`` or ``.stl`` and refuses what is not a mesh
  (:class:`rig.errors.InputError` naming the file and the reason);
- :func:`repair_mesh` merges duplicate vertices, drops degenerate and duplicate faces, fills small holes,
  makes the winding consistent with outward normals, and refuses what is still not a closed solid;
- :func:`to_object_frame` puts a mesh into the object frame (origin at the bottom centre of
  the upright bounding box, z up along the height, x along the longest horizontal extent);
- :func:`ply_bytes` and :func:`read_ply` write and read the binary PLY of a visual mesh (``visual.ply``).

Units: metres throughout, except where a name says ``_mm``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import cast

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from rig.errors import InputError

MESH_SUFFIXES = (".ply", ".obj", ".stl")
# Holes whose boundary is shorter than this fraction of the bounding-box diagonal are filled (fans).
SMALL_HOLE_FRACTION = 0.25


# --------------------------------------------------------------------------------------------- reading


def read_mesh_file(path: str | Path) -> trimesh.Trimesh:
    """Read a triangle mesh from ``.ply``, ``.obj`` or ``.stl`` without any processing.

    Raises InputError for a missing, empty or unreadable file, an unknown format, no triangles, or
    non-finite vertex coordinates.
    """
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"{p}: unknown mesh format {suffix or '(no suffix)'!r} "
                         f"(use one of {', '.join(MESH_SUFFIXES)})")
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    if p.stat().st_size == 0:
        raise InputError(f"{p}: empty file")
    try:
        loaded = trimesh.load(p, file_type=suffix[1:], force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds on garbage input
        raise InputError(f"{p}: not a readable {suffix[1:]} mesh ({type(e).__name__}: {e})") from None
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0 or len(loaded.vertices) < 3:
        raise InputError(f"{p}: no triangles in the file")
    vertices = np.asarray(loaded.vertices, dtype=float)
    faces = np.asarray(loaded.faces, dtype=np.int64)
    if not np.all(np.isfinite(vertices)):
        bad = int(np.sum(~np.all(np.isfinite(vertices), axis=1)))
        raise InputError(f"{p}: {bad} vertices with NaN or infinite coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError(f"{p}: face indices outside the vertex list")
    return trimesh.Trimesh(vertices, faces, process=False)


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, face_rgb: np.ndarray | None = None) -> bytes:
    """A binary PLY: float32 vertices in the given order, the faces, optional per-face colours (uint8 RGB)."""
    mesh = trimesh.Trimesh(np.asarray(vertices, np.float32).astype(float), np.asarray(faces, np.int64),
                           process=False)
    if face_rgb is not None:
        rgba = np.concatenate([np.asarray(face_rgb, np.uint8),
                               np.full((len(faces), 1), 255, np.uint8)], axis=1)
        mesh.visual = trimesh.visual.ColorVisuals(mesh, face_colors=rgba)
    return trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=False)


def read_ply(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """Vertices (V, 3) float64, faces (F, 3) int32, and per-face RGB (F, 3) uint8 or None, in file order."""
    mesh = cast(trimesh.Trimesh, trimesh.load(Path(path), file_type="ply", force="mesh", process=False))  # one mesh
    rgb = None
    visual = mesh.visual
    if isinstance(visual, trimesh.visual.ColorVisuals) and visual.kind == "face":
        rgb = np.asarray(visual.face_colors)[:, :3].astype(np.uint8)
    return np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32), rgb


# --------------------------------------------------------------------------------------------- repair


@dataclass(frozen=True)
class RepairReport:
    """What :func:`repair_mesh` changed."""

    merged_vertices: int
    dropped_faces: int
    filled_holes: int
    flipped: bool


def _boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Directed edges (u, v) that no other face uses in either direction (the rims of holes)."""
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    key = np.sort(e, axis=1)
    _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return e[counts[inverse.ravel()] == 1]


def _fill_small_holes(mesh: trimesh.Trimesh, max_perimeter_m: float) -> tuple[trimesh.Trimesh, int, float]:
    """Close every hole whose rim is shorter than ``max_perimeter_m`` with a fan to the rim's centroid.

    Returns the mesh, the number of holes filled and the perimeter of the largest hole left open.
    """
    faces = np.asarray(mesh.faces, np.int64)
    rim = _boundary_edges(faces)
    if len(rim) == 0:
        return mesh, 0, 0.0
    # group rim edges into loops (connected components over their vertices)
    verts = np.unique(rim)
    parent = {int(v): int(v) for v in verts}

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for u, v in rim:
        ru, rv = find(int(u)), find(int(v))
        if ru != rv:
            parent[ru] = rv
    roots = np.array([find(int(u)) for u in rim[:, 0]])
    V = np.asarray(mesh.vertices, float)
    new_v: list[np.ndarray] = []
    new_f: list[tuple[int, int, int]] = []
    filled, largest_open = 0, 0.0
    for r in np.unique(roots):
        loop = rim[roots == r]
        perimeter = float(np.linalg.norm(V[loop[:, 1]] - V[loop[:, 0]], axis=1).sum())
        if perimeter > max_perimeter_m or len(loop) < 3:
            largest_open = max(largest_open, perimeter)
            continue
        c_index = len(V) + len(new_v)
        new_v.append(V[np.unique(loop)].mean(axis=0))
        # the fill face runs each rim edge backwards, so the winding matches its neighbour
        new_f.extend([(int(v), int(u), c_index) for u, v in loop])
        filled += 1
    if filled:
        mesh = trimesh.Trimesh(np.vstack([V, np.array(new_v)]), np.vstack([faces, np.array(new_f)]),
                               process=False)
    return mesh, filled, largest_open


def repair_mesh(mesh: trimesh.Trimesh, label: str = "mesh") -> tuple[trimesh.Trimesh, RepairReport]:
    """Repair what can be repaired and refuse what is not a closed solid.

    Merges coincident vertices, drops degenerate and duplicate faces, fills holes whose rim is shorter than
    ``SMALL_HOLE_FRACTION`` of the bounding-box diagonal, makes the winding consistent and the normals point
    outward. Raises InputError (naming ``label``) when the result is not watertight or encloses no volume.
    """
    m = trimesh.Trimesh(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64), process=False)
    n_v0, n_f0 = len(m.vertices), len(m.faces)
    m.merge_vertices()
    m.update_faces(m.nondegenerate_faces(height=1e-12))
    m.update_faces(m.unique_faces())
    m.remove_unreferenced_vertices()
    if len(m.faces) == 0:
        raise InputError(f"{label}: all faces are degenerate")
    dropped = n_f0 - len(m.faces)
    diag = float(np.linalg.norm(m.bounds[1] - m.bounds[0]))
    m, filled, largest_open = _fill_small_holes(m, SMALL_HOLE_FRACTION * diag)
    if not m.is_watertight:
        n_open = len(_boundary_edges(np.asarray(m.faces)))
        what = f"{n_open} open edges" if n_open else "edges shared by more than two faces"
        raise InputError(f"{label}: not a closed surface after repair ({what}"
                         + (f"; a hole with a rim of {largest_open * 1000:.1f} mm is too large to fill"
                            if largest_open else "") + ")")
    trimesh.repair.fix_winding(m)
    flipped = False
    if m.volume < 0:
        m.invert()
        flipped = True
    if not m.is_winding_consistent:
        raise InputError(f"{label}: the faces cannot be oriented consistently (non-manifold or one-sided)")
    extents = m.bounds[1] - m.bounds[0]
    if m.volume <= 1e-6 * float(np.prod(np.maximum(extents, 1e-12))) or m.volume <= 1e-12:
        raise InputError(f"{label}: the surface encloses no volume ({m.volume:.3g} m^3)")
    report = RepairReport(merged_vertices=n_v0 - len(m.vertices), dropped_faces=dropped, filled_holes=filled,
                          flipped=flipped)
    return m, report


# --------------------------------------------------------------------------------------------- frame


def _footprint_major_axis(xy: np.ndarray) -> float | None:
    """Angle (rad) of the major principal axis of the footprint's convex hull (a filled polygon), or None
    when the footprint is round (principal moments within 2 %): the direction of the object's length."""
    hull = xy[ConvexHull(xy).vertices]           # counter-clockwise
    x, y = hull[:, 0], hull[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    area = cross.sum() / 2.0
    cx = ((x + xn) * cross).sum() / (6.0 * area)
    cy = ((y + yn) * cross).sum() / (6.0 * area)
    sxx = ((x * x + x * xn + xn * xn) * cross).sum() / 12.0 - area * cx * cx   # integral of x^2 about centroid
    syy = ((y * y + y * yn + yn * yn) * cross).sum() / 12.0 - area * cy * cy
    sxy = ((x * yn + 2 * x * y + 2 * xn * yn + xn * y) * cross).sum() / 24.0 - area * cx * cy
    l1, l2 = np.linalg.eigvalsh(np.array([[sxx, sxy], [sxy, syy]]))[::-1]
    if (l1 - l2) <= 0.02 * (l1 + l2):
        return None
    return 0.5 * math.atan2(2.0 * sxy, sxx - syy)


def to_object_frame(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertices in the object frame and ``obj_T_file`` (4x4) that maps the file's frame into it.

    The file's +z is taken as up. The yaw turns the major principal axis of the footprint (the convex hull of
    the mesh seen from above) onto x; an axis within 0.5 deg of the file's own axes snaps to them, and a round
    footprint keeps the file's yaw; then x is turned onto the longer side of the bounding box if it is not.
    The origin goes to the centre of the bottom face of the resulting bounding box.
    """
    V = np.asarray(vertices, float)
    try:
        theta = _footprint_major_axis(V[:, :2])
    except Exception:  # degenerate footprint (a flat sheet seen edge-on): keep the file's yaw
        theta = None
    yaw = 0.0
    if theta is not None:
        yaw = -theta
        quarter = math.pi / 2
        snapped = round(yaw / quarter) * quarter
        if abs(yaw - snapped) < math.radians(0.5):
            yaw = snapped
    c, s = math.cos(yaw), math.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R[np.abs(R) < 1e-15] = 0.0
    W = V @ R.T
    ext = W.max(axis=0) - W.min(axis=0)
    if ext[1] > ext[0] * (1.0 + 1e-6):
        R90 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # -90 deg about z: y -> x
        R = R90 @ R
        W = V @ R.T
    lo, hi = W.min(axis=0), W.max(axis=0)
    t = -np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return W + t, T

