"""The pads' contact: friction by material, the contact patch, and a spin resistance that is the patch's
mu N mean|r| (rig/robot/contact.py, docs/reality_gap.md)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from rig.config import Config
from rig.episode import phases
from rig.episode.context import EpisodeSpec
from rig.episode.labels import object_R_in_tcp
from rig.episode.runner import EpisodeRunner
from rig.frames import make_T, rotation_angle_deg
from rig.robot.contact import SurfaceSamples, pad_friction, pad_patch

PAD_HALF = np.array([0.011, 0.004, 0.01875])      # 2f85.xml: 22 x 8 x 37.5 mm


def _patch(mesh: trimesh.Trimesh, pad_centre, inward=(0.0, 0.0, -1.0)):
    """The patch of a pad lying face down (inner face -z) at ``pad_centre`` on ``mesh`` (object frame = world)."""
    s = SurfaceSamples.of(mesh.vertices, mesh.faces)
    R = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])   # pad x, y (= thickness, up), z
    return pad_patch(s, np.eye(4), np.asarray(pad_centre, float), R, PAD_HALF, np.asarray(inward, float), 5e-4)


def test_patch_of_a_flat_face_a_cylinder_and_an_edge():
    # a flat face wider than the pad: the whole pad, mean lever arm 11.6 mm (uniform pressure, 22 x 37.5 mm)
    box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    flat = _patch(box, (0.0, 0.0, 0.05 + 0.004))
    assert flat.mean_radius_m == pytest.approx(0.0116, abs=0.0008)
    assert flat.area_m2 == pytest.approx(0.022 * 0.0375, rel=0.15)
    # a cylinder (radius 37 mm) lying across the pad's width: a strip along the 22 mm side, ~5.5 mm
    cyl = trimesh.creation.cylinder(radius=0.037, height=0.2, sections=128)
    cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [0, 1, 0]))
    across = _patch(cyl, (0.0, 0.0, 0.037 + 0.004))
    assert 0.004 < across.mean_radius_m < 0.0075
    # the same cylinder along the pad's length: a strip along the 37.5 mm side, longer lever arms
    along_cyl = trimesh.creation.cylinder(radius=0.037, height=0.2, sections=128)
    along_cyl.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    along = _patch(along_cyl, (0.0, 0.0, 0.037 + 0.004))
    assert along.mean_radius_m > across.mean_radius_m + 0.002
    # a box edge pressed into the pad: a thin line, far smaller than the flat face
    edge_box = trimesh.creation.box(extents=(0.1, 0.1, 0.1))
    edge_box.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 4, [0, 1, 0]))
    top = edge_box.vertices[:, 2].max()
    edge = _patch(edge_box, (0.0, 0.0, top + 0.004))
    assert edge.area_m2 < 0.25 * flat.area_m2


def test_pad_friction_follows_the_material_and_the_fixed_model():
    cfg = Config()
    assert pad_friction("glass", cfg) > pad_friction("pet", cfg) > pad_friction("hdpe", cfg)
    assert pad_friction("pet", cfg) == pytest.approx(cfg.contact.mu_pet * cfg.contact.pad_wear)
    fixed = cfg.replace(contact={"pad_model": "fixed"})
    assert pad_friction("glass", fixed) == pad_friction("pp", fixed) == fixed.gripper.pad_friction
    with pytest.raises(ValueError):
        pad_friction("wood", cfg)


def _held_salt(config):
    runner = EpisodeRunner(config, "salt", record_streams=False)
    w_T_o = runner.preview_placement(0, "upright")
    centre = w_T_o[:3, 3] + np.array([0.0, 0.0, 0.55 * runner.obj.height_m])
    for a in ([-1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 1.0, 0.0]):
        a, y = np.array(a), np.array([0.0, 0.0, 1.0])
        T = make_T(np.column_stack([a, y, np.cross(a, y)]), centre - 0.012 * a)
        if runner.plan_grasp(T) is not None:
            break
    spec = EpisodeSpec(attempt=0, placement="upright", scan_index=0, seed=0, success_ratio_before=0.0, grasp_world_T=T)
    runner.run_episode(spec, phases=phases.PROTOCOL[:7])     # held, lifted
    return runner


def _pivot_torque_nm(runner) -> float | None:
    """The torque about the closing axis (ramped up) at which the held object has turned 5 degrees."""
    sc = runner.scene
    d, b = sc.data, sc.object_body_id
    R0, closing = object_R_in_tcp(sc), sc.world_T_tcp()[:3, 2]
    for tau in np.arange(0.0, 3.0, 0.02):
        d.xfrc_applied[b, 3:] = tau * closing
        sc.step(25)
        if rotation_angle_deg(R0.T @ object_R_in_tcp(sc)) > 5.0:
            d.xfrc_applied[b] = 0.0
            return float(tau)
    d.xfrc_applied[b] = 0.0
    return None


def test_a_held_bottle_pivots_at_the_patch_torque_not_at_corner_lever_arms():
    base = Config().replace(errors={"preset": "ideal"}, protocol={"planning_scene": "true"})
    runner = _held_salt(base)
    sc = runner.scene
    m = sc.model
    fl, fr = runner.rig.gripper.pad_forces_n(sc.object_body_id)
    predicted = sum(m.geom_friction[g, 1] * f for g, f in zip(sc.pad_geom_ids, (fl, fr)))
    got = _pivot_torque_nm(runner)
    assert got is not None and 0.6 * predicted <= got <= 1.4 * predicted, (got, predicted)
    # without torsional friction nothing but the contacts' small offsets resists the turn
    runner0 = _held_salt(base.replace(contact={"torsion": "fixed"}, gripper={"pad_torsional_friction_m": 0.0}))
    assert _pivot_torque_nm(runner0) < 0.2 * predicted
