"""What one real rig gets wrong for a whole campaign: its hand-eye calibration, its arm's kinematics, its
camera unit's depth bias (docs/reality_gap.md, "Perception").

The rig perceives and plans with *believed* transforms and the physics runs the *true* ones:

- **Hand-eye calibration.** The planner believes the camera's optical frame sits at ``tcp_T_optical`` (the
  model's mount) composed with a small error ``optical_T_believed`` (a rotation vector and a translation in
  the optical frame). The cloud is back-projected from the believed pose.
- **Arm kinematics.** The true UR5 differs from the nominal model the IK and the planner use (``ur5.xml``):
  each link frame is offset by a few tenths of a millimetre and each joint's zero by a few hundredths of a
  degree. :func:`apply_kinematic_errors` builds these into the physics model; the arm's own kinematic model
  stays nominal, as the real controller's and the planner's did. The error a grasp sees is the difference
  between the errors at the scan and at the grasp configurations.
- **Disparity bias.** The D435 unit's depth has a constant disparity offset (px): ``Z' = f B / (f B / Z + d)``,
  an error that grows with ``Z^2`` (the datasheet's "<2% at 2 m").

All come from one draw per campaign seed (``calibration_seed``), so every episode of a campaign sees the same
rig and a replay rebuilds it. Angles are radians inside, degrees in the record.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from rig.config import ErrorsConfig
from rig.frames import make_T

UR5_LINKS = ("shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link", "wrist_3_link")
_DRAW_TAG = 0xCA1B   # keeps the calibration stream apart from the episode seeds of the same campaign seed


@dataclass(frozen=True)
class Calibration:
    """One rig's errors. ``optical_T_believed``: the believed optical frame expressed in the true one."""

    seed: int
    hand_eye_translation_m: np.ndarray   # (3,) optical frame
    hand_eye_rotvec_rad: np.ndarray      # (3,) optical frame
    link_offsets_m: np.ndarray           # (6, 3) each UR5 link's frame offset, in its parent's frame
    joint_offsets_rad: np.ndarray        # (6,) each joint's zero offset (true angle = measured + offset)
    disparity_bias_px: float

    @property
    def optical_T_believed(self) -> np.ndarray:
        return make_T(Rotation.from_rotvec(self.hand_eye_rotvec_rad).as_matrix(), self.hand_eye_translation_m)

    @property
    def any(self) -> bool:
        return bool(np.any(self.hand_eye_translation_m) or np.any(self.hand_eye_rotvec_rad)
                    or np.any(self.link_offsets_m) or np.any(self.joint_offsets_rad) or self.disparity_bias_px)

    def to_json(self) -> dict:
        """The draws, for the episode record (mm and degrees)."""
        return {"seed": int(self.seed),
                "hand_eye_translation_mm": [round(1000 * float(v), 4) for v in self.hand_eye_translation_m],
                "hand_eye_rotation_deg": [round(math.degrees(float(v)), 5) for v in self.hand_eye_rotvec_rad],
                "link_offsets_mm": [[round(1000 * float(v), 4) for v in row] for row in self.link_offsets_m],
                "joint_offsets_deg": [round(math.degrees(float(v)), 5) for v in self.joint_offsets_rad],
                "disparity_bias_px": round(float(self.disparity_bias_px), 5)}


def draw_calibration(seed: int, errors: ErrorsConfig) -> Calibration:
    """The errors of the rig of calibration seed ``seed`` (normally the campaign seed).

    Each vector's components are normal with the sigma that gives the configured RMS (a 3-vector with RMS norm
    ``r`` has sigma ``r / sqrt(3)`` per component); every draw comes from one generator of ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), _DRAW_TAG]))
    s3 = 1.0 / math.sqrt(3.0)
    t = rng.normal(0.0, 1.0, 3) * errors.hand_eye_translation_mm * 1e-3 * s3
    r = rng.normal(0.0, 1.0, 3) * math.radians(errors.hand_eye_rotation_deg) * s3
    links = rng.normal(0.0, 1.0, (6, 3)) * errors.link_offset_mm * 1e-3
    joints = rng.normal(0.0, 1.0, 6) * math.radians(errors.joint_offset_deg)
    bias = float(rng.normal(0.0, 1.0) * errors.disparity_bias_px)
    return Calibration(seed=int(seed), hand_eye_translation_m=t, hand_eye_rotvec_rad=r, link_offsets_m=links,
                       joint_offsets_rad=joints, disparity_bias_px=bias)


def apply_kinematic_errors(model: mujoco.MjModel, calib: Calibration) -> None:
    """Build the arm's kinematic errors into ``model`` (in place, once): each UR5 link frame moved by its
    offset, and turned about its joint's axis by the joint's zero offset."""
    for name, dp, dq in zip(UR5_LINKS, calib.link_offsets_m, calib.joint_offsets_rad):
        b = model.body(name).id
        model.body_pos[b] += dp
        j = int(model.body_jntadr[b])
        axis = np.asarray(model.jnt_axis[j], float)
        turn = np.empty(4)
        mujoco.mju_axisAngle2Quat(turn, axis, float(dq))
        q = np.empty(4)
        mujoco.mju_mulQuat(q, np.asarray(model.body_quat[b], float), turn)
        model.body_quat[b] = q / np.linalg.norm(q)
