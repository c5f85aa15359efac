"""The stream: one object's attempts of one campaign, in order, as any backend runs them.

A stream's attempts run in order in one worker (the 80% rule reads that object's success ratio so far), and each
episode's seed depends only on (campaign seed, object id, attempt, retry); an attempt that ends invalid is tried
again with the next retry's seed, at most ``protocol.max_retries`` times (:mod:`rig.campaign.protocol`). The local
pool (:mod:`rig.campaign.pool`) and the Ray backend (:mod:`rig.campaign.ray_backend`) both run streams through
:class:`StreamRunner`; where a stream's attempts run does not change them.
"""

from __future__ import annotations

import contextlib
import tempfile
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

from rig.atomic import atomic_write
from rig.campaign import protocol
from rig.campaign.journal import mcap_path
from rig.config import Config, config_from_toml
from rig.episode.context import EpisodeContext, EpisodeSpec
from rig.episode.runner import EpisodeRunner
from rig.episode.scan_poses import remember_scan_poses
from rig.errors import InputError, WorkerFailed
from rig.io.episode_file import write_episode_file
from rig.io.episode_record import jsonable
from rig.io.live import LiveOptions
from rig.io.live_episode import live_view

__all__ = ["ObjectJob", "StreamRunner", "WorkerFailed", "failures_logged", "run_attempt", "run_object_job",
           "write_error_log"]


def write_error_log(campaign_dir: Path, text: str) -> Path:
    """``text`` in a new ``campaign_dir/logs/error-<UTC time>.log`` (``-2``, ``-3`` ... when that name is
    taken); its path."""
    logs = Path(campaign_dir) / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    path, k = logs / f"error-{stamp}.log", 1
    while path.exists():
        k += 1
        path = logs / f"error-{stamp}-{k}.log"
    atomic_write(path, text)
    return path


@contextlib.contextmanager
def failures_logged(campaign_dir: Path | None, where: str) -> Iterator[None]:
    """In the command's own process (one worker): an exception other than bad input or a machine error that
    escapes the block (a bug) becomes :class:`WorkerFailed`, its traceback in the campaign's log; ``where``
    names the attempt. Without ``campaign_dir`` (a Ray task) it goes on as it is."""
    try:
        yield
    except (InputError, OSError):
        raise
    except Exception as e:
        if campaign_dir is None:
            raise
        log = write_error_log(campaign_dir, f"the campaign failed on {where}\n\n{traceback.format_exc()}")
        first = (str(e).splitlines() or [""])[0]
        raise WorkerFailed(f"the campaign failed on {where}: {type(e).__name__}: {first}; traceback in {log}",
                           log) from e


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


def run_object_job(job: ObjectJob, mcap_dir: Path | None, live: LiveOptions | None = None
                   ) -> Iterator[tuple[dict, bytes | None]]:
    """Run one object's remaining attempts in order; yield (record, mcap bytes or None if written to disk).

    With ``mcap_dir`` the MCAP files are written there directly (local workers share the disk); without it
    the bytes come back to the caller (Ray workers on other machines). ``live``
    (:class:`rig.io.live.LiveOptions`): serve the episodes live as they are simulated.
    """
    with failures_logged(mcap_dir, f"{job.object_name} attempt {job.start_attempt}"):
        stream = StreamRunner(job, live)
    history = job.earlier_outcomes()
    try:
        for attempt in range(job.start_attempt, job.attempts):
            with failures_logged(mcap_dir, f"{job.object_name} attempt {attempt}"):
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

    def __init__(self, job: ObjectJob, live: LiveOptions | None = None):
        self.job = job
        self.cfg = config_from_toml(job.config_toml, source="campaign config")
        remember_scan_poses(self.cfg.camera, job.scan_poses)
        self.runner = EpisodeRunner(self.cfg, job.object_name, calibration_seed=job.campaign_seed)
        if live is not None:
            self.runner.attach(live_view(live, self.runner.rig.scene.model))
        self.schedule = protocol.placement_schedule(job.attempts, job.upright)

    def attempt(self, attempt: int, ratio: float, mcap_dir: Path | None) -> tuple[dict, bytes | None]:
        """Attempt ``attempt`` (retries included) at success ratio ``ratio``: its record (JSON values) and, without
        ``mcap_dir``, its episode file's bytes (with it, the file is written into that campaign directory)."""
        job = self.job
        ctx = run_attempt(self.runner, self.cfg, job.campaign_seed, job.object_id, attempt, self.schedule[attempt],
                          ratio)
        # the file of the attempt's last try (not an observer of each try: a retried try leaves no file)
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


def run_attempt(runner: EpisodeRunner, cfg: Config, campaign_seed: int, object_id: int, attempt: int,
                placement: str, ratio: float) -> EpisodeContext:
    """One attempt: tries until one is valid, at most ``protocol.max_retries`` retries, each with the seed of
    its retry. Returns the last try's finished episode context; its record carries ``retry`` and ``retries``
    (the earlier tries' retry number, seed and invalid reason)."""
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
