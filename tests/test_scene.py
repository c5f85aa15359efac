"""The composed scene: files, names, frames, table, camera placement, physics options, reset and objects."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from rig.config import Config
from rig.frames import T_inv, make_T
from rig.model.objects import box_object
from rig.model.scene import ARM_JOINTS, GRIPPER_XML, RIG_XML, UR5_XML, build_scene, quiet_mujoco
from rig.robot.gripper import set_parallel_pose

WORKSPACE_X = (-0.7, -0.3)      # facts §2
WORKSPACE_Y = (-0.25, 0.25)


@pytest.fixture(scope="module")
def scene():
    return build_scene(Config().validate(), box_object(size_m=(0.06, 0.06, 0.10), mass_kg=0.5))


def test_asset_files_load_on_their_own():
    for path in (UR5_XML, GRIPPER_XML):
        assert mujoco.MjModel.from_xml_path(str(path)).nbody > 1
    with quiet_mujoco():
        tool = mujoco.MjModel.from_xml_path(str(RIG_XML))
    assert tool.site("tcp").id >= 0 and tool.body("left_pad").id >= 0
    assert tool.camera("wrist_camera").id >= 0
    assert tool.body_mass[tool.body("ft300").id] == pytest.approx(0.3)       # facts §4
    assert tool.body_mass[tool.body("d435").id] == pytest.approx(0.072)      # facts §5


def test_names_exist(scene):
    m = scene.model
    for j in ARM_JOINTS:
        assert m.joint(j).id >= 0
    assert m.camera("wrist_camera").id == scene.camera_id
    assert m.site("tcp").id == scene.tcp_site_id
    assert m.site("flange").id == scene.flange_site_id and m.site("base").id == scene.base_site_id
    assert m.actuator("fingers").id == scene.gripper_actuator_id
    assert (m.body("left_pad").id, m.body("right_pad").id) == scene.pad_body_ids
    assert {int(m.geom_bodyid[g]) for g in scene.pad_geom_ids} == set(scene.pad_body_ids)
    assert len(scene.pad_geom_ids) == 8                          # 2 x 2 tiles per pad
    assert len(scene.arm_qpos_adr) == len(scene.arm_dof_adr) == len(scene.arm_actuator_ids) == 6
    assert scene.object_body_id == m.body("object").id
    # one named frame per body (the recorder names its frames after them)
    names = [m.body(i).name for i in range(m.nbody)]
    assert all(names) and len(set(names)) == len(names)


def test_table_top_is_z0_and_covers_workspace_and_base(scene):
    m, d = scene.model, scene.data
    t = scene.table_geom_id
    mujoco.mj_forward(m, d)
    pos, half = d.geom_xpos[t], m.geom_size[t]
    assert pos[2] + half[2] == pytest.approx(0.0, abs=1e-12)
    assert half[2] >= 0.01                                     # a real slab under the plane
    assert pos[0] - half[0] < WORKSPACE_X[0] and pos[0] + half[0] > 0.1      # workspace and the arm base
    assert pos[1] - half[1] < WORKSPACE_Y[0] and pos[1] + half[1] > WORKSPACE_Y[1]
    # an object released above the table comes to rest on the plane z = 0
    scene.reset()
    scene.set_object_pose(make_T(np.eye(3), [-0.45, 0.1, 0.05]))
    scene.step(400)
    z = scene.world_T_object()[2, 3]
    assert -0.001 <= z <= 0.0005


def test_home_is_above_the_workspace_looking_down(scene):
    scene.reset()
    T = scene.world_T_tcp()
    x, y, z = T[:3, 3]
    assert WORKSPACE_X[0] <= x <= WORKSPACE_X[1] and WORKSPACE_Y[0] <= y <= WORKSPACE_Y[1] and z >= 0.3
    assert T[:3, 0] @ np.array([0, 0, -1.0]) > 0.999              # approach straight down
    np.testing.assert_allclose(scene.data.qpos[scene.arm_qpos_adr], scene.home_qpos)
    np.testing.assert_allclose(scene.data.ctrl[scene.arm_actuator_ids], scene.home_qpos)


def _pad_centres_in_tcp(scene):
    d = scene.data
    tcp_T_world = T_inv(scene.world_T_tcp())
    return [(tcp_T_world @ np.append(d.xpos[b], 1.0))[:3] for b in scene.pad_body_ids], \
        np.array([0.011, 0.003175, 0.01875])


def test_tcp_is_between_the_pads(scene):
    scene.reset()
    for gap_q in (0.0, 0.4, 0.8):                       # open, half, closed (driver angle, rad)
        d = scene.data
        set_parallel_pose(scene.model, d, gap_q)
        mujoco.mj_forward(scene.model, d)
        (pl, pr), half = _pad_centres_in_tcp(scene)
        # closing along tcp z: one pad on each side of the tcp, both on the tcp's line
        assert pl[2] > 0 > pr[2] or pr[2] > 0 > pl[2]
        assert abs(pl[1]) < 1e-6 and abs(pr[1]) < 1e-6
        # the tcp lies within the pads' extent along the approach (x), the pad centre ahead of it
        for p in (pl, pr):
            assert p[0] - half[2] < 0.0 < p[0] + half[2]
            assert 0.0 <= p[0] <= 0.0165
    scene.reset()


def test_wrist_camera_looks_along_the_approach_past_the_fingers(scene):
    """Rays through the whole image (edges and corners included) hit no part of the robot, open or closed,
    and the camera sees the table from home."""
    m, d = scene.model, scene.data
    cam = Config().validate().camera
    u, v = np.meshgrid(np.linspace(0, cam.width_px - 1, 81), np.linspace(0, cam.height_px - 1, 61))
    rays_opt = np.stack([(u - cam.cx_px) / cam.fx_px, (v - cam.cy_px) / cam.fy_px, np.ones_like(u)], -1)
    rays_opt = rays_opt.reshape(-1, 3)
    robot_bodies = {i for i in range(m.nbody) if m.body_rootid[i] == m.body("base_link").id}
    scene.reset()
    for q in (0.0, 0.8):
        set_parallel_pose(m, d, q)
        mujoco.mj_forward(m, d)
        T = scene.world_T_camera_optical()
        assert T[:3, 2] @ scene.world_T_tcp()[:3, 0] > 0.999           # optical axis = approach
        vec = rays_opt @ T[:3, :3].T
        vec /= np.linalg.norm(vec, axis=1, keepdims=True)
        n = len(vec)
        geom_id = np.zeros(n, np.int32)
        dist = np.zeros(n)
        mujoco.mj_multiRay(m, d, T[:3, 3], vec.ravel(), None, 1, -1, geom_id, dist, None, n, 5.0)
        hit_bodies = set(m.geom_bodyid[geom_id[geom_id >= 0]].tolist())
        assert not (hit_bodies & robot_bodies), [m.body(b).name for b in hit_bodies & robot_bodies]
        assert (geom_id == scene.table_geom_id).mean() > 0.5
    # the hand-eye transform is rigid
    a = scene.tcp_T_camera_optical()
    scene.reset(scene.home_qpos + np.array([0.3, -0.2, 0.1, 0.4, -0.5, 1.0]))
    np.testing.assert_allclose(scene.tcp_T_camera_optical(), a, atol=1e-9)
    scene.reset()


def test_physics_options_come_from_the_config():
    cfg = Config().validate().replace(physics={"noslip_iterations": 5, "impratio": 20.0, "timestep_s": 0.001,
                                               "cone": "pyramidal", "integrator": "implicit",
                                               "solver_iterations": 80})
    m = build_scene(cfg).model
    assert m.opt.noslip_iterations == 5 and m.opt.impratio == 20.0 and m.opt.timestep == 0.001
    assert m.opt.tolerance == Config().physics.solver_tolerance
    assert m.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICIT and m.opt.iterations == 80
    default = build_scene(Config().validate()).model
    assert default.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and default.opt.noslip_iterations == 0
    assert default.opt.impratio == 100.0 and default.opt.timestep == 0.002


def test_a_finer_step_inside_a_block_only(scene):
    scene.reset()
    t0 = scene.data.time
    with scene.timestep(0.0005):
        assert scene.model.opt.timestep == 0.0005
        scene.step(4)
    assert scene.data.time - t0 == pytest.approx(0.002)
    assert scene.model.opt.timestep == 0.002
    with pytest.raises(RuntimeError):
        with scene.timestep(0.001):
            raise RuntimeError("a phase fails inside the block")
    assert scene.model.opt.timestep == 0.002


def test_reset_is_deterministic_and_hooks_run_once_per_step(scene):
    calls = []
    scene.step_hooks.append(lambda s: calls.append(s.data.time))
    try:
        scene.reset()
        scene.data.ctrl[scene.arm_actuator_ids[0]] += 0.3
        scene.data.ctrl[scene.gripper_actuator_id] = 200
        w0 = scene.physics_wall_s
        scene.step(5)
        scene.step(1)
        assert len(calls) == 2 and calls[0] == pytest.approx(5 * scene.model.opt.timestep)
        assert scene.physics_wall_s > w0
        for _ in range(50):
            scene.step(4)
        a = scene.data.qpos.copy()
        scene.reset()
        scene.data.ctrl[scene.arm_actuator_ids[0]] += 0.3
        scene.data.ctrl[scene.gripper_actuator_id] = 200
        for _ in range(51):
            scene.step(4 if _ else 6)
        np.testing.assert_array_equal(scene.data.qpos, a)
    finally:
        scene.step_hooks.clear()
    scene.reset()
    assert scene.data.time == 0.0 and scene.data.ctrl[scene.gripper_actuator_id] == 0.0


def test_object_pose_round_trip(scene):
    scene.reset()
    R = make_T(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]))[:3, :3]
    T = make_T(R, [-0.6, -0.1, 0.2])
    scene.set_object_pose(T)
    np.testing.assert_allclose(scene.world_T_object(), T, atol=1e-12)
    assert np.all(scene.data.qvel[scene.object_dof_adr:scene.object_dof_adr + 6] == 0)
    scene.step(50)
    assert scene.world_T_object()[2, 3] < 0.2                        # it falls: a free body
