"""`collect.py study`: the grasp-success study on a small campaign and on the real dataset's layout.

A 12-episode campaign, the small network, one epoch, two folds: what is checked is the plumbing (sources,
labels, frames, the gripper cloud, folds, the report, refusals), never a learning result or a timing.
"""

import json
import os
import shutil
import sys

import numpy as np
import pytest

pytest.importorskip("torch")

from conftest import collect_process  # noqa: E402

from rig.campaign.journal import read_journal  # noqa: E402
from rig.campaign.runner import run_campaign  # noqa: E402
from rig.campaign.spec import CampaignSpec  # noqa: E402
from rig.cli import main  # noqa: E402
from rig.errors import InputError  # noqa: E402
from rig.study import REPRESENTATION_TITLES, REPRESENTATIONS  # noqa: E402
from rig.study.data import load_samples  # noqa: E402
from rig.study.representations import build_inputs, gripper_cloud, to_grasp_frame  # noqa: E402

OBJECTS = {7: "diced_tomatoes_can", 19: "salt"}
QUICK = ["--epochs", "1", "--folds", "2", "--width", "small", "--points", "256", "--threads", "1"]


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    out = tmp_path_factory.mktemp("study") / "camp"
    spec = CampaignSpec.from_args(objects=",".join(OBJECTS.values()), attempts=6, upright=2, seed=1,
                                  config_path=None, out=out)
    run_campaign(spec, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def exported(campaign, tmp_path_factory):
    from rig.campaign.export import export_campaign
    to = tmp_path_factory.mktemp("study") / "ds"
    export_campaign(campaign, "supermarket6dof", to)
    return to


def run(*args, capsys):
    code = main(["study", *map(str, args)])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def one_error_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    return lines[0]


# ------------------------------------------------------------------------------------------------ frames


def test_the_gripper_cloud_is_the_open_2f85_in_the_grasp_frame():
    p, n = gripper_cloud(1024)
    assert p.shape == (1024, 3) and n.shape == (1024, 3)
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-5)
    # +x is the approach: the mounting face 128 mm behind the origin, the fingertips about 25 mm ahead of it
    assert p[:, 0].min() == pytest.approx(-0.128, abs=1e-3)
    assert 0.020 < p[:, 0].max() < 0.030
    # z is the closing direction: the pads' inner faces 85 mm apart (the 2F-85's stroke), open
    pad = (np.abs(p[:, 0] - 0.004) < 0.012) & (np.abs(p[:, 1]) < 0.011)
    inner_pos, inner_neg = p[pad & (p[:, 2] > 0), 2].min(), p[pad & (p[:, 2] < 0), 2].max()
    assert inner_pos - inner_neg == pytest.approx(0.085, abs=1e-3)
    assert inner_pos == pytest.approx(0.0425, abs=1e-3)
    # nothing of the gripper between the open pads
    assert not np.any((np.abs(p[:, 0]) < 0.02) & (np.abs(p[:, 2]) < 0.04) & (np.abs(p[:, 1]) < 0.011))
    p2, _ = gripper_cloud(1024)
    assert np.array_equal(p, p2)


def test_the_grasp_frame_puts_the_grasp_point_at_the_origin(campaign, cache):
    s = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=None)
    i = 3
    pos, quat = s.grasp_pos[i], s.grasp_quat[i]
    from scipy.spatial.transform import Rotation
    R = Rotation.from_quat(quat).as_matrix()
    probe = np.stack([pos, pos + 0.1 * R[:, 0], pos + 0.02 * R[:, 2]])
    assert np.allclose(to_grasp_frame(probe, pos, quat), [[0, 0, 0], [0.1, 0, 0], [0, 0, 0.02]], atol=1e-9)
    s.points[i, 0] = pos
    xyz, feats, pose = build_inputs("grasp_frame", s)
    assert pose is None and xyz.shape == (len(s), 256, 3) and feats.shape == (len(s), 256, 3)
    assert np.allclose(xyz[i, 0], 0.0, atol=1e-6)
    # the object is within reach of the hand in its own grasp frame
    assert np.median(np.linalg.norm(xyz[i], axis=1)) < 0.2
    # pose representation: the cloud has zero mean, fits the unit sphere, the pose is 3 + 4 numbers
    xyz, feats, pose = build_inputs("pose", s)
    assert np.allclose(xyz.mean(axis=1), 0.0, atol=1e-5)
    assert np.linalg.norm(xyz, axis=2).max() <= 1.0 + 1e-5
    assert pose.shape == (len(s), 7) and np.allclose(np.linalg.norm(pose[:, 3:], axis=1), 1.0, atol=1e-5)
    # gripper as points: object (label 1) then the gripper (label 0), both in the grasp frame
    xyz, feats, _ = build_inputs("gripper", s)
    assert xyz.shape == (len(s), 512, 3) and feats.shape == (len(s), 512, 4)   # 256 + 256
    assert np.all(feats[:, :256, 3] == 1.0) and np.all(feats[:, 256:, 3] == 0.0)
    assert np.allclose(xyz[:, 256:], gripper_cloud(256)[0][None])


# ------------------------------------------------------------------------------------------------ data


def test_campaign_samples_carry_the_journal_labels_and_are_cached(campaign, cache):
    s = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=None)
    recs = {(r.object_id, r.attempt): r for r in read_journal(campaign) if r.invalid is None}
    assert len(s) == len(recs) and s.points.shape == (len(s), 256, 3)
    for i in range(len(s)):
        r = recs[(int(s.object_id[i]), int(s.attempt[i]))]
        assert s.success[i] == r.success and s.stable[i] == (r.success and r.stable)
        assert np.allclose(s.grasp_pos[i], r.grasp_pose["position"])
        q = np.asarray(r.grasp_pose["orientation"])
        assert min(np.abs(s.grasp_quat[i] - q).max(), np.abs(s.grasp_quat[i] + q).max()) < 1e-9
    # the cloud is the object on the table, inside the workspace, with unit normals
    assert np.all((s.points[..., 0] >= -0.7) & (s.points[..., 0] <= -0.3))
    # (in the believed world frame: the table is z = 0 up to the perception error of a few millimetres)
    assert s.points[..., 2].min() > -0.03 and np.median(s.points[..., 2]) > 0.02
    assert np.allclose(np.linalg.norm(s.normals, axis=2), 1.0, atol=1e-4)
    assert set(s.object_names.values()) == set(OBJECTS.values())
    (cached,) = cache.glob("samples-campaign-*.npz")
    msgs = []
    s2 = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=msgs.append)
    assert np.array_equal(s.points, s2.points) and np.array_equal(s.stable, s2.stable)
    assert len(msgs) == 1 and "from the cache" in msgs[0]


@pytest.mark.slow
def test_a_run_of_several_campaigns_pools_their_samples(campaign, cache, tmp_path, capsys):
    """`run --seed A,B --out RUN` leaves RUN/seed_<n>/ campaigns: the study pools them, in seed order, each
    campaign's samples exactly as its own (and from its own cache)."""
    from rig.study.data import count_attempts, detect_source
    run_dir = tmp_path / "run"
    for seed in (10, 2):     # seed 2 comes first although made second
        shutil.copytree(campaign, run_dir / f"seed_{seed}")
    (run_dir / "seed_x").mkdir()            # not a campaign: ignored
    one = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=None)
    assert detect_source(run_dir) == ("campaigns", run_dir)
    assert count_attempts(run_dir) == 2 * len(one)
    pooled = load_samples(run_dir, 256, seed=0, cache_dir=cache, progress=None)
    assert len(pooled) == 2 * len(one)
    for half in (slice(0, len(one)), slice(len(one), None)):
        assert np.array_equal(pooled.points[half], one.points) and np.array_equal(pooled.stable[half], one.stable)
        assert np.array_equal(pooled.attempt[half], one.attempt)
    assert pooled.source["kind"] == "campaigns" and pooled.source["campaigns"] == ["seed_2", "seed_10"]
    assert pooled.source["digest"] != one.source["digest"] and pooled.object_names == one.object_names
    code, out, err = run(run_dir, *QUICK, "--representations", "pose", "--labels", "success", "--out",
                         tmp_path / "o", capsys=capsys)
    assert code == 0, err
    res = json.loads((tmp_path / "o" / "results.json").read_text())
    assert res["data"]["train"]["samples"] == 2 * len(one)
    assert "a run of campaigns" in (tmp_path / "o" / "report.md").read_text()


def test_campaigns_of_other_object_sets_are_not_pooled(campaign, cache, tmp_path):
    import dataclasses

    from rig.study.data import pool_samples
    one = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=None)
    other = dataclasses.replace(one, object_names={k: f"{v}_2" for k, v in one.object_names.items()})
    with pytest.raises(InputError, match="object id .* in one campaign and"):
        pool_samples([one, other], [tmp_path / "seed_0", tmp_path / "seed_1"], tmp_path)


def test_the_real_layout_from_export_gives_the_journal_labels(campaign, exported, cache, tmp_path):
    camp = load_samples(campaign, 256, seed=0, cache_dir=cache, progress=None)
    real = load_samples(exported, 256, seed=0, cache_dir=cache, progress=None)  # the parent of grasp_ds/
    assert real.source["kind"] == "real"
    key = lambda s: {(int(o), int(a)): (bool(x), bool(y)) for o, a, x, y in  # noqa: E731
                     zip(s.object_id, s.attempt, s.success, s.stable)}
    assert key(real) == key(camp)
    assert np.allclose(real.grasp_pos, camp.grasp_pos) and np.allclose(real.grasp_quat, camp.grasp_quat, atol=1e-9)
    assert real.object_names == camp.object_names
    # the same scan: the clouds agree (the export's processed clouds, 1024 points, against the study's own
    # preprocessing of the campaign's scan: two random samples of one surface, a few mm apart point to point;
    # another episode's cloud is centimetres away; a median of the points is not a fair measure, a tall box's
    # points being half on its top face)
    from scipy.spatial import cKDTree
    for a, b in zip(real.points, camp.points):
        assert np.median(cKDTree(b).query(a)[0]) < 0.01
    # the real dataset's JSON files have no extension; processed clouds are used when present
    ds = tmp_path / "grasp_ds"
    shutil.copytree(exported / "grasp_ds", ds)
    for f in (ds / "json_files").rglob("*.json"):
        f.rename(f.with_suffix(""))
    from rig.io.pcd import write_pcd
    proc = ds / "point_clouds_processed" / "7"
    proc.mkdir(parents=True, exist_ok=True)
    a0 = int(real.attempt[real.object_id == 7][0])
    pts = np.array([[-0.5, 0.0, 0.05], [-0.5, 0.01, 0.05], [-0.49, 0.0, 0.06]])
    write_pcd(proc / f"{a0}.pcd", pts, normals=np.tile([1.0, 0.0, 0.0], (3, 1)))
    again = load_samples(ds, 256, seed=0, progress=None)                   # grasp_ds/ itself
    assert key(again) == key(camp)
    i = int(np.flatnonzero((again.object_id == 7) & (again.attempt == a0))[0])
    assert again.n_distinct[i] == 3 and np.allclose(again.normals[i], [1.0, 0.0, 0.0])


def test_missing_and_garbled_real_files_are_named(exported, tmp_path):
    ds = tmp_path / "grasp_ds"
    shutil.copytree(exported / "grasp_ds", ds)
    victim = sorted((ds / "json_files" / "19").iterdir())[0]
    victim.write_text("{not json")
    with pytest.raises(InputError, match=str(victim)):
        load_samples(ds, 256, progress=None)
    victim.write_text(json.dumps({"object_id": 19, "success": 1, "stable_success": 0}))
    with pytest.raises(InputError, match="grasp_pose"):
        load_samples(ds, 256, progress=None)
    victim.unlink()
    shutil.rmtree(ds / "point_clouds_processed")       # the raw clouds are read when none is processed
    pcd = sorted((ds / "point_clouds" / "7").iterdir())[0]
    pcd.unlink()
    with pytest.raises(InputError, match=str(pcd)):
        load_samples(ds, 256, progress=None)


# ------------------------------------------------------------------------------------------------ the study


def test_the_study_on_a_small_campaign(campaign, tmp_path, capsys):
    out = tmp_path / "out"
    code, stdout, err = run(campaign, *QUICK, "--out", out, capsys=capsys)
    assert code == 0, err
    for name in ("report.md", "results.json", "accuracy.png", "per_object.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
        assert str(out / name) in stdout
    assert "fold 1/2 epoch 1/1" in err and "fold 2/2 epoch 1/1" in err
    res = json.loads((out / "results.json").read_text())
    assert res["mode"] == "cv" and set(res["runs"]) == set(REPRESENTATIONS)
    n = len([r for r in read_journal(campaign) if r.invalid is None])
    for rep in REPRESENTATIONS:
        for label in ("success", "stable"):
            r = res["runs"][rep][label]
            assert len(r["folds"]) == 2 and sum(f["n_test"] for f in r["folds"]) == n
            for k in ("final_mean", "best_mean", "majority_mean", "object_majority_mean", "pooled_acc"):
                assert 0.0 <= r[k] <= 1.0
            assert 0.0 <= r["final_std"] <= 0.5
            assert set(r["per_object"]) == {str(i) for i in OBJECTS}
            assert sum(p["n"] for p in r["per_object"].values()) == n
    md = (out / "report.md").read_text()
    for title in REPRESENTATION_TITLES.values():
        assert title in md
    for name in OBJECTS.values():
        assert f"| {name} |" in md
    # folds: every sample held out once, stratified, balanced
    folds = np.array(res["fold_of_sample"])
    assert sorted(np.bincount(folds).tolist()) in ([n // 2, n - n // 2],)
    # a rerun reads the cached samples and groups
    code, _, err = run(campaign, *QUICK, "--representations", "gripper", "--labels", "stable", "--out", out,
                       capsys=capsys)
    assert code == 0 and "from the cache" in err and "sampling and grouping" not in err
    assert list(json.loads((out / "results.json").read_text())["runs"]) == ["gripper"]


def test_train_on_a_campaign_and_test_on_the_real_layout(campaign, exported, tmp_path, capsys):
    out = tmp_path / "tt"
    code, _, err = run("--train", campaign, "--test", exported, "--epochs", "1", "--width", "small", "--points", "256",
                       "--representations", "grasp_frame,pose", "--labels", "success", "--out", out, capsys=capsys)
    assert code == 0, err
    res = json.loads((out / "results.json").read_text())
    assert res["mode"] == "train_test" and list(res["runs"]) == ["pose", "grasp_frame"]
    assert res["data"]["test"]["source"]["kind"] == "real"
    r = res["runs"]["pose"]["success"]
    assert len(r["folds"]) == 1 and 0.0 <= r["final_mean"] <= 1.0


def test_bad_input_exits_2_with_one_error_line(campaign, tmp_path, capsys):
    r = collect_process("study", tmp_path / "nowhere")
    assert r.returncode == 2 and "nowhere" in one_error_line(r.stderr)
    (tmp_path / "empty").mkdir()
    code, _, err = run(tmp_path / "empty", capsys=capsys)
    assert code == 2 and "neither a campaign" in one_error_line(err)
    for args, needle in ((["--representations", "pose,fancy"], "fancy"), (["--labels", "grasped"], "grasped"),
                         (["--folds", "1"], "--folds"), (["--train", campaign], "not both"),
                         (["--points", "64"], "--points"), (["--folds", "999"], "more folds than the 12")):
        code, _, err = run(campaign, *args, "--out", tmp_path / "o", capsys=capsys)
        assert code == 2 and needle in one_error_line(err), (args, err)
    code, _, err = run("--train", campaign, capsys=capsys)
    assert code == 2 and "go together" in one_error_line(err)
    assert not (tmp_path / "o" / "report.md").exists()


def test_without_torch_the_study_refuses(campaign, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)        # `import torch` now raises ImportError
    code, _, err = run(campaign, capsys=capsys)
    assert code == 2
    assert one_error_line(err) == 'error: the study needs torch: pip install -e ".[study]"'


def test_folds_are_stratified_and_seeded(campaign, cache):
    from rig.study.train import make_folds
    s = load_samples(campaign, 256, cache_dir=cache, progress=None)
    f = make_folds(s, 3, seed=4)
    assert np.array_equal(f, make_folds(s, 3, seed=4))
    counts = np.bincount(f, minlength=3)
    assert counts.max() - counts.min() <= 1
    # what make_folds promises: every (object, outcome) group and every outcome class split to within one
    # sample, so an object to within one per outcome class it has
    outcome = s.success.astype(int) + s.stable.astype(int)
    for out_k in np.unique(outcome):
        per = np.bincount(f[outcome == out_k], minlength=3)
        assert per.max() - per.min() <= 1
        for oid in OBJECTS:
            per = np.bincount(f[(s.object_id == oid) & (outcome == out_k)], minlength=3)
            assert per.max() - per.min() <= 1
    for oid in OBJECTS:
        per = np.bincount(f[s.object_id == oid], minlength=3)
        assert per.max() - per.min() <= len(np.unique(outcome[s.object_id == oid]))
    assert not np.array_equal(f, make_folds(s, 3, seed=5))


def test_device_selection():
    import torch

    from rig.study.train import select_device
    assert select_device("cpu").type == "cpu"
    assert select_device("auto").type in ("cpu", "cuda", "mps")
    if not torch.cuda.is_available():
        with pytest.raises(InputError, match="--device cuda"):
            select_device("cuda")


@pytest.mark.slow
def test_study_workers_stop_at_the_pools_sigterm_under_the_stop_handlers():
    """The training pool's workers do not keep the command's stop handlers: its terminate ends them at once."""
    import multiprocessing as mp
    import signal

    from rig.signals import stop_on_signals
    from rig.study import train
    from rig.workers import worker_start_method
    with stop_on_signals():
        ctx = mp.get_context(worker_start_method())
        with ctx.Pool(1, initializer=train._worker_init, initargs=(1, os.getpid(), None)) as pool:
            got = pool.apply(signal.getsignal, (signal.SIGTERM,)), pool.apply(signal.getsignal, (signal.SIGINT,))
    assert got == (signal.SIG_DFL, signal.SIG_IGN)


@pytest.mark.slow
def test_parallel_jobs_give_the_same_models(campaign, tmp_path, capsys):
    curves = []
    for jobs in ("1", "2"):
        out = tmp_path / f"j{jobs}"
        code, _, err = run(campaign, *QUICK, "--representations", "grasp_frame", "--labels", "success", "--jobs", jobs,
                           "--out", out, capsys=capsys)
        assert code == 0, err
        res = json.loads((out / "results.json").read_text())
        curves.append([f["curve"] for f in res["runs"]["grasp_frame"]["success"]["folds"]])
    assert curves[0] == curves[1]
