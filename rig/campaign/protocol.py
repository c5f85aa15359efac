"""The protocol's bookkeeping rules, shared by the campaign runner and `check` (facts §1).

- Placement schedule: per object, ``upright`` of ``attempts`` attempts are upright, spread evenly over the
  attempts (attempt ``a`` is upright iff ``floor((a+1) U / N) > floor(a U / N)``), the rest are drops. The paper
  gives the counts (25 / 50) but not the order; an even spread keeps the 80% rule from seeing all the upright
  (easier) attempts first.
- Scan pose of attempt ``a``: ``a % scan_poses`` (four locations cycled sequentially).
- Episode seed: derived from (campaign seed, object id, attempt, retry) with numpy's SeedSequence, so any episode
  can be re-run alone (replay, resume, parallel workers) and give the same result. Retry 0 (an attempt's first
  try) has the seed derived from (campaign seed, object id, attempt) alone, as before retries existed.
- Retries: an attempt whose try ends invalid (no labels) is tried again, with the same placement, scan pose and
  success ratio and the seed of the next retry, at most ``protocol.max_retries`` times; the attempt's record is
  its last try's (``retry`` = the number of tries before it), and ``retries`` lists the earlier tries (retry,
  seed, invalid reason). An attempt still invalid after the last retry stays invalid (``check`` reports it).
- ``success_ratio_before`` = successes / valid attempts of that object so far (0 before the first).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from rig.episode.record import (
    EpisodeRecord,
    episode_id,  # noqa: F401  (the episode's name: one definition, with the record)
)


def placement_schedule(attempts: int, upright: int) -> list[str]:
    """``"upright"`` / ``"drop"`` for each attempt 0..attempts-1."""
    out = []
    for a in range(attempts):
        up = (a + 1) * upright // attempts > a * upright // attempts
        out.append("upright" if up else "drop")
    return out


def scan_index(attempt: int, scan_poses: int = 4) -> int:
    return attempt % scan_poses


def episode_seed(campaign_seed: int, object_id: int, attempt: int, retry: int = 0) -> int:
    """A 32-bit episode seed from (campaign seed, object id, attempt, retry); retry 0 is the attempt's first
    try, whose seed depends on (campaign seed, object id, attempt) only."""
    entropy = [int(campaign_seed), int(object_id), int(attempt), 0x5D6F]
    if retry:
        entropy.append(int(retry))
    ss = np.random.SeedSequence(entropy)
    return int(ss.generate_state(1, dtype=np.uint32)[0])


def success_ratio(history: list[dict]) -> float:
    """Successes / valid attempts among earlier records of one object, as journal lines (0.0 when none are
    valid)."""
    return _ratio([(r.get("invalid") is None, bool(r.get("success"))) for r in history])


def success_ratio_of(history: Sequence[EpisodeRecord]) -> float:
    """:func:`success_ratio` of typed records (:func:`rig.campaign.journal.read_journal`)."""
    return _ratio([(r.invalid is None, bool(r.success)) for r in history])


def _ratio(outcomes: list[tuple[bool, bool]]) -> float:
    """Successes / valid attempts of (valid, success) pairs (0.0 when none are valid)."""
    valid = [success for ok, success in outcomes if ok]
    if not valid:
        return 0.0
    return sum(1 for success in valid if success) / len(valid)

