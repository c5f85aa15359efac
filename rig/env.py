"""A ``dm_env`` grasp-evaluation environment: the rig as a one-step task for any grasp predictor.

Each episode is one attempt of the protocol with the predictor in place of the candidate sampler:

- ``reset()`` places the object (upright or dropped, by the campaign's placement schedule), moves to the
  attempt's scan pose and returns the scan: the RGB and depth images, the preprocessed object cloud with its
  normals (1024 points, ``base_link``), and the camera pose.
- ``step(action)`` executes the grasp ``action`` = ``[x, y, z, qx, qy, qz, qw]`` (``base_link``, metres,
  quaternion x y z w, the episode files' grasp frame: +x approach, z closing) exactly as ``collect.py trial
  --grasp`` does, and ends the episode. Reward: 1.0 when the grasp succeeded and survived the stability test,
  0.5 when it succeeded but was not stable, 0.0 otherwise (also when the grasp is infeasible or the episode
  invalid). The full episode record is ``env.last_record``.

The scan returned by ``reset`` is the one the executed episode sees: ``step`` goes on from the simulation as
the scan left it (``EpisodeRunner.continue_with_grasp``), which is the episode a run of the same seed with that
grasp gives (attempt ``k`` of object ``o`` with campaign seed ``s`` uses ``rig.protocol.episode_seed(s, o, k)``);
if another episode has run on ``env.runner`` in between, it simulates the placement and the scan again from
the seed.

``env.physics`` is the rig's live simulation as a ``dm_control.mujoco.Physics`` (the same ``MjModel`` and
``MjData``, not a copy), so dm_control's tooling works on it: named indexing (``physics.named.data.xpos``),
rendering (``physics.render``) and the interactive viewer (``collect.py view``, :mod:`rig.view`).
:func:`sampler_policy` is the rig's own predictor (its GPD-style sampler's best reachable candidate), a
baseline for any other.
"""

from __future__ import annotations

import dm_env
import numpy as np
from dm_env import specs

from rig.campaign import protocol
from rig.config import Config
from rig.episode.context import EpisodeContext
from rig.episode.runner import EpisodeInvalid, EpisodeRunner
from rig.errors import InputError
from rig.frames import T_from_pos_quat_xyzw, mat_to_quat_wxyz, wxyz_to_xyzw
from rig.grasping.candidates import CandidateError, generate_candidates

N_POINTS = 1024


def _pose7(T: np.ndarray) -> np.ndarray:
    return np.concatenate([T[:3, 3], wxyz_to_xyzw(mat_to_quat_wxyz(T[:3, :3]))])


class GraspEnv(dm_env.Environment):
    """One grasp per episode on one object; see the module docstring."""

    def __init__(self, object_name: str, config: Config | None = None, seed: int = 0):
        self.config = (config or Config()).validate()
        self.seed = int(seed)
        # the environment's seed is its campaign seed: the same rig (calibration errors) for all its episodes
        self.runner = EpisodeRunner(self.config, object_name, record_streams=False, calibration_seed=self.seed)
        p = self.config.protocol
        self._schedule = protocol.placement_schedule(p.attempts, p.upright)
        self._attempt = -1
        self._current: dict | None = None
        self._observed: EpisodeContext | None = None     # the scan's episode that step() continues
        self.last_record: dict | None = None
        self._physics = None

    @property
    def physics(self):
        """The rig's simulation as a ``dm_control.mujoco.Physics`` wrapping its live ``MjData`` (created on first
        use: headless use never imports dm_control)."""
        if self._physics is None:
            from dm_control.mujoco import Physics, wrapper  # late: optional and heavy (see the docstring)
            self._physics = Physics(wrapper.MjData(self.runner.scene.data))
        return self._physics

    # ------------------------------------------------------------------------------------------- specs
    def observation_spec(self):
        c = self.config.camera
        return {
            "rgb": specs.Array((c.height_px, c.width_px, 3), np.uint8, "rgb"),
            "depth_mm": specs.Array((c.height_px, c.width_px), np.uint16, "depth_mm"),
            "points": specs.Array((N_POINTS, 3), np.float32, "points"),
            "normals": specs.Array((N_POINTS, 3), np.float32, "normals"),
            "n_points": specs.Array((), np.int32, "n_points"),
            "camera_pose": specs.Array((7,), np.float64, "camera_pose"),
        }

    def action_spec(self):
        return specs.BoundedArray((7,), np.float64, minimum=[-1.5, -1.5, -0.1, -1.0, -1.0, -1.0, -1.0],
                                  maximum=[1.5, 1.5, 1.5, 1.0, 1.0, 1.0, 1.0], name="grasp_pose")

    def reward_spec(self):
        return specs.BoundedArray((), np.float64, minimum=0.0, maximum=1.0, name="reward")

    # ------------------------------------------------------------------------------------------- episode
    def _episode_args(self) -> dict:
        a = self._attempt
        p = self.config.protocol
        return {"placement": self._schedule[a % len(self._schedule)],
                "scan_index": protocol.scan_index(a, p.scan_poses),
                "seed": protocol.episode_seed(self.seed, self.runner.object_id, a)}

    def reset(self) -> dm_env.TimeStep:
        """The next attempt's scan (re-placing until the scan is usable)."""
        for _ in range(100):
            self._attempt += 1
            args = self._episode_args()
            try:
                obs = self.runner.observe(attempt=self._attempt, **args)
            except EpisodeInvalid:
                continue
            if len(obs["processed"].points) == 0:
                continue
            self._current = args
            self._observed = self.runner.last_context   # the scan's episode, continued by step()
            return dm_env.restart(self._observation(obs))
        raise RuntimeError("100 attempts in a row gave no usable scan")

    def step(self, action) -> dm_env.TimeStep:
        if self._current is None:
            return self.reset()
        a = np.asarray(action, dtype=float).reshape(7)
        n = float(np.linalg.norm(a[3:]))
        if not np.all(np.isfinite(a)) or not 0.9 <= n <= 1.1:
            raise InputError(f"grasp action {a.tolist()}: expected finite x y z qx qy qz qw with a unit quaternion")
        T = T_from_pos_quat_xyzw(a[:3], a[3:] / n)
        if self._observed is not None and self.runner.last_context is self._observed:
            # on from the scan as it stands: the same episode as a run with this grasp, place and scan not again
            rec = self.runner.continue_with_grasp(self._observed, T)
        else:                  # another episode ran on the runner since (a direct use of env.runner)
            rec = self.runner.run(attempt=self._attempt, success_ratio_before=0.0, grasp_world_T=T, **self._current)
        self._observed = None
        self.last_record = rec
        self._current = None
        reward = 1.0 if rec["stable"] else 0.5 if rec["success"] else 0.0
        obs = {k: np.zeros(s.shape, s.dtype) for k, s in self.observation_spec().items()}
        return dm_env.termination(reward=reward, observation=obs)

    def _observation(self, obs: dict) -> dict:
        cap, proc = obs["capture"], obs["processed"]
        n = min(N_POINTS, len(proc.points))
        pts = np.zeros((N_POINTS, 3), np.float32)
        nrm = np.zeros((N_POINTS, 3), np.float32)
        pts[:n] = proc.points[:n]
        nrm[:n] = proc.normals[:n]
        return {"rgb": cap.rgb, "depth_mm": cap.depth_mm, "points": pts, "normals": nrm,
                "n_points": np.int32(n), "camera_pose": _pose7(obs["world_T_optical"])}

    def close(self) -> None:
        if self._physics is not None:
            self._physics.free()          # its rendering contexts, if dm_control made any
            self._physics = None
        self.runner.close()


def sampler_policy(env: GraspEnv, tries: int = 20):
    """The rig's own predictor as a policy (``TimeStep`` -> grasp action): the protocol's GPD-style sampler run
    on the observed cloud, and its best-scored candidate that the planner can reach from the scan pose (the
    best of all when none of the first ``tries`` can). Deterministic given the environment's seed."""
    def policy(time_step: dm_env.TimeStep) -> np.ndarray:
        obs = time_step.observation
        n = int(obs["n_points"])
        rng = np.random.default_rng([env.seed, env._attempt])
        try:
            cands = generate_candidates(obs["points"][:n], obs["normals"][:n], env.config.candidates, rng,
                                        camera_position=obs["camera_pose"][:3], table_z_m=0.0)
        except CandidateError:
            cands = None
        if cands is None or cands.n_found == 0:           # none: straight down on the cloud's top centre
            pts = obs["points"][:n]
            c = [*np.median(pts[:, :2], axis=0), pts[:, 2].max() - 0.03] if n else [-0.5, 0.0, 0.05]
            return np.array([*c, 0.0, np.sqrt(0.5), 0.0, np.sqrt(0.5)])
        Ts = cands.world_T_grasp
        scan = env._current["scan_index"] if env._current is not None else 0
        q_scan = env.runner.rig.scan_poses[scan].q
        best = next((T for T in Ts[:tries] if env.runner.plan_grasp(T, q_scan) is not None), Ts[0])
        return _pose7(best)

    return policy
