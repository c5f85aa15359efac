"""Building an object folder: the CoACD settings, the folder's files from a mesh, ``objects build``.

:func:`object_files` turns a visual mesh in the object frame (metres), its colour parts and its convex hulls
into the bytes of ``visual.ply``, ``hulls.npz`` and ``meta.json`` (:mod:`rig.model.objects.folder`), with
the mass properties of the solid and the measured hull fit; :func:`build_object` regenerates one catalogue
object (its recipe, or the stored mesh of an imported one) and :func:`build_objects` a selection.
Deterministic: the recipes have no randomness and CoACD runs with a fixed seed, so a rebuild gives the
committed files byte for byte.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import asdict, dataclass

import numpy as np
import trimesh

import rig.model.objects.meshio as meshio
from rig.model.objects.catalog import DEFAULT_RGB, catalog_entries, objects_path, resolve_objects
from rig.model.objects.folder import HULLS_FILE, META_FILE, VISUAL_FILE, hulls_npz_bytes, read_meta, write_folder
from rig.model.objects.hulls import HullSettings, convex_decomposition, hull_fit_mm
from rig.model.objects.load import clear_cache
from rig.model.objects.model import mass_properties
from rig.model.objects.recipes import generate_shape

# Collision hulls of the generated shapes (see HullSettings for the meaning of each field): CoACD
# concavity threshold 0.025 (relative to the bounding box; an object may set its own `hull_threshold` in the
# catalogue), at most 16 hulls, no hull decimation, vertices welded within 1.5 mm, seed 0.
GENERATED_HULLS = HullSettings()
# Imported meshes may be non-manifold scans: CoACD remeshes them first ("auto").
IMPORTED_HULLS = HullSettings(preprocess="auto")
# Samples per object for the hull-fit figures written to meta.json.
FIT_SAMPLES = 4000


def _u8(rgb) -> list[int]:
    return [int(round(255 * float(c))) for c in rgb]


@dataclass(frozen=True)
class ObjectMesh:
    """A visual mesh in the object frame: ``V`` (n, 3) metres, ``F`` (m, 3), ``pid`` (m,) each face's index into
    ``part_names``."""

    V: np.ndarray
    F: np.ndarray
    pid: np.ndarray
    part_names: list[str]


@dataclass(frozen=True)
class ObjectInfo:
    """What meta.json says of an object besides its mesh: name, id, source (``measured`` / ``estimated`` /
    ``imported``), mass (kg), material, ``colors`` ``{part: [r, g, b] in 0..1}``, the CoACD ``settings`` and the
    ``provenance`` (the recipe, or the source file of an import)."""

    name: str
    obj_id: int
    source: str
    mass_kg: float
    material: str
    colors: dict
    settings: HullSettings
    provenance: dict


def object_files(mesh_in: ObjectMesh, hulls: list, info: ObjectInfo) -> dict[str, bytes]:
    """The three files of an object folder, as bytes, and nothing written yet.

    ``hulls`` ``[(V_i, F_i), ...]`` in the frame of ``mesh_in``; ``info`` goes into meta.json.
    """
    V, F, pid, part_names = mesh_in.V, mesh_in.F, mesh_in.pid, mesh_in.part_names
    colors, mass_kg, settings = info.colors, info.mass_kg, info.settings
    mesh = trimesh.Trimesh(V, F, process=False)
    com, inertia = mass_properties(V, F, mass_kg)
    protrusion_mm, gap_mm = hull_fit_mm(hulls, V, F, n_samples=FIT_SAMPLES, seed=0)
    part_rgb = [_u8(colors.get(p, DEFAULT_RGB)) for p in part_names]
    # distinct face colours per part, so the PLY alone tells the parts apart
    seen: set = set()
    for k, c in enumerate(part_rgb):
        while tuple(c) in seen:
            c = [min(255, c[0] + 1), c[1], c[2]]
        part_rgb[k] = c
        seen.add(tuple(c))
    face_rgb = np.array(part_rgb, np.uint8)[pid]
    ext = (V.max(axis=0) - V.min(axis=0)).tolist()
    meta = {
        "name": info.name, "id": int(info.obj_id), "source": info.source,
        "height_m": round(float(V[:, 2].max() - V[:, 2].min()), 6),
        "extents_m": [round(x, 6) for x in ext],
        "volume_m3": float(mesh.volume), "mass_kg": float(mass_kg), "material": info.material,
        "com_m": [float(x) for x in com], "inertia_kgm2": [[float(x) for x in row] for row in inertia],
        "vertices": int(len(V)), "faces": int(len(F)), "watertight": bool(mesh.is_watertight),
        "parts": list(part_names), "part_rgb_u8": part_rgb,
        "hulls": len(hulls), "hull_vertices": int(sum(len(v) for v, _ in hulls)),
        "hull_protrusion_mm": round(protrusion_mm, 3), "hull_gap_mm": round(gap_mm, 3),
        "hull_fit_samples": FIT_SAMPLES,
        "coacd": asdict(settings),
        **info.provenance,
    }
    return {VISUAL_FILE: meshio.ply_bytes(V, F, face_rgb), HULLS_FILE: hulls_npz_bytes(hulls),
            META_FILE: (json.dumps(meta, indent=1) + "\n").encode()}


def build_object(entry: dict, objects_dir=None) -> dict:
    """Regenerate one object's files (recipe, or the stored mesh of an imported one) and return its stats."""
    t0 = time.perf_counter()
    d = objects_path(objects_dir)
    if entry["source"] == "imported":
        V, F, _rgb = meshio.read_ply(d / entry["name"] / VISUAL_FILE)
        pid, part_names = np.zeros(len(F), np.int32), ["body"]
        settings = IMPORTED_HULLS
        old = read_meta(d / entry["name"]) or {}
        provenance = {k: old[k] for k in ("source_file", "scale", "obj_T_file", "repair") if k in old}
    else:
        V, F, pid, part_names = generate_shape(entry)
        settings = GENERATED_HULLS
        if "hull_threshold" in entry:
            settings = dataclasses.replace(settings, threshold=float(entry["hull_threshold"]))
        provenance = {"recipe": entry["shape"]["kind"], "height_source": entry.get("height_source", "")}
    hulls = convex_decomposition(V, F, settings)
    files = object_files(ObjectMesh(V, F, pid, part_names), hulls,
                         ObjectInfo(name=entry["name"], obj_id=entry["id"], source=entry["source"],
                                    mass_kg=entry["mass_kg"], material=entry["material"], colors=entry["colors"],
                                    settings=settings, provenance=provenance))
    write_folder(d / entry["name"], files)
    clear_cache()
    meta = json.loads(files[META_FILE])
    return {"name": entry["name"], "id": entry["id"], "build_s": round(time.perf_counter() - t0, 3),
            "hulls": meta["hulls"], "faces": meta["faces"], "hausdorff_mm": meta["hull_protrusion_mm"],
            "gap_mm": meta["hull_gap_mm"], "height_m": meta["height_m"], "volume_m3": meta["volume_m3"]}


def build_objects(names: list[str] | None = None, objects_dir=None) -> list[dict]:
    """Regenerate objects (all when ``names`` is None; names or ids accepted) into ``objects_dir/<name>/``.

    Deterministic: the recipes have no randomness and CoACD runs with a fixed seed. Returns per object
    ``{name, build_s, hulls, faces, hausdorff_mm, gap_mm, ...}`` (``hausdorff_mm`` = hull protrusion, see
    :func:`rig.model.objects.hulls.hull_fit_mm`).
    """
    if names is None:
        wanted = [e["name"] for e in catalog_entries(objects_dir)]
    else:
        if isinstance(names, str):
            names = [names]
        wanted = resolve_objects(",".join(str(n) for n in names), objects_dir) if names else []
    entries = {e["name"]: e for e in catalog_entries(objects_dir)}
    return [build_object(entries[n], objects_dir) for n in wanted]

