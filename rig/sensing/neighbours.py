"""Exact k-nearest-neighbour queries for the cloud pipeline, on one thread.

The preprocessing's two neighbour searches (statistical outlier removal: 20 nearest of ~10,000 object points;
normals: 30 nearest within 0.1 m among up to ~150,000 cropped points) and the candidates' normals are k-d tree
queries. They use ``pykdtree`` (a C k-d tree built for exactly this query): on the rig's clouds it builds its
tree about twice as fast as ``scipy.spatial.cKDTree`` and answers k-nearest queries about a third sooner, with
the same answer. Distances are Euclidean, computed as ``sqrt(dx^2 + dy^2 + dz^2)`` in float64 like scipy's, so
the two libraries give bit-identical distances; neighbours come nearest first.

One thread: ``pykdtree`` parallelises a query with OpenMP, which helps a lone query and nothing else. A campaign
runs one worker per core, and a process that has started OpenMP threads can no longer fork its workers safely
(:func:`rig.workers.worker_start_method` then spawns them). Each query is therefore held to one OpenMP thread
(``threadpoolctl``, about 10 us a call), whatever ``OMP_NUM_THREADS`` says.
"""

from __future__ import annotations

import math

import numpy as np
from pykdtree.kdtree import KDTree

_openmp = None      # threadpoolctl's handle on the OpenMP runtimes loaded (pykdtree's among them)


def _one_thread():
    global _openmp
    if _openmp is None:
        from threadpoolctl import ThreadpoolController
        _openmp = ThreadpoolController().select(user_api="openmp")
    return _openmp.limit(limits=1)


class NeighbourTree:
    """A k-d tree over ``points`` ((N, 3) float64, metres; kept as given, not copied if already contiguous)."""

    def __init__(self, points: np.ndarray):
        self.points = np.ascontiguousarray(points, dtype=np.float64)
        if self.points.ndim != 2 or self.points.shape[1] != 3:
            raise ValueError(f"points of shape {self.points.shape}: expected (N, 3)")
        self.n = int(self.points.shape[0])
        self._tree = KDTree(self.points) if self.n else None

    def query(self, queries: np.ndarray, k: int, radius_m: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """The ``k`` nearest points to each of ``queries`` ((M, 3)), nearest first, at most ``radius_m`` away:
        (distances (M, k) float64 m, indices (M, k) int64). A missing neighbour (fewer than ``k`` within the
        radius) has distance ``inf`` and index ``N``; ``k`` must be 1..N."""
        q = np.ascontiguousarray(queries, dtype=np.float64)
        if not 1 <= k <= self.n:
            raise ValueError(f"k = {k}: must be 1..{self.n}")
        if q.shape[0] == 0:
            return np.zeros((0, k)), np.zeros((0, k), np.int64)
        bound = None if math.isinf(radius_m) else float(radius_m)
        assert self._tree is not None          # there are k >= 1 points
        with _one_thread():
            dist, idx = self._tree.query(q, k=int(k), distance_upper_bound=bound)
        if k == 1:
            dist, idx = dist[:, None], idx[:, None]
        return dist, idx.astype(np.int64)
