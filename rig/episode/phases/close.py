"""Phase ``close``: the gripper closes at full speed with the commanded force (the real rig's force request
150 of 255, facts §4) until the fingers stop: in a parallel grip on the pads, or, where the object meets a
proximal link first or sits below the fingertips' equilibrium line, with the fingertips closed around it
(the 2F-85's encompassing grip; assets/ur5_robotiq/README.md).

The force the fingers really apply is the commanded one plus an error drawn per episode
(``errors.grip_force_sigma_n``, clipped at 2 sigma): the 2F-85 regulates its motor current, not the force, and
the force at the pads depends on where along the fingers the object sits. The register-to-newton mapping is
itself an assumption (linear over 20-235 N, facts §4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext
from rig.episode.phase import PhaseResult
from rig.episode.record import Draws
from rig.model.specs import GRIP_FORCE_RANGE_N

NAME = "close"


@dataclass(frozen=True)
class CloseResult(PhaseResult):
    gap_m: float                     # pad gap when the fingers stopped
    object_detected: bool            # the gripper's status bit
    force_n: float                   # the force the fingers applied
    pad_friction: float              # the pads' sliding friction for the object's material
    message: str
    ends_episode: bool = False

    def draws(self) -> Draws:
        return Draws(grip_force_n=round(self.force_n, 3), pad_friction=round(self.pad_friction, 4))


def actual_force_n(ctx: EpisodeContext) -> float:
    """The commanded force with this episode's error (one draw from the ``gripper`` generator)."""
    sigma = ctx.config.errors.grip_force_sigma_n
    z = float(np.clip(ctx.rngs["gripper"].standard_normal(), -2.0, 2.0))
    return float(np.clip(ctx.force_n + sigma * z, *GRIP_FORCE_RANGE_N))


def run(ctx: EpisodeContext) -> CloseResult:
    rig = ctx.rig
    grip = rig.gripper
    force = actual_force_n(ctx)
    ctx.grip.start()
    grip.close(force, ctx.config.gripper.speed_mm_s, contact_timestep_s=ctx.config.physics.close_timestep_s,
               body_id=rig.scene.object_body_id)
    ctx.grip.start_holding()
    gap, detected = grip.width_m(), grip.object_detected()
    return CloseResult(gap_m=gap, object_detected=detected, force_n=force, pad_friction=rig.pad_mu,
                       message=f"closed: gap {1000 * gap:.1f} mm, object detected {detected}")
