"""Throughput against workers on a local Ray cluster, and what a large run costs (core-hours, disk).

:func:`measure_scaling` runs the same multi-stream workload (several campaign seeds x a few objects, each (seed,
object) one sequential stream) on a fresh local Ray with 1, 2, ... N worker processes (``num_cpus = N``, one
stream per worker at a time) and returns episodes per second for each, from the first stream's submission to the
last episode written, each worker's start-up and model builds included. Throughput can grow with the workers up
to ``limit = min(streams, cores)``: past the streams there is nothing for another worker to do (each stream is
sequential, for the 80% rule), past the cores the workers share them. Each run's journals are compared too:
every worker count must give the same records (``identical``).

:func:`measure_episode_cost` runs a campaign on the local backend and measures the CPU time it used (this
process and its worker processes, from ``getrusage``: what other users of a shared machine do is not counted)
and the bytes it wrote; :func:`run_cost` turns the per-episode figures into a run's cost:

    core_hours = episodes x core_s_per_episode / 3600
    disk_bytes = episodes x (mcap_bytes_per_episode + journal_bytes_per_episode)

Both are for callers such as ``collect.py bench`` (see ``GOALS`` and :func:`format_scaling`) and the command line
``python -m rig.campaign.scaling [--workers 1,2,3,4] [--seeds 0,1] [--objects ...] [--attempts 6] [--cost]``.
No test asserts a time: the figures are reported, never checked.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rig.campaign.check import comparable
from rig.campaign.journal import JOURNAL, mcap_path, read_journal, wall_times_s
from rig.campaign.ray_env import connect_ray
from rig.campaign.runner import run_campaign, run_campaigns
from rig.campaign.spec import CampaignSpec, campaign_specs, parse_seeds, seed_dir
from rig.errors import InputError

#: What the figures are reported against: while workers <= limit each worker should add at least 0.9 of the
#: first worker's throughput (``efficiency`` = speed-up / min(workers, limit)); past the limit nothing is gained.
GOALS = {"efficiency": 0.9}

#: The default workload: 2 seeds x 2 objects = 4 streams of 6 episodes (24 episodes per worker count).
DEFAULT_WORKERS = (1, 2, 3, 4)
DEFAULT_SEEDS = (0, 1)
DEFAULT_OBJECTS = "diced_tomatoes_can,salt"
DEFAULT_ATTEMPTS = 6


def _comparable(directory: Path) -> list[dict]:
    return [comparable(r.to_json()) for r in read_journal(directory)]


def measure_scaling(workers: Sequence[int] = DEFAULT_WORKERS, seeds: Sequence[int] = DEFAULT_SEEDS,
                    objects: str = DEFAULT_OBJECTS, attempts: int = DEFAULT_ATTEMPTS,
                    config_path: str | None = None, repeat: int = 1, local: bool = False) -> dict[str, Any]:
    """Episodes per second of one workload (``seeds`` x ``objects``, ``attempts`` each, written to a temporary
    directory) on a fresh local Ray cluster with each number of ``workers`` processes. Returns::

        {"streams", "episodes", "cores", "limit", "points": [{"workers", "wall_s", "walls_s", "episodes_per_s",
         "speedup", "efficiency"[, "local_episodes_per_s", "ray_vs_local"]}], "identical", "goals", "repeat"}

    With ``repeat`` > 1 the worker counts are run in turn that many times (1, 2, ..., 1, 2, ...) and each point
    keeps its best run (the least disturbed by other load on a shared machine; ``walls_s`` has them all). With
    ``local`` each count is also run on the local backend (``workers`` processes) right after, for the ratio of
    the two. ``identical``: every run (each count, each backend) wrote the same records. ``speedup`` is against
    the first entry of ``workers`` (give 1 first); ``efficiency`` = speedup / (min(workers, limit) / min(first,
    limit)). Needs ray; the caller must not have initialised Ray."""
    import ray  # optional (the ray extra): only this measurement needs it

    counts = [int(n) for n in workers]
    if not counts or any(n < 1 for n in counts):
        raise InputError(f"workers {list(workers)}: expected worker counts of at least 1")
    if repeat < 1:
        raise InputError(f"repeat {repeat}: expected at least 1")
    if ray.is_initialized():
        raise InputError("measure_scaling starts its own local Ray clusters: shut the caller's Ray down first")
    cores = os.cpu_count() or 1
    reference = None
    identical = True
    streams = episodes = 0
    backends = ("ray", "local") if local else ("ray",)
    walls: dict[tuple[str, int], list[float]] = {(b, n): [] for b in backends for n in counts}
    with tempfile.TemporaryDirectory(prefix="rig-scaling-") as td:
        for k, (n, backend) in enumerate((n, b) for n in counts * repeat for b in backends):
            root = Path(td) / f"run_{k}_{backend}_{n}"
            specs = campaign_specs(objects, attempts, None, tuple(seeds), config_path, root)
            if len(specs) == 1:      # one seed: the layout of several all the same (one code path)
                specs = [dataclasses.replace(specs[0], out=seed_dir(root, specs[0].seed))]
            streams = sum(len(s.objects) for s in specs)
            if backend == "ray":
                connect_ray(None, n)
            try:
                t = time.perf_counter()
                summaries = run_campaigns(specs, workers=n, backend=backend, progress=False, root=root)
                wall = time.perf_counter() - t
            finally:
                if backend == "ray":
                    ray.shutdown()
            episodes = sum(s["total"]["attempts"] for s in summaries)
            runs = [_comparable(s.out) for s in specs]
            if reference is None:
                reference = runs
            else:
                identical = identical and runs == reference
            walls[backend, n].append(wall)
            shutil.rmtree(root, ignore_errors=True)
    points: list[dict[str, Any]] = []
    for n in dict.fromkeys(counts):
        w = walls["ray", n]
        p: dict[str, Any] = {"workers": n, "wall_s": min(w), "walls_s": w, "episodes_per_s": episodes / min(w)}
        if local:
            lw = walls["local", n]
            p.update(local_wall_s=min(lw), local_walls_s=lw, local_episodes_per_s=episodes / min(lw))
            p["ray_vs_local"] = p["episodes_per_s"] / p["local_episodes_per_s"]
        points.append(p)
    limit = min(streams, cores)
    base = points[0]
    for p in points:
        p["speedup"] = p["episodes_per_s"] / base["episodes_per_s"]
        p["efficiency"] = p["speedup"] / (min(p["workers"], limit) / min(base["workers"], limit))
    return {"streams": streams, "episodes": episodes, "cores": cores, "limit": limit, "points": points,
            "identical": identical, "goals": dict(GOALS), "repeat": repeat}


def format_scaling(r: dict[str, Any]) -> str:
    """The scaling figures as a table, each against its goal."""
    best = f"; best of {r['repeat']} runs each" if r.get("repeat", 1) > 1 else ""
    lines = [f"Ray, local cluster: {r['streams']} streams, {r['episodes']} episodes per run, {r['cores']} cores; "
             f"throughput can grow up to min(streams, cores) = {r['limit']} workers (start-up included{best})",
             f"{'workers':>8}{'wall s':>9}{'ep/s':>8}{'x first':>9}{'efficiency':>12}"
             + (f"{'local ep/s':>12}{'Ray/local':>11}" if "ray_vs_local" in r["points"][0] else "") + "  goal"]
    for p in r["points"]:
        beyond = p["workers"] > r["limit"]
        goal = (f"no gain past {r['limit']}" if beyond else f"efficiency >= {r['goals']['efficiency']:.2f}")
        local = (f"{p['local_episodes_per_s']:>12.2f}{p['ray_vs_local']:>11.2f}" if "ray_vs_local" in p else "")
        lines.append(f"{p['workers']:>8}{p['wall_s']:>9.1f}{p['episodes_per_s']:>8.2f}{p['speedup']:>9.2f}"
                     f"{p['efficiency']:>12.2f}{local}  {goal}")
    lines.append(f"same records with every worker count{' and both backends' if 'ray_vs_local' in p else ''}: "
                 f"{'yes' if r['identical'] else 'NO'}")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------- cost


def _cpu_s() -> float:
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def campaign_footprint(directory: str | Path) -> dict[str, Any]:
    """What a finished campaign holds per episode: mean MCAP bytes, journal bytes, and the episodes' mean
    ``wall_time_s`` (simulation only, the last try's; no file writing)."""
    d = Path(directory)
    recs = read_journal(d)
    if not recs:
        raise InputError(f"{d}: no episode in its journal")
    mcap = sum(mcap_path(d, r.object, r.attempt).stat().st_size for r in recs)
    journal = (d / JOURNAL).stat().st_size
    return {"episodes": len(recs), "tries": len(recs) + sum(len(r.retries or []) for r in recs),
            "mcap_bytes_per_episode": mcap / len(recs), "journal_bytes_per_episode": journal / len(recs),
            "episode_wall_s_mean": sum(wall_times_s(recs, d)) / len(recs)}


def measure_episode_cost(objects: str = "all", attempts: int = 75, workers: int = 2, seed: int = 0,
                         config_path: str | None = None, out: str | Path | None = None) -> dict[str, Any]:
    """Run one campaign on the local backend (into ``out``, else a temporary directory) and return its cost per
    episode: ``core_s_per_episode`` (CPU seconds of this process and its workers, start-up included, per
    labelled attempt, its retries included), the bytes per episode (:func:`campaign_footprint`), and the wall
    time."""
    with tempfile.TemporaryDirectory(prefix="rig-cost-") as td:
        d = Path(out) if out is not None else Path(td) / "campaign"
        spec = CampaignSpec.from_args(objects, attempts, None, seed, config_path, d)
        cpu0, t0 = _cpu_s(), time.perf_counter()
        run_campaign(spec, workers=workers, progress=False)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
        f = campaign_footprint(d)
    n = f["episodes"]
    return {**f, "objects": len(spec.objects), "attempts": attempts, "workers": workers, "wall_s": wall,
            "core_s": cpu, "core_s_per_episode": cpu / n, "wall_s_per_episode_per_worker": wall * workers / n}


def run_cost(episodes: int, core_s_per_episode: float, mcap_bytes_per_episode: float,
             journal_bytes_per_episode: float = 0.0) -> dict[str, float]:
    """What ``episodes`` episodes cost: core-hours and bytes on disk (the formula in the module docstring)."""
    per = mcap_bytes_per_episode + journal_bytes_per_episode
    return {"episodes": episodes, "core_hours": episodes * core_s_per_episode / 3600.0,
            "disk_bytes": episodes * per, "disk_gb": episodes * per / 1e9}


def format_cost(c: dict[str, Any], episodes: int = 100_000) -> str:
    run = run_cost(episodes, c["core_s_per_episode"], c["mcap_bytes_per_episode"], c["journal_bytes_per_episode"])
    return "\n".join([
        f"campaign: {c['episodes']} episodes ({c['objects']} objects x {c['attempts']} attempts, {c['tries']} tries), "
        f"{c['workers']} local worker(s), {c['wall_s']:.0f} s wall, {c['core_s']:.0f} CPU s",
        f"per episode: {c['core_s_per_episode']:.3f} core-s (CPU), {c['wall_s_per_episode_per_worker']:.3f} s "
        f"wall x workers; {c['mcap_bytes_per_episode'] / 1e6:.2f} MB MCAP + "
        f"{c['journal_bytes_per_episode'] / 1e3:.1f} kB journal",
        f"{episodes:,} episodes: {run['core_hours']:.1f} core-hours, {run['disk_gb']:.0f} GB"])


# ----------------------------------------------------------------------------------------------- command line


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rig.campaign.scaling",
                                description="Throughput against Ray workers on a local cluster; with --cost, the "
                                            "cost per episode and of a 100,000-episode run.")
    p.add_argument("--workers", default=",".join(map(str, DEFAULT_WORKERS)), help="worker counts (default 1,2,3,4)")
    p.add_argument("--seeds", default=",".join(map(str, DEFAULT_SEEDS)), help="campaign seeds (default 0,1)")
    p.add_argument("--objects", default=DEFAULT_OBJECTS, help=f"objects (default {DEFAULT_OBJECTS})")
    p.add_argument("--attempts", type=int, default=DEFAULT_ATTEMPTS, help="attempts per stream (default 6)")
    p.add_argument("--local", action="store_true", help="also run each worker count on the local backend")
    p.add_argument("--repeat", type=int, default=1, help="run the worker counts in turn this many times, keep each "
                   "one's best (default 1)")
    p.add_argument("--cost", action="store_true", help="measure the cost per episode instead (a local campaign: "
                   "--cost-objects x --cost-attempts with --cost-workers)")
    p.add_argument("--cost-objects", default="all")
    p.add_argument("--cost-attempts", type=int, default=75)
    p.add_argument("--cost-workers", type=int, default=2)
    p.add_argument("--json", action="store_true")
    a = p.parse_args(argv)
    try:
        for flag, value in (("--attempts", a.attempts), ("--repeat", a.repeat), ("--cost-attempts", a.cost_attempts),
                            ("--cost-workers", a.cost_workers)):
            if value < 1:
                raise InputError(f"{flag} {value}: expected at least 1")
        if a.cost:
            r = measure_episode_cost(a.cost_objects, a.cost_attempts, a.cost_workers)
            text = format_cost(r)
        else:
            try:
                counts = [int(x) for x in a.workers.split(",")]
                if any(n < 1 for n in counts):
                    raise ValueError
            except ValueError:
                raise InputError(f"--workers {a.workers}: expected worker counts such as 1,2,3,4") from None
            r = measure_scaling(counts, parse_seeds(a.seeds, "--seeds"), a.objects, a.attempts, repeat=a.repeat,
                                local=a.local)
            text = format_scaling(r)
    except InputError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps(r) if a.json else text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
