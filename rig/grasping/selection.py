"""The "80% rule" of the Supermarket-6DoF protocol (facts §1): which candidate an attempt executes.

- ``success_ratio < success_threshold`` (0.8): a uniform pick among the **top** ``pool_size`` (250) candidates,
  executed as proposed;
- otherwise a uniform pick among the **bottom** ``pool_size`` candidates, executed with a small Gaussian pose
  noise: position noise ``N(0, bottom_noise_position_m^2)`` on each world axis, added to the grasp origin;
  rotation noise a rotation vector ``omega`` with components ``N(0, bottom_noise_rotation_deg^2)`` (converted to
  radians) in the grasp frame, applied on the right: ``R' = R @ exp([omega]x)``.

Candidates are sorted best first (:class:`rig.candidates.GraspCandidates`). With ``N`` candidates and
``N >= 2 * pool_size`` the pools are ranks ``[0, pool_size)`` and ``[N - pool_size, N)``. With fewer, the top
pool is ranks ``[0, k)`` with ``k = min(pool_size, ceil(N / 2))`` and the bottom pool the rest ``[k, N)``, so the
two never overlap (for ``N == 1`` the bottom pool is empty and a bottom pick returns None).

A pick that ``is_feasible(world_T_grasp)`` rejects (IK, pre-grasp in the table: the episode's check, given the
pose that would be executed, noise included) is replaced by another pick from the same pool, without
replacement, at most ``max_replacements`` times; None when no pick was feasible. Every draw comes from ``rng``:
one permutation of the pool, then per tried pick (bottom pool) three position and three rotation normals.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rig.config import ProtocolConfig
from rig.errors import InputError

POOLS = ("top", "bottom")


@dataclass(frozen=True)
class Selection:
    """The executed pick. ``world_T_grasp`` is base_link <- grasp (4x4, metres), noise included."""

    rank: int                        # 0-based rank in the sorted candidates (0 = best)
    pool: str                        # "top" | "bottom"
    world_T_grasp: np.ndarray        # (4, 4) executed pose
    score: float                     # the candidate's score (before noise)
    noise_position_m: np.ndarray     # (3,) world-frame offset added to the origin; zeros for top picks
    noise_rotation_rad: np.ndarray   # (3,) rotation vector in the grasp frame; zeros for top picks
    replacements: int                # infeasible picks replaced before this one


def choose_pool(success_ratio: float, threshold: float) -> str:
    """``"top"`` while the object's success ratio is below the threshold, else ``"bottom"`` (facts §1)."""
    r, t = float(success_ratio), float(threshold)
    if not (math.isfinite(r) and 0.0 <= r <= 1.0):
        raise InputError(f"success ratio {success_ratio!r}: expected a number in [0, 1]")
    if not (math.isfinite(t) and 0.0 <= t <= 1.0):
        raise InputError(f"success threshold {threshold!r}: expected a number in [0, 1]")
    return "top" if r < t else "bottom"


def pool_ranks(n: int, pool_size: int, pool: str) -> np.ndarray:
    """The ranks of one pool among ``n`` sorted candidates (module docstring)."""
    if pool not in POOLS:
        raise InputError(f"pool {pool!r}: expected top or bottom")
    n, size = int(n), int(pool_size)
    if n < 0 or size < 1:
        raise InputError(f"pools of size {pool_size} over {n} candidates")
    if n >= 2 * size:
        return np.arange(size) if pool == "top" else np.arange(n - size, n)
    k = min(size, math.ceil(n / 2))
    return np.arange(k) if pool == "top" else np.arange(k, n)


def perturb(world_T_grasp: np.ndarray, noise_position_m: np.ndarray, noise_rotation_rad: np.ndarray
            ) -> np.ndarray:
    """The pose with the noise applied: origin + world offset, rotation R @ exp(rotation vector)."""
    T = np.array(world_T_grasp, dtype=float, copy=True)
    T[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(noise_rotation_rad).as_matrix()
    T[:3, 3] = T[:3, 3] + noise_position_m
    return T


def select_grasp(cands, success_ratio: float, protocol: ProtocolConfig, rng: np.random.Generator,
                 is_feasible: Callable[[np.ndarray], bool] | None = None) -> Selection | None:
    """Pick the grasp an attempt executes by the 80% rule (module docstring).

    ``cands``: :class:`rig.candidates.GraspCandidates` (sorted best first). ``is_feasible`` is called with the
    exact array that the returned :class:`Selection` holds as ``world_T_grasp``.
    """
    pool = choose_pool(success_ratio, protocol.success_threshold)
    n = int(cands.n_found)
    ranks = pool_ranks(n, protocol.pool_size, pool)
    if ranks.size == 0:
        return None
    order = ranks[rng.permutation(ranks.size)]
    sigma_p = float(protocol.bottom_noise_position_m)
    sigma_r = math.radians(float(protocol.bottom_noise_rotation_deg))
    tries = min(order.size, int(protocol.max_replacements) + 1)
    for k in range(tries):
        rank = int(order[k])
        base = np.asarray(cands.world_T_grasp[rank], dtype=float)
        if pool == "bottom":
            dp = rng.normal(0.0, 1.0, 3) * sigma_p
            dr = rng.normal(0.0, 1.0, 3) * sigma_r
            T = perturb(base, dp, dr)
        else:
            dp, dr = np.zeros(3), np.zeros(3)
            T = base.copy()
        if is_feasible is None or is_feasible(T):
            return Selection(rank=rank, pool=pool, world_T_grasp=T, score=float(cands.scores[rank]),
                             noise_position_m=dp, noise_rotation_rad=dr, replacements=k)
    return None
