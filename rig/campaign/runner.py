"""Campaigns: the full protocol over many objects, resumable, on local worker processes or Ray.

The directory's files are those of :mod:`rig.campaign.journal`. While a campaign runs, journal lines arrive in
completion order; when it ends the journal is rewritten in canonical order (object id, attempt), so the result
does not depend on the number of workers, the backend or interruptions.

Each object is a stream: its attempts run in order in one worker (the 80% rule reads that object's success
ratio so far), and the episode seed depends only on (campaign seed, object id, attempt, retry). An attempt that
ends invalid is tried again with the next retry's seed, at most ``protocol.max_retries`` times
(:mod:`rig.campaign.protocol`). A worker builds its model once per object and resets it per episode.

One writer per campaign: ``run`` holds the directory's lock (:mod:`rig.campaign.lock`) for its whole life, and a
second ``run`` into the same directory is refused naming the holder's pid. A fresh run refuses a directory that
already holds a campaign or anything else (the user's files are never overwritten), and a configuration whose
camera cannot see the workspace from any scan pose, before writing anything.

Resume verifies what it keeps: every journal line type-checked, each object's records taken in order while they
obey the protocol's rules (placement, scan pose, seed derived as the campaign derives it, retries, success
ratio, pool, labels: :func:`rig.campaign.check.record_problems`) and their episode file is whole and holds the
same record (:func:`rig.campaign.check.file_problem`). From an object's first record that fails, everything is
run again (each such decision is printed on stderr); a journal line cut by a kill is dropped, and the temporary
files of an interrupted writer are removed.

Several campaigns at once (:func:`run_campaigns`, ``run --seed 0,1,2``): one campaign per seed, each in its own
directory ``DIR/seed_<seed>/`` (a normal campaign directory: ``check``, ``report``, ``export`` and a one-seed
``--resume`` take it as it is), run together: every (seed, object) is a stream, all the streams share the
workers (local or Ray), each still sequential. ``DIR`` holds the seeds' directories and its own ``.lock`` (one
writer for the whole run). A fresh run needs a new or empty ``DIR``; ``--resume`` continues each seed's campaign
that is there (verified as above) and starts the seeds that are not there yet. A campaign's results depend only on
its own seed, configuration and objects, so each seed's directory is the one a run of that seed alone gives.

Stopping: SIGINT (Ctrl-C), SIGTERM and SIGHUP all stop a run the same way (:class:`CampaignInterrupted`, a
``KeyboardInterrupt``): the worker processes are ended (a worker removes its temporary file as it stops, and dies
with its parent even after a kill -9), every finished episode stays in the journal, and nothing is left under a
final name that is not whole. A signal that was ignored when the run started (``nohup``) stays ignored.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import multiprocessing as mp
import os
import queue
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from rig.behaviour import resume_mismatch, stamp
from rig.campaign import protocol
from rig.campaign.journal import (CONFIG, JOURNAL, SUMMARY, JournalAppender, canonical_order, mcap_path,
                                  read_campaign_config, read_journal, read_journal_lines, summarize, write_journal)
from rig.campaign.lock import LOCK, CampaignLock, refuse_if_written
from rig.campaign.progress import Progress
from rig.config import Config, load_config
from rig.errors import MAX_SEED, InputError
from rig.errors import say as warn
from rig.io.atomic import atomic_write, is_temporary, make_dirs
from rig.signals import Interrupted, stop_on_signals
from rig.workers import worker_start_method

__all__ = ["CONFIG", "JOURNAL", "SUMMARY", "CampaignInterrupted", "CampaignSpec", "ObjectJob", "campaign_specs",
           "format_seeds", "mcap_path", "parse_seeds", "read_campaign_config", "read_journal",
           "run_campaign", "run_campaigns", "run_object_job", "seed_dir", "summarize"]

#: The most campaigns one run takes (``--seed 0-9999``: 15 million episodes of the default protocol).
MAX_SEEDS = 10_000


@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign is: the configuration, the objects, the seed and the output directory."""

    config: Config
    objects: tuple[str, ...]
    object_ids: tuple[int, ...]
    seed: int
    out: Path
    config_source: str = "the default configuration"

    @classmethod
    def from_args(cls, objects: str, attempts: int | None, upright: int | None, seed: int,
                  config_path: str | None, out: str | Path) -> "CampaignSpec":
        from rig.model.objects import catalog, resolve_objects
        if str(out).strip() == "":
            raise InputError("--out '': an empty directory name (give the campaign directory)")
        if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
            raise InputError(f"--seed {seed}: expected an integer 0..2^63-1")
        cfg = load_config(config_path)
        changes = {}
        if attempts is not None:
            changes["attempts"] = attempts
            if upright is None:
                # the paper's proportion (25 of 75 upright) when only the number of attempts is given
                upright = round(attempts * cfg.protocol.upright / cfg.protocol.attempts)
        if upright is not None:
            changes["upright"] = upright
        if changes:
            a = changes.get("attempts", cfg.protocol.attempts)
            u = changes.get("upright", cfg.protocol.upright)
            if u > a:
                raise InputError(f"--upright {u}: above --attempts {a}")
            cfg = cfg.replace(protocol=changes)
        names = resolve_objects(objects)
        ids = {row["name"]: int(row["id"]) for row in catalog()}
        return cls(config=cfg, objects=tuple(names), object_ids=tuple(ids[n] for n in names), seed=int(seed),
                   out=Path(out), config_source="the default configuration" if config_path is None
                   else f"config {config_path}")

    def campaign_table(self) -> dict[str, Any]:
        """The ``[campaign]`` table of ``config.toml``: the seed, the objects and the stamp of the rig that makes
        the campaign (:func:`rig.behaviour.stamp`)."""
        return {"seed": self.seed, "objects": list(self.objects), "object_ids": list(self.object_ids), **stamp()}

    def config_text(self) -> str:
        import tomli_w
        d = self.config.to_dict()
        d["campaign"] = self.campaign_table()
        return tomli_w.dumps(d)


def parse_seeds(text: str, flag: str = "--seed") -> tuple[int, ...]:
    """``--seed`` (or the option ``flag``, which errors name): one seed, or several as a comma-separated list whose
    items may be inclusive ranges ``A-B`` (``0,1,2``, ``0-9``, ``3,10-12``); each 0..2^63-1, none twice, at most
    :data:`MAX_SEEDS`."""
    seeds: list[int] = []
    items = str(text).split(",")
    for item in items:
        item = item.strip()
        lo, dash, hi = item.partition("-")
        try:
            a = int(lo.strip(), 10)
            b = int(hi.strip(), 10) if dash else a
        except ValueError:
            raise InputError(f"{flag} {text}: {item!r} is not a seed (an integer, or a range A-B)") from None
        for v in (a, b):
            if not 0 <= v <= MAX_SEED:
                raise InputError(f"{flag} {text}: {v} is outside 0..2^63-1")
        if b < a:
            raise InputError(f"{flag} {text}: the range {item} runs backwards")
        if len(seeds) + (b - a + 1) > MAX_SEEDS:
            raise InputError(f"{flag} {text}: more than {MAX_SEEDS} seeds")
        seeds.extend(range(a, b + 1))
    if len(set(seeds)) != len(seeds):
        twice = next(v for v in seeds if seeds.count(v) > 1)
        raise InputError(f"{flag} {text}: seed {twice} is given twice")
    return tuple(seeds)


def format_seeds(seeds) -> str:
    """The ``--seed`` text of ``seeds`` (runs of three or more consecutive seeds as ranges):
    ``parse_seeds(format_seeds(s)) == tuple(s)``."""
    out, seeds, i = [], list(seeds), 0
    while i < len(seeds):
        j = i
        while j + 1 < len(seeds) and seeds[j + 1] == seeds[j] + 1:
            j += 1
        if j - i >= 2:
            out.append(f"{seeds[i]}-{seeds[j]}")
        else:
            out += [str(v) for v in seeds[i:j + 1]]
        i = j + 1
    return ",".join(out)


def seed_dir(root: str | Path, seed: int) -> Path:
    """The campaign directory of ``seed`` in a run of several seeds into ``root``."""
    return Path(root) / f"seed_{int(seed)}"


def campaign_specs(objects: str, attempts: int | None, upright: int | None, seeds, config_path: str | None,
                   out: str | Path) -> list[CampaignSpec]:
    """The campaigns of ``run``: one seed, a campaign in ``out``; several, one campaign per seed in
    ``out/seed_<seed>/`` (:func:`seed_dir`), all with the same configuration and objects."""
    seeds = (seeds,) if isinstance(seeds, int) else tuple(seeds)
    if not seeds:
        raise InputError("--seed: no seed given")
    if str(out).strip() == "":
        raise InputError("--out '': an empty directory name (give the campaign directory)")
    first = CampaignSpec.from_args(objects, attempts, upright, seeds[0], config_path,
                                   out if len(seeds) == 1 else seed_dir(out, seeds[0]))
    rest = []
    for s in seeds[1:]:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= MAX_SEED:
            raise InputError(f"--seed {s}: expected an integer 0..2^63-1")
        rest.append(dataclasses.replace(first, seed=int(s), out=seed_dir(out, s)))
    return [first, *rest]


#: A stop signal ended the run (:mod:`rig.signals`: SIGINT, SIGTERM and SIGHUP all take the path of Ctrl-C).
CampaignInterrupted = Interrupted


# ----------------------------------------------------------------------------------------------- the work


@dataclass(frozen=True)
class ObjectJob:
    """One object's remaining attempts: everything a worker needs, picklable."""

    config_toml: str
    object_name: str
    object_id: int
    campaign_seed: int
    attempts: int
    upright: int
    start_attempt: int
    history: tuple  # ((valid, success), ...) of the attempts already journalled, in order
    scan_poses: tuple = ()  # the campaign's scan poses, found once by the parent (empty: the worker searches)

    def earlier_outcomes(self) -> list[dict]:
        """The journalled attempts as the records :func:`rig.campaign.protocol.success_ratio` reads."""
        return [{"invalid": None if valid else "x", "success": success} for valid, success in self.history]


def run_object_job(job: ObjectJob, mcap_dir: Path | None, live=None) -> Iterator[tuple[dict, bytes | None]]:
    """Run one object's remaining attempts in order; yield (record, mcap bytes or None if written to disk).

    With ``mcap_dir`` the MCAP files are written there directly (local workers share the disk); without it
    the bytes come back to the caller (Ray workers on other machines). ``live``
    (:class:`rig.io.live.LiveOptions`): serve the episodes live as they are simulated.
    """
    stream = StreamRunner(job, live)
    history = job.earlier_outcomes()
    try:
        for attempt in range(job.start_attempt, job.attempts):
            record, data = stream.attempt(attempt, protocol.success_ratio(history), mcap_dir)
            history.append(record)
            yield record, data
    finally:
        stream.close()


class StreamRunner:
    """The episode runner of one stream (one object of one campaign): its configuration, placement schedule
    and model, built once. Each attempt depends only on the job, the attempt and the success ratio before it,
    not on which runner or process ran the stream's earlier attempts (a resumed or a moved stream gives the
    same episodes)."""

    def __init__(self, job: ObjectJob, live=None):
        from rig.config import config_from_toml
        from rig.episode.runner import EpisodeRunner
        from rig.episode.scan_poses import remember_scan_poses

        self.job = job
        self.cfg = config_from_toml(job.config_toml, source="campaign config")
        remember_scan_poses(self.cfg.camera, job.scan_poses)
        self.runner = EpisodeRunner(self.cfg, job.object_name, live=live, calibration_seed=job.campaign_seed)
        self.schedule = protocol.placement_schedule(job.attempts, job.upright)

    def attempt(self, attempt: int, ratio: float, mcap_dir: Path | None) -> tuple[dict, bytes | None]:
        """Attempt ``attempt`` (retries included) at success ratio ``ratio``: its record (JSON values) and, without
        ``mcap_dir``, its episode file's bytes (with it, the file is written into that campaign directory)."""
        import tempfile

        from rig.episode.runner import write_episode_file
        from rig.io.episode_record import jsonable
        job = self.job
        ctx = run_attempt(self.runner, self.cfg, job.campaign_seed, job.object_id, attempt, self.schedule[attempt],
                          ratio)
        if mcap_dir is not None:          # a local worker: straight into the campaign directory
            path = mcap_path(mcap_dir, job.object_name, attempt)
            path.parent.mkdir(parents=True, exist_ok=True)
            write_episode_file(path, ctx)
            data = None
        else:                             # a Ray task: the bytes go back to the driver, which writes them
            with tempfile.TemporaryDirectory() as td:
                path = Path(td) / "episode.mcap"
                write_episode_file(path, ctx)
                data = path.read_bytes()
        return jsonable(ctx.record.to_json()), data

    def close(self) -> None:
        self.runner.close()


def run_attempt(runner, cfg: Config, campaign_seed: int, object_id: int, attempt: int, placement: str,
                ratio: float):
    """One attempt: tries until one is valid, at most ``protocol.max_retries`` retries, each with the seed of
    its retry. Returns the last try's finished episode context; its record carries ``retry`` and ``retries``
    (the earlier tries' retry number, seed and invalid reason)."""
    from rig.episode.context import EpisodeSpec
    tries: list[dict] = []
    for retry in range(cfg.protocol.max_retries + 1):
        seed = protocol.episode_seed(campaign_seed, object_id, attempt, retry)
        ctx = runner.run_episode(EpisodeSpec(attempt=attempt, placement=placement,
                                             scan_index=protocol.scan_index(attempt, cfg.protocol.scan_poses),
                                             seed=seed, success_ratio_before=ratio))
        ctx.record.retry = retry
        ctx.record.retries = [dict(t) for t in tries] or None
        if ctx.record.invalid is None or retry == cfg.protocol.max_retries:
            return ctx
        tries.append({"retry": retry, "seed": seed, "invalid": ctx.record.invalid})
    raise AssertionError("unreachable")


PR_SET_PDEATHSIG = 1


def _die_with_parent(parent_pid: int) -> None:
    """In a worker: receive SIGTERM when the parent dies (Linux), and stop at once if it already has."""
    try:
        import ctypes
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM))
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:
        raise CampaignInterrupted(signal.SIGTERM)


_STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}


def _report(results: "mp.Queue", item) -> None:
    """Put ``item`` on the results queue with the stop signals held back until it is in: a Ctrl-C handled
    inside ``put`` would leave the queue's lock taken, and the worker's last report would then wait for it
    until the parent killed it."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        results.put(item)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def _local_worker(tasks: "mp.Queue", results: "mp.Queue", parent_pid: int, live=None,
                  cached: int = 1) -> None:
    """A local worker process: runs attempts ((stream id, campaign key, campaign directory, job, attempt,
    success ratio)) until it takes None, and writes their episode files into their campaign directories;
    records go back on ``results``. It keeps the runners of the ``cached`` streams it ran last."""
    def stop(signum, frame):
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise CampaignInterrupted(signum)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGHUP, stop)
    signal.signal(signal.SIGINT, signal.default_int_handler)   # Ctrl-C raises here even if the parent ignored it
    runners: dict[int, StreamRunner] = {}     # by stream id, least recently used first
    try:
        _die_with_parent(parent_pid)
        import rig.episode.runner  # noqa: F401  (spawned: the heavy imports, while the parent checks the campaign)
        from threadpoolctl import threadpool_limits
        threadpool_limits(limits=1)   # forked: the parent's BLAS and OpenMP pools came with it (see WORKER_ENV)
        while True:
            task = tasks.get()
            if task is None:         # nothing left
                return
            sid, key, out_dir, job, attempt, ratio = task
            stream = runners.pop(sid, None) or StreamRunner(job, live)
            runners[sid] = stream
            while len(runners) > cached:
                runners.pop(next(iter(runners))).close()
            record, _ = stream.attempt(attempt, ratio, Path(out_dir))
            _report(results, ("record", (sid, key, record)))
    except KeyboardInterrupt as e:   # stopped by the parent (or Ctrl-C): the episode's temporary file is gone
        results.cancel_join_thread()
        _report(results, ("stopped", getattr(e, "signal_name", "SIGINT")))
        os._exit(1)                  # at once: nothing of this process is left to save
    except OSError as e:             # a full disk, a permission: the parent reports it as an OSError
        _report(results, ("oserror", (e.errno, e.strerror, e.filename)))
    except BaseException as e:       # report and stop; the parent turns it into exit 1
        import traceback
        _report(results, ("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    finally:
        _report(results, ("done", os.getpid()))
        # nothing left to clean up: the parent's SIGTERM may end this process at once, even in its atexit
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        signal.signal(signal.SIGHUP, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        for stream in runners.values():
            with contextlib.suppress(Exception):
                stream.close()


# ----------------------------------------------------------------------------------------------- the directory


def preflight(config: Config, source: str) -> list:
    """Refuse (InputError) a configuration that validates but can never run: a camera (resolution, focal
    length, depth range) from which no reachable scan pose sees the whole workspace. Returns the scan poses,
    which the workers then take instead of searching again."""
    from rig.episode.scan_poses import scan_poses_for
    c = config.camera
    try:
        return scan_poses_for(c)
    except RuntimeError as e:
        raise InputError(f"{source}: the camera settings (camera.width_px = {c.width_px}, height_px = "
                         f"{c.height_px}, fx_px = {c.fx_px:g}, fy_px = {c.fy_px:g}, min_range_m = {c.min_range_m:g}, "
                         f"max_range_m = {c.max_range_m:g}) cannot work: {e}") from None


def _check_fresh_out(out: Path) -> None:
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


def _undo_dirs(made: list[Path]) -> None:
    """Remove the folders a refused fresh run created (called while it holds the lock)."""
    for p in made:
        with contextlib.suppress(OSError):
            (p / LOCK).unlink(missing_ok=True)
            p.rmdir()


def remove_stale_temporaries(out: Path) -> list[Path]:
    """Temporary files (:mod:`rig.io.atomic`'s ``.<name>.<random>.tmp``) left in the campaign directory by a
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
    from rig.campaign.check import EXHAUSTED, comparable, file_problem, record_problems
    out = spec.out
    cfg = spec.config
    schedule = protocol.placement_schedule(cfg.protocol.attempts, cfg.protocol.upright)
    by_obj: dict[str, list[dict]] = {n: [] for n in spec.objects}
    notes: list[str] = []
    for ln in read_journal_lines(out):
        if ln.problem is not None:
            notes.append(f"{ln.problem}: dropped")
            continue
        r = ln.record
        if r["object"] not in by_obj:
            notes.append(f"{out / JOURNAL}: line {ln.lineno}: object {r['object']!r} is not in this campaign: dropped")
            continue
        by_obj[r["object"]].append(r)
    kept: list[dict] = []
    for name, oid in zip(spec.objects, spec.object_ids):
        stream: list[dict] = []
        for r in by_obj[name]:
            a = r["attempt"]
            if isinstance(a, int) and 0 <= a < len(stream):
                if comparable(r) != comparable(stream[a]):
                    notes.append(f"{r['episode_id']}: a second, different journal line: dropped (the first is kept)")
                continue
            if len(stream) >= cfg.protocol.attempts:
                notes.append(f"{r['episode_id']}: beyond the campaign's {cfg.protocol.attempts} attempts: dropped")
                continue
            probs = [v for v in record_problems(r, len(stream), stream, name, oid, cfg, spec.seed, schedule)
                     if EXHAUSTED not in v]
            if not probs:
                path = mcap_path(out, name, a)
                if (path.exists() or path.is_symlink()) and not path.is_file():
                    raise InputError(f"--resume: {path} is not a regular file: move it away to redo that episode")
                fp = file_problem(path, r, decode=False)
                if fp:
                    probs = [f"{r['episode_id']}: {fp}"]
            if probs:
                notes.append(f"{probs[0]}: {name} runs again from attempt {len(stream)}")
                break
            stream.append(r)
        kept += stream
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
            _undo_dirs(list(self.made))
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
        _check_fresh_out(out)
        poses = preflight(spec.config, spec.config_source)     # a table, or searched once per camera and process
        made = make_dirs(out, "--out")
        # refused here, the directory belongs to the run that holds the lock: leave it alone
        lock = CampaignLock.acquire(out, "--out")
        try:
            _check_fresh_out(out)          # again, under the lock: two fresh runs cannot both pass
            atomic_write(out / CONFIG, spec.config_text())
        except BaseException:
            _undo_dirs(made)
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
        _check_fresh_out(root)
        preflight(specs[0].config, specs[0].config_source)
        made = make_dirs(root, "--out")
    try:
        root_lock = CampaignLock.acquire(root, "--out")
    except BaseException:
        _undo_dirs(made)
        raise
    opened: list[OpenCampaign] = []
    try:
        if not resume:
            _check_fresh_out(root)         # again, under the lock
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
        _undo_dirs(made)
        root_lock.release()
        raise
    return root_lock, opened


def run_campaign(spec: CampaignSpec, workers: int = 1, backend: str = "local", ray_address: str | None = None,
                 resume: bool = False, progress: bool = True, live=None, ray_pip: bool = False) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary. ``live`` (:class:`rig.io.live.LiveOptions`, local
    backend): serve the episodes live, local worker k on port + k. ``ray_pip``: see :func:`run_campaigns`."""
    return run_campaigns([spec], workers, backend, ray_address, resume, progress, live, ray_pip=ray_pip)[0]


def run_campaigns(specs: list[CampaignSpec], workers: int = 1, backend: str = "local",
                  ray_address: str | None = None, resume: bool = False, progress: bool = True, live=None,
                  root: str | Path | None = None, ray_pip: bool = False) -> list[dict[str, Any]]:
    """Run (or resume) several campaigns at once, all their streams sharing the workers; returns each one's
    summary, in order. One campaign: ``root`` None and the campaign in its own ``out``; several (one per seed):
    ``root`` the run's directory and each ``spec.out`` in it (:func:`campaign_specs`). ``ray_pip`` (Ray
    backend): the cluster installs the dependencies, pinned to this machine's versions
    (:mod:`rig.campaign.ray_backend`)."""
    if not specs:
        raise InputError("no campaign to run")
    if root is None and len(specs) > 1:
        raise InputError("several campaigns need the run's directory (root)")
    versions = None
    if backend == "ray":
        from rig.campaign.ray_backend import connect_ray
        # before anything is written: a bad address or a cluster without our dependencies writes nothing
        versions = connect_ray(ray_address, workers, pip=ray_pip)
    n_objects = sum(len(s.objects) for s in specs)
    with stop_on_signals(), contextlib.ExitStack() as stack:
        pool = None
        if backend == "local" and workers > 1 and n_objects > 1:
            # started first: the workers' start-up (imports) overlaps the checks below (and a scan-pose search)
            pool = stack.enter_context(LocalPool(min(workers, n_objects), live))
        root_lock, opened = open_campaigns(specs, resume, None if root is None else Path(root))
        try:
            return _run(opened, workers, backend, ray_address, progress, live, versions, pool)
        finally:
            for o in opened:
                o.lock.release()
            if root_lock is not None:
                root_lock.release()


def _remaining(stream: tuple[int, Path, ObjectJob]) -> int:
    job = stream[2]
    return job.attempts - job.start_attempt


def _run(opened: list[OpenCampaign], workers, backend, ray_address, progress, live=None,
         versions=None, pool: "LocalPool | None" = None) -> list[dict[str, Any]]:
    ids = [dict(zip(o.spec.objects, o.spec.object_ids)) for o in opened]
    total = sum(len(o.spec.objects) * o.spec.config.protocol.attempts for o in opened)
    bar = Progress(total, sum(len(o.kept) for o in opened), progress)
    # rewrite each journal with the kept records only (drops a cut line and what failed verification), then append
    for o, oid in zip(opened, ids):
        write_journal(o.spec.out, canonical_order(o.kept, oid))
    records = [list(o.kept) for o in opened]
    # every stream of every campaign, longest first so that the workers stay busy to the end (a stable sort:
    # ties keep the campaigns' order, then the objects')
    streams = sorted(((k, o.spec.out, job) for k, o in enumerate(opened) for job in o.jobs),
                     key=lambda s: -_remaining(s))
    try:
        with contextlib.ExitStack() as stack:
            journals = [stack.enter_context(JournalAppender(o.spec.out)) for o in opened]

            def journal_record(key: int, record: dict) -> None:
                journals[key].append(record)
                records[key].append(record)
                bar.add(record)

            if streams:
                if backend == "ray":
                    from rig.campaign.ray_backend import run_ray
                    run_ray(streams, workers, ray_address, journal_record, versions)
                elif pool is None:
                    from threadpoolctl import threadpool_limits
                    # one worker, one core, as in a pool's workers: a BLAS pool of more threads only spins
                    with threadpool_limits(limits=1):
                        for key, out, job in streams:
                            for record, _ in run_object_job(job, out, live):
                                journal_record(key, record)
                else:
                    pool.run(streams, journal_record)
    finally:
        bar.close()
    summaries = []
    for o, oid, recs in zip(opened, ids, records):
        recs = canonical_order(recs, oid)
        write_journal(o.spec.out, recs)
        summary = summarize(recs, list(o.spec.objects))
        atomic_write(o.spec.out / SUMMARY, json.dumps(summary, indent=2) + "\n")
        summaries.append(summary)
    return summaries


# One worker = one core: keep the numeric libraries and Mesa's software rasteriser single-threaded inside
# each worker, so that N workers do not fight over the cores (a user's own setting wins).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}


#: The most streams a local worker takes turns between; each keeps its runner in the worker (model, planning
#: model, camera and GL context: about 70 MB once it has run an episode), within half the memory available.
MAX_ACTIVE_STREAMS = 10
RUNNER_MB = 75


def _available_mb() -> float | None:
    """The memory available to new processes (``MemAvailable``, Linux), MB; None where it cannot be read."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def active_streams(n_streams: int, workers: int, available_mb: float | None) -> int:
    """How many streams each local worker takes turns between: its even share, at most
    ``MAX_ACTIVE_STREAMS``, and no more runners (one spare) than half of ``available_mb`` holds."""
    share = min(MAX_ACTIVE_STREAMS, -(-n_streams // max(workers, 1)))
    if available_mb is not None:
        share = min(share, int(0.5 * available_mb / (workers * RUNNER_MB)) - 1)
    return max(1, share)


@dataclass
class _Stream:
    """The parent's state of one stream in a local pool."""

    sid: int
    key: int
    out: Path
    job: ObjectJob
    next_attempt: int
    history: list
    owner: int | None = None     # the worker that ran its last attempt
    busy: bool = False           # an attempt is running
    last_run: int = -1           # when its last attempt was handed out (a counter)

    @property
    def remaining(self) -> int:
        return self.job.attempts - self.next_attempt


def pick_stream(worker: int, streams: list, active: int, steal: bool):
    """The stream ``worker`` runs next in a local pool, of those waiting (not running, attempts left): a new
    one while it has fewer than ``active`` unfinished streams, else its own with the most attempts left (the
    longest waiting on a tie), else a new one; with ``steal`` (and ``active`` > 1), else another worker's with
    the most attempts left. None: nothing for it now. ``streams``: objects with ``owner`` (the worker that ran
    the last attempt, None before the first), ``busy``, ``remaining`` and ``last_run``."""
    ready = [s for s in streams if not s.busy and s.remaining > 0]
    new = [s for s in ready if s.owner is None]
    own = sum(1 for s in streams if s.owner == worker and s.remaining > 0)
    if new and own < active:
        return new[0]
    mine = [s for s in ready if s.owner == worker]
    if mine:
        return max(mine, key=lambda s: (s.remaining, -s.last_run))
    if new:
        return new[0]
    if steal and active > 1 and ready:
        return max(ready, key=lambda s: (s.remaining, -s.last_run))
    return None


class LocalPool:
    """Local worker processes, started before the campaign is checked so that their start-up overlaps it:
    forked from this process where that is safe, else spawned (:func:`rig.workers.worker_start_method`).

    :meth:`run` hands them the streams one attempt at a time. Each stream stays sequential (the 80% rule
    needs every earlier outcome); the streams are shared out evenly and a worker takes turns between its own
    (at most ``MAX_ACTIVE_STREAMS``, within the memory: :func:`active_streams`), so that they all advance
    together; a worker whose streams are done takes over a waiting one of a busy worker. So no worker idles
    while a stream is waiting, and the workers end together, however the objects' episode costs differ.
    Where a stream's attempt runs does not change it (:class:`StreamRunner`). With the live view each worker
    runs one stream at a time to its end (a viewer follows one object). A context manager: leaving it stops
    every worker still running (a refused campaign, Ctrl-C); none outlives it."""

    def __init__(self, workers: int, live=None):
        self.start_method = worker_start_method()
        if self.start_method == "fork":
            import rig.episode.runner  # noqa: F401  (once, here: every worker inherits it)
        ctx = mp.get_context(self.start_method)
        self.live = live is not None
        self._tasks = [ctx.Queue() for _ in range(workers)]
        self._results: mp.Queue = ctx.Queue()
        self.procs = [ctx.Process(target=_local_worker, daemon=True,
                                  args=(self._tasks[k], self._results, os.getpid(),
                                        None if live is None else live.for_worker(k), MAX_ACTIVE_STREAMS + 1))
                      for k in range(workers)]
        saved = {k: os.environ.get(k) for k in WORKER_ENV}
        for k, v in WORKER_ENV.items():
            os.environ.setdefault(k, v)   # inherited by the workers (forked ones limit their inherited pools)
        try:
            for p in self.procs:
                p.start()
        except BaseException:
            _end_workers(self.procs)
            raise
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v

    def __enter__(self) -> "LocalPool":
        return self

    def __exit__(self, *exc) -> None:
        _end_workers(self.procs)
        # the task queues' feeder threads end with their queues: a later pool in this process can fork again
        for q in (*self._tasks, self._results):
            q.close()
            q.join_thread()

    def run(self, streams: list[tuple[int, Path, ObjectJob]], journal_record) -> None:
        """Run ``streams`` ((campaign key, campaign directory, job), started in the order given);
        ``journal_record(key, record)`` for each finished episode. The first failure stops the pool."""
        state = [_Stream(sid=i, key=key, out=Path(out), job=job, next_attempt=job.start_attempt,
                         history=job.earlier_outcomes())
                 for i, (key, out, job) in enumerate(streams)]
        procs, rq = self.procs, self._results
        active = 1 if self.live else active_streams(len(state), len(procs), _available_mb())
        idle = set(range(len(procs)))
        clock = 0
        done: set[int] = set()
        error: list[BaseException] = []

        def dispatch() -> None:
            # every idle worker first takes its own or a new stream; only then may one take over a stream
            # another worker is busy beside (a stream whose own worker is idle stays with it)
            nonlocal clock
            for steal in (False, True):
                for w in sorted(idle):
                    s = pick_stream(w, state, active, steal)
                    if s is None:
                        continue
                    s.busy, s.owner, s.last_run = True, w, clock
                    clock += 1
                    idle.discard(w)
                    self._tasks[w].put((s.sid, s.key, str(s.out), s.job, s.next_attempt,
                                        protocol.success_ratio(s.history)))

        def handle(kind: str, payload) -> None:
            if kind == "record":
                sid, key, record = payload
                s = state[sid]
                s.busy = False
                s.next_attempt += 1
                s.history.append(record)
                idle.add(s.owner)
                journal_record(key, record)
            elif kind == "oserror":
                error.append(OSError(*payload))
            elif kind == "stopped":
                error.append(RuntimeError(f"a campaign worker was stopped ({payload})"))
            elif kind == "error":
                error.append(RuntimeError(f"a campaign worker failed: {payload}"))
            elif kind == "done":
                done.add(payload)

        try:
            dispatch()
            while not error and any(s.remaining > 0 for s in state):
                try:
                    handle(*rq.get(timeout=1.0))
                except queue.Empty:
                    dead = [p for p in procs if not p.is_alive() and p.pid not in done]
                    if dead:
                        # a worker died without a word (killed): take what is left, then stop
                        with contextlib.suppress(queue.Empty):
                            while True:
                                handle(*rq.get_nowait())
                        if not error:
                            error.append(RuntimeError(f"{len(dead)} worker(s) died without finishing (killed?); "
                                                      f"the journal keeps every finished episode"))
                    continue
                dispatch()
            if not error:              # every stream is done: the workers exit on their own
                for t in self._tasks:
                    t.put(None)
                deadline = time.monotonic() + 5.0
                with contextlib.suppress(queue.Empty):
                    while len(done) < len(procs) and time.monotonic() < deadline:
                        handle(*rq.get(timeout=max(0.01, deadline - time.monotonic())))
        finally:
            _end_workers(procs)
        if error:
            raise error[0]


def _end_workers(procs: list, grace_s: float = 3.0) -> None:
    """Stop the workers still running (SIGTERM: each removes its temporary file and exits), then kill what is
    left after ``grace_s``; no worker outlives the run."""
    for p in procs:
        if p.pid is not None and p.is_alive():
            with contextlib.suppress(OSError):
                p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        if p.pid is not None:
            p.join(timeout=max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.pid is not None and p.is_alive():
            with contextlib.suppress(OSError):
                p.kill()
            p.join(timeout=1.0)
