"""Opening a campaign directory for writing: a fresh campaign checked and started, a resumed one verified.

One writer per campaign: the directory's lock (:mod:`rig.campaign.lock`) is held from the open to the end of the
run. A fresh run refuses a directory that already holds a campaign or anything else (the user's files are never
overwritten), and a configuration whose camera cannot see the workspace from any scan pose, before writing
anything.

Resume verifies what it keeps: every journal line type-checked, each object's records taken in order while they
obey the protocol's rules (placement, scan pose, seed derived as the campaign derives it, retries, success
ratio, pool, labels: :func:`rig.campaign.check.record_problems`) and their episode file is whole and holds the
same record (:func:`rig.campaign.check.file_problem`). From an object's first record that fails, everything is
run again (each such decision is printed on stderr); a journal line cut by a kill is dropped, and the temporary
files of an interrupted writer are removed.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

from rig.atomic import atomic_write, is_temporary, make_dirs
from rig.behaviour import resume_mismatch
from rig.campaign import protocol
from rig.campaign.check import EXHAUSTED, comparable, file_problem, record_problems
from rig.campaign.journal import CONFIG, JOURNAL, mcap_path, read_campaign_config, read_journal_lines
from rig.campaign.lock import LOCK, CampaignLock, refuse_if_written
from rig.campaign.spec import CampaignSpec
from rig.campaign.stream import ObjectJob
from rig.config import Config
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


def check_fresh_out(out: Path) -> None:
    """A fresh campaign goes into a new or empty directory (a lock file left by an earlier run aside)."""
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


def verified_records(spec: CampaignSpec) -> list[dict]:
    """The journal's records that resume keeps: per object, in order, while they obey the rules and their episode
    file is whole and holds them (see the module docstring). Every record dropped is reported on stderr."""
    out = spec.out
    cfg = spec.config
    schedule = protocol.placement_schedule(cfg.protocol.attempts, cfg.protocol.upright)
    by_obj: dict[str, list[tuple[EpisodeRecord, dict]]] = {n: [] for n in spec.objects}
    notes: list[str] = []
    for ln in read_journal_lines(out):
        if ln.problem is not None:
            notes.append(f"{ln.problem}: dropped")
            continue
        r = EpisodeRecord.from_json(ln.record)
        if r.object not in by_obj:
            notes.append(f"{out / JOURNAL}: line {ln.lineno}: object {r.object!r} is not in this campaign: dropped")
            continue
        by_obj[r.object].append((r, ln.record))
    kept: list[dict] = []
    for name, oid in zip(spec.objects, spec.object_ids):
        stream: list[EpisodeRecord] = []
        lines: list[dict] = []             # the journal's lines of the records kept, as they are
        for r, line in by_obj[name]:
            a = r.attempt
            if isinstance(a, int) and 0 <= a < len(stream):
                if comparable(r.to_json()) != comparable(stream[a].to_json()):
                    notes.append(f"{r.episode_id}: a second, different journal line: dropped (the first is kept)")
                continue
            if len(stream) >= cfg.protocol.attempts:
                notes.append(f"{r.episode_id}: beyond the campaign's {cfg.protocol.attempts} attempts: dropped")
                continue
            probs = [v for v in record_problems(r, len(stream), stream, name, oid, cfg, spec.seed, schedule)
                     if EXHAUSTED not in v]
            if not probs:
                path = mcap_path(out, name, a)
                if (path.exists() or path.is_symlink()) and not path.is_file():
                    raise InputError(f"--resume: {path} is not a regular file: move it away to redo that episode")
                fp = file_problem(path, r, decode=False)
                if fp:
                    probs = [f"{r.episode_id}: {fp}"]
            if probs:
                notes.append(f"{probs[0]}: {name} runs again from attempt {len(stream)}")
                break
            stream.append(r)
            lines.append(line)
        kept += lines
    for text in notes[:20]:
        warn(f"resume: {text}")
    if len(notes) > 20:
        warn(f"resume: ... and {len(notes) - 20} more")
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


def open_campaign(spec: CampaignSpec, resume: bool) -> OpenCampaign:
    """Lock the campaign directory, write (fresh) or verify (resume) what it holds, and list the remaining work.
    Refusals (InputError) leave the directory as it was."""
    out = spec.out
    made: list[Path] = []
    if resume:
        if not (out / CONFIG).exists():
            raise InputError(f"--resume: {out} holds no campaign (no {CONFIG})")
        lock = CampaignLock.acquire(out, "--out")
        try:
            old_cfg, old_camp = read_campaign_config(out)
            if old_cfg != spec.config or old_camp.get("seed") != spec.seed or \
                    list(old_camp.get("objects", [])) != list(spec.objects):
                raise InputError(f"--resume: {out} was made with another configuration "
                                 f"(seed, objects or settings differ from {out / CONFIG})")
            why = resume_mismatch(old_camp)
            if why:
                raise InputError(f"--resume: {out} cannot be continued by this rig: {why}; the episodes still to "
                                 f"run would not be the ones its finished episodes belong with (finish it with the "
                                 f"rig that made it, or start a new campaign)")
            episodes = out / "episodes"
            if (episodes.exists() or episodes.is_symlink()) and not episodes.is_dir():
                raise InputError(f"--resume: {episodes} is not a directory")
            remove_stale_temporaries(out)
            kept = verified_records(spec)
            poses = None
        except BaseException:
            lock.release()
            raise
    else:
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
        kept = []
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
