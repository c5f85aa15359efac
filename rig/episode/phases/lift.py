"""Phase ``lift``: a straight vertical tcp line up by ``lift_height_m``, a short settle, and the success
label (:mod:`rig.episode.labels`): the object was lifted off the table (judged after the lift) and is still held.
Preset ``web`` (the dataset page's variant, facts §1): after the lift the elbow turns so that the gripper points
down, and the object must still be held there."""

from __future__ import annotations

from dataclasses import dataclass

from rig.config import shake_rates_rad
from rig.episode.context import EpisodeContext
from rig.episode.labels import MIN_GAP_M, MIN_RISE_M, held, touches_table
from rig.episode.phase import PhaseResult
from rig.episode.record import RecordFields

NAME = "lift"
LIFT_SPEED_M_S = 0.25      # vertical lift to the test height
SETTLE_S = 0.2             # let the load settle in the grip


@dataclass(frozen=True)
class LiftResult(PhaseResult):
    success: bool
    rise_m: float                    # how far the object's centre of mass rose
    held: bool
    object_detected: bool            # the real gripper's status bit, after the lift
    message: str = ""

    @property
    def ends_episode(self) -> bool:
        return not self.success      # no stability test after a failure

    def record_fields(self) -> RecordFields:
        fields = RecordFields(success=self.success, object_detected=self.object_detected)
        if not self.success:
            fields["stable"] = False
        return fields


def run(ctx: EpisodeContext) -> LiftResult:
    rig, p = ctx.rig, ctx.config.protocol
    sc, arm, grip = rig.scene, rig.arm, rig.gripper
    z_obj0 = float(sc.data.xipos[sc.object_body_id][2])
    lift_T = sc.world_T_site(sc.tcp_site_id).copy()
    lift_T[2, 3] += p.lift_height_m
    arm.move_linear(lift_T, speed_m_s=LIFT_SPEED_M_S)      # (refused: a MotionError, "lift: <why>")
    arm.wait(SETTLE_S)
    rise = float(sc.data.xipos[sc.object_body_id][2]) - z_obj0
    lifted = rise >= MIN_RISE_M and not touches_table(sc)
    if p.preset == "web":
        delta = rig.planner.elbow_delta_pointing_down()
        if abs(delta) > 1e-3:
            speed, accel = shake_rates_rad(p)
            arm.rotate_joint("elbow_joint", delta, speed, max_accel_rad_s2=accel, profile=p.shake_timing)
    is_held, _ = held(grip, sc)
    success = bool(is_held and grip.drive_gap_m() >= MIN_GAP_M and lifted)
    return LiftResult(success=success, rise_m=rise, held=is_held, object_detected=bool(grip.object_detected()),
                      message=f"rise {1000 * rise:.0f} mm, pads {'touch' if is_held else 'do not touch'}, "
                              f"success {success}")
