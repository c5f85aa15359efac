"""Phase ``place``: the object set down upright, or dropped in a random orientation, and left to settle
(facts §1; the physics in :mod:`rig.episode.placement`). It is placed again until it rests inside the workspace
and wholly in view of this attempt's scan pose."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext, EpisodeInvalid
from rig.episode.phase import PhaseResult, Unfinished
from rig.episode.placement import place, set_down
from rig.episode.record import RecordFields
from rig.episode.scan_poses import object_in_view
from rig.frames import pose_dict

NAME = "place"


@dataclass(frozen=True)
class PlaceResult(PhaseResult):
    world_T_object: np.ndarray   # resting pose (4x4, object frame in base_link)
    tries: int
    settle_time_s: float
    message: str
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return placed_fields(self.tries, self.world_T_object)


def placed_fields(tries: int, world_T_object: np.ndarray) -> RecordFields:
    """The record's placement fields: the placements made and the resting pose (base_link)."""
    return RecordFields(placement_tries=tries, object_pose=pose_dict(world_T_object))


def in_view_test(ctx: EpisodeContext):
    """The test that an object pose is wholly in view of this episode's scan pose."""
    rig, c = ctx.rig, ctx.config.camera
    w_T_opt = rig.scan_poses[ctx.spec.scan_index].world_T_optical
    return lambda w_T_o: object_in_view(w_T_o, rig.obj.visual_vertices, w_T_opt, rig.intr, c.min_range_m,
                                        c.max_range_m)


def run(ctx: EpisodeContext) -> PlaceResult:
    rig, cfg, spec = ctx.rig, ctx.config, ctx.spec
    rig.gripper.command(0.0, ctx.force_n, cfg.gripper.speed_mm_s)
    if spec.placed_world_T_object is not None:
        res = set_down(rig.scene, rig.obj, spec.placed_world_T_object, cfg, in_view=in_view_test(ctx))
    else:
        res = place(rig.scene, rig.obj, spec.placement, ctx.rngs["place"], cfg, in_view=in_view_test(ctx))
    placed = Unfinished(fields=placed_fields(res.tries, res.world_T_object))     # kept when it gives up
    if not res.at_rest:
        raise EpisodeInvalid("object not at rest after placement", partial=placed)
    if not res.in_workspace:
        raise EpisodeInvalid("object came to rest outside the workspace", partial=placed)
    if not res.accepted:
        raise EpisodeInvalid(f"object not wholly in view of scan pose {spec.scan_index} after {res.tries} "
                             f"placements", partial=placed)
    return PlaceResult(world_T_object=res.world_T_object, tries=res.tries, settle_time_s=res.settle_time_s,
                       message=f"{spec.placement}: at rest after {res.settle_time_s:.2f} s, {res.tries} tries")
