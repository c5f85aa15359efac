"""The one way episode files are opened and their chunks decompressed: bounded by what the rig can write.

Every reader of episode files (``replay``, ``check`` and ``check --quick``, ``run --resume``, ``export``,
``study``) opens the file with :func:`open_episode_file` (its bytes: :func:`read_episode_bytes`) and gets the
records inside a chunk from :func:`chunk_records`. A file that is not a regular file (a FIFO, a device, a
directory), is larger than any episode file the rig writes, or holds a chunk that would decompress to more than
the rig's largest chunk is refused with :class:`rig.errors.InputError` naming the file, before anything is
read or decompressed: the refusal takes milliseconds, whatever the file claims.

**The bounds** follow from what the rig writes (:mod:`rig.io.mcap_writer`, :mod:`rig.io.episode_messages`) at
the extremes the configuration admits (:mod:`rig.config`), with a margin:

- the largest message (:data:`MAX_MESSAGE_BYTES`): the candidates (``candidates.n_candidates`` up to 100000
  of them, one scene entity each: 420 bytes measured, :data:`CANDIDATE_BYTES` allowed), the colour image at the
  largest camera (``camera.width_px`` x ``camera.height_px`` up to 1920 x 1080, 3 bytes a pixel raw) or the
  ``/scene`` geometry (the robot and one object's visual meshes: 117 kB measured, :data:`SCENE_BYTES` allowed);
- the largest chunk (:data:`MAX_CHUNK_BYTES`, uncompressed): the writer closes a chunk once it holds its
  target of :data:`WRITER_CHUNK_BYTES` (4 MiB), so a chunk holds at most that plus one message;
- the largest file (:data:`MAX_FILE_BYTES`, on disk and uncompressed alike): one of each scan message at the
  largest camera (colour, depth, the viewer's cloud), the largest candidates and scene, and the frame tree
  (``/tf`` at 30 Hz of sim time, 1.7 kB a sample measured, :data:`TF_SAMPLE_BYTES` allowed) for
  :data:`MAX_EPISODE_SIM_S` of sim time (a default episode lasts 6 s), rounded up to a power of two: 512 MiB.
"""

from __future__ import annotations

import io
import os
import stat
import zlib
from dataclasses import fields
from pathlib import Path
from typing import BinaryIO

import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, McapRecord, Message, Schema

from rig.config import CameraConfig, CandidateConfig
from rig.errors import InputError

__all__ = ["MAX_CHUNK_BYTES", "MAX_FILE_BYTES", "MAX_MESSAGE_BYTES", "chunk_records", "open_episode_file",
           "read_episode_bytes"]


def _hi(cls, name: str) -> int:
    return int(next(f for f in fields(cls) if f.name == name).metadata["hi"])


#: The episode writer's chunk target (:func:`rig.io.mcap_writer._writer_options`).
WRITER_CHUNK_BYTES = 4 * 1024 * 1024
#: The largest image, pixels (the configuration's largest camera).
MAX_IMAGE_PIXELS = _hi(CameraConfig, "width_px") * _hi(CameraConfig, "height_px")
#: One candidate's scene entity on ``/grasp/candidates``, bytes allowed (420 measured).
CANDIDATE_BYTES = 1024
#: The ``/scene`` message, bytes allowed (117 kB measured with the catalogue's objects).
SCENE_BYTES = 64 * 1024 * 1024
#: One ``/tf`` sample, bytes allowed (1.7 kB measured).
TF_SAMPLE_BYTES = 2048
#: The longest episode the bounds allow for, seconds of sim time (a default episode lasts about 6 s).
MAX_EPISODE_SIM_S = 3600.0
#: The largest message of an episode file, bytes.
MAX_MESSAGE_BYTES = max(_hi(CandidateConfig, "n_candidates") * CANDIDATE_BYTES, 3 * MAX_IMAGE_PIXELS, SCENE_BYTES)
#: The largest chunk of an episode file, uncompressed bytes.
MAX_CHUNK_BYTES = WRITER_CHUNK_BYTES + MAX_MESSAGE_BYTES
_LARGEST_CONTENT = (MAX_MESSAGE_BYTES + SCENE_BYTES + (3 + 2 + 2) * MAX_IMAGE_PIXELS
                    + int(30 * MAX_EPISODE_SIM_S) * TF_SAMPLE_BYTES)
#: The largest episode file, bytes on disk and uncompressed (a power of two above the largest content).
MAX_FILE_BYTES = 1 << (_LARGEST_CONTENT - 1).bit_length()


class ChunkError(ValueError):
    """A chunk beyond the bounds, or one that does not decompress to what it declares."""


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device")):
        if test(mode):
            return name
    return "not a regular file"


def _check_stat(st: os.stat_result, p: Path) -> None:
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{p}: not a regular file ({_kind(st.st_mode)}), not an episode file")
    if st.st_size > MAX_FILE_BYTES:
        raise InputError(f"{p}: {st.st_size} bytes, larger than any episode file the rig writes "
                         f"({MAX_FILE_BYTES} bytes at most)")


def open_episode_file(path) -> BinaryIO:
    """The episode file ``path`` opened for reading (binary; the caller closes it), opened only if it is a
    regular file of at most :data:`MAX_FILE_BYTES` bytes: checked by ``stat`` before it is opened and again on
    the open file, which is opened non-blocking (a FIFO put in its place meanwhile cannot block the open).
    InputError otherwise, or if it cannot be opened."""
    p = Path(path)
    try:
        _check_stat(os.stat(p), p)
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror})") from None
    f = os.fdopen(fd, "rb")
    try:
        _check_stat(os.fstat(f.fileno()), p)
    except BaseException:
        f.close()
        raise
    return f


def read_episode_bytes(path) -> bytes:
    """The bytes of the episode file ``path`` (:func:`open_episode_file`: a regular file of plausible size).
    InputError if it is none or cannot be read."""
    p = Path(path)
    with open_episode_file(p) as f:
        try:
            data = f.read(MAX_FILE_BYTES + 1)
        except OSError as e:
            raise InputError(f"{p}: cannot read ({e.strerror})") from None
    if len(data) > MAX_FILE_BYTES:
        raise InputError(f"{p}: larger than any episode file the rig writes ({MAX_FILE_BYTES} bytes at most)")
    return data


def _zstd_bounded(data: bytes, limit: int) -> bytes:
    """Decompress a zstd chunk into a buffer of at most ``limit + 1`` bytes: more than ``limit`` bytes out means
    the chunk holds more than it declares (the frame's own content size, which a file can forge, is not used)."""
    with zstandard.ZstdDecompressor().stream_reader(io.BytesIO(data), read_across_frames=True) as r:
        out = r.read(limit + 1)
        while len(out) <= limit:
            piece = r.read(limit + 1 - len(out))
            if not piece:
                break
            out += piece
    return out


def chunk_payload(chunk: Chunk) -> bytes:
    """The uncompressed records of ``chunk``: refused (:class:`ChunkError`) when its declared size exceeds
    :data:`MAX_CHUNK_BYTES`, when it decompresses to more or other than it declares, or when its CRC fails.
    Never decompresses more than the declared size plus one byte."""
    declared = chunk.uncompressed_size
    if declared > MAX_CHUNK_BYTES:
        raise ChunkError(f"a chunk declares {declared} uncompressed bytes, more than the rig's largest chunk "
                         f"({MAX_CHUNK_BYTES} bytes)")
    if chunk.compression == "zstd":
        data = _zstd_bounded(chunk.data, declared)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ChunkError(f"chunk compression {chunk.compression!r}: the rig writes zstd")
    if len(data) > declared:
        raise ChunkError(f"a chunk decompresses to more than the {declared} bytes it declares")
    if len(data) < declared:
        raise ChunkError(f"a chunk decompresses to {len(data)} bytes, not the {declared} it declares")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ChunkError("chunk CRC mismatch")
    return data


def chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The schema, channel and message records of ``chunk`` (:func:`chunk_payload`; other records skipped)."""
    data = chunk_payload(chunk)
    stream = ReadDataStream(io.BytesIO(data))
    records: list[McapRecord] = []
    try:
        _parse_into(records, stream, len(data))
    except EOFError:
        raise ChunkError("a record in a chunk runs past the chunk's end") from None
    return records


def _parse_into(records: list, stream: ReadDataStream, size: int) -> None:
    while stream.count < size:
        if stream.count + 9 > size:
            raise ChunkError("a record header in a chunk runs past the chunk's end")
        opcode, length = stream.read1(), stream.read8()
        if stream.count + length > size:
            raise ChunkError("a record in a chunk runs past the chunk's end")
        if opcode == Opcode.CHANNEL:
            records.append(Channel.read(stream))
        elif opcode == Opcode.MESSAGE:
            records.append(Message.read(stream, length))
        elif opcode == Opcode.SCHEMA:
            records.append(Schema.read(stream))
        else:
            stream.read(length)
