"""Importing a mesh file as an object: ``objects import`` (:func:`import_mesh`).

A ``.ply``, ``.obj`` or ``.stl`` file (a scan of a real product, say) is scaled, repaired and put into the
object frame (:mod:`rig.model.objects.meshio`), decomposed into convex hulls like a generated object
(:data:`rig.model.objects.build.IMPORTED_HULLS`), written as ``objects/<name>/`` and listed in
``objects/imported.toml``. Lengths in metres.

- **Face limit.** A mesh of more than :data:`MAX_IMPORT_FACES` triangles is refused with one line naming the
  limit, before it is read where the file's header gives the count (PLY, binary STL), else right after reading:
  a 1.3-million-face scan took minutes in the repair and the decomposition for nothing the simulation can use
  (the catalogue's objects have 1,000 to 6,000 faces). Decimate it first (e.g. MeshLab's "Quadric Edge
  Collapse Decimation", or Blender's Decimate modifier) to 50,000 faces or fewer.
- **Progress and signals.** Each long step says so on stderr (reading, repairing, the decomposition, every 30 s
  while it runs). CoACD runs in a spawned child process (:func:`rig.model.objects.hulls.convex_decomposition_in_child`),
  so SIGINT, SIGTERM and SIGHUP end the import at once as they end every command (exit 1, ``error: interrupted
  by SIGTERM``); nothing is written before the end.
"""

from __future__ import annotations

import json
import math
import re
import struct
import time
import tomllib
from dataclasses import asdict
from pathlib import Path

import numpy as np
import trimesh

import rig.model.objects.meshio as meshio
from rig.atomic import atomic_write
from rig.errors import InputError, say
from rig.model.objects.build import IMPORTED_HULLS, ObjectInfo, ObjectMesh, object_files
from rig.model.objects.catalog import (
    DEFAULT_FRICTION,
    DEFAULT_MATERIAL,
    DEFAULT_RGB,
    IMPORTED_FILE,
    catalog_entries,
    check_material,
    check_name,
    objects_path,
    read_toml,
)
from rig.model.objects.folder import META_FILE, write_folder
from rig.model.objects.hulls import convex_decomposition_in_child
from rig.model.objects.load import clear_cache

# An imported object taller than this is refused: almost surely a millimetre file read as metres.
MAX_HEIGHT_M = 1.5
# ... and one smaller than this (a metre file scaled by 0.001, or a speck).
MIN_HEIGHT_M = 0.005
#: The most triangles an imported mesh may have (module docstring).
MAX_IMPORT_FACES = 100_000


def header_face_count(path: Path) -> int | None:
    """The face count a mesh file declares before its data: a PLY's ``element face N``, a binary STL's
    triangle count (when the file's size agrees with it); None when the header does not say (OBJ, ASCII STL)."""
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
            size = f.seek(0, 2)
    except OSError:
        return None
    suffix = path.suffix.lower()
    if suffix == ".ply" and head.startswith(b"ply"):
        m = re.search(rb"^element\s+face\s+(\d+)\s*$", head.split(b"end_header", 1)[0], re.MULTILINE)
        return int(m.group(1)) if m else None
    if suffix == ".stl" and len(head) >= 84:
        (n,) = struct.unpack_from("<I", head, 80)
        return n if size == 84 + 50 * n else None
    return None


def _check_face_count(n: int | None, path) -> None:
    if n is not None and n > MAX_IMPORT_FACES:
        raise InputError(f"{path}: {n:,} faces, over the import limit of {MAX_IMPORT_FACES:,}: decimate the mesh "
                         f"first (e.g. MeshLab's Quadric Edge Collapse Decimation) to 50,000 faces or fewer")


def _progress(text: str) -> None:
    say(f"objects import: {text}")


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)          # a TOML basic string
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {v!r} to TOML")


def _imported_toml(entries: list[dict]) -> str:
    lines = ["# Objects added by `objects import` (rig.model.objects.import_mesh): the keys of catalog.toml",
             "# without [shape]; source = \"imported\". An entry named like a catalogue object replaces that",
             "# object's shape and keeps its id; others get ids above the catalogue's."]
    for e in entries:
        lines += ["", "[[object]]"] + [f"{k} = {_toml_value(v)}" for k, v in e.items()]
    return "\n".join(lines) + "\n"


def _check_positive(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{what} {value!r}: expected a number") from None
    if not math.isfinite(v) or v <= 0:
        raise InputError(f"{what} {value!r}: must be a positive number")
    return v


def _read_checked_mesh(path, scale: float):
    """The mesh file read (its face count checked before and after), scaled by ``scale`` and repaired, with the
    repair's report and the object's height (m), refused when implausibly tall or short."""
    _check_face_count(header_face_count(Path(path)), path)
    _progress(f"reading {path}")
    raw = meshio.read_mesh_file(path)
    _check_face_count(len(raw.faces), path)
    raw = trimesh.Trimesh(np.asarray(raw.vertices) * scale, raw.faces, process=False)
    _progress(f"{len(raw.faces):,} faces; repairing")
    mesh, report = meshio.repair_mesh(raw, label=str(path))
    height = float(mesh.bounds[1][2] - mesh.bounds[0][2])
    if height > MAX_HEIGHT_M:
        hint = ("; is the file in millimetres? use --scale 0.001" if scale == 1.0
                else f" after --scale {scale:g}")
        raise InputError(f"{path}: the object is {height:.3g} m tall, over {MAX_HEIGHT_M} m{hint}")
    if height < MIN_HEIGHT_M:
        raise InputError(f"{path}: the object is {height * 1000:.3g} mm tall, under "
                         f"{MIN_HEIGHT_M * 1000:g} mm (check --scale)")
    return mesh, report, height


def _imported_toml_with(imp_path: Path, entry: dict) -> str:
    """The text of ``imported.toml`` with ``entry`` in place of any entry of its name, in id order (checked to
    read back)."""
    imp = [e for e in read_toml(imp_path).get("object", []) if e.get("name") != entry["name"]]
    imp.append(entry)
    imp.sort(key=lambda e: e["id"])
    toml_text = _imported_toml(imp)
    tomllib.loads(toml_text)  # what is written must read back
    return toml_text


def import_mesh(path, name, mass_kg, scale=1.0, force=False, objects_dir=None, material=None) -> dict:
    """Import a mesh file (.ply, .obj, .stl) as a new object ``name`` of ``mass_kg`` kilograms.

    ``material`` is the surface the gripper's pads touch (one of
    :data:`rig.model.objects.catalog.MATERIALS`; default: the replaced object's, else "pp").
    The mesh is scaled by ``scale`` (0.001 for a millimetre file), repaired (:func:`meshio.repair_mesh`), put
    into the object frame with the file's +z as up (:func:`meshio.to_object_frame`), decomposed by CoACD, and
    written like a generated object (``source = "imported"``) with an entry in ``imported.toml`` (a new id
    above the catalogue's, or the catalogue id when ``force`` replaces a catalogue object).
    Everything is checked before anything is written; files go to a temporary folder renamed at the end.
    Raises InputError for a bad file, mass, scale or name, an existing name without ``force``, or an
    object over 1.5 m tall (a millimetre file: use scale 0.001).
    """
    t0 = time.perf_counter()
    d = objects_path(objects_dir)
    name = check_name(name)
    mass = _check_positive(mass_kg, "mass")
    s = _check_positive(1.0 if scale is None else scale, "scale")
    if material is not None:
        material = check_material(material)
    entries = catalog_entries(d)
    existing = {e["name"]: e for e in entries}
    if (name in existing or (d / name).exists()) and not force:
        raise InputError(f"object {name!r} already exists (use --force to replace it)")
    mesh, report, height = _read_checked_mesh(path, s)
    V, obj_T_file = meshio.to_object_frame(np.asarray(mesh.vertices))
    F = np.asarray(mesh.faces, np.int32)
    if name in existing:
        obj_id = existing[name]["id"]
        prev = existing[name]
    else:
        obj_id = max([e["id"] for e in entries] + [20]) + 1     # above the dataset's 20 ids (facts §2)
        prev = {}
    _progress(f"decomposing {len(F):,} faces into convex hulls (CoACD)")
    hulls = convex_decomposition_in_child(
        V, F, IMPORTED_HULLS, progress=lambda t: _progress(f"still decomposing ({t:.0f} s)"))
    _progress(f"{len(hulls)} hulls; writing {name}")
    colors = prev.get("colors", {"body": list(DEFAULT_RGB)})
    friction = prev.get("friction", list(DEFAULT_FRICTION))
    if material is None:     # a replaced catalogue object keeps its material, like its colours and friction
        material = prev.get("material", DEFAULT_MATERIAL)
    provenance = {"source_file": Path(path).name, "scale": s, "obj_T_file": obj_T_file.tolist(),
                  "repair": asdict(report)}
    files = object_files(ObjectMesh(V, F, np.zeros(len(F), np.int32), ["body"]), hulls,
                         ObjectInfo(name=name, obj_id=obj_id, source="imported", mass_kg=mass, material=material,
                                    colors={"body": colors.get("body", DEFAULT_RGB)}, settings=IMPORTED_HULLS,
                                    provenance=provenance))
    # the new imported.toml, prepared before anything is written
    imp_path = d / IMPORTED_FILE
    toml_text = _imported_toml_with(imp_path, {
        "id": obj_id, "name": name, "mass_kg": mass, "height_m": round(height, 6), "source": "imported",
        "source_file": Path(path).name, "scale": s, "material": material, "friction": [float(x) for x in friction],
        "colors": {"body": [float(c) for c in colors.get("body", DEFAULT_RGB)]}})
    write_folder(d / name, files)
    atomic_write(imp_path, toml_text)
    clear_cache()
    meta = json.loads(files[META_FILE])
    return {"name": name, "id": obj_id, "source": "imported", "height_m": meta["height_m"],
            "mass_kg": mass, "material": material, "volume_m3": meta["volume_m3"], "hulls": meta["hulls"],
            "faces": meta["faces"],
            "hausdorff_mm": meta["hull_protrusion_mm"], "gap_mm": meta["hull_gap_mm"],
            "repair": asdict(report), "build_s": round(time.perf_counter() - t0, 3)}
