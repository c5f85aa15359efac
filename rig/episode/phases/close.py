"""Phase ``close``: the gripper closes at full speed with the commanded force (the real rig's force request
150 of 255, facts §4) until the fingers stop; then the contact patch of each pad sets its torsional friction
(:mod:`rig.robot.contact`).

The force the fingers really apply is the commanded one plus an error drawn per episode
(``errors.grip_force_sigma_n``, clipped at 2 sigma): the 2F-85 regulates its motor current, not the force, and
the force at the pads depends on where along the fingers the object sits. The register-to-newton mapping is
itself an assumption (linear over 20-235 N, facts §4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext
from rig.episode.labels import check_physics
from rig.model.specs import GRIP_FORCE_RANGE_N
from rig.robot.contact import Patch, pad_patch

NAME = "close"


@dataclass(frozen=True)
class CloseResult:
    gap_m: float                     # pad gap when the fingers stopped
    object_detected: bool            # the gripper's status bit
    force_n: float                   # the force the fingers applied
    patches: tuple                   # (left, right) contact patches (rig.robot.contact.Patch)
    message: str
    ends_episode: bool = False


def actual_force_n(ctx: EpisodeContext) -> float:
    """The commanded force with this episode's error (one draw from the ``gripper`` generator)."""
    sigma = ctx.config.errors.grip_force_sigma_n
    z = float(np.clip(ctx.rngs["gripper"].standard_normal(), -2.0, 2.0))
    return float(np.clip(ctx.force_n + sigma * z, *GRIP_FORCE_RANGE_N))


def set_torsion_from_patches(ctx: EpisodeContext) -> tuple[Patch, Patch] | tuple:
    """Each pad's torsional friction = mu x the mean lever arm of its contact patch (``contact.torsion =
    "patch"``); returns the patches (empty with ``"fixed"``)."""
    rig, c = ctx.rig, ctx.config.contact
    if c.torsion != "patch" or c.pad_model != "materials":
        return ()
    sc = rig.scene
    m, d = sc.model, sc.data
    w_T_o = sc.world_T_object()
    left, right = sc.pad_geom_ids
    patches = []
    for g, other in ((left, right), (right, left)):
        centre = d.geom_xpos[g].copy()
        R = d.geom_xmat[g].reshape(3, 3)
        inward = d.geom_xpos[other] - centre
        inward -= (inward @ R[:, 0]) * R[:, 0] + (inward @ R[:, 2]) * R[:, 2]     # along the pad's thickness
        inward /= max(np.linalg.norm(inward), 1e-12)
        patch = pad_patch(rig.surface, w_T_o, centre, R, np.asarray(m.geom_size[g], float), inward,
                          c.compliance_depth_mm * 1e-3)
        lever = max(patch.mean_radius_m, c.min_patch_radius_mm * 1e-3)
        m.geom_friction[g, 1] = rig.pad_mu * lever
        patches.append(patch)
    return tuple(patches)


def run(ctx: EpisodeContext) -> CloseResult:
    rig = ctx.rig
    grip = rig.gripper
    force = actual_force_n(ctx)
    ctx.errors["grip_force_n"] = round(force, 3)
    grip.close(force, ctx.config.gripper.speed_mm_s)
    check_physics(rig.scene, "close")
    patches = set_torsion_from_patches(ctx)
    if patches:
        m = rig.scene.model
        ctx.errors["pad_friction"] = round(rig.pad_mu, 4)
        ctx.errors["pad_patch_mean_radius_mm"] = [round(1000 * p.mean_radius_m, 3) for p in patches]
        ctx.errors["pad_torsional_m"] = [round(float(m.geom_friction[g, 1]), 6) for g in rig.scene.pad_geom_ids]
    gap, detected = grip.width_m(), grip.object_detected()
    return CloseResult(gap_m=gap, object_detected=detected, force_n=force, patches=patches,
                       message=f"closed: gap {1000 * gap:.1f} mm, object detected {detected}")
