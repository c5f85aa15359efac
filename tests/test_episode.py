"""The episode: obvious outcomes must come out right, labels are consistent, the same seed repeats."""

import json

import numpy as np
import pytest
from conftest import collect

from rig.config import Config
from rig.episode.runner import EpisodeRunner
from rig.frames import make_T

# a top-down grasp frame: approach (x) straight down, closing (z) along world x, y = z cross x
TOP_DOWN_R = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture(scope="module")
def can(can_runner):
    return can_runner


def top_down_at(runner, seed, offset_m=(0.0, 0.0, 0.0)):
    """World grasp pose top-down across the middle of the can at its resting pose, plus a world offset."""
    w_T_o = runner.preview_placement(seed, "upright")
    h = runner.obj.height_m
    p = w_T_o[:3, 3] + np.array([0.0, 0.0, h - 0.03]) + np.asarray(offset_m)
    return make_T(TOP_DOWN_R, p)


def test_top_down_grasp_across_the_can_succeeds(can):
    rec = can.run(attempt=0, placement="upright", scan_index=0, seed=11, success_ratio_before=0.0,
                  grasp_world_T=top_down_at(can, 11))
    assert rec["invalid"] is None, rec["invalid"]
    assert rec["pool"] == "given"
    assert rec["success"] is True
    assert rec["stable"] is True
    assert rec["grip_force_n"] > 50
    assert rec["slip_mm"] < 5


def test_the_stability_test_turns_at_moveit_timing(can):
    """Four 90 deg wrist turns at MoveIt 1.0's 3.2 rad/s^2, trapezoidal (1.40 s each, peak 2.24 rad/s), each
    followed by 0.05 s of settling, then 0.3 s still: 6.10 s; the quintic turns of before take 1.68 s each."""
    seen = {}
    for timing in ("trapezoid", "quintic"):
        runner = can if timing == "trapezoid" else EpisodeRunner(
            Config().replace(protocol={"shake_timing": timing}), "diced_tomatoes_can", record_streams=False)
        w3 = runner.scene.arm_dof_adr[5]
        speeds = []
        def hook(s, speeds=speeds, w3=w3):
            speeds.append(abs(float(s.data.qvel[w3])))
        runner.scene.step_hooks.append(hook)
        try:
            rec = runner.run(attempt=0, placement="upright", scan_index=0, seed=11, success_ratio_before=0.0,
                             grasp_world_T=top_down_at(can, 11))
        finally:
            runner.scene.step_hooks.remove(hook)
            if runner is not can:
                runner.close()
        assert rec["success"] is True, rec
        seen[timing] = (runner.last_timings["shake"]["sim_s"], max(speeds))
    assert seen["trapezoid"][0] == pytest.approx(6.10, abs=0.03)
    assert seen["quintic"][0] == pytest.approx(4 * (1.68 + 0.05) + 0.3, abs=0.05)
    # the wrist's measured peak speed: the servo follows the reference's peak (2.24 and 1.75 rad/s) within 1%
    assert 0.8 * 2.24 < seen["trapezoid"][1] <= 1.01 * 2.24 and seen["quintic"][1] < seen["trapezoid"][1] - 0.3


@pytest.mark.parametrize("offset", [(0.10, 0.0, 0.0), (0.0, 0.0, 0.15)], ids=["10cm_beside", "15cm_above"])
def test_the_same_grasp_beside_or_above_the_can_fails(can, offset):
    rec = can.run(attempt=0, placement="upright", scan_index=0, seed=11, success_ratio_before=0.0,
                  grasp_world_T=top_down_at(can, 11, offset))
    assert rec["invalid"] is None, rec["invalid"]
    assert rec["success"] is False
    assert rec["stable"] is False
    assert rec["slip_mm"] is None


def test_object_frame_grasp_equals_world_frame_grasp(can):
    w_T_o = can.preview_placement(11, "upright")
    w_T_g = top_down_at(can, 11)
    rec_o = can.run(attempt=0, placement="upright", scan_index=0, seed=11, success_ratio_before=0.0,
                    grasp_object_T=np.linalg.inv(w_T_o) @ w_T_g)
    rec_w = can.run(attempt=0, placement="upright", scan_index=0, seed=11, success_ratio_before=0.0,
                    grasp_world_T=w_T_g)
    assert (rec_o["success"], rec_o["stable"]) == (rec_w["success"], rec_w["stable"]) == (True, True)
    np.testing.assert_allclose(rec_o["grasp_pose"]["position"], rec_w["grasp_pose"]["position"], atol=1e-9)


def test_sampled_episodes_label_consistently_and_repeat(can):
    recs = []
    for i, (placement, ratio) in enumerate([("upright", 0.0), ("drop", 0.0), ("drop", 0.9), ("upright", 1.0)]):
        rec = can.run(attempt=i, placement=placement, scan_index=i % 4, seed=200 + i, success_ratio_before=ratio)
        recs.append(rec)
        if rec["invalid"] is None:
            assert rec["n_candidates"] == 500
            assert rec["pool"] == ("top" if ratio < 0.8 else "bottom")
            assert isinstance(rec["success"], bool) and isinstance(rec["stable"], bool)
            assert not (rec["stable"] and not rec["success"])
            if rec["pool"] == "top":
                assert 0 <= rec["candidate_rank"] < 250
            else:
                assert 250 <= rec["candidate_rank"] < 500
            assert rec["object_pose"]["position"][0] == pytest.approx(-0.5, abs=0.21)
        else:
            assert rec["success"] is None and rec["stable"] is None
    assert sum(r["invalid"] is None for r in recs) >= 3
    again = can.run(attempt=1, placement="drop", scan_index=1, seed=201, success_ratio_before=0.0)
    a, b = dict(recs[1]), dict(again)
    a.pop("wall_time_s"), b.pop("wall_time_s")
    assert a == b


def test_grip_force_matters_for_a_heavy_pinch():
    """The 800 g salt bottle pinched from the side by the obvious suite's centred grasp (a parallel grip: the
    coupler on its pin), wrist shaken: lifted at 20 N and at 235 N (friction capacity 2 mu N = 15 N and 176 N
    against 7.8 N of weight), and it slips and turns further in the light grip."""
    from rig.validation.obvious import grasps_for_placement

    cfg = Config().replace(errors={"preset": "ideal"})
    runner = EpisodeRunner(cfg, "salt", record_streams=False)
    moved = {20.0: [], 235.0: []}
    try:
        for seed in range(2):
            w_T_o = runner.preview_placement(seed, "upright")
            side = next(g for g in grasps_for_placement(runner.obj, w_T_o) if g.kind == "side"
                        and g.variant == "centred")
            o_T_g = next(T for T in side.candidates if runner.plan_grasp(w_T_o @ T) is not None)
            for force in moved:
                rec = runner.run(attempt=0, placement="upright", scan_index=0, seed=seed, success_ratio_before=0.0,
                                 grasp_object_T=o_T_g, force_n=force)
                assert rec["invalid"] is None and rec["success"] is True, rec
                moved[force].append(rec["slip_mm"] + rec["errors"]["pivot_deg"])
    finally:
        runner.close()
    assert np.mean(moved[20.0]) > np.mean(moved[235.0]), moved


def test_trial_command_prints_one_json_record(tmp_path):
    out = tmp_path / "t.mcap"
    r = collect("trial", "--object", "7", "--placement", "drop", "--seed", "3", "--scan", "2", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads(r.stdout.strip().splitlines()[-1])
    for key in ("episode_id", "object", "object_id", "attempt", "placement", "scan_index", "seed", "n_candidates",
                "pool", "success_ratio_before", "candidate_rank", "candidate_score", "grasp_pose", "robot_pose",
                "success", "stable", "invalid", "sim_time_s", "wall_time_s", "grip_force_n", "slip_mm"):
        assert key in rec
    assert rec["object"] == "diced_tomatoes_can" and rec["placement"] == "drop" and rec["scan_index"] == 2
    assert out.exists() and out.stat().st_size > 10_000


@pytest.mark.parametrize("args, needle", [
    (["--object", "nope"], "nope"),
    (["--object", "salt", "--scan", "4"], "--scan"),
    (["--object", "salt", "--force", "500"], "--force"),
    (["--object", "salt", "--grasp", "1 2 3"], "--grasp"),
    (["--object", "salt", "--grasp", "0 0 0 0 0 0 0"], "--grasp"),
    (["--object", "salt", "--grasp", "0 0 nan 0 0 0 1"], "--grasp"),
    (["--object", "salt", "--placement", "sideways"], "--placement"),
])
def test_trial_refuses_bad_input(args, needle, tmp_path):
    r = collect("trial", *args, "--out", tmp_path / "x.mcap")
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert "error:" in last and needle in last
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x.mcap").exists()


def test_web_preset_turns_the_elbow_instead_of_the_wrist(tmp_path):
    from rig.io.mcap_reader import read_episode
    cfg = tmp_path / "web.toml"
    cfg.write_text('[protocol]\npreset = "web"\n')
    out = tmp_path / "web.mcap"
    for seed in range(2, 10):          # the first seed whose grasp lifts the bottle (the test needs a success)
        r = collect("trial", "--object", "salt", "--placement", "drop", "--seed", seed, "--config", cfg, "--out", out)
        assert r.returncode == 0, r.stderr[-2000:]
        rec = json.loads(r.stdout)
        assert rec["protocol"] == "web" and rec["invalid"] is None
        if rec["success"]:
            break
    assert rec["success"] is True
    ep = read_episode(out)
    logs = [m.decoded().message for m in ep["messages"] if m.topic == "/episode/phase"]
    shake = [t for t in logs if "slip" in t]
    assert shake and "elbow_joint" in shake[0] and "wrist_3_joint" not in shake[0]
