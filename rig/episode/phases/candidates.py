"""Phase ``candidates``: 500 GPD-style grasp candidates, scored in [0, 1], on the preprocessed cloud (facts §1,
§6; :mod:`rig.grasping.candidates`). With a given grasp (``trial --grasp``, the grasp-evaluation environment)
nothing is sampled: the given pose is the only candidate."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext, EpisodeInvalid
from rig.episode.phase import PhaseResult
from rig.episode.phases.place import PlaceResult
from rig.episode.phases.scan import ScanResult
from rig.episode.record import RecordFields
from rig.frames import pose_dict
from rig.grasping.candidates import CandidateError, GraspCandidates, generate_candidates

NAME = "candidates"


@dataclass(frozen=True)
class CandidatesResult(PhaseResult):
    candidates: GraspCandidates | None     # sorted best first; None for a given grasp
    given_world_T_grasp: np.ndarray | None  # the given grasp in base_link
    message: str
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        c = self.candidates
        if c is None:
            return RecordFields(pool="given", grasp_pose=pose_dict(self.given_world_T_grasp))
        # fewer than requested only when every observed point was sampled: the object allows no more
        return RecordFields(n_candidates=int(c.n_found), candidates_exhausted=bool(
            c.n_found < c.n_requested and c.stats.get("samples", 0) >= c.stats.get("voxels", 0)))


def run(ctx: EpisodeContext) -> CandidatesResult:
    spec = ctx.spec
    if spec.given_grasp:
        w_T_g = (spec.grasp_world_T if spec.grasp_world_T is not None
                 else ctx.result(PlaceResult).world_T_object @ spec.grasp_object_T)
        return CandidatesResult(candidates=None, given_world_T_grasp=w_T_g,
                                message="given grasp: no candidates sampled")
    scan = ctx.result(ScanResult)
    proc = scan.processed
    if len(proc.points) == 0:
        raise EpisodeInvalid("no object points in the scan after preprocessing")
    try:
        cands = generate_candidates(proc.points, proc.normals, ctx.config.candidates, ctx.rngs["candidates"],
                                    camera_position=scan.world_T_optical[:3, 3], table_z_m=0.0)
    except CandidateError as e:
        raise EpisodeInvalid(f"candidates: {e}") from None
    except np.linalg.LinAlgError as e:     # a degenerate cloud: the local frames' eigen-decomposition failed
        raise EpisodeInvalid(f"candidates: degenerate cloud ({e})") from None
    result = CandidatesResult(candidates=cands, given_world_T_grasp=None,
                              message=f"{cands.n_found} candidates, best score {cands.scores[0]:.3f}"
                              if cands.n_found else "no candidates")
    if cands.n_found == 0:
        raise EpisodeInvalid("no grasp candidates on the cloud", partial=result)   # its line, then the reason
    return result
