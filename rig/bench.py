"""`collect.py bench`: where an episode's time goes, against the bare physics floor and the goals.

Figures (medians over the episodes run, after one warm-up episode per object that is not counted; the episodes
cycle over a few catalogue objects, the calibrated default protocol):
- ``episode_wall_s``: a whole episode, placement to labels, MCAP aside; ``record_wall_s``: the MCAP write,
  ``mcap_bytes`` its size (and ``mcap_ratio`` against the 1.41 MB of the first release's files).
- ``physics_floor_s``: the wall time of the same episodes' ``mj_step`` calls alone; ``overhead_ratio`` =
  episode / floor.
- ``phases``: seconds of wall time per phase; ``phases_sim_s`` the simulated seconds per phase.
- ``scan_capture_s``: the scan's capture alone (render + noise + back-projection + preprocessing).
- ``steps_per_s``: steps per second of the composed rig with the object resting on the table;
  ``machine_speed`` that against :data:`REFERENCE_STEPS_PER_S`, the same figure on the machine the time goals
  were set on at its usual speed, under the installed MuJoCo (``mujoco``; a faster MuJoCo is not a faster
  machine). Shared machines of one kind run 4-5x slower in some hours: a time goal not met at a low
  ``machine_speed`` says little about the rig, while the ratios (episode / floor, two workers / one, file size)
  hold at any speed.
- ``campaign`` (``--campaign``): the same 40 episodes (4 objects x 10 attempts) as a campaign with 2 and with 1
  local workers, MCAP and worker start-up included: episodes per second, the speed-up (one run, the ratio of
  the two), and the 1500-attempt campaign's time it implies on 2 workers. The campaigns run before the
  episodes above, each in a process forked from the bench's (warm), so that the two workers are forked as
  ``collect.py run``'s are (a process that has rendered spawns them instead) and the one worker runs in its
  process, as ``run --workers 1`` does. ``repeat`` (``--repeat N``) runs N such pairs one after the other:
  the figure is the median of their ratios, for machines whose speed drifts between runs.
- ``full`` (``--full``): the whole 20 x 75 campaign on 2 workers, measured.
- ``ray`` (``--ray N``): the throughput of a multi-stream run on a local Ray cluster of 1..N worker processes.
- ``objects`` (``--objects``): per object the hull count, compile time and steps per second.

Every figure is reported against its goal (:data:`GOALS`, from the issues); goals are never asserted in tests.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import statistics
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from rig.campaign import protocol
from rig.campaign.journal import read_journal, wall_times_s
from rig.campaign.runner import run_campaign
from rig.campaign.scaling import format_scaling, measure_scaling
from rig.campaign.spec import CampaignSpec
from rig.config import Config
from rig.episode.phases.scan import ScanResult
from rig.episode.placement import place
from rig.episode.runner import EpisodeRunner
from rig.episode.scan_poses import scan_poses_for
from rig.io.episode_file import EpisodeFileWriter
from rig.model.objects import catalog, load_object, resolve_objects
from rig.model.scene import build_scene
from rig.workers import worker_start_method

BASELINE_MCAP_BYTES = 1_410_000      # an episode file of the first release (0.1.0)
GOALS: dict[str, tuple[str, float]] = {   # figure -> (direction, goal)
    "episode_wall_s": ("<=", 0.3),
    "scan_capture_s": ("<=", 0.1),
    "mcap_ratio": ("<=", 0.5),
    "two_worker_speedup": (">=", 1.85),
    "campaign_1500_s": ("<=", 240.0),
}
BENCH_OBJECTS = ("diced_tomatoes_can", "salt", "soap_box", "bathroom_cleaner")
#: Steps per second of the composed rig at rest (median over BENCH_OBJECTS) on the 2-core machine the time goals
#: were set on, at its usual speed (the README's "Speed"), by MuJoCo version (major.minor). The 55k were measured
#: under MuJoCo 4.1. MuJoCo 4.2 steps the same rig 1.195x as fast on the same machine (four alternating pairs of
#: 4.1 and 4.2 runs, 1.16-1.20x), so its reference is that much higher: the machine speed measures the machine,
#: not the physics library's own speed-ups.
REFERENCE_STEPS_PER_S: dict[str, float] = {"4.1": 55_000.0, "4.2": 65_700.0}
SLOW_MACHINE = 0.8      # below this share of the reference speed the table says the time goals are not comparable


def _minor(version: str) -> tuple[int, ...]:
    """(major, minor) of a version string."""
    return tuple(int(x) for x in version.split(".")[:2] if x.isdigit())


def reference_steps_per_s(version: str | None = None) -> tuple[float, str]:
    """(the reference steps per second for MuJoCo ``version`` (default: the one installed), the major.minor
    version it is the reference of): that version's own, else the newest one older than it, else the oldest."""
    want = _minor(version or mujoco.__version__)
    known = sorted(REFERENCE_STEPS_PER_S, key=_minor)
    older = [v for v in known if _minor(v) <= want]
    use = older[-1] if older else known[0]
    return REFERENCE_STEPS_PER_S[use], use


def steps_per_second(scene, seconds: float = 1.0) -> float:
    m, d = scene.model, scene.data
    n = max(50, int(seconds / m.opt.timestep))
    t = time.perf_counter()
    mujoco.mj_step(m, d, n)
    return n / (time.perf_counter() - t)


def meets(name: str, value: float | None) -> bool | None:
    if name not in GOALS or value is None or not np.isfinite(value):
        return None
    direction, goal = GOALS[name]
    return value <= goal if direction == "<=" else value >= goal


@dataclass
class _EpisodeFigures:
    """What the bench's episodes measured, one entry per episode (s, bytes) or per object (build, steps/s)."""

    walls: list[float] = field(default_factory=list)
    floors: list[float] = field(default_factory=list)
    recs: list[float] = field(default_factory=list)
    sizes: list[int] = field(default_factory=list)
    sims: list[float] = field(default_factory=list)
    captures: list[float] = field(default_factory=list)
    phase_wall: dict[str, list[float]] = field(default_factory=dict)
    phase_sim: dict[str, list[float]] = field(default_factory=dict)
    labels: list[dict[str, Any]] = field(default_factory=list)
    build_s: list[float] = field(default_factory=list)
    sps: list[float] = field(default_factory=list)


def _bench_object(cfg: Config, name: str, n: int, td: str, schedule: list[str], fig: _EpisodeFigures) -> None:
    """One object's ``n`` counted episodes (after its warm-up episode and its steps-per-second figure)."""
    t = time.perf_counter()
    runner = EpisodeRunner(cfg, name)
    fig.build_s.append(time.perf_counter() - t)
    try:
        sc = runner.scene
        runner.rig.reset()
        place(sc, runner.obj, "upright", np.random.default_rng(0), cfg)
        fig.sps.append(steps_per_second(sc, 0.5))
        # one warm-up episode (first render through EGL, first MCAP schema encoding), not counted
        runner.run(attempt=999, placement="upright", scan_index=0, seed=12345, success_ratio_before=0.0,
                   observers=[EpisodeFileWriter(Path(td) / "warm.mcap")])
        for i in range(n):
            path = Path(td) / f"{name}_{i}.mcap"
            writer = EpisodeFileWriter(path)
            rec = runner.run(attempt=i, placement=schedule[i], scan_index=i % 4,
                             seed=protocol.episode_seed(0, runner.object_id, i), success_ratio_before=0.0,
                             observers=[writer])
            tm = runner.last_timings
            fig.walls.append(sum(v["wall_s"] for v in tm.values()))
            fig.floors.append(sum(v["physics_s"] for v in tm.values()))
            fig.sims.append(rec["sim_time_s"])
            fig.recs.append(writer.wall_s or 0.0)
            ctx = runner.last_context
            scan = ctx.find(ScanResult) if ctx is not None else None
            if scan is not None:
                fig.captures.append(scan.capture_wall_s)
            fig.sizes.append(path.stat().st_size if path.exists() else 0)
            fig.labels.append({"object": name, "success": rec["success"], "stable": rec["stable"],
                               "invalid": rec["invalid"]})
            for k, v in tm.items():
                fig.phase_wall.setdefault(k, []).append(v["wall_s"])
                fig.phase_sim.setdefault(k, []).append(v["sim_s"])
    finally:
        runner.close()


def _episode_summary(names: list[str], fig: _EpisodeFigures) -> dict[str, Any]:
    """The medians of the episodes' figures (module docstring)."""
    med = statistics.median
    return {
        "objects_run": names, "episodes": len(fig.walls), "build_s": med(fig.build_s), "steps_per_s": med(fig.sps),
        "machine_speed": med(fig.sps) / reference_steps_per_s()[0], "mujoco": mujoco.__version__,
        "episode_wall_s": med(fig.walls), "physics_floor_s": med(fig.floors), "sim_time_s": med(fig.sims),
        "overhead_ratio": med(fig.walls) / max(med(fig.floors), 1e-9),
        "record_wall_s": med(fig.recs), "mcap_bytes": int(med(fig.sizes)),
        "mcap_ratio": med(fig.sizes) / BASELINE_MCAP_BYTES,
        "scan_capture_s": med(fig.captures) if fig.captures else float("nan"),
        "phases": {k: med(v) for k, v in fig.phase_wall.items()},
        "phases_sim_s": {k: med(v) for k, v in fig.phase_sim.items()},
        "labels": fig.labels, "cpu_count": os.cpu_count(),
    }


def run_bench(episodes: int = 8, object_name: str | None = None, campaign: bool = False, objects: bool = False,
              full: bool = False, ray_workers: int = 0, repeat: int = 1) -> dict[str, Any]:
    cfg = Config().validate()
    names = resolve_objects(object_name) if object_name else list(BENCH_OBJECTS)
    # the campaigns first, while this process has rendered nothing, so that its workers are forked as those of
    # `collect.py run` are (rig.workers.worker_start_method); the imports (and the scan-pose search of a camera
    # without a table: once per process) are done before any is timed
    scan_poses_for(cfg.camera)
    runs = {}
    if full:
        runs["full"] = _bench_full()
    if campaign:
        runs["campaign"] = _bench_campaign(repeat=repeat)
    fig = _EpisodeFigures()
    schedule = protocol.placement_schedule(75, 25)
    per_object = [episodes // len(names) + (1 if i < episodes % len(names) else 0) for i in range(len(names))]
    with tempfile.TemporaryDirectory() as td:
        for name, n in zip(names, per_object):
            if n:
                _bench_object(cfg, name, n, td, schedule, fig)
    out = _episode_summary(names, fig)
    if objects:
        out["objects"] = _bench_objects(cfg)
    if campaign:
        out["campaign"] = runs["campaign"]
        out["two_worker_speedup"] = out["campaign"]["speedup"]
        out["campaign_1500_s"] = out["campaign"]["implied_1500_s"]
    if full:
        out["full"] = runs["full"]
        out["campaign_1500_s"] = out["full"]["wall_s"]
    if ray_workers:
        out["ray"] = bench_ray(int(ray_workers))
    out["goals"] = {k: {"value": out.get(k), "goal": f"{d} {g:g}", "met": meets(k, out.get(k))}
                    for k, (d, g) in GOALS.items() if out.get(k) is not None}
    return out


def bench_ray(max_workers: int, **workload) -> dict[str, Any]:
    """Throughput on a fresh local Ray cluster of 1..``max_workers`` worker processes
    (:func:`rig.campaign.scaling.measure_scaling` with its default workload unless ``workload`` says otherwise)."""
    return measure_scaling(workers=tuple(range(1, max_workers + 1)), **workload)


def _bench_objects(cfg) -> dict[str, Any]:
    res = {}
    for row in catalog():
        obj = load_object(row["name"])
        t = time.perf_counter()
        sc = build_scene(cfg, obj)
        build = time.perf_counter() - t
        sc.reset()
        place(sc, obj, "upright", np.random.default_rng(0), cfg)
        res[row["name"]] = {"hulls": obj.n_hulls, "compile_s": build, "steps_per_s": steps_per_second(sc, 0.5)}
    return res


def _campaign(objects: str, attempts: int, upright: int, workers: int) -> dict[str, Any]:
    start = worker_start_method() if workers > 1 else "in this process"
    with tempfile.TemporaryDirectory() as td:
        spec = CampaignSpec.from_args(objects=objects, attempts=attempts, upright=upright, seed=0,
                                      config_path=None, out=Path(td) / "c")
        t = time.perf_counter()
        s = run_campaign(spec, workers=workers, progress=False)
        wall = time.perf_counter() - t
        recs = read_journal(Path(td) / "c")
        n = s["total"]["attempts"]
        return {"episodes": n, "wall_s": wall, "episodes_per_s": n / wall, "workers_start": start,
                "episode_wall_s_mean": sum(wall_times_s(recs, Path(td) / "c")) / max(n, 1),
                "bytes_per_episode": sum(p.stat().st_size for p in (Path(td) / "c" / "episodes").rglob("*.mcap"))
                / max(n, 1)}


def _child_main(results, fn, args) -> None:
    try:
        results.put(("ok", fn(*args)))
    except BaseException as e:      # the parent raises it
        results.put(("error", f"{type(e).__name__}: {e}"))


def in_child(fn, *args):
    """``fn(*args)`` in a process forked from this one (it inherits the imports, warm), its result; in this
    process where forking is not safe (:func:`rig.workers.worker_start_method`). So a campaign that
    runs episodes in its own process (one worker) leaves no GL state behind, and the next comparison's two
    workers fork as ``collect.py run``'s do."""
    if worker_start_method() != "fork":
        return fn(*args)
    ctx = mp.get_context("fork")
    results = ctx.Queue()
    p = ctx.Process(target=_child_main, args=(results, fn, args))
    p.start()
    try:
        while True:
            try:
                kind, value = results.get(timeout=1.0)
                break
            except queue.Empty:
                if not p.is_alive():
                    raise RuntimeError(f"bench: the process running {fn.__name__} died "
                                       f"(exit code {p.exitcode})") from None
    finally:
        p.join(timeout=60)
        if p.is_alive():
            p.kill()
    if kind == "error":
        raise RuntimeError(f"bench: {fn.__name__} failed: {value}")
    return value


def pair_summary(pairs: list[dict[str, Any]]) -> dict[str, Any]:
    """The speed-up of ``pairs`` (each {"workers_2", "workers_1"}, one run of each): every pair's ratio, their
    median (the figure against the goal) and range, and the pair whose ratio is nearest the median as the one
    shown."""
    speedups = [p["workers_2"]["episodes_per_s"] / p["workers_1"]["episodes_per_s"] for p in pairs]
    med = statistics.median(speedups)
    shown = pairs[min(range(len(pairs)), key=lambda k: (abs(speedups[k] - med), k))]
    eps2 = statistics.median(p["workers_2"]["episodes_per_s"] for p in pairs)
    return {"workers_2": shown["workers_2"], "workers_1": shown["workers_1"], "speedup": med,
            "speedups": speedups, "pairs": len(pairs), "implied_1500_s": 1500.0 / eps2}


def _bench_campaign(attempts: int = 10, repeat: int = 1) -> dict[str, Any]:
    """The same 40 episodes with 2 and with 1 worker, one after the other, ``repeat`` times: each campaign in a
    process forked from this one (warm), so that the two workers are forked as ``collect.py run``'s are and
    the one worker runs in its process, as ``run --workers 1`` does. Each pair is one run of each, in turn
    first (:func:`pair_order`); the figure is the median of the pairs' ratios (:func:`pair_summary`)."""
    objects = ",".join(BENCH_OBJECTS)
    pairs = [{f"workers_{w}": in_child(_campaign, objects, attempts, 3, w) for w in pair_order(k)}
             for k in range(repeat)]
    return pair_summary(pairs)


def pair_order(k: int) -> tuple[int, int]:
    """The worker counts of pair ``k`` in the order they run: 2 then 1, then 1 then 2, and so on, so that a
    machine speeding up or slowing down over the pairs does not favour either count."""
    return (2, 1) if k % 2 == 0 else (1, 2)


def _bench_full() -> dict[str, Any]:
    return in_child(_campaign, "all", 75, 25, 2)


def _speed_line(r: dict[str, Any]) -> str:
    version = r.get("mujoco", mujoco.__version__)
    ref, of = reference_steps_per_s(version)
    own = _minor(version) == _minor(of)
    return (f"machine speed {r['machine_speed']:.2f} of the reference ({ref:.0f} steps/s at rest under MuJoCo {of}"
            + ("" if own else f"; {version} has no reference of its own") + ", where the time goals were set)")


def format_table(r: dict[str, Any]) -> str:
    lines = [f"bench: {r['episodes']} episodes of {', '.join(r['objects_run'])} (model build {r['build_s']:.2f} s, "
             f"{r['steps_per_s']:.0f} steps/s with the object at rest; {r['cpu_count']} cores)",
             _speed_line(r), "",
             f"{'phase':<12}{'wall s':>10}{'sim s':>10}"]
    for k, v in r["phases"].items():
        lines.append(f"{k:<12}{v:>10.4f}{r['phases_sim_s'].get(k, 0.0):>10.3f}")
    lines += ["",
              f"episode (MCAP aside)  {r['episode_wall_s']:.3f} s",
              f"physics floor         {r['physics_floor_s']:.3f} s   (mj_step alone; episode / floor "
              f"{r['overhead_ratio']:.2f}x)",
              f"sim time              {r['sim_time_s']:.2f} s",
              f"scan capture          {r['scan_capture_s']:.3f} s   (render + noise + cloud + preprocessing)",
              f"MCAP                  {r['record_wall_s']:.3f} s, {r['mcap_bytes'] / 1e6:.2f} MB "
              f"({r['mcap_ratio']:.2f}x the first release's 1.41 MB)"]
    if "objects" in r:
        lines += ["", f"{'object':<26}{'hulls':>6}{'compile s':>11}{'steps/s':>10}"]
        for k, v in r["objects"].items():
            lines.append(f"{k:<26}{v['hulls']:>6}{v['compile_s']:>11.3f}{v['steps_per_s']:>10.0f}")
    if "campaign" in r:
        c = r["campaign"]
        w1, w2 = c["workers_1"], c["workers_2"]
        lines += ["", f"campaign ({w1['episodes']} episodes, MCAP and worker start-up included):",
                  f"  1 worker  {w1['episodes_per_s']:.2f} ep/s  (mean episode {w1['episode_wall_s_mean']:.3f} s)",
                  f"  2 workers {w2['episodes_per_s']:.2f} ep/s  (mean episode {w2['episode_wall_s_mean']:.3f} s, "
                  f"{w2['workers_start']}ed): "
                  f"x{c['speedup']:.2f}; 1500 attempts would take {c['implied_1500_s']:.0f} s"]
        if c.get("pairs", 1) > 1:
            lines.append(f"  {c['pairs']} pairs: x" + ", x".join(f"{v:.2f}" for v in c["speedups"])
                         + f"; the median x{c['speedup']:.2f} (the pair nearest it is shown)")
    if "full" in r:
        f = r["full"]
        lines += ["", f"full campaign: {f['episodes']} episodes in {f['wall_s']:.0f} s on 2 "
                      f"{f['workers_start']}ed workers "
                      f"({f['episodes_per_s']:.2f} ep/s, {f['bytes_per_episode'] / 1e6:.2f} MB per episode)"]
    if "ray" in r:
        lines += ["", format_scaling(r["ray"])]
    lines += ["", "goals:"]
    for k, g in r["goals"].items():
        mark = {True: "met", False: "NOT met", None: "-"}[g["met"]]
        lines.append(f"  {k:<22}{g['value']:>10.3f}   goal {g['goal']:<8} {mark}")
    if r["machine_speed"] < SLOW_MACHINE:
        lines += [f"  (this machine ran at {r['machine_speed']:.2f} of the reference speed: the time goals are not "
                  f"comparable here;", "   episode / floor, the two workers' ratio and the file size are)"]
    return "\n".join(lines)
