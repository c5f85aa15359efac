"""The names inside an episode MCAP file (a fixed interface): one source for the writer, the reader,
``collect.py check`` and the viewer layout's test.

Frames:
- :data:`ROOT_FRAME` ``world`` is the root of the frame tree (MuJoCo body 0, the robot's ``base_link``); every
  other MuJoCo body is a frame named after the body (see :func:`rig.io.scene_geometry.frame_names`), its parent
  the frame of its MuJoCo parent body.
- Fixed frames (bodies welded to their parent: no joint) are on :data:`TOPIC_TF_STATIC`, once, at the start;
  moving bodies on :data:`TOPIC_TF` (:mod:`rig.io.transforms`).
- :data:`OPTICAL_FRAME` ``wrist_camera_optical`` (z forward, x right, y down; the ROS optical convention) is the
  frame of the images and camera calibrations: a fixed frame on ``/tf_static`` whose parent is the body that
  carries the wrist camera (``d435``).

Topics and their schemas are in :data:`TOPICS`; the episode record is also stored as the metadata record
:data:`METADATA_NAME` (all values strings), the resolved configuration as the attachment
:data:`CONFIG_ATTACHMENT`.
"""

from __future__ import annotations

ROOT_FRAME = "world"
OPTICAL_FRAME = "wrist_camera_optical"

TOPIC_SCENE = "/scene"
TOPIC_TF = "/tf"
TOPIC_TF_STATIC = "/tf_static"
TOPIC_COLOR = "/camera/color/image"
TOPIC_DEPTH = "/camera/depth/image"
TOPIC_COLOR_INFO = "/camera/color/camera_info"
TOPIC_DEPTH_INFO = "/camera/depth/camera_info"
TOPIC_POINTS = "/scan/points"
TOPIC_CANDIDATES = "/grasp/candidates"
TOPIC_SELECTED = "/grasp/selected"
TOPIC_PHASE = "/episode/phase"
TOPIC_RESULT = "/episode/result"

RESULT_SCHEMA_NAME = "rig.EpisodeRecord"
#: The schema of ``/camera/color/image`` when the colour image is written as PNG (instead of ``TOPICS``' raw).
COMPRESSED_IMAGE_SCHEMA_NAME = "foxglove.CompressedImage"

#: topic -> schema name, in the order the writer creates the channels (``/camera/color/image`` is
#: :data:`COMPRESSED_IMAGE_SCHEMA_NAME` when written as PNG). ``/episode/result`` is JSON, the others protobuf.
TOPICS: dict[str, str] = {
    TOPIC_SCENE: "foxglove.SceneUpdate",
    TOPIC_TF: "foxglove.FrameTransforms",
    TOPIC_TF_STATIC: "foxglove.FrameTransforms",
    TOPIC_COLOR: "foxglove.RawImage",
    TOPIC_DEPTH: "foxglove.RawImage",
    TOPIC_COLOR_INFO: "foxglove.CameraCalibration",
    TOPIC_DEPTH_INFO: "foxglove.CameraCalibration",
    TOPIC_POINTS: "foxglove.PointCloud",
    TOPIC_CANDIDATES: "foxglove.SceneUpdate",
    TOPIC_SELECTED: "foxglove.PoseInFrame",
    TOPIC_PHASE: "foxglove.Log",
    TOPIC_RESULT: RESULT_SCHEMA_NAME,
}

METADATA_NAME = "episode"
CONFIG_ATTACHMENT = "config.toml"
CONFIG_MEDIA_TYPE = "application/toml"
