"""Grasp motion planning: is a grasp executable from here, and by which collision-free route.

The real rig planned with MoveIt and rejected grasps it could not plan; this planner does the same with the
rig's own kinematics (:class:`rig.robot.arm.Arm`) and collision checks (:class:`rig.robot.clearance.
ClearanceChecker`, robot against table and object). A grasp ``world_T_grasp`` (tcp frame, base_link) is
executable when (in this order; the first failure is the reason):

1. the hand at the pre-grasp pose (``pregrasp_offset_m`` back along the approach, facts §1) stays above the
   table (an approximate hand box, :meth:`GraspPlanner.hand_above_table`);
2. the pre-grasp and the grasp are reachable by IK (the pre-grasp with every joint the nearest turn to the
   home pose where that stays inside the limits: short moves, room for the wrist shake);
3. the straight approach does not need a wrist swing (no joint turns more than 60 deg);
4. the pre-grasp configuration touches neither table nor object;
5. the straight tcp line from the pre-grasp to the grasp is followable (:meth:`Arm.plan_linear`);
6. a clear joint route to the pre-grasp exists: direct, through the home pose, or through a high waypoint over
   tall objects.

Collisions are checked against the planning scene (:mod:`rig.robot.clearance`): by default what the robot
perceived (the table and the scanned cloud, never the true object), as the real rig's planner only knew what
its camera had seen.

Units: rad, m, s. Poses are 4x4 ``world_T_frame`` in base_link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from rig.config import Config
from rig.frames import make_T
from rig.model.scene import Scene, build_spec, quiet_mujoco
from rig.robot.arm import Arm, JointPath
from rig.robot.clearance import ClearanceChecker, add_obstacle_spheres
from rig.robot.gripper import GripperGeometry

APPROACH_SPEED_M_S = 0.15            # straight approach from the pre-grasp
MAX_APPROACH_JOINT_TURN_RAD = math.radians(60.0)
HIGH_WAYPOINT_M = (-0.3, 0.0, 0.6)   # tcp 0.6 m above the table near the robot, approach pointing down


@dataclass(frozen=True)
class GraspPlan:
    """How to execute one grasp: joint waypoints before the pre-grasp, the pre-grasp and grasp configurations
    (rad), and the straight approach line as a joint path."""

    via: list[np.ndarray]
    q_pre: np.ndarray
    q_grasp: np.ndarray
    line: JointPath


class GraspPlanner:
    """Plans grasps and repositioning routes for one scene (its object at its current pose)."""

    def __init__(self, scene: Scene, arm: Arm, config: Config):
        self.scene = scene
        self.arm = arm
        self.config = config
        if config.protocol.planning_scene == "true":
            self.clearance = ClearanceChecker(scene.model, scene.arm_qpos_adr, scene.data, scene.object_body_id)
        else:
            spec = build_spec(config, None, customize=add_obstacle_spheres)
            with quiet_mujoco():
                model = spec.compile()
            self.clearance = ClearanceChecker(model, scene.arm_qpos_adr)
        self.tcp_from_base_m = GripperGeometry.from_model(scene.model).tcp_from_base_m
        down = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        self.q_high = arm.ik(make_T(down, HIGH_WAYPOINT_M), q_init=scene.home_qpos)
        self.last_failure: str | None = None

    def perceive(self, points_m: np.ndarray | None) -> None:
        """What the planner knows of the object from now on: the scanned points ((N, 3), believed world frame),
        or None (nothing seen yet). The oracle planning scene ignores it."""
        if self.config.protocol.planning_scene == "perceived":
            self.clearance.set_obstacles(points_m)

    def pregrasp(self, world_T_grasp: np.ndarray) -> np.ndarray:
        """The pre-grasp pose: ``pregrasp_offset_m`` back along the grasp's approach (+x)."""
        approach = world_T_grasp[:3, 0]
        return make_T(world_T_grasp[:3, :3],
                      world_T_grasp[:3, 3] - self.config.protocol.pregrasp_offset_m * approach)

    def hand_above_table(self, world_T_tcp: np.ndarray, clearance_m: float = 0.005) -> bool:
        """The gripper's body and fingers at this tcp pose stay above the table top (approximate hand box:
        from the gripper base to the fingertips along x, the hand height plus 2 cm along y, the outer
        diameter along z)."""
        c = self.config.candidates
        xs = (-self.tcp_from_base_m, c.tcp_behind_tips_m)
        ys = (-c.hand_height_m / 2 - 0.02, c.hand_height_m / 2 + 0.02)
        zs = (-c.hand_outer_diameter_m / 2, c.hand_outer_diameter_m / 2)
        pts = np.array([[x, y, z, 1.0] for x in xs for y in ys for z in zs])
        w = (world_T_tcp @ pts.T).T
        return bool(w[:, 2].min() > clearance_m)

    def plan(self, world_T_grasp: np.ndarray, q_from: np.ndarray) -> GraspPlan | None:
        """A collision-checked plan to the grasp from ``q_from``, or None with the reason in ``last_failure``
        (module docstring)."""
        world_T_grasp = np.asarray(world_T_grasp, float)
        pre = self.pregrasp(world_T_grasp)
        self.last_failure = None

        def fail(why: str) -> GraspPlan | None:
            """No plan (None), ``why`` kept in ``last_failure``."""
            self.last_failure = why
            return None

        if not self.hand_above_table(pre):
            return fail("pre-grasp hand in the table")
        home = self.scene.home_qpos
        q_pre = self.arm.ik(pre, q_init=home)
        if q_pre is None:
            return fail("pre-grasp unreachable (IK)")
        wrapped = q_pre - 2.0 * math.pi * np.round((q_pre - home) / (2.0 * math.pi))
        if self.arm.within_limits(wrapped):
            q_pre = wrapped
        q_grasp = self.arm.ik(world_T_grasp, q_init=q_pre)
        if q_grasp is None:
            return fail("grasp unreachable (IK)")
        if np.max(np.abs(q_grasp - q_pre)) > MAX_APPROACH_JOINT_TURN_RAD:
            return fail("the approach needs a wrist swing")
        if not self.clearance.config_clear(q_pre):
            return fail("the pre-grasp pose collides")
        line = self.arm.plan_linear(world_T_grasp, speed_m_s=APPROACH_SPEED_M_S, q_start=q_pre)
        if line is None:
            return fail("the approach line is not followable")
        via = self.route(q_from, q_pre)
        if via is None:
            return fail("no collision-free path to the pre-grasp")
        return GraspPlan(via=via, q_pre=q_pre, q_grasp=q_grasp, line=line)

    def route(self, q_from: np.ndarray, q_to: np.ndarray) -> list[np.ndarray] | None:
        """Waypoints before ``q_to`` of a collision-free joint route: none (direct), through the home pose, or
        through the high waypoint (over tall objects); None when all three are blocked."""
        clear = self.clearance.path_clear
        if clear(q_from, q_to):
            return []
        for q_via in (self.scene.home_qpos, self.q_high):
            if q_via is not None and clear(q_from, q_via) and clear(q_via, q_to):
                return [q_via]
        return None

    def elbow_delta_pointing_down(self, min_tcp_z_m: float = 0.12) -> float:
        """The elbow rotation (rad, within +-90 deg) that best points the approach axis down (preset web),
        keeping the tcp at least ``min_tcp_z_m`` above the table."""
        q = self.arm.q_ref()
        j = self.scene.arm_joint_names.index("elbow_joint")
        best, best_dot = 0.0, -2.0
        for delta in np.radians(np.arange(-90.0, 90.1, 1.0)):
            qq = q.copy()
            qq[j] += delta
            if not self.arm.within_limits(qq):
                continue
            T = self.arm.fk(qq)["tcp"]
            dot = -float(T[2, 0])   # approach . (0, 0, -1)
            if T[2, 3] >= min_tcp_z_m and dot > best_dot + 1e-9:
                best, best_dot = float(delta), dot
        return best
