"""Published limits of the real hardware: the one place the code reads them from.

These are datasheet numbers (docs/facts.md §3, §4), not model geometry: the configuration validates its
ranges against them, the controllers clip to them. The geometry (stroke, grasp-frame offset, pad size, the
home pose) lives in the MJCF files and is read from the compiled model (:mod:`rig.model.scene`,
:class:`rig.robot.gripper.GripperGeometry`).
"""

from __future__ import annotations

import math

# UR5 (CB3), facts §3
UR5_MAX_JOINT_SPEED_RAD_S = math.radians(180.0)   # every joint
URSCRIPT_MOVEJ_SPEED_RAD_S = 1.05                 # movej defaults
URSCRIPT_MOVEJ_ACCEL_RAD_S2 = 1.4
URSCRIPT_MOVEL_ACCEL_M_S2 = 1.2                   # movel default acceleration
# MoveIt through ur_robot_driver (the same author's 2021 UR5 + 2F-85 collection code, ROS Melodic): default
# velocity and acceleration scaling 1.0 on ur5_moveit_config's wrist joint limits (joint_limits.yaml), facts §3
MOVEIT_WRIST_SPEED_RAD_S = 3.2
MOVEIT_WRIST_ACCEL_RAD_S2 = 3.2

# Robotiq 2F-85, facts §4
GRIP_FORCE_RANGE_N = (20.0, 235.0)                # force setting
GRIP_SPEED_RANGE_MM_S = (20.0, 150.0)             # finger speed setting
REGISTER_RANGE = (0.0, 255.0)                     # position / speed / force request scale
REAL_RIG_FORCE_REGISTER = 150.0                   # the real rig's force request (of 255)


def force_for_register(register: float) -> float:
    """The grip force (N) of a force request on the 0..255 scale, taken as linear over 20..235 N.

    The manual gives the range, not the mapping: linear is an assumption (facts §4)."""
    lo, hi = GRIP_FORCE_RANGE_N
    return lo + float(register) / REGISTER_RANGE[1] * (hi - lo)
