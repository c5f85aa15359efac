"""`collect.py replay FILE.mcap`: re-simulate a recorded episode from its seed and configuration, and compare.

The episode is rebuilt from the file alone: the ``episode`` metadata record (object, attempt, placement, scan
index, seed, success ratio before, grip force, and for a given grasp its pose) and the ``config.toml``
attachment (the resolved configuration). It matches when the labels (``success``, ``stable``, ``invalid``) and
the pool and rank are equal, and the object's final pose agrees within 1 mm and 1 degree.
"""

from __future__ import annotations

import numpy as np

from rig.behaviour import BEHAVIOUR_VERSION
from rig.config import config_from_toml
from rig.episode.context import EpisodeSpec
from rig.episode.runner import EpisodeRunner
from rig.errors import InputError
from rig.frames import T_from_pose_dict, rotation_angle_deg
from rig.io.episode_record import replay_inputs
from rig.io.mcap_reader import read_episode

POSITION_TOL_M = 1e-3
ANGLE_TOL_DEG = 1.0
COMPARED = ("success", "stable", "invalid", "pool", "candidate_rank", "n_candidates")


def replay_file(path) -> tuple[bool, list[str]]:
    """Re-simulate the episode file ``path``: (whether it matches, the lines that say so or list the
    differences)."""
    ep = read_episode(path)
    rec, toml = ep["record"], ep["config_toml"]
    if toml is None:
        raise InputError(f"{path}: no config.toml attachment")
    cfg = config_from_toml(toml, source=f"{path} config.toml", retired="ignore")
    given = replay_inputs(rec, str(path))
    runner = EpisodeRunner(cfg, given["object"], record_streams=False, calibration_seed=given["calibration_seed"])
    spec = EpisodeSpec(attempt=given["attempt"], placement=given["placement"], scan_index=given["scan_index"],
                       seed=given["seed"], success_ratio_before=given["success_ratio_before"],
                       force_n=given["force_n"], grasp_world_T=(None if given["grasp_pose"] is None
                                                                else T_from_pose_dict(given["grasp_pose"])))
    try:
        new = runner.run(spec)
    finally:
        runner.close()
    diffs = []
    for k in COMPARED:
        if rec.get(k) != new.get(k):
            diffs.append(f"{k}: recorded {rec.get(k)!r}, re-simulated {new.get(k)!r}")
    if rec.get("final_object_pose") and new.get("final_object_pose"):
        try:
            A = T_from_pose_dict(rec["final_object_pose"])
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"{path}: the episode record's final_object_pose is not a pose ({e})") from None
        B = T_from_pose_dict(new["final_object_pose"])
        dp = float(np.linalg.norm(A[:3, 3] - B[:3, 3]))
        da = rotation_angle_deg(A[:3, :3].T @ B[:3, :3])
        if dp > POSITION_TOL_M or da > ANGLE_TOL_DEG:
            diffs.append(f"final object pose: {1000 * dp:.2f} mm / {da:.2f} deg apart")
    if diffs:
        made = rec.get("behaviour_version")
        if made != BEHAVIOUR_VERSION:
            diffs.append(f"(the file was made by a rig of behaviour version {made if made is not None else '0 (older)'}"
                         f", this rig is version {BEHAVIOUR_VERSION}: its episodes are not expected to match)")
        return False, [f"mismatch: {rec.get('episode_id')}"] + diffs
    return True, [f"match: {rec.get('episode_id')} success={new['success']} stable={new['stable']}"]
