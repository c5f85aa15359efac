"""Protobuf wire encoding written by hand, for the two bulk payloads of an episode file.

Why by hand: ``/tf`` carries every body at every pose sample (about 10 000 ``foxglove.FrameTransform`` an
episode), and building each one as an SDK object is most of the writing time. Here the fixed-layout part of
a transform (translation and rotation) is one numpy record per transform, filled for all samples at once,
and the rest are a few cached byte strings. The ``/scene`` entities are encoded once per model by the SDK
and only stamped here (:mod:`rig.io.scene_geometry`). The result decodes with the schemas stored in the file
like any other message (tests/test_record.py reads it back with ``mcap-protobuf-support`` and the Node.js
checker).

Wire format (protobuf encoding): a field is a varint key ``field_number << 3 | wire_type`` then its value;
wire type 1 = 64-bit (doubles), 2 = length-delimited (strings, sub-messages, repeated sub-messages: one field
per element). Fields may come in any order, and a message split into parts that are concatenated merges on
decoding (later fields win, repeated fields append).

``foxglove.FrameTransform`` (foxglove/FrameTransform.proto): 1 timestamp (google.protobuf.Timestamp:
1 seconds, 2 nanos), 2 parent_frame_id, 3 child_frame_id, 4 translation (Vector3: x 1, y 2, z 3, metres),
5 rotation (Quaternion: x 1, y 2, z 3, w 4). ``foxglove.FrameTransforms``: 1 transforms (repeated).
All seven numbers are always written (an explicit 0.0 is valid protobuf), so every transform has the same
layout; the timestamp goes last so that it can be shared by all transforms of a sample.
"""

from __future__ import annotations

import numpy as np

# keys: field number << 3 | wire type
_KEY_TIMESTAMP_SECONDS, _KEY_TIMESTAMP_NANOS = 0x08, 0x10         # varints
TAG_FRAME_TRANSFORMS_TRANSFORMS = 0x0A                              # FrameTransforms.transforms (field 1)
_TAG_TIMESTAMP, _TAG_PARENT, _TAG_CHILD = 0x0A, 0x12, 0x1A          # FrameTransform fields 1, 2, 3
TAG_SCENE_UPDATE_ENTITIES = 0x12                                    # SceneUpdate.entities (field 2)

#: Translation + rotation of one FrameTransform (fields 4 and 5), little-endian doubles.
POSE_WIRE = np.dtype([("t_tr", "u1"), ("l_tr", "u1"),
                      ("k_x", "u1"), ("x", "<f8"), ("k_y", "u1"), ("y", "<f8"), ("k_z", "u1"), ("z", "<f8"),
                      ("t_rot", "u1"), ("l_rot", "u1"),
                      ("k_qx", "u1"), ("qx", "<f8"), ("k_qy", "u1"), ("qy", "<f8"), ("k_qz", "u1"), ("qz", "<f8"),
                      ("k_qw", "u1"), ("qw", "<f8")])
_POSE_TAGS = {"t_tr": 0x22, "l_tr": 27, "k_x": 0x09, "k_y": 0x11, "k_z": 0x19,      # Vector3: 3 x (1 + 8)
              "t_rot": 0x2A, "l_rot": 36, "k_qx": 0x09, "k_qy": 0x11, "k_qz": 0x19, "k_qw": 0x21}   # 4 x 9
POSE_SIZE = POSE_WIRE.itemsize


def varint(n: int) -> bytes:
    """Base-128 varint of a non-negative integer."""
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def len_field(tag: int, payload: bytes) -> bytes:
    """A length-delimited field: key ``tag`` (one byte), the varint length, the payload."""
    return bytes([tag]) + varint(len(payload)) + payload


def timestamp_field(t_ns: int) -> bytes:
    """FrameTransform field 1: the timestamp of ``t_ns`` (>= 0) nanoseconds, both sub-fields written."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return len_field(_TAG_TIMESTAMP, bytes([_KEY_TIMESTAMP_SECONDS]) + varint(sec)
                     + bytes([_KEY_TIMESTAMP_NANOS]) + varint(nsec))


def frame_ids_field(parent: str, child: str) -> bytes:
    """FrameTransform fields 2 and 3: the parent and child frame names."""
    return len_field(_TAG_PARENT, parent.encode()) + len_field(_TAG_CHILD, child.encode())


def pose_fields(p: np.ndarray, q_wxyz: np.ndarray) -> np.ndarray:
    """FrameTransform fields 4 and 5 of many transforms at once.

    Args:
        p: (..., 3) translations, metres.
        q_wxyz: (..., 4) unit quaternions, MuJoCo order w x y z (written in Foxglove's x y z w fields).

    Returns:
        An array (...) of :data:`POSE_WIRE` records; ``.tobytes()`` of a row of N of them is N transforms'
        pose fields back to back, :data:`POSE_SIZE` bytes each.
    """
    rec = np.empty(p.shape[:-1], dtype=POSE_WIRE)
    for name, value in _POSE_TAGS.items():
        rec[name] = value
    rec["x"], rec["y"], rec["z"] = p[..., 0], p[..., 1], p[..., 2]
    rec["qx"], rec["qy"], rec["qz"], rec["qw"] = q_wxyz[..., 1], q_wxyz[..., 2], q_wxyz[..., 3], q_wxyz[..., 0]
    return rec


def frame_transform_entry(frame_ids: bytes, pose: bytes, timestamp: bytes) -> bytes:
    """One FrameTransform as an element of ``FrameTransforms.transforms``; the elements of one message are
    concatenated to make the serialized ``foxglove.FrameTransforms``."""
    payload = frame_ids + pose + timestamp
    return frame_transform_entry_key(len(payload)) + payload


def frame_transform_entry_key(payload_size: int) -> bytes:
    """The key and length that start :func:`frame_transform_entry` for a payload of ``payload_size`` bytes."""
    return bytes([TAG_FRAME_TRANSFORMS_TRANSFORMS]) + varint(payload_size)
