"""Loading a built object from its folder: :func:`load_object`, cached per process (:func:`clear_cache`).

The committed files (:mod:`rig.model.objects.folder`) give the meshes, hulls and mass properties; the
catalogue entry gives the id, mass, material, friction and colours (a changed mass scales the stored inertia). The
arrays of a loaded :class:`~rig.model.objects.model.ObjectModel` are read-only: every caller shares them.
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

import rig.model.objects.meshio as meshio
from rig.errors import InputError
from rig.model.objects.catalog import DEFAULT_RGB, find_entry, objects_path, resolve_objects
from rig.model.objects.folder import HULLS_FILE, META_FILE, VISUAL_FILE, read_hulls
from rig.model.objects.model import ObjectModel


@functools.cache
def _load(name: str, objects_dir: str) -> ObjectModel:
    d = Path(objects_dir)
    entry = find_entry(name, d)
    folder = d / name
    if not (folder / META_FILE).is_file():
        raise InputError(f"object {name!r} has no files in {folder} (run `objects build {name}`)")
    meta = json.loads((folder / META_FILE).read_text())
    V, F, rgb = meshio.read_ply(folder / VISUAL_FILE)
    hulls = read_hulls(folder / HULLS_FILE)
    part_names = tuple(meta.get("parts", ["body"]))
    pid = np.zeros(len(F), np.int32)
    if rgb is not None:
        for k, c in enumerate(meta.get("part_rgb_u8", [])):
            pid[np.all(rgb == np.array(c, np.uint8), axis=1)] = k
    colors = entry["colors"]
    part_rgba = tuple(tuple(colors.get(p, colors.get("body", DEFAULT_RGB))) + (1.0,) for p in part_names)
    mass = entry["mass_kg"]
    inertia = np.array(meta["inertia_kgm2"], float) * (mass / meta["mass_kg"])
    for arr in (V, F, pid, inertia):
        arr.setflags(write=False)
    com = np.array(meta["com_m"], float)
    com.setflags(write=False)
    for v, f in hulls:
        v.setflags(write=False)
        f.setflags(write=False)
    return ObjectModel(
        name=name, id=entry["id"], height_m=float(meta["height_m"]), mass_kg=mass, source=entry["source"],
        visual_vertices=V, visual_faces=F, hulls=hulls, com_m=com, inertia_kgm2=inertia,
        friction=tuple(entry["friction"]), rgba=part_rgba[0],
        extra={"meta": meta, "kind": entry.get("shape", {}).get("kind", "imported")},
        visual_face_part=pid, part_names=part_names, part_rgba=part_rgba, material=entry["material"])


def load_object(name: str, objects_dir=None) -> ObjectModel:
    """The object ``name`` (or its id as a string) from its committed files; cached per process."""
    names = resolve_objects(str(name), objects_dir)
    if len(names) != 1:
        raise InputError(f"object {name!r}: expected one object")
    return _load(names[0], str(objects_path(objects_dir).resolve()))


def clear_cache() -> None:
    """Forget loaded objects (after a build or an import in this process)."""
    _load.cache_clear()
