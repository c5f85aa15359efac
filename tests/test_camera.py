"""The simulated D435: intrinsics, optical pose, depth convention, noise model, raycast backend, validation."""

from __future__ import annotations

import dataclasses

import cv2
import mujoco
import numpy as np
import pytest
from box_scene import BOX_POS_M, BOX_SIZE_M, BOX_YAW_DEG, EYE_M, TOP_HEIGHT_M, box_scene  # noqa: E402,F401
from scipy.spatial.transform import Rotation

import rig  # noqa: F401  (sets MUJOCO_GL before mujoco loads)
from rig.config import CameraConfig, Config, config_from_dict
from rig.errors import InputError
from rig.frames import T_from_pos_quat_wxyz, T_inv, make_T
from rig.sensing.camera import DepthCamera
from rig.sensing.depth_noise import _edge_mask, depth_rms_m, depth_to_mm
from rig.sensing.pinhole import (
    Intrinsics,
    apply_intrinsics,
    backproject,
    look_at_world_R_optical,
    mujoco_camera_quat_wxyz,
    world_T_optical,
)


def box_sdf_m(points: np.ndarray) -> np.ndarray:
    """Signed distance of world points to the box of box_scene."""
    R = Rotation.from_euler("z", BOX_YAW_DEG, degrees=True).as_matrix()
    q = (points - np.array(BOX_POS_M) - [0, 0, BOX_SIZE_M[2] / 2]) @ R
    q = np.abs(q) - np.array(BOX_SIZE_M) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)


@pytest.fixture(scope="module")
def clean():
    cfg = dataclasses.replace(CameraConfig(), noise=False)
    m, d = box_scene(cfg)
    return m, d, cfg, DepthCamera(m, "oblique", cfg)


@pytest.fixture(scope="module")
def noisy():
    cfg = CameraConfig()
    m, d = box_scene(cfg)
    return m, d, cfg, DepthCamera(m, "oblique", cfg), DepthCamera(m, "top", cfg)


def test_known_points_land_where_the_pinhole_model_says():
    # Off-centre principal point and fx != fy: a wrong mapping of any of the four numbers shows.
    cfg = config_from_dict({"camera": {"fx_px": 540.0, "fy_px": 580.0, "cx_px": 300.25, "cy_px": 250.75,
                                       "noise": False}}).camera
    s = mujoco.MjSpec()
    s.visual.headlight.ambient = [1, 1, 1]
    s.visual.headlight.diffuse = [0, 0, 0]
    s.visual.headlight.specular = [0, 0, 0]
    s.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01], rgba=[0, 0, 0, 1])
    targets = np.array([[0.0, 0.0, 0.02], [0.09, 0.05, 0.0], [-0.08, 0.06, 0.03], [0.07, -0.07, 0.01],
                        [-0.1, -0.05, 0.0]])
    for p in targets:
        s.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.002, 0, 0], pos=p, rgba=[1, 1, 1, 1])
    eye = (0.05, -0.08, 0.4)
    R = look_at_world_R_optical(eye, (0, 0, 0))
    cam = s.worldbody.add_camera(name="c", pos=list(eye), quat=list(mujoco_camera_quat_wxyz(R)))
    apply_intrinsics(cam, cfg)
    m = s.compile()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    intr = Intrinsics.from_model(m, 0)
    assert np.allclose(intr.K, Intrinsics.from_config(cfg).K, atol=1e-3)
    dc = DepthCamera(m, "c", cfg)
    rgb, _ = dc.render(d)
    mask = (rgb[..., 0] > 127).astype(np.uint8)
    n, _, _, centroids = cv2.connectedComponentsWithStats(mask)
    found = centroids[1:]
    assert n - 1 == len(targets)
    T = T_inv(world_T_optical(m, d, 0))
    expected = intr.project((targets @ T[:3, :3].T) + T[:3, 3])
    for uv in expected:
        err = np.min(np.linalg.norm(found - uv, axis=1))
        assert err < 0.5, f"point expected at {uv} is {err:.2f} px off"
    dc.close()


def test_optical_pose_is_the_camera_pose_with_z_forward():
    s = mujoco.MjSpec()
    s.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.01])
    b = s.worldbody.add_body(name="wrist", pos=[0.1, -0.2, 0.6],
                             quat=list(Rotation.from_euler("xyz", [30, -20, 75], degrees=True).as_quat()[[3, 0, 1, 2]]))
    b.add_joint(name="j", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0.3, 0.4, 0.87])
    b.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.02, 0, 0])
    cam_quat = Rotation.from_euler("zyx", [10, 40, -5], degrees=True).as_quat()[[3, 0, 1, 2]]
    cam = b.add_camera(name="wrist_cam", pos=[0.01, 0.02, 0.03], quat=list(cam_quat))
    apply_intrinsics(cam, CameraConfig())
    m = s.compile()
    d = mujoco.MjData(m)
    d.qpos[0] = 0.7
    mujoco.mj_forward(m, d)
    world_T_body = T_from_pos_quat_wxyz(d.xpos[1], d.xquat[1])
    body_T_cam = T_from_pos_quat_wxyz(m.cam_pos[0], m.cam_quat[0])
    cam_T_optical = make_T(np.diag([1.0, -1.0, -1.0]))
    expected = world_T_body @ body_T_cam @ cam_T_optical
    got = world_T_optical(m, d, 0)
    assert np.allclose(got, expected, atol=1e-9)
    assert np.allclose(got[:3, 2], -d.cam_xmat[0].reshape(3, 3)[:, 2], atol=1e-12)   # looks along cam -z
    with pytest.raises(InputError):
        world_T_optical(m, d, 3)


def test_depth_is_z_depth_and_noise_free_points_lie_on_true_surfaces(clean):
    m, d, cfg, dc = clean
    cap = dc.capture(d)
    assert cap.rgb.shape == (480, 640, 3) and cap.rgb.dtype == np.uint8
    assert cap.depth_m.dtype == np.float32 and cap.depth_mm.dtype == np.uint16
    assert np.array_equal(cap.depth_mm == 0, cap.depth_m == 0)
    assert np.abs(cap.depth_mm[cap.depth_m > 0] - cap.depth_m[cap.depth_m > 0] * 1000).max() <= 0.5 + 1e-3
    cloud = cap.cloud()
    assert len(cloud) > 0.95 * 640 * 480
    on_table = np.abs(cloud.points[:, 2])
    on_box = np.abs(box_sdf_m(cloud.points))
    dist = np.minimum(on_table, on_box)
    assert dist.mean() <= 1e-3
    assert np.percentile(dist, 99) <= 1e-3
    n_box = int((on_box < 1e-3).sum())
    assert n_box > 10000                                   # the box is in view, not only the table
    # z-depth, not range: the optical z of every point equals its depth value
    T = T_inv(cap.world_T_optical)
    z_opt = cloud.points @ T[2, :3] + T[2, 3]
    assert np.allclose(z_opt, cap.depth_m.reshape(-1)[cloud.pixel_index], atol=1e-6)
    assert np.isnan(cloud.organized[~cloud.valid]).all()
    assert cloud.colors.shape == (len(cloud), 3) and cloud.colors.dtype == np.uint8


def test_noise_rms_at_half_a_metre_matches_the_model(noisy):
    m, d, cfg, _, top = noisy
    _, ideal = top.render(d, rgb=False)
    assert np.allclose(ideal[ideal > 0], TOP_HEIGHT_M, atol=1e-5)      # flat table straight below
    cap = top.capture(d, np.random.default_rng(3))
    valid = cap.depth_m > 0
    assert valid.mean() > 0.99                                         # no discontinuities: no dropout
    err = cap.depth_m[valid].astype(np.float64) - TOP_HEIGHT_M
    predicted = depth_rms_m(TOP_HEIGHT_M, cfg)                         # facts §5: 1.04 mm at 0.5 m
    assert predicted == pytest.approx(0.25 * 0.08 / (383.0 * 0.05))
    assert 0.7 * predicted <= np.sqrt(np.mean(err ** 2)) <= 1.3 * predicted
    assert abs(err.mean()) < 0.1 * predicted                           # unbiased
    again = top.capture(d, np.random.default_rng(3))
    other = top.capture(d, np.random.default_rng(4))
    assert np.array_equal(again.depth_m, cap.depth_m)
    assert not np.array_equal(other.depth_m, cap.depth_m)


def test_depth_discontinuities_drop_out_and_range_gates(noisy):
    m, d, cfg, obl, _ = noisy
    _, ideal = obl.render(d, rgb=False)
    edges = _edge_mask(ideal, cfg.edge_invalid_m)
    assert edges.sum() > 200                                           # the box outline
    cap = obl.capture(d, np.random.default_rng(0))
    dropped_at_edges = (cap.depth_m[edges] == 0).mean()
    assert abs(dropped_at_edges - cfg.edge_dropout) < 0.1
    inside = ~edges & (ideal > 0)
    assert (cap.depth_m[inside] == 0).mean() < 0.01
    near = dataclasses.replace(cfg, min_range_m=0.45)                  # box top is ~0.35 m away
    gated = DepthCamera(m, "oblique", near).capture(d, np.random.default_rng(0), rgb=False)
    z = gated.depth_m[gated.depth_m > 0]
    assert z.size > 0 and z.min() >= 0.45
    assert (gated.depth_m[(ideal > 0) & (ideal < 0.44)] == 0).all()
    with pytest.raises(InputError):
        obl.capture(d, None)                                           # noise on needs a generator


def test_raycast_agrees_with_render(clean):
    m, d, cfg, dc = clean
    _, rendered = dc.render(d, rgb=False)
    ray, geom = dc.raycast(d)
    both = (rendered > 0) & (ray > 0)
    assert both.mean() > 0.99
    assert np.median(np.abs(rendered[both] - ray[both])) < 1e-3
    assert np.percentile(np.abs(rendered[both] - ray[both]), 99) < 1e-3
    # Pixel for pixel, edges included (a multisampled depth buffer would mix box and table depths there).
    assert np.abs(rendered - ray).max() < 1e-4
    box_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "object_visual")
    assert (geom == box_geom).sum() > 10000
    ray_cfg = dataclasses.replace(cfg, depth_backend="raycast")
    ray_cam = DepthCamera(m, "oblique", ray_cfg, exclude_body="object")
    cap = ray_cam.capture(d, rgb=False)
    assert cap.rgb.shape == (480, 640, 3)
    cloud = cap.cloud()
    assert np.abs(cloud.points[:, 2]).max() < 1e-6                     # box excluded: only the table


def test_collision_only_groups_are_invisible():
    cfg = dataclasses.replace(CameraConfig(), noise=False)
    m, d = box_scene(cfg, collision_only_plate=True)
    default = DepthCamera(m, "top", cfg)
    with_hulls = DepthCamera(m, "top", cfg, visible_groups=(0, 1, 2, 3))
    for cam in (default, with_hulls):
        _, rendered = cam.render(d, rgb=False)
        ray = cam.raycast_depth(d)
        centre_r, centre_y = rendered[240, 320], ray[240, 320]
        expected = 0.248 if cam is with_hulls else TOP_HEIGHT_M
        assert centre_r == pytest.approx(expected, abs=1e-4)
        assert centre_y == pytest.approx(expected, abs=1e-4)
    default.close()
    with_hulls.close()


@pytest.mark.parametrize("key,value", [("fx_px", -3.0), ("fy_px", 0.0), ("width_px", 0), ("height_px", 0),
                                       ("cx_px", 700.0), ("cx_px", -1.0), ("cy_px", 480.0),
                                       ("min_range_m", 5.0), ("depth_backend", "lidar")])
def test_bad_intrinsics_are_refused(key, value):
    with pytest.raises(InputError, match=key):
        config_from_dict({"camera": {key: value}})


def test_camera_must_match_its_configuration_and_inputs_are_checked(clean):
    m, d, cfg, dc = clean
    other = dataclasses.replace(cfg, fx_px=500.0)
    with pytest.raises(InputError, match="intrinsics"):
        DepthCamera(m, "oblique", other)
    with pytest.raises(InputError, match="nope"):
        DepthCamera(m, "nope", cfg)
    with pytest.raises(InputError, match="shape"):
        backproject(np.zeros((10, 10), np.float32), dc.intrinsics, np.eye(4))
    assert depth_to_mm(np.array([0.0, 0.0004, 0.5, np.nan, 70.0])).tolist() == [0, 0, 500, 0, 0]


def test_camera_info_dict_is_a_ros_camera_info():
    intr = Intrinsics.from_config(Config().camera)
    info = intr.camera_info_dict()
    assert set(info) == {"header", "height", "width", "distortion_model", "D", "K", "R", "P", "binning_x",
                         "binning_y", "roi"}
    assert info["distortion_model"] == "plumb_bob" and info["D"] == [0.0] * 5
    assert (info["width"], info["height"]) == (640, 480)
    assert np.allclose(np.reshape(info["K"], (3, 3)), intr.K)
    P = np.reshape(info["P"], (3, 4))
    assert np.allclose(P[:, :3], intr.K) and np.allclose(P[:, 3], 0)
    assert np.allclose(np.reshape(info["R"], (3, 3)), np.eye(3))
    assert set(info["roi"]) == {"x_offset", "y_offset", "height", "width", "do_rectify"}


def test_a_render_depends_only_on_the_state_not_on_what_the_camera_saw_before(can_runner):
    """A fresh camera (a resumed campaign, a stream moved to another worker) sees exactly what a camera that
    rendered another view first sees."""
    the_rig = can_runner.rig
    scene, cfg = the_rig.scene, the_rig.config.camera
    seen, fresh = DepthCamera(scene.model, "wrist_camera", cfg), DepthCamera(scene.model, "wrist_camera", cfg)
    try:
        scene.reset(the_rig.scan_poses[0].q)
        seen.render(scene.data)
        scene.reset(the_rig.scan_poses[1].q)
        rgb, depth = seen.render(scene.data)
        rgb_f, depth_f = fresh.render(scene.data)
        assert np.count_nonzero(depth > 0) > 1000 and rgb.std() > 10     # a real image
        np.testing.assert_array_equal(rgb, rgb_f)
        np.testing.assert_array_equal(depth, depth_f)
    finally:
        seen.close()
        fresh.close()
        scene.reset()
