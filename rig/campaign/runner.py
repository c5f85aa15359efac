"""Campaigns: the full protocol over many objects, resumable, on local worker processes or Ray; this module is
the orchestration, the rest of the package its parts.

The directory's files are those of :mod:`rig.campaign.journal`. While a campaign runs, journal lines arrive in
completion order; when it ends the journal is rewritten in canonical order (object id, attempt), so the result
does not depend on the number of workers, the backend or interruptions.

Each object is a stream: its attempts run in order in one worker (the 80% rule reads that object's success
ratio so far), and the episode seed depends only on (campaign seed, object id, attempt, retry). An attempt that
ends invalid is tried again with the next retry's seed, at most ``protocol.max_retries`` times
(:mod:`rig.campaign.protocol`). A worker builds its model once per object and resets it per episode.

The parts, in the order a run uses them: :mod:`rig.campaign.spec` (what a campaign is, the seeds of a run),
:mod:`rig.campaign.resume` (the directory opened under its lock: fresh, or resumed and verified),
:mod:`rig.campaign.stream` (one object's attempts, as any backend runs them), :mod:`rig.campaign.pool` (the local
worker processes) and :mod:`rig.campaign.ray_backend`; how a run goes is one :class:`RunOptions`.

One writer per campaign: ``run`` holds the directory's lock (:mod:`rig.campaign.lock`) for its whole life, and a
second ``run`` into the same directory is refused naming the holder's pid. What a fresh run refuses and what resume
verifies before it keeps a record: :mod:`rig.campaign.resume`.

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
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from threadpoolctl import threadpool_limits

from rig.atomic import atomic_write
from rig.campaign.journal import SUMMARY, JournalAppender, canonical_order, read_journal, summarize, write_journal
from rig.campaign.pool import LocalPool
from rig.campaign.progress import Progress
from rig.campaign.ray_backend import run_ray
from rig.campaign.ray_env import connect_ray
from rig.campaign.resume import OpenCampaign, open_campaigns
from rig.campaign.spec import CampaignSpec
from rig.campaign.stream import ObjectJob, run_attempt, run_object_job
from rig.errors import InputError, Interrupted
from rig.io.live import LiveOptions
from rig.signals import stop_on_signals

# run_attempt: one attempt with its retries, for callers that run attempts outside a campaign (the physics
# studies); CampaignSpec: the argument of run_campaign
__all__ = ["CampaignInterrupted", "CampaignSpec", "RunOptions", "every_try_invalid", "run_attempt", "run_campaign",
           "run_campaigns"]

#: A stop signal ended the run (:mod:`rig.signals`: SIGINT, SIGTERM and SIGHUP all take the path of Ctrl-C).
CampaignInterrupted = Interrupted

#: A stream as the backends take it: (campaign key, campaign directory, job).
Stream = tuple[int, Path, ObjectJob]


@dataclass(frozen=True)
class RunOptions:
    """How a run goes, not what it makes (a campaign's results depend on its spec alone).

    ``workers``: local worker processes, or the streams at once on a local Ray. ``backend``: ``"local"`` or
    ``"ray"``. ``ray_address``: the cluster (None: ``RAY_ADDRESS``, else a local Ray). ``ray_pip`` (Ray): the
    cluster installs the dependencies, pinned to this machine's versions (:mod:`rig.campaign.ray_env`).
    ``resume``: continue the campaigns there, verified. ``progress``: the progress bar on stderr. ``live``
    (local backend): serve the episodes live, local worker k on port + k."""

    workers: int = 1
    backend: Literal["local", "ray"] = "local"
    ray_address: str | None = None
    ray_pip: bool = False
    resume: bool = False
    progress: bool = True
    live: LiveOptions | None = None


def run_campaign(spec: CampaignSpec, options: RunOptions | None = None, **fields: Any) -> dict[str, Any]:
    """Run (or resume) a campaign; returns the summary. ``options``, or its fields as keywords
    (``run_campaign(spec, workers=2)``)."""
    return run_campaigns([spec], options, **fields)[0]


def run_campaigns(specs: list[CampaignSpec], options: RunOptions | None = None, root: str | Path | None = None,
                  **fields: Any) -> list[dict[str, Any]]:
    """Run (or resume) several campaigns at once, all their streams sharing the workers; returns each one's
    summary, in order. One campaign: ``root`` None and the campaign in its own ``out``; several (one per seed):
    ``root`` the run's directory and each ``spec.out`` in it (:func:`rig.campaign.spec.campaign_specs`).
    ``options`` (:class:`RunOptions`), or its fields as keywords."""
    opts = dataclasses.replace(options or RunOptions(), **fields)
    if not specs:
        raise InputError("no campaign to run")
    if root is None and len(specs) > 1:
        raise InputError("several campaigns need the run's directory (root)")
    versions = None
    if opts.backend == "ray":
        # before anything is written: a bad address or a cluster without our dependencies writes nothing
        versions = connect_ray(opts.ray_address, opts.workers, pip=opts.ray_pip)
    n_objects = sum(len(s.objects) for s in specs)
    with stop_on_signals(), contextlib.ExitStack() as stack:
        pool = None
        if opts.backend == "local" and opts.workers > 1 and n_objects > 1:
            # started first: the workers' start-up (imports) overlaps the checks below (and a scan-pose search)
            pool = stack.enter_context(LocalPool(min(opts.workers, n_objects), opts.live))
        root_lock, opened = open_campaigns(specs, opts.resume, None if root is None else Path(root))
        try:
            return _run(opened, opts, versions, pool)
        finally:
            for o in opened:
                o.lock.release()
            if root_lock is not None:
                root_lock.release()


def _remaining(stream: Stream) -> int:
    job = stream[2]
    return job.attempts - job.start_attempt


def _run(opened: list[OpenCampaign], opts: RunOptions, versions: dict[str, str] | None,
         pool: LocalPool | None) -> list[dict[str, Any]]:
    ids = [dict(zip(o.spec.objects, o.spec.object_ids)) for o in opened]
    total = sum(len(o.spec.objects) * o.spec.config.protocol.attempts for o in opened)
    bar = Progress(total, sum(len(o.kept) for o in opened), opts.progress)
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
                _run_streams(streams, opts, versions, pool, journal_record)
    finally:
        bar.close()
    return [_finish(o, oid, recs) for o, oid, recs in zip(opened, ids, records)]


def _run_streams(streams: list[Stream], opts: RunOptions, versions: dict[str, str] | None, pool: LocalPool | None,
                 journal_record) -> None:
    """Every stream on the run's backend: Ray, the local pool, or in this process (one worker)."""
    if opts.backend == "ray":
        run_ray(streams, opts.workers, opts.ray_address, journal_record, versions)
    elif pool is None:
        # one worker, one core, as in a pool's workers: a BLAS pool of more threads only spins
        with threadpool_limits(limits=1):
            for key, out, job in streams:
                for record, _ in run_object_job(job, out, opts.live):
                    journal_record(key, record)
    else:
        pool.run(streams, journal_record)


def every_try_invalid(specs: list[CampaignSpec], summaries: list[dict[str, Any]]) -> str | None:
    """Why a finished run labelled nothing (None when some attempt has a labelled try): every try of every
    attempt of its campaigns ended invalid; the line names the most frequent reason."""
    if any(s["total"]["valid"] for s in summaries) or not any(s["total"]["attempts"] for s in summaries):
        return None
    reasons: Counter[str] = Counter()
    for spec in specs:
        for r in read_journal(spec.out):
            reasons.update(str(t["invalid"]) for t in r.retries or [])
            reasons[str(r.invalid)] += 1
    tries = sum(reasons.values())
    reason, n = reasons.most_common(1)[0]
    where = specs[0].out if len(specs) == 1 else specs[0].out.parent
    return (f"every try ended invalid: {tries} tries of {sum(s['total']['attempts'] for s in summaries)} "
            f"attempts, none labelled ({n} of them: {reason}); look at the configuration and the objects "
            f"(`collect.py report {where}` counts the reasons)")


def _finish(o: OpenCampaign, ids: dict[str, int], records: list[dict]) -> dict[str, Any]:
    """A campaign's journal in canonical order and its summary, written; returns the summary."""
    recs = canonical_order(records, ids)
    write_journal(o.spec.out, recs)
    summary = summarize(recs, list(o.spec.objects))
    atomic_write(o.spec.out / SUMMARY, json.dumps(summary, indent=2) + "\n")
    return summary
