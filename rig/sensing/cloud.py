"""The Supermarket-6DoF point-cloud preprocessing, for any cloud (simulated or a real dataset ``.pcd``).

The steps follow the paper and the dataset repository's processing script (facts §2), in ``base_link``, metres:

1. drop non-finite points;
2. crop to the workspace box ``cfg.crop_x_m`` x ``cfg.crop_y_m`` x ``cfg.crop_z_m``;
3. RANSAC plane (inlier distance ``cfg.ransac_distance_m``, 7.5 mm) = the table, its inliers removed;
4. statistical outlier removal: mean distance to the ``cfg.sor_neighbours`` (20) nearest points, points above
   ``mean + cfg.sor_std_ratio (1.5) * std`` of that statistic removed;
5. normals: smallest-eigenvalue direction of the covariance of the at most ``cfg.normal_max_neighbours`` (30)
   nearest points within ``cfg.normal_radius_m`` (0.1 m), oriented to point away from a point
   ``cfg.normal_origin_below_m`` (5 cm) below the centre of the object's axis-aligned bounding box. As in the
   dataset repository, neighbourhoods are taken in the cropped cloud (table included) unless
   ``cfg.normals_from == "object"``;
6. random downsampling to ``cfg.downsample_points`` (1024), only if there are more.

Neighbour searches include the query point itself (as Open3D's, which the dataset used). Everything is
vectorised numpy + exact k-d tree queries (:mod:`rig.sensing.neighbours`). An empty result (nothing above
the table) is returned as an empty :class:`ProcessedCloud`; the caller decides what that means.

PCD files (a real dataset cloud, the export's) are read and written by :mod:`rig.io.pcd`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rig.config import CloudConfig
from rig.errors import AttemptError, InputError
from rig.sensing.neighbours import NeighbourTree


@dataclass(frozen=True)
class ProcessedCloud:
    """The preprocessed object cloud.

    ``points`` (N, 3) float64 m; ``normals`` (N, 3) float64 unit; ``colors`` (N, 3) uint8 or None; ``indices``
    (N,) int64 rows of the input that were kept; ``plane`` (a, b, c, d) of the table ``a x + b y + c z + d = 0``
    with a unit normal pointing to the side the object is on (None if not found); ``stats`` counts per step;
    ``cropped`` (M,) int64 rows of the input inside the workspace box (the first step's output, ascending).
    """

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray | None
    indices: np.ndarray
    plane: tuple[float, float, float, float] | None = None
    stats: dict[str, Any] = field(default_factory=dict)
    cropped: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def empty(self) -> bool:
        return self.points.shape[0] == 0


def as_points(points: Any) -> np.ndarray:
    """An (N, 3) or organised (H, W, 3) cloud as an (N, 3) float64 array; InputError for another shape."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 3 and p.shape[-1] == 3:      # organised (H, W, 3)
        p = p.reshape(-1, 3)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InputError(f"points of shape {p.shape}: expected (N, 3)")
    return p


def crop_mask(points: np.ndarray, cfg: CloudConfig) -> np.ndarray:
    """Inside the workspace box (bounds inclusive; a NaN coordinate is outside)."""
    return box_mask(points, (cfg.crop_x_m[0], cfg.crop_y_m[0], cfg.crop_z_m[0]),
                    (cfg.crop_x_m[1], cfg.crop_y_m[1], cfg.crop_z_m[1]))


def box_mask(points: np.ndarray, lo: Any, hi: Any) -> np.ndarray:
    """(N,) bool: ``lo <= p <= hi`` in every coordinate (one column at a time: a few times faster than a
    row-wise ``np.all`` on an (N, 3) array)."""
    m = np.ones(points.shape[0], dtype=bool)
    for k in range(3):
        m &= (points[:, k] >= lo[k]) & (points[:, k] <= hi[k])
    return m


class CloudError(AttemptError):
    """A degenerate cloud: its plane or normals cannot be computed (the reason); the attempt cannot be run."""


def _eigh(m: np.ndarray, what: str) -> np.ndarray:
    """The eigenvectors of the symmetric matrices ``m`` (ascending eigenvalues); CloudError naming ``what``
    when the decomposition does not converge (a degenerate cloud)."""
    try:
        return np.linalg.eigh(m)[1]
    except np.linalg.LinAlgError as e:
        raise CloudError(f"degenerate cloud: the {what} cannot be computed ({e})") from None


def fit_plane_lsq(points: np.ndarray) -> np.ndarray:
    """Least-squares plane (a, b, c, d), unit normal, through (N >= 3) points."""
    c = points.mean(axis=0)
    q = points - c
    vecs = _eigh(q.T @ q, "table plane")
    n = vecs[:, 0]
    return np.array([n[0], n[1], n[2], -float(n @ c)])


def ransac_plane(points: np.ndarray, distance_m: float, iterations: int, rng: np.random.Generator,
                 max_score_points: int = 3000, refits: int = 2) -> tuple[np.ndarray | None, np.ndarray]:
    """The dominant plane: (plane (a, b, c, d) or None, inlier mask).

    All ``iterations`` hypotheses (3 random points each) are scored at once on a random sample (with
    replacement) of ``max_score_points`` points. The best one's inliers in the full cloud are then refitted by
    least squares ``refits`` times (inliers recomputed with each refitted plane), which removes the tilt a
    3-point hypothesis has under depth noise.
    """
    n = points.shape[0]
    if n < 3:
        return None, np.zeros(n, dtype=bool)
    tri = points[rng.integers(0, n, size=(iterations, 3))]
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    norm = np.linalg.norm(normals, axis=1)
    ok = norm > 1e-12
    if not ok.any():
        return None, np.zeros(n, dtype=bool)
    normals = normals[ok] / norm[ok, None]
    d = -np.einsum("ij,ij->i", normals, tri[ok, 0])
    sub = points if n <= max_score_points else points[rng.integers(0, n, max_score_points)]
    scores = np.count_nonzero(np.abs(sub @ normals.T + d) <= distance_m, axis=0)
    best = int(np.argmax(scores))
    plane = np.array([*normals[best], d[best]])
    inliers = np.abs(points @ plane[:3] + plane[3]) <= distance_m
    for _ in range(refits):
        if inliers.sum() < 3:
            break
        plane = fit_plane_lsq(np.compress(inliers, points, axis=0))
        inliers = np.abs(points @ plane[:3] + plane[3]) <= distance_m
    return plane, inliers


def statistical_outliers(points: np.ndarray, k: int, std_ratio: float) -> np.ndarray:
    """Keep-mask of statistical outlier removal: mean distance to the k nearest points (self included)."""
    n = points.shape[0]
    if n < 3:
        return np.ones(n, dtype=bool)
    k = min(int(k), n)
    dist, _ = NeighbourTree(points).query(points, k)
    mean_d = dist.mean(axis=1)
    thr = mean_d.mean() + std_ratio * mean_d.std()
    return mean_d <= thr


def estimate_normals(query: np.ndarray, support: np.ndarray, radius_m: float, max_neighbours: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Unoriented unit normals at ``query`` from the at most ``max_neighbours`` points of ``support`` within
    ``radius_m``: the eigenvector of the smallest eigenvalue of the neighbourhood covariance.

    Returns (normals (N, 3), ok (N,) bool); ``ok`` is false where fewer than 3 neighbours were found (the normal
    is then zero).
    """
    n = query.shape[0]
    if n == 0:
        return np.zeros((0, 3)), np.zeros(0, dtype=bool)
    k = min(int(max_neighbours), support.shape[0])
    dist, idx = NeighbourTree(support).query(query, k, radius_m)
    valid = np.isfinite(dist)
    cnt = valid.sum(axis=1)
    safe = np.where(valid, idx, 0)
    nb = np.take(support, safe, axis=0)                   # (N, k, 3)
    w = valid[..., None].astype(np.float64)
    mean = (nb * w).sum(axis=1) / np.maximum(cnt, 1)[:, None]
    dev = (nb - mean[:, None, :]) * w
    cov = np.einsum("nki,nkj->nij", dev, dev)
    vecs = _eigh(cov, "normals")
    normals = vecs[:, :, 0]
    ok = cnt >= 3
    normals[~ok] = 0.0
    return normals, ok


def orient_away_from(points: np.ndarray, normals: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Flip normals so that ``n . (p - origin) >= 0``; zero normals become ``(p - origin)`` normalised."""
    out = normals.copy()
    rel = points - origin
    flip = np.einsum("ij,ij->i", out, rel) < 0
    out[flip] *= -1.0
    zero = np.linalg.norm(out, axis=1) < 0.5
    if zero.any():
        r = rel[zero]
        out[zero] = r / np.maximum(np.linalg.norm(r, axis=1, keepdims=True), 1e-12)
    return out


def _plane_tuple(plane: np.ndarray) -> tuple[float, float, float, float]:
    """A plane (a, b, c, d) as four floats."""
    a, b, c, d = (float(v) for v in plane)
    return a, b, c, d


def _empty(colors: np.ndarray | None, plane: np.ndarray | None, stats: dict[str, Any],
           cropped: np.ndarray) -> ProcessedCloud:
    return ProcessedCloud(points=np.zeros((0, 3)), normals=np.zeros((0, 3)),
                          colors=None if colors is None else np.zeros((0, 3), np.uint8),
                          indices=np.zeros(0, np.int64),
                          plane=None if plane is None else _plane_tuple(plane), stats=stats,
                          cropped=cropped.astype(np.int64))


def preprocess(points: Any, colors: Any = None, cfg: CloudConfig | None = None,
               rng: np.random.Generator | None = None) -> ProcessedCloud:
    """The paper's preprocessing (module docstring) of an (N, 3) or organised (H, W, 3) cloud in metres.

    ``colors``: (N, 3) uint8 per point or None. ``rng`` draws RANSAC hypotheses and the downsampling
    (default: a generator seeded 0, so the same input gives the same output).
    """
    cfg = CloudConfig() if cfg is None else cfg
    rng = np.random.default_rng(0) if rng is None else rng
    pts = as_points(points)
    cols = None
    if colors is not None:
        cols = np.asarray(colors)
        cols = cols.reshape(-1, 3) if cols.ndim == 3 else cols
        if cols.shape != pts.shape:
            raise InputError(f"colors of shape {cols.shape}: expected {pts.shape} like the points")
        cols = cols.astype(np.uint8, copy=False)
    stats: dict[str, Any] = {"input": int(pts.shape[0])}

    finite = np.isfinite(pts)
    # (counted per row only when some value is not finite: a back-projection never has one)
    stats["finite"] = int(pts.shape[0]) if finite.all() else int(finite.all(axis=1).sum())
    idx = np.flatnonzero(crop_mask(pts, cfg))      # a non-finite coordinate is outside the box
    stats["cropped"] = int(idx.size)
    cropped_idx = idx
    # rows are gathered with np.take / np.compress: the same arrays as pts[idx] / pts[mask], 3-5x faster for
    # (N, 3) arrays in NumPy 2
    plane, inl = ransac_plane(np.take(pts, idx, axis=0), cfg.ransac_distance_m, cfg.ransac_iterations, rng)
    if plane is None:
        stats.update(plane_inliers=0, above_plane=0, sor_kept=0, output=0)
        return _empty(cols, None, stats, cropped_idx)
    idx = idx[~inl]
    stats["plane_inliers"] = int(inl.sum())
    stats["above_plane"] = int(idx.size)
    # Plane normal towards the object side (the side most remaining points are on).
    above = np.take(pts, idx, axis=0)
    if idx.size and np.median(above @ plane[:3] + plane[3]) < 0:
        plane = -plane
    if idx.size == 0:
        stats.update(sor_kept=0, output=0)
        return _empty(cols, plane, stats, cropped_idx)
    keep = statistical_outliers(above, cfg.sor_neighbours, cfg.sor_std_ratio)
    idx = idx[keep]
    stats["sor_kept"] = int(idx.size)
    obj = np.take(pts, idx, axis=0)
    lo, hi = obj.min(axis=0), obj.max(axis=0)
    origin = (lo + hi) / 2.0 - np.array([0.0, 0.0, cfg.normal_origin_below_m])
    stats["normals_origin_m"] = [float(v) for v in origin]
    if cfg.normals_from == "cropped":
        # Only cropped points within the normal radius of the object's box can be neighbours.
        near = np.take(pts, cropped_idx, axis=0)
        support = np.compress(box_mask(near, lo - cfg.normal_radius_m, hi + cfg.normal_radius_m), near, axis=0)
    else:
        support = obj
    # Downsampling before the normals gives the same result as after (a normal depends only on the support
    # cloud around its point) at a fraction of the cost.
    if idx.size > cfg.downsample_points:
        pick = np.sort(rng.choice(idx.size, cfg.downsample_points, replace=False))
        idx, obj = idx[pick], obj[pick]
    normals, _ = estimate_normals(obj, support, cfg.normal_radius_m, cfg.normal_max_neighbours)
    normals = orient_away_from(obj, normals, origin)
    stats["output"] = int(idx.size)
    return ProcessedCloud(points=obj, normals=normals, colors=None if cols is None else cols[idx],
                          indices=idx.astype(np.int64), plane=_plane_tuple(plane), stats=stats,
                          cropped=cropped_idx.astype(np.int64))
