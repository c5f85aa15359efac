"""Campaigns end to end: the protocol's rules, resume after kill -9, workers and backends, report, export."""

import heapq
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, children, collect, collect_process, comparable

from rig.campaign.check import check_campaign
from rig.campaign.journal import read_journal
from rig.campaign.pool import active_streams, pick_stream

OBJECTS = "diced_tomatoes_can,salt"
ARGS = ["--objects", OBJECTS, "--attempts", "4", "--upright", "2", "--seed", "5"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("camp") / "ref"
    collect("run", *ARGS, "--workers", "1", "--out", d, check=True)
    return d


def test_small_campaign_obeys_the_protocol(reference):
    recs = read_journal(reference)
    assert len(recs) == 8
    assert check_campaign(reference) == []
    for r in recs:
        assert r.scan_index == r.attempt % 4
        if r.invalid is None:
            assert isinstance(r.success, bool) and isinstance(r.stable, bool)
            assert not (r.stable and not r.success)
            assert r.n_candidates == 500
        assert (reference / "episodes" / r.object / f"{r.attempt:03d}.mcap").exists()
    summary = json.loads((reference / "summary.json").read_text())
    assert summary["total"]["attempts"] == 8
    r = collect("check", reference)
    assert r.returncode == 0, r.stdout + r.stderr


def test_check_catches_an_altered_journal(reference, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(reference, bad)
    lines = (bad / "episodes.jsonl").read_text().splitlines()
    i = next(k for k, line in enumerate(lines) if json.loads(line)["invalid"] is None)
    rec = json.loads(lines[i])
    rec["scan_index"] = (rec["scan_index"] + 1) % 4
    rec["pool"] = "bottom" if rec["pool"] == "top" else "top"
    lines[i] = json.dumps(rec)
    (bad / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    (bad / "episodes" / "salt" / "003.mcap").unlink()
    v = check_campaign(bad)
    text = "\n".join(v)
    assert "scan_index" in text and "pool" in text and "no MCAP file" in text
    r = collect("check", bad)
    assert r.returncode == 1 and "scan_index" in r.stdout


@pytest.mark.slow
def test_two_workers_give_the_same_journal(reference, tmp_path):
    d = tmp_path / "w2"
    collect("run", *ARGS, "--workers", "2", "--out", d, check=True)
    assert comparable(d) == comparable(reference)


@dataclass
class _Sim:
    """A stream in the schedule model: episodes of ``cost_s`` each."""

    cost_s: float
    remaining: int
    owner: int | None = None
    busy: bool = False
    last_run: int = -1
    runs: list = field(default_factory=list)      # (start, end) of each attempt


def _makespan(costs_s, attempts, workers, active, steal):
    """The local pool's dispatch (every idle worker takes its own or a new stream, then may take over a
    waiting one) on streams of fixed episode costs, in virtual time."""
    streams = [_Sim(c, attempts) for c in costs_s]
    idle, running, clock, now = set(range(workers)), [], 0, 0.0
    while True:
        for pass_steal in ((False, True) if steal else (False,)):
            for w in sorted(idle):
                s = pick_stream(w, streams, active, pass_steal)
                if s is not None:
                    s.busy, s.owner, s.last_run = True, w, clock
                    clock += 1
                    idle.discard(w)
                    heapq.heappush(running, (now + s.cost_s, clock, w, streams.index(s), now))
        if not running:
            break
        now, _, w, i, start = heapq.heappop(running)
        s = streams[i]
        s.busy, s.remaining = False, s.remaining - 1
        s.runs.append((start, now))
        idle.add(w)
    for s in streams:        # each stream ran all its attempts, one after the other
        assert s.remaining == 0 and len(s.runs) == attempts
        assert all(a[1] <= b[0] + 1e-12 for a, b in zip(s.runs, s.runs[1:]))
    return now


def test_the_pool_keeps_the_streams_level_so_the_workers_end_together():
    costs = [0.30, 0.35, 0.45, 0.50]          # s per episode, as the bench's four objects differ
    level = sum(costs) * 10 / 2               # all work split evenly over 2 workers
    whole = _makespan(costs, 10, 2, active=1, steal=False)   # one stream at a time to its end
    taken_turns = _makespan(costs, 10, 2, active=2, steal=True)     # the pool: 4 streams / 2 workers
    assert whole >= level + 0.4
    assert taken_turns <= level + max(costs)
    # 20 streams of 75 on 2 workers (10 each), costs spread like a campaign's objects, cheapest first
    costs = list(np.linspace(0.25, 0.55, 20))
    assert _makespan(costs, 75, 2, active=10, steal=True) <= sum(costs) * 75 / 2 + max(costs)
    assert _makespan(costs, 75, 2, active=1, steal=False) >= sum(costs) * 75 / 2 + 5.0
    # more workers than streams: the extra workers wait, no stream runs twice at once
    assert _makespan([0.3, 0.4], 5, 4, active=1, steal=True) == pytest.approx(2.0)
    # the pool's share: even, at most 10, and no more runners than half the free memory holds
    assert active_streams(4, 2, None) == 2 and active_streams(20, 2, 24_000) == 10
    assert active_streams(1340, 64, 64_000) == 5 and active_streams(20, 2, 300) == 1


_START_METHODS = """
import threading, mujoco
from rig.workers import worker_start_method
print(worker_start_method())
go = threading.Event()
t = threading.Thread(target=go.wait)
t.start()
print(worker_start_method())
go.set()
t.join()
print(worker_start_method())
mujoco.Renderer(mujoco.MjModel.from_xml_string("<mujoco/>"), 32, 32).close()
print(worker_start_method())
"""


@pytest.mark.slow
def test_workers_are_forked_only_from_a_process_without_threads_or_gl():
    # `collect.py run` forks its workers (they inherit the imports); a second thread or an EGL display set up
    # by a render (the GL driver's threads do not survive a fork) make it spawn them
    env = {**os.environ, "MUJOCO_GL": "egl"}
    r = subprocess.run([sys.executable, "-c", _START_METHODS], capture_output=True, text=True, env=env,
                       cwd=ROOT, check=True)
    assert r.stdout.split() == ["fork", "spawn", "fork", "spawn"], r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-c", "from rig.workers import worker_start_method as w; "
                        "print(w())"], capture_output=True, text=True, cwd=ROOT, check=True,
                       env={**os.environ, "MUJOCO_GL": "osmesa"})
    assert r.stdout.split() == ["spawn"], r.stdout + r.stderr


_TWO_POOLS = """
import sys, threading
from pathlib import Path
from rig.campaign import pool, runner, spec as campaign_spec
methods = []
init = pool.LocalPool.__init__
def recording_init(self, *a, **k):
    init(self, *a, **k)
    methods.append(self.start_method)
pool.LocalPool.__init__ = recording_init
for k in range(2):
    spec = campaign_spec.CampaignSpec.from_args(objects="salt,soap_box", attempts=1, upright=1, seed=k,
                                                config_path=None, out=Path(sys.argv[1]) / f"c{k}")
    runner.run_campaign(spec, workers=2, progress=False)
print(*methods, threading.active_count())
"""


@pytest.mark.slow
def test_a_second_campaign_in_the_same_process_forks_its_workers_too(tmp_path):
    # a finished pool leaves no thread behind (its queues' feeder threads, tqdm's monitor of a hidden bar)
    r = subprocess.run([sys.executable, "-c", _TWO_POOLS, str(tmp_path)], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, "MUJOCO_GL": "egl"}, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.split() == ["fork", "fork", "1"], r.stdout + r.stderr[-2000:]


@pytest.mark.slow
def test_spawned_workers_give_the_same_journal_as_one_worker(reference, tmp_path, monkeypatch):
    # the spawn path (a process that has rendered); the command-line runs above fork their workers
    from rig.campaign import pool, runner
    from rig.campaign.spec import CampaignSpec
    monkeypatch.setattr(pool, "worker_start_method", lambda: "spawn")
    methods = []
    init = pool.LocalPool.__init__

    def recording_init(self, *a, **k):
        init(self, *a, **k)
        methods.append(self.start_method)

    monkeypatch.setattr(pool.LocalPool, "__init__", recording_init)
    d = tmp_path / "spawned"
    spec = CampaignSpec.from_args(objects=OBJECTS, attempts=4, upright=2, seed=5, config_path=None, out=d)
    runner.run_campaign(spec, workers=2, progress=False)
    assert methods == ["spawn"]
    assert comparable(d) == comparable(reference)


@pytest.mark.slow
def test_streams_that_move_between_workers_give_the_same_episodes(tmp_path):
    args = ["--objects", "salt,soap_box,diced_tomatoes_can", "--attempts", "3", "--upright", "1", "--seed", "2",
            "--no-progress"]
    one, two = tmp_path / "w1", tmp_path / "w2"
    collect("run", *args, "--workers", "1", "--out", one, check=True)
    collect("run", *args, "--workers", "2", "--out", two, check=True)
    assert comparable(two) == comparable(one)
    files = sorted(p.relative_to(one) for p in (one / "episodes").rglob("*.mcap"))
    assert len(files) == 9
    for f in files:
        assert (two / f).read_bytes() == (one / f).read_bytes(), f


@pytest.mark.slow
def test_ray_backend_gives_the_same_journal(reference, tmp_path):
    pytest.importorskip("ray")
    d = tmp_path / "ray"
    env_free = collect_process("run", *ARGS, "--workers", "2", "--backend", "ray", "--out", d)
    assert env_free.returncode == 0, env_free.stderr[-3000:]
    assert comparable(d) == comparable(reference)
    assert check_campaign(d) == []


@pytest.mark.slow
def test_kill_9_then_resume_equals_an_uninterrupted_run(reference, tmp_path):
    d = tmp_path / "killed"
    p = subprocess.Popen([sys.executable, str(ROOT / "collect.py"), "run", *ARGS, "--workers", "1", "--out", str(d)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    # wait until a few episodes are journalled, then kill without warning
    t0 = time.time()
    while time.time() - t0 < 300:
        if (d / "episodes.jsonl").exists() and len((d / "episodes.jsonl").read_text().splitlines()) >= 3:
            break
        if p.poll() is not None:
            break
        time.sleep(0.05)
    if p.poll() is None:
        os.kill(p.pid, signal.SIGKILL)
    p.wait()
    n_before = len(read_journal(d))
    assert 0 < n_before < 8, "the kill should land mid-campaign"
    for f in d.rglob("*.mcap"):
        assert f.stat().st_size > 0
    collect("run", *ARGS, "--workers", "1", "--out", d, "--resume", check=True)
    assert comparable(d) == comparable(reference)
    assert check_campaign(d) == []


def test_resume_with_another_configuration_is_refused(reference, tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(reference, d)
    r = collect("run", "--objects", OBJECTS, "--attempts", "4", "--upright", "2", "--seed", "6", "--out", d,
                "--resume")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error:")
    r = collect("run", *ARGS, "--out", d)
    assert r.returncode == 2 and "--resume" in r.stderr


@pytest.mark.parametrize("edit, needle", [
    (lambda c: c.update(behaviour_version=0), "behaviour version 0"),
    (lambda c: [c.pop("behaviour_version"), c.pop("libraries")], "earlier rig"),
    (lambda c: c["libraries"].update(mujoco="2.3.0"), "mujoco 2.3.0"),
])
def test_resume_by_a_rig_of_another_behaviour_is_refused(reference, tmp_path, edit, needle):
    """A campaign records the rig's behaviour version and numerical libraries; a rig that would continue it with
    other episodes than an uninterrupted run refuses, and changes nothing."""
    import tomllib

    import tomli_w
    d = tmp_path / "copy"
    shutil.copytree(reference, d)
    lines = (d / "episodes.jsonl").read_text().splitlines(keepends=True)
    (d / "episodes.jsonl").write_text("".join(lines[:3]))          # interrupted after 3 episodes
    cfg = tomllib.loads((d / "config.toml").read_text())
    assert cfg["campaign"]["behaviour_version"] >= 1 and "mujoco" in cfg["campaign"]["libraries"]
    edit(cfg["campaign"])
    (d / "config.toml").write_text(tomli_w.dumps(cfg))
    before = {p: p.read_bytes() for p in d.rglob("*") if p.is_file()}
    r = collect("run", *ARGS, "--out", d, "--resume")
    last = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(last) == 1 and last[0].startswith("error: --resume:"), r.stderr
    assert needle in last[0] and "start a new campaign" in last[0]
    assert {p: p.read_bytes() for p in d.rglob("*") if p.is_file()} == before


def test_report_and_export(reference, tmp_path):
    import cv2
    r = collect("report", reference, check=True)
    md = (reference / "report.md").read_text()
    total = json.loads((reference / "summary.json").read_text())["total"]
    assert f"| **total** | {total['attempts']} | {total['valid']} | {total['success']} | {total['stable']} |" in md
    for name in OBJECTS.split(","):
        assert f"| {name} |" in md
    png = cv2.imread(str(reference / "success_vs_stable.png"))
    assert png is not None and png.shape[0] > 100
    out = tmp_path / "ds"
    collect("export", reference, "--format", "supermarket6dof", "--to", out, check=True)
    recs = [x for x in read_journal(reference) if x.invalid is None]
    files = sorted((out / "grasp_ds" / "json_files").glob("*/*"))
    assert len(files) == len(recs) > 0
    assert all(f.suffix == "" for f in files)          # the dataset's loaders open json_files/<id>/<n> as it is
    for f in files:
        doc = json.loads(f.read_text())
        assert set(doc) == {"object_id", "translation", "rotation", "camera_info", "grasp_pose", "robot_pose",
                            "success", "stable_success"}
        assert isinstance(doc["object_id"], int) and doc["success"] in (0, 1) and doc["stable_success"] in (0, 1)
        assert doc["stable_success"] <= doc["success"]
        assert set(doc["grasp_pose"]["pose"]["orientation"]) == {"x", "y", "z", "w"}
        assert doc["grasp_pose"]["header"]["frame_id"] == "base_link"
        q = np.array([doc["grasp_pose"]["pose"]["orientation"][k] for k in "xyzw"])
        assert abs(np.linalg.norm(q) - 1) < 1e-6
        assert len(doc["camera_info"]["K"]) == 9 and len(doc["rotation"]) == 4 and len(doc["translation"]) == 3
        oid, a = f.parent.name, f.name
        depth = cv2.imread(str(out / "grasp_ds" / "depth_images" / oid / f"{a}.png"), cv2.IMREAD_UNCHANGED)
        assert depth.dtype == np.uint16 and depth.max() > 200
        rgb = cv2.imread(str(out / "grasp_ds" / "rgb_images" / oid / f"{a}.png"))
        assert rgb.shape == (doc["camera_info"]["height"], doc["camera_info"]["width"], 3)
        pcd = (out / "grasp_ds" / "point_clouds" / oid / f"{a}.pcd").read_bytes()
        assert pcd.startswith(b"# .PCD") or pcd.startswith(b"VERSION")
    # a second export into the same place is refused, and nothing is half-written
    r = collect("export", reference, "--format", "supermarket6dof", "--to", out)
    assert r.returncode == 2 and "grasp_ds" in r.stderr.strip().splitlines()[-1]
    r = collect("export", reference, "--format", "kitti", "--to", tmp_path / "k")
    assert r.returncode == 2 and not (tmp_path / "k").exists()


@pytest.mark.parametrize("args, needle", [
    (["--objects", "no_such_thing"], "no_such_thing"),
    (["--objects", "99"], "99"),
    (["--attempts", "3", "--upright", "5"], "--upright"),
    (["--attempts", "-1"], "-1"),
    (["--workers", "0"], "0"),
])
def test_bad_campaign_input_exits_2_and_writes_nothing(tmp_path, args, needle):
    d = tmp_path / "out"
    r = collect("run", *args, "--out", d)
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "error:" in last and needle in last
    assert not d.exists()


def test_unwritable_out_and_bad_config(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = collect("run", "--objects", "salt", "--attempts", "1", "--out", blocker / "sub")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error:")
    cfg = tmp_path / "c.toml"
    cfg.write_text("[protocol]\nattempts = 'many'\n")
    d = tmp_path / "o"
    r = collect("run", "--objects", "salt", "--config", cfg, "--out", d)
    assert r.returncode == 2 and "protocol.attempts" in r.stderr and not d.exists()


@pytest.mark.slow
def test_a_killed_worker_fails_the_run_and_resume_completes_it(reference, tmp_path):
    d = tmp_path / "workerkill"
    p = subprocess.Popen([sys.executable, str(ROOT / "collect.py"), "run", *ARGS, "--workers", "2", "--out", str(d),
                          "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    killed = False
    while time.time() - t0 < 300 and p.poll() is None:
        j = d / "episodes.jsonl"
        if j.exists() and len(j.read_text().splitlines()) >= 2:
            workers = [c for c in children(p.pid)     # forked workers (spawned ones run spawn_main)
                       if b"resource_tracker" not in Path(f"/proc/{c}/cmdline").read_bytes()]
            if workers:
                os.kill(workers[0], signal.SIGKILL)
                killed = True
                break
        time.sleep(0.05)
    _, err = p.communicate(timeout=300)
    assert killed, "the kill should land mid-campaign"
    assert p.returncode == 1 and "--resume" in err.strip().splitlines()[-1]
    collect("run", *ARGS, "--workers", "2", "--out", d, "--resume", check=True)
    assert comparable(d) == comparable(reference)
