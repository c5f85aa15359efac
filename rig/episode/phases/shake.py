"""Phase ``shake``, the stability test (after a success only; facts §1): ``wrist_3_joint`` to +90 deg, back,
to -90 deg, back (preset ``web``: ``elbow_joint`` by 90 deg and back), at the ``shake_profile``'s speed (the
paper gives none; default MoveIt's unscaled wrist limits, 3.2 rad/s and 3.2 rad/s^2, facts §3), each turn on the
``shake_timing`` (default a trapezoidal velocity profile, as MoveIt 1.0 and URScript's movej run it).

**Stable** = the object stayed secure in the hand (the real label, facts §1): through the test and the settle
after it, neither pad lost contact (force below ``HOLD_FORCE_N``) for longer than ``contact_loss_s`` (a
momentary dip, contact switching between collision hulls, is not a drop), both pads still hold it at the end,
the object's centre of mass moved less than ``slip_threshold_mm`` and the object turned less than
``pivot_threshold_deg`` relative to the ``tcp`` (checks every ``CHECK_PERIOD_S`` of sim time).
``slip_mm`` = that largest displacement. The checks are the grip monitor's samples (:mod:`rig.episode.grip`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from rig.config import shake_rates_rad
from rig.episode.context import EpisodeContext, EpisodeInvalid
from rig.episode.grip import GripSample
from rig.episode.labels import CHECK_PERIOD_S, held, object_in_tcp, object_R_in_tcp
from rig.episode.phase import PhaseResult
from rig.episode.record import Draws, RecordFields
from rig.frames import rotation_angle_deg

NAME = "shake"
SETTLE_S = 0.3              # hold still after the last turn before the final "still held" check


@dataclass(frozen=True)
class ShakeResult(PhaseResult):
    stable: bool
    slip_mm: float
    pivot_deg: float
    longest_contact_loss_s: float
    held_at_end: bool
    joint: str
    moves_rad: tuple[float, ...]
    message: str
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return RecordFields(stable=self.stable, slip_mm=round(self.slip_mm, 3))

    def draws(self) -> Draws:
        return Draws(pivot_deg=round(self.pivot_deg, 3), longest_contact_loss_s=round(self.longest_contact_loss_s, 3))


@dataclass
class _Watch:
    """What the stability test has seen in the grip monitor's samples so far."""

    slip_m: float = 0.0                   # largest object motion relative to the tcp
    pivot_deg: float = 0.0                # largest object rotation relative to the tcp
    lost_since_s: float | None = None     # sim time the pads lost contact, None while held
    longest_loss_s: float = 0.0           # longest loss of contact (sample period included)


def run(ctx: EpisodeContext) -> ShakeResult:
    rig, p = ctx.rig, ctx.config.protocol
    sc, arm, grip = rig.scene, rig.arm, rig.gripper
    rel0 = object_in_tcp(sc)
    R0 = object_R_in_tcp(sc)
    state = _Watch()

    def monitor(sample: GripSample) -> None:
        t = sample.time_s
        if sample.held:
            state.lost_since_s = None
        else:
            if state.lost_since_s is None:
                state.lost_since_s = t
            state.longest_loss_s = max(state.longest_loss_s, t - state.lost_since_s + CHECK_PERIOD_S)
        rel = object_in_tcp(sc) - rel0
        state.slip_m = max(state.slip_m, math.sqrt(rel.dot(rel)))     # np.linalg.norm's sum, without its checks
        state.pivot_deg = max(state.pivot_deg, rotation_angle_deg(R0.T @ object_R_in_tcp(sc)))

    unsubscribe = ctx.grip.subscribe(monitor)
    try:
        speed, accel = shake_rates_rad(p)
        ang = math.radians(p.shake_angle_deg)
        moves: tuple[float, ...]
        if p.preset == "web":
            joint, moves = "elbow_joint", (ang, -ang)
        else:
            joint, moves = "wrist_3_joint", (ang, -ang, -ang, ang)
        j = sc.arm_joint_names.index(joint)
        lo, hi = arm.q_min_rad[j], arm.q_max_rad[j]
        v = float(arm.q_ref()[j])
        if p.preset == "web" and v + ang > hi:
            moves = (-ang, ang)       # no room to turn the elbow one way: turn it the other
        if any(not lo <= v + sum(moves[:k + 1]) <= hi for k in range(len(moves))):
            raise EpisodeInvalid(f"no room for the stability test on {joint} (at {math.degrees(v):.0f} deg)")
        for delta in moves:
            arm.rotate_joint(joint, delta, speed, max_accel_rad_s2=accel, profile=p.shake_timing)
        arm.wait(SETTLE_S)
    finally:
        unsubscribe()
    held_at_end, _ = held(grip, sc)
    slip_mm, pivot = 1000.0 * state.slip_m, state.pivot_deg
    loss = state.longest_loss_s
    stable = bool(held_at_end and loss <= p.contact_loss_s + 1e-9 and slip_mm <= p.slip_threshold_mm
                  and pivot <= p.pivot_threshold_deg)
    return ShakeResult(stable=stable, slip_mm=slip_mm, pivot_deg=pivot, longest_contact_loss_s=loss,
                       held_at_end=bool(held_at_end), joint=joint, moves_rad=tuple(moves),
                       message=f"{joint} {' '.join(f'{math.degrees(m):+.0f}' for m in moves)} deg: "
                               f"slip {slip_mm:.1f} mm, pivot {pivot:.1f} deg, contact lost for at most "
                               f"{loss:.2f} s, held at the end {bool(held_at_end)}, stable {stable}")
