"""Opening a campaign directory for writing: a fresh campaign checked and started, a resumed one verified.

One writer per campaign: the directory's lock (:mod:`rig.campaign.lock`) is held from the open to the end of the
run. A fresh run refuses a directory that already holds a campaign or anything else (the user's files are never
overwritten), a directory inside another campaign, and a configuration whose camera cannot see the workspace from
any scan pose, before writing anything.

Resume refuses a campaign made with another configuration, by a rig of another behaviour or libraries
(:func:`rig.behaviour.resume_mismatch`), or whose objects or robot assets no longer match the digests of its stamp
(:func:`rig.campaign.digests.digest_problems`); one made before the stamp carried digests is continued with a
warning, and the digests of the files it continues with are recorded.

Resume verifies what it keeps: every journal line type-checked, each object's records taken in order while they
obey the protocol's rules (placement, scan pose, seed derived as the campaign derives it, retries, success
ratio, pool, labels: :func:`rig.campaign.check.record_problems`) and their episode file is whole and holds the
same record (:func:`rig.campaign.check.file_problem`). From an object's first record that fails, everything is
run again (each such decision is printed on stderr); a journal line cut by a kill is dropped, the temporary
files of an interrupted writer are removed, and so are the episode files that no kept journal line names (one
line on stderr: an attempt still to run writes its file again).
"""

from __future__ import annotations

import contextlib
import os
import tomllib
from dataclasses import dataclass
from pathlib import Path

import tomli_w

from rig.atomic import atomic_write, is_temporary, make_dirs
from rig.behaviour import resume_mismatch
from rig.campaign import protocol
from rig.campaign.check import EXHAUSTED, comparable, file_problem, orphan_files, record_problems
from rig.campaign.digests import digest_problems, has_digests, rig_digests
from rig.campaign.journal import CONFIG, JOURNAL, mcap_path, read_campaign_config, read_journal_lines
from rig.campaign.lock import LOCK, CampaignLock, refuse_if_written
from rig.campaign.spec import CampaignSpec
from rig.campaign.stream import ObjectJob
from rig.config import Config, read_toml_text
from rig.episode.record import EpisodeRecord
from rig.episode.scan_poses import scan_poses_for
from rig.errors import InputError
from rig.errors import say as warn

__all__ = ["OpenCampaign", "open_campaign", "open_campaigns", "preflight", "remove_stale_temporaries",
           "verified_records"]

def preflight(config: Config, source: str) -> list:
    """Refuse (InputError) a configuration that validates but can never run: a camera (resolution, focal
    length, depth range) from which no reachable scan pose sees the whole workspace. Returns the scan poses,
    which the workers then take instead of searching again."""
    c = config.camera
    try:
        return scan_poses_for(c)
    except RuntimeError as e:
        raise InputError(f"{source}: the camera settings (camera.width_px = {c.width_px}, height_px = "
                         f"{c.height_px}, fx_px = {c.fx_px:g}, fy_px = {c.fy_px:g}, min_range_m = {c.min_range_m:g}, "
                         f"max_range_m = {c.max_range_m:g}) cannot work: {e}") from None


def is_campaign(directory: Path) -> bool:
    """Whether ``directory`` holds a campaign: a journal, or a ``config.toml`` with a ``[campaign]`` table (a
    ``config.toml`` of anything else is not one)."""
    if (directory / JOURNAL).is_file():
        return True
    try:
        return "campaign" in tomllib.loads(read_toml_text(directory / CONFIG))
    except (InputError, tomllib.TOMLDecodeError):
        return False


def enclosing_campaign(out: Path) -> Path | None:
    """The campaign directory ``out`` would be inside (its nearest parent that holds a campaign), or None."""
    for parent in Path(os.path.abspath(out)).parents:
        if (parent / CONFIG).is_file() or (parent / JOURNAL).is_file():
            if is_campaign(parent):
                return parent
    return None


def check_fresh_out(out: Path) -> None:
    """A fresh campaign goes into a new or empty directory (a lock file left by an earlier run aside), not
    inside another campaign."""
    inside = enclosing_campaign(out)
    if inside is not None:
        raise InputError(f"--out {out}: inside the campaign {inside} (a campaign cannot hold another one; give a "
                         f"directory outside it)")
    if out.exists() or out.is_symlink():
        if not out.is_dir():
            raise InputError(f"--out {out}: not a directory")
        if (out / CONFIG).exists() or (out / JOURNAL).exists():
            raise InputError(f"--out {out}: already holds a campaign (use --resume to continue it)")
        try:
            other = sorted(e.name for e in out.iterdir() if e.name != LOCK)
        except OSError as e:
            raise InputError(f"--out {out}: cannot list it ({e.strerror})") from None
        if other:
            raise InputError(f"--out {out}: not empty and not a campaign (it holds {other[0]!r}"
                             f"{f' and {len(other) - 1} more' if len(other) > 1 else ''}); a new campaign "
                             f"needs a new or empty directory")
        if not os.access(out, os.W_OK | os.X_OK):
            raise InputError(f"--out {out}: not writable")
        return
    probe = out.parent
    while not (probe.exists() or probe.is_symlink()):
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"--out {out}: {probe} is not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"--out {out}: not writable ({probe})")


def undo_dirs(made: list[Path]) -> None:
    """Remove the folders a refused fresh run created (called while it holds the lock)."""
    for p in made:
        with contextlib.suppress(OSError):
            (p / LOCK).unlink(missing_ok=True)
            p.rmdir()


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Temporary files (:mod:`rig.atomic`'s ``.<name>.<random>.tmp``) left in the campaign directory by a
    writer that was killed; called under the lock, so none belongs to a live writer."""
    gone = []
    dirs = [out] + ([d for d in (out / "episodes").iterdir() if d.is_dir()] if (out / "episodes").is_dir() else [])
    for d in dirs:
        for f in d.iterdir():
            if is_temporary(f.name) and f.is_file():
                with contextlib.suppress(OSError):
                    f.unlink()
                    gone.append(f)
    return gone


def _journal_by_object(spec: CampaignSpec, notes: list[str]) -> dict[str, list[tuple[EpisodeRecord, dict]]]:
    """The journal's well-formed records of each of the campaign's objects, in journal order, each with its line
    as written; every other line is noted as dropped."""
    by_obj: dict[str, list[tuple[EpisodeRecord, dict]]] = {n: [] for n in spec.objects}
    for ln in read_journal_lines(spec.out):
        if ln.problem is not None:
            notes.append(f"{ln.problem}: dropped")
            continue
        assert ln.record is not None        # a line without a problem holds its record
        r = EpisodeRecord.from_json(ln.record)
        if r.object not in by_obj:
            notes.append(f"{spec.out / JOURNAL}: line {ln.lineno}: object {r.object!r} is not in this campaign: "
                         f"dropped")
            continue
        by_obj[r.object].append((r, ln.record))
    return by_obj


def _first_problem(spec: CampaignSpec, r: EpisodeRecord, stream: list[EpisodeRecord], name: str, oid: int,
                   schedule: list[str]) -> str | None:
    """The first reason not to keep ``r`` as the next record of ``name``'s stream: a protocol rule it breaks
    (an attempt left invalid after the last retry is kept), or its episode file not whole or not holding it."""
    probs = [v for v in record_problems(r, len(stream), stream, name, oid, spec.config, spec.seed, schedule)
             if EXHAUSTED not in v]
    if probs:
        return probs[0]
    path = mcap_path(spec.out, name, r.attempt)
    if (path.exists() or path.is_symlink()) and not path.is_file():
        raise InputError(f"--resume: {path} is not a regular file: move it away to redo that episode")
    fp = file_problem(path, r, decode=False)
    return f"{r.episode_id}: {fp}" if fp else None


def _verified_stream(spec: CampaignSpec, name: str, oid: int, records: list[tuple[EpisodeRecord, dict]],
                     schedule: list[str], notes: list[str]) -> list[dict]:
    """The journal lines of ``name``'s records that resume keeps, as written: in order, up to the first that
    fails (a repeated attempt or one beyond the campaign's attempts is dropped and the next looked at)."""
    attempts = spec.config.protocol.attempts
    stream: list[EpisodeRecord] = []
    lines: list[dict] = []
    for r, line in records:
        a = r.attempt
        if isinstance(a, int) and 0 <= a < len(stream):
            if comparable(r.to_json()) != comparable(stream[a].to_json()):
                notes.append(f"{r.episode_id}: a second, different journal line: dropped (the first is kept)")
            continue
        if len(stream) >= attempts:
            notes.append(f"{r.episode_id}: beyond the campaign's {attempts} attempts: dropped")
            continue
        problem = _first_problem(spec, r, stream, name, oid, schedule)
        if problem:
            notes.append(f"{problem}: {name} runs again from attempt {len(stream)}")
            break
        stream.append(r)
        lines.append(line)
    return lines


def _say_notes(notes: list[str], limit: int = 20) -> None:
    for text in notes[:limit]:
        warn(f"resume: {text}")
    if len(notes) > limit:
        warn(f"resume: ... and {len(notes) - limit} more")


def verified_records(spec: CampaignSpec) -> list[dict]:
    """The journal's records that resume keeps: per object, in order, while they obey the rules and their episode
    file is whole and holds them (see the module docstring), as the journal's lines. Every record dropped is
    reported on stderr."""
    cfg = spec.config
    schedule = protocol.placement_schedule(cfg.protocol.attempts, cfg.protocol.upright)
    notes: list[str] = []
    by_obj = _journal_by_object(spec, notes)
    kept: list[dict] = []
    for name, oid in zip(spec.objects, spec.object_ids):
        kept += _verified_stream(spec, name, oid, by_obj[name], schedule, notes)
    _say_notes(notes)
    return kept


@dataclass
class OpenCampaign:
    """A campaign opened for writing: its lock (held), the records resume keeps, the streams left to run, and
    what a fresh open created (so that a refusal can take it back)."""

    spec: CampaignSpec
    lock: CampaignLock
    kept: list[dict]
    jobs: list[ObjectJob]
    fresh: bool = False
    made: tuple[Path, ...] = ()

    def undo(self) -> None:
        """Take back a fresh open (its config.toml and the folders it made) and release the lock; a resumed
        campaign is only released."""
        if self.fresh:
            with contextlib.suppress(OSError):
                (self.spec.out / CONFIG).unlink(missing_ok=True)
            undo_dirs(list(self.made))
        self.lock.release()


def _refuse_another_rig(spec: CampaignSpec, old_cfg: Config, old_camp: dict) -> None:
    """Refuse (InputError) to resume a campaign made with another configuration, seed or objects, by a rig of
    another behaviour or libraries, or with other object or asset files (its digests)."""
    out = spec.out
    if old_cfg != spec.config or old_camp.get("seed") != spec.seed or \
            list(old_camp.get("objects", [])) != list(spec.objects):
        raise InputError(f"--resume: {out} was made with another configuration "
                         f"(seed, objects or settings differ from {out / CONFIG})")
    how = "finish it with the rig that made it, or start a new campaign"
    why = resume_mismatch(old_camp)
    if not why:
        changed = digest_problems(old_camp)
        more = f" (and {len(changed) - 1} more: `collect.py check {out}` lists them)" if len(changed) > 1 else ""
        why = changed[0] + more if changed else None
        how = "restore the files it was made with, or start a new campaign"
    if why:
        raise InputError(f"--resume: {out} cannot be continued by this rig: {why}; the episodes still to "
                         f"run would not be the ones its finished episodes belong with ({how})")


def _record_digests(spec: CampaignSpec, old_camp: dict) -> None:
    """A campaign made before stamps carried digests: warn that its files cannot be verified, and record the
    digests of the files it is continued with (``config.toml`` rewritten with them, nothing else changed)."""
    out = spec.out
    warn(f"resume: {out / CONFIG} predates the stamp's file digests: the objects' catalogue entries and files "
         f"and the robot's assets cannot be verified against those its episodes were made with; it continues "
         f"with the present ones, whose digests it now records")
    data = tomllib.loads(read_toml_text(out / CONFIG, what="campaign config"))
    data["campaign"].update(spec.digests if spec.digests is not None else rig_digests(spec.objects))
    atomic_write(out / CONFIG, tomli_w.dumps(data))


def remove_unjournalled_files(out: Path, kept: list[dict]) -> list[Path]:
    """Remove the episode files that no kept journal line names (a writer killed between the file and its line,
    or a line resume dropped), saying so in one line: a file is kept only with its verified line, and an attempt
    still to run writes its file again."""
    gone = orphan_files(out, ((r["object"], r["attempt"]) for r in kept))
    for f in gone:
        f.unlink(missing_ok=True)
    if gone:
        names = ", ".join(str(f.relative_to(out)) for f in gone[:3])
        warn(f"resume: removed {len(gone)} episode file(s) that no kept journal line names ({names}"
             f"{', ...' if len(gone) > 3 else ''}); the attempts still to run write theirs again")
    return gone


def _open_resumed(spec: CampaignSpec) -> tuple[CampaignLock, list[dict]]:
    """Lock a campaign to resume, refuse it if this rig cannot continue it, and verify its records."""
    out = spec.out
    if not (out / CONFIG).exists():
        raise InputError(f"--resume: {out} holds no campaign (no {CONFIG})")
    lock = CampaignLock.acquire(out, "--out")
    try:
        old_cfg, old_camp = read_campaign_config(out)
        _refuse_another_rig(spec, old_cfg, old_camp)
        episodes = out / "episodes"
        if (episodes.exists() or episodes.is_symlink()) and not episodes.is_dir():
            raise InputError(f"--resume: {episodes} is not a directory")
        remove_stale_temporaries(out)
        kept = verified_records(spec)
        remove_unjournalled_files(out, kept)
        if not has_digests(old_camp):
            _record_digests(spec, old_camp)
    except BaseException:
        lock.release()
        raise
    return lock, kept


def _open_fresh(spec: CampaignSpec) -> tuple[CampaignLock, list[Path], list]:
    """Check, create and lock a fresh campaign's directory and write its ``config.toml``; returns the lock, the
    folders created and the scan poses."""
    out = spec.out
    refuse_if_written(out)             # a run writing it now: named, as the lock's refusal names it
    check_fresh_out(out)
    poses = preflight(spec.config, spec.config_source)     # a table, or searched once per camera and process
    made = make_dirs(out, "--out")
    # refused here, the directory belongs to the run that holds the lock: leave it alone
    lock = CampaignLock.acquire(out, "--out")
    try:
        check_fresh_out(out)          # again, under the lock: two fresh runs cannot both pass
        atomic_write(out / CONFIG, spec.config_text())
    except BaseException:
        undo_dirs(made)
        lock.release()
        raise
    return lock, made, poses


def _jobs(spec: CampaignSpec, kept: list[dict], poses: list | None) -> list[ObjectJob]:
    """The streams left to run: each object's attempts from the first not kept."""
    by_obj: dict[str, list[dict]] = {n: [] for n in spec.objects}
    for r in kept:
        by_obj[r["object"]].append(r)
    jobs = []
    p = spec.config.protocol
    for name, oid in zip(spec.objects, spec.object_ids):
        done = by_obj[name]
        if len(done) >= p.attempts:
            continue
        if poses is None:
            poses = preflight(spec.config, spec.config_source)
        hist = tuple((r.get("invalid") is None, bool(r.get("success"))) for r in done)
        jobs.append(ObjectJob(config_toml=spec.config.to_toml(), object_name=name, object_id=oid,
                              campaign_seed=spec.seed, attempts=p.attempts, upright=p.upright,
                              start_attempt=len(done), history=hist,
                              scan_poses=tuple(poses)))
    return jobs


def open_campaign(spec: CampaignSpec, resume: bool) -> OpenCampaign:
    """Lock the campaign directory, write (fresh) or verify (resume) what it holds, and list the remaining work.
    Refusals (InputError) leave the directory as it was."""
    if resume:
        lock, kept = _open_resumed(spec)
        made: list[Path] = []
        poses = None
    else:
        lock, made, poses = _open_fresh(spec)
        kept = []
    try:
        jobs = _jobs(spec, kept, poses)
    except BaseException:
        OpenCampaign(spec, lock, kept, [], fresh=not resume, made=tuple(made)).undo()
        raise
    return OpenCampaign(spec, lock, kept, jobs, fresh=not resume, made=tuple(made))


def open_campaigns(specs: list[CampaignSpec], resume: bool, root: Path | None = None
                   ) -> tuple[CampaignLock | None, list[OpenCampaign]]:
    """Open every campaign of a run (:func:`open_campaign`); with ``root`` (a run of several seeds) under the
    lock of ``root`` itself, a fresh run into a new or empty ``root``, a resumed one continuing the seeds that are
    there and starting the others. A refusal takes back whatever this call created and releases every lock."""
    if root is None:
        return None, [open_campaign(specs[0], resume)]
    root = Path(root)
    made: list[Path] = []
    if resume:
        if not root.is_dir():
            raise InputError(f"--resume: {root} is not a directory")
        present = [s for s in specs if (s.out / CONFIG).exists() or (s.out / CONFIG).is_symlink()]
        if not present:
            raise InputError(f"--resume: {root} holds none of these campaigns (no "
                             f"{specs[0].out.name}/{CONFIG}, ...): start them without --resume")
    else:
        check_fresh_out(root)
        preflight(specs[0].config, specs[0].config_source)
        made = make_dirs(root, "--out")
    try:
        root_lock = CampaignLock.acquire(root, "--out")
    except BaseException:
        undo_dirs(made)
        raise
    opened: list[OpenCampaign] = []
    try:
        if not resume:
            check_fresh_out(root)         # again, under the lock
        for spec in specs:
            if resume and ((spec.out / CONFIG).exists() or (spec.out / CONFIG).is_symlink()):
                opened.append(open_campaign(spec, resume=True))
                continue
            if resume:
                warn(f"resume: {spec.out} holds no campaign yet: seed {spec.seed} starts")
            opened.append(open_campaign(spec, resume=False))
    except BaseException:
        for o in reversed(opened):
            o.undo()
        undo_dirs(made)
        root_lock.release()
        raise
    return root_lock, opened
