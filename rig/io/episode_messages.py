"""The messages of an episode, topic by topic: one encoder for the episode file (:mod:`rig.io.mcap_writer`)
and the live stream (:mod:`rig.io.live`), so that a viewer connected live sees the messages the file gets.

What the episode recorded is an :class:`EpisodeStreams`; :class:`EpisodeEncoder` turns it into messages
``(topic, log_time_ns, payload)``. The live stream calls the same methods as the episode runs (the opening
messages at the start, each ``/tf`` sample as it is taken, each group of :data:`GROUPS` once its inputs
exist, each phase line and record as it is made); the file calls :meth:`EpisodeEncoder.messages` at the end.

Clock: ``log_time`` = the message's ``timestamp`` = ``start_ns + round(sim_time_s * 1e9)``. Nothing comes from
the wall clock, so identical inputs give byte-identical payloads.

Topics (names and schemas in :mod:`rig.io.topics`):

- ``/tf_static`` (once, at the start: every fixed frame), ``/tf`` (every moving body, per pose sample):
  :mod:`rig.io.transforms`;
- ``/scene``: the model's geometry, frame-locked to the bodies (:mod:`rig.io.scene_geometry`), at the start;
- ``/camera/color/image``, ``/camera/depth/image`` and their ``camera_info`` at the scan, in the optical frame;
- ``/scan/points``: the scan's cloud in ``world`` for the 3D view: the workspace crop of the robot's cloud on every
  :data:`CLOUD_STEP`-th row and column of the depth image (a quarter of its points; with pixel indices,
  :attr:`EpisodeStreams.cloud_pixels`), coordinates rounded to :data:`CLOUD_GRID_M` (0.49 mm, exact in float32).
  The full cloud is the depth image back-projected with its calibration from the record's ``camera_pose``
  (:func:`rig.io.mcap_reader.scan_cloud`, what ``export`` writes);
- ``/grasp/candidates``: one entity per candidate, best first, coloured by score **normalised to the
  episode's score range** (red = the episode's lowest score, green = its best; the range is in each entity's
  metadata ``colour``), the score and rank in the metadata and the best five labelled ``#rank score``; the poses
  float32-precise (:func:`rig.io.transforms.float32_precise`; the record keeps the executed grasp's in full).
  The five labels stand in a column beside the object (:func:`label_positions`), one above the other and best
  at the top, each joined to its marker's stem by a leader line: the best candidates often share one approach,
  so labels drawn along it hid one another, and the gripper hid them when it grasped from there. A label
  belongs to its candidate's entity, so selecting it shows that candidate's metadata;
- ``/grasp/selected``: the executed grasp in ``world``;
- ``/episode/phase``: one ``foxglove.Log`` line per protocol phase;
- ``/episode/result`` (JSON): the record as it stands at the start and after each phase
  (:attr:`EpisodeStreams.record_updates`: labels null until their phase has run), then the final record, the
  file's last message. After a seek, Foxglove's Raw Messages panel shows the record as it was at that time.

Quaternions: MuJoCo order w x y z inside, Foxglove order x y z w in the messages, every one written explicitly
(never the all-zero default). Rotation matrices are converted with :func:`rig.frames.mat_to_quat_wxyz_mujoco`.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
from foxglove.messages import (
    CameraCalibration,
    Color,
    CompressedImage,
    KeyValuePair,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    PackedElementField,
    PackedElementFieldNumericType,
    Point3,
    PointCloud,
    PoseInFrame,
    RawImage,
    SceneEntity,
    SceneUpdate,
    TextPrimitive,
)

from rig.config import CandidateConfig
from rig.episode.streams import EpisodeStreams
from rig.frames import mat_to_quat_wxyz_mujoco
from rig.io.episode_record import jsonable
from rig.io.messages import IDENTITY_POSE_ARGS, pose, stamp
from rig.io.scene_geometry import frame_names, scene_geometry
from rig.io.topics import (
    OPTICAL_FRAME,
    ROOT_FRAME,
    TOPIC_CANDIDATES,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_PHASE,
    TOPIC_POINTS,
    TOPIC_RESULT,
    TOPIC_SCENE,
    TOPIC_SELECTED,
    TOPIC_TF,
    TOPIC_TF_STATIC,
)
from rig.io.transforms import FrameTree, float32_precise
from rig.robot.gripper import GripperGeometry
from rig.sensing.pinhole import Intrinsics

#: One message: (topic, log time ns, serialized payload).
Item = tuple[str, int, bytes]

#: The topics written once per episode, by group, each as soon as its inputs exist (the scan for the first
#: two, the candidates, the selection): the live stream sends a group when it is complete.
GROUPS = ("images", "cloud", "candidates", "selected")

_STEM_M = 0.04                      # the marker's stem, pointing back against the approach
#: ``/scan/points`` keeps the points of every CLOUD_STEP-th row and column of the depth image (the viewer's cloud;
#: the whole cloud is one back-projection of the depth image away).
CLOUD_STEP = 2
#: ``/scan/points`` coordinates are rounded to this grid (metres; a power of two, so float32 holds the rounded
#: values exactly and the low mantissa bits compress away). Half a millimetre: below the depth image's own
#: millimetre steps and the D435's noise, invisible in the 3D view.
CLOUD_GRID_M = 2.0 ** -11
_N_LABELLED_CANDIDATES = 5          # the best few candidates get a text label with their score
#: The best five's labels stand in a column this far out from their grasp points' centre, horizontally and away
#: from the arm's base (``world``'s origin): out of the cluster of markers and the cloud around the object, and
#: out of the gripper's way when it grasps one of them.
LABEL_OUT_M = 0.15
#: Height between two labels of the column (a label is :data:`LABEL_HEIGHT_M` high): the lowest, the fifth, at
#: the highest of the five grasp points, the best at the top.
LABEL_STEP_M = 0.045
#: Label text height, metres: 18 px in the layout's view of the table, larger as one zooms in. Not a fixed pixel
#: size (``scale_invariant``): Lichtblick 1.28 cannot pick such labels (its three-text shader adds their pixel
#: offset after the projection, which the picker's one-pixel view offset does not scale), so clicking one
#: would select what lies behind it instead of its candidate.
LABEL_HEIGHT_M = 0.03


def label_positions(grasp_points) -> np.ndarray:
    """Where the labels of candidates of these grasp points (best first, (n, 3), ``world``) stand: a column
    :data:`LABEL_OUT_M` out from the points' centre, away from the arm's base, the first at the top and each
    :data:`LABEL_STEP_M` below the one before, the last at the height of the highest point."""
    p = np.asarray(grasp_points, dtype=float).reshape(-1, 3)
    if not len(p):
        return p.copy()
    centre = p.mean(axis=0)
    out = np.array([centre[0], centre[1], 0.0])
    norm = float(np.hypot(out[0], out[1]))
    out = out / norm if norm > 1e-9 else np.array([-1.0, 0.0, 0.0])
    at = np.empty_like(p)
    at[:, :2] = centre[:2] + LABEL_OUT_M * out[:2]
    at[:, 2] = p[:, 2].max() + LABEL_STEP_M * np.arange(len(p) - 1, -1, -1)
    return at


def log_time_ns(start_ns: int, t_s: float) -> int:
    """``start_ns + round(t_s * 1e9)``; ValueError unless ``t_s`` is a finite time >= 0."""
    t = float(t_s)
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"sim time {t_s!r} s is not a finite time >= 0")
    return int(start_ns) + int(round(t * 1e9))


def candidate_marker_m(model: mujoco.MjModel) -> np.ndarray:
    """The schematic gripper drawn at each candidate, as line-list points (2k, 3) in the grasp frame (facts §2:
    +x approach, z closing direction): the two fingers of the planner's hand (tips ``tcp_behind_tips_m`` ahead
    of the origin, ``hand_depth_m`` long: the candidate settings' defaults) at +-half the gripper's stroke (read
    from the model), the palm bar joining them, and a stem pointing back."""
    hand = CandidateConfig()
    tip, base = hand.tcp_behind_tips_m, hand.tcp_behind_tips_m - hand.hand_depth_m
    try:
        half = GripperGeometry.from_model(model).stroke_m / 2.0
    except KeyError:                 # a model without the gripper: the 2F-85 of 2f85.xml
        half = GripperGeometry.nominal().stroke_m / 2.0
    return np.array([
        [[base, 0, -half], [tip, 0, -half]],
        [[base, 0, half], [tip, 0, half]],
        [[base, 0, -half], [base, 0, half]],
        [[base, 0, 0], [base - _STEM_M, 0, 0]],
    ]).reshape(-1, 3).round(6)      # micrometres: a drawing, not a measurement


def score_range(scores: np.ndarray) -> tuple[float, float]:
    """(lowest, highest) finite score, (0, 0) when there is none."""
    finite = np.asarray(scores, dtype=float)
    finite = finite[np.isfinite(finite)]
    return (float(finite.min()), float(finite.max())) if len(finite) else (0.0, 0.0)


def score_color(score: float, lo: float, hi: float) -> Color:
    """Red (the episode's lowest score ``lo``) -> yellow -> green (its best ``hi``); all green when every
    score is the same, red for a non-finite score."""
    if not math.isfinite(score):
        s = 0.0
    elif hi > lo:
        s = min(1.0, max(0.0, (float(score) - lo) / (hi - lo)))
    else:
        s = 1.0
    return Color(r=min(1.0, 2.0 * (1.0 - s)), g=min(1.0, 2.0 * s), b=0.0, a=1.0)


def _pose_from_T(T: np.ndarray):
    """A Foxglove pose from one finite 4x4 transform (quaternion by ``mju_mat2Quat``)."""
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"expected a finite 4x4 transform, got shape {T.shape}")
    return pose(T[:3, 3], mat_to_quat_wxyz_mujoco(T[:3, :3]))


def _quats_wxyz_from_Ts(Ts: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Positions (N, 3) and unit quaternions (N, 4, w x y z, w >= 0, by ``mju_mat2Quat``) of N finite 4x4
    transforms."""
    Ts = np.asarray(Ts, dtype=float).reshape(-1, 4, 4)
    if not np.all(np.isfinite(Ts)):
        raise ValueError(f"{what}: non-finite transform")
    return Ts[:, :3, 3].copy(), mat_to_quat_wxyz_mujoco(Ts[:, :3, :3])


def _camera_calibration(t_ns: int, info: dict) -> bytes:
    try:
        intr = Intrinsics(int(info["width"]), int(info["height"]),
                          *(float(info[k]) for k in ("fx", "fy", "cx", "cy")))
    except (KeyError, TypeError, ValueError) as e:
        raise ValueError(f"camera_info needs width, height, fx, fy, cx, cy: {e}") from None
    return CameraCalibration(timestamp=stamp(t_ns), frame_id=OPTICAL_FRAME, width=intr.width, height=intr.height,
                             **intr.calibration_fields()).encode()


_F32 = PackedElementFieldNumericType.Float32
_U8 = PackedElementFieldNumericType.Uint8


class EpisodeEncoder:
    """The messages of episodes recorded on one model (its frame tree and ``/scene`` built once)."""

    def __init__(self, model: mujoco.MjModel, camera: str | None = None, sites: tuple[str, ...] = (),
                 color_format: str = "raw"):
        if color_format not in ("raw", "png"):
            raise ValueError(f"color_format {color_format!r}: expected 'raw' or 'png'")
        self.model = model
        self.color_format = color_format
        self.names = frame_names(model)
        self.tree = FrameTree.from_model(model, camera, tuple(sites))
        self._marker: list[Point3] | None = None
        self._stem_m = 0.0

    # ----------------------------------------------------------------------------------------- checks
    def check(self, s: EpisodeStreams) -> None:
        """ValueError when the streams were not recorded from this model (body names, camera, sites)."""
        if len(s.body_names) != self.model.nbody:
            raise ValueError(f"body_names has {len(s.body_names)} names, the model {self.model.nbody} bodies")
        given = [n or f"body_{i}" for i, n in enumerate(s.body_names)]
        if given != self.names:
            bad = next(i for i, (a, b) in enumerate(zip(given, self.names)) if a != b)
            raise ValueError(f"body_names[{bad}] = {given[bad]!r} but the model's body {bad} is {self.names[bad]!r}")
        n = len(s.tf_times_s)
        if len(s.tf_xpos) != n or len(s.tf_xquat) != n:
            raise ValueError(f"tf: {n} times but {len(s.tf_xpos)} xpos and {len(s.tf_xquat)} xquat samples")

    # ----------------------------------------------------------------------------------------- topics
    def opening(self, start_ns: int) -> list[Item]:
        """``/tf_static`` (every fixed frame) and ``/scene`` (the geometry), at the episode start."""
        out = []
        if self.tree.static:
            out.append((TOPIC_TF_STATIC, int(start_ns), self.tree.static_message(start_ns)))
        out.append((TOPIC_SCENE, int(start_ns), scene_geometry(self.model).scene_update(start_ns)))
        return out

    def tf(self, start_ns: int, times_s, xpos, xquat) -> list[Item]:
        """``/tf``: one FrameTransforms per body-pose sample (every moving body, relative to its parent)."""
        times = [log_time_ns(start_ns, t) for t in times_s]
        if not times or not len(self.tree.moving):
            return []
        pos = np.stack([np.asarray(a, dtype=float) for a in xpos])
        quat = np.stack([np.asarray(a, dtype=float) for a in xquat])
        return [(TOPIC_TF, t, msg) for t, msg in zip(times, self.tree.tf_messages(times, pos, quat))]

    def group(self, name: str, s: EpisodeStreams) -> list[Item]:
        """The messages of group ``name`` (:data:`GROUPS`), or [] while its inputs are missing."""
        if name == "images":
            return self._images(s)
        if name == "cloud":
            return self._cloud(s)
        if name == "candidates":
            return self._candidates(s)
        if name == "selected":
            return self._selected(s)
        raise ValueError(f"unknown message group {name!r}")

    def phase(self, start_ns: int, t_s: float, name: str, message: str) -> Item:
        t_ns = log_time_ns(start_ns, t_s)
        return TOPIC_PHASE, t_ns, Log(timestamp=stamp(t_ns), level=LogLevel.Info, name=str(name),
                                      message=str(message)).encode()

    def result(self, start_ns: int, t_s: float, record: dict) -> Item:
        return TOPIC_RESULT, log_time_ns(start_ns, t_s), json.dumps(jsonable(record), allow_nan=False).encode()

    def messages(self, s: EpisodeStreams) -> list[Item]:
        """Every message of the episode, in the order they were produced (sort by time for a file)."""
        self.check(s)
        out = self.opening(s.start_ns)
        out += self.tf(s.start_ns, s.tf_times_s, s.tf_xpos, s.tf_xquat)
        for g in GROUPS:
            out += self.group(g, s)
        out += [self.phase(s.start_ns, t, name, message) for t, name, message in s.phases]
        out += [self.result(s.start_ns, t, rec) for t, rec in s.record_updates]
        t_final = s.result_time_s if s.result_time_s is not None else latest_time_s(s)
        out.append(self.result(s.start_ns, t_final, s.record))
        return out

    # ----------------------------------------------------------------------------------------- groups
    def _images(self, s: EpisodeStreams) -> list[Item]:
        if s.rgb is None and s.depth_mm is None and s.camera_info is None:
            return []
        if s.image_time_s is None:
            raise ValueError("image_time_s is required with rgb, depth_mm or camera_info")
        t_ns = log_time_ns(s.start_ns, s.image_time_s)
        ts = stamp(t_ns)
        out = []
        if s.rgb is not None:
            msg: CompressedImage | RawImage
            rgb = np.ascontiguousarray(s.rgb)
            if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
                raise ValueError(f"rgb must be uint8 HxWx3, got {rgb.dtype} {rgb.shape}")
            if self.color_format == "png":
                import cv2
                ok, png = cv2.imencode(".png", rgb[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 1])
                if not ok:
                    raise ValueError("PNG encoding of the colour image failed")
                msg = CompressedImage(timestamp=ts, frame_id=OPTICAL_FRAME, data=png.tobytes(), format="png")
            else:
                h, w = rgb.shape[:2]
                msg = RawImage(timestamp=ts, frame_id=OPTICAL_FRAME, width=w, height=h, encoding="rgb8",
                               step=3 * w, data=rgb.tobytes())
            out.append((TOPIC_COLOR, t_ns, msg.encode()))
        if s.depth_mm is not None:
            depth = np.ascontiguousarray(s.depth_mm)
            if depth.dtype != np.uint16 or depth.ndim != 2:
                raise ValueError(f"depth_mm must be uint16 HxW, got {depth.dtype} {depth.shape}")
            h, w = depth.shape
            out.append((TOPIC_DEPTH, t_ns, RawImage(timestamp=ts, frame_id=OPTICAL_FRAME, width=w, height=h,
                                                    encoding="16UC1", step=2 * w,
                                                    data=depth.astype("<u2", copy=False).tobytes()).encode()))
        if s.camera_info is not None:
            out.append((TOPIC_COLOR_INFO, t_ns, _camera_calibration(t_ns, s.camera_info)))
            out.append((TOPIC_DEPTH_INFO, t_ns, _camera_calibration(t_ns, s.camera_info.get("depth",
                                                                                             s.camera_info))))
        return out

    def _cloud(self, s: EpisodeStreams) -> list[Item]:
        if s.cloud_points is None:
            return []
        if s.cloud_time_s is None:
            raise ValueError("cloud_time_s is required with cloud_points")
        pts = np.asarray(s.cloud_points)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise ValueError(f"cloud_points must be (N, 3), got {pts.shape}")
        col = None if s.cloud_colors is None else np.asarray(s.cloud_colors)
        if col is not None and col.shape != pts.shape:
            raise ValueError(f"cloud_colors must be {pts.shape}, got {col.shape}")
        if s.cloud_pixels is not None:
            keep = display_mask(s.cloud_pixels, s.camera_info, len(pts))
            pts = np.compress(keep, pts, axis=0)      # = pts[keep], 3-5x faster for (N, 3) rows
            col = None if col is None else np.compress(keep, col, axis=0)
        pts = np.round(np.asarray(pts, dtype=np.float64) / CLOUD_GRID_M) * CLOUD_GRID_M
        fields = [PackedElementField(name=n, offset=4 * i, type=_F32) for i, n in enumerate("xyz")]
        if col is None:
            rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
        else:
            if col.dtype != np.uint8:
                col = np.clip(np.rint(np.asarray(col, dtype=float) * 255.0), 0, 255).astype(np.uint8)
            rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"),
                                            ("green", "u1"), ("blue", "u1"), ("alpha", "u1")])
            rec["red"], rec["green"], rec["blue"] = col[:, 0], col[:, 1], col[:, 2]
            rec["alpha"] = 255      # Foxglove's rgba-fields mode reads a missing alpha as 0 (invisible)
            fields += [PackedElementField(name=n, offset=12 + i, type=_U8)
                       for i, n in enumerate(("red", "green", "blue", "alpha"))]
        rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        t_ns = log_time_ns(s.start_ns, s.cloud_time_s)
        return [(TOPIC_POINTS, t_ns, PointCloud(timestamp=stamp(t_ns), frame_id=ROOT_FRAME,
                                                pose=pose(*IDENTITY_POSE_ARGS), point_stride=rec.dtype.itemsize,
                                                fields=fields, data=rec.tobytes()).encode())]

    def _candidates(self, s: EpisodeStreams) -> list[Item]:
        if s.candidates_T is None:
            return []
        if s.candidates_time_s is None or s.candidate_scores is None:
            raise ValueError("candidates_time_s and candidate_scores are required with candidates_T")
        Ts = np.asarray(s.candidates_T, dtype=float)
        scores = np.asarray(s.candidate_scores, dtype=float).ravel()
        if Ts.ndim != 3 or Ts.shape[1:] != (4, 4) or len(scores) != len(Ts):
            raise ValueError(f"candidates_T must be (N, 4, 4) with N scores, got {Ts.shape} and {scores.shape}")
        t_ns = log_time_ns(s.start_ns, s.candidates_time_s)
        ts = stamp(t_ns)
        order = np.argsort(-np.nan_to_num(scores, nan=-np.inf), kind="stable")   # rank 0 = best
        rank_of = np.empty(len(order), dtype=np.int64)
        rank_of[order] = np.arange(len(order))
        if self._marker is None:
            marker = candidate_marker_m(self.model)
            self._marker = [Point3(x=x, y=y, z=z) for x, y, z in marker.tolist()]
            self._stem_m = float(marker[:, 0].min())      # the stem's end on the grasp frame's x axis
        lo, hi = score_range(scores)
        scale = KeyValuePair(key="colour", value=f"score normalised to this episode's range {lo:.4f} (red) .. "
                                                 f"{hi:.4f} (green)")
        white = Color(r=1.0, g=1.0, b=1.0, a=1.0)
        cand_p, cand_q = _quats_wxyz_from_Ts(Ts, "candidates_T")
        labelled = order[:_N_LABELLED_CANDIDATES]
        label_at = float32_precise(label_positions(cand_p[labelled]))
        label_p = {int(i): at.tolist() for i, at in zip(labelled, label_at)}
        stem_p = float32_precise(cand_p + self._stem_m * Ts[:, :3, 0])          # the markers' stem ends
        cand_p, cand_q = float32_precise(cand_p).tolist(), float32_precise(cand_q).tolist()
        upright = (1.0, 0.0, 0.0, 0.0)                    # w x y z: a billboard turns to the viewer anyway
        entities = []
        for i in order.tolist():
            rank, score = int(rank_of[i]), float(scores[i])
            grasp, colour = pose(cand_p[i], cand_q[i]), score_color(score, lo, hi)
            lines = [LinePrimitive(type=LinePrimitiveLineType.LineList, pose=grasp, thickness=2.0,
                                   scale_invariant=True, points=self._marker, color=colour)]
            texts = []
            if rank < _N_LABELLED_CANDIDATES:
                leader = [Point3(x=x, y=y, z=z) for x, y, z in (label_p[i], stem_p[i].tolist())]   # in world
                lines.append(LinePrimitive(type=LinePrimitiveLineType.LineList, pose=pose(*IDENTITY_POSE_ARGS),
                                           thickness=1.0, scale_invariant=True, points=leader, color=colour))
                texts = [TextPrimitive(pose=pose(label_p[i], upright), billboard=True, font_size=LABEL_HEIGHT_M,
                                       scale_invariant=False, color=white, text=f"#{rank} {score:.2f}")]
            entities.append(SceneEntity(
                timestamp=ts, frame_id=ROOT_FRAME, id=f"candidate_{rank:03d}", frame_locked=False,
                metadata=[KeyValuePair(key="score", value=f"{score:.4f}"), KeyValuePair(key="rank", value=str(rank)),
                          KeyValuePair(key="index", value=str(i)), scale],
                lines=lines, texts=texts))
        return [(TOPIC_CANDIDATES, t_ns, SceneUpdate(entities=entities).encode())]

    def _selected(self, s: EpisodeStreams) -> list[Item]:
        if s.selected_T is None:
            return []
        if s.selected_time_s is None:
            raise ValueError("selected_time_s is required with selected_T")
        t_ns = log_time_ns(s.start_ns, s.selected_time_s)
        return [(TOPIC_SELECTED, t_ns, PoseInFrame(timestamp=stamp(t_ns), frame_id=ROOT_FRAME,
                                                   pose=_pose_from_T(s.selected_T)).encode())]


def display_mask(pixels, camera_info: dict | None, n: int) -> np.ndarray:
    """Which of ``n`` cloud points ``/scan/points`` keeps: those whose pixel (flat index ``v * width + u``) is on
    every :data:`CLOUD_STEP`-th row and column of the depth image. ValueError without the image width or with
    one index per point missing."""
    pix = np.asarray(pixels)
    if pix.shape != (n,) or not np.issubdtype(pix.dtype, np.integer):
        raise ValueError(f"cloud_pixels must be ({n},) integers, got {pix.dtype} {pix.shape}")
    try:
        width = int((camera_info or {})["width"])
    except (KeyError, TypeError, ValueError):
        raise ValueError("cloud_pixels needs camera_info with the image width") from None
    v, u = np.divmod(pix, width)
    return (u % CLOUD_STEP == 0) & (v % CLOUD_STEP == 0)


def latest_time_s(s: EpisodeStreams) -> float:
    """The latest sim time of anything the episode recorded (the final record's default time)."""
    times = [0.0, *s.tf_times_s, *(p[0] for p in s.phases), *(u[0] for u in s.record_updates)]
    times += [t for t in (s.image_time_s, s.cloud_time_s, s.candidates_time_s, s.selected_time_s) if t is not None]
    return float(max(times))
