"""A small articulated scene stepped by MuJoCo and the streams of one episode file of it: the record tests'
shared inputs (tests/test_record.py, tests/test_record_damage.py), and the module fixtures they both import
(``model``, ``sim``, ``streams``, ``episode``)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rig.episode.streams import EpisodeStreams
from rig.frames import world_T_optical_from_camera
from rig.io.mcap_reader import read_episode
from rig.io.mcap_writer import write_episode_mcap
from rig.model.objects import attach_object, box_object

START_NS = 1_700_000_000_123_456_789
TETRA_M = np.array([[0.10, 0.00, 0.00], [0.16, 0.00, 0.00], [0.10, 0.05, 0.00], [0.10, 0.00, 0.07]])
N_SAMPLES, STEPS_PER_SAMPLE = 40, 15          # 30 ms between samples at the 2 ms timestep
N_CANDIDATES = 60


def build_model() -> mujoco.MjModel:
    G = mujoco.mjtGeom
    spec = mujoco.MjSpec()
    spec.option.timestep = 0.002
    spec.worldbody.add_geom(name="table", type=G.mjGEOM_PLANE, size=[0.8, 0.6, 0.05], rgba=[0.7, 0.7, 0.7, 1])
    link1 = spec.worldbody.add_body(name="link1", pos=[0.0, 0.0, 0.4])
    link1.add_joint(name="j1", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 0, 1], damping=0.01)
    link1.add_geom(name="link1_visual", type=G.mjGEOM_CYLINDER, size=[0.04, 0.1, 0], group=2, contype=0,
                   conaffinity=0, rgba=[0.1, 0.2, 0.9, 1])
    link2 = link1.add_body(name="link2", pos=[0.2, 0.0, 0.1], quat=[0.9238795, 0.0, 0.3826834, 0.0])
    link2.add_joint(name="j2", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], damping=0.01)
    link2.add_geom(name="link2_capsule", type=G.mjGEOM_CAPSULE, size=[0.03, 0.08, 0], pos=[0, 0, 0.05],
                   rgba=[0.9, 0.5, 0.1, 1])
    link2.add_camera(name="wrist_camera", pos=[0.0, 0.0, 0.15], quat=[0.7071068, 0.7071068, 0.0, 0.0])
    link3 = link2.add_body(name="link3", pos=[0.0, 0.0, 0.15])
    link3.add_joint(name="j3", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[1, 0, 0], damping=0.01)
    link3.add_geom(name="link3_collision", type=G.mjGEOM_BOX, size=[0.02, 0.03, 0.04], group=3)
    link3.add_geom(name="link3_hidden", type=G.mjGEOM_SPHERE, size=[0.02, 0, 0], group=1, rgba=[1, 1, 1, 0])
    spec.add_mesh(name="tetra", uservert=TETRA_M.ravel().tolist(), userface=[0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3])
    link3.add_geom(name="link3_mesh", type=G.mjGEOM_MESH, meshname="tetra", group=1, contype=0, conaffinity=0,
                   rgba=[0.2, 0.8, 0.2, 1])
    link3.add_body(pos=[0.0, 0.05, 0.0])         # an unnamed body without geometry: frame "body_<id>"
    attach_object(spec, box_object(size_m=(0.05, 0.04, 0.12)), pos=(-0.5, 0.05, 0.1))
    return spec.compile()


def simulate(model: mujoco.MjModel) -> dict:
    """Real MuJoCo stepping: the arm swings under gravity and the object falls onto the table."""
    data = mujoco.MjData(model)
    data.qvel[:3] = [1.5, -2.0, 3.0]
    cam = model.camera("wrist_camera").id
    times, xpos, xquat, world_T_opt = [], [], [], []
    mujoco.mj_forward(model, data)
    for _ in range(N_SAMPLES):
        times.append(float(data.time))
        xpos.append(data.xpos.copy())
        xquat.append(data.xquat.copy())
        world_T_opt.append(world_T_optical_from_camera(data.cam_xpos[cam], data.cam_xmat[cam]))
        cam_xmat = data.cam_xmat[cam].reshape(3, 3).copy()          # MuJoCo's own camera pose, last sample
        for _ in range(STEPS_PER_SAMPLE):
            mujoco.mj_step(model, data)
        mujoco.mj_forward(model, data)
    return dict(times=times, xpos=xpos, xquat=xquat, world_T_opt=world_T_opt, cam_xmat=cam_xmat)


def record() -> dict:
    return {"episode_id": "box/000", "object": "box", "object_id": 0, "attempt": np.int64(3),
            "placement": "drop", "pool": "top", "success": np.bool_(True), "stable": False,
            "candidate_score": np.float64(0.5), "success_ratio_before": 0.25, "invalid": None,
            "grip_force_n": float("nan"),
            "grasp_pose": {"position": [0.1, 0.2, 0.3], "orientation": [0.0, 0.0, 0.0, 1.0]}}


def make_streams(model, sim, rng=None) -> EpisodeStreams:
    rng = np.random.default_rng(7) if rng is None else rng
    cands = np.tile(np.eye(4), (N_CANDIDATES, 1, 1))
    cands[:, :3, :3] = Rotation.random(N_CANDIDATES, random_state=3).as_matrix()
    cands[:, :3, 3] = rng.uniform(-0.1, 0.1, (N_CANDIDATES, 3)) + [-0.5, 0.0, 0.06]
    scores = rng.uniform(0.0, 1.0, N_CANDIDATES)
    return EpisodeStreams(
        start_ns=START_NS, body_names=[model.body(i).name for i in range(model.nbody)],
        tf_times_s=sim["times"], tf_xpos=sim["xpos"], tf_xquat=sim["xquat"],
        phases=[(0.0, "place", "object dropped"), (0.3, "scan", "scan 1"), (0.9, "close", "closing"),
                (1.001, "lift", "1.001 s * 1e9 is 1000999999.9999999: rounded, not truncated")],
        rgb=rng.integers(0, 256, (48, 64, 3), dtype=np.uint8),
        depth_mm=rng.integers(0, 2000, (48, 64)).astype(np.uint16), image_time_s=0.3,
        camera_info=dict(width=64, height=48, fx=61.5, fy=61.5, cx=31.5, cy=23.5),
        cloud_points=rng.normal(0.0, 0.05, (300, 3)), cloud_colors=rng.uniform(0.0, 1.0, (300, 3)),
        cloud_time_s=0.31, candidates_T=cands, candidate_scores=scores, candidates_time_s=0.5,
        selected_T=cands[7], selected_time_s=0.55, record=record(),
        config_toml='[physics]\ntimestep_s = 0.002\n[protocol]\npreset = "paper"\n',
        camera="wrist_camera", record_updates=[(0.0, {"episode_id": "box/000", "success": None}),
                                               (0.9, {"episode_id": "box/000", "success": True})])


# the module fixtures both record test modules import: one model, one simulated episode and its file, per module

@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return build_model()


@pytest.fixture(scope="module")
def sim(model):
    """Real MuJoCo stepping: the arm swings under gravity and the object falls onto the table."""
    return simulate(model)


@pytest.fixture(scope="module")
def streams(model, sim) -> EpisodeStreams:
    return make_streams(model, sim)


@pytest.fixture(scope="module")
def episode(model, streams, tmp_path_factory):
    path = tmp_path_factory.mktemp("ep") / "episodes" / "box" / "000.mcap"
    nbytes = write_episode_mcap(path, model, streams)
    return path, nbytes, read_episode(path)
