"""Reading episode MCAP files back, with every CRC checked.

Plain ``mcap`` package + ``mcap-protobuf-support`` (the Foxglove protobuf schemas are stored in the file,
so nothing from the writer is needed to decode). Checked on every read:

- the magic at both ends (a missing head = "not an MCAP file", a missing tail = "truncated"), the attachment
  CRCs and the summary-section CRC of the footer (:mod:`rig.io.mcap_crc`: the Python ``mcap`` reader skips
  them),
- every chunk's CRC and the data section's CRC (``mcap.stream_reader.StreamReader``).

Any of these failing raises :class:`rig.errors.InputError` (exit 2 of ``collect.py replay``).
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoderFactory

from rig.errors import InputError
from rig.io.episode_record import decode_metadata_value
from rig.io.mcap_crc import check_whole_file
from rig.io.topics import (
    COMPRESSED_IMAGE_SCHEMA_NAME, CONFIG_ATTACHMENT, METADATA_NAME, OPTICAL_FRAME, ROOT_FRAME, TOPIC_COLOR,
    TOPIC_COLOR_INFO, TOPIC_DEPTH, TOPIC_POINTS, TOPIC_RESULT, TOPIC_TF, TOPIC_TF_STATIC,
)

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

    Raises InputError when the file cannot be read, is not an MCAP file, is truncated, fails a CRC,
    holds a message that does not decode with its schema, or has no episode record.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror})") from None
    check_whole_file(data, str(p))

    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    raw: list[Message] = []
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    library = ""
    try:
        for rec in StreamReader(io.BytesIO(data), validate_crcs=True).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                raw.append(rec)
            elif isinstance(rec, Metadata):
                metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                attachments[rec.name] = bytes(rec.data)
            elif type(rec).__name__ == "Header":
                library = rec.library
    except EOFError:
        raise InputError(f"{p}: truncated MCAP file") from None
    except Exception as e:      # CRC errors, zstd errors, malformed records
        kind = "CRC mismatch" if "crc" in str(e).lower() else type(e).__name__
        raise InputError(f"{p}: corrupt MCAP file ({kind}: {e})") from None

    proto = ProtobufDecoderFactory()
    decoders: dict[int, Any] = {}
    messages: list[EpisodeMessage] = []
    topics: dict[str, int] = {}
    topic_schemas: dict[str, str] = {}
    result: Any = None
    for m in sorted(raw, key=lambda m: m.log_time):      # stable: messages of one time keep the file's order
        ch = channels.get(m.channel_id)
        if ch is None:
            raise InputError(f"{p}: corrupt MCAP file (message on unknown channel {m.channel_id})")
        schema = schemas.get(ch.schema_id)
        schema_name = schema.name if schema is not None else ""
        topics[ch.topic] = topics.get(ch.topic, 0) + 1
        topic_schemas[ch.topic] = schema_name
        decoded = None
        if ch.id not in decoders:
            if ch.message_encoding == "json":
                decoders[ch.id] = _json_decoder
            else:
                try:
                    decoders[ch.id] = proto.decoder_for(ch.message_encoding, schema)
                except Exception as e:
                    raise InputError(f"{p}: topic {ch.topic}: schema {schema_name!r} does not load ({e})") from None
            if decoders[ch.id] is None:
                raise InputError(f"{p}: topic {ch.topic}: no decoder for encoding {ch.message_encoding!r}")
        if decode or ch.topic == TOPIC_RESULT:
            try:
                decoded = decoders[ch.id](bytes(m.data))
            except Exception as e:
                raise InputError(f"{p}: topic {ch.topic}: message does not decode with schema "
                                 f"{schema_name!r} ({e})") from None
        messages.append(EpisodeMessage(topic=ch.topic, schema_name=schema_name,
                                       message_encoding=ch.message_encoding, log_time_ns=m.log_time,
                                       publish_time_ns=m.publish_time, sequence=m.sequence,
                                       data=bytes(m.data), message=decoded if decode else None,
                                       decoder=decoders[ch.id]))
        if ch.topic == TOPIC_RESULT:
            result = decoded

    episode_meta = metadata.get(METADATA_NAME)
    if TOPIC_RESULT in topics and isinstance(result, dict):
        record = result
    elif episode_meta:
        record = {k: decode_metadata_value(v) for k, v in episode_meta.items()}
    else:
        raise InputError(f"{p}: no episode record (neither {TOPIC_RESULT} nor metadata {METADATA_NAME!r})")
    config = attachments.get(CONFIG_ATTACHMENT)
    if config is not None:
        try:
            config = config.decode("utf-8")
        except UnicodeDecodeError as e:
            raise InputError(f"{p}: the {CONFIG_ATTACHMENT} attachment is not UTF-8 text (byte {e.start})") from None
    return {
        "record": record,
        "metadata": episode_meta or {},
        "config_toml": config,
        "attachments": attachments,
        "topics": topics,
        "schemas": topic_schemas,
        "messages": messages,
        "library": library,
    }


# foxglove.PackedElementField.NumericType -> numpy dtype
_PACKED_TYPES = {1: "u1", 2: "i1", 3: "<u2", 4: "<i2", 5: "<u4", 6: "<i4", 7: "<f4", 8: "<f8"}


def _first(ep: dict, topic: str) -> EpisodeMessage | None:
    return next((m for m in ep["messages"] if m.topic == topic), None)


def world_T_frame(ep: dict, frame: str, t_ns: int, where: str = "episode") -> np.ndarray:
    """The 4x4 pose of ``frame`` in ``world`` at time ``t_ns``, composed up the frame tree of an episode read by
    :func:`read_episode`: each transform from ``/tf_static``, else from the ``/tf`` message nearest in time that
    holds it (files of version 0.1.0 had every frame on ``/tf``). InputError if the chain does not reach
    ``world``."""
    from rig.frames import T_from_pos_quat_xyzw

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


def read_scan_streams(path) -> dict:
    """The scan of an episode file, as arrays (for exporting to the real dataset's layout).

    Returns ``rgb`` (uint8 HxWx3), ``depth_mm`` (uint16 HxW, 0 = no return), ``camera_info``
    ({width, height, fx, fy, cx, cy} of the colour camera), ``image_log_time_ns``, ``world_T_optical``
    (4x4 pose of ``wrist_camera_optical`` at the image time, :func:`world_T_frame`), ``points`` ((N, 3)
    float64, world frame) and ``colors`` ((N, 3) uint8, or None).
    Raises InputError if the file is bad or holds no scan.
    """
    return scan_streams(read_episode(path, decode=False), path)


def scan_streams(ep: dict, path) -> dict:
    """:func:`read_scan_streams` of an episode already read with :func:`read_episode` (``path`` names it in
    errors)."""
    color, depth = _first(ep, TOPIC_COLOR), _first(ep, TOPIC_DEPTH)
    info, cloud = _first(ep, TOPIC_COLOR_INFO), _first(ep, TOPIC_POINTS)
    missing = [n for n, m in (("colour image", color), ("depth image", depth), ("camera info", info),
                              ("point cloud", cloud)) if m is None]
    if missing:
        raise InputError(f"{path}: no scan in this episode file (missing {', '.join(missing)})")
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
    cal = info.decoded()
    k = cal.K
    camera_info = {"width": int(cal.width), "height": int(cal.height), "fx": float(k[0]), "fy": float(k[4]),
                   "cx": float(k[2]), "cy": float(k[5])}

    t_img = color.log_time_ns
    world_T_optical = world_T_frame(ep, OPTICAL_FRAME, t_img, where=str(path))

    pc = cloud.decoded()
    fields = {f.name: (f.offset, int(f.type)) for f in pc.fields}
    if not {"x", "y", "z"} <= set(fields) or pc.point_stride <= 0:
        raise InputError(f"{path}: {TOPIC_POINTS} has no x y z fields")
    raw = np.frombuffer(pc.data, np.uint8).reshape(-1, pc.point_stride)

    def column(name: str) -> np.ndarray:
        offset, ftype = fields[name]
        dtype = _PACKED_TYPES.get(ftype)
        if dtype is None:
            raise InputError(f"{path}: {TOPIC_POINTS} field {name} has an unsupported numeric type {ftype}")
        width = np.dtype(dtype).itemsize
        return raw[:, offset:offset + width].copy().view(dtype).ravel()

    points = np.stack([column(a) for a in "xyz"], axis=1).astype(np.float64)
    colors = None
    if {"red", "green", "blue"} <= set(fields):
        cols = np.stack([column(a) for a in ("red", "green", "blue")], axis=1)
        if cols.dtype.kind == "f":          # floats are 0..1 in Foxglove's rgba-fields convention
            cols = np.clip(np.rint(cols * 255.0), 0, 255)
        colors = cols.astype(np.uint8)
    return {"rgb": rgb, "depth_mm": depth_mm, "camera_info": camera_info, "image_log_time_ns": t_img,
            "world_T_optical": world_T_optical, "points": points, "colors": colors}
