"""The Robotiq 2F-85 model and its commands: stroke, speed, force, the underactuated linkage (parallel and
encompassing grips), object detection, holding."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from rig.config import Config
from rig.errors import InputError
from rig.frames import T_inv, make_T, mat_to_quat_wxyz
from rig.model.objects import box_object
from rig.model.scene import build_scene
from rig.robot.arm import Arm
from rig.robot.gripper import Gripper, GripperGeometry, set_parallel_pose

GRIPPER_XML = Path(__file__).resolve().parent.parent / "assets" / "ur5_robotiq" / "2f85.xml"


PARALLEL_ABOVE_M = 0.004    # a block this far toward the fingertips from the pads' centres: a parallel grip


def _block_scene(width_m: float, depth_along_approach_m: float | None = None, half_length_m: float = 0.015):
    """The rig at home with a static block (a world geom) between the pads, ``width_m`` across the closing
    direction, centred ``depth_along_approach_m`` ahead of the tcp (default: 4 mm toward the fingertips from
    the pads' centres at that width, where the fingers grip in parallel)."""
    if depth_along_approach_m is None:
        depth_along_approach_m = GripperGeometry.nominal().pad_lead_m(width_m) + PARALLEL_ABOVE_M
    cfg = Config().validate()
    probe = build_scene(cfg)
    world_T_tcp = probe.world_T_tcp()
    centre = world_T_tcp @ np.array([depth_along_approach_m, 0.0, 0.0, 1.0])   # tcp +x = approach

    def add_block(spec):
        g = spec.worldbody.add_geom(name="fixture_block", type=mujoco.mjtGeom.mjGEOM_BOX,
                                    size=[half_length_m, 0.015, width_m / 2], pos=centre[:3].tolist())
        g.quat = mat_to_quat_wxyz(world_T_tcp[:3, :3]).tolist()    # block axes = tcp axes (z = closing)
        g.friction = [0.8, 0.005, 0.0001]

    scene = build_scene(cfg, customize=add_block)
    return scene, Gripper(scene), scene.model.geom("fixture_block").id


@pytest.fixture(scope="module")
def free_rig(rig_scene):
    rig_scene.reset()
    return rig_scene, Gripper(rig_scene)


def test_standalone_model_mass_and_names():
    m = mujoco.MjModel.from_xml_path(str(GRIPPER_XML))     # loads on its own
    assert sum(m.body_mass) == pytest.approx(0.925, abs=1e-6)          # facts §4
    for name in ("left_pad", "right_pad"):
        b = m.body(name).id
        tiles = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_contype[g]]
        # a flat silicone face of 22 mm x 37.5 mm (facts §4), 2 x 2 coplanar boxes: a face-on contact is
        # several points spread over the patch
        assert len(tiles) == 4 and all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in tiles)
        lo = np.min([m.geom_pos[g] - m.geom_size[g] for g in tiles], axis=0)
        hi = np.max([m.geom_pos[g] + m.geom_size[g] for g in tiles], axis=0)
        np.testing.assert_allclose(hi - lo, [0.022, 0.00635, 0.0375], atol=1e-9)
        assert len({round(float(m.geom_pos[g][1]), 9) for g in tiles}) == 1     # coplanar
        assert all(m.geom_condim[g] == 3 and m.geom_priority[g] == 1 for g in tiles)
    # the finger link behind each pad stands 6 mm behind the gripping face: no seam to trap a thin object
    # (facts §4 pitfall)
    for side, inward in (("left", -1.0), ("right", 1.0)):        # toward the other finger, follower frame
        b = m.body(f"{side}_follower").id
        link = [g for g in range(m.ngeom) if m.geom_bodyid[g] == b and m.geom_contype[g]]
        pad_face = inward * m.body(f"{side}_pad").pos[1] + 0.003175
        reach = [inward * m.geom_pos[g][1] + m.geom_size[g][1] for g in link]
        assert link and all(r <= pad_face - 0.006 for r in reach), (reach, pad_face)
    a = m.actuator("fingers")
    assert tuple(a.ctrlrange) == (0.0, 255.0)
    # the underactuation spring (Robotiq's figures): 0.0004 N m/deg, 37 N mm toward parallel when open
    j = m.joint("left_follower_joint")
    assert m.jnt_stiffness[j.id] == pytest.approx(0.0004 * 180 / np.pi, rel=0.01)
    assert abs(m.jnt_stiffness[j.id] * m.qpos_spring[j.qposadr[0]]) == pytest.approx(0.037, rel=0.02)


def test_open_stroke_and_closed_on_nothing(free_rig):
    scene, gr = free_rig
    scene.reset()
    assert gr.width_m() == pytest.approx(0.085, abs=0.001)              # 85 mm stroke (facts §4)
    gr.close(force_n=100, speed_mm_s=150)
    assert gr.width_m() <= 0.001
    assert not gr.object_detected()
    gr.open(speed_mm_s=150)
    assert gr.width_m() == pytest.approx(0.085, abs=0.001)
    assert not gr.object_detected()


@pytest.mark.parametrize("speed_mm_s", [20.0, 150.0])
def test_closing_speed_follows_the_command(free_rig, speed_mm_s):
    scene, gr = free_rig
    scene.reset()
    gr.command(255, 100, speed_mm_s)
    scene.step(50)                                   # 0.1 s: past the start transient
    w0, t0 = gr.width_m(), scene.data.time
    scene.step(100)                                  # 0.2 s of steady closing
    rate_mm_s = 1e3 * (w0 - gr.width_m()) / (scene.data.time - t0)
    assert rate_mm_s == pytest.approx(speed_mm_s, rel=0.05)


def test_linkage_keeps_pads_parallel_on_the_real_arc(free_rig):
    """Closing on nothing, the pads translate without turning (the spring keeps the coupler on its pin) and
    advance along the approach on the real circular path: fingertips at 162.8 mm from the mounting face when
    closed (facts §4)."""
    scene, gr = free_rig
    m, d = scene.model, scene.data
    scene.reset()
    base = m.body("gripper_base").id

    def pad_in_base(side):
        R_b = d.xmat[base].reshape(3, 3)
        b = m.body(f"{side}_pad").id
        return R_b.T @ (d.xpos[b] - d.xpos[base]), R_b.T @ d.xmat[b].reshape(3, 3)

    p_open, R_open = pad_in_base("left")
    tip_open = p_open[2] + 0.01875
    gr.close(force_n=100, speed_mm_s=150)
    p_closed, R_closed = pad_in_base("left")
    np.testing.assert_allclose(R_closed, R_open, atol=1e-3)     # parallel within ~0.06 deg
    np.testing.assert_allclose(R_open, np.eye(3), atol=1e-9)
    assert p_open[1] - p_closed[1] == pytest.approx(0.0425, abs=0.001)   # half the stroke per finger
    assert p_closed[2] - p_open[2] > 0.012                              # arc: ~13 mm forward when closing
    assert p_closed[2] + 0.01875 == pytest.approx(0.1628, abs=0.001)    # height 162.8 mm (facts §4)
    # the tcp is 128 mm from the mounting face, about 25 mm behind the open fingertips (facts §2; the linkage's
    # published joint origins put them 21.5 mm ahead of it)
    assert tip_open - 0.128 == pytest.approx(0.0215, abs=0.001)


def _gripper_with_probe(probe) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """The gripper alone (fixed, approach +z) with a static probe geom made by ``probe(spec)``."""
    spec = mujoco.MjSpec.from_file(str(GRIPPER_XML))
    probe(spec)
    m = spec.compile()
    return m, mujoco.MjData(m)


def _close_on(m, d, force_n=100.0, t_s=1.5) -> dict:
    a = m.actuator("fingers").id
    m.actuator_forcerange[a] = (-force_n, force_n)
    m.tendon_damping[m.tendon("fingers_gap").id] = force_n / 0.15
    d.ctrl[a] = 255
    mujoco.mj_step(m, d, int(t_s / m.opt.timestep))
    f, by_body = np.zeros(6), {}
    for i in range(d.ncon):
        c = d.contact[i]
        mujoco.mj_contactForce(m, d, i, f)
        for g in (c.geom1, c.geom2):
            name = m.body(m.geom_bodyid[g]).name
            if name != "world":
                by_body[name] = by_body.get(name, 0.0) + f[0]
    R = d.xmat[m.body("left_pad").id].reshape(3, 3)
    return {"tilt_deg": float(np.degrees(np.arctan2(R[1, 2], R[2, 2]))), "forces": by_body,
            "coupler": float(d.qpos[m.jnt_qposadr[m.joint("left_coupler_joint").id]])}


def _bar(width_m, z_m, half_z=0.002):
    def add(spec):
        g = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.03, width_m / 2, half_z], pos=[0, 0, z_m])
        g.friction = [0.5, 0.005, 0.0001]
    return add


def test_a_pinch_near_the_fingertips_is_parallel_and_one_low_on_the_pads_curls_them():
    """The 2F-85's grip modes (the linkage's statics): a thin bar pinched toward the fingertips, above the
    equilibrium line, keeps the coupler on its pin and the pads parallel, and the pads press with the set force;
    one at the pads' lower edge makes the fingertips turn in around it (encompassing)."""
    g = GripperGeometry.nominal()
    z_centre = g.tcp_from_base_m + g.pad_lead_m(0.06)
    high = _close_on(*_gripper_with_probe(_bar(0.06, z_centre + 0.008)))
    assert abs(high["tilt_deg"]) < 1.0 and high["coupler"] > -0.01
    # within 15%: the bar is fixed, so friction holds the pad against the last of its arc and takes a part of
    # the drive's force (a free object rises with the pads instead: test_squeeze_force_matches_the_command)
    assert high["forces"]["left_pad"] == pytest.approx(100, rel=0.15)
    low = _close_on(*_gripper_with_probe(_bar(0.06, z_centre - 0.018)))
    # the fixed bar lets the fingertips turn in only as far as the pads can roll on its edge without sliding
    # (mu 1): a few degrees, the coupler off its pin, and the tilted pads press harder than the set force
    assert low["tilt_deg"] < -1.5 and low["coupler"] < -0.02
    assert low["forces"]["left_pad"] > 1.2 * high["forces"]["left_pad"]


def test_a_round_object_deep_in_the_hand_gets_an_encompassing_grip():
    """A cylinder between the proximal phalanges (the inner knuckles): they stop on it and the fingertips close
    around it (Robotiq's encompassing grip), the object held by the knuckles and the pads."""
    def cyl(spec):
        g = spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.03, 0.03], pos=[0, 0, 0.095],
                                    quat=[0.7071068, 0, 0.7071068, 0])
        g.friction = [0.5, 0.005, 0.0001]
    r = _close_on(*_gripper_with_probe(cyl))
    assert r["forces"].get("left_spring_link", 0) > 20 and r["forces"].get("left_pad", 0) > 20
    assert r["tilt_deg"] < -30.0


def test_parallel_pose_is_the_models_parallel_grip(free_rig):
    """set_parallel_pose puts the linkage where the model's own loop closure is satisfied."""
    scene, _ = free_rig
    m = scene.model
    d = mujoco.MjData(m)
    for q in (0.0, 0.4, 0.8):
        set_parallel_pose(m, d, q)
        mujoco.mj_forward(m, d)
        loops = [i for i in range(m.neq) if m.eq_type[i] == mujoco.mjtEq.mjEQ_CONNECT]
        assert len(loops) == 2
        assert np.abs(d.efc_pos[d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY]).max() < 1e-6


@pytest.mark.parametrize("force_n", [20.0, 100.0, 235.0])
def test_squeeze_force_matches_the_command(force_n):
    scene, gr, block = _block_scene(width_m=0.040)
    gr.close(force_n=force_n, speed_mm_s=150)
    scene.step(50)
    left, right = gr.pad_forces_n(body_id=0)                 # the block is a world geom
    assert left == pytest.approx(force_n, rel=0.10)
    assert right == pytest.approx(force_n, rel=0.10)
    assert gr.width_m() == pytest.approx(0.040, abs=0.0005)
    assert gr.object_detected()
    # contacts with other bodies are not counted
    assert gr.pad_forces_n(body_id=scene.model.body("base_link").id) == (0.0, 0.0)


def test_pad_forces_are_the_contact_forces():
    """The pad forces read from the constraint forces equal mj_contactForce's normal forces, summed per pad."""
    scene, gr, _ = _block_scene(width_m=0.040)
    m, d = scene.model, scene.data
    gr.close(force_n=100, speed_mm_s=150)
    scene.step(50)
    left_id, right_id = m.body("left_pad").id, m.body("right_pad").id
    f, sums = np.zeros(6), {left_id: 0.0, right_id: 0.0}
    for i in range(d.ncon):
        b1, b2 = (int(m.geom_bodyid[g]) for g in d.contact.geom[i])
        pad = b1 if b1 in sums else b2 if b2 in sums else None
        if pad is not None and (b2 if pad == b1 else b1) == 0:
            mujoco.mj_contactForce(m, d, i, f)
            sums[pad] += f[0]
    assert sums[left_id] > 50 and sums[right_id] > 50
    assert gr.pad_forces_n(body_id=0) == pytest.approx((sums[left_id], sums[right_id]), rel=1e-12)


def test_fingertip_squeeze_keeps_pads_parallel():
    """A block touching only the last 8 mm of the pads: the force still matches and the pads stay parallel
    (the coupler on its pin: under 1.5 degrees at 235 N)."""
    scene, gr, _ = _block_scene(width_m=0.040, depth_along_approach_m=0.028, half_length_m=0.004)
    m, d = scene.model, scene.data
    gr.close(force_n=235, speed_mm_s=150)
    scene.step(50)
    left, right = gr.pad_forces_n(body_id=0)
    assert left == pytest.approx(235, rel=0.10) and right == pytest.approx(235, rel=0.10)
    base = m.body("gripper_base").id
    for name in ("left_pad", "right_pad"):
        R = d.xmat[base].reshape(3, 3).T @ d.xmat[m.body(name).id].reshape(3, 3)
        np.testing.assert_allclose(R, np.eye(3), atol=0.026)    # < 1.5 deg


def test_thin_plate_gets_the_full_force():
    scene, gr, _ = _block_scene(width_m=0.005)
    gr.close(force_n=100, speed_mm_s=150)
    scene.step(50)
    left, right = gr.pad_forces_n(body_id=0)
    assert left == pytest.approx(100, rel=0.10) and right == pytest.approx(100, rel=0.10)
    assert gr.object_detected()


def test_position_scale_and_bad_commands(free_rig):
    scene, gr = free_rig
    geo = GripperGeometry.nominal()
    assert geo.stroke_m == 0.085 and geo.tcp_from_base_m == 0.128       # facts §4, §2: read from 2f85.xml
    assert geo.gap_for_position(0) == pytest.approx(0.085) and geo.gap_for_position(255) == pytest.approx(0.0)
    assert geo.position_for_gap(geo.gap_for_position(100)) == pytest.approx(100)
    scene.reset()
    gr.command(128, 50, 150)
    scene.step(500)
    assert gr.width_m() == pytest.approx(gr.geometry.gap_for_position(128), abs=0.0005)
    assert gr.position() == pytest.approx(128, abs=1.5)
    for kwargs, word in (({"position": 256, "force_n": 50, "speed_mm_s": 100}, "position"),
                         ({"position": 10, "force_n": 10, "speed_mm_s": 100}, "force_n"),
                         ({"position": 10, "force_n": 50, "speed_mm_s": 200}, "speed_mm_s"),
                         ({"position": float("nan"), "force_n": 50, "speed_mm_s": 100}, "position")):
        with pytest.raises(InputError, match=word):
            gr.command(**kwargs)


def test_box_held_at_100_n_for_5_s_does_not_slip():
    """A 0.5 kg box grasped from above at 100 N by its top 15 mm (the fingertips' part of the pads: a parallel
    grip), lifted and held for 5 s: slip <= 2 mm relative to the tcp."""
    box = box_object(size_m=(0.05, 0.06, 0.10), mass_kg=0.5)
    scene = build_scene(Config().validate(), box)
    arm, gr = Arm(scene), Gripper(scene)
    scene.step(100)
    R = scene.world_T_tcp()[:3, :3]                         # home: approach straight down
    x, y = scene.world_T_object()[:2, 3]
    arm.move_joints(arm.ik(make_T(R, [x, y, 0.20])), max_speed_rad_s=2.0)
    arm.move_linear(make_T(R, [x, y, 0.117]), speed_m_s=0.2)
    gr.close(force_n=100, speed_mm_s=150)
    assert gr.object_detected()
    assert gr.width_m() == pytest.approx(0.05, abs=0.001)
    arm.move_linear(make_T(R, [x, y, 0.25]), speed_m_s=0.2)
    assert scene.world_T_object()[2, 3] > 0.12                # lifted with the hand
    tcp_T_obj0 = T_inv(scene.world_T_tcp()) @ scene.world_T_object()
    arm.wait(5.0)
    tcp_T_obj1 = T_inv(scene.world_T_tcp()) @ scene.world_T_object()
    slip_mm = 1e3 * np.linalg.norm(tcp_T_obj1[:3, 3] - tcp_T_obj0[:3, 3])
    assert slip_mm <= 2.0
    left, right = gr.pad_forces_n(scene.object_body_id)
    assert left == pytest.approx(100, rel=0.10) and right == pytest.approx(100, rel=0.10)
    # and it falls when released
    gr.open()
    scene.step(250)
    assert scene.world_T_object()[2, 3] < 0.01
