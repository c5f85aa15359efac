"""The rendered test scene of the camera and cloud tests: a box on a table plane, seen by an oblique camera,
and a camera 0.5 m straight above bare table."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

import rig  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from rig.config import CameraConfig
from rig.model.objects import attach_object, box_object
from rig.sensing.pinhole import apply_intrinsics, look_at_world_R_optical, mujoco_camera_quat_wxyz

BOX_SIZE_M = (0.06, 0.09, 0.12)
BOX_POS_M = (-0.5, 0.03, 0.0)
EYE_M = (-0.30, 0.16, 0.42)
BOX_YAW_DEG = float(np.degrees(np.arctan2(BOX_POS_M[1] - EYE_M[1], BOX_POS_M[0] - EYE_M[0]))) + 45.0
TOP_HEIGHT_M = 0.5


def box_scene(cfg: CameraConfig, collision_only_plate: bool = False) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Cameras ``oblique`` (looking at the box) and ``top`` (on body ``mount``, over bare table)."""
    s = mujoco.MjSpec()
    s.worldbody.add_geom(name="table", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01], rgba=[.6, .6, .6, 1])
    body = attach_object(s, box_object(BOX_SIZE_M), pos=BOX_POS_M)
    q = Rotation.from_euler("z", BOX_YAW_DEG, degrees=True).as_quat()
    body.quat = [q[3], q[0], q[1], q[2]]
    s.worldbody.add_light(pos=[-0.5, 0, 1.5], dir=[0, 0, -1])
    R = look_at_world_R_optical(EYE_M, (BOX_POS_M[0], BOX_POS_M[1], 0.05))
    apply_intrinsics(s.worldbody.add_camera(name="oblique", pos=list(EYE_M), quat=list(mujoco_camera_quat_wxyz(R))),
                     cfg)
    mount = s.worldbody.add_body(name="mount", pos=[-0.5, -0.3, TOP_HEIGHT_M])
    apply_intrinsics(mount.add_camera(name="top"), cfg)
    if collision_only_plate:
        mount.add_geom(name="plate", type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.05, 0.05, 0.002], pos=[0, 0, -0.25],
                       group=3)
    m = s.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    return m, d
