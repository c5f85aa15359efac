"""Phase ``select``: the 80% rule (facts §1; :mod:`rig.grasping.selection`) picks the executed candidate; a
pick the planner cannot execute (:mod:`rig.robot.planning`) is replaced from the same pool. A given grasp is
planned as it is."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext, EpisodeInvalid
from rig.episode.phase import PhaseResult, Unfinished
from rig.episode.phases.candidates import CandidatesResult
from rig.episode.record import RecordFields
from rig.frames import pose_dict
from rig.grasping.selection import Selection, select_grasp
from rig.robot.planning import GraspPlan

NAME = "select"


@dataclass(frozen=True)
class SelectResult(PhaseResult):
    world_T_grasp: np.ndarray        # the executed grasp (noise included), base_link
    plan: GraspPlan
    selection: Selection | None      # None for a given grasp
    message: str
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return RecordFields() if self.selection is None else selection_fields(self.selection)


def selection_fields(sel: Selection) -> RecordFields:
    """The record's fields of the 80% rule's pick: its pool, rank, score, replacements and pose."""
    return RecordFields(pool=sel.pool, candidate_rank=int(sel.rank), candidate_score=float(sel.score),
                        replacements=int(sel.replacements), grasp_pose=pose_dict(sel.world_T_grasp))


def run(ctx: EpisodeContext) -> SelectResult:
    rig = ctx.rig
    planner = rig.planner
    cands = ctx.result(CandidatesResult)
    q_scan = rig.arm.q()
    if cands.candidates is None:
        w_T_g = cands.given_world_T_grasp
        assert w_T_g is not None        # no candidates sampled: the grasp was given
        plan = planner.plan(w_T_g, q_scan)
        if plan is None:
            raise EpisodeInvalid(f"given grasp infeasible: {planner.last_failure}")
        return SelectResult(world_T_grasp=w_T_g, plan=plan, selection=None, message="given grasp")
    last: list = [None, None]      # the last grasp found feasible and its plan (select_grasp returns that grasp)

    def feasible(T: np.ndarray) -> bool:
        pl = planner.plan(T, q_scan)
        if pl is not None:
            last[:] = [T, pl]
        return pl is not None

    p = ctx.config.protocol
    ratio = 0.0 if p.selection == "top" else ctx.spec.success_ratio_before   # "top": the rule switched off
    sel = select_grasp(cands.candidates, ratio, p, ctx.rngs["select"], is_feasible=feasible)
    if sel is None:
        raise EpisodeInvalid("no reachable pick in the pool")
    w_T_g = sel.world_T_grasp
    plan = last[1] if last[0] is w_T_g else planner.plan(w_T_g, q_scan)
    if plan is None:
        raise EpisodeInvalid("no reachable pick in the pool", partial=Unfinished(fields=selection_fields(sel)))
    return SelectResult(world_T_grasp=w_T_g, plan=plan, selection=sel,
                        message=f"pool {sel.pool}, rank {sel.rank}, score {sel.score:.3f}, "
                                f"{sel.replacements} replaced")
