"""`collect.py check DIR`: validate a finished (or interrupted) campaign against the protocol's rules.

Reads only the campaign's files (``config.toml``, ``episodes.jsonl``, ``episodes/``). Each rule broken gives one
line naming the episode and the rule. The rules (facts §1, CONTRACT):
- every object of the campaign has attempts 0..N-1, each exactly once, and the configured numbers of upright
  and drop placements, in the campaign's schedule;
- scan index = attempt mod 4 (the scan poses cycled);
- the episode seed is the one derived from (campaign seed, object id, attempt);
- ``success_ratio_before`` = successes / valid attempts of the object so far;
- the pool follows the 80% rule from ``success_ratio_before``, and the rank lies inside that pool;
- the configured number of candidates (500) was generated, unless the episode is invalid or the record says
  the sampler ran out of points to sample (``candidates_exhausted``: a small object allows no more);
- ``stable`` implies ``success``; an invalid episode carries no labels; a valid one carries both;
- one whole MCAP file per journalled episode (readable summary, an ``episode`` metadata record with the same
  episode id).
"""

from __future__ import annotations

import math
from pathlib import Path

from rig.campaign import protocol
from rig.campaign.journal import JOURNAL, mcap_path, read_campaign_config, read_journal
from rig.episode.record import CONTRACT_KEYS
from rig.errors import InputError
from rig.grasping.selection import choose_pool
from rig.io.topics import METADATA_NAME

REQUIRED_KEYS = CONTRACT_KEYS


def mcap_problem(path: Path, episode_id: str) -> str | None:
    """None if ``path`` is a whole MCAP holding the episode's metadata record, else what is wrong."""
    from mcap.reader import make_reader
    if not path.exists():
        return "no MCAP file"
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                return "MCAP has no summary (not whole)"
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
    except Exception as e:  # any decoding failure means the file is not whole
        return f"MCAP unreadable ({type(e).__name__}: {e})"
    if METADATA_NAME not in meta:
        return f"MCAP has no {METADATA_NAME!r} metadata record"
    if meta[METADATA_NAME].get("episode_id") != episode_id:
        return f"MCAP episode_id {meta[METADATA_NAME].get('episode_id')!r} != {episode_id!r}"
    return None


def check_campaign(directory: Path, check_files: bool = True) -> list[str]:
    """All violations of the protocol in a campaign directory (empty list = none)."""
    directory = Path(directory)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory")
    cfg, camp = read_campaign_config(directory)
    if not (directory / JOURNAL).exists():
        raise InputError(f"{directory}: no {JOURNAL}")
    records = read_journal(directory)
    p = cfg.protocol
    n_cand = cfg.candidates.n_candidates
    pool_size = p.pool_size
    objects = list(camp.get("objects", []))
    object_ids = dict(zip(objects, camp.get("object_ids", [])))
    seed = int(camp.get("seed", 0))
    schedule = protocol.placement_schedule(p.attempts, p.upright)
    out: list[str] = []

    by_obj: dict[str, list[dict]] = {}
    for i, r in enumerate(records):
        missing = [k for k in REQUIRED_KEYS if k not in r]
        if missing:
            out.append(f"line {i + 1}: missing keys {', '.join(missing)}")
            continue
        by_obj.setdefault(r["object"], []).append(r)
    for name in by_obj:
        if name not in objects:
            out.append(f"{name}: object not in the campaign's objects")
    for name in objects:
        rs = sorted(by_obj.get(name, []), key=lambda r: r["attempt"])
        attempts = [r["attempt"] for r in rs]
        if attempts != list(range(p.attempts)):
            dup = sorted({a for a in attempts if attempts.count(a) > 1})
            miss = sorted(set(range(p.attempts)) - set(attempts))
            extra = sorted(set(attempts) - set(range(p.attempts)))
            out.append(f"{name}: attempts are not 0..{p.attempts - 1} once each "
                       f"(missing {miss[:10]}{'...' if len(miss) > 10 else ''}, duplicated {dup}, extra {extra})")
        n_up = sum(1 for r in rs if r["placement"] == "upright")
        n_drop = sum(1 for r in rs if r["placement"] == "drop")
        if n_up != p.upright or n_drop != p.attempts - p.upright:
            out.append(f"{name}: {n_up} upright / {n_drop} drop placements, expected "
                       f"{p.upright} / {p.attempts - p.upright}")
        history: list[dict] = []
        for r in rs:
            eid = r["episode_id"]
            a = r["attempt"]
            if eid != protocol.episode_id(name, a):
                out.append(f"{eid}: episode_id does not match object/attempt {protocol.episode_id(name, a)}")
            if name in object_ids and r["object_id"] != object_ids[name]:
                out.append(f"{eid}: object_id {r['object_id']} != {object_ids[name]}")
            if 0 <= a < p.attempts and r["placement"] != schedule[a]:
                out.append(f"{eid}: placement {r['placement']!r}, the schedule says {schedule[a]!r}")
            if r["scan_index"] != protocol.scan_index(a, p.scan_poses):
                out.append(f"{eid}: scan_index {r['scan_index']} != attempt mod {p.scan_poses} "
                           f"= {protocol.scan_index(a, p.scan_poses)}")
            if name in object_ids and r["seed"] != protocol.episode_seed(seed, object_ids[name], a):
                out.append(f"{eid}: seed {r['seed']} is not the one derived from the campaign seed")
            want_ratio = protocol.success_ratio(history)
            got_ratio = r["success_ratio_before"]
            if not isinstance(got_ratio, (int, float)) or not math.isclose(got_ratio, want_ratio, abs_tol=1e-9):
                out.append(f"{eid}: success_ratio_before {got_ratio} != {want_ratio:.6f} "
                           f"(successes / valid attempts so far)")
            invalid = r["invalid"]
            if invalid is None:
                want_pool = "top" if p.selection == "top" else choose_pool(want_ratio, p.success_threshold)
                if r["pool"] != want_pool:
                    out.append(f"{eid}: pool {r['pool']!r}, the 80% rule at ratio {want_ratio:.3f} "
                               f"says {want_pool!r}")
                if r["n_candidates"] > n_cand or (r["n_candidates"] < n_cand and not r.get("candidates_exhausted")):
                    out.append(f"{eid}: {r['n_candidates']} candidates, expected {n_cand}"
                               + ("" if r["n_candidates"] > n_cand else " (and the sampler was not exhausted)"))
                rank = r["candidate_rank"]
                n = r["n_candidates"] or 0
                if not isinstance(rank, int):
                    out.append(f"{eid}: candidate_rank {rank!r} is not an integer")
                elif r["pool"] == "top" and not 0 <= rank < min(pool_size, n):
                    out.append(f"{eid}: rank {rank} outside the top {pool_size}")
                elif r["pool"] == "bottom" and not max(0, n - pool_size) <= rank < n:
                    out.append(f"{eid}: rank {rank} outside the bottom {pool_size} of {n}")
                if not isinstance(r["success"], bool) or not isinstance(r["stable"], bool):
                    out.append(f"{eid}: a valid episode needs boolean success and stable labels")
                elif r["stable"] and not r["success"]:
                    out.append(f"{eid}: stable without success")
            else:
                if r["success"] is not None or r["stable"] is not None:
                    out.append(f"{eid}: invalid ({invalid}) but carries labels")
            if check_files:
                prob = mcap_problem(mcap_path(directory, name, a), eid)
                if prob:
                    out.append(f"{eid}: {prob}")
            history.append(r)
    return out

