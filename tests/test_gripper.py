"""The Robotiq 2F-85 model and its commands: stroke, speed, force, linkage, object detection, holding."""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
import pytest

from rig.robot.arm import Arm
from rig.config import Config
from rig.errors import InputError
from rig.robot.gripper import Gripper, GripperGeometry
from rig.model.objects import box_object
from rig.model.scene import build_scene
from rig.frames import T_inv, make_T, mat_to_quat_wxyz

GRIPPER_XML = Path(__file__).resolve().parent.parent / "assets" / "ur5_robotiq" / "2f85.xml"


def _block_scene(width_m: float, depth_along_approach_m: float = 0.0142, half_length_m: float = 0.015):
    """The rig at home with a static block (a world geom) between the pads, ``width_m`` across the closing
    direction, centred ``depth_along_approach_m`` ahead of the tcp (0.0142 m = the pads' centre at 40 mm)."""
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
        g = m.geom(name)
        # one soft-finger contact per pad (an ellipsoid; a box gets a contact at each corner)
        assert g.type[0] == mujoco.mjtGeom.mjGEOM_ELLIPSOID
        # 22 mm wide x 37.5 mm long (facts §4); torsional friction on; silicone-like friction
        assert 2 * g.size[0] == pytest.approx(0.022) and 2 * g.size[2] == pytest.approx(0.0375)
        assert g.condim[0] >= 4 and g.friction[0] >= 1.0 and g.friction[1] > 0
    # exactly one collision geom on each finger link reaches the gripping plane; every other one stays at least
    # 1 mm behind it, so there is no seam between stacked boxes on the gripping face (facts §4 pitfall)
    for body, pad in (("left_finger", "left_pad"), ("right_finger", "right_pad")):
        b = m.body(body).id
        coll = [i for i in range(m.ngeom) if m.geom_bodyid[i] == b and m.geom_contype[i]]
        reach = {m.geom(i).name: abs(m.geom_pos[i][1]) + m.geom_size[i][1] for i in coll}   # along closing
        face = reach.pop(pad)
        assert reach and all(r <= face - 0.001 for r in reach.values()), reach
    a = m.actuator("fingers")
    assert tuple(a.ctrlrange) == (0.0, 255.0)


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
    """The pads translate without turning, and advance along the approach while closing (the 2F-85's
    circular finger path): the fingertips end ~162.8 mm from the mounting face (facts §4)."""
    scene, gr = free_rig
    m, d = scene.model, scene.data
    scene.reset()
    base = m.body("gripper_base").id
    pad = m.geom("left_pad").id

    def pad_in_base():
        R_b = d.xmat[base].reshape(3, 3)
        return R_b.T @ (d.geom_xpos[pad] - d.xpos[base]), R_b.T @ d.geom_xmat[pad].reshape(3, 3)

    p_open, R_open = pad_in_base()
    tip_open = p_open[2] + m.geom_size[pad][2]
    gr.close(force_n=100, speed_mm_s=150)
    p_closed, R_closed = pad_in_base()
    np.testing.assert_allclose(R_closed, R_open, atol=1e-3)     # parallel within ~0.06 deg
    np.testing.assert_allclose(R_open, np.eye(3), atol=1e-9)
    assert p_open[1] - p_closed[1] == pytest.approx(0.0425, abs=0.001)   # half the stroke per finger
    assert p_closed[2] - p_open[2] > 0.008                              # arc: ~10 mm forward when closing
    finger = [i for i in range(m.ngeom) if m.geom_bodyid[i] == m.body("left_finger").id and m.geom_contype[i]]
    tip_closed = max((np.linalg.inv(d.xmat[base].reshape(3, 3)) @ (d.geom_xpos[i] - d.xpos[base]))[2]
                     + m.geom_size[i][2] for i in finger)
    assert tip_closed == pytest.approx(0.1628, abs=0.0015)                # height 162.8 mm (facts §4)
    # the tcp is 128 mm from the mounting face, about 25 mm behind the open fingertips (facts §2)
    assert tip_open - 0.128 == pytest.approx(0.025, abs=0.003)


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
    left_id, right_id = m.geom("left_pad").id, m.geom("right_pad").id
    f, sums = np.zeros(6), {left_id: 0.0, right_id: 0.0}
    for i in range(d.ncon):
        g1, g2 = d.contact.geom[i]
        pad = g1 if g1 in sums else g2 if g2 in sums else None
        if pad is not None and m.geom_bodyid[g1 if pad == g2 else g2] == 0:
            mujoco.mj_contactForce(m, d, i, f)
            sums[pad] += f[0]
    assert sums[left_id] > 50 and sums[right_id] > 50
    assert gr.pad_forces_n(body_id=0) == pytest.approx((sums[left_id], sums[right_id]), rel=1e-12)


def test_fingertip_squeeze_keeps_pads_parallel():
    """A block touching only the last 8 mm of the pads: the force still matches and the pads do not tilt."""
    scene, gr, _ = _block_scene(width_m=0.040, depth_along_approach_m=0.028, half_length_m=0.004)
    m, d = scene.model, scene.data
    gr.close(force_n=235, speed_mm_s=150)
    scene.step(50)
    left, right = gr.pad_forces_n(body_id=0)
    assert left == pytest.approx(235, rel=0.10) and right == pytest.approx(235, rel=0.10)
    base = m.body("gripper_base").id
    for name in ("left_pad", "right_pad"):
        R = d.xmat[base].reshape(3, 3).T @ d.geom_xmat[m.geom(name).id].reshape(3, 3)
        np.testing.assert_allclose(R, np.eye(3), atol=1e-3)     # < 0.06 deg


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
    """A 0.5 kg box grasped from above at 100 N, lifted and held for 5 s: slip <= 2 mm relative to the tcp."""
    box = box_object(size_m=(0.05, 0.06, 0.10), mass_kg=0.5)
    scene = build_scene(Config().validate(), box)
    arm, gr = Arm(scene), Gripper(scene)
    scene.step(100)
    R = scene.world_T_tcp()[:3, :3]                         # home: approach straight down
    x, y = scene.world_T_object()[:2, 3]
    arm.move_joints(arm.ik(make_T(R, [x, y, 0.20])), max_speed_rad_s=2.0)
    arm.move_linear(make_T(R, [x, y, 0.07]), speed_m_s=0.2)
    gr.close(force_n=100, speed_mm_s=150)
    assert gr.object_detected()
    assert gr.width_m() == pytest.approx(0.05, abs=0.001)
    arm.move_linear(make_T(R, [x, y, 0.25]), speed_m_s=0.2)
    assert scene.world_T_object()[2, 3] > 0.15                # lifted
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
