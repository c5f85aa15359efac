"""The object as the simulation uses it: :class:`ObjectModel`, its mass properties, and its MuJoCo body.

- :class:`ObjectModel`: visual mesh (with colour parts), convex collision hulls, mass, centre of mass and
  inertia, friction; vertices in the object frame (origin at the centre of the bottom face of the
  upright bounding box, z up along the height, x along the longest horizontal extent), metres;
- :func:`mass_properties`: centre of mass and inertia of a solid mesh of uniform density;
- :func:`box_object`: a solid box with one exact hull, for tests and the scene's own checks;
- :func:`attach_object`: the object as body :data:`OBJECT_BODY` on free joint :data:`OBJECT_JOINT` of an
  ``MjSpec`` (collision hulls and visual geoms apart).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np
import trimesh

OBJECT_BODY = "object"
OBJECT_JOINT = "object_joint"


@dataclass(frozen=True)
class ObjectModel:
    """One graspable object: visual mesh, convex collision hulls, mass properties.

    ``com_m`` and ``inertia_kgm2`` (3x3, about the centre of mass, object-frame axes) come from the solid
    visual mesh and ``mass_kg`` (a full product is a solid, not a shell). ``visual_face_part`` (F,) gives
    each visual face's part (index into ``part_names`` / ``part_rgba``, e.g. body and cap in their colours);
    ``rgba`` is the colour of part 0 (and of the hulls). ``material`` is the surface the gripper's pads touch
    on the body (one of :data:`rig.model.objects.catalog.MATERIALS`), for the pad-object friction pairs.
    """

    name: str
    id: int
    height_m: float
    mass_kg: float
    source: str                      # "measured" | "estimated" | "imported"
    visual_vertices: np.ndarray      # (V, 3) float64, object frame, metres
    visual_faces: np.ndarray         # (F, 3) int32
    hulls: tuple                     # ((V_i, 3) float64, (F_i, 3) int32) per convex hull
    com_m: np.ndarray
    inertia_kgm2: np.ndarray
    friction: tuple                  # MuJoCo (sliding, torsional m, rolling m)
    rgba: tuple                      # (r, g, b, a) in 0..1
    extra: dict = field(default_factory=dict)
    visual_face_part: np.ndarray | None = None
    part_names: tuple = ()
    part_rgba: tuple = ()
    material: str = "pp"

    @property
    def n_hulls(self) -> int:
        return len(self.hulls)

    @property
    def volume_m3(self) -> float:
        """Volume of the solid visual mesh."""
        return float(trimesh.Trimesh(self.visual_vertices, self.visual_faces, process=False).volume)

    def visual_parts(self) -> list[tuple[str, tuple, np.ndarray]]:
        """``[(part_name, rgba, faces (k, 3) int32), ...]``: the visual mesh split by colour part."""
        if self.visual_face_part is None or not self.part_rgba:
            return [("body", tuple(self.rgba), np.asarray(self.visual_faces, np.int32))]
        out = []
        for k, rgba in enumerate(self.part_rgba):
            sel = np.asarray(self.visual_faces)[np.asarray(self.visual_face_part) == k]
            if len(sel):
                name = self.part_names[k] if k < len(self.part_names) else f"part{k}"
                out.append((name, tuple(rgba), sel.astype(np.int32)))
        return out


def mass_properties(vertices: np.ndarray, faces: np.ndarray, mass_kg: float) -> tuple[np.ndarray, np.ndarray]:
    """Centre of mass (m) and inertia tensor about it (kg m^2) of a solid watertight mesh of uniform density."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    if not mesh.is_volume:
        mesh = mesh.convex_hull
    mesh.density = mass_kg / mesh.volume
    return np.array(mesh.center_mass, dtype=float), np.array(mesh.moment_inertia, dtype=float)


def box_object(size_m=(0.06, 0.06, 0.1), mass_kg: float = 0.5, name: str = "box", obj_id: int = 0,
               friction=(0.8, 0.005, 0.0001), rgba=(0.2, 0.5, 0.8, 1.0), material: str = "pp") -> ObjectModel:
    """A solid box in the object frame (bottom centre at the origin): a test object with one exact hull."""
    sx, sy, sz = size_m
    mesh = trimesh.creation.box(extents=(sx, sy, sz))
    mesh.apply_translation((0, 0, sz / 2))
    v, f = np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32)
    com, inertia = mass_properties(v, f, mass_kg)
    return ObjectModel(name=name, id=obj_id, height_m=sz, mass_kg=mass_kg, source="estimated",
                       visual_vertices=v, visual_faces=f, hulls=((v, f),), com_m=com, inertia_kgm2=inertia,
                       friction=tuple(friction), rgba=tuple(rgba), material=material)


def attach_object(spec: mujoco.MjSpec, obj: ObjectModel, pos=(0.0, 0.0, 0.0)) -> mujoco.MjsBody:
    """Add ``obj`` to ``spec`` as body ``object`` with free joint ``object_joint``.

    Collision: one mesh geom per convex hull (``object_hull_<i>``, group 3; condim 6, i.e. with rolling
    friction, when ``obj.friction`` has a rolling term, else 4); visual:
    ``object_visual`` (part 0) and ``object_visual_<k>`` for further colour parts (group 2, no collision).
    Mass properties are explicit (from the solid mesh), not from the hulls.
    """
    body = spec.worldbody.add_body(name=OBJECT_BODY, pos=list(pos))
    body.add_freejoint(name=OBJECT_JOINT)
    body.explicitinertial = True
    body.mass = float(obj.mass_kg)
    body.ipos = [float(x) for x in obj.com_m]
    I = obj.inertia_kgm2
    body.fullinertia = [float(I[0, 0]), float(I[1, 1]), float(I[2, 2]),
                        float(I[0, 1]), float(I[0, 2]), float(I[1, 2])]
    for i, (hv, hf) in enumerate(obj.hulls):
        mname = f"object_hull_{i}_mesh"
        spec.add_mesh(name=mname, uservert=np.asarray(hv, float).ravel().tolist(),
                      userface=np.asarray(hf, np.int32).ravel().tolist())
        g = body.add_geom(name=f"object_hull_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=mname)
        g.group = 3
        g.friction = list(obj.friction)
        g.condim = 6 if len(obj.friction) > 2 and obj.friction[2] > 0 else 4
        g.rgba = list(obj.rgba)
        g.mass = 0.0
    V = np.asarray(obj.visual_vertices, float)
    for k, (_pname, rgba, faces) in enumerate(obj.visual_parts()):
        used = np.unique(faces)
        remap = np.full(len(V), -1, np.int64)
        remap[used] = np.arange(len(used))
        suffix = "" if k == 0 else f"_{k}"
        mesh = spec.add_mesh(name=f"object_visual{suffix}_mesh", uservert=V[used].ravel().tolist(),
                             userface=remap[faces].astype(np.int32).ravel().tolist())
        mesh.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL  # a part is an open surface
        vg = body.add_geom(name=f"object_visual{suffix}", type=mujoco.mjtGeom.mjGEOM_MESH,
                           meshname=f"object_visual{suffix}_mesh")
        vg.group = 2
        vg.contype = 0
        vg.conaffinity = 0
        vg.rgba = list(rgba)
        vg.mass = 0.0
    return body
