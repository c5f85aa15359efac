"""Episode MCAP files: one file per grasp attempt, readable in Foxglove.

The writer takes what the episode recorded (:class:`EpisodeStreams`) and the compiled MuJoCo model and
writes one MCAP file with the Foxglove protobuf schemas of ``foxglove-sdk`` (a fixed
interface): zstd chunks, CRCs on every chunk, the data section, the summary and the attachment. The messages are
those of :mod:`rig.io.episode_messages` (the live stream sends the same), in time order; the names in the file
(topics, schemas, frames, metadata record, attachment) are in :mod:`rig.io.topics`, the frame tree (``/tf``,
``/tf_static``) is :mod:`rig.io.transforms`.

Clock: every message has ``log_time`` = ``publish_time`` = its ``timestamp`` field =
``start_ns + round(sim_time_s * 1e9)``. Nothing in the file comes from the wall clock, so identical inputs
give byte-identical files (the header's library string is the SDK's fixed version string).

Metadata record ``episode`` (the final episode record, all values strings) and attachment ``config.toml``.
The file is written under a temporary name, fsynced and renamed (:mod:`rig.atomic`): a file with the
final name is always whole.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Protocol

import foxglove
import mujoco
from foxglove import Channel, Context, Schema
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from foxglove.messages import (
    CameraCalibration,
    CompressedImage,
    FrameTransforms,
    Log,
    PointCloud,
    PoseInFrame,
    RawImage,
    SceneUpdate,
)

from rig.atomic import atomic_path
from rig.episode.streams import EpisodeStreams
from rig.io.episode_messages import EpisodeEncoder, candidate_marker_m
from rig.io.episode_record import RESULT_JSON_SCHEMA, metadata_strings
from rig.io.sdk_errors import raise_write_errors
from rig.io.topics import (
    CONFIG_ATTACHMENT,
    CONFIG_MEDIA_TYPE,
    METADATA_NAME,
    RESULT_SCHEMA_NAME,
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
    TOPICS,
)

__all__ = ["candidate_marker_m", "channel_schemas", "forget_channel", "write_episode_mcap"]


# --------------------------------------------------------------------------------------------------
# The file
# --------------------------------------------------------------------------------------------------

class _SchemaMessage(Protocol):
    """A Foxglove message type: its class gives its schema."""

    @staticmethod
    def get_schema() -> Schema: ...


def channel_schemas(color_format: str = "raw") -> dict[str, tuple[Schema, str]]:
    """topic -> (schema, message encoding) of every topic of :data:`rig.io.topics.TOPICS`."""
    proto: dict[str, type[_SchemaMessage]] = {
        TOPIC_SCENE: SceneUpdate, TOPIC_TF: FrameTransforms, TOPIC_TF_STATIC: FrameTransforms,
        TOPIC_COLOR: CompressedImage if color_format == "png" else RawImage, TOPIC_DEPTH: RawImage,
        TOPIC_COLOR_INFO: CameraCalibration, TOPIC_DEPTH_INFO: CameraCalibration, TOPIC_POINTS: PointCloud,
        TOPIC_CANDIDATES: SceneUpdate, TOPIC_SELECTED: PoseInFrame, TOPIC_PHASE: Log,
    }
    out = {topic: (cls.get_schema(), "protobuf") for topic, cls in proto.items()}
    out[TOPIC_RESULT] = (Schema(name=RESULT_SCHEMA_NAME, encoding="jsonschema",
                                data=json.dumps(RESULT_JSON_SCHEMA, sort_keys=True).encode()), "json")
    return out


def _writer_options() -> MCAPWriteOptions:
    # One zstd thread: several episode writers share the machine's cores, and output stays deterministic.
    return MCAPWriteOptions(compression=MCAPCompression.Zstd, profile="", chunk_size=4 * 1024 * 1024,
                            calculate_chunk_crcs=True, calculate_data_section_crc=True,
                            calculate_summary_section_crc=True, calculate_attachment_crcs=True,
                            compression_threads=0)


def forget_channel(ch: Channel) -> None:
    """Close a channel and drop it from the SDK's registry of channels."""
    ch.close()
    # foxglove.Channel keeps every channel in a module-level registry; drop ours so that writing many
    # episodes in one process does not accumulate closed channels.
    registry = getattr(foxglove.channel, "_channels_by_id", None)
    if isinstance(registry, dict):
        registry.pop(ch.id(), None)


def write_episode_mcap(path, model: mujoco.MjModel, streams: EpisodeStreams, *,
                       color_format: str = "raw") -> int:
    """Write one episode's MCAP file; returns the number of bytes written.

    Args:
        path: the final file name (its directory is created if needed).
        model: the compiled model the streams were recorded from (body names and geometry).
        streams: what the episode recorded.
        color_format: ``"raw"`` (``foxglove.RawImage`` rgb8) or ``"png"`` (``foxglove.CompressedImage``).

    Every message is encoded before the file is opened; the file is written under a temporary name, fsynced
    and renamed to ``path`` (:func:`rig.atomic.atomic_path`). On any error the temporary file is removed
    and ``path`` is left as it was. Raises ValueError on inconsistent streams (a programming error, not user
    input).
    """
    path = Path(path)
    items = EpisodeEncoder(model, streams.camera, streams.sites, color_format).messages(streams)
    # time order; messages at the same time keep the order they were produced in (the final record last)
    items = [item for _, item in sorted(enumerate(items), key=lambda e: (e[1][1], e[0]))]
    schemas = channel_schemas(color_format)
    meta = metadata_strings(streams.record)
    path.parent.mkdir(parents=True, exist_ok=True)
    ctx = Context()
    channels: dict[str, Channel] = {}
    try:
        with atomic_path(path) as tmp, raise_write_errors(path):
            writer = foxglove.open_mcap(tmp, allow_overwrite=True, context=ctx, writer_options=_writer_options())
            try:
                used = {topic for topic, _, _ in items}
                for topic in (t for t in TOPICS if t in used):
                    schema, encoding = schemas[topic]
                    channels[topic] = Channel(topic, schema=schema, message_encoding=encoding, context=ctx)
                for topic, t_ns, payload in items:
                    channels[topic].log(payload, log_time=t_ns)
                writer.write_metadata(METADATA_NAME, meta)
                writer.attach(log_time=streams.start_ns, create_time=streams.start_ns, name=CONFIG_ATTACHMENT,
                              media_type=CONFIG_MEDIA_TYPE, data=streams.config_toml.encode("utf-8"))
            except BaseException:
                try:
                    writer.close()
                except Exception:
                    pass
                raise
            writer.close()
    finally:
        for ch in channels.values():
            forget_channel(ch)
    return path.stat().st_size
