"""Grasp candidates: a from-scratch, vectorised implementation of the GPD hand search, with an analytic score.

The procedure is the one of Gualtieri et al. 2016 (GPD; facts §6), all numbers from
:class:`rig.config.CandidateConfig`:

1. **Cloud.** Points at or below the table plane ``table_z_m`` are dropped; the rest is voxelised at
   ``voxel_m`` (3 mm, facts §6): one point per occupied voxel, the mean of its points, with the mean of their
   normals. Normals are the caller's (outward, e.g. from :mod:`rig.sensing.cloud`) or, if None, estimated here from the
   neighbours within ``normal_radius_m`` (0.03 m, facts §6) and flipped toward ``camera_position`` (or, without
   one, away from the cloud's centroid).
2. **Hidden sides** (``hidden_sides``, needs the table plane). A single view sees an object's top and one or
   two sides; GPD's collision test would then let fingers pass through the unseen rest of the object. Prior:
   what stands on the table fills the space under its top view. The cloud's footprint (6 mm cells, holes
   closed) is extruded down to the table: virtual points on its unseen boundary, every 6 mm, with horizontal
   outward normals (:func:`support_walls`). With ``"walls"`` they count as obstacles like seen points, and
   with ``"prior"`` (the default) or ``"walls"`` as contacts with
   their score capped by ``hidden_side_prior`` (below). Samples are taken from seen points only.
3. **Samples.** Seen voxel points in the order of one ``rng.permutation``, ``num_samples`` (500) at a time; a
   further batch is searched only while fewer than ``n_candidates`` distinct hands were found.
4. **Local frame** at a sample ``p``: ``M = sum n n^T`` over the normals within ``frame_radius_m`` (0.01 m);
   eigenvectors of ``M``: smallest = curvature axis ``k``, largest = surface normal ``nrm`` (signed like the mean
   normal, outward), binormal ``b = k x nrm``.
5. **Hand search.** ``orientations`` (8) hands rotated about ``k`` by ``theta = -90 + i * 180 / orientations``
   deg (-90 .. +67.5 in 22.5 steps): approach ``a = -(cos theta nrm + sin theta b)`` (into the surface at 0
   deg), closing direction ``c = -sin theta nrm + cos theta b``, hand axis ``a x c = -k``. In hand coordinates
   (``x`` along ``a`` from ``p``, ``y`` along ``c``, ``z`` along the hand axis) the 2F-85 hand of facts §6 is:
   two fingers ``finger_width_m`` wide, ``hand_depth_m`` long, whose outer faces are ``hand_outer_diameter_m``
   apart (inner gap 85 mm), ``hand_height_m`` thick, fingertips at ``x = top``, on a base box
   ``base_depth_m`` deep behind them (``x < bottom = top - hand_depth_m``). ``lateral_placements`` (10)
   finger placements shift the hand along ``y`` so that the sample stays between the fingers.
   A placement is free when, at the initial depth ``top = init_bite_m``, no cloud point of the hand's slab
   ``|z| <= hand_height / 2`` lies in a finger's ``y`` range with ``x < top`` or in the base's ``y`` range with
   ``x < bottom`` (points behind the hand count: the hand arrives along ``a`` and sweeps through them); the
   hand must also stay above the table plane (fingers and base boxes, exact box corners). Each free
   placement is pushed deeper in ``deepen_step_m`` (5 mm) steps while all of that still holds, up to
   ``top = hand_depth_m``; the placement that goes deepest is kept (ties: the one nearest the middle of the
   longest run of free placements, GPD's choice). The closing region (between the
   fingers, ``bottom <= x <= top``, in the slab) must hold at least one point, and the width needed (the
   distance along ``c`` between its outermost points) must not exceed ``max_aperture_m`` (85 mm, facts §4).
   Collisions are checked with every voxel point grown into a ball of radius ``rho`` = the largest distance of
   an input point from its voxel's point, so no input point is inside a finger or the base. The search is
   vectorised: per hand a profile "smallest ``x`` per ``y`` bin" (bins <= 1 mm, aligned with the placement
   step, counted conservatively) is built in one scatter-min over all samples x orientations, and finger / base
   / gap windows are sliding minima over it.
6. **Score** ``s = q_left * q_right * q_centre * q_depth * q_margin`` in [0, 1], our estimated probability of
   success (GPD scores with a CNN logit, not a probability: facts §6):

   - finger side ``j`` (left presses along ``+c``, right along ``-c``): its contacts are the closing-region
     points within ``contact_band_m`` of that side's outermost point. A contact's weight
     ``w = clip((cos alpha - cos phi) / (1 - cos phi), 0, 1)``, ``alpha`` = angle between its outward normal
     and the direction toward the finger (``-c`` left, ``+c`` right), ``phi = friction_cone_deg`` (20 deg,
     facts §6): 1 for a perfectly antipodal contact, 0 at the friction-cone edge and outside it.
     ``q_j = max(min(1, W_seen / min_side_points), hidden_side_prior * min(1, W_all / min_side_points))``
     with ``W_seen`` the sum of the weights of seen contacts and ``W_all`` of all (seen and virtual): 6 good
     seen contacts per side for full marks (facts §6); a side touched only on the hidden, completed surface
     scores at most ``hidden_side_prior`` (0.5). Contacts facing away from their finger weigh 0.
   - ``q_centre = exp(-d^2 / (2 r^2))`` (only with ``score_centring``; GPD's classifier sees the points in and
     around the hand, not the whole object, so by default it is 1): ``d`` = distance from the cloud's centroid
     to the closing axis (the
     line through the grasp origin along ``c``), ``r`` = the cloud's RMS distance from its centroid.
   - ``q_depth = clip((top - x_min) / tcp_behind_tips_m, 0, 1)``, ``x_min`` = the shallowest closing-region
     point: 1 when the object reaches back from the fingertips to the grasp origin (pads fully on), less for
     fingertip grasps.
   - ``q_margin = clip((max_aperture_m - width) / stroke_margin_m, 0, 1)``: margin to the 85 mm stroke.

7. **Output.** Hands sorted by score (descending; ties keep search order), near-duplicates dropped (grasp
   origins in the same ``voxel_m`` cell and approach / closing directions within the same 0.05 grid cell), the
   best ``n_candidates`` kept, never padded: ``n_found`` says how many there are.

Grasp frame (facts §2; the episode files' ``tcp``): rotation columns ``+x`` = approach ``a`` (from the hand into the
object), ``y = c x a`` (hand thickness axis), ``z = c`` (closing direction); origin ``tcp_behind_tips_m``
(25 mm) behind the fingertips along ``-a``, midway between the fingers, in the middle of the hand's thickness.
Poses are ``world_T_grasp`` (4x4, ``base_link``, metres).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from rig.config import CandidateConfig
from rig.grasping.hand import make_hand
from rig.grasping.search import HandsFound, SearchCounts, SearchScene, search_chunk
from rig.grasping.voxels import support_walls, voxel_normals, voxelise

_CHUNK_ENTRIES = 1_500_000           # samples x voxel points per vectorised chunk (memory bound)
_DIRECTION_GRID = 0.05               # duplicate test: approach / closing components on this grid


class CandidateError(ValueError):
    """The cloud cannot give candidates (empty, non-finite values, nothing above the table); the reason."""


@dataclass(frozen=True)
class GraspCandidates:
    """Candidates sorted by score, best first. Poses are ``world_T_grasp`` (grasp frame: module docstring)."""

    world_T_grasp: np.ndarray        # (N, 4, 4) base_link <- grasp
    scores: np.ndarray               # (N,) in [0, 1], descending
    widths_m: np.ndarray             # (N,) opening needed: distance between the outermost closing-region points
    n_requested: int
    n_found: int                     # == N (fewer than n_requested when the cloud does not allow more)
    stats: dict[str, Any] = field(default_factory=dict)   # counts per stage, seconds per stage

    def __len__(self) -> int:
        return self.n_found


# ------------------------------------------------------------------------------------------------ input


def _check_input(points: Any, normals: Any, camera_position: Any) -> tuple[np.ndarray, np.ndarray | None,
                                                                           np.ndarray | None]:
    try:
        pts = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise CandidateError("points are not numeric") from None
    if pts.size == 0:
        raise CandidateError("empty cloud")
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise CandidateError(f"points of shape {pts.shape}: expected (N, 3)")
    if not np.isfinite(pts).all():
        raise CandidateError(f"{int((~np.isfinite(pts).all(axis=1)).sum())} non-finite (NaN/inf) points")
    nrm = None
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64)
        if nrm.shape != pts.shape:
            raise CandidateError(f"normals of shape {nrm.shape}: expected {pts.shape} like the points")
        if not np.isfinite(nrm).all():
            raise CandidateError(f"{int((~np.isfinite(nrm).all(axis=1)).sum())} non-finite (NaN/inf) normals")
    cam = None
    if camera_position is not None:
        cam = np.asarray(camera_position, dtype=np.float64).reshape(-1)
        if cam.shape != (3,) or not np.isfinite(cam).all():
            raise CandidateError(f"camera_position {camera_position!r}: expected 3 finite numbers")
    return pts, nrm, cam


@dataclass(frozen=True)
class _Cloud:
    """The cloud the search runs on: voxel points ``vox`` (metres, ``base_link``) with unit normals ``vn``, the
    ``virtual`` mask of the hidden sides' points (after the ``n_seen`` observed ones), ``rho``, the largest
    distance of an input point from its voxel's point, and the table plane ``table_z`` (None: no table)."""

    vox: np.ndarray
    vn: np.ndarray
    virtual: np.ndarray
    n_seen: int
    rho: float
    table_z: float | None


def _prepare(points: Any, normals: Any, cfg: CandidateConfig, camera_position: Any, table_z_m: float | None,
             stats: dict[str, Any]) -> _Cloud:
    """Steps 1 and 2 of the module docstring: the checked cloud above the table, voxelised, with normals and
    the hidden sides' points; the counts go into ``stats``."""
    pts, nrm, cam = _check_input(points, normals, camera_position)
    stats["points_in"] = int(pts.shape[0])
    table_z = None if table_z_m is None else float(table_z_m)
    if table_z is not None:
        above = pts[:, 2] > table_z
        if not above.any():
            raise CandidateError(f"no points above the table plane z = {table_z} m")
        pts = pts[above]
        nrm = None if nrm is None else nrm[above]
    stats["points_above_table"] = int(pts.shape[0])
    if nrm is not None:
        ln = np.linalg.norm(nrm, axis=1)
        if (ln < 1e-9).any():
            raise CandidateError(f"{int((ln < 1e-9).sum())} zero-length normals")
        nrm = nrm / ln[:, None]
    vox, vn, rho = voxelise(pts, nrm, cfg.voxel_m)
    if vn is None:
        vn = voxel_normals(vox, cfg.normal_radius_m, cam)
    n_seen = vox.shape[0]
    stats["voxels"] = n_seen
    stats["rho_m"] = rho
    if table_z is not None and cfg.hidden_sides != "none":
        w_pts, w_nrm = support_walls(vox, table_z, 2.0 * cfg.voxel_m, 2.0 * cfg.voxel_m)
        vox, vn = np.concatenate([vox, w_pts]), np.concatenate([vn, w_nrm])
    virtual = np.arange(vox.shape[0]) >= n_seen
    stats["wall_points"] = int(virtual.sum())
    return _Cloud(vox, vn, virtual, n_seen, rho, table_z)


# ------------------------------------------------------------------------------------------------ search


def _distinct(T: np.ndarray, voxel_m: float) -> np.ndarray:
    """Indices of the first of each group of near-identical poses (origin cell, direction grid cell)."""
    key = np.concatenate([np.floor(T[:, :3, 3] / voxel_m),
                          np.round(T[:, :3, 0] / _DIRECTION_GRID),
                          np.round(T[:, :3, 2] / _DIRECTION_GRID)], axis=1).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    return np.sort(first)




def _search(scene: SearchScene, n_seen: int, rng: np.random.Generator,
            counts: SearchCounts) -> tuple[HandsFound, np.ndarray]:
    """Step 3 and 7 of the module docstring: the samples in batches until enough distinct hands are found;
    every hand found sorted by score and the indices of the distinct ones among them."""
    cfg = scene.cfg
    order = rng.permutation(n_seen)            # samples: observed points only
    parts: list[HandsFound] = []
    chunk = max(1, _CHUNK_ENTRIES // scene.vox.shape[0])
    ranked = HandsFound(T=np.zeros((0, 4, 4)), score=np.zeros(0), width=np.zeros(0))
    keep = np.zeros(0, dtype=np.int64)
    start = 0
    while start < order.size:
        batch = order[start:start + cfg.num_samples]
        start += batch.size
        counts.samples += int(batch.size)
        for k in range(0, batch.size, chunk):
            res = search_chunk(scene, batch[k:k + chunk], counts)
            if res is not None:
                parts.append(res)
        if not parts:
            continue
        T_all = np.concatenate([r.T for r in parts])
        sc_all = np.concatenate([r.score for r in parts])
        w_all = np.concatenate([r.width for r in parts])
        srt = np.argsort(-sc_all, kind="stable")
        ranked = HandsFound(T=T_all[srt], score=sc_all[srt], width=w_all[srt])
        parts = [ranked]
        keep = _distinct(ranked.T, cfg.voxel_m)
        if keep.size >= cfg.n_candidates:
            break
    return ranked, keep


# ------------------------------------------------------------------------------------------------ API


def generate_candidates(points: Any, normals: Any, cfg: CandidateConfig, rng: np.random.Generator,
                        camera_position: Any = None, table_z_m: float | None = 0.0) -> GraspCandidates:
    """GPD-style grasp candidates on an object cloud (module docstring), best first.

    Args:
        points: (N, 3) cloud in ``base_link`` (world), metres.
        normals: (N, 3) outward unit normals, or None to estimate them (radius ``cfg.normal_radius_m``,
            toward ``camera_position`` if given, else away from the centroid).
        cfg: hand geometry and search settings.
        rng: the only source of randomness (one permutation of the voxel points).
        camera_position: (3,) viewpoint in ``base_link``, metres; only used to orient estimated normals.
        table_z_m: the table plane ``z``: points at or below it are dropped and hands reaching below it are
            rejected; None disables both.

    Raises:
        CandidateError: empty cloud, non-finite points or normals, no point above the table.
    """
    t0 = time.perf_counter()
    stats: dict[str, Any] = {}
    cloud = _prepare(points, normals, cfg, camera_position, table_z_m, stats)
    t1 = time.perf_counter()

    centroid = cloud.vox.mean(axis=0)
    vox = cloud.vox - centroid                # centred: the centroid is the origin from here on
    scene = SearchScene(vox=vox, vn=cloud.vn, virtual=cloud.virtual, tree=cKDTree(vox), hand=make_hand(cfg, cloud.rho),
                        cfg=cfg, table_z=None if cloud.table_z is None else cloud.table_z - float(centroid[2]),
                        r_rms=max(float(np.sqrt((vox * vox).sum(axis=1).mean())), cfg.voxel_m))
    counts = SearchCounts()
    ranked, keep = _search(scene, cloud.n_seen, rng, counts)
    keep = keep[:cfg.n_candidates]
    T_out = ranked.T[keep]
    T_out[:, :3, 3] += centroid
    t2 = time.perf_counter()
    stats.update(dataclasses.asdict(counts))
    stats["distinct"] = int(keep.size) if ranked.score.size else 0
    stats.update(prepare_s=t1 - t0, search_s=t2 - t1, total_s=t2 - t0)
    return GraspCandidates(world_T_grasp=T_out, scores=np.clip(ranked.score[keep], 0.0, 1.0),
                           widths_m=ranked.width[keep], n_requested=int(cfg.n_candidates), n_found=int(keep.size),
                           stats=stats)
