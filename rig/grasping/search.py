"""The vectorised hand search of :mod:`rig.grasping.candidates` (steps 5 and 6 of its docstring): for a chunk of
samples, every orientation's profile, the deepest collision-free placement, the exact closing region and the
analytic score, in named steps. Coordinates are centred on the cloud's centroid (float32 exact to ~1e-8 m);
metres."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from rig.config import CandidateConfig
from rig.grasping.hand import (
    Hand,
    Windows,
    local_frames,
    longest_run_middle,
    profile_windows,
    table_limit,
    window_minima,
)


@dataclass(frozen=True)
class SearchScene:
    """What every chunk of the search reads: the voxel points ``vox`` (centred) with their unit normals ``vn``,
    the ``virtual`` mask (points of the hidden sides), their k-d tree, the hand, the settings, the table plane
    ``table_z`` in the same centred coordinates (None: no table) and the cloud's RMS radius ``r_rms``."""

    vox: np.ndarray
    vn: np.ndarray
    virtual: np.ndarray
    tree: cKDTree
    hand: Hand
    cfg: CandidateConfig
    table_z: float | None
    r_rms: float


@dataclass
class SearchCounts:
    """How many samples, hands and slab entries the search met, and how many hands passed each stage."""

    samples: int = 0
    hands: int = 0
    slab_entries: int = 0
    collision_free: int = 0
    closing_region: int = 0
    width_ok: int = 0


@dataclass(frozen=True)
class HandsFound:
    """The kept hands of a search: poses ``T`` (K, 4, 4) in centred coordinates, ``score`` (K,) and the
    opening ``width`` (K,) in metres, in search order."""

    T: np.ndarray
    score: np.ndarray
    width: np.ndarray


@dataclass(frozen=True)
class _Entries:
    """The voxel points ``qi`` in the (inflated) slab of sample ``si`` within the hand's reach: their
    coordinates ``u`` (along the sample's normal), ``v`` (along its binormal), whether they are in the
    closing region's slab, and their normals' ``u`` and ``v`` components (float32). ``p``, ``nrm``,
    ``binormal``: the samples' points and frames (S, 3)."""

    S: int
    p: np.ndarray
    nrm: np.ndarray
    binormal: np.ndarray
    qi: np.ndarray
    si: np.ndarray
    u: np.ndarray
    v: np.ndarray
    in_slab: np.ndarray
    n_u: np.ndarray
    n_v: np.ndarray


@dataclass(frozen=True)
class _Bins:
    """The profile's bins (float32 where the search compares in float32) and the finger and base windows."""

    rho: np.float32
    nb: int
    y_lo: np.float32
    y_hi: np.float32
    inv_bin: np.float32
    half_od: float
    cos_phi: float
    windows: Windows


@dataclass(frozen=True)
class _Turned:
    """One orientation: approach ``a``, closing ``c`` and hand axis ``hz`` per sample (S, 3), and the entries
    ``r`` that can touch a hand with their hand coordinates ``xr``, ``yr``, samples ``sr`` and whether they are
    obstacles (``solid``)."""

    ct32: np.float32
    st32: np.float32
    a: np.ndarray
    c: np.ndarray
    hz: np.ndarray
    r: np.ndarray
    xr: np.ndarray
    yr: np.ndarray
    sr: np.ndarray
    solid: np.ndarray


@dataclass(frozen=True)
class _Closing:
    """The hands ``h_ok`` with a free placement (fingertip depth ``top``, offset ``s_off``) and their closing
    regions: entries ``e`` of the kept hands, the closing-region entries ``close`` (hand ``hc``, ``yc``, ``xc``),
    the region's extent and opening ``width``, and the hands that pass (``ok``) and fit the stroke (``keep``)."""

    h_ok: np.ndarray
    top: np.ndarray
    s_off: np.ndarray
    e: np.ndarray
    close: np.ndarray
    hc: np.ndarray
    yc: np.ndarray
    y_min: np.ndarray
    y_max: np.ndarray
    x_min: np.ndarray
    width: np.ndarray
    ok: np.ndarray
    keep: np.ndarray


def _entries(sc: SearchScene, idx: np.ndarray) -> _Entries:
    """The voxel points in the slab of each sample ``idx`` and within the hand's reach, in the sample's frame."""
    vox, vn, hand = sc.vox, sc.vn, sc.hand
    S = idx.size
    nrm, binormal, axis = local_frames(vox, vn, sc.tree, idx, sc.cfg.frame_radius_m)
    p = vox[idx]
    # entries: voxel point qi in the (inflated) slab of sample si, within the hand's reach (float32)
    dirs = np.concatenate([axis, nrm, binormal]).astype(np.float32)          # (3S, 3)
    R = vox.astype(np.float32) @ dirs.T                                    # (V, 3S)
    off = (np.concatenate([p, p, p]) * dirs).sum(axis=1).astype(np.float32)  # (3S,)
    half_h = np.float32(hand.height / 2 + hand.rho)
    rz = R[:, :S] - off[:S]
    qi, si = np.nonzero(np.abs(rz) <= half_h)
    zq = rz[qi, si]
    del rz
    flat = qi * (3 * S) + si
    Rf = R.reshape(-1)
    u = Rf[flat + S] - off[S + si]
    v = Rf[flat + 2 * S] - off[2 * S + si]
    del R, Rf
    reach = math.hypot(hand.offsets[-1] + hand.od / 2, hand.depth + hand.base) + hand.rho
    near = np.flatnonzero(u * u + v * v <= np.float32(reach * reach))
    qi, si, u, v = qi[near], si[near], u[near], v[near]
    in_slab = np.abs(zq[near]) <= np.float32(hand.height / 2)   # the closing region's slab (not inflated)
    Nm = vn.astype(np.float32) @ dirs[S:].T                            # (V, 2S) point normals, sample frames
    flat = qi * (2 * S) + si
    n_u = Nm.reshape(-1)[flat]
    n_v = Nm.reshape(-1)[flat + S]
    return _Entries(S, p, nrm, binormal, qi, si, u, v, in_slab, n_u, n_v)


def _bins(hand: Hand, cfg: CandidateConfig) -> _Bins:
    nb = hand.n_bins
    half_od = hand.od / 2
    windows = profile_windows(hand, nb, ((-half_od - hand.rho, -half_od + hand.fw + hand.rho),   # left finger,
                                         (half_od - hand.fw - hand.rho, half_od + hand.rho),    # right finger,
                                         (-half_od - hand.rho, half_od + hand.rho)))            # base
    return _Bins(rho=np.float32(hand.rho), nb=nb, y_lo=np.float32(hand.y_lo),
                 y_hi=np.float32(hand.y_lo + (nb - 1) * hand.bin_m), inv_bin=np.float32(1.0 / hand.bin_m),
                 half_od=half_od, cos_phi=math.cos(math.radians(cfg.friction_cone_deg)), windows=windows)


def _turn(sc: SearchScene, en: _Entries, bins: _Bins, theta: float) -> _Turned:
    """The hands of orientation ``theta`` and the entries that can touch them."""
    ct, st = math.cos(theta), math.sin(theta)
    a = -(ct * en.nrm + st * en.binormal)                # (S, 3) approach
    c = -st * en.nrm + ct * en.binormal                  # (S, 3) closing
    hz = np.cross(a, c)
    ct32, st32 = np.float32(ct), np.float32(st)
    x = -(ct32 * en.u + st32 * en.v)
    y = -st32 * en.u + ct32 * en.v
    # only points that can touch a hand: not beyond the deepest fingertip, inside the profile's y range
    r = np.flatnonzero((x <= np.float32(sc.hand.depth) + bins.rho) & (y >= bins.y_lo) & (y < bins.y_hi))
    walls_block = sc.cfg.hidden_sides == "walls"
    solid = ~sc.virtual[en.qi[r]] if not walls_block else np.ones(r.size, dtype=bool)   # obstacles
    return _Turned(ct32, st32, a, c, hz, r, x[r], y[r], en.si[r], solid)


def _top_max(sc: SearchScene, en: _Entries, bins: _Bins, t: _Turned) -> np.ndarray:
    """(S, J): per hand and placement, the deepest fingertip depth free of the profile and of the table."""
    hand, nb, S = sc.hand, bins.nb, en.S
    # profile: smallest x per y bin per hand, each point grown into a ball of radius rho
    b = ((t.yr - bins.y_lo) * bins.inv_bin).astype(np.int64)
    prof = np.full(S * nb, np.inf, dtype=np.float32)
    np.minimum.at(prof, (t.sr * nb + b)[t.solid], (t.xr - bins.rho)[t.solid])
    f_left, f_right, base = window_minima(prof.reshape(S, nb), bins.windows)
    top_max = np.minimum(np.minimum(f_left, f_right), base + hand.depth).astype(np.float64)
    top_max = np.minimum(top_max, hand.depth)
    if sc.table_z is not None:
        top_max = np.minimum(top_max, table_limit(en.p[:, 2], t.a[:, 2], t.c[:, 2], t.hz[:, 2], hand, sc.table_z))
    return top_max


def _placement(hand: Hand, top_max: np.ndarray, free: np.ndarray, has: np.ndarray, mid: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The deepest free placement (5 mm steps), ties to the middle of the longest free run: (hands with one,
    their fingertip depth, their lateral offset)."""
    tops = np.where(free, hand.bite + hand.step * np.floor((top_max - hand.bite) / hand.step + 1e-6), -np.inf)
    pref = tops - 1e-6 * np.abs(np.arange(hand.offsets.size)[None, :] - mid[:, None])
    h_ok = np.flatnonzero(has)
    j = np.argmax(pref[h_ok], axis=1)
    return h_ok, tops[h_ok, j], hand.offsets[j]


def _closing(sc: SearchScene, en: _Entries, bins: _Bins, t: _Turned,
             placed: tuple[np.ndarray, np.ndarray, np.ndarray]) -> _Closing:
    """The exact closing region and the exact collision check on the entries of the placed hands."""
    hand, rho, S = sc.hand, bins.rho, en.S
    h_ok, top, s_off = placed
    pos = np.full(S, -1)
    pos[h_ok] = np.arange(h_ok.size)
    e = np.flatnonzero(pos[t.sr] >= 0)
    he = pos[t.sr[e]]
    xe = t.xr[e]
    ye = t.yr[e] - s_off[he].astype(np.float32)
    te = top[he].astype(np.float32)
    be = te - np.float32(hand.depth)
    aye = np.abs(ye)
    in_f = (aye >= np.float32(hand.gap / 2) - rho) & (aye <= np.float32(bins.half_od) + rho) & (xe < te + rho)
    in_b = (aye <= np.float32(bins.half_od) + rho) & (xe < be + rho)
    hit = np.zeros(h_ok.size, dtype=bool)
    hit[he[(in_f | in_b) & t.solid[e]]] = True
    close = np.flatnonzero((xe >= be) & (xe <= te) & (aye < np.float32(hand.gap / 2)) & en.in_slab[t.r[e]])
    hc, yc, xc = he[close], ye[close], xe[close]
    n_close = np.bincount(hc[~sc.virtual[en.qi[t.r[e[close]]]]], minlength=h_ok.size)   # seen points between
    y_min = np.full(h_ok.size, np.inf, dtype=np.float32)
    y_max = np.full(h_ok.size, -np.inf, dtype=np.float32)
    x_min = np.full(h_ok.size, np.inf, dtype=np.float32)
    np.minimum.at(y_min, hc, yc)
    np.maximum.at(y_max, hc, yc)
    np.minimum.at(x_min, hc, xc)
    width = (y_max - y_min).astype(np.float64)
    ok = (~hit) & (n_close > 0)
    keep = ok & (width <= sc.cfg.max_aperture_m)
    return _Closing(h_ok, top, s_off, e, close, hc, yc, y_min, y_max, x_min, width, ok, keep)


def _side_qualities(sc: SearchScene, en: _Entries, bins: _Bins, t: _Turned, cl: _Closing) -> list[np.ndarray]:
    """``q_left``, ``q_right`` per hand: the contacts near each side's outermost closing-region point, weighted
    by their normals' angle to the finger, seen contacts first, the hidden sides' capped by the prior."""
    cfg = sc.cfg
    ec = t.r[cl.e[cl.close]]
    n_c = -t.st32 * en.n_u[ec] + t.ct32 * en.n_v[ec]
    band = np.float32(cfg.contact_band_m)
    seen = ~sc.virtual[en.qi[ec]]
    hc, yc, cos_phi, n = cl.hc, cl.yc, bins.cos_phi, cl.h_ok.size
    q_side = []
    for side, toward in ((yc <= cl.y_min[hc] + band, -n_c), (yc >= cl.y_max[hc] - band, n_c)):
        hs = hc[side]
        w = np.clip((toward[side] - cos_phi) / (1.0 - cos_phi), 0.0, 1.0)
        w_all = np.bincount(hs, weights=w, minlength=n)
        w_seen = np.bincount(hs, weights=w * seen[side], minlength=n)
        q_seen = np.minimum(1.0, w_seen / cfg.min_side_points)
        q_any = cfg.hidden_side_prior * np.minimum(1.0, w_all / cfg.min_side_points)
        q_side.append(np.maximum(q_seen, q_any))
    return q_side


def _poses_and_scores(sc: SearchScene, en: _Entries, t: _Turned, cl: _Closing,
                      q_side: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The placed hands' grasp poses (centred coordinates: the centroid is the origin) and scores."""
    cfg, r_rms = sc.cfg, sc.r_rms
    a_k, c_k = t.a[cl.h_ok], t.c[cl.h_ok]
    origin = en.p[cl.h_ok] + (cl.top - cfg.tcp_behind_tips_m)[:, None] * a_k + cl.s_off[:, None] * c_k
    along = -(origin * c_k).sum(axis=1)
    d2 = (origin * origin).sum(axis=1) - along * along
    q_centre = np.exp(-np.maximum(d2, 0.0) / (2.0 * r_rms * r_rms))
    q_depth = np.clip((cl.top - cl.x_min) / max(cfg.tcp_behind_tips_m, 1e-9), 0.0, 1.0)
    q_margin = np.clip((cfg.max_aperture_m - cl.width) / cfg.stroke_margin_m, 0.0, 1.0)
    if not cfg.score_centring:
        q_centre = np.ones_like(q_centre)        # GPD's classifier sees the hand's neighbourhood only
    score = q_side[0] * q_side[1] * q_centre * q_depth * q_margin
    T = np.zeros((cl.h_ok.size, 4, 4))
    T[:, :3, 0] = a_k
    T[:, :3, 1] = np.cross(c_k, a_k)
    T[:, :3, 2] = c_k
    T[:, :3, 3] = origin
    T[:, 3, 3] = 1.0
    return T, score


def _search_orientation(sc: SearchScene, en: _Entries, bins: _Bins, theta: float,
                        counts: SearchCounts) -> HandsFound | None:
    """The kept hands of one orientation ``theta`` (None: none), counting each stage into ``counts``."""
    t = _turn(sc, en, bins, theta)
    top_max = _top_max(sc, en, bins, t)
    free = top_max >= sc.hand.bite - 1e-9
    has, mid = longest_run_middle(free)
    counts.hands += en.S
    counts.collision_free += int(has.sum())
    if not has.any():
        return None
    cl = _closing(sc, en, bins, t, _placement(sc.hand, top_max, free, has, mid))
    counts.closing_region += int(cl.ok.sum())
    counts.width_ok += int(cl.keep.sum())
    if not cl.keep.any():
        return None
    T, score = _poses_and_scores(sc, en, t, cl, _side_qualities(sc, en, bins, t, cl))
    return HandsFound(T[cl.keep], score[cl.keep], cl.width[cl.keep])


def search_chunk(sc: SearchScene, idx: np.ndarray, counts: SearchCounts) -> HandsFound | None:
    """Hand search and scores for the samples ``idx``; the kept hands' poses, scores and widths (None: none),
    counting each stage into ``counts``."""
    en = _entries(sc, idx)
    counts.slab_entries += int(en.qi.size)
    bins = _bins(sc.hand, sc.cfg)
    found = [f for f in (_search_orientation(sc, en, bins, float(theta), counts) for theta in sc.hand.thetas)
             if f is not None]
    if not found:
        return None
    return HandsFound(np.concatenate([f.T for f in found]), np.concatenate([f.score for f in found]),
                      np.concatenate([f.width for f in found]))
