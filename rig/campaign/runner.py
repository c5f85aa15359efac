"""Campaigns: the full protocol over many objects, resumable, on local worker processes or Ray.

The directory's files are those of :mod:`rig.campaign.journal`. While a campaign runs, journal lines arrive in
completion order; when it ends the journal is rewritten in canonical order (object id, attempt), so the result
does not depend on the number of workers, the backend or interruptions.

Each object is a stream: its attempts run in order in one worker (the 80% rule reads that object's success
ratio so far), and the episode seed depends only on (campaign seed, object id, attempt). A worker builds its
model once per object and resets it per episode. Resume reads the journal, keeps every record whose MCAP file
exists, and redoes only what is missing; a journal line cut by a kill is dropped.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import queue
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

from rig.campaign import protocol
from rig.campaign.journal import (CONFIG, JOURNAL, SUMMARY, JournalAppender, canonical_order, mcap_path,
                                  read_campaign_config, read_journal, summarize, write_journal)
from rig.campaign.progress import Progress
from rig.config import Config, load_config
from rig.errors import InputError
from rig.io.atomic import atomic_write

__all__ = ["CONFIG", "JOURNAL", "SUMMARY", "CampaignSpec", "ObjectJob", "mcap_path", "prepare",
           "read_campaign_config", "read_journal", "run_campaign", "run_object_job", "summarize"]

@dataclass(frozen=True)
class CampaignSpec:
    """What a campaign is: the configuration, the objects, the seed and the output directory."""

    config: Config
    objects: tuple[str, ...]
    object_ids: tuple[int, ...]
    seed: int
    out: Path

    @classmethod
    def from_args(cls, objects: str, attempts: int | None, upright: int | None, seed: int,
                  config_path: str | None, out: str | Path) -> "CampaignSpec":
        from rig.model.objects import catalog, resolve_objects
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
                   out=Path(out))

    def campaign_table(self) -> dict[str, Any]:
        return {"seed": self.seed, "objects": list(self.objects), "object_ids": list(self.object_ids)}

    def config_text(self) -> str:
        import tomli_w
        d = self.config.to_dict()
        d["campaign"] = self.campaign_table()
        return tomli_w.dumps(d)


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


def run_object_job(job: ObjectJob, mcap_dir: Path | None, live=None) -> Iterator[tuple[dict, bytes | None]]:
    """Run one object's remaining attempts in order; yield (record, mcap bytes or None if written to disk).

    With ``mcap_dir`` the MCAP files are written there directly (local workers share the disk); without it
    the bytes come back to the caller (Ray workers on other machines). ``live``
    (:class:`rig.io.live.LiveOptions`): serve the episodes live as they are simulated.
    """
    from rig.config import config_from_toml
    from rig.episode.runner import EpisodeRunner

    cfg = config_from_toml(job.config_toml, source="campaign config")
    runner = EpisodeRunner(cfg, job.object_name, live=live, calibration_seed=job.campaign_seed)
    schedule = protocol.placement_schedule(job.attempts, job.upright)
    history = [{"invalid": None if valid else "x", "success": success} for valid, success in job.history]
    try:
        yield from _attempts(job, cfg, runner, schedule, history, mcap_dir)
    finally:
        runner.close()


def _attempts(job, cfg, runner, schedule, history, mcap_dir):
    import tempfile
    for attempt in range(job.start_attempt, job.attempts):
        with tempfile.TemporaryDirectory() as td:
            if mcap_dir is not None:
                path = mcap_path(mcap_dir, job.object_name, attempt)
                path.parent.mkdir(parents=True, exist_ok=True)
            else:
                path = Path(td) / "episode.mcap"
            record = runner.run(attempt=attempt, placement=schedule[attempt],
                                scan_index=protocol.scan_index(attempt, cfg.protocol.scan_poses),
                                seed=protocol.episode_seed(job.campaign_seed, job.object_id, attempt),
                                success_ratio_before=protocol.success_ratio(history), mcap_path=path)
            data = None if mcap_dir is not None else path.read_bytes()
        history.append(record)
        yield record, data


def _local_worker(jobs: "mp.Queue", results: "mp.Queue", out_dir: str, live=None) -> None:
    try:
        while True:
            try:
                job = jobs.get_nowait()
            except queue.Empty:
                return
            for record, _ in run_object_job(job, Path(out_dir), live):
                results.put(("record", record))
    except BaseException as e:  # report and stop; the parent turns it into exit 1
        import traceback
        results.put(("error", f"{type(e).__name__}: {e}\n{traceback.format_exc()}"))
    finally:
        results.put(("done", os.getpid()))


def _check_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--out {out}: cannot create: {e.strerror}") from None
    if not os.access(out, os.W_OK):
        raise InputError(f"--out {out}: not writable")


def prepare(spec: CampaignSpec, resume: bool) -> tuple[list[dict], list[ObjectJob]]:
    """Validate the output directory, write/compare config.toml, and list the remaining work."""
    out = spec.out
    text = spec.config_text()
    existing = out / CONFIG
    if resume:
        if not existing.exists():
            raise InputError(f"--resume: {out} holds no campaign (no {CONFIG})")
        old_cfg, old_camp = read_campaign_config(out)
        if old_cfg != spec.config or old_camp.get("seed") != spec.seed or \
                list(old_camp.get("objects", [])) != list(spec.objects):
            raise InputError(f"--resume: {out} was made with another configuration "
                             f"(seed, objects or settings differ from {existing})")
    else:
        if out.exists() and (existing.exists() or (out / JOURNAL).exists()):
            raise InputError(f"--out {out}: already holds a campaign (use --resume to continue it)")
        if out.exists() and not out.is_dir():
            raise InputError(f"--out {out}: not a directory")
        if not out.exists():
            parent = out.parent if str(out.parent) else Path(".")
            probe = parent
            while not probe.exists():
                probe = probe.parent
            if not os.access(probe, os.W_OK):
                raise InputError(f"--out {out}: not writable")
        _check_out_dir(out)
        atomic_write(existing, text)

    records = read_journal(out) if resume else []
    # keep only records whose episode file is whole and that continue their object's stream in order
    by_obj: dict[str, list[dict]] = {n: [] for n in spec.objects}
    for r in records:
        lst = by_obj.get(r.get("object"))
        if lst is None:
            continue
        if r["attempt"] == len(lst) and mcap_path(out, r["object"], r["attempt"]).exists():
            lst.append(r)
    kept = [r for lst in by_obj.values() for r in lst]
    jobs = []
    p = spec.config.protocol
    for name, oid in zip(spec.objects, spec.object_ids):
        done = by_obj[name]
        if len(done) >= p.attempts:
            continue
        hist = tuple((r.get("invalid") is None, bool(r.get("success"))) for r in done)
        jobs.append(ObjectJob(config_toml=spec.config.to_toml(), object_name=name, object_id=oid,
                              campaign_seed=spec.seed, attempts=p.attempts, upright=p.upright,
                              start_attempt=len(done), history=hist))
    return kept, jobs


def run_campaign(spec: CampaignSpec, workers: int = 1, backend: str = "local", ray_address: str | None = None,
                 resume: bool = False, progress: bool = True, live=None) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary. ``live`` (:class:`rig.io.live.LiveOptions`, local
    backend): serve the episodes live, local worker k on port + k."""
    if backend == "ray":
        from rig.campaign.ray_backend import connect_ray
        connect_ray(ray_address, workers)   # before anything is written: a bad address writes nothing
    kept, jobs = prepare(spec, resume)
    out = spec.out
    ids = dict(zip(spec.objects, spec.object_ids))
    total = len(spec.objects) * spec.config.protocol.attempts
    bar = Progress(total, len(kept), progress)
    # rewrite the journal with the kept records only (drops a cut line and orphans), then append
    write_journal(out, canonical_order(kept, ids))
    records = list(kept)
    with JournalAppender(out) as journal:
        def journal_record(record: dict) -> None:
            journal.append(record)
            records.append(record)
            bar.add(record)

        if jobs:
            if backend == "ray":
                from rig.campaign.ray_backend import run_ray
                run_ray(jobs, out, workers, ray_address, journal_record)
            elif workers <= 1 or len(jobs) == 1:
                for job in jobs:
                    for record, _ in run_object_job(job, out, live):
                        journal_record(record)
            else:
                _run_local_pool(jobs, out, workers, journal_record, live)
    bar.close()
    records = canonical_order(records, ids)
    write_journal(out, records)
    summary = summarize(records, list(spec.objects))
    atomic_write(out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return summary


# One worker = one core: keep the numeric libraries and Mesa's software rasteriser single-threaded inside
# each worker, so that N workers do not fight over the cores (a user's own setting wins).
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}


def _run_local_pool(jobs: list[ObjectJob], out: Path, workers: int, journal_record, live=None) -> None:
    ctx = mp.get_context("spawn")
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    for k, v in WORKER_ENV.items():
        os.environ.setdefault(k, v)   # inherited by the spawned workers
    jq: mp.Queue = ctx.Queue()
    rq: mp.Queue = ctx.Queue()
    # longest streams first so that the pool stays busy to the end
    for job in sorted(jobs, key=lambda j: -(j.attempts - j.start_attempt)):
        jq.put(job)
    n = min(workers, len(jobs))
    procs = [ctx.Process(target=_local_worker, daemon=True,
                         args=(jq, rq, str(out), None if live is None else live.for_worker(k))) for k in range(n)]
    try:
        for p in procs:
            p.start()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    state = {"running": n, "error": None}

    def handle(kind: str, payload) -> None:
        if kind == "record":
            journal_record(payload)
        elif kind == "error":
            state["error"] = payload
        elif kind == "done":
            state["running"] -= 1

    try:
        while state["running"]:
            try:
                handle(*rq.get(timeout=1.0))
            except queue.Empty:
                if not any(p.is_alive() for p in procs):
                    # a worker died without a word (killed): take what is left, then stop
                    try:
                        while True:
                            handle(*rq.get_nowait())
                    except queue.Empty:
                        pass
                    if state["running"] > 0:
                        state["error"] = state["error"] or (
                            f"{state['running']} worker(s) died without finishing (killed?); the journal keeps "
                            f"every finished episode: run again with --resume")
                    break
    finally:
        for p in procs:
            if p.is_alive():
                p.terminate()
            p.join(timeout=5)
    if state["error"]:
        raise RuntimeError(f"a campaign worker failed: {state['error']}")


