"""The D435 depth noise model: axial noise, occlusion edges and flying pixels, stereo errors, the range gate.

Depth images hold z-depth along the optical axis, in metres as float32 and in millimetres as uint16 (the z16
convention, depth scale 0.001; facts §5); 0 = no return in both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.config import CameraConfig


def depth_rms_m(z_m: np.ndarray | float, cfg: CameraConfig) -> np.ndarray | float:
    """Predicted RMS depth error of the D435 at z-depth ``z_m``: ``Z^2 s / (f B)`` (Intel tuning paper; facts §5)."""
    return np.square(z_m) * cfg.subpixel_px / (cfg.depth_fx_px * cfg.baseline_m)


_FAR_M = np.float32(1e4)        # a no-return pixel in the neighbourhood filters: farther than anything


def _no_return_far(depth_m: np.ndarray) -> np.ndarray:
    return np.where(depth_m > 0, depth_m, _FAR_M).astype(np.float32)


def _eroded(far: np.ndarray) -> np.ndarray:
    """The smallest depth of each pixel's 3x3 neighbourhood of :func:`_no_return_far`'s image."""
    import cv2
    return cv2.erode(far, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)


def _edge_mask(depth_m: np.ndarray, jump_m: float, lo: np.ndarray | None = None) -> np.ndarray:
    """Pixels whose 3x3 neighbourhood spans more than ``jump_m`` of depth (no-return pixels count as far).
    ``lo``: :func:`_eroded` of the image, when the caller has it."""
    import cv2

    d = _no_return_far(depth_m)
    hi = cv2.dilate(d, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    return (hi - (_eroded(d) if lo is None else lo)) > jump_m


@dataclass(frozen=True)
class StereoErrors:
    """What the D435's stereo matching adds beyond independent pixel noise (docs/reality_gap.md, "Depth").

    ``disparity_bias_px``: the unit's constant disparity offset (per campaign); ``correlated_px``: sigma of a
    spatially correlated disparity field (Gaussian-smoothed white noise with ``correlation_px`` sigma, scaled
    to this standard deviation); ``edge_flying``: probability that an edge pixel not dropped floats between the
    fore- and background depths of its 3x3 neighbourhood (a flying pixel)."""

    disparity_bias_px: float = 0.0
    correlated_px: float = 0.0
    correlation_px: float = 4.0
    edge_flying: float = 0.0


def apply_depth_noise(depth_m: np.ndarray, cfg: CameraConfig, rng: np.random.Generator,
                      stereo: StereoErrors | None = None) -> np.ndarray:
    """The D435 depth model applied to an ideal z-depth image (m, 0 = no return); returns a new float32 image.

    1. Occlusion edges: a pixel whose 3x3 neighbourhood spans more than ``cfg.edge_invalid_m`` of depth (a
       depth discontinuity, where stereo matching fails) is set to 0 with probability ``cfg.edge_dropout``;
       one not dropped becomes a flying pixel with probability ``stereo.edge_flying``: a depth uniformly between
       the nearest and the farthest valid depth of its neighbourhood.
    2. Axial noise: ``z + N(0, sigma(z))`` with ``sigma = z^2 s / (f B)`` per pixel, independent
       (``s = cfg.subpixel_px``, ``f = cfg.depth_fx_px``, ``B = cfg.baseline_m``; facts §5): 1.0 mm at 0.5 m.
    3. Stereo errors in disparity ``d = f B / z``: ``d + bias + correlated field``, back to depth: a bias that
       grows with ``z^2``, and depth errors that move whole patches of the surface together.
    4. Range gate: returns outside ``[cfg.min_range_m, cfg.max_range_m]`` are 0 (D435 minimum range; facts §5).

    With ``cfg.noise`` false only the range gate is applied. Every random draw comes from ``rng``, in this
    order (a source set to 0 draws nothing). Not modelled: the one-sided stereo shadow, IR texture and material
    effects (dark, shiny or clear surfaces).
    """
    z = np.asarray(depth_m, dtype=np.float32)
    out = z.copy()
    out[~np.isfinite(out)] = 0.0
    flat = out.reshape(-1)
    st = stereo or StereoErrors()
    fb = np.float32(cfg.depth_fx_px * cfg.baseline_m)
    if cfg.noise:
        if cfg.edge_invalid_m > 0 and (cfg.edge_dropout > 0 or st.edge_flying > 0):
            lo_all = _eroded(_no_return_far(out))          # shared by the edge test and the flying pixels
            edges = np.flatnonzero(_edge_mask(out, cfg.edge_invalid_m, lo_all))
            dropped = rng.random(edges.size) < cfg.edge_dropout
            if st.edge_flying > 0:
                kept = edges[~dropped]
                fly = kept[rng.random(kept.size) < st.edge_flying]
                if fly.size:
                    lo, hi = _neighbourhood_range(out, lo_all)
                    u = rng.random(fly.size, dtype=np.float32)
                    flat[fly] = lo.reshape(-1)[fly] + u * (hi.reshape(-1)[fly] - lo.reshape(-1)[fly])
            flat[edges[dropped]] = 0.0
        idx = np.flatnonzero(flat > 0)
        zv = flat[idx]
        k = np.float32(cfg.subpixel_px / fb)
        flat[idx] = zv + rng.standard_normal(idx.size, dtype=np.float32) * (zv * zv * k)
        if st.disparity_bias_px or st.correlated_px > 0:
            d = np.full(idx.size, np.float32(st.disparity_bias_px))
            if st.correlated_px > 0:
                d += correlated_field(out.shape, st.correlation_px, rng).reshape(-1)[idx] * np.float32(
                    st.correlated_px)
            zv = flat[idx]
            disparity = fb / np.maximum(zv, np.float32(1e-6)) + d
            flat[idx] = np.where(disparity > 0, fb / np.maximum(disparity, np.float32(1e-9)), 0.0)
    flat[(flat < cfg.min_range_m) | (flat > cfg.max_range_m)] = 0.0
    return out


def correlated_field(shape: tuple[int, int], sigma_px: float, rng: np.random.Generator) -> np.ndarray:
    """A unit-variance Gaussian random field (float32, ``shape``) with a Gaussian correlation of ``sigma_px``
    pixels: white noise smoothed by a Gaussian kernel and divided by the kernel's root sum of squares."""
    import cv2

    white = rng.standard_normal(shape, dtype=np.float32)
    ksize = 2 * int(math.ceil(3.0 * sigma_px)) + 1
    kernel = cv2.getGaussianKernel(ksize, sigma_px).astype(np.float64).ravel()
    smooth = cv2.GaussianBlur(white, (ksize, ksize), sigma_px, borderType=cv2.BORDER_REFLECT)
    # the 2-D kernel is outer(k, k): the smoothed field's std is sqrt(sum K^2) = sum k^2
    return smooth / np.float32(np.sum(kernel ** 2))


def _neighbourhood_range(depth: np.ndarray, lo: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The smallest and largest valid (> 0) depth of each pixel's 3x3 neighbourhood. ``lo``: :func:`_eroded`
    of the image, when the caller has it."""
    import cv2

    lo = _eroded(_no_return_far(depth)) if lo is None else lo
    hi = cv2.dilate(depth.astype(np.float32), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    lo = np.where(lo >= _FAR_M, hi, lo)
    return lo, hi


def depth_to_mm(depth_m: np.ndarray) -> np.ndarray:
    """Float metres (0 = no return) -> uint16 millimetres, rounded (z16, depth scale 0.001; facts §5)."""
    mm = np.rint(np.asarray(depth_m, dtype=np.float64) * 1000.0)
    mm[~np.isfinite(mm) | (mm < 0) | (mm > 65535)] = 0
    return mm.astype(np.uint16)


