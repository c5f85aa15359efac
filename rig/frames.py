"""Rigid transforms with explicit frames and quaternion orders.

Conventions (one place for the whole project):
- A transform ``a_T_b`` is a 4x4 homogeneous matrix that maps coordinates in frame ``b`` to frame ``a``:
  ``p_a = a_T_b @ p_b``. Compose as ``a_T_c = a_T_b @ b_T_c``.
- Inside the project quaternions are MuJoCo order **w x y z** (``quat_wxyz``). At every outside boundary
  (command line, JSON records, MCAP/Foxglove, the exported dataset) they are ROS order **x y z w**
  (``quat_xyzw``). Convert only with the functions here.
- Camera frames: a MuJoCo camera (``data.cam_xpos`` / ``data.cam_xmat``) looks along its -z with x right and
  y up; the optical frame (ROS ``camera_color_optical_frame``, OpenCV) looks along +z with x right and y down;
  ROS ``camera_link`` has x forward, y left, z up. :data:`CAM_R_OPTICAL` and :data:`OPTICAL_R_CAMERA_LINK` are
  the only definitions of these conventions, :func:`world_T_optical_from_camera` the only conversion.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from rig.errors import InputError

#: ``cam_R_optical``: the optical frame (z forward, y down) in a MuJoCo camera's frame (-z forward, y up), a
#: half turn about x.
CAM_R_OPTICAL = np.diag([1.0, -1.0, -1.0])
#: ``optical_R_camera_link``: ROS ``camera_link`` (x forward, y left, z up) in the optical frame (columns: the
#: link axes in optical coordinates).
OPTICAL_R_CAMERA_LINK = np.array([[0.0, -1.0, 0.0],
                                  [0.0, 0.0, -1.0],
                                  [1.0, 0.0, 0.0]])


def wxyz_to_xyzw(q_wxyz) -> np.ndarray:
    q = np.asarray(q_wxyz, dtype=float)
    return np.concatenate([q[..., 1:4], q[..., 0:1]], axis=-1)


def xyzw_to_wxyz(q_xyzw) -> np.ndarray:
    q = np.asarray(q_xyzw, dtype=float)
    return np.concatenate([q[..., 3:4], q[..., 0:3]], axis=-1)


def mat_to_quat_wxyz(R) -> np.ndarray:
    """Rotation matrix (3x3) -> unit quaternion w x y z with w >= 0."""
    q = xyzw_to_wxyz(Rotation.from_matrix(np.asarray(R, dtype=float)).as_quat())
    if q.ndim == 1:
        return q if q[0] >= 0 else -q
    return np.where(q[..., :1] < 0, -q, q)


def mat_to_quat_wxyz_mujoco(R) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4) w x y z with w >= 0, by ``mju_mat2Quat``.

    The episode files' poses (``/tf`` camera, ``/grasp/candidates``, ``/grasp/selected``) are converted with
    this one. It and :func:`mat_to_quat_wxyz` (SciPy; records and model building) agree to about 1e-15 but not
    bit for bit (in most rotations the last bit of a component differs), so the two stay apart: the behaviour
    fingerprint (tests/test_golden.py) holds the exact payloads of the one and the exact records of the other.
    """
    import mujoco

    R = np.asarray(R, dtype=float)
    flat = np.ascontiguousarray(R).reshape(-1, 9)
    q = np.empty((len(flat), 4))
    for i, r in enumerate(flat):
        mujoco.mju_mat2Quat(q[i], r)
    q = np.where(q[:, :1] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,))


def quat_mul_wxyz(a, b) -> np.ndarray:
    """Hamilton products ``a * b`` of quaternions (..., 4), w x y z (broadcast)."""
    aw, ax, ay, az = np.moveaxis(np.asarray(a, dtype=float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, dtype=float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_rotate_wxyz(q, v) -> np.ndarray:
    """Vectors ``v`` (..., 3) rotated by unit quaternions ``q`` (..., 4), w x y z (broadcast)."""
    q = np.asarray(q, dtype=float)
    w = q[..., :1]
    u = q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_wxyz_to_mat(q_wxyz) -> np.ndarray:
    return Rotation.from_quat(wxyz_to_xyzw(q_wxyz)).as_matrix()


def make_T(R=None, p=None) -> np.ndarray:
    """4x4 transform from a rotation matrix and a translation (metres)."""
    T = np.eye(4)
    if R is not None:
        T[:3, :3] = R
    if p is not None:
        T[:3, 3] = p
    return T


def T_from_pos_quat_wxyz(p, q_wxyz) -> np.ndarray:
    return make_T(quat_wxyz_to_mat(q_wxyz), p)


def T_from_pos_quat_xyzw(p, q_xyzw) -> np.ndarray:
    return make_T(Rotation.from_quat(np.asarray(q_xyzw, dtype=float)).as_matrix(), p)


def world_T_optical_from_camera(cam_xpos, cam_xmat) -> np.ndarray:
    """``world_T_optical`` (4x4, metres) of a MuJoCo camera from its ``data.cam_xpos`` (3,) and ``data.cam_xmat``
    (9,) or (3, 3): the camera's rotation times :data:`CAM_R_OPTICAL`, the same origin."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(cam_xmat, dtype=float).reshape(3, 3) @ CAM_R_OPTICAL
    T[:3, 3] = np.asarray(cam_xpos, dtype=float)
    return T


def T_inv(T) -> np.ndarray:
    R, p = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ p)


def pose_dict(T) -> dict:
    """The outside form of a pose: ``{"position": [x, y, z], "orientation": [x, y, z, w]}``."""
    q = wxyz_to_xyzw(mat_to_quat_wxyz(T[:3, :3]))
    return {"position": [float(v) for v in T[:3, 3]], "orientation": [float(v) for v in q]}


def T_from_pose_dict(d: dict) -> np.ndarray:
    return T_from_pos_quat_xyzw(d["position"], d["orientation"])


def parse_pose(text: str, what: str = "pose") -> np.ndarray:
    """Parse ``"x y z qx qy qz qw"`` (metres, ROS quaternion order) into a 4x4 transform.

    Raises InputError on a malformed pose: not 7 numbers, a non-finite value or a quaternion far from unit
    norm (a norm outside [0.9, 1.1] is taken as a typo, not normalised silently).
    """
    parts = text.replace(",", " ").split()
    try:
        vals = [float(v) for v in parts]
    except ValueError:
        raise InputError(f"{what} {text!r}: expected 7 numbers 'x y z qx qy qz qw'") from None
    if len(vals) != 7:
        raise InputError(f"{what} {text!r}: expected 7 numbers 'x y z qx qy qz qw', got {len(vals)}")
    if not all(math.isfinite(v) for v in vals):
        raise InputError(f"{what} {text!r}: not all values are finite")
    q = np.array(vals[3:])
    n = float(np.linalg.norm(q))
    if not 0.9 <= n <= 1.1:
        raise InputError(f"{what} {text!r}: quaternion norm {n:.3f} is not ~1 (order is x y z w)")
    return T_from_pos_quat_xyzw(vals[:3], q / n)


def rotation_angle_deg(R) -> float:
    """Angle of a rotation matrix, degrees."""
    c = (np.trace(R) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))
