"""Convex collision hulls of an object's solid mesh: CoACD settings, the decomposition, the fit measure.

- :class:`HullSettings`: every CoACD parameter the rig sets, and the weld radius;
- :func:`convex_decomposition` runs CoACD (seeded: deterministic) and re-hulls each piece
  (:func:`weld_hull`) so it is exactly convex; :func:`convex_decomposition_in_child` does the same in a child
  process, so that a long decomposition (CoACD's C++ does not return to Python for minutes on a large mesh,
  and a signal waits for it) can be interrupted, with a progress line now and then;
- :func:`hull_fit_mm` measures how far the hulls stand out of the visual surface (and how much of the
  surface they miss).

Vertices in the object frame, metres, except where a name says ``_mm``.
"""

from __future__ import annotations

import ctypes
import multiprocessing as mp
import os
import signal
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from rig import signals


@dataclass(frozen=True)
class HullSettings:
    """CoACD settings for the collision hulls.

    ``threshold`` is CoACD's concavity bound, relative to the mesh's bounding box (CoACD normalises the mesh);
    ``max_hulls`` caps the hull count (CoACD merges the closest hulls past it); with ``decimate``,
    ``max_hull_vertices`` caps each hull's vertices (off by default: decimation shrinks the hulls and leaves
    surface uncovered, several mm on a bottle cap); ``seed`` makes the decomposition deterministic.
    ``preprocess`` = "off" keeps the
    exact surface of a manifold mesh (the generated shapes are manifold by construction); imported meshes use
    "auto" (CoACD remeshes a non-manifold input). ``weld_m``: hull vertices closer than this are merged into
    the one farthest from the hull's centroid (:func:`weld_hull`), which shrinks a hull by at most ``weld_m``
    and leaves one vertex per rounded corner: MuJoCo's plane-mesh contacts (a few vertices around the deepest
    one) then fall on distinct corners, and a carton standing on the table stays still instead of rocking at
    ~0.06 rad/s between contact sets.
    """

    threshold: float = 0.025
    max_hulls: int = 16
    decimate: bool = False
    max_hull_vertices: int = 64
    mcts_iterations: int = 100
    mcts_nodes: int = 15
    resolution: int = 1000
    preprocess: str = "off"
    preprocess_resolution: int = 50
    seed: int = 0
    weld_m: float = 0.0015


def weld_hull(vertices: np.ndarray, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of ``vertices`` after merging each group of vertices within ``radius_m`` of one another
    into the one farthest from the centroid (greedy, outermost first; deterministic).

    Every point of the original hull lies within ``radius_m`` of the new one (each dropped vertex is within
    ``radius_m`` of a kept one), and the new hull lies inside the original.
    """
    from scipy.spatial import cKDTree

    v = np.asarray(vertices, float)
    if radius_m > 0 and len(v) > 4:
        order = np.argsort(-np.linalg.norm(v - v.mean(axis=0), axis=1), kind="stable")
        tree = cKDTree(v)
        taken = np.zeros(len(v), bool)
        keep = []
        for i in order:
            if not taken[i]:
                keep.append(i)
                taken[tree.query_ball_point(v[i], radius_m)] = True
        if len(keep) >= 4:
            v = v[np.sort(keep)]
    h = trimesh.convex.convex_hull(v)
    return np.asarray(h.vertices, float), np.asarray(h.faces, np.int32)


def convex_decomposition(vertices: np.ndarray, faces: np.ndarray,
                         settings: HullSettings = HullSettings()) -> list[tuple[np.ndarray, np.ndarray]]:
    """Convex hulls of a closed mesh by CoACD; each is welded (``settings.weld_m``) and re-hulled with qhull
    so it is exactly convex.

    Returns ``[(V_i (n, 3) float64, F_i (m, 3) int32), ...]`` in the input frame, sorted by the hull's
    centroid height then x (a stable order for files).
    """
    import coacd

    coacd.set_log_level("error")
    cm = coacd.Mesh(np.asarray(vertices, float), np.asarray(faces, np.int32))
    parts = coacd.run_coacd(
        cm, threshold=settings.threshold, max_convex_hull=settings.max_hulls,
        preprocess_mode=settings.preprocess, preprocess_resolution=settings.preprocess_resolution,
        resolution=settings.resolution, mcts_nodes=settings.mcts_nodes,
        mcts_iterations=settings.mcts_iterations, mcts_max_depth=3, pca=False, merge=True,
        decimate=settings.decimate, max_ch_vertex=settings.max_hull_vertices, extrude=False, apx_mode="ch",
        seed=settings.seed)
    hulls = []
    for v, _f in parts:
        v = np.asarray(v, float)
        if len(v) < 4:
            continue
        try:
            hv, hf = weld_hull(v, settings.weld_m)
        except Exception:  # a flat or degenerate piece
            continue
        if trimesh.Trimesh(hv, hf, process=False).volume <= 0:
            continue
        hulls.append((hv, hf))
    if not hulls:
        h = trimesh.convex.convex_hull(np.asarray(vertices, float))
        hulls = [(np.asarray(h.vertices, float), np.asarray(h.faces, np.int32))]
    hulls.sort(key=lambda vf: (round(float(vf[0][:, 2].mean()), 6), round(float(vf[0][:, 0].mean()), 6)))
    return hulls


def convex_decomposition_in_child(vertices: np.ndarray, faces: np.ndarray, settings: HullSettings = HullSettings(),
                                  progress: Callable[[float], None] | None = None,
                                  every_s: float = 30.0) -> list[tuple[np.ndarray, np.ndarray]]:
    """:func:`convex_decomposition` in a child process (spawned, a fresh interpreter): the same hulls, and this
    process stays free to take a stop signal, which ends the child at once. ``progress(elapsed_s)`` is called
    every ``every_s`` seconds while the child works. A child that fails or dies raises RuntimeError (with its
    traceback)."""
    ctx = mp.get_context("spawn")       # not forked: a process that ran CoACD before has its OpenMP threads,
                                        # whose locks a forked child inherits taken (it waits for ever)
    reader, writer = ctx.Pipe(duplex=False)
    child = ctx.Process(target=_decompose_in_child, name="coacd", daemon=True,
                        args=(writer, os.getpid(), np.asarray(vertices, float), np.asarray(faces, np.int32),
                              settings))
    t0 = time.monotonic()
    reported = 0
    try:
        with signals.deferred():        # a stop signal waits until the child has its whole start (then ends it)
            try:
                child.start()
            finally:
                writer.close()
        while not reader.poll(0.5):
            if not child.is_alive() and not reader.poll(0):
                raise RuntimeError(f"the convex decomposition's process ended without a result "
                                   f"(exit code {child.exitcode})")
            elapsed = time.monotonic() - t0
            if progress is not None and elapsed >= (reported + 1) * every_s:
                reported += 1
                progress(elapsed)
        kind, value = reader.recv()
    finally:
        if child.is_alive():
            child.kill()
        if child.pid is not None:
            child.join(timeout=10)
        reader.close()
    if kind != "hulls":
        raise RuntimeError(f"the convex decomposition failed:\n{value}")
    return value


def _decompose_in_child(writer, parent_pid: int, vertices: np.ndarray, faces: np.ndarray,
                        settings: HullSettings) -> None:
    """The child of :func:`convex_decomposition_in_child`: the hulls, or the traceback, sent back. It ends
    with its parent, even a parent killed with kill -9 (Linux: ``PR_SET_PDEATHSIG``)."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))     # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        return
    try:
        writer.send(("hulls", convex_decomposition(vertices, faces, settings)))
    except Exception:
        writer.send(("error", traceback.format_exc()))
    finally:
        writer.close()


def hull_fit_mm(hulls, vertices: np.ndarray, faces: np.ndarray, n_samples: int = 2000,
                seed: int = 0) -> tuple[float, float]:
    """How well the hulls fit the visual solid, in millimetres: ``(protrusion_mm, gap_mm)``.

    ``protrusion_mm``: the one-sided Hausdorff distance from the hulls' surface to the visual surface,
    counting only hull-surface points that lie outside the visual solid (faces between neighbouring hulls
    lie inside it and are harmless): how far a phantom contact can stand off the real surface.
    ``gap_mm``: the largest distance of a visual-surface point outside every hull to the hulls' surface:
    how deep a real surface point can sink before the hulls touch. Both from ``n_samples`` seeded area-
    weighted samples (an estimate from below of the true maxima, close at this sample density).
    """
    visual = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces, np.int64), process=False)
    hv = [np.asarray(v, float) for v, _ in hulls]
    hf = [np.asarray(f, np.int64) for _, f in hulls]
    offsets = np.cumsum([0] + [len(v) for v in hv[:-1]])
    hull_mesh = trimesh.Trimesh(np.vstack(hv), np.vstack([f + o for f, o in zip(hf, offsets)]), process=False)

    pts, _ = trimesh.sample.sample_surface(hull_mesh, n_samples, seed=seed)
    signed = trimesh.proximity.signed_distance(visual, pts)       # > 0 inside the visual solid
    protrusion = float(max(0.0, -signed.min())) if len(signed) else 0.0

    vpts, _ = trimesh.sample.sample_surface(visual, n_samples, seed=seed + 1)
    inside_any = np.zeros(len(vpts), bool)
    for v in hv:
        h = ConvexHull(v)
        eq = h.equations  # n . p + d <= 0 inside
        inside_any |= np.all(vpts @ eq[:, :3].T + eq[:, 3] <= 1e-9, axis=1)
    outside = vpts[~inside_any]
    gap = 0.0
    if len(outside):
        _, dist, _ = trimesh.proximity.closest_point(hull_mesh, outside)
        gap = float(dist.max())
    return protrusion * 1000.0, gap * 1000.0
