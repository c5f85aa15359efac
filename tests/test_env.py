"""The dm_env grasp-evaluation environment: specs hold, a sensible predictor scores, a bad one does not."""

import dm_env
import numpy as np
import pytest

from rig.env import GraspEnv

DOWN_XYZW = [0.0, 0.7071067811865476, 0.0, 0.7071067811865476]   # approach (x) along world -z


@pytest.fixture(scope="module")
def env():
    e = GraspEnv("diced_tomatoes_can", seed=3)
    yield e
    e.close()


def top_down_from_cloud(obs, offset=(0.0, 0.0, 0.0)):
    """A simple predictor: close across the middle of the observed object, 3 cm below its top."""
    pts = obs["points"][: int(obs["n_points"])]
    c = np.array([*np.median(pts[:, :2], axis=0), pts[:, 2].max() - 0.03]) + np.asarray(offset)
    return np.array([*c, *DOWN_XYZW])


def test_observation_matches_its_spec(env):
    ts = env.reset()
    assert ts.step_type == dm_env.StepType.FIRST
    for name, spec in env.observation_spec().items():
        spec.validate(ts.observation[name])
    assert int(ts.observation["n_points"]) > 100
    q = ts.observation["camera_pose"][3:]
    assert abs(np.linalg.norm(q) - 1.0) < 1e-9
    env.action_spec().validate(top_down_from_cloud(ts.observation))


def test_a_sensible_grasp_scores_and_one_beside_the_object_does_not(env):
    good, bad = [], []
    for _ in range(2):
        ts = env.reset()
        ts = env.step(top_down_from_cloud(ts.observation))
        assert ts.step_type == dm_env.StepType.LAST
        good.append(ts.reward)
        assert env.last_record["pool"] == "given"
        ts = env.reset()
        ts = env.step(top_down_from_cloud(ts.observation, offset=(0.0, 0.12, 0.0)))
        bad.append(ts.reward)
    assert max(good) > 0.0
    assert bad == [0.0, 0.0]


def test_same_seed_same_scan():
    a, b = GraspEnv("salt", seed=9), GraspEnv("salt", seed=9)
    try:
        oa, ob = a.reset().observation, b.reset().observation
        np.testing.assert_array_equal(oa["points"], ob["points"])
        np.testing.assert_array_equal(oa["depth_mm"], ob["depth_mm"])
    finally:
        a.close()
        b.close()


def test_a_step_goes_on_from_the_scan_and_is_the_episode_a_run_with_that_grasp_gives():
    from rig.episode.runner import EpisodeRunner
    from rig.errors import InputError
    from rig.frames import T_from_pos_quat_xyzw
    env = GraspEnv("salt", seed=4)
    runner = EpisodeRunner(env.config, "salt", record_streams=False, calibration_seed=4)
    try:
        for _ in range(2):
            ts = env.reset()
            observed = env.runner.last_context
            scanned = observed.results["scan"]
            action = top_down_from_cloud(ts.observation)
            env.step(action)
            # the step went on from the scan: the same context, its scan not taken again
            assert env.runner.last_context is observed and observed.results["scan"] is scanned
            assert set(observed.results) >= {"place", "scan", "candidates", "approach"}
            again = runner.run(attempt=env._attempt, success_ratio_before=0.0, placement=observed.spec.placement,
                               scan_index=observed.spec.scan_index, seed=observed.spec.seed,
                               grasp_world_T=T_from_pos_quat_xyzw(action[:3], action[3:]))
            got = {k: v for k, v in env.last_record.items() if k != "wall_time_s"}
            assert got == {k: v for k, v in again.items() if k != "wall_time_s"}
        # a context that is not the runner's last observed scan is refused
        with pytest.raises(InputError, match="continue_with_grasp"):
            env.runner.continue_with_grasp(observed, T_from_pos_quat_xyzw(action[:3], action[3:]))
    finally:
        env.close()
        runner.close()


def test_a_malformed_action_is_refused(env):
    from rig.errors import InputError
    env.reset()
    with pytest.raises(InputError, match="grasp action"):
        env.step([0.0, 0.0, 0.1, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(InputError, match="grasp action"):
        env.step([np.nan, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0])


def test_physics_is_dm_controls_view_of_the_live_simulation(env):
    from dm_control.mujoco import Physics
    env.reset()
    physics, scene = env.physics, env.runner.scene
    assert isinstance(physics, Physics) and env.physics is physics
    assert physics.data.ptr is scene.data and physics.model.ptr is scene.model        # shared, not copied
    np.testing.assert_array_equal(physics.named.data.xpos["object"], scene.data.xpos[scene.object_body_id])
    t = scene.data.time
    physics.step()
    assert scene.data.time == pytest.approx(t + scene.model.opt.timestep)
    # dm_control's offscreen rendering of the rig's camera (headless: EGL)
    rgb = physics.render(height=48, width=64, camera_id="wrist_camera")
    assert rgb.shape == (48, 64, 3) and rgb.std() > 1.0


def test_viewer_environment_plays_the_executed_grasp_back(env):
    from rig.view import ViewerEnvironment
    ts = env.reset()
    view = ViewerEnvironment(env, policy=lambda ts: top_down_from_cloud(ts.observation))
    assert view.action_spec().shape == (0,) and view.physics is env.physics
    first = view.reset()
    assert first.first() and int(first.observation["n_points"]) > 100
    t_scan = env.physics.data.time
    times, steps = [], 0
    while True:
        ts = view.step(np.zeros(0))
        times.append(env.physics.data.time)
        steps += 1
        if ts.last():
            break
        assert ts.reward == 0.0
    assert steps > 500                                          # seconds of motion, frame by frame
    assert times[0] >= t_scan and np.all(np.diff(times) > 0)    # the viewer's clock only goes forward
    assert np.diff(times).max() <= 0.0101                       # frames at most a step hook apart
    record = view.last_record
    assert ts.reward == (1.0 if record["stable"] else 0.5 if record["success"] else 0.0)
    # the last frame is the executed episode's end: the object where the record leaves it
    obj = env.physics.named.data.xpos["object"]
    np.testing.assert_allclose(obj, record["final_object_pose"]["position"], atol=1e-9)
    assert view.step(np.zeros(0)).first()                        # after the end, the next attempt


def test_sampler_policy_picks_a_reachable_candidate(env):
    from rig.env import sampler_policy
    ts = env.reset()
    a = sampler_policy(env)(ts)
    env.action_spec().validate(a)
    assert abs(np.linalg.norm(a[3:]) - 1.0) < 1e-9
    pts = ts.observation["points"][: int(ts.observation["n_points"])]
    assert np.linalg.norm(a[:2] - np.median(pts[:, :2], axis=0)) < 0.15      # on the object
    np.testing.assert_array_equal(sampler_policy(env)(ts), a)                   # deterministic
