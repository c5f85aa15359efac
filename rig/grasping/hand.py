"""The hand of the candidate search: the 2F-85's geometry in hand coordinates, the local frames at the samples,
the profile windows of the fingers and the base, and the table's limit on the fingertip depth.

Hand coordinates (:mod:`rig.grasping.candidates`, step 5): ``x`` along the approach from the sample, ``y``
along the closing direction, ``z`` along the hand axis; metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.spatial import cKDTree

from rig.config import CandidateConfig


@dataclass(frozen=True)
class Hand:
    """The 2F-85 hand geometry (facts §6) plus derived search constants."""

    fw: float                        # finger width (along y)
    od: float                        # outer diameter (outer faces of the fingers)
    gap: float                       # inner gap between the fingers
    depth: float                     # finger length (along x)
    height: float                    # hand thickness (along z)
    base: float                      # base-box depth behind the fingers
    bite: float                      # initial fingertip depth beyond the sample
    step: float                      # deepening step
    rho: float                       # collision inflation (voxel representative error)
    offsets: np.ndarray              # (J,) lateral placements: hand centre y
    thetas: np.ndarray               # (O,) orientations, radians
    bin_m: float                     # profile bin size
    y_lo: float                      # profile's first bin edge
    n_bins: int
    sub: int                         # bins per placement step


def make_hand(cfg: CandidateConfig, rho: float) -> Hand:
    gap = cfg.hand_outer_diameter_m - 2.0 * cfg.finger_width_m
    J, O = cfg.lateral_placements, cfg.orientations
    thetas = np.radians(-90.0 + np.arange(O) * 180.0 / O)
    half = max(gap / 2.0 - 1e-3, 0.0)        # sample point at least 1 mm inside the gap
    if J > 1:
        offsets = np.linspace(-half, half, J)
        dstep = offsets[1] - offsets[0]
        sub = max(1, math.ceil(dstep / 1e-3))
        bin_m = dstep / sub
    else:
        offsets = np.zeros(1)
        sub, bin_m = 1, 1e-3
    y_lo = offsets[0] - cfg.hand_outer_diameter_m / 2.0 - rho - 2.0 * bin_m
    y_hi = offsets[-1] + cfg.hand_outer_diameter_m / 2.0 + rho + 2.0 * bin_m
    n_bins = int(math.ceil((y_hi - y_lo) / bin_m)) + 1
    return Hand(fw=cfg.finger_width_m, od=cfg.hand_outer_diameter_m, gap=gap, depth=cfg.hand_depth_m,
                 height=cfg.hand_height_m, base=cfg.base_depth_m, bite=cfg.init_bite_m, step=cfg.deepen_step_m,
                 rho=rho, offsets=offsets, thetas=thetas, bin_m=bin_m, y_lo=y_lo, n_bins=n_bins, sub=sub)




def local_frames(vox: np.ndarray, vn: np.ndarray, tree: cKDTree, idx: np.ndarray, radius_m: float
            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local frames (normal, binormal, curvature axis), each (S, 3), at the voxel points ``idx``."""
    pairs = cKDTree(vox[idx]).sparse_distance_matrix(tree, radius_m, output_type="ndarray")
    rows = np.concatenate([pairs["i"], np.arange(idx.size)])
    cols = np.concatenate([pairs["j"], idx])
    W = csr_matrix((np.ones(rows.size), (rows, cols)), shape=(idx.size, vox.shape[0]))
    W.data[:] = 1.0                              # the sample itself may be listed twice
    nn = (vn[:, :, None] * vn[:, None, :]).reshape(-1, 9)
    M = np.asarray(W @ nn).reshape(-1, 3, 3)
    _, vecs = np.linalg.eigh(M)                  # ascending eigenvalues
    axis = vecs[:, :, 0]
    nrm = vecs[:, :, 2]
    mean_n = np.asarray(W @ vn)
    flip = np.einsum("ij,ij->i", nrm, mean_n) < 0
    nrm[flip] *= -1.0
    binormal = np.cross(axis, nrm)
    return nrm, binormal, axis


@dataclass(frozen=True)
class Windows:
    """Where the profile windows of some spans lie (:func:`profile_windows`): per span, the first bin of each
    placement's window and its length; ``top`` the sparse table's last level, ``end`` one past the last bin any
    window reads."""

    spans: tuple[tuple[np.ndarray, int], ...]
    top: int
    end: int


def profile_windows(hand: Hand, n_bins: int, spans: tuple[tuple[float, float], ...]) -> Windows:
    """The windows of ``spans`` ((y0, y1) about each placement) on a profile of ``n_bins`` bins: computed once per
    hand, used by :func:`window_minima` for every orientation."""
    J = hand.offsets.size
    windows = []
    for y0, y1 in spans:
        lo = max(math.floor((hand.offsets[0] + y0 - hand.y_lo) / hand.bin_m - 1e-9), 0)
        hi = math.floor((hand.offsets[0] + y1 - hand.y_lo) / hand.bin_m + 1e-9)
        size = hi - lo + 1
        starts = lo + np.arange(J) * hand.sub
        # a centred window clipped at the last bin starts earlier (the filter's frame)
        starts = np.minimum(starts + size // 2, n_bins - 1) - size // 2
        windows.append((starts, size))
    longest = max(size for _, size in windows)
    end = max(int(s.max()) + size for s, size in windows)
    return Windows(spans=tuple(windows), top=max(0, longest.bit_length() - 1), end=max(end, n_bins))


def window_minima(prof: np.ndarray, windows: Windows) -> list[np.ndarray]:
    """Per span of ``windows``: (H, J), per hand and placement, the smallest profile value over the bins touching
    ``[s + y0, s + y1]`` (``inf`` beyond the profile).

    A window of L bins is the minimum of two overlapping runs of 2^k <= L bins, and the run minima for every
    start come from halving (a sparse table): a few whole-array minima shared by every span, then one gather per
    span. ``min`` is exact, so this equals a sliding minimum filter of each width sampled at the placements."""
    H, W = prof.shape
    table = [np.full((H, windows.end), np.inf, dtype=prof.dtype)]
    table[0][:, :W] = prof
    for k in range(1, windows.top + 1):        # table[k][:, i] = min of the 2^k bins from i
        prev, half = table[-1], 1 << (k - 1)
        table.append(np.minimum(prev[:, :-half], prev[:, half:]))
    out = []
    for starts, size in windows.spans:
        k = size.bit_length() - 1
        t = table[k]
        out.append(np.minimum(t[:, starts], t[:, starts + size - (1 << k)]))
    return out


def longest_run_middle(valid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of an (H, J) mask: (any valid, column index of the middle of the longest run of valid ones)."""
    H, J = valid.shape
    run = np.zeros(H, dtype=np.int64)
    best_len = np.zeros(H, dtype=np.int64)
    best_end = np.zeros(H, dtype=np.int64)
    for j in range(J):
        run = np.where(valid[:, j], run + 1, 0)
        better = run > best_len
        best_len = np.where(better, run, best_len)
        best_end = np.where(better, j, best_end)
    return best_len > 0, best_end - (best_len - 1) // 2


def table_limit(p_z: np.ndarray, a_z: np.ndarray, c_z: np.ndarray, h_z: np.ndarray, hand: Hand,
                 table_z: float) -> np.ndarray:
    """(S, J): the largest fingertip depth ``top`` keeping fingers and base above ``table_z`` (-inf: none)."""
    s = hand.offsets[None, :]
    az, cz, hz = a_z[:, None], c_z[:, None], h_z[:, None]
    ext_f = np.abs(az) * hand.depth / 2 + np.abs(cz) * hand.fw / 2 + np.abs(hz) * hand.height / 2
    ext_b = np.abs(az) * hand.base / 2 + np.abs(cz) * hand.od / 2 + np.abs(hz) * hand.height / 2
    # lowest z of each box = K + top * a_z
    k_l = p_z[:, None] - hand.depth / 2 * az + (s - hand.od / 2 + hand.fw / 2) * cz - ext_f
    k_r = p_z[:, None] - hand.depth / 2 * az + (s + hand.od / 2 - hand.fw / 2) * cz - ext_f
    k_b = p_z[:, None] - (hand.depth + hand.base / 2) * az + s * cz - ext_b
    K = np.minimum(np.minimum(k_l, k_r), k_b) - table_z
    with np.errstate(divide="ignore", invalid="ignore"):
        down = np.where(az < -1e-12, K / np.maximum(-az, 1e-12), np.inf)
    ok_up = K + hand.bite * az >= 0.0
    return np.where(az < -1e-12, down, np.where(ok_up, np.inf, -np.inf))

