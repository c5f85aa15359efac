"""The Ray backend: each object's stream is one Ray task (``num_cpus=1``) streaming its episodes back.

The driver writes every MCAP file and journal line, so workers need the package but no shared disk.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING

from rig.campaign.journal import mcap_path
from rig.errors import InputError
from rig.io.atomic import atomic_write

if TYPE_CHECKING:
    from rig.campaign.runner import ObjectJob

def connect_ray(ray_address: str | None, workers: int) -> None:
    """Connect to the cluster at ``--ray-address`` (else ``RAY_ADDRESS``), or start a local Ray."""
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray: ray is not installed (pip install -e '.[ray]')") from None
    if ray.is_initialized():
        return
    address = ray_address or os.environ.get("RAY_ADDRESS")
    try:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False)
    except (ConnectionError, RuntimeError, ValueError) as e:
        raise InputError(f"--ray-address {address}: cannot connect to a Ray cluster ({e})") from None


def run_ray(jobs: list[ObjectJob], out: Path, workers: int, ray_address: str | None, journal_record) -> None:
    import ray

    from rig.campaign.runner import WORKER_ENV, run_object_job

    address = ray_address or os.environ.get("RAY_ADDRESS")

    @ray.remote(num_cpus=1, runtime_env={"env_vars": {k: os.environ.get(k, v) for k, v in WORKER_ENV.items()}})
    def object_stream(job: ObjectJob):
        for record, data in run_object_job(job, None):
            yield record, data

    pending: list = []
    queue_jobs = list(sorted(jobs, key=lambda j: -(j.attempts - j.start_attempt)))
    # at most `workers` streams at once on a local Ray; a cluster schedules them by its own resources
    limit = len(queue_jobs) if address else max(1, workers)

    def launch() -> None:
        while queue_jobs and len(pending) < limit:
            pending.append(object_stream.options(num_returns="streaming").remote(queue_jobs.pop(0)))

    try:
        launch()
        while pending:
            ready, _ = ray.wait(pending, num_returns=1)
            for gen in ready:
                try:
                    ref = next(gen)
                except StopIteration:
                    pending.remove(gen)
                    continue
                record, data = ray.get(ref)
                path = mcap_path(out, record["object"], record["attempt"])
                path.parent.mkdir(parents=True, exist_ok=True)
                atomic_write(path, data)
                journal_record(record)
            launch()
    finally:
        # an interruption or an error: stop the streams still running (their results would be dropped anyway)
        for gen in pending:
            try:
                ray.cancel(gen, force=True)
            except Exception:
                pass
