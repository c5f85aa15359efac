"""The reality-gap model (docs/reality_gap.md): each error source does what it says, is drawn from its seed,
is logged, and is off in the ideal preset."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.config import Config, config_from_dict
from rig.episode.context import EpisodeSpec, Rig
from rig.episode.runner import EpisodeRunner
from rig.frames import T_inv, rotation_angle_deg
from rig.model.calibration import draw_calibration
from rig.sensing.depth_noise import StereoErrors, apply_depth_noise, correlated_field

CAM = Config().camera


def test_calibration_is_a_function_of_its_seed_and_the_ideal_preset_draws_nothing():
    e = Config().errors
    a, b, c = draw_calibration(3, e), draw_calibration(3, e), draw_calibration(4, e)
    assert a.to_json() == b.to_json() and a.to_json() != c.to_json()
    # RMS magnitudes over many rigs match the configured ones
    rigs = [draw_calibration(s, e) for s in range(400)]
    rms_t = math.sqrt(np.mean([np.sum(r.hand_eye_translation_m ** 2) for r in rigs]))
    rms_r = math.sqrt(np.mean([np.sum(r.hand_eye_rotvec_rad ** 2) for r in rigs]))
    assert rms_t == pytest.approx(e.hand_eye_translation_mm * 1e-3, rel=0.1)
    assert math.degrees(rms_r) == pytest.approx(e.hand_eye_rotation_deg, rel=0.1)
    ideal = config_from_dict({"errors": {"preset": "ideal"}}).errors
    assert not draw_calibration(3, ideal).any
    # the ideal preset keeps a magnitude given explicitly (one source at a time)
    one = config_from_dict({"errors": {"preset": "ideal", "hand_eye_rotation_deg": 0.4}}).errors
    assert one.hand_eye_rotation_deg == 0.4 and one.hand_eye_translation_mm == 0.0
    # ... the same built in Python, from a campaign's config.toml, or by replacing the preset
    from rig.config import ErrorsConfig
    assert ErrorsConfig(preset="ideal") == ideal and not draw_calibration(3, ErrorsConfig(preset="ideal")).any
    assert ErrorsConfig(preset="ideal", hand_eye_rotation_deg=0.4) == one
    assert config_from_dict(Config().replace(errors={"preset": "ideal"}).to_dict()).errors == ideal
    assert Config().replace(errors={"preset": "ideal"}).replace(errors={"preset": "calibrated"}).errors == e


def test_the_robot_perceives_from_a_believed_camera_pose_and_moves_a_true_arm():
    cfg = Config()
    rig = Rig(cfg, "diced_tomatoes_can", calibration_seed=7)
    try:
        q = rig.scan_poses[1].q
        rig.scene.reset(q)
        true = rig.scene.world_T_camera_optical()
        believed = rig.believed_world_T_optical(q)
        err = T_inv(true) @ believed
        # the believed pose is off by the hand-eye error and the arm's kinematic error: millimetres and
        # tenths of a degree, not zero and not centimetres
        assert 0.3e-3 < np.linalg.norm(err[:3, 3]) < 25e-3
        assert 0.02 < rotation_angle_deg(err[:3, :3]) < 5.0
        # the nominal kinematics the planner uses do not hold for the true (physics) arm
        nominal_tcp = rig.arm.fk(q)["tcp"][:3, 3]
        assert 0.05e-3 < np.linalg.norm(rig.scene.world_T_tcp()[:3, 3] - nominal_tcp) < 10e-3
    finally:
        rig.close()
    ideal = Rig(cfg.replace(errors={"preset": "ideal"}), "diced_tomatoes_can", calibration_seed=7)
    try:
        q = ideal.scan_poses[1].q
        ideal.scene.reset(q)
        err = T_inv(ideal.scene.world_T_camera_optical()) @ ideal.believed_world_T_optical(q)
        assert np.linalg.norm(err[:3, 3]) < 1e-9 and rotation_angle_deg(err[:3, :3]) < 1e-6
    finally:
        ideal.close()


def test_disparity_bias_grows_with_the_square_of_the_distance():
    cfg = CAM
    fb = cfg.depth_fx_px * cfg.baseline_m
    for z in (0.4, 0.8):
        flat = np.full((60, 80), z, np.float32)
        out = apply_depth_noise(flat, cfg, np.random.default_rng(0), StereoErrors(disparity_bias_px=0.25))
        want = fb / (fb / z + 0.25) - z                      # ~ -z^2 d / (f B)
        assert float(np.mean(out - flat)) == pytest.approx(want, rel=0.05)
    near = np.mean(apply_depth_noise(np.full((60, 80), 0.4, np.float32), cfg, np.random.default_rng(0),
                                     StereoErrors(disparity_bias_px=0.25)) - 0.4)
    far = np.mean(apply_depth_noise(np.full((60, 80), 0.8, np.float32), cfg, np.random.default_rng(0),
                                    StereoErrors(disparity_bias_px=0.25)) - 0.8)
    assert far / near == pytest.approx(4.0, rel=0.1)


def test_correlated_noise_moves_neighbouring_pixels_together_and_independent_noise_does_not():
    field = correlated_field((240, 320), 4.0, np.random.default_rng(1))
    assert float(np.std(field)) == pytest.approx(1.0, rel=0.1)
    assert np.corrcoef(field[:, :-2].ravel(), field[:, 2:].ravel())[0, 1] > 0.8
    assert abs(np.corrcoef(field[:, :-40].ravel(), field[:, 40:].ravel())[0, 1]) < 0.1
    flat = np.full((240, 320), 0.5, np.float32)
    plain = apply_depth_noise(flat, CAM, np.random.default_rng(2)) - flat
    assert abs(np.corrcoef(plain[:, :-2].ravel(), plain[:, 2:].ravel())[0, 1]) < 0.1
    corr = apply_depth_noise(flat, CAM, np.random.default_rng(2), StereoErrors(correlated_px=0.1)) - flat
    assert np.corrcoef(corr[:, :-2].ravel(), corr[:, 2:].ravel())[0, 1] > 0.5


def test_flying_pixels_float_between_foreground_and_background():
    depth = np.full((60, 80), 0.9, np.float32)
    depth[:, 40:] = 0.5                                       # a step: the near half and the far half
    cfg = CAM.__class__(**{**CAM.__dict__, "edge_dropout": 0.0})
    out = apply_depth_noise(depth, cfg, np.random.default_rng(3), StereoErrors(edge_flying=1.0))
    edge = out[:, 38:42]
    between = (edge > 0.55) & (edge < 0.85)
    assert between.mean() > 0.3                               # points in mid-air at the silhouette
    none = apply_depth_noise(depth, cfg, np.random.default_rng(3))[:, 38:42]
    assert ((none > 0.55) & (none < 0.85)).mean() == 0.0


def test_episode_records_its_draws_and_the_grip_force_varies_by_episode():
    runner = EpisodeRunner(Config(), "diced_tomatoes_can", record_streams=False, calibration_seed=2)
    try:
        forces = []
        for seed in range(4):
            ctx = runner.run_episode(EpisodeSpec(attempt=seed, placement="upright", scan_index=seed % 4, seed=seed,
                                                 success_ratio_before=0.0))
            rec = ctx.record.to_json()
            assert rec["calibration_seed"] == 2
            assert rec["errors"]["calibration"] == runner.rig.calibration.to_json()
            assert rec["errors"]["camera_error_mm"] > 0
            if "grip_force_n" in rec["errors"]:
                forces.append(rec["errors"]["grip_force_n"])
        assert len(set(forces)) == len(forces) >= 2
        sigma = Config().errors.grip_force_sigma_n
        assert all(abs(f - Config().gripper.force_n) <= 2 * sigma + 1e-6 for f in forces)
    finally:
        runner.close()
