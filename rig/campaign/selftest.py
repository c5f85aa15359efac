"""`collect.py selftest`: the protocol checked end to end in a few minutes of CPU, for a user's CI.

Three steps, each a command of its own, run in one process on a small campaign:

1. **campaign**: ``run`` over a few objects (:data:`DEFAULT_OBJECTS`, :data:`DEFAULT_ATTEMPTS` attempts each, upright
   and drop placements) into a new directory;
2. **check**: ``check`` in full: the protocol's rules over the journal, and every episode file read byte by byte
   (every CRC, every record parsed, every message decoded, the file's record equal to its journal line);
3. **re-run and replay** one episode (:func:`pick_episode`: the last attempt of the first object): simulated again
   exactly as the campaign ran it, its episode file must come out byte for byte the same and its record equal
   to the journal's; then ``replay`` re-simulates it from the file alone (seed and ``config.toml``) and
   compares the labels.

:func:`run_selftest` returns the verdict, one line: ``selftest: PASS ...`` or ``selftest: FAIL ...`` naming the
first problem of each failed step; the problems themselves are returned too (the command prints them on stderr).
"""

from __future__ import annotations

import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from rig.campaign import protocol
from rig.campaign.check import check_campaign
from rig.campaign.journal import mcap_path, read_campaign_config, read_journal
from rig.campaign.runner import run_campaign
from rig.campaign.spec import CampaignSpec
from rig.campaign.stream import ObjectJob, StreamRunner
from rig.episode.record import EpisodeRecord
from rig.episode.scan_poses import scan_poses_for
from rig.errors import InputError
from rig.io.replay import replay_file

#: The objects of the default self-test: a can, a bottle and a box (three shapes, three grasps).
DEFAULT_OBJECTS = "diced_tomatoes_can,salt,soap_box"
DEFAULT_ATTEMPTS = 8        # per object: every scan pose twice, the 80% rule's both pools
DEFAULT_UPRIGHT = 3         # and both placements, in the full protocol's proportion (25 of 75)


@dataclass
class SelftestResult:
    """What :func:`run_selftest` found: ``ok``, the verdict line, each failed step's problems, seconds per step."""

    ok: bool
    verdict: str
    problems: list[str] = field(default_factory=list)
    seconds: dict[str, float] = field(default_factory=dict)
    out: Path | None = None


def pick_episode(records: list[EpisodeRecord], objects: tuple[str, ...]) -> EpisodeRecord:
    """The episode re-run and replayed: the last attempt of the first object (it depends on every earlier one
    through the success ratio)."""
    mine = [r for r in records if r.object == objects[0]]
    if not mine:
        raise InputError(f"the campaign has no episode of {objects[0]!r}")
    return max(mine, key=lambda r: r.attempt)


def rerun_problems(out: Path, records: list[EpisodeRecord], record: EpisodeRecord) -> list[str]:
    """Simulate ``record``'s attempt again as the campaign ran it (its configuration, scan poses, seed and success
    ratio): the problems found comparing the new episode file and record with the campaign's."""
    cfg, table = read_campaign_config(out)
    p = cfg.protocol
    name, attempt = record.object, int(record.attempt)
    earlier = sorted((r.to_json() for r in records if r.object == name and r.attempt < attempt),
                     key=lambda r: r["attempt"])
    job = ObjectJob(config_toml=cfg.to_toml(), object_name=name, object_id=int(record.object_id),
                    campaign_seed=int(table["seed"]), attempts=p.attempts, upright=p.upright, start_attempt=attempt,
                    history=(), scan_poses=tuple(scan_poses_for(cfg.camera)))
    stream = StreamRunner(job)
    try:
        new, data = stream.attempt(attempt, protocol.success_ratio(earlier), None)
    finally:
        stream.close()
    assert data is not None         # no campaign directory given: the episode file comes back as bytes
    problems = []
    old = mcap_path(out, name, attempt).read_bytes()
    if data != old:
        at = next((i for i, (a, b) in enumerate(zip(old, data)) if a != b), min(len(old), len(data)))
        problems.append(f"{record.episode_id}: simulated again, its episode file differs from byte {at} "
                        f"({len(data)} bytes, the campaign's {len(old)})")
    want = {k: v for k, v in record.to_json().items() if k != "wall_time_s"}
    got = {k: v for k, v in new.items() if k != "wall_time_s"}
    for k in sorted(set(want) | set(got)):
        if want.get(k) != got.get(k):
            problems.append(f"{record.episode_id}: simulated again, {k} = {got.get(k)!r}, the journal's "
                            f"{want.get(k)!r}")
    return problems


def run_selftest(objects: str = DEFAULT_OBJECTS, attempts: int = DEFAULT_ATTEMPTS,
                 upright: int | None = DEFAULT_UPRIGHT, seed: int = 0, workers: int = 1, out: str | Path | None = None,
                 config_path: str | None = None) -> SelftestResult:
    """Run the self-test (module docstring). ``out``: keep the campaign there (a new or empty directory);
    without it the campaign goes into a temporary directory, removed at the end. InputError on bad input,
    before anything is written."""
    keep = out is not None
    where = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="rig-selftest-")) / "campaign"
    try:
        spec = CampaignSpec.from_args(objects=objects, attempts=attempts, upright=upright, seed=seed,
                                      config_path=config_path, out=where)
        seconds: dict[str, float] = {}
        failed: list[tuple[str, list[str]]] = []

        t0 = time.perf_counter()
        run_campaign(spec, workers=workers, progress=False)
        seconds["campaign"] = time.perf_counter() - t0
        records = read_journal(where)

        t0 = time.perf_counter()
        violations = check_campaign(where)
        seconds["check"] = time.perf_counter() - t0
        if violations:
            failed.append(("check", violations))

        pick = pick_episode(records, spec.objects)
        t0 = time.perf_counter()
        rerun = rerun_problems(where, records, pick)
        seconds["re-run"] = time.perf_counter() - t0
        if rerun:
            failed.append(("re-run", rerun))
        t0 = time.perf_counter()
        ok, lines = replay_file(mcap_path(where, pick.object, int(pick.attempt)))
        seconds["replay"] = time.perf_counter() - t0
        if not ok:
            failed.append(("replay", lines[1:] or lines))
    finally:
        if not keep:
            shutil.rmtree(where.parent, ignore_errors=True)

    total = sum(seconds.values())
    n_obj = len(spec.objects)
    n_ep, n_obj = len(records), len(spec.objects)
    what = (f"{n_ep} episode{'s' if n_ep != 1 else ''} ({n_obj} object{'s' if n_obj > 1 else ''} x "
            f"{spec.config.protocol.attempts} attempts, seed {spec.seed}) in {total:.0f} s")
    if not failed:
        verdict = (f"selftest: PASS: {what}; check: no violations; {pick.episode_id} simulated again byte for "
                   f"byte; replay: labels match")
        return SelftestResult(True, verdict, [], seconds, where if keep else None)
    problems = [f"{step}: {p}" for step, ps in failed for p in ps]
    verdict = f"selftest: FAIL: {what}; " + "; ".join(
        f"{step}: {len(ps)} problem{'s' if len(ps) > 1 else ''} (first: {ps[0]})" for step, ps in failed)
    return SelftestResult(False, verdict, problems, seconds, where if keep else None)
