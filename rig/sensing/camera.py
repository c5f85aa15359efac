"""The wrist RealSense D435: pinhole intrinsics, RGB-D capture, the depth noise model and back-projection.

Frames:

- MuJoCo camera frame (``cam``): looks along -z, x right, y up (``data.cam_xpos`` / ``data.cam_xmat``).
- Optical frame (``optical``, ROS/OpenCV): z forward, x right, y down. ``cam_R_optical = diag(1, -1, -1)``
  (:data:`rig.frames.CAM_R_OPTICAL`, the one definition).
- Images: row 0 at the top, pixel ``(u, v)`` = (column, row) with pixel centres at integer coordinates
  (OpenCV convention), so a point ``p_optical`` lands at ``u = fx x / z + cx``, ``v = fy y / z + cy``.

Depth images hold z-depth along the optical axis (not the distance along the ray), in metres as float32 and in
millimetres as uint16 (the z16 convention, depth scale 0.001; facts §5); 0 = no return in both.
"""

from __future__ import annotations

import functools
import math
import os
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
if os.environ.get("MUJOCO_GL") == "egl":
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

import mujoco  # noqa: E402

from rig.config import CameraConfig  # noqa: E402
from rig.errors import InputError  # noqa: E402
from rig.frames import CAM_R_OPTICAL, mat_to_quat_wxyz, world_T_optical_from_camera  # noqa: E402

#: Pixel pitch used to express the intrinsics in MuJoCo's length units (``sensor_size``, ``focal_length``).
#: Only the ratios matter to the projection; 3 um is the order of a D435 imager pixel.
_PIXEL_PITCH_M = 3e-6

#: Geom groups a real camera sees by default: visual geoms. Group 3 holds collision-only hulls.
DEFAULT_VISIBLE_GROUPS: tuple[int, ...] = (0, 1, 2)


# --------------------------------------------------------------------------------------------------------
# Colour: linear light, sRGB out
# --------------------------------------------------------------------------------------------------------


def srgb_to_linear(c):
    """sRGB-encoded values in 0..1 -> linear light (IEC 61966-2-1)."""
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(c):
    """Linear light in 0..1 -> sRGB-encoded values (IEC 61966-2-1)."""
    c = np.clip(np.asarray(c, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


#: An 8-bit level of linear light -> the 8-bit sRGB level a colour camera delivers.
SRGB_ENCODE_U8 = np.round(255.0 * linear_to_srgb(np.arange(256) / 255.0)).astype(np.uint8)


# --------------------------------------------------------------------------------------------------------
# Intrinsics
# --------------------------------------------------------------------------------------------------------


def apply_intrinsics(cam: mujoco.MjsCamera, cfg: CameraConfig) -> None:
    """Set a spec camera so that rendering at ``cfg.width_px x cfg.height_px`` gives the pinhole ``cfg``.

    MuJoCo (>= 3.2) takes physical intrinsics when ``sensor_size`` is non-zero (``fovy`` is then ignored):
    ``resolution`` in pixels, ``focal_pixel`` in pixels and ``principal_pixel`` as an offset in pixels. Measured
    on MuJoCo 4.0.1 by rendering known points (tests/test_camera.py), the renderer's principal point lands at
    ``u = (W - 1) / 2 - principal_pixel[0]``, ``v = (H - 1) / 2 - principal_pixel[1]`` in image coordinates
    (row 0 at the top, pixel centres at integers), so we set ``principal_pixel = ((W-1)/2 - cx, (H-1)/2 - cy)``.
    ``fovy`` is also set to the equivalent vertical field of view for code that reads only ``fovy``.
    """
    w, h = int(cfg.width_px), int(cfg.height_px)
    cam.resolution = [w, h]
    cam.sensor_size = [w * _PIXEL_PITCH_M, h * _PIXEL_PITCH_M]
    cam.focal_pixel = [float(cfg.fx_px), float(cfg.fy_px)]
    cam.principal_pixel = [(w - 1) / 2.0 - float(cfg.cx_px), (h - 1) / 2.0 - float(cfg.cy_px)]
    cam.fovy = math.degrees(2.0 * math.atan(h / (2.0 * float(cfg.fy_px))))


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics without distortion (pixels; OpenCV pixel-centre convention)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_config(cls, cfg: CameraConfig) -> Intrinsics:
        return cls(int(cfg.width_px), int(cfg.height_px), float(cfg.fx_px), float(cfg.fy_px),
                   float(cfg.cx_px), float(cfg.cy_px))

    @classmethod
    def from_model(cls, model: mujoco.MjModel, camera_id: int) -> Intrinsics:
        """The intrinsics a compiled camera renders with at its own ``resolution`` (inverse of apply_intrinsics).

        Cameras without ``sensor_size`` use ``fovy`` (square pixels, centred principal point).
        """
        w, h = (int(v) for v in model.cam_resolution[camera_id])
        sw, sh = (float(v) for v in model.cam_sensorsize[camera_id])
        if sw > 0 and sh > 0:
            flx, fly, plx, ply = (float(v) for v in model.cam_intrinsic[camera_id])
            fx, fy = flx / sw * w, fly / sh * h
            cx, cy = (w - 1) / 2.0 - plx / sw * w, (h - 1) / 2.0 - ply / sh * h
        else:
            fy = h / (2.0 * math.tan(math.radians(float(model.cam_fovy[camera_id])) / 2.0))
            fx, cx, cy = fy, (w - 1) / 2.0, (h - 1) / 2.0
        return cls(w, h, fx, fy, cx, cy)

    @property
    def K(self) -> np.ndarray:
        """3x3 camera matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_optical: np.ndarray) -> np.ndarray:
        """(N, 3) points in the optical frame (m) -> (N, 2) pixel coordinates ``(u, v)``."""
        p = np.asarray(points_optical, dtype=float).reshape(-1, 3)
        return np.stack([self.fx * p[:, 0] / p[:, 2] + self.cx, self.fy * p[:, 1] / p[:, 2] + self.cy], axis=1)

    def rays_optical(self) -> np.ndarray:
        """(H, W, 3) ray directions in the optical frame with unit z: ``((u-cx)/fx, (v-cy)/fy, 1)``."""
        u = (np.arange(self.width, dtype=float) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=float) - self.cy) / self.fy
        rays = np.empty((self.height, self.width, 3))
        rays[..., 0] = u[None, :]
        rays[..., 1] = v[:, None]
        rays[..., 2] = 1.0
        return rays

    def calibration_fields(self) -> dict[str, Any]:
        """The calibration fields of a ROS ``sensor_msgs/CameraInfo`` (and of ``foxglove.CameraCalibration``,
        which has the same fields): ``distortion_model`` plumb_bob with zero distortion ``D`` (5), ``K`` (3x3),
        ``R`` (3x3, identity) and ``P`` (3x4, no stereo shift), row-major flat lists, pixels."""
        return {
            "distortion_model": "plumb_bob",
            "D": [0.0, 0.0, 0.0, 0.0, 0.0],
            "K": [self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0],
            "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "P": [self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
        }

    def camera_info_dict(self, frame_id: str = "camera_color_optical_frame", stamp_ns: int = 0) -> dict[str, Any]:
        """The intrinsics as a ROS ``sensor_msgs/CameraInfo`` dict (:meth:`calibration_fields`, no binning, no
        region of interest)."""
        return {
            "header": {"seq": 0, "stamp": {"secs": int(stamp_ns // 1_000_000_000),
                                           "nsecs": int(stamp_ns % 1_000_000_000)},
                       "frame_id": frame_id},
            "height": int(self.height),
            "width": int(self.width),
            **self.calibration_fields(),
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }


# --------------------------------------------------------------------------------------------------------
# Pose
# --------------------------------------------------------------------------------------------------------


def world_T_optical(model: mujoco.MjModel, data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """4x4 pose of camera ``camera_id``'s optical frame in the world, from ``data.cam_xpos`` / ``cam_xmat``.

    Needs ``mj_kinematics`` (or ``mj_forward``) to have run on ``data``.
    """
    if not 0 <= int(camera_id) < model.ncam:
        raise InputError(f"camera id {camera_id}: the model has {model.ncam} cameras")
    return world_T_optical_from_camera(data.cam_xpos[camera_id], data.cam_xmat[camera_id])


def look_at_world_R_optical(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Rotation of an optical frame at ``eye`` looking at ``target`` (z forward), image x horizontal
    (perpendicular to ``up``), image y (down) pointing against ``up``. Raises InputError if the view is along
    ``up``."""
    eye, target, up = (np.asarray(v, dtype=float) for v in (eye, target, up))
    z = target - eye
    if np.linalg.norm(z) < 1e-12:
        raise InputError(f"look-at target {target.tolist()} equals the eye")
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:
        raise InputError(f"look-at direction {z.tolist()} is parallel to up {up.tolist()}")
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def mujoco_camera_quat_wxyz(world_R_optical: np.ndarray) -> np.ndarray:
    """The MuJoCo camera orientation (quaternion **w x y z**) whose optical frame has rotation ``world_R_optical``."""
    return mat_to_quat_wxyz(np.asarray(world_R_optical, dtype=float) @ CAM_R_OPTICAL)


def camera_id(model: mujoco.MjModel, camera: int | str) -> int:
    """A camera's id from its name or id; InputError naming the camera if the model has none such."""
    if isinstance(camera, str):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            raise InputError(f"camera {camera!r}: not in the model")
        return cid
    cid = int(camera)
    if not 0 <= cid < model.ncam:
        raise InputError(f"camera id {camera}: the model has {model.ncam} cameras")
    return cid


# --------------------------------------------------------------------------------------------------------
# Point clouds from depth
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Cloud:
    """A back-projected depth image.

    ``points``: (N, 3) float64 world points (m), the valid pixels in row-major pixel order; ``colors``: (N, 3)
    uint8 or None; ``pixel_index``: (N,) flat pixel index ``v * W + u`` of each valid point; ``valid``: (H, W)
    bool. :meth:`organized` gives the (H, W, 3) image of points, NaN where the depth is invalid.
    """

    points: np.ndarray
    colors: np.ndarray | None
    pixel_index: np.ndarray
    valid: np.ndarray
    frame: str = "world"

    def __len__(self) -> int:
        return int(self.points.shape[0])

    @property
    def organized(self) -> np.ndarray:
        """(H, W, 3) float64 world points (m), NaN where the depth is invalid."""
        h, w = self.valid.shape
        org = np.full((h * w, 3), np.nan)
        org[self.pixel_index] = self.points
        return org.reshape(h, w, 3)


@functools.lru_cache(maxsize=8)
def _rays_optical_flat(intr: Intrinsics) -> np.ndarray:
    rays = intr.rays_optical().reshape(-1, 3)
    rays.setflags(write=False)
    return rays


def backproject(depth_m: np.ndarray, intr: Intrinsics, world_T_optical: np.ndarray,
                rgb: np.ndarray | None = None) -> Cloud:
    """Back-project a z-depth image (m, 0 or NaN = invalid) through ``intr`` into world points.

    ``p_world = world_T_optical @ (z (u - cx) / fx, z (v - cy) / fy, z, 1)``, for the valid pixels only.
    """
    depth = np.asarray(depth_m)
    if depth.shape != (intr.height, intr.width):
        raise InputError(f"depth image shape {depth.shape}: expected ({intr.height}, {intr.width})")
    if rgb is not None and np.asarray(rgb).shape[:2] != depth.shape:
        raise InputError(f"rgb image shape {np.asarray(rgb).shape}: does not match depth {depth.shape}")
    z = depth.reshape(-1)
    valid = np.isfinite(z) & (z > 0)
    flat = np.flatnonzero(valid)
    R, t = np.asarray(world_T_optical, dtype=np.float64)[:3, :3], np.asarray(world_T_optical, np.float64)[:3, 3]
    # p_world = R @ (z * ray) + t = z * (R @ ray) + t, with ray = ((u-cx)/fx, (v-cy)/fy, 1).
    pts = np.take(_rays_optical_flat(intr), flat, axis=0) @ R.T   # (take: row gathers 3-4x faster than [flat])
    pts *= z[flat].astype(np.float64)[:, None]
    pts += t
    cols = None if rgb is None else np.take(np.asarray(rgb, dtype=np.uint8).reshape(-1, 3), flat, axis=0)
    return Cloud(points=pts, colors=cols, pixel_index=flat, valid=valid.reshape(intr.height, intr.width))


# --------------------------------------------------------------------------------------------------------
# The D435 depth noise model
# --------------------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------------------
# Capture
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Capture:
    """One RGB-D frame of the wrist camera.

    ``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32 z-depth, 0 = no return; ``depth_mm`` (H, W) uint16,
    0 = no return; ``world_T_optical`` 4x4 (the pose the back-projection uses); ``noise`` describes the depth
    model that was applied (``{"enabled", "seed_state", ...}``); ``timings_s`` per stage.
    """

    rgb: np.ndarray
    depth_m: np.ndarray
    depth_mm: np.ndarray
    world_T_optical: np.ndarray
    intrinsics: Intrinsics
    noise: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    def cloud(self, with_color: bool = True) -> Cloud:
        """The frame's point cloud in the world frame."""
        return backproject(self.depth_m, self.intrinsics, self.world_T_optical,
                           self.rgb if with_color else None)


def gl_initialised() -> bool:
    """Whether this process holds OpenGL state that a forked child could not use: an EGL display set up by
    MuJoCo's EGL context class (the rig's cameras, ``mujoco.Renderer``) or by dm_control's renderer. The child
    would inherit the initialised display without the GL driver's threads (Mesa's rasteriser and shader-cache
    threads), and a render there could hang. Another ``MUJOCO_GL`` backend (GLFW, OSMesa) counts as initialised:
    there is no cheap check of its state."""
    if os.environ.get("MUJOCO_GL", "egl") != "egl":
        return True
    egl = sys.modules.get("mujoco.egl")
    if egl is not None and getattr(egl, "EGL_DISPLAY", None) is not None:
        return True
    return "dm_control._render.pyopengl.egl_renderer" in sys.modules


def _gl_context_class() -> type:
    """MuJoCo's GL context class; EGL when there is no display even if mujoco was imported before MUJOCO_GL."""
    from mujoco import gl_context

    cls = gl_context.GLContext
    if cls is None or (not os.environ.get("DISPLAY") and "glfw" in getattr(cls, "__module__", "")):
        os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
        from mujoco.egl import GLContext as cls  # noqa: N813
    return cls


def _linearise_textures(m: mujoco.MjModel) -> None:
    """The colour channels of the model's RGB and RGBA textures, in place, from sRGB to linear light."""
    lut = np.round(255.0 * srgb_to_linear(np.arange(256) / 255.0)).astype(np.uint8)
    for t in range(m.ntex):
        nc = int(m.tex_nchannel[t])
        if nc < 3:
            continue
        a = int(m.tex_adr[t])
        n = int(m.tex_width[t]) * int(m.tex_height[t])
        px = m.tex_data[a:a + n * nc].reshape(n, nc)
        px[:, :3] = lut[px[:, :3]]


def _group_mask(groups: Sequence[int]) -> np.ndarray:
    mask = np.zeros(6, np.uint8)
    for g in groups:
        if not 0 <= int(g) < 6:
            raise InputError(f"geom group {g}: expected 0..5")
        mask[int(g)] = 1
    return mask


class DepthCamera:
    """A simulated D435 on a MuJoCo camera: RGB + z-depth in one render pass, the noise model, point clouds.

    The GL context, ``MjrContext`` and ``MjvScene`` are created once and reused (headless EGL by default).
    One ``mjr_render`` serves both images: colour and the depth buffer are read from the same frame, the depth
    buffer is linearised to z-depth in metres. The scene is updated twice before it: one ``mjv_updateScene``
    leaves float32 traces (one ulp of depth, one level of colour) of the scene it updated before, so a
    render would depend on what the camera saw last (a resumed or moved campaign stream would then differ
    from an uninterrupted one); the second update of the same state gives the same scene whatever came
    before. Only geoms in ``visible_groups`` are seen (visual geoms; collision-only hulls live in group 3);
    sites, frames and the skybox are hidden.

    Colour is rendered in linear light and delivered in sRGB, as a colour camera does: the scene's colours (geom
    and material colours, and the textures when the GL context uploads them) are sRGB values, so they go into
    the render as linear light (:func:`srgb_to_linear`; the model's own arrays are restored right after), the
    lights add up linearly, and each 8-bit level read back is encoded to sRGB (:data:`SRGB_ENCODE_U8`). With the
    sRGB values multiplied by the light as they are, a side in 45% of the top's light showed 45% of its colour's
    value (a pink bottle dark maroon); in linear light it shows about 73% of it, as a camera would.
    The exposure is fixed: a white surface facing the scene's lights reads near full scale (the table top
    shows its own colour within a few percent; ``tests/test_colour_image.py``). Depth is untouched: the
    colours do not enter the depth buffer.

    With ``cfg.depth_backend == "raycast"`` depth comes from ``mj_multiRay`` instead (GL-free, the same
    z-depth; ``exclude_body`` may name one body whose geoms the rays ignore). RGB needs GL: ``capture(...,
    rgb=False)`` with the raycast backend never touches GL.

    The model's offscreen buffer and near clip plane are enlarged / lowered in place if the image size or
    ``cfg.min_range_m`` require it (visualisation fields only; physics are untouched).
    """

    def __init__(self, model: mujoco.MjModel, camera: int | str, cfg: CameraConfig,
                 visible_groups: Sequence[int] = DEFAULT_VISIBLE_GROUPS, shadows: bool = False,
                 exclude_body: int | str | None = None) -> None:
        cfg.validate()
        self.model = model
        self.cfg = cfg
        self.camera_id = camera_id(model, camera)
        self.intrinsics = Intrinsics.from_config(cfg)
        rendered = Intrinsics.from_model(model, self.camera_id)
        if (rendered.width, rendered.height) != (self.intrinsics.width, self.intrinsics.height) or not np.allclose(
                rendered.K, self.intrinsics.K, atol=1e-3):
            raise InputError(f"camera {camera!r}: model intrinsics {rendered} differ from the configuration "
                             f"{self.intrinsics}; build the camera with rig.sensing.camera.apply_intrinsics")
        self.visible_groups = tuple(int(g) for g in visible_groups)
        self._geomgroup = _group_mask(self.visible_groups)
        self.shadows = bool(shadows)
        if exclude_body is None:
            self.exclude_body = -1
        elif isinstance(exclude_body, str):
            self.exclude_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, exclude_body)
            if self.exclude_body < 0:
                raise InputError(f"body {exclude_body!r}: not in the model")
        else:
            self.exclude_body = int(exclude_body)
        self._rays_optical = self.intrinsics.rays_optical().reshape(-1, 3)
        self._gl = None
        self._con = None
        self._scn = None
        self._opt = None

    # -- GL ------------------------------------------------------------------------------------------------
    def _ensure_gl(self) -> None:
        if self._con is not None:
            return
        m, w, h = self.model, self.intrinsics.width, self.intrinsics.height
        m.vis.global_.offwidth = max(int(m.vis.global_.offwidth), w)
        m.vis.global_.offheight = max(int(m.vis.global_.offheight), h)
        near = float(m.vis.map.znear) * float(m.stat.extent)
        if near > 0.5 * self.cfg.min_range_m:
            m.vis.map.znear = 0.5 * self.cfg.min_range_m / float(m.stat.extent)
        far = float(m.vis.map.zfar) * float(m.stat.extent)
        if far < 1.5 * self.cfg.max_range_m:
            m.vis.map.zfar = 1.5 * self.cfg.max_range_m / float(m.stat.extent)
        self._gl = _gl_context_class()(w, h)
        self._gl.make_current()
        # No multisampling: a resolved multisample depth buffer holds one sub-pixel sample, which biases depth
        # on slanted surfaces and mixes foreground and background depth at edges. The context reads the
        # sample count from the model when it is made; the model's own setting is restored right after.
        samples = int(m.vis.quality.offsamples)
        m.vis.quality.offsamples = 0
        textures = m.tex_data.copy()
        try:
            _linearise_textures(m)          # uploaded once, here: the textures in linear light (class docstring)
            self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        finally:
            m.vis.quality.offsamples = samples
            m.tex_data[:] = textures
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scn = mujoco.MjvScene(m, maxgeom=max(1000, 2 * m.ngeom + 100))
        self._scn.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._scn.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._scn.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self.shadows
        self._opt = mujoco.MjvOption()
        self._opt.geomgroup[:] = self._geomgroup
        self._opt.sitegroup[:] = 0
        self._opt.tendongroup[:] = 0
        self._opt.flexgroup[:] = 0
        self._opt.skingroup[:] = 0
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = self.camera_id
        self._rect = mujoco.MjrRect(0, 0, w, h)
        self._rgb_buf = np.empty((h, w, 3), np.uint8)
        # a geom of MuJoCo's default colour with a material shows the material's colour: kept as it is
        self._geom_keeps_rgba = (m.geom_matid >= 0) & np.all(m.geom_rgba == np.float32([0.5, 0.5, 0.5, 1.0]), axis=1)
        self._depth_buf = np.empty((h, w), np.float32)

    def close(self) -> None:
        """Free the GL resources (also done when the object is collected)."""
        if self._con is not None:
            if self._gl is not None:
                self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None

    def __del__(self) -> None:  # pragma: no cover - interpreter shutdown order varies
        try:
            self.close()
        except Exception:
            pass

    def render(self, data: mujoco.MjData, depth: bool = True, rgb: bool = True
               ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """Render the ideal images: (rgb uint8 HxWx3 or None, z-depth float32 HxW in m, 0 = no return, or None)."""
        self._ensure_gl()
        self._gl.make_current()
        m = self.model
        geom_rgba, mat_rgba = m.geom_rgba.copy(), m.mat_rgba.copy()
        try:                    # the scene takes its colours in linear light (class docstring)
            m.geom_rgba[:, :3] = np.where(self._geom_keeps_rgba[:, None], geom_rgba[:, :3],
                                          srgb_to_linear(geom_rgba[:, :3]))
            m.mat_rgba[:, :3] = srgb_to_linear(mat_rgba[:, :3])
            for _ in range(2):  # twice: the second update does not depend on the scene before (class docstring)
                mujoco.mjv_updateScene(m, data, self._opt, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL.value,
                                       self._scn)
        finally:
            m.geom_rgba[:], m.mat_rgba[:] = geom_rgba, mat_rgba
        mujoco.mjr_render(self._rect, self._scn, self._con)
        mujoco.mjr_readPixels(self._rgb_buf if rgb else None, self._depth_buf if depth else None,
                              self._rect, self._con)
        out_rgb = SRGB_ENCODE_U8[np.flipud(self._rgb_buf)] if rgb else None      # linear light -> sRGB
        out_depth = None
        if depth:
            extent = float(m.stat.extent)
            # Clip planes as the GL projection holds them (float32).
            n = float(np.float32(float(m.vis.map.znear) * extent))
            f = float(np.float32(float(m.vis.map.zfar) * extent))
            # MuJoCo renders with reverse Z: window depth d = 1 at the near plane, 0 at the far plane and where
            # nothing was drawn; inverting the perspective map gives z = n f / (n + d (f - n)).
            d = np.flipud(self._depth_buf).astype(np.float64)
            z = (n * f) / (n + d * (f - n))
            z[d <= 0.0] = 0.0
            out_depth = z.astype(np.float32)
        return out_rgb, out_depth

    def raycast(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """Ideal z-depth and geom ids by ``mj_multiRay`` from the camera centre, GL-free.

        Returns (depth float32 HxW in m, 0 = no return; geom id int32 HxW, -1 = no return). Rays have unit
        optical z-component, so ``mj_multiRay``'s distance (in multiples of the ray vector) is the z-depth
        itself. Same geom groups as the renderer; the geoms of ``exclude_body`` are skipped. The geom ids are
        a ground-truth segmentation of the ideal image.
        """
        T = world_T_optical(self.model, data, self.camera_id)
        vec = self._rays_optical @ T[:3, :3].T
        n = vec.shape[0]
        dist = np.empty(n)
        geomid = np.empty(n, np.int32)
        mujoco.mj_multiRay(self.model, data, np.ascontiguousarray(T[:3, 3]), vec.reshape(-1), self._geomgroup,
                           True, self.exclude_body, geomid, dist, None, n, float(self.cfg.max_range_m) * 2.0)
        dist[geomid < 0] = 0.0
        shape = (self.intrinsics.height, self.intrinsics.width)
        return dist.reshape(shape).astype(np.float32), geomid.reshape(shape)

    def raycast_depth(self, data: mujoco.MjData) -> np.ndarray:
        """Ideal z-depth (float32 HxW, m, 0 = no return) by ``mj_multiRay``; see :meth:`raycast`."""
        return self.raycast(data)[0]

    def capture(self, data: mujoco.MjData, rng: np.random.Generator | None = None, rgb: bool = True,
                stereo: StereoErrors | None = None) -> Capture:
        """One frame: ideal images, then the D435 noise model (if ``cfg.noise``; draws from ``rng``; the stereo
        errors ``stereo`` on top).

        ``data`` must have had ``mj_forward`` / ``mj_kinematics`` run. ``rng`` is required when noise is on.
        With ``rgb=False`` no colour image is rendered (``Capture.rgb`` is then all zeros).
        """
        if self.cfg.noise and rng is None:
            raise InputError("camera noise is on: pass a numpy Generator (rng) to capture()")
        t0 = time.perf_counter()
        if self.cfg.depth_backend == "raycast":
            image = self.render(data, depth=False)[0] if rgb else None
            t1 = time.perf_counter()
            ideal = self.raycast_depth(data)
        else:
            image, ideal = self.render(data, depth=True, rgb=rgb)
            t1 = time.perf_counter()
        t2 = time.perf_counter()
        noise_info: dict[str, Any] = {"enabled": bool(self.cfg.noise), "model": "d435_axial_edge_range"}
        if self.cfg.noise:
            noise_info["rng_state"] = rng.bit_generator.state
        depth = apply_depth_noise(ideal, self.cfg, rng if rng is not None else np.random.default_rng(0), stereo)
        t3 = time.perf_counter()
        if image is None:
            image = np.zeros((self.intrinsics.height, self.intrinsics.width, 3), np.uint8)
        return Capture(rgb=image, depth_m=depth, depth_mm=depth_to_mm(depth),
                       world_T_optical=world_T_optical(self.model, data, self.camera_id),
                       intrinsics=self.intrinsics, noise=noise_info,
                       timings_s={"render_s": t1 - t0, "raycast_s": t2 - t1, "noise_s": t3 - t2})
