"""The pinhole model of the wrist camera: intrinsics, the optical frame's pose, and back-projection of depth.

Frames:

- MuJoCo camera frame (``cam``): looks along -z, x right, y up (``data.cam_xpos`` / ``data.cam_xmat``).
- Optical frame (``optical``, ROS/OpenCV): z forward, x right, y down. ``cam_R_optical = diag(1, -1, -1)``
  (:data:`rig.frames.CAM_R_OPTICAL`, the one definition).
- Images: row 0 at the top, pixel ``(u, v)`` = (column, row) with pixel centres at integer coordinates
  (OpenCV convention), so a point ``p_optical`` lands at ``u = fx x / z + cx``, ``v = fy y / z + cy``.

Depth images hold z-depth along the optical axis (not the distance along the ray), in metres; 0 or NaN = no
return. The renderer and the depth noise model are in :mod:`rig.sensing.camera` and :mod:`rig.sensing.depth_noise`.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import Any

import numpy as np

# the same GL default as rig.sensing.camera, for a process that imports this module before mujoco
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
