"""The checks of a whole MCAP file that the Python ``mcap`` reader skips: the magic at both ends, every
attachment's CRC and the summary-section CRC in the footer (MCAP spec, https://mcap.dev/spec).

The chunk CRCs and the data-section CRC are checked by ``mcap.stream_reader.StreamReader(validate_crcs=True)``
(:mod:`rig.io.mcap_reader`). Every failure raises :class:`rig.errors.InputError` naming the file.
"""

from __future__ import annotations

import struct
import zlib

from rig.errors import InputError

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER = 0x02
_OP_ATTACHMENT = 0x09
_RECORD_PREFIX = 9          # opcode (1 byte) + record length (8 bytes)


def _u32(b: bytes, at: int) -> int:
    return struct.unpack_from("<I", b, at)[0]


def _u64(b: bytes, at: int) -> int:
    return struct.unpack_from("<Q", b, at)[0]


def _attachment_crc_at(content: bytes) -> int:
    """Offset of the CRC field inside an Attachment record's content."""
    at = 16                                          # log_time, create_time
    for _ in range(2):                               # name, media_type
        at += 4 + _u32(content, at)
    return at + 8 + _u64(content, at)                # data length, data


def check_record_crcs(data: bytes, where: str = "file") -> None:
    """Check the attachment CRCs and the footer's summary CRC of a whole MCAP file in memory.

    Walks the top-level records between the two magics. A record running past the end means the file
    was cut short. CRC fields that are 0 mean "not computed" (MCAP spec) and are not checked.
    """
    end = len(data) - len(MCAP_MAGIC)
    pos = len(MCAP_MAGIC)
    while pos < end:
        if pos + _RECORD_PREFIX > end:
            raise InputError(f"{where}: truncated MCAP file (record header at byte {pos})")
        op, length = data[pos], _u64(data, pos + 1)
        start, stop = pos + _RECORD_PREFIX, pos + _RECORD_PREFIX + length
        if stop > end:
            raise InputError(f"{where}: truncated MCAP file (record at byte {pos} runs past the end)")
        content = data[start:stop]
        try:
            if op == _OP_ATTACHMENT:
                at = _attachment_crc_at(content)
                stored = _u32(content, at)
                if stored and stored != zlib.crc32(content[:at]):
                    raise InputError(f"{where}: corrupt MCAP file (attachment CRC mismatch at byte {pos})")
            elif op == _OP_FOOTER:
                summary_start, stored = _u64(content, 0), _u32(content, 16)
                if stored and summary_start:
                    if zlib.crc32(data[summary_start:start + 16]) != stored:
                        raise InputError(f"{where}: corrupt MCAP file (summary CRC mismatch)")
                if stop != end:
                    raise InputError(f"{where}: corrupt MCAP file (data after the footer)")
        except struct.error:
            raise InputError(f"{where}: corrupt MCAP file (malformed record at byte {pos})") from None
        pos = stop


def check_whole_file(data: bytes, where: str = "file") -> None:
    """Check a whole MCAP file in memory: both magics ("not an MCAP file" / "truncated"), then
    :func:`check_record_crcs`."""
    if not data.startswith(MCAP_MAGIC):
        raise InputError(f"{where}: not an MCAP file")
    if len(data) < 2 * len(MCAP_MAGIC) or not data.endswith(MCAP_MAGIC):
        raise InputError(f"{where}: truncated MCAP file (no closing magic)")
    check_record_crcs(data, where)
