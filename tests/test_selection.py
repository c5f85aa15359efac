"""The 80% rule: pools by success ratio, uniform picks, bottom-pool noise, replacements, determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from rig.config import ProtocolConfig
from rig.errors import InputError
from rig.frames import rotation_angle_deg
from rig.grasping.candidates import GraspCandidates
from rig.grasping.selection import Selection, choose_pool, perturb, pool_ranks, select_grasp

PROTO = ProtocolConfig()


def sorted_candidates(n: int) -> GraspCandidates:
    """n distinct poses (rank k at x = k mm, rotated k degrees about z), scores descending."""
    T = np.tile(np.eye(4), (n, 1, 1))
    ang = np.radians(np.arange(n, dtype=float))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = np.cos(ang), -np.sin(ang), np.sin(ang), np.cos(ang)
    T[:, 0, 3] = np.arange(n) * 1e-3
    T[:, 2, 3] = 0.1
    scores = np.linspace(1.0, 0.0, n) if n > 1 else np.ones(n)
    return GraspCandidates(world_T_grasp=T, scores=scores, widths_m=np.full(n, 0.05), n_requested=500,
                           n_found=n, stats={})


CANDS = sorted_candidates(500)


@pytest.mark.parametrize("ratio, pool", [(0.0, "top"), (0.79, "top"), (0.8, "bottom"), (1.0, "bottom")])
def test_the_rule_picks_from_the_right_pool(ratio, pool):
    assert choose_pool(ratio, PROTO.success_threshold) == pool
    ranks = []
    for seed in range(200):
        sel = select_grasp(CANDS, ratio, PROTO, np.random.default_rng(seed))
        assert isinstance(sel, Selection) and sel.pool == pool and sel.replacements == 0
        assert sel.score == CANDS.scores[sel.rank]
        ranks.append(sel.rank)
    ranks = np.array(ranks)
    if pool == "top":
        assert ranks.max() < 250
    else:
        assert ranks.min() >= 250 and ranks.max() < 500
    # uniform over the 250: spread over the whole pool, mean near its middle
    assert ranks.max() - ranks.min() > 200
    assert abs(ranks.mean() - (124.5 if pool == "top" else 374.5)) < 20


def test_ratio_just_below_the_threshold_is_top():
    assert choose_pool(math.nextafter(0.8, 0.0), 0.8) == "top"
    assert choose_pool(4 / 5, 0.8) == "bottom"                # 4 successes in 5 valid attempts


def test_top_picks_are_executed_as_proposed():
    sel = select_grasp(CANDS, 0.5, PROTO, np.random.default_rng(1))
    assert np.array_equal(sel.world_T_grasp, CANDS.world_T_grasp[sel.rank])
    assert not np.any(sel.noise_position_m) and not np.any(sel.noise_rotation_rad)


def test_bottom_picks_carry_the_noise():
    dp, dang = [], []
    for seed in range(300):
        sel = select_grasp(CANDS, 0.9, PROTO, np.random.default_rng(seed))
        base = CANDS.world_T_grasp[sel.rank]
        assert not np.allclose(sel.world_T_grasp, base)
        # the executed pose is the candidate with exactly the recorded noise applied
        assert np.allclose(sel.world_T_grasp, perturb(base, sel.noise_position_m, sel.noise_rotation_rad))
        assert np.allclose(sel.world_T_grasp[:3, 3] - base[:3, 3], sel.noise_position_m)
        dp.append(sel.noise_position_m)
        dang.append(rotation_angle_deg(base[:3, :3].T @ sel.world_T_grasp[:3, :3]))
        R = sel.world_T_grasp[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3)) and np.isclose(np.linalg.det(R), 1.0)
    dp = np.array(dp)
    assert np.std(dp, axis=0) == pytest.approx([PROTO.bottom_noise_position_m] * 3, rel=0.2)
    assert np.abs(dp.mean(axis=0)).max() < 0.2 * PROTO.bottom_noise_position_m
    # |omega| of a 3-D Gaussian with sigma s has mean s * sqrt(8 / pi)
    assert np.mean(dang) == pytest.approx(PROTO.bottom_noise_rotation_deg * math.sqrt(8 / math.pi), rel=0.15)


def test_noise_scales_with_the_config():
    quiet = dataclasses.replace(PROTO, bottom_noise_position_m=0.0, bottom_noise_rotation_deg=0.0)
    sel = select_grasp(CANDS, 1.0, quiet, np.random.default_rng(3))
    assert sel.pool == "bottom" and np.allclose(sel.world_T_grasp, CANDS.world_T_grasp[sel.rank])


def test_same_seed_same_pick():
    for ratio in (0.2, 0.95):
        a = select_grasp(CANDS, ratio, PROTO, np.random.default_rng(42))
        b = select_grasp(CANDS, ratio, PROTO, np.random.default_rng(42))
        assert a.rank == b.rank and np.array_equal(a.world_T_grasp, b.world_T_grasp)
        picks = {select_grasp(CANDS, ratio, PROTO, np.random.default_rng(s)).rank for s in range(10)}
        assert len(picks) > 1


def test_infeasible_picks_are_replaced_from_the_same_pool():
    calls = []

    def feasible(T):
        calls.append(T)
        return T[0, 3] >= 0.2 - 1e-12                          # only ranks >= 200 are reachable

    sel = select_grasp(CANDS, 0.0, PROTO, np.random.default_rng(7), is_feasible=feasible)
    assert sel is not None and sel.pool == "top" and 200 <= sel.rank < 250
    assert sel.replacements == len(calls) - 1
    assert calls[-1] is sel.world_T_grasp                      # the checked array is the executed one
    tried = [int(round(T[0, 3] * 1000)) for T in calls]
    assert len(set(tried)) == len(tried)                       # without replacement
    assert all(t < 250 for t in tried)


def test_replacements_are_bounded_and_none_when_nothing_is_feasible():
    calls = []

    def never(T):
        calls.append(T)
        return False

    assert select_grasp(CANDS, 0.9, PROTO, np.random.default_rng(0), is_feasible=never) is None
    assert len(calls) == PROTO.max_replacements + 1
    few = dataclasses.replace(PROTO, max_replacements=3)
    calls.clear()
    assert select_grasp(CANDS, 0.1, few, np.random.default_rng(0), is_feasible=never) is None
    assert len(calls) == 4


@pytest.mark.parametrize("n, top, bottom", [(500, (0, 250), (250, 500)), (800, (0, 250), (550, 800)),
                                            (300, (0, 150), (150, 300)), (7, (0, 4), (4, 7)),
                                            (1, (0, 1), (1, 1)), (0, (0, 0), (0, 0))])
def test_pools_when_the_sizes_do_not_fit(n, top, bottom):
    assert np.array_equal(pool_ranks(n, 250, "top"), np.arange(*top))
    assert np.array_equal(pool_ranks(n, 250, "bottom"), np.arange(*bottom))
    c = sorted_candidates(n)
    for ratio, (lo, hi) in ((0.0, top), (1.0, bottom)):
        sel = select_grasp(c, ratio, PROTO, np.random.default_rng(n))
        if hi == lo:
            assert sel is None
        else:
            assert lo <= sel.rank < hi


def test_bad_ratio_is_refused():
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(InputError, match="success ratio"):
            choose_pool(bad, 0.8)
    with pytest.raises(InputError):
        pool_ranks(10, 5, "middle")
