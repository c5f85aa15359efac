"""Campaigns reach the protocol's counts (an invalid try is retried with a fresh seed, both recorded, and `check`
knows the rule), and the export is read exactly the way the real dataset's loaders read it."""

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import collect

from rig.campaign import protocol
from rig.campaign.check import check_campaign
from rig.campaign.journal import read_journal
from rig.episode.context import EpisodeInvalid

SEED, OBJECT, OBJECT_ID = 5, "salt", 19
ARGS = ["--objects", OBJECT, "--attempts", "3", "--upright", "1", "--seed", str(SEED), "--no-progress"]


def force_invalid(monkeypatch, seeds):
    """Make the tries with these episode seeds end invalid (at placement), as a knocked-off object would."""
    import rig.episode.phases.place as place
    real = place.run

    def run(ctx):
        if ctx.spec.seed in seeds:
            raise EpisodeInvalid("object left the table (forced by the test)")
        return real(ctx)

    monkeypatch.setattr(place, "run", run)


def edit(d, episode_id, fn):
    lines = (d / "episodes.jsonl").read_text().splitlines()
    out = []
    for line in lines:
        r = json.loads(line)
        if r["episode_id"] == episode_id:
            fn(r)
        out.append(json.dumps(r))
    (d / "episodes.jsonl").write_text("\n".join(out) + "\n")


def test_retry_zero_keeps_the_seed_campaigns_always_had():
    import numpy as np
    old = int(np.random.SeedSequence([3, 7, 11, 0x5D6F]).generate_state(1, dtype=np.uint32)[0])
    assert protocol.episode_seed(3, 7, 11) == protocol.episode_seed(3, 7, 11, 0) == old
    seeds = {protocol.episode_seed(0, 1, a, k) for a in range(75) for k in range(6)}
    assert len(seeds) == 75 * 6


@pytest.fixture(scope="module")
def retried(tmp_path_factory):
    mp = pytest.MonkeyPatch()
    try:
        force_invalid(mp, {protocol.episode_seed(SEED, OBJECT_ID, 1, 0)})
        d = tmp_path_factory.mktemp("retry") / "c"
        collect("run", *ARGS, "--out", d, check=True)
    finally:
        mp.undo()
    return d


def test_an_invalid_try_is_retried_with_a_fresh_seed_and_recorded(retried):
    recs = {r.attempt: r for r in read_journal(retried)}
    assert sorted(recs) == [0, 1, 2] and all(r.invalid is None for r in recs.values())
    r1 = recs[1]
    assert r1.retry == 1 and r1.seed == protocol.episode_seed(SEED, OBJECT_ID, 1, 1)
    assert r1.retries == [{"retry": 0, "seed": protocol.episode_seed(SEED, OBJECT_ID, 1, 0),
                              "invalid": "object left the table (forced by the test)"}]
    assert recs[0].retry == 0 and "retries" not in recs[0].to_json()
    assert r1.success_ratio_before == protocol.success_ratio([recs[0].to_json()])
    summary = json.loads((retried / "summary.json").read_text())
    assert summary["total"]["attempts"] == 3 and summary["total"]["invalid_tries"] == 1
    assert check_campaign(retried) == []
    from rig.io.mcap_reader import read_episode
    assert read_episode(retried / "episodes" / OBJECT / "001.mcap")["record"]["retries"] == r1.retries
    r = collect("report", retried, check=True)
    assert "Invalid tries retried" in (retried / "report.md").read_text(), r.stdout
    # resume keeps the retried attempt as it is
    r = collect("run", *ARGS, "--out", retried, "--resume")
    assert r.returncode == 0 and "resume:" not in r.stderr, r.stderr


@pytest.mark.parametrize("tamper, needle", [
    (lambda r: r["retries"][0].update(seed=r["retries"][0]["seed"] + 1), "the seed"),
    (lambda r: (r.update(retry=0), r.pop("retries")), "is not the one derived"),
    (lambda r: r["retries"].append({"retry": 1, "seed": 1, "invalid": "x"}), "retries lists tries"),
])
def test_check_knows_the_retry_rule(retried, tmp_path, tamper, needle):
    d = tmp_path / "t"
    shutil.copytree(retried, d)
    edit(d, f"{OBJECT}/001", tamper)
    v = check_campaign(d, check_files=False)
    assert any(needle in x for x in v), v


def test_an_attempt_invalid_after_the_last_retry_is_reported_and_not_exported(monkeypatch, tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text("[protocol]\nmax_retries = 1\n")
    force_invalid(monkeypatch, {protocol.episode_seed(SEED, OBJECT_ID, 2, k) for k in range(2)})
    d = tmp_path / "c"
    collect("run", *ARGS, "--out", d, "--config", cfg, check=True)
    r2 = {r.attempt: r for r in read_journal(d)}[2]
    assert r2.invalid and r2.retry == 1 and len(r2.retries) == 1 and r2.success is None
    c = collect("check", d)
    assert c.returncode == 1 and "salt/002: no labelled try: still invalid after 1 retries" in c.stdout, c.stdout
    collect("report", d, check=True)
    assert "Attempts left invalid" in (d / "report.md").read_text()
    r = collect("export", d, "--format", "supermarket6dof", "--to", tmp_path / "ds")
    assert r.returncode == 2 and "without a labelled try" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "ds").exists()
    r = collect("export", d, "--format", "supermarket6dof", "--to", tmp_path / "ds", "--allow-incomplete")
    assert r.returncode == 0 and "warning:" in r.stderr
    assert sorted(p.name for p in (tmp_path / "ds" / "grasp_ds" / "json_files" / str(OBJECT_ID)).iterdir()) == \
        ["0", "1"]


def test_export_refuses_an_unfinished_campaign(retried, tmp_path):
    d = tmp_path / "cut"
    shutil.copytree(retried, d)
    lines = (d / "episodes.jsonl").read_text().splitlines()
    (d / "episodes.jsonl").write_text("\n".join(lines[:2]) + "\n")
    (d / "episodes" / OBJECT / "002.mcap").unlink()
    r = collect("export", d, "--format", "supermarket6dof", "--to", tmp_path / "ds")
    assert r.returncode == 2 and "not run" in r.stderr.strip().splitlines()[-1] and "--resume" in r.stderr
    collect("report", d, check=True)
    assert "Incomplete campaign" in (d / "report.md").read_text()


def _read_pcd(path):
    """A PCD file read with pypcd4 (not the rig's reader): its fields and an (N, k) array of them."""
    from pypcd4 import PointCloud
    pc = PointCloud.from_path(path)
    return tuple(pc.fields), pc


def test_the_export_reads_the_way_the_datasets_loaders_read_it(retried, tmp_path):
    out = tmp_path / "ds"
    r = collect("export", retried, "--format", "supermarket6dof", "--to", out)
    assert r.returncode == 0, r.stderr
    attempts = 3
    # data_loading_tools.make_grasp_data_generator: string paths, json with no extension, '.png' / '.pcd' added
    directory = str(out) + "/" + "grasp_ds/"
    folders = {"json": "json_files/", "rgb": "rgb_images/", "depth": "depth_images/", "pcl": "point_clouds/"}
    exts = {"rgb": ".png", "depth": ".png", "pcl": ".pcd"}
    for obj in [OBJECT_ID]:
        for grasp in range(attempts):
            data_dir = {k: directory + folder + str(obj) + "/" + str(grasp) for k, folder in folders.items()}
            with open(data_dir["json"]) as json_file:
                doc = json.load(json_file)
            assert set(doc) == {"object_id", "translation", "rotation", "camera_info", "grasp_pose", "robot_pose",
                                "success", "stable_success"}
            assert doc["object_id"] == obj and doc["success"] in (0, 1) and doc["stable_success"] in (0, 1)
            assert doc["stable_success"] <= doc["success"]
            for key in ("grasp_pose", "robot_pose"):
                pose = doc[key]["pose"]
                p = [pose["position"][a] for a in "xyz"]
                q = np.array([pose["orientation"][a] for a in "xyzw"])
                assert all(isinstance(v, float) for v in p) and abs(np.linalg.norm(q) - 1) < 1e-6
            assert len(doc["translation"]) == 3 and len(doc["rotation"]) == 4
            info = doc["camera_info"]
            assert len(info["K"]) == 9 and info["width"] > 0 and info["height"] > 0
            rgb = cv2.imread(data_dir["rgb"] + exts["rgb"])
            assert rgb is not None and rgb.dtype == np.uint8 and rgb.shape == (info["height"], info["width"], 3)
            depth = cv2.imread(data_dir["depth"] + exts["depth"])           # the loader's default flags ...
            assert depth is not None and depth.dtype == np.uint8 and depth.shape == rgb.shape  # ... give 8-bit BGR
            depth_mm = cv2.imread(data_dir["depth"] + exts["depth"], cv2.IMREAD_UNCHANGED)
            assert depth_mm.dtype == np.uint16 and depth_mm.shape == rgb.shape[:2] and depth_mm.max() > 200
            fields, pc = _read_pcd(data_dir["pcl"] + exts["pcl"])
            assert fields[:3] == ("x", "y", "z") and set(fields) <= {"x", "y", "z", "rgb"}
            xyz = pc.numpy(("x", "y", "z"))
            assert xyz.shape[0] > 1000 and np.isfinite(xyz).all()
    # GraspLoader: list json_files/<obj>/, add '.pcd' to each name under point_clouds_processed/<obj>/
    for obj in [OBJECT_ID]:
        names = os.listdir(directory + "json_files/" + str(obj))
        assert sorted(names, key=int) == [str(g) for g in range(attempts)]
        for fname in names:
            fields, pc = _read_pcd(directory + "point_clouds_processed/" + str(obj) + "/" + fname + ".pcd")
            assert fields == ("x", "y", "z", "normal_x", "normal_y", "normal_z")
            pts = pc.numpy(("x", "y", "z"))
            normals = pc.numpy(("normal_x", "normal_y", "normal_z"))
            assert 0 < pts.shape[0] <= 1024
            assert np.allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-4)
            # the workspace crop of the paper's preprocessing, table removed
            assert (pts[:, 0] >= -0.7 - 1e-6).all() and (pts[:, 0] <= -0.3 + 1e-6).all()
            # above the table, up to the perception error (the cloud is in the believed world frame)
            assert pts[:, 2].min() > -0.03 and np.median(pts[:, 2]) > 0.0
    assert sorted(p.name for p in (out / "grasp_ds").iterdir()) == sorted(
        ["json_files", "rgb_images", "depth_images", "point_clouds", "point_clouds_processed"])
    assert Path(directory, "json_files", str(OBJECT_ID), "0").is_file()


def test_the_exported_cloud_is_the_robots_computed_again_from_the_depth_image(retried, tmp_path):
    """``point_clouds/`` holds the robot's cloud at the depth image's full resolution, computed again from what
    the episode file holds (the 16-bit depth image, its calibration, the record's camera pose; not
    ``/scan/points``, a decimated cloud for the viewer): equal to that computation made from the export's own
    files, and to the cloud the robot computed in the episode up to the depth image's rounding to millimetres."""
    from rig.config import Config
    from rig.episode.runner import EpisodeRunner
    from rig.frames import OPTICAL_R_CAMERA_LINK, T_from_pos_quat_xyzw, T_from_pose_dict
    from rig.io.pcd import read_pcd
    from rig.sensing.cloud import crop_mask
    from rig.sensing.pinhole import Intrinsics, backproject

    out = tmp_path / "ds"
    collect("export", retried, "--format", "supermarket6dof", "--to", out, check=True)
    ds = out / "grasp_ds"
    cfg = Config()                                   # the campaign's configuration: the defaults
    records = read_journal(retried)
    runner = EpisodeRunner(cfg, OBJECT, record_streams=False,
                           calibration_seed=int(records[0].calibration_seed or 0))
    try:
        for r in records:
            a = r.attempt
            doc = json.loads((ds / "json_files" / str(OBJECT_ID) / str(a)).read_text())
            depth_mm = cv2.imread(str(ds / "depth_images" / str(OBJECT_ID) / f"{a}.png"), cv2.IMREAD_UNCHANGED)
            rgb = cv2.imread(str(ds / "rgb_images" / str(OBJECT_ID) / f"{a}.png"))[:, :, ::-1]
            pcd = read_pcd(ds / "point_clouds" / str(OBJECT_ID) / f"{a}.pcd")
            info = doc["camera_info"]
            k = info["K"]
            intr = Intrinsics(info["width"], info["height"], k[0], k[4], k[2], k[5])
            world_T_link = T_from_pos_quat_xyzw(doc["translation"], doc["rotation"])
            world_T_opt = world_T_link.copy()
            world_T_opt[:3, :3] = world_T_link[:3, :3] @ OPTICAL_R_CAMERA_LINK.T
            np.testing.assert_allclose(world_T_opt, T_from_pose_dict(r.camera_pose), atol=1e-12)
            cloud = backproject(depth_mm.astype(np.float64) / 1000.0, intr, world_T_opt, rgb)
            keep = crop_mask(cloud.points, cfg.cloud)
            np.testing.assert_allclose(pcd.points, cloud.points[keep], rtol=0, atol=1e-6)    # float32 in the file
            np.testing.assert_array_equal(pcd.colors, cloud.colors[keep])

            # the robot's own cloud of that scan (re-simulated to the scan: every draw comes from the seed)
            obs = runner.observe(placement=r.placement, scan_index=r.scan_index, seed=r.seed)
            np.testing.assert_allclose(obs["world_T_optical"], world_T_opt, atol=1e-12)
            robot = obs["cloud"]
            rk = crop_mask(robot.points, cfg.cloud)
            both, ir, ie = np.intersect1d(robot.pixel_index[rk], cloud.pixel_index[keep], return_indices=True)
            u, v = both % intr.width, both // intr.width
            half_mm_along_ray = 0.0005 * np.sqrt(((u - intr.cx) / intr.fx) ** 2 + ((v - intr.cy) / intr.fy) ** 2 + 1)
            gap = np.linalg.norm(robot.points[rk][ir] - pcd.points[ie], axis=1)
            assert (gap <= half_mm_along_ray + 1e-6).all(), gap.max()
            np.testing.assert_array_equal(robot.colors[rk][ir], pcd.colors[ie])
            # a pixel that one crop keeps and the other not lies within that rounding of a face of the box
            only = np.setxor1d(robot.pixel_index[rk], cloud.pixel_index[keep])
            assert len(only) < 0.005 * len(both)
            p = robot.organized.reshape(-1, 3)[only]
            bounds = np.array([cfg.cloud.crop_x_m, cfg.cloud.crop_y_m, cfg.cloud.crop_z_m])
            to_face = np.abs(p[:, :, None] - bounds[None]).min(axis=(1, 2))
            assert (to_face <= 0.0007).all(), to_face.max()
    finally:
        runner.close()
