"""The episode file's inputs: what an episode recorded (:class:`EpisodeStreams`), gathered from its context.

The episode file (:mod:`rig.io.mcap_writer`) and the live view (:mod:`rig.io.live_episode`) are both made from
these, by one encoder (:class:`rig.io.episode_messages.EpisodeEncoder`), so a viewer sees what the file holds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rig.episode.context import EpisodeContext
from rig.episode.phases.candidates import CandidatesResult
from rig.episode.phases.scan import ScanResult
from rig.episode.phases.select import SelectResult
from rig.episode.record import start_ns_for
from rig.model.scene import CAMERA, FLANGE_SITE, TCP_SITE

__all__ = ["FILE_CAMERA", "FILE_SITES", "EpisodeStreams", "episode_streams"]

#: Frames of an episode file besides the bodies: the camera whose optical frame the images are in, and the
#: sites published as fixed frames (the grasp frame and the UR5 tool flange of the record's poses).
FILE_CAMERA = CAMERA
FILE_SITES = (TCP_SITE, FLANGE_SITE)


@dataclass
class EpisodeStreams:
    """Everything one episode recorded, in sim time (seconds from the episode start).

    Poses are world-frame (``world`` = ``base_link``), metres. Quaternions are MuJoCo order w x y z.
    """

    start_ns: int                      # episode start (ns); a fixed epoch + f(seed) keeps files reproducible
    body_names: list[str]              # model body names, index = body id
    tf_times_s: list[float]            # sim times of the body-pose samples (>= 30 Hz)
    tf_xpos: list[np.ndarray]          # each (nbody, 3) world positions (data.xpos copy)
    tf_xquat: list[np.ndarray]         # each (nbody, 4) world quaternions, MuJoCo w x y z (data.xquat copy)
    phases: list[tuple[float, str, str]]   # (sim time s, phase name, message)
    rgb: np.ndarray | None             # uint8 HxWx3
    depth_mm: np.ndarray | None        # uint16 HxW, millimetres, 0 = no return
    image_time_s: float | None
    camera_info: dict | None           # {width, height, fx, fy, cx, cy}
    cloud_points: np.ndarray | None    # (N, 3) world frame, metres
    cloud_colors: np.ndarray | None    # (N, 3) uint8 0..255 or float 0..1
    cloud_time_s: float | None
    candidates_T: np.ndarray | None    # (N, 4, 4) world_T_grasp of every candidate
    candidate_scores: np.ndarray | None  # (N,) estimated probability of success in [0, 1]
    candidates_time_s: float | None
    selected_T: np.ndarray | None      # 4x4 world_T_grasp of the executed grasp
    selected_time_s: float | None
    record: dict                       # the final episode record (JSON-able)
    config_toml: str                   # the resolved configuration
    camera: str | None = None          # the MuJoCo camera whose optical frame the images are in (/tf_static)
    sites: tuple[str, ...] = ()        # named sites published as fixed frames (the grasp frame, the flange)
    record_updates: list[tuple[float, dict]] = field(default_factory=list)   # (sim time s, the record so far)
    result_time_s: float | None = None  # time of the final record (default: the latest time of any stream)
    # (N,) flat pixel index v * width + u of each cloud point in the depth image (width from camera_info):
    # /scan/points keeps those on every CLOUD_STEP-th row and column; None publishes every point given
    cloud_pixels: np.ndarray | None = None


def _published_cloud(scan: ScanResult | None) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """The published cloud's points, colours (None without colour) and pixel indices, all None before the scan:
    the scan in the world frame, cropped to the workspace box (the cloud pipeline's first step); the whole field
    of view stays in the depth image and its calibration. The scan's preprocessing has cropped these very points
    already."""
    if scan is None:
        return None, None, None
    cloud, keep = scan.cloud, scan.processed.cropped
    colors = None if cloud.colors is None else np.take(cloud.colors, keep, axis=0)
    return np.take(cloud.points, keep, axis=0), colors, cloud.pixel_index[keep]     # take: = points[keep], faster


def episode_streams(ctx: EpisodeContext) -> EpisodeStreams:
    """What the episode has recorded so far, as :class:`EpisodeStreams` (the inputs of the episode file and of
    the live stream). The record leaves out the measured wall time, so the same seed
    gives byte-identical files."""
    rig, s = ctx.rig, ctx.recorder
    scan = ctx.find(ScanResult)
    cands = ctx.find(CandidatesResult)
    sel = ctx.find(SelectResult)
    cap = None if scan is None else scan.capture
    t_scan = None if scan is None else scan.time_s
    sampled = None if cands is None else cands.candidates
    intr = rig.intr
    cloud_points, cloud_colors, cloud_pixels = _published_cloud(scan)
    return EpisodeStreams(
        start_ns=start_ns_for(rig.object_id, ctx.spec.attempt), body_names=rig.body_names,
        tf_times_s=s.tf_times_s, tf_xpos=s.tf_xpos, tf_xquat=s.tf_xquat, phases=s.phases,
        rgb=None if cap is None else cap.rgb, depth_mm=None if cap is None else cap.depth_mm,
        image_time_s=t_scan, camera_info=None if cap is None else {
            "width": intr.width, "height": intr.height, "fx": intr.fx, "fy": intr.fy, "cx": intr.cx,
            "cy": intr.cy},
        cloud_points=cloud_points, cloud_colors=cloud_colors,
        cloud_pixels=cloud_pixels,   # /scan/points: a decimated view
        cloud_time_s=t_scan,
        candidates_T=None if sampled is None else sampled.world_T_grasp,
        candidate_scores=None if sampled is None else sampled.scores,
        candidates_time_s=t_scan if sampled is not None else None,
        selected_T=None if sel is None else sel.world_T_grasp,
        selected_time_s=None if sel is None else s.phase_time_s("select"),
        record=ctx.record.to_json(wall_time=False), config_toml=ctx.config.to_toml(),
        camera=FILE_CAMERA, sites=FILE_SITES, record_updates=s.record_updates)
