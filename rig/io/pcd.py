"""PCD v0.7 point-cloud files (PCL's format; the real dataset's ``point_clouds/<object_id>/<attempt>.pcd``,
facts §2): :func:`read_pcd` and :func:`write_pcd`, on top of ``pypcd4``.

Reading takes ``DATA ascii``, ``binary`` and ``binary_compressed`` (LZF, decoded in C by ``pypcd4``'s codec),
any fields, with colours from a packed ``rgb`` / ``rgba`` field (float or unsigned, PCL's 0x00RRGGBB layout in
the low 24 bits) and normals from ``normal_x normal_y normal_z``. Two parts stay ours because ``pypcd4`` reads
them less well: the header (``COUNT`` is optional in the format and a header may have more lines than the
usual ten) and ``DATA ascii``, where PCL prints a packed float colour as its unsigned integer, alpha byte
included (``pcd_io.cpp``), which a float32 column cannot hold exactly, and values may be separated by any
whitespace.

Writing gives what PCL, Open3D and the dataset's loaders read: ``x y z`` float32, metres, optional packed
``rgb`` (PCL's float layout in ``DATA binary``; the packed integer, typed ``U``, in ``DATA ascii``) and
optional ``normal_x normal_y normal_z`` float32; ``DATA binary`` by default. ``DATA ascii`` prints floats with
10 decimals (``pypcd4``'s format).
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pypcd4 import Encoding, MetaData, PointCloud

from rig.atomic import atomic_path
from rig.errors import InputError
from rig.sensing.cloud import as_points

_PACKED_COLOUR_FIELDS = ("rgb", "rgba")
_NORMAL_FIELDS = ("normal_x", "normal_y", "normal_z")


@dataclass(frozen=True)
class PcdData:
    """A PCD file's cloud: ``points`` (N, 3) float64, ``colors`` (N, 3) uint8 or None, ``normals`` (N, 3) or
    None, and every field by name in ``fields`` (arrays of shape (N,) or (N, count))."""

    points: np.ndarray
    colors: np.ndarray | None
    normals: np.ndarray | None
    fields: dict[str, np.ndarray]
    width: int
    height: int


def _header(raw: bytes, p: Path) -> tuple[MetaData, bytes]:
    """The header as a validated ``pypcd4.MetaData`` and the data after the ``DATA`` line.

    Fields named ``_`` (padding) are renamed ``_pad<i>`` and left out of :attr:`PcdData.fields`.
    """
    header: dict[str, list[str]] = {}
    pos = 0
    while True:
        end = raw.find(b"\n", pos)
        if end < 0:
            raise InputError(f"{p}: PCD header has no DATA line")
        line = raw[pos:end].decode("ascii", errors="replace").strip()
        pos = end + 1
        if not line or line.startswith("#"):
            continue
        key, *vals = line.split()
        header[key.upper()] = vals
        if key.upper() == "DATA":
            break
    try:
        names = [n if n != "_" else f"_pad{i}" for i, n in enumerate(header["FIELDS"])]
        width = int(header["WIDTH"][0])
        height = int(header.get("HEIGHT", ["1"])[0])
        # the file's words, validated by pydantic (TYPE one of F U I, DATA an Encoding, ...)
        values: dict[str, Any] = {
            "fields": tuple(names), "size": tuple(int(v) for v in header["SIZE"]),
            "type": tuple(v.upper() for v in header["TYPE"]),
            "count": tuple(int(v) for v in header.get("COUNT", ["1"] * len(names))),
            "width": width, "height": height, "points": int(header.get("POINTS", [str(width * height)])[0]),
            "data": header["DATA"][0].lower()}
        meta = MetaData(**values)
    except (KeyError, ValueError, IndexError) as e:       # pydantic's ValidationError is a ValueError
        raise InputError(f"{p}: malformed PCD header ({e})") from None
    if not (len(meta.fields) == len(meta.size) == len(meta.type) == len(meta.count)):
        raise InputError(f"{p}: PCD header FIELDS/SIZE/TYPE/COUNT lengths differ")
    try:
        meta.build_dtype()
    except KeyError as e:
        raise InputError(f"{p}: unsupported PCD field type {e}") from None
    except ValueError as e:                               # e.g. a field name twice
        raise InputError(f"{p}: malformed PCD header ({e})") from None
    return meta, raw[pos:]


def _numpy_type(meta: MetaData, i: int) -> np.dtype:
    """The numpy type of field ``i`` (``pypcd4``'s mapping of TYPE and SIZE)."""
    name = meta.fields[i] if meta.count[i] == 1 else f"{meta.fields[i]}__0000"
    return meta.build_dtype()[name]


def _ascii_fields(body: bytes, meta: MetaData, p: Path) -> dict[str, np.ndarray]:
    """The fields of ``DATA ascii``: whitespace-separated values, read as float64 (exact for the integers
    up to 2^32 that PCL prints for packed colours), then cast to each field's type."""
    npts, ncol = meta.points, sum(meta.count)
    tokens = body.decode("ascii", errors="replace").split()
    if len(tokens) < npts * ncol:
        raise InputError(f"{p}: PCD ascii data has {len(tokens)} values, expected {npts} x {ncol}")
    try:
        table = np.array(tokens[:npts * ncol], dtype=np.float64).reshape(npts, ncol)
    except ValueError as e:
        raise InputError(f"{p}: PCD ascii data is not numeric ({e})") from None
    out: dict[str, np.ndarray] = {}
    col = 0
    for i, (name, c) in enumerate(zip(meta.fields, meta.count)):
        vals = table[:, col:col + c]
        col += c
        if name in _PACKED_COLOUR_FIELDS and meta.type[i] == "F":
            # PCL prints a packed float colour as its integer; others print the float itself, whose value is
            # then below 1e-37 (exponent bits all but zero). Accept both.
            f = vals.reshape(-1)
            as_int = (f >= 1.0) | (f == 0.0)
            bits = np.where(as_int, np.clip(f, 0, 2**32 - 1), 0).astype(np.uint32)
            bits[~as_int] = f[~as_int].astype(np.float32).view(np.uint32)
            v = bits.view(np.float32).astype(_numpy_type(meta, i))
        else:
            v = vals.astype(_numpy_type(meta, i))
        out[name] = v.reshape(npts, c) if c > 1 else v.reshape(npts)
    return out


def _binary_fields(body: bytes, meta: MetaData, p: Path) -> dict[str, np.ndarray]:
    """The fields of ``DATA binary`` / ``binary_compressed``, decoded by ``pypcd4`` (fields with a count
    above 1 come back as ``<name>__0000``, ... and are joined into (N, count) arrays)."""
    try:
        # pypcd4 annotates a BufferedReader; it only iterates, reads and seeks, which a BytesIO does
        data = PointCloud.from_fileobj(io.BytesIO(meta.compose_header().encode("ascii") + body)  # type: ignore[arg-type]
                                       ).pc_data
    except Exception as e:      # short data, an LZF stream that does not decode, ...
        raise InputError(f"{p}: PCD {meta.data.value} data is corrupt or truncated ({type(e).__name__}: {e})") \
            from None
    if len(data) != meta.points:
        raise InputError(f"{p}: PCD {meta.data.value} data holds {len(data)} points, the header {meta.points}")
    out: dict[str, np.ndarray] = {}
    for name, c in zip(meta.fields, meta.count):
        if c == 1:
            out[name] = np.array(data[name])
        else:
            out[name] = np.stack([data[f"{name}__{k:04d}"] for k in range(c)], axis=1)
    return out


def read_pcd(path: str | os.PathLike) -> PcdData:
    """Read a PCD v0.7 file (``DATA ascii``, ``binary`` or ``binary_compressed``).

    Colours come from a packed ``rgb`` / ``rgba`` field (float or unsigned, PCL's 0x00RRGGBB layout).
    Raises InputError naming the file for a file that cannot be read, a malformed header or data.
    """
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as e:
        raise InputError(f"cannot read point cloud {p}: {e.strerror}") from None
    meta, body = _header(raw, p)
    if meta.points == 0:
        fields = {n: np.zeros((0, c) if c > 1 else 0, _numpy_type(meta, i))
                  for i, (n, c) in enumerate(zip(meta.fields, meta.count))}
    elif meta.data == Encoding.ASCII:
        fields = _ascii_fields(body, meta, p)
    elif meta.data in (Encoding.BINARY, Encoding.BINARY_COMPRESSED):
        fields = _binary_fields(body, meta, p)
    else:
        raise InputError(f"{p}: unknown PCD DATA mode {meta.data.value!r}")
    fields = {n: v for n, v in fields.items() if not n.startswith("_pad")}
    for axis in ("x", "y", "z"):
        if axis not in fields:
            raise InputError(f"{p}: PCD file has no field {axis!r}")
    points = np.stack([fields[a].astype(np.float64) for a in ("x", "y", "z")], axis=1)
    colors = None
    for cname in _PACKED_COLOUR_FIELDS:
        if cname in fields:
            v = fields[cname]
            packed = v.astype(np.float32).view(np.uint32) if v.dtype.kind == "f" else v.astype(np.uint32)
            colors = np.stack([(packed >> 16) & 0xFF, (packed >> 8) & 0xFF, packed & 0xFF], axis=1).astype(np.uint8)
            break
    normals = None
    if all(k in fields for k in _NORMAL_FIELDS):
        normals = np.stack([fields[k].astype(np.float64) for k in _NORMAL_FIELDS], 1)
    return PcdData(points=points, colors=colors, normals=normals, fields=fields, width=meta.width,
                   height=meta.height)


def write_pcd(path: str | os.PathLike, points: Any, colors: Any = None, normals: Any = None,
              binary: bool = True) -> None:
    """Write a PCD v0.7 file: ``x y z`` float32 (metres), optional packed ``rgb`` ((N, 3) uint8 colours) and
    optional normals ((N, 3)).

    ``binary`` selects ``DATA binary`` (default) or ``DATA ascii``. The file is written atomically
    (:mod:`rig.atomic`): a file with the final name is always whole.
    """
    pts = as_points(points)
    n = pts.shape[0]
    columns, names = [pts[:, 0], pts[:, 1], pts[:, 2]], ["x", "y", "z"]
    types: list[type[np.generic]] = [np.float32] * 3
    if colors is not None:
        cols = np.asarray(colors).reshape(-1, 3)
        if cols.shape[0] != n:
            raise InputError(f"colors of shape {np.asarray(colors).shape}: expected ({n}, 3)")
        c = cols.astype(np.uint32)
        packed = ((c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]).astype(np.uint32)
        # binary: PCL's packed float; ascii: the packed integer, typed U so that any reader takes it as is
        columns.append(packed.view(np.float32) if binary else packed)
        names.append("rgb")
        types.append(np.float32 if binary else np.uint32)
    if normals is not None:
        nrm = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
        if nrm.shape[0] != n:
            raise InputError(f"normals of shape {np.asarray(normals).shape}: expected ({n}, 3)")
        columns += [nrm[:, 0], nrm[:, 1], nrm[:, 2]]
        names += list(_NORMAL_FIELDS)
        types += [np.float32] * 3
    cloud = PointCloud.from_points(columns, names, types)
    with atomic_path(path) as tmp:
        cloud.save(tmp, encoding=Encoding.BINARY if binary else Encoding.ASCII)
