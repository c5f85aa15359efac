"""The ``/scene`` entities of an episode file: the MuJoCo model's visual geometry, one entity per body.

Each entity has ``id`` = ``frame_id`` = the body's frame name (:func:`frame_names`) and is frame-locked to it,
so Foxglove moves it with the body's ``/tf`` transform. The entities are serialized once per model (cached by
the model's content: the same rig is written every episode) and stamped per file by
:meth:`SceneGeometry.scene_update`. Geom poses are relative to their body, metres; geom quaternions are MuJoCo
order w x y z (written x y z w by :func:`rig.io.messages.pose`).
"""

from __future__ import annotations

import hashlib
from collections import OrderedDict
from dataclasses import dataclass
from typing import TypedDict

import mujoco
import numpy as np
from foxglove.messages import (
    CubePrimitive,
    CylinderPrimitive,
    KeyValuePair,
    Point3,
    SceneEntity,
    SpherePrimitive,
    TriangleListPrimitive,
    Vector3,
)

from rig.frames import quat_rotate_wxyz
from rig.io.messages import color, pose, stamp
from rig.io.wire import TAG_SCENE_UPDATE_ENTITIES, len_field


def frame_names(model: mujoco.MjModel) -> list[str]:
    """Frame name of every body (index = body id): the body's name, or ``body_<id>`` if it has none."""
    return [model.body(i).name or f"body_{i}" for i in range(model.nbody)]


_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
_INFINITE_PLANE_HALF_M = 1.5     # drawn half-size of a plane geom with size 0 (infinite in MuJoCo)
_PLANE_THICKNESS_M = 0.002


def is_visual_geom(model: mujoco.MjModel, g: int) -> bool:
    """A geom drawn on ``/scene``: no collisions (contype = conaffinity = 0) or group <= 2, and not fully
    transparent."""
    visual = (model.geom_contype[g] == 0 and model.geom_conaffinity[g] == 0) or model.geom_group[g] <= 2
    return bool(visual and _geom_rgba(model, g)[3] > 0.0)


def _geom_rgba(model: mujoco.MjModel, g: int) -> np.ndarray:
    """The geom's colour: its own rgba, or its material's when the geom keeps MuJoCo's default rgba."""
    rgba = np.asarray(model.geom_rgba[g], dtype=np.float32)
    mat = int(model.geom_matid[g])
    if mat >= 0 and np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        rgba = np.asarray(model.mat_rgba[mat], dtype=np.float32)
    return rgba


class _Primitives(TypedDict):
    """The primitives of one body's entity, by :class:`SceneEntity` field."""

    cubes: list[CubePrimitive]
    spheres: list[SpherePrimitive]
    cylinders: list[CylinderPrimitive]
    triangles: list[TriangleListPrimitive]


def _geom_primitives(model: mujoco.MjModel, g: int, prims: _Primitives) -> None:
    """Append the Foxglove primitives of geom ``g`` (pose relative to its body) to ``prims``."""
    gtype = int(model.geom_type[g])
    size = np.asarray(model.geom_size[g], dtype=float)
    pos = np.asarray(model.geom_pos[g], dtype=float)
    quat = np.asarray(model.geom_quat[g], dtype=float)
    rgba = color(_geom_rgba(model, g))
    T = mujoco.mjtGeom
    if gtype == T.mjGEOM_BOX:
        prims["cubes"].append(CubePrimitive(pose=pose(pos, quat), color=rgba,
                                            size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2])))
    elif gtype == T.mjGEOM_PLANE:
        hx = size[0] if size[0] > 0 else _INFINITE_PLANE_HALF_M
        hy = size[1] if size[1] > 0 else _INFINITE_PLANE_HALF_M
        centre = pos + quat_rotate_wxyz(quat, np.array([0.0, 0.0, -_PLANE_THICKNESS_M / 2]))
        prims["cubes"].append(CubePrimitive(pose=pose(centre, quat), color=rgba,
                                            size=Vector3(x=2 * hx, y=2 * hy, z=_PLANE_THICKNESS_M)))
    elif gtype == T.mjGEOM_SPHERE:
        d = 2 * size[0]
        prims["spheres"].append(SpherePrimitive(pose=pose(pos, quat), color=rgba, size=Vector3(x=d, y=d, z=d)))
    elif gtype == T.mjGEOM_ELLIPSOID:
        prims["spheres"].append(SpherePrimitive(pose=pose(pos, quat), color=rgba,
                                                size=Vector3(x=2 * size[0], y=2 * size[1], z=2 * size[2])))
    elif gtype in (T.mjGEOM_CYLINDER, T.mjGEOM_CAPSULE):
        r, h = size[0], size[1]
        prims["cylinders"].append(CylinderPrimitive(pose=pose(pos, quat), color=rgba, bottom_scale=1.0,
                                                    top_scale=1.0, size=Vector3(x=2 * r, y=2 * r, z=2 * h)))
        if gtype == T.mjGEOM_CAPSULE:
            for sign in (-1.0, 1.0):
                c = pos + quat_rotate_wxyz(quat, np.array([0.0, 0.0, sign * h]))
                prims["spheres"].append(SpherePrimitive(pose=pose(c, quat), color=rgba,
                                                        size=Vector3(x=2 * r, y=2 * r, z=2 * r)))
    elif gtype == T.mjGEOM_MESH:
        mesh = int(model.geom_dataid[g])
        if mesh < 0:
            return
        va, vn = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        fa, fn = int(model.mesh_faceadr[mesh]), int(model.mesh_facenum[mesh])
        verts = np.asarray(model.mesh_vert[va:va + vn], dtype=float).tolist()
        faces = np.asarray(model.mesh_face[fa:fa + fn], dtype=np.int64).ravel().tolist()
        prims["triangles"].append(TriangleListPrimitive(
            pose=pose(pos, quat), color=rgba, indices=faces,
            points=[Point3(x=x, y=y, z=z) for x, y, z in verts]))
    # other geom types (height fields, SDFs) are not drawn


@dataclass(frozen=True)
class SceneGeometry:
    """The serialized ``/scene`` entities of one model, without their timestamps.

    Each item is ``(frame name, SceneEntity bytes)``. A protobuf message may be split into parts that are
    concatenated on the wire (later fields merge), so a timestamped entity is
    ``SceneEntity(timestamp=...).encode() + entity_bytes``: the mesh data is encoded once per model.
    """

    entities: tuple[tuple[str, bytes], ...]

    def scene_update(self, t_ns: int) -> bytes:
        """A serialized ``foxglove.SceneUpdate`` (field 2 = entities) with every entity stamped ``t_ns``."""
        stamped = SceneEntity(timestamp=stamp(t_ns)).encode()
        out = bytearray()
        for _, body in self.entities:
            out += len_field(TAG_SCENE_UPDATE_ENTITIES, stamped + body)
        return bytes(out)


_SCENE_CACHE: OrderedDict[bytes, SceneGeometry] = OrderedDict()
_SCENE_CACHE_SIZE = 8


def _model_digest(model: mujoco.MjModel) -> bytes:
    h = hashlib.blake2b(digest_size=20)
    h.update("\0".join(frame_names(model)).encode())
    for arr in (model.body_parentid, model.geom_bodyid, model.geom_type, model.geom_size, model.geom_pos,
                model.geom_quat, model.geom_rgba, model.geom_matid, model.mat_rgba, model.geom_dataid,
                model.geom_group, model.geom_contype, model.geom_conaffinity, model.mesh_vertadr,
                model.mesh_vertnum, model.mesh_faceadr, model.mesh_facenum, model.mesh_vert, model.mesh_face):
        a = np.ascontiguousarray(arr)
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.digest()


def scene_geometry(model: mujoco.MjModel) -> SceneGeometry:
    """The ``/scene`` entities of ``model``: one per body with visual geometry, cached by model content.

    Each entity has ``id`` = ``frame_id`` = the body's frame name and is frame-locked to it. Primitives:
    box -> cube, sphere / ellipsoid -> sphere, cylinder -> cylinder, capsule -> cylinder + 2 spheres,
    plane -> a thin cube (2 mm, top face on the plane), mesh -> triangle list of the *compiled* vertices
    (MuJoCo recentres meshes; ``geom_pos`` / ``geom_quat`` carry the offset). MuJoCo and Foxglove are both
    right-handed and z-up, so no up-axis flip is applied to meshes.
    """
    key = _model_digest(model)
    cached = _SCENE_CACHE.get(key)
    if cached is not None:
        _SCENE_CACHE.move_to_end(key)
        return cached
    names = frame_names(model)
    per_body: dict[int, _Primitives] = {}
    for g in range(model.ngeom):
        if not is_visual_geom(model, g):
            continue
        b = int(model.geom_bodyid[g])
        prims = per_body.setdefault(b, _Primitives(cubes=[], spheres=[], cylinders=[], triangles=[]))
        _geom_primitives(model, g, prims)
    entities = []
    for b in sorted(per_body):
        prims = per_body[b]
        if not any(prims.values()):
            continue
        ent = SceneEntity(frame_id=names[b], id=names[b], frame_locked=True,
                          metadata=[KeyValuePair(key="body_id", value=str(b))], **prims)
        entities.append((names[b], ent.encode()))
    geometry = SceneGeometry(entities=tuple(entities))
    _SCENE_CACHE[key] = geometry
    while len(_SCENE_CACHE) > _SCENE_CACHE_SIZE:
        _SCENE_CACHE.popitem(last=False)
    return geometry
