"""The four scan poses on the composed rig: the workspace in view, the back-projection's camera pose."""

import mujoco
import numpy as np
import pytest

from rig.config import Config
from rig.episode.placement import WORKSPACE_X_M, WORKSPACE_Y_M
from rig.episode.scan_poses import find_scan_poses, scan_poses_for, tabled_scan_poses
from rig.errors import InputError
from rig.frames import make_T
from rig.model.objects import box_object
from rig.model.scene import build_scene
from rig.robot.arm import Arm
from rig.sensing.camera import DepthCamera
from rig.sensing.pinhole import Intrinsics, backproject, world_T_optical

SIZE = (0.06, 0.06, 0.12)


@pytest.fixture(scope="module")
def rig():
    cfg = Config().replace(camera={"noise": False})
    scene = build_scene(cfg, box_object(SIZE, 0.3))
    scene.reset()
    arm = Arm(scene)
    intr = Intrinsics.from_config(cfg.camera)
    poses = find_scan_poses(scene, arm, intr, cfg.camera.min_range_m, cfg.camera.max_range_m)
    cam = DepthCamera(scene.model, "wrist_camera", cfg.camera)
    return cfg, scene, arm, intr, poses, cam


def _corners_xy():
    m = SIZE[0] / 2 + 0.005
    (x0, x1), (y0, y1) = WORKSPACE_X_M, WORKSPACE_Y_M
    return [(x0 + m, y0 + m), (x0 + m, y1 - m), (x1 - m, y0 + m), (x1 - m, y1 - m), ((x0 + x1) / 2, 0.0)]


def test_four_distinct_scan_poses(rig):
    _, scene, arm, _, poses, _ = rig
    assert len(poses) == 4
    dirs = [p.world_T_optical[:3, 2] for p in poses]
    for i in range(4):
        for j in range(i + 1, 4):
            assert np.degrees(np.arccos(np.clip(dirs[i] @ dirs[j], -1, 1))) > 10.0   # different views
    for p in poses:
        np.testing.assert_allclose(arm.fk(p.q)["camera"], p.world_T_optical, atol=2e-3)


@pytest.mark.parametrize("k", range(4))
def test_each_scan_pose_sees_an_object_in_every_corner(rig, k):
    cfg, scene, arm, intr, poses, cam = rig
    obj_body = scene.object_body_id
    for x, y in _corners_xy():
        scene.reset(arm_qpos=poses[k].q)
        scene.set_object_pose(make_T(np.eye(3), [x, y, 0.0]))
        mujoco.mj_forward(scene.model, scene.data)
        depth, geom = cam.raycast(scene.data)
        seen = np.isin(geom, np.flatnonzero(scene.model.geom_bodyid == obj_body))
        assert seen.sum() > 150, (k, x, y, seen.sum())
        # the whole box projects inside the image, within the depth range
        hx, hy, hz = SIZE
        P = np.array([[x + sx * hx / 2, y + sy * hy / 2, z] for sx in (-1, 1) for sy in (-1, 1) for z in (0, hz)])
        T = np.linalg.inv(world_T_optical(scene.model, scene.data, scene.camera_id))
        pc = (T[:3, :3] @ P.T).T + T[:3, 3]
        assert np.all(pc[:, 2] > cfg.camera.min_range_m) and np.all(pc[:, 2] < cfg.camera.max_range_m)
        u = intr.fx * pc[:, 0] / pc[:, 2] + intr.cx
        v = intr.fy * pc[:, 1] / pc[:, 2] + intr.cy
        assert np.all((u >= 0) & (u <= intr.width - 1) & (v >= 0) & (v <= intr.height - 1)), (k, x, y)


def test_backprojection_uses_the_models_camera_pose(rig):
    cfg, scene, arm, intr, poses, cam = rig
    scene.reset(arm_qpos=poses[2].q)
    scene.set_object_pose(make_T(np.eye(3), [-0.5, 0.05, 0.0]))
    mujoco.mj_forward(scene.model, scene.data)
    cap = cam.capture(scene.data, np.random.default_rng(0))
    cid = scene.model.camera("wrist_camera").id
    R = scene.data.cam_xmat[cid].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])   # MuJoCo camera -> optical
    np.testing.assert_allclose(cap.world_T_optical, make_T(R, scene.data.cam_xpos[cid]), atol=1e-9)
    # and the cloud of the box lies on its top face / sides (noise off)
    cloud = backproject(cap.depth_m, cap.intrinsics, cap.world_T_optical, cap.rgb)
    p = cloud.points
    on_box = (np.abs(p[:, 0] + 0.5) < 0.035) & (np.abs(p[:, 1] - 0.05) < 0.035) & (p[:, 2] > 0.005)
    top = p[on_box & (p[:, 2] > SIZE[2] - 0.002)]
    assert len(top) > 100
    assert np.abs(top[:, 2] - SIZE[2]).mean() < 1e-3


def test_the_committed_scan_poses_are_what_the_search_finds(rig):
    """rig.episode.scan_table (taken instead of searching) holds the search's answer on this rig; after a
    change to the arm, the tool stack, the camera defaults or the search: python -m rig.episode.scan_poses."""
    cfg, _, _, _, found, _ = rig
    tabled = tabled_scan_poses(cfg.camera)     # noise off: the geometry is the default's, so the table applies
    assert tabled is not None and len(tabled) == len(found) == 4
    for t, f in zip(tabled, found):
        assert (t.index, t.azimuth_deg, t.elevation_deg) == (f.index, f.azimuth_deg, f.elevation_deg)
        assert t.distance_m == pytest.approx(f.distance_m, abs=1e-12)
        np.testing.assert_allclose(t.q, f.q, rtol=0, atol=1e-6)
        np.testing.assert_allclose(t.world_T_optical, f.world_T_optical, rtol=0, atol=1e-12)
    assert all(np.array_equal(a.q, b.q) for a, b in zip(scan_poses_for(cfg.camera), tabled))


def test_another_camera_geometry_searches_its_own_scan_poses():
    cam = Config().replace(camera={"fx_px": 600.0, "fy_px": 600.0}).camera
    assert tabled_scan_poses(cam) is None
    poses = scan_poses_for(cam)
    assert len(poses) == 4
    default = tabled_scan_poses(Config().camera)
    # a shorter focal length sees more: at least one view moves closer to the workspace
    assert any(p.distance_m < d.distance_m - 1e-9 for p, d in zip(poses, default))
    assert all(p.distance_m <= d.distance_m + 1e-9 for p, d in zip(poses, default))


def test_scan_index_outside_0_to_3_is_refused():
    from rig.trial import TrialOptions, run_trial
    with pytest.raises(InputError, match="--scan"):
        run_trial("salt", TrialOptions(scan=4))
    with pytest.raises(InputError, match="--scan"):
        run_trial("salt", TrialOptions(scan=-1))
