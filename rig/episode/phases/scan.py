"""Phase ``scan``: the arm moves to scan pose ``scan_index`` (one of four, cycled; facts §1), one RGB-D
capture of the wrist camera, the world-frame cloud and the paper's preprocessing (facts §2).

The camera renders from its true pose; the cloud is back-projected from where the robot *believes* its camera
is (nominal kinematics at the measured joint angles, the hand-eye calibration with its error:
:meth:`rig.episode.context.Rig.believed_world_T_optical`), with the D435's stereo errors on the depth
(:class:`rig.sensing.depth_noise.StereoErrors`). Everything downstream (candidates, planning) sees only that."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from rig.episode.context import EpisodeContext, EpisodeInvalid
from rig.episode.phase import PhaseResult, Unfinished
from rig.episode.record import Draws, RecordFields
from rig.errors import AttemptError
from rig.frames import pose_dict
from rig.robot.moves import move_via
from rig.sensing.camera import Capture
from rig.sensing.cloud import ProcessedCloud, preprocess
from rig.sensing.depth_noise import StereoErrors
from rig.sensing.pinhole import Cloud, backproject

NAME = "scan"


@dataclass(frozen=True)
class ScanResult(PhaseResult):
    capture: Capture                 # RGB, depth, the camera's true pose
    world_T_optical: np.ndarray      # the believed camera pose the cloud was computed with
    cloud: Cloud                     # the whole back-projected frame, (believed) world coordinates
    processed: ProcessedCloud        # the paper's preprocessing: object points with normals
    time_s: float                    # sim time of the capture
    capture_wall_s: float            # wall time of capture + back-projection + preprocessing
    message: str
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return RecordFields(camera_pose=pose_dict(self.world_T_optical))

    def draws(self) -> Draws:
        return camera_error_draws(self.capture.world_T_optical, self.world_T_optical)


def camera_error_draws(true_world_T_optical: np.ndarray, believed_world_T_optical: np.ndarray) -> Draws:
    """The camera's true pose at the scan and the believed pose's error from it (mm, deg)."""
    err = np.linalg.inv(true_world_T_optical) @ believed_world_T_optical
    cos = np.clip((np.trace(err[:3, :3]) - 1) / 2, -1, 1)
    return Draws(camera_pose_true=pose_dict(true_world_T_optical),
                 camera_error_mm=round(1000 * float(np.linalg.norm(err[:3, 3])), 3),
                 camera_error_deg=round(float(np.degrees(np.arccos(cos))), 4))


def run(ctx: EpisodeContext) -> ScanResult:
    rig, spec = ctx.rig, ctx.spec
    sc = rig.scene
    pose = rig.scan_poses[spec.scan_index]
    via = rig.planner.route(rig.arm.q(), pose.q)
    if via is None:
        raise EpisodeInvalid(f"the path to scan pose {spec.scan_index} is blocked by the object")
    move_via(rig.arm, rig.free_space, via + [pose.q], ctx.config.physics.kinematic_free_moves)
    t0 = time.perf_counter()
    e = ctx.config.errors
    stereo = StereoErrors(disparity_bias_px=rig.calibration.disparity_bias_px, correlated_px=e.disparity_correlated_px,
                          correlation_px=e.disparity_correlation_px, edge_flying=e.edge_flying)
    cap = rig.camera.capture(sc.data, ctx.rngs["camera"], stereo=stereo)
    believed = rig.believed_world_T_optical(rig.arm.q())
    cloud = backproject(cap.depth_m, cap.intrinsics, believed, cap.rgb)
    try:
        proc = preprocess(cloud.points, cloud.colors, ctx.config.cloud, ctx.rngs["cloud"])
    except AttemptError as e:       # a degenerate cloud: the capture is kept in the record
        seen = Unfinished(fields=RecordFields(camera_pose=pose_dict(believed)),
                          drawn=camera_error_draws(cap.world_T_optical, believed))
        raise EpisodeInvalid(f"scan: {e}", partial=seen) from None
    rig.planner.perceive(proc.points)            # from now on the planner knows the object as it was seen
    t_s = float(sc.data.time)
    return ScanResult(capture=cap, world_T_optical=believed, cloud=cloud, processed=proc, time_s=t_s,
                      capture_wall_s=time.perf_counter() - t0,
                      message=f"scan pose {spec.scan_index}: {len(cloud.points)} points, {len(proc.points)} "
                              f"after preprocessing")
