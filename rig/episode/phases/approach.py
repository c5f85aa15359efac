"""Phase ``approach``: a collision-checked joint motion to the pre-grasp pose, 10 cm back along the approach
(facts §1), then the planned straight tcp line in to the grasp pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext
from rig.episode.phase import PhaseResult
from rig.episode.phases.select import SelectResult
from rig.episode.record import RecordFields
from rig.frames import pose_dict
from rig.robot.moves import move_via
from rig.robot.planning import APPROACH_SPEED_M_S

NAME = "approach"


@dataclass(frozen=True)
class ApproachResult(PhaseResult):
    world_T_flange: np.ndarray       # the UR5 tool flange at the grasp (the record's robot_pose)
    message: str = "at the grasp pose"
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return RecordFields(robot_pose=pose_dict(self.world_T_flange))


def run(ctx: EpisodeContext) -> ApproachResult:
    rig = ctx.rig
    sel = ctx.result(SelectResult)
    plan = sel.plan
    move_via(rig.arm, rig.free_space, list(plan.via) + [plan.q_pre], ctx.config.physics.kinematic_free_moves)
    # the line planned from the pre-grasp reference, which is exactly where the joint move ended (the arm
    # refusing it is a MotionError: the runner records "approach: <why>")
    rig.arm.move_linear(sel.world_T_grasp, speed_m_s=APPROACH_SPEED_M_S, path=plan.line)
    sc = rig.scene
    return ApproachResult(world_T_flange=sc.world_T_site(sc.flange_site_id))
