"""The cloud the candidate search runs on: voxels with their normals, normals estimated where the caller has
none, and the virtual points on the hidden sides of an object standing on the table. Metres, ``base_link``."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_closing, binary_erosion, binary_fill_holes, gaussian_filter, maximum_filter
from scipy.spatial import cKDTree

from rig.sensing.cloud import estimate_normals

_MAX_NORMAL_NEIGHBOURS = 64          # neighbour cap when normals are estimated here


def voxelise(points: np.ndarray, normals: np.ndarray | None, voxel_m: float
             ) -> tuple[np.ndarray, np.ndarray | None, float]:
    """One point per occupied ``voxel_m`` cube (the mean of its points) and the mean of their normals.

    Returns (voxel points (V, 3), unit normals (V, 3) or None, ``rho`` = the largest distance from an input
    point to its voxel's point, metres). Voxels are ordered by their integer cell coordinates.
    """
    cell = np.floor(points / voxel_m).astype(np.int64)
    cell -= cell.min(axis=0)
    dims = cell.max(axis=0) + 1
    key = (cell[:, 0] * dims[1] + cell[:, 1]) * dims[2] + cell[:, 2]
    _, inv, cnt = np.unique(key, return_inverse=True, return_counts=True)
    V = cnt.size
    vox = np.zeros((V, 3))
    np.add.at(vox, inv, points)
    vox /= cnt[:, None]
    rho = float(np.sqrt(((points - vox[inv]) ** 2).sum(axis=1).max()))
    vn = None
    if normals is not None:
        vn = np.zeros((V, 3))
        np.add.at(vn, inv, normals)
        ln = np.linalg.norm(vn, axis=1)
        bad = ln < 1e-9
        if bad.any():                          # normals cancelled out: keep one of them
            first = np.full(V, -1)
            first[inv[::-1]] = np.arange(points.shape[0])[::-1]
            vn[bad] = normals[first[bad]]
            ln[bad] = np.linalg.norm(vn[bad], axis=1)
        vn /= np.maximum(ln, 1e-12)[:, None]
    return vox, vn, rho


def voxel_normals(vox: np.ndarray, radius_m: float, camera: np.ndarray | None) -> np.ndarray:
    n, ok = estimate_normals(vox, vox, radius_m, _MAX_NORMAL_NEIGHBOURS)
    view = (camera - vox) if camera is not None else (vox - vox.mean(axis=0))
    flip = np.einsum("ij,ij->i", n, view) < 0
    n[flip] *= -1.0
    if not ok.all():                            # too few neighbours: point toward the viewpoint / outward
        v = view[~ok]
        n[~ok] = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)
    return n


def support_walls(vox: np.ndarray, table_z: float, cell_m: float, keep_out_m: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Virtual points on the hidden sides of an object resting on the table (single-view completion).

    Prior: what stands on the table fills the space under its top view down to the table. The cloud's
    footprint on an ``cell_m`` grid (holes closed) is extruded down to ``table_z``: on every footprint
    boundary cell a column of points every ``cell_m``, from the table up to one cell below that cell's highest
    point, at the cell's outermost point, with the outward horizontal normal of the footprint. Points within
    ``keep_out_m`` of an observed point are dropped (those sides were seen). Returns (points, normals).
    """
    lo = vox[:, :2].min(axis=0) - 2 * cell_m
    ij = np.floor((vox[:, :2] - lo) / cell_m).astype(np.int64)
    shape = tuple(ij.max(axis=0) + 3)
    flat = ij[:, 0] * shape[1] + ij[:, 1]
    occ = np.zeros(shape, dtype=bool)
    occ.reshape(-1)[flat] = True
    filled = binary_fill_holes(binary_closing(occ, iterations=1, border_value=0)) | occ
    boundary = filled & ~binary_erosion(filled, border_value=0)
    if not boundary.any():
        return np.zeros((0, 3)), np.zeros((0, 3))
    g0, g1 = np.gradient(gaussian_filter(filled.astype(np.float64), 1.0))
    bi, bj = np.nonzero(boundary)
    n_xy = -np.stack([g0[bi, bj], g1[bi, bj]], axis=1)
    ln = np.linalg.norm(n_xy, axis=1)
    ok = ln > 1e-9
    bi, bj, n_xy = bi[ok], bj[ok], n_xy[ok] / ln[ok, None]
    # per boundary cell: its outermost observed point along the normal and its highest z
    ncell = shape[0] * shape[1]
    top = np.full(ncell, -np.inf)
    np.maximum.at(top, flat, vox[:, 2])
    bflat = bi * shape[1] + bj
    pos_of = np.full(ncell, -1)
    pos_of[bflat] = np.arange(bflat.size)
    k = pos_of[flat]
    mine = np.flatnonzero(k >= 0)
    xy = (np.stack([bi, bj], axis=1) + 0.5) * cell_m + lo        # empty filled cells: their centre
    z_top = top[bflat]
    if mine.size:
        along = (vox[mine, :2] * n_xy[k[mine]]).sum(axis=1)
        best = np.full(bflat.size, -np.inf)
        np.maximum.at(best, k[mine], along)
        win = mine[along >= best[k[mine]]]
        xy[k[win]] = vox[win, :2]
    # columns where the cell (or its neighbourhood) has a height
    nb_top = maximum_filter(np.where(occ, top.reshape(shape), -np.inf), size=3)
    z_top = np.where(np.isfinite(z_top), z_top, nb_top[bi, bj])
    has = np.isfinite(z_top) & (z_top - cell_m > table_z)
    xy, n_xy, z_top = xy[has], n_xy[has], z_top[has]
    if xy.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    counts = np.floor((z_top - cell_m - table_z) / cell_m).astype(np.int64) + 1
    rep = np.repeat(np.arange(xy.shape[0]), counts)
    level = np.arange(rep.size) - np.repeat(np.cumsum(counts) - counts, counts)
    pts = np.column_stack([xy[rep], table_z + cell_m / 2 + level * cell_m])
    nrm = np.column_stack([n_xy[rep], np.zeros(rep.size)])
    d, _ = cKDTree(vox).query(pts, k=1, distance_upper_bound=keep_out_m)
    far = ~np.isfinite(d)
    return pts[far], nrm[far]


# ------------------------------------------------------------------------------------------------ search
