"""UR5 motions in the composed rig: IK, holding a pose, straight lines, speed limits, bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rig.errors import InputError
from rig.frames import make_T, rotation_angle_deg
from rig.robot.arm import MAX_JOINT_SPEED_RAD_S, Arm, MotionError


@pytest.fixture(scope="module")
def rig(rig_scene):
    rig_scene.reset()
    return rig_scene, Arm(rig_scene)


def _pose_error(A, B) -> tuple[float, float]:
    """(mm, deg) between two 4x4 poses."""
    return 1e3 * float(np.linalg.norm(A[:3, 3] - B[:3, 3])), rotation_angle_deg(A[:3, :3].T @ B[:3, :3])


def test_fk_matches_the_simulated_sites_and_leaves_the_state_alone(rig):
    scene, arm = rig
    scene.reset()
    qpos0 = scene.data.qpos.copy()
    fk = arm.fk(scene.home_qpos)
    for key, sim in (("tcp", scene.world_T_tcp()), ("flange", scene.world_T_site(scene.flange_site_id)),
                     ("camera", scene.world_T_camera_optical())):
        mm, deg = _pose_error(fk[key], sim)
        assert mm < 1e-6 and deg < 1e-4, key
    arm.fk(np.zeros(6))
    np.testing.assert_array_equal(scene.data.qpos, qpos0)


def test_ik_round_trip_at_random_reachable_poses(rig):
    _, arm = rig
    rng = np.random.default_rng(7)
    for _ in range(25):
        q = np.array([rng.uniform(-math.pi, math.pi), rng.uniform(-2.6, -0.6), rng.uniform(0.4, 2.4),
                      rng.uniform(-math.pi, math.pi), rng.uniform(-math.pi, math.pi),
                      rng.uniform(-math.pi, math.pi)])
        target = arm.fk(q)["tcp"]
        sol = arm.ik(target, q_init=q + rng.normal(0, 0.15, 6))
        assert sol is not None
        mm, deg = _pose_error(arm.fk(sol)["tcp"], target)
        assert mm <= 1.0 and deg <= 1.0
        assert arm.within_limits(sol)
        # started near a solution, it returns that solution (not another IK branch)
        np.testing.assert_allclose(sol, q, atol=0.02)


def test_ik_refuses_unreachable_poses(rig, monkeypatch):
    import mink

    scene, arm = rig
    calls = []
    solve = mink.solve_ik
    monkeypatch.setattr(mink, "solve_ik", lambda *a, **k: calls.append(1) or solve(*a, **k))
    far = make_T(np.eye(3), [-1.5, 0.0, 0.3])            # beyond the 850 mm reach (facts §3)
    assert arm.ik(far, q_init=scene.home_qpos) is None
    # q_init (home) is iterated the full 60 times, the home seed is not run again, and each of the four other
    # seeds is given up once it has stalled (at 10-20 iterations), not after 60
    assert 60 + 4 * 10 <= len(calls) <= 60 + 4 * 20, len(calls)


@pytest.mark.parametrize("position", [[-0.5, 0.0, 0.40], [-0.75, 0.2, 0.10], [-0.3, -0.25, 0.05]])
def test_holds_a_pose_under_gravity_with_a_payload(rig, position):
    """Sag <= 1 mm at the tcp, with the gripper and a 0.5 kg payload hanging on the wrist."""
    scene, arm = rig
    scene.reset()
    R = scene.world_T_tcp()[:3, :3]
    q = arm.ik(make_T(R, position))
    assert q is not None
    arm.move_joints(q, max_speed_rad_s=3.0)
    gb = scene.model.body("gripper_base").id
    scene.data.xfrc_applied[gb, :3] = (0.0, 0.0, -0.5 * 9.81)
    try:
        arm.wait(1.0)
        mm, deg = _pose_error(scene.world_T_tcp(), arm.fk(q)["tcp"])
    finally:
        scene.data.xfrc_applied[gb] = 0.0
    assert mm <= 1.0 and deg <= 0.2


def test_tracks_a_20_cm_line(rig):
    scene, arm = rig
    scene.reset()
    R = scene.world_T_tcp()[:3, :3]
    start = make_T(R, [-0.42, -0.12, 0.30])
    end = make_T(R, [-0.56, 0.02, 0.23])                  # 0.21 m away
    assert np.linalg.norm(end[:3, 3] - start[:3, 3]) >= 0.2
    arm.move_joints(arm.ik(start), max_speed_rad_s=3.0)
    t0 = scene.data.time
    dev = arm.move_linear(end, speed_m_s=0.25)
    assert 0.0 < dev <= 0.002
    mm, deg = _pose_error(scene.world_T_tcp(), end)
    assert mm <= 1.0 and deg <= 1.0
    assert scene.data.time - t0 >= 15 / 8 * 0.21 / 0.25 - 1e-6          # peak speed kept within 0.25 m/s


def test_joint_moves_respect_the_speed_limit(rig):
    scene, arm = rig
    scene.reset()
    speeds = []
    hook = lambda s: speeds.append(np.max(np.abs(s.data.qvel[s.arm_dof_adr])))  # noqa: E731
    scene.step_hooks.append(hook)
    try:
        target = scene.home_qpos + np.array([1.5, 0.3, -0.4, 0.5, 3.0, -2.5])
        arm.move_joints(target, max_speed_rad_s=10.0, max_accel_rad_s2=50.0)
    finally:
        scene.step_hooks.remove(hook)
    assert max(speeds) <= MAX_JOINT_SPEED_RAD_S * 1.03           # 180 deg/s (facts §3)
    assert max(speeds) >= MAX_JOINT_SPEED_RAD_S * 0.9            # ... and the move did use it
    np.testing.assert_allclose(arm.q(), target, atol=2e-3)


def test_rotate_joint(rig):
    scene, arm = rig
    scene.reset()
    q0 = arm.q()
    speeds = []
    w3 = scene.arm_dof_adr[5]
    hook = lambda s: speeds.append(abs(s.data.qvel[w3]))  # noqa: E731
    scene.step_hooks.append(hook)
    try:
        arm.rotate_joint("wrist_3_joint", math.pi / 2, math.radians(90))
    finally:
        scene.step_hooks.remove(hook)
    q1 = arm.q()
    assert q1[5] - q0[5] == pytest.approx(math.pi / 2, abs=2e-3)
    np.testing.assert_allclose(q1[:5], q0[:5], atol=1e-3)
    assert max(speeds) <= math.radians(90) * 1.05


@pytest.mark.parametrize("speed, accel, duration_s", [(3.2, 3.2, 1.40), (1.05, 1.4, 2.25)])
def test_a_trapezoidal_turn_is_timed_as_movej_and_moveit_time_it(rig, speed, accel, duration_s):
    # 90 deg of wrist: triangular at MoveIt's 3.2 rad/s^2 (2 sqrt(theta / a) = 1.40 s, peak 2.24 rad/s), and
    # at movej's defaults 0.75 s up to 1.05 rad/s, cruise, 0.75 s down (theta / v + v / a = 2.25 s)
    scene, arm = rig
    scene.reset()
    q = arm.q_ref()
    q[5] += math.pi / 2
    path = arm.joint_path(q, speed, accel, profile="trapezoid")
    dt = scene.model.opt.timestep
    assert path.duration_s == pytest.approx(duration_s, abs=0.01)
    w = path.qd_rad_s[:, 5]
    acc = np.diff(w) / dt
    assert w.max() <= speed + 1e-9 and np.abs(acc).max() <= accel * 1.001
    assert w.max() == pytest.approx(min(speed, math.sqrt(accel * math.pi / 2)), rel=0.01)
    # constant acceleration from the start (a quintic starts at zero acceleration and has 1.68 s here)
    assert acc[:10].min() == pytest.approx(accel, rel=0.01)
    np.testing.assert_allclose(path.q_rad[-1], q, atol=1e-12)
    quintic = arm.joint_path(q, speed, accel)
    assert quintic.duration_s > duration_s + 0.1 and abs(np.diff(quintic.qd_rad_s[:, 5])[0] / dt) < 0.1 * accel
    with pytest.raises(InputError, match="profile"):
        arm.joint_path(q, speed, accel, profile="cubic")


def test_bad_targets_are_refused(rig):
    scene, arm = rig
    scene.reset()
    q = scene.home_qpos.copy()
    q[2] = 3.5                                              # elbow limit is +-pi
    with pytest.raises(InputError, match="elbow_joint"):
        arm.move_joints(q)
    with pytest.raises(InputError, match="wrist_9"):
        arm.rotate_joint("wrist_9_joint", 0.1, 1.0)
    with pytest.raises(InputError, match="max_speed"):
        arm.move_joints(scene.home_qpos, max_speed_rad_s=0.0)
    R = scene.world_T_tcp()[:3, :3]
    t0 = scene.data.time
    assert arm.plan_linear(make_T(R, [-1.6, 0.0, 0.3])) is None
    with pytest.raises(MotionError):
        arm.move_linear(make_T(R, [-1.6, 0.0, 0.3]))
    assert scene.data.time == t0                             # refused before moving
