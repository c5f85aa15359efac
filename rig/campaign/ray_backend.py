"""The Ray backend: each stream (one object of one campaign, :mod:`rig.campaign.stream`) is one Ray task
(``num_cpus=1``) streaming its episodes back; the driver writes every MCAP file and journal line, so workers need no
shared disk. The connection, the code shipped with the job and the dependency check: :mod:`rig.campaign.ray_env`.

Fault tolerance: a stream whose worker or node dies is retried by Ray from its start, and Ray drops what the retry
yields again (a stream is deterministic); a stream that raises stops the run, and ``--resume`` continues it.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from rig.atomic import atomic_write
from rig.campaign.journal import mcap_path
from rig.campaign.ray_env import dependency_versions, mismatch_text, task_env, worker_report
from rig.campaign.stream import ObjectJob, run_object_job

__all__ = ["object_stream", "run_ray"]


def object_stream(job: ObjectJob, expected: dict[str, str]):
    """A Ray task: one stream's remaining attempts, each (record, MCAP bytes) as it finishes."""
    report = worker_report(expected)
    if report["problems"]:
        raise RuntimeError(mismatch_text(report))
    yield from run_object_job(job, None)


def run_ray(streams: list[tuple[int, Path, ObjectJob]], workers: int, ray_address: str | None,
            journal_record: Callable[[int, dict], None], versions: dict[str, str] | None = None) -> None:
    """Run ``streams`` ((campaign key, campaign directory, job), longest first) on Ray; each finished episode's
    file is written into its campaign directory and ``journal_record(key, record)`` is called."""
    import ray  # optional (the ray extra): connect_ray imported it already

    versions = dependency_versions() if versions is None else versions
    task = ray.remote(num_cpus=1, runtime_env=task_env())(object_stream)
    address = ray_address or os.environ.get("RAY_ADDRESS")
    pending: dict = {}
    todo = list(streams)
    # at most `workers` streams at once on a local Ray; a cluster schedules them by its own resources
    limit = len(todo) if address else max(1, workers)

    def launch() -> None:
        while todo and len(pending) < limit:
            key, out, job = todo.pop(0)
            pending[task.options(num_returns="streaming").remote(job, versions)] = (key, out, job)

    try:
        launch()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for gen in ready:
                assert not isinstance(gen, ray.ObjectRef)      # pending holds the streaming tasks only: generators
                key, out, job = pending[gen]
                try:
                    ref = next(gen)
                except StopIteration:
                    del pending[gen]
                    continue
                try:
                    record, data = ray.get(ref)
                except ray.exceptions.RayTaskError as e:
                    cause = getattr(e, "cause", None) or e
                    raise RuntimeError(f"a campaign worker on Ray failed ({job.object_name}): "
                                       f"{type(cause).__name__}: {cause}") from None
                path = mcap_path(out, record["object"], record["attempt"])
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(path, data)
                journal_record(key, record)
            launch()
    finally:
        # an interruption or an error: stop the streams still running (their results would be dropped anyway)
        for gen in pending:
            try:
                ray.cancel(gen, force=True)
            except Exception:
                pass
