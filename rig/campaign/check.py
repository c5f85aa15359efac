"""`collect.py check DIR`: validate a finished (or interrupted) campaign against the protocol's rules.

Reads the campaign's files (``config.toml``, ``episodes.jsonl``, ``episodes/``), and the rig's object and asset
files its stamp records digests of, and refuses a campaign whose run is still going (its lock is held,
:mod:`rig.campaign.lock`). Each rule broken gives one line naming the episode (or the journal line) and the rule.
The rules (facts §1 and the campaign layout):
- every journal line is one well-formed episode record (:meth:`rig.episode.record.EpisodeRecord.from_json`:
  the contract's keys, every field's type);
- every object of the campaign has attempts 0..N-1, each exactly once, and the configured numbers of upright
  and drop placements, in the campaign's schedule;
- scan index = attempt mod 4 (the scan poses cycled);
- the episode seed is the one derived from (campaign seed, object id, attempt, retry), and so is the seed of
  every earlier try listed in ``retries``; an attempt ends valid or after ``protocol.max_retries`` retries (an
  attempt invalid after the last retry has no labelled try: a violation);
- ``success_ratio_before`` = successes / valid attempts of the object so far;
- the pool follows the 80% rule from ``success_ratio_before``, and the rank lies inside that pool;
- the configured number of candidates (500) was generated, unless the episode is invalid or the record says
  the sampler ran out of points to sample (``candidates_exhausted``: a small object allows no more);
- ``stable`` implies ``success``; an invalid episode carries no labels; a valid one carries both;
- one whole MCAP file per journalled episode, holding that episode: every CRC checked, every record parsed and
  every message decoded (:func:`rig.io.mcap_reader.read_episode`), and the file's episode record (on
  ``/episode/result`` and in the ``episode`` metadata) equal to its journal line less ``wall_time_s``; no
  episode file without its journal line. ``--quick`` checks the files' summary and metadata only;
- the campaign's objects (catalogue entries and files) and the robot's assets are those its stamp records the
  digests of (:mod:`rig.campaign.digests`; a stamp made before digests is said on stderr, not verified).

:func:`record_problems` (the rules of one record after its object's earlier ones) and :func:`file_problem` (one
episode file against its line) are shared with ``run --resume``, which keeps only what passes them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from rig.campaign import protocol
from rig.campaign.digests import digest_problems, has_digests
from rig.campaign.journal import CONFIG, JOURNAL, mcap_path, read_campaign_config, read_journal_lines
from rig.campaign.lock import refuse_if_running
from rig.config import Config, ProtocolConfig
from rig.episode.record import EpisodeRecord
from rig.errors import InputError, say
from rig.grasping.selection import choose_pool
from rig.io.episode_record import decode_metadata_value, jsonable
from rig.io.mcap_bounds import open_episode_file
from rig.io.mcap_reader import read_episode
from rig.io.topics import METADATA_NAME

#: The words of the violation of an attempt still invalid after the last retry: the campaign is whole, it only
#: did not reach a labelled try (resume keeps such a record).
EXHAUSTED = "no labelled try"


def comparable(record: dict) -> dict:
    """A journal line as its episode file holds it: without the measured wall time."""
    return {k: v for k, v in record.items() if k != "wall_time_s"}


def mcap_problem(path: Path, episode_id: str) -> str | None:
    """The quick check: None if ``path`` is an MCAP file with a summary and the episode's metadata record, else
    what is wrong (reads the summary and the metadata only)."""
    from mcap.reader import make_reader
    if not path.exists():
        return "no MCAP file"
    try:
        with open_episode_file(path) as f:           # a regular file of plausible size
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None:
                return "MCAP has no summary (not whole)"
            meta = {m.name: m.metadata for m in reader.iter_metadata()}
    except InputError as e:
        text = str(e)
        return text[len(str(path)) + 2:] if text.startswith(f"{path}: ") else text
    except Exception as e:  # any decoding failure means the file is not whole
        return f"MCAP unreadable ({type(e).__name__}: {e})"
    if METADATA_NAME not in meta:
        return f"MCAP has no {METADATA_NAME!r} metadata record"
    if meta[METADATA_NAME].get("episode_id") != episode_id:
        return f"MCAP episode_id {meta[METADATA_NAME].get('episode_id')!r} != {episode_id!r}"
    return None


def file_problem(path: Path, record: EpisodeRecord, decode: bool = True) -> str | None:
    """The full check of one episode file against its journal line: None if the file is whole (both magics,
    every CRC, every record parsed, with ``decode`` every message decoded with its schema) and its episode record
    (``/episode/result`` and the ``episode`` metadata) equals the line less ``wall_time_s``; else what is wrong."""
    if not path.exists():
        return "no MCAP file"
    try:
        ep = read_episode(path, decode=decode)
    except InputError as e:
        text = str(e)
        return text[len(str(path)) + 2:] if text.startswith(f"{path}: ") else text
    return episode_problem(ep, record.to_json())


def episode_problem(ep: dict, record: dict) -> str | None:
    """None if the episode file read by :func:`rig.io.mcap_reader.read_episode` holds ``record`` (its journal
    line, less ``wall_time_s``) on ``/episode/result`` and as its ``episode`` metadata, else what differs."""
    want = jsonable(comparable(record))
    got = ep["record"]
    meta = {k: decode_metadata_value(v) for k, v in ep["metadata"].items()}
    for what, have in (("record on /episode/result", got), (f"{METADATA_NAME!r} metadata record", meta)):
        if have != want:
            keys = sorted(k for k in set(have) | set(want) if have.get(k, KeyError) != want.get(k, KeyError))
            return (f"the MCAP's {what} differs from the journal line "
                    f"({', '.join(keys[:6])}{', ...' if len(keys) > 6 else ''})")
    return None


def record_problems(r: EpisodeRecord, position: int, history: list[EpisodeRecord], name: str, object_id: int | None,
                    cfg: Config, campaign_seed: int, schedule: list[str]) -> list[str]:
    """The rules one record of object ``name`` breaks, as the record at ``position`` of its object's stream after
    ``history`` (the records before it)."""
    p = cfg.protocol
    out = _identity_problems(r, position, name, object_id, p, schedule)
    retry = r.retry or 0
    if object_id is not None:
        out += _seed_problems(r, object_id, campaign_seed, retry)
    if retry > p.max_retries:
        out.append(f"{r.episode_id}: retry {retry} above protocol.max_retries = {p.max_retries}")
    want_ratio = protocol.success_ratio_of(history)
    out += _ratio_problems(r, want_ratio)
    if r.invalid is None:
        out += _valid_problems(r, want_ratio, cfg)
    else:
        out += _invalid_problems(r, retry, p.max_retries)
    return out


def _identity_problems(r: EpisodeRecord, position: int, name: str, object_id: int | None, p: ProtocolConfig,
                       schedule: list[str]) -> list[str]:
    """The record's attempt, episode id, object id, placement and scan pose against the stream and the
    protocol."""
    out: list[str] = []
    eid, a = r.episode_id, r.attempt
    if a != position:
        out.append(f"{eid}: attempt {a} where attempt {position} comes next")
    if eid != protocol.episode_id(name, a):
        out.append(f"{eid}: episode_id does not match object/attempt {protocol.episode_id(name, a)}")
    if object_id is not None and r.object_id != object_id:
        out.append(f"{eid}: object_id {r.object_id} != {object_id}")
    if 0 <= a < p.attempts and r.placement != schedule[a]:
        out.append(f"{eid}: placement {r.placement!r}, the schedule says {schedule[a]!r}")
    if r.scan_index != protocol.scan_index(a, p.scan_poses):
        out.append(f"{eid}: scan_index {r.scan_index} != attempt mod {p.scan_poses} "
                   f"= {protocol.scan_index(a, p.scan_poses)}")
    return out


def _seed_problems(r: EpisodeRecord, object_id: int, campaign_seed: int, retry: int) -> list[str]:
    """The record's seed and its earlier tries' seeds against those derived from the campaign seed."""
    out: list[str] = []
    eid, a = r.episode_id, r.attempt
    retries = r.retries or []
    if r.seed != protocol.episode_seed(campaign_seed, object_id, a, retry):
        out.append(f"{eid}: seed {r.seed} is not the one derived from the campaign seed "
                   f"(attempt {a}, retry {retry})")
    if [t["retry"] for t in retries] != list(range(retry)):
        out.append(f"{eid}: retry {retry} but retries lists tries {[t['retry'] for t in retries]} "
                   f"(expected {list(range(retry))})")
    for t in retries:
        if t["seed"] != protocol.episode_seed(campaign_seed, object_id, a, t["retry"]):
            out.append(f"{eid}: the seed {t['seed']} of try {t['retry']} is not the one derived from the "
                       f"campaign seed")
        if not t["invalid"]:
            out.append(f"{eid}: try {t['retry']} was retried without an invalid reason")
    return out


def _ratio_problems(r: EpisodeRecord, want_ratio: float) -> list[str]:
    """The record's success ratio before it against the one its object's earlier records give."""
    got_ratio = r.success_ratio_before
    if not isinstance(got_ratio, (int, float)) or not math.isclose(got_ratio, want_ratio, abs_tol=1e-9):
        return [f"{r.episode_id}: success_ratio_before {got_ratio} != {want_ratio:.6f} "
                f"(successes / valid attempts so far)"]
    return []


def _valid_problems(r: EpisodeRecord, want_ratio: float, cfg: Config) -> list[str]:
    """A valid record's pool (the 80% rule), candidates, rank and labels."""
    p, n_cand = cfg.protocol, cfg.candidates.n_candidates
    out: list[str] = []
    eid = r.episode_id
    want_pool = "top" if p.selection == "top" else choose_pool(want_ratio, p.success_threshold)
    if r.pool != want_pool:
        out.append(f"{eid}: pool {r.pool!r}, the 80% rule at ratio {want_ratio:.3f} says {want_pool!r}")
    n = r.n_candidates
    if n is None or n > n_cand or (n < n_cand and not r.candidates_exhausted):
        out.append(f"{eid}: {n} candidates, expected {n_cand}"
                   + (" (and the sampler was not exhausted)" if n is not None and n < n_cand else ""))
    out += _rank_problems(r, n or 0, p.pool_size)
    if not isinstance(r.success, bool) or not isinstance(r.stable, bool):
        out.append(f"{eid}: a valid episode needs boolean success and stable labels")
    elif r.stable and not r.success:
        out.append(f"{eid}: stable without success")
    return out


def _rank_problems(r: EpisodeRecord, n: int, pool_size: int) -> list[str]:
    """The executed candidate's rank against its pool (the top or the bottom ``pool_size`` of ``n``)."""
    eid, rank = r.episode_id, r.candidate_rank
    if not isinstance(rank, int):
        return [f"{eid}: candidate_rank {rank!r} is not an integer"]
    if r.pool == "top" and not 0 <= rank < min(pool_size, n):
        return [f"{eid}: rank {rank} outside the top {pool_size}"]
    if r.pool == "bottom" and not max(0, n - pool_size) <= rank < n:
        return [f"{eid}: rank {rank} outside the bottom {pool_size} of {n}"]
    return []


def _invalid_problems(r: EpisodeRecord, retry: int, max_retries: int) -> list[str]:
    """An invalid record: no labels, and retried until the protocol's maximum."""
    out: list[str] = []
    eid, invalid = r.episode_id, r.invalid
    if r.success is not None or r.stable is not None:
        out.append(f"{eid}: invalid ({invalid}) but carries labels")
    if retry < max_retries:
        out.append(f"{eid}: invalid ({invalid}) after {retry} retries, but protocol.max_retries = "
                   f"{max_retries} allows another try")
    else:
        out.append(f"{eid}: {EXHAUSTED}: still invalid after {retry} retries, the maximum ({invalid})")
    return out


#: The words of the two retry-outcome violations (an attempt left invalid): the data is whole, the campaign did
#: not reach a labelled try (``report`` reports such attempts; ``export`` needs every attempt labelled).
_OUTCOME_WORDS = ("allows another try", EXHAUSTED)


def is_outcome(violation: str) -> bool:
    return any(w in violation for w in _OUTCOME_WORDS)


class Campaign:
    """A campaign directory read for checking: its configuration, ``[campaign]`` table and journal lines."""

    def __init__(self, directory: Path, command: str):
        self.directory = d = Path(directory)
        if not d.is_dir():
            raise InputError(f"{d}: not a directory")
        refuse_if_running(d, command)
        self.config, camp = read_campaign_config(d)
        self.table = camp
        self.seed = int(camp["seed"])
        self.objects: list[str] = list(camp["objects"])
        self.object_ids: dict[str, int] = dict(zip(self.objects, camp["object_ids"]))
        self.has_journal = (d / JOURNAL).exists() or (d / JOURNAL).is_symlink()
        self.lines = read_journal_lines(d)
        self.schedule = protocol.placement_schedule(self.config.protocol.attempts, self.config.protocol.upright)

    def malformed(self) -> list[str]:
        return [ln.problem for ln in self.lines if ln.problem is not None]

    def records(self) -> list[EpisodeRecord]:
        """The well-formed lines' records, in journal order."""
        return [EpisodeRecord.from_json(ln.record) for ln in self.lines if ln.problem is None]

    def by_object(self) -> dict[str, list[EpisodeRecord]]:
        out: dict[str, list[EpisodeRecord]] = {}
        for r in self.records():
            out.setdefault(r.object, []).append(r)
        return out

    def rule_problems(self, complete: bool = True) -> list[str]:
        """Every rule broken by the well-formed records; with ``complete``, also the attempts missing."""
        p = self.config.protocol
        out: list[str] = []
        by_obj = self.by_object()
        for name in by_obj:
            if name not in self.objects:
                out.append(f"{name}: object not in the campaign's objects")
        for name in self.objects:
            rs = sorted(by_obj.get(name, []), key=lambda r: r.attempt)
            attempts = [r.attempt for r in rs]
            if attempts != list(range(p.attempts)):
                dup = sorted({a for a in attempts if attempts.count(a) > 1})
                miss = sorted(set(range(p.attempts)) - set(attempts))
                extra = sorted(set(attempts) - set(range(p.attempts)))
                if dup or extra or (complete and miss) or attempts != list(range(len(attempts))):
                    out.append(f"{name}: attempts are not 0..{p.attempts - 1} once each (missing "
                               f"{miss[:10]}{'...' if len(miss) > 10 else ''}, duplicated {dup}, extra {extra})")
            if complete:
                n_up = sum(1 for r in rs if r.placement == "upright")
                n_drop = sum(1 for r in rs if r.placement == "drop")
                if n_up != p.upright or n_drop != p.attempts - p.upright:
                    out.append(f"{name}: {n_up} upright / {n_drop} drop placements, expected "
                               f"{p.upright} / {p.attempts - p.upright}")
            history: list[EpisodeRecord] = []
            seen: set[int] = set()
            for r in rs:
                if r.attempt in seen:
                    continue          # a duplicate: reported above
                seen.add(r.attempt)
                out += record_problems(r, r.attempt, history, name, self.object_ids.get(name), self.config,
                                       self.seed, self.schedule)
                history.append(r)
        return out


def orphan_files(directory: Path, attempts: Iterable[tuple[str, int]]) -> list[Path]:
    """Episode files under ``episodes/`` that no journal line names; ``attempts``: the lines' (object, attempt)."""
    named = {mcap_path(directory, obj, attempt) for obj, attempt in attempts}
    root = Path(directory) / "episodes"
    if not root.is_dir():
        return []
    return sorted(f for f in root.glob("*/*.mcap") if f not in named)


def stamp_problems(camp: Campaign) -> list[str]:
    """The campaign's objects and the robot's assets against the digests its stamp records, one line per object
    (or the assets) that no longer matches (:func:`rig.campaign.digests.digest_problems`); a stamp made before
    digests is said on stderr, as it cannot be verified."""
    if not has_digests(camp.table):
        say(f"note: {camp.directory / CONFIG} predates the stamp's file digests: its objects and the robot's "
            f"assets are not verified")
        return []
    return [f"stamp: {p}" for p in digest_problems(camp.table)]


def check_campaign(directory: Path, check_files: bool = True, quick: bool = False) -> list[str]:
    """All violations of the protocol in a campaign directory (empty list = none). ``quick``: the episode
    files' summary and metadata only, instead of every CRC, record and message."""
    camp = Campaign(Path(directory), "check")
    d = camp.directory
    if not camp.has_journal:
        raise InputError(f"{d}: no {JOURNAL}")
    out = camp.malformed()
    out += camp.rule_problems(complete=True)
    out += stamp_problems(camp)
    if check_files:
        seen: set[str] = set()
        for r in camp.records():
            if r.object not in camp.objects or r.episode_id in seen:
                continue
            seen.add(r.episode_id)
            path = mcap_path(d, r.object, r.attempt)
            prob = mcap_problem(path, r.episode_id) if quick else file_problem(path, r)
            if prob:
                out.append(f"{r.episode_id}: {prob}")
        for f in orphan_files(d, ((r.object, r.attempt) for r in camp.records())):
            out.append(f"{f.relative_to(d)}: an episode file without a journal line")
    return out


def readable_campaign(directory: Path, command: str) -> tuple[Campaign, dict[str, Any]]:
    """A campaign for ``report`` / ``export``: refused (InputError) while it runs, when a journal line is
    malformed (naming the file and the line) or when its records break the protocol's rules (naming the first
    and the count: ``check`` lists them all). Returns the campaign and its completeness:
    ``{"missing": {object: [attempt, ...]}, "unlabelled": {object: [attempt, ...]}}``."""
    camp = Campaign(Path(directory), command)
    bad = camp.malformed()
    if bad:
        raise InputError(bad[0] + (f" (and {len(bad) - 1} more bad lines)" if len(bad) > 1 else ""))
    rules = [v for v in camp.rule_problems(complete=False) if not is_outcome(v)]
    if rules:
        more = f" (and {len(rules) - 1} more)" if len(rules) > 1 else ""
        raise InputError(f"{camp.directory}: the journal breaks the protocol's rules: {rules[0]}{more}; "
                         f"`collect.py check {camp.directory}` lists them")
    n = camp.config.protocol.attempts
    by_obj = camp.by_object()
    missing, unlabelled = {}, {}
    for name in camp.objects:
        rs = by_obj.get(name, [])
        have = {r.attempt for r in rs}
        if len(have) < n:
            missing[name] = sorted(set(range(n)) - have)
        bad_a = sorted(r.attempt for r in rs if r.invalid is not None)
        if bad_a:
            unlabelled[name] = bad_a
    return camp, {"missing": missing, "unlabelled": unlabelled}
