"""Reading episode MCAP files back, with every CRC checked.

Plain ``mcap`` package + ``mcap-protobuf-support`` (the Foxglove protobuf schemas are stored in the file,
so nothing from the writer is needed to decode). Checked on every read:

- the magic at both ends (a missing head = "not an MCAP file", a missing tail = "truncated"), the attachment
  CRCs and the summary-section CRC of the footer (:mod:`rig.io.mcap_crc`: the Python ``mcap`` reader skips
  them),
- the data section's CRC (``mcap.stream_reader.StreamReader``), and every chunk's CRC and size:
  :mod:`rig.io.mcap_bounds` opens the file (a regular file of plausible size only) and decompresses each chunk
  with a bound that follows from what the rig writes, so that no file can make a reader hang or grow without
  end (the ``mcap`` reader decompresses a chunk to whatever size it declares).

Any of these failing raises :class:`rig.errors.InputError` (exit 2 of ``collect.py replay``).
"""

from __future__ import annotations

import dataclasses
import io
import json
import math
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from rig.config import CloudConfig, parse_toml
from rig.errors import InputError
from rig.frames import T_from_pos_quat_xyzw, T_from_pose_dict
from rig.io.episode_record import decode_metadata_value
from rig.io.mcap_bounds import MAX_FILE_BYTES, ChunkError, chunk_records, read_episode_bytes
from rig.io.mcap_crc import check_whole_file
from rig.io.topics import (
    COMPRESSED_IMAGE_SCHEMA_NAME,
    CONFIG_ATTACHMENT,
    METADATA_NAME,
    OPTICAL_FRAME,
    ROOT_FRAME,
    TOPIC_COLOR,
    TOPIC_COLOR_INFO,
    TOPIC_DEPTH,
    TOPIC_DEPTH_INFO,
    TOPIC_RESULT,
    TOPIC_TF,
    TOPIC_TF_STATIC,
)
from rig.sensing.cloud import crop_mask
from rig.sensing.pinhole import Intrinsics, backproject


@dataclass(frozen=True)
class EpisodeMessage:
    """One message of an episode file. ``message`` is the decoded protobuf message (or the JSON value);
    it is None when the file was read with ``decode=False`` (then :meth:`decoded` decodes on demand)."""

    topic: str
    schema_name: str
    message_encoding: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes
    message: Any = None
    decoder: Callable[[bytes], Any] | None = field(default=None, repr=False, compare=False)

    def decoded(self) -> Any:
        """The decoded message (decoding it now if the file was read with ``decode=False``)."""
        if self.message is not None or self.decoder is None:
            return self.message
        try:
            return self.decoder(self.data)
        except Exception as e:
            raise InputError(f"topic {self.topic}: message does not decode with schema "
                             f"{self.schema_name!r} ({e})") from None


def _json_decoder(data: bytes) -> Any:
    return json.loads(data.decode("utf-8"))


@dataclass
class _FileRecords:
    """The records of an episode file, chunks expanded, in the file's order."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    library: str = ""
    uncompressed_bytes: int = 0

    def add(self, rec) -> None:
        if isinstance(rec, Schema):
            self.schemas[rec.id] = rec
        elif isinstance(rec, Channel):
            self.channels[rec.id] = rec
        elif isinstance(rec, Message):
            self.messages.append(rec)
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)
        elif isinstance(rec, Attachment):
            self.attachments[rec.name] = bytes(rec.data)
        elif isinstance(rec, Header):
            self.library = rec.library

    def add_chunk(self, chunk: Chunk) -> None:
        """The chunk's records (:func:`rig.io.mcap_bounds.chunk_records`), its size counted against the file's."""
        records = chunk_records(chunk)          # refuses a chunk beyond the largest one before decompressing it
        self.uncompressed_bytes += chunk.uncompressed_size
        if self.uncompressed_bytes > MAX_FILE_BYTES:
            raise ChunkError(f"its chunks hold more than {MAX_FILE_BYTES} uncompressed bytes, more than any "
                             f"episode file the rig writes")
        for rec in records:
            self.add(rec)


def _read_records(p: Path) -> _FileRecords:
    """Every record of the episode file ``p``, read through the bounded opener (:mod:`rig.io.mcap_bounds`) and
    checked: both magics and every CRC (:mod:`rig.io.mcap_crc`, the chunks' and the data section's)."""
    data = read_episode_bytes(p)
    check_whole_file(data, str(p))
    out = _FileRecords()
    try:
        for rec in StreamReader(io.BytesIO(data), validate_crcs=True, emit_chunks=True,
                                record_size_limit=MAX_FILE_BYTES).records:
            if isinstance(rec, Chunk):
                out.add_chunk(rec)
            else:
                out.add(rec)
    except EOFError:
        raise InputError(f"{p}: truncated MCAP file") from None
    except ChunkError as e:     # a chunk beyond the bounds, or not what it declares
        raise InputError(f"{p}: corrupt MCAP file ({e})") from None
    except Exception as e:      # CRC errors, zstd errors, malformed records
        kind = "CRC mismatch" if "crc" in str(e).lower() else type(e).__name__
        raise InputError(f"{p}: corrupt MCAP file ({kind}: {e})") from None
    return out


def _channel_decoder(p: Path, ch: Channel, schema: Schema | None, proto: ProtobufDecoderFactory):
    """The decoder of channel ``ch``'s messages (JSON or protobuf from the file's schema)."""
    if ch.message_encoding == "json":
        return _json_decoder
    try:
        decoder = proto.decoder_for(ch.message_encoding, schema)
    except Exception as e:
        raise InputError(f"{p}: topic {ch.topic}: schema {_schema_name(schema)!r} does not load ({e})") from None
    if decoder is None:
        raise InputError(f"{p}: topic {ch.topic}: no decoder for encoding {ch.message_encoding!r}")
    return decoder


def _schema_name(schema: Schema | None) -> str:
    return schema.name if schema is not None else ""


def _decode(p: Path, decoder, m: Message, topic: str, schema_name: str) -> Any:
    try:
        return decoder(bytes(m.data))
    except Exception as e:
        raise InputError(f"{p}: topic {topic}: message does not decode with schema {schema_name!r} ({e})") from None


def _episode_messages(p: Path, recs: _FileRecords, decode: bool) -> tuple[list[EpisodeMessage], Any]:
    """The file's messages in log-time order (messages of one time in the file's order), decoded with
    ``decode`` (``/episode/result`` always), and the last ``/episode/result`` message decoded."""
    proto = ProtobufDecoderFactory()
    decoders: dict[int, Any] = {}
    messages: list[EpisodeMessage] = []
    result: Any = None
    for m in sorted(recs.messages, key=lambda m: m.log_time):      # stable: same-time messages keep file order
        ch = recs.channels.get(m.channel_id)
        if ch is None:
            raise InputError(f"{p}: corrupt MCAP file (message on unknown channel {m.channel_id})")
        schema = recs.schemas.get(ch.schema_id)
        if ch.id not in decoders:
            decoders[ch.id] = _channel_decoder(p, ch, schema, proto)
        decoded = None
        if decode or ch.topic == TOPIC_RESULT:
            decoded = _decode(p, decoders[ch.id], m, ch.topic, _schema_name(schema))
        messages.append(EpisodeMessage(topic=ch.topic, schema_name=_schema_name(schema),
                                       message_encoding=ch.message_encoding, log_time_ns=m.log_time,
                                       publish_time_ns=m.publish_time, sequence=m.sequence,
                                       data=bytes(m.data), message=decoded if decode else None,
                                       decoder=decoders[ch.id]))
        if ch.topic == TOPIC_RESULT:
            result = decoded
    return messages, result


def _episode_record(p: Path, has_result: bool, result: Any, episode_meta: dict | None) -> dict:
    """The episode record: the last ``/episode/result`` message, else decoded from the ``episode`` metadata."""
    if has_result and isinstance(result, dict):
        return result
    if episode_meta:
        return {k: decode_metadata_value(v) for k, v in episode_meta.items()}
    raise InputError(f"{p}: no episode record (neither {TOPIC_RESULT} nor metadata {METADATA_NAME!r})")


def _config_text(p: Path, attachments: dict[str, bytes]) -> str | None:
    config = attachments.get(CONFIG_ATTACHMENT)
    if config is None:
        return None
    try:
        return config.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{p}: the {CONFIG_ATTACHMENT} attachment is not UTF-8 text (byte {e.start})") from None


def read_episode(path, decode: bool = True) -> dict:
    """Read and check one episode file.

    Returns a dict with
        ``record``: the episode record (from ``/episode/result``, else decoded from the metadata),
        ``metadata``: the ``episode`` metadata record (all values strings),
        ``config_toml``: the ``config.toml`` attachment as text (None if absent),
        ``attachments``: {name: bytes},
        ``topics``: {topic: message count},
        ``schemas``: {topic: schema name},
        ``messages``: a list of :class:`EpisodeMessage` in log-time order, messages of the same time in the
        file's order (decoded unless ``decode=False``),
        ``library``: the writer's library string from the header.

    Raises InputError when the file is no regular file, is larger than any episode file, cannot be read, is
    not an MCAP file, is truncated, fails a CRC, holds a chunk beyond the rig's bounds
    (:mod:`rig.io.mcap_bounds`), holds a message that does not decode with its schema, or has no episode record.
    """
    p = Path(path)
    recs = _read_records(p)
    messages, result = _episode_messages(p, recs, decode)
    topics: dict[str, int] = {}
    topic_schemas: dict[str, str] = {}
    for m in messages:
        topics[m.topic] = topics.get(m.topic, 0) + 1
        topic_schemas[m.topic] = m.schema_name
    episode_meta = recs.metadata.get(METADATA_NAME)
    return {
        "record": _episode_record(p, TOPIC_RESULT in topics, result, episode_meta),
        "metadata": episode_meta or {},
        "config_toml": _config_text(p, recs.attachments),
        "attachments": recs.attachments,
        "topics": topics,
        "schemas": topic_schemas,
        "messages": messages,
        "library": recs.library,
    }


def _first(ep: dict, topic: str) -> EpisodeMessage | None:
    return next((m for m in ep["messages"] if m.topic == topic), None)


def world_T_frame(ep: dict, frame: str, t_ns: int, where: str = "episode") -> np.ndarray:
    """The 4x4 pose of ``frame`` in ``world`` at time ``t_ns``, composed up the frame tree of an episode read by
    :func:`read_episode`: each transform from ``/tf_static``, else from the ``/tf`` message nearest in time that
    holds it (files of version 0.1.0 had every frame on ``/tf``). InputError if the chain does not reach
    ``world``."""
    static: dict[str, tuple] = {}        # child -> (parent, (translation, rotation))
    nearest: dict[str, tuple] = {}       # child -> (|dt|, parent, (translation, rotation))
    for m in ep["messages"]:
        if m.topic not in (TOPIC_TF, TOPIC_TF_STATIC):
            continue
        dt = abs(m.log_time_ns - int(t_ns))
        for tf in m.decoded().transforms:
            tr, q = tf.translation, tf.rotation
            if m.topic == TOPIC_TF_STATIC:
                static[tf.child_frame_id] = (tf.parent_frame_id, (tr, q))
            elif tf.child_frame_id not in nearest or dt < nearest[tf.child_frame_id][0]:
                nearest[tf.child_frame_id] = (dt, tf.parent_frame_id, (tr, q))
    T, f, seen = np.eye(4), frame, set()
    while f != ROOT_FRAME:
        if f in seen:
            raise InputError(f"{where}: the frame tree has a cycle through {f}")
        seen.add(f)
        if f in static:
            parent, (tr, q) = static[f]
        elif f in nearest:
            _, parent, (tr, q) = nearest[f]
        else:
            raise InputError(f"{where}: no transform of frame {f} on {TOPIC_TF_STATIC} or {TOPIC_TF}")
        T = T_from_pos_quat_xyzw([tr.x, tr.y, tr.z], [q.x, q.y, q.z, q.w]) @ T
        f = parent
    return T


def read_scan_streams(path, cloud_config=None) -> dict:
    """The scan of an episode file, as arrays (for exporting to the real dataset's layout).

    Returns ``rgb`` (uint8 HxWx3), ``depth_mm`` (uint16 HxW, 0 = no return), ``camera_info``
    ({width, height, fx, fy, cx, cy} of the colour camera), ``image_log_time_ns``, ``world_T_optical``
    (4x4 pose of ``wrist_camera_optical`` at the image time in the file's frame tree, :func:`world_T_frame`),
    ``cloud_world_T_optical`` (4x4: the camera pose the robot computed its cloud with, the record's
    ``camera_pose``; ``world_T_optical`` for a record without it) and the robot's cloud at full resolution
    (:func:`scan_cloud`): ``points`` ((N, 3) float64, world frame), ``colors`` ((N, 3) uint8, or None) and
    ``pixel_index`` ((N,) ``v * width + u``).
    Raises InputError if the file is bad or holds no scan.
    """
    return scan_streams(read_episode(path, decode=False), path, cloud_config)


def crop_config(config_toml: str | None, where: str = "episode") -> CloudConfig:
    """The workspace crop of an episode's ``config.toml`` attachment: a :class:`rig.config.CloudConfig` with the
    file's ``[cloud]`` ``crop_x_m``, ``crop_y_m`` and ``crop_z_m`` (the defaults for those it does not name).
    Only these keys are read, so the configuration of an older version reads too. InputError if one is not
    two finite numbers ``lo <= hi``."""
    if config_toml is None:
        return CloudConfig()
    section = parse_toml(config_toml, f"{where}: the {CONFIG_ATTACHMENT} attachment",
                         f"{where}: the {CONFIG_ATTACHMENT} attachment is not valid TOML").get("cloud", {})
    if not isinstance(section, dict):
        section = {}
    default = CloudConfig()
    return dataclasses.replace(default, crop_x_m=_crop_interval(section, "crop_x_m", default.crop_x_m, where),
                               crop_y_m=_crop_interval(section, "crop_y_m", default.crop_y_m, where),
                               crop_z_m=_crop_interval(section, "crop_z_m", default.crop_z_m, where))


def _crop_interval(section: dict[str, Any], key: str, default: tuple[float, float],
                   where: str) -> tuple[float, float]:
    """The ``[lo, hi]`` of ``section[key]`` (``default`` if it is not there) for :func:`crop_config`."""
    if key not in section:
        return default
    v = section[key]
    if (not isinstance(v, list) or len(v) != 2 or any(isinstance(x, bool) or not isinstance(x, (int, float))
                                                       or not math.isfinite(x) for x in v) or v[0] > v[1]):
        raise InputError(f"{where}: {CONFIG_ATTACHMENT} cloud.{key} = {v!r}, expected [lo, hi]")
    return float(v[0]), float(v[1])


def scan_cloud(depth_mm: np.ndarray, intrinsics, world_T_optical: np.ndarray, rgb: np.ndarray | None,
               cloud_config):
    """The robot's cloud of a scan from what an episode file holds: the 16-bit depth image (millimetres, 0 = no
    return) back-projected through the depth camera's ``intrinsics`` (:class:`rig.sensing.pinhole.Intrinsics`)
    from the camera pose ``world_T_optical`` the robot believed (:func:`rig.sensing.pinhole.backproject`), coloured
    from the aligned ``rgb`` image, and cropped to the workspace box of ``cloud_config``
    (:func:`rig.sensing.cloud.crop_mask`). The robot back-projected the depth before its rounding to
    millimetres, so a point lies within half a millimetre of depth of the robot's, along its ray.

    Returns ``(points (N, 3) float64, colors (N, 3) uint8 or None, pixel_index (N,))``, points in pixel order.
    """
    depth_mm = np.asarray(depth_mm)
    if rgb is not None and np.asarray(rgb).shape[:2] != depth_mm.shape:
        rgb = None                       # not aligned with the depth image: no colours
    cloud = backproject(depth_mm.astype(np.float64) / 1000.0, intrinsics, world_T_optical, rgb)
    keep = crop_mask(cloud.points, cloud_config)
    return cloud.points[keep], None if cloud.colors is None else cloud.colors[keep], cloud.pixel_index[keep]


def _intrinsics(cal, topic: str, path):
    k = cal.K
    try:
        return Intrinsics(int(cal.width), int(cal.height), float(k[0]), float(k[4]), float(k[2]), float(k[5]))
    except (IndexError, TypeError, ValueError) as e:
        raise InputError(f"{path}: {topic} is not a usable calibration ({e})") from None


def scan_streams(ep: dict, path, cloud_config=None, frame_tree: bool = True) -> dict:
    """:func:`read_scan_streams` of an episode already read with :func:`read_episode` (``path`` names it in
    errors). The cloud is cropped to ``cloud_config``'s workspace box (:class:`rig.config.CloudConfig`; default:
    the file's ``config.toml``, :func:`crop_config`). ``/scan/points`` is not read: it holds a decimated cloud
    for the viewer (:mod:`rig.io.episode_messages`), and every episode file holds the depth image, its
    calibration and the camera pose the full cloud is computed from. ``frame_tree`` false: ``world_T_optical``
    is None unless the record has no ``camera_pose`` (it then is the cloud's pose), which saves decoding
    ``/tf`` for a caller that needs only the cloud."""
    color, depth = _first(ep, TOPIC_COLOR), _first(ep, TOPIC_DEPTH)
    info = _first(ep, TOPIC_COLOR_INFO)
    if color is None or depth is None or info is None:
        missing = [n for n, m in (("colour image", color), ("depth image", depth), ("camera info", info))
                   if m is None]
        raise InputError(f"{path}: no scan in this episode file (missing {', '.join(missing)})")
    depth_info = _first(ep, TOPIC_DEPTH_INFO) or info
    c = color.decoded()
    if color.schema_name == COMPRESSED_IMAGE_SCHEMA_NAME:
        import cv2
        bgr = cv2.imdecode(np.frombuffer(c.data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"{path}: the colour image does not decode as {c.format!r}")
        rgb = np.ascontiguousarray(bgr[:, :, ::-1])
    else:
        if c.encoding != "rgb8":
            raise InputError(f"{path}: colour image encoding {c.encoding!r}, expected rgb8")
        rgb = np.frombuffer(c.data, np.uint8).reshape(c.height, c.step)[:, : 3 * c.width]
        rgb = rgb.reshape(c.height, c.width, 3).copy()
    d = depth.decoded()
    if d.encoding != "16UC1":
        raise InputError(f"{path}: depth image encoding {d.encoding!r}, expected 16UC1")
    depth_mm = np.frombuffer(d.data, "<u2").reshape(d.height, d.step // 2)[:, : d.width].astype(np.uint16)
    camera_info = asdict(_intrinsics(info.decoded(), info.topic, path))
    depth_intr = _intrinsics(depth_info.decoded(), depth_info.topic, path)
    if (depth_intr.height, depth_intr.width) != depth_mm.shape:
        raise InputError(f"{path}: the depth image is {d.width}x{d.height}, its calibration "
                         f"{depth_intr.width}x{depth_intr.height}")

    t_img = color.log_time_ns
    # the pose the robot believed its camera at (the one its cloud was computed with), else the frame tree's
    camera_pose = ep["record"].get("camera_pose") if isinstance(ep.get("record"), dict) else None
    world_T_optical = (world_T_frame(ep, OPTICAL_FRAME, t_img, where=str(path)) if frame_tree or not camera_pose
                       else None)
    try:
        cloud_T = T_from_pose_dict(camera_pose) if camera_pose else world_T_optical
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: the record's camera_pose is not a pose ({e})") from None
    assert cloud_T is not None          # world_T_optical is computed for a record without a camera_pose
    if not np.all(np.isfinite(cloud_T)):
        raise InputError(f"{path}: the record's camera_pose is not finite")
    if cloud_config is None:
        cloud_config = crop_config(ep.get("config_toml"), str(path))
    points, colors, pixel_index = scan_cloud(depth_mm, depth_intr, cloud_T, rgb, cloud_config)
    return {"rgb": rgb, "depth_mm": depth_mm, "camera_info": camera_info, "image_log_time_ns": t_img,
            "world_T_optical": world_T_optical, "cloud_world_T_optical": cloud_T, "points": points,
            "colors": colors, "pixel_index": pixel_index}
