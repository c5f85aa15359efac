"""The pads' contact with the object: friction by material pair, torsional friction from the contact patch.

**Sliding friction.** The silicone pads have contact priority, so their friction governs every pad-object
contact. With ``contact.pad_model = "materials"`` it is the friction of silicone on the object's material
(the catalogue's ``material``: ``mu_<material>``) times ``pad_wear``, set once per object.

**Torsional friction.** A held object that pivots about the closing axis (the stability test turns the wrist)
is resisted by the friction torque of the contact patch: for a patch with normal force ``N``, friction ``mu``
and uniform pressure, ``tau_max = mu N mean|r|``, with ``mean|r|`` the mean distance of the patch's points from
its centre (Howe and Cutkosky 1996; Johnson, *Contact Mechanics*). MuJoCo's torsional coefficient
(``condim`` 4) has units of length and gives ``tau_max = coefficient x N`` (elliptic cone, pure spin), so the
coefficient is ``mu mean|r|``. A flat face across the whole 22 x 37.5 mm pad gives ``mean|r|`` ~ 11.6 mm; a
cylinder's strip along the pad ~ 9.5 mm, across it ~ 5.7 mm; an edge or a corner ~ 1 mm.

The patch is found after the gripper has closed: the object's surface (a fixed area-weighted sample of its
visual mesh) inside the pad's rectangle and facing the pad, within ``compliance_depth_mm`` of the surface point
nearest the pad's inner face (the collision hulls stand up to a few millimetres proud of the visual surface, so
the depth is measured from the deepest touching point, not from the face).
Uniform pressure is an assumption (a Hertzian profile would lower ``mean|r|`` by ~12%); the patch is not
updated while the object moves in the grip.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from rig.config import Config

MATERIALS = ("pet", "hdpe", "pp", "cardboard", "tinplate", "glass")
SURFACE_SAMPLES_PER_M2 = 2.0e6        # 2 points per mm^2 of object surface
MAX_SURFACE_SAMPLES = 200_000
_FACING_COS = 0.5                     # a surface point touches a pad only if its normal is within 60 deg of it
_CONTACT_RANGE_M = 0.004              # the nearest facing surface point must be this close to the face


def pad_friction(material: str, config: Config) -> float:
    """Sliding friction of the pads on ``material``."""
    c = config.contact
    if c.pad_model == "fixed":
        return float(config.gripper.pad_friction)
    if material not in MATERIALS:
        raise ValueError(f"material {material!r}: expected one of {', '.join(MATERIALS)}")
    return float(getattr(c, f"mu_{material}")) * float(c.pad_wear)


@dataclass(frozen=True)
class SurfaceSamples:
    """Points (N, 3) and outward unit normals (N, 3) on an object's surface, object frame, metres, with a
    KD-tree of the points (the patch search looks only near a pad) and the surface's area (m^2)."""

    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree
    area_m2: float

    @classmethod
    def of(cls, vertices: np.ndarray, faces: np.ndarray, seed: int = 0) -> "SurfaceSamples":
        mesh = trimesh.Trimesh(np.asarray(vertices, float), np.asarray(faces), process=False)
        n = int(min(MAX_SURFACE_SAMPLES, max(2000, mesh.area * SURFACE_SAMPLES_PER_M2)))
        pts, face_idx = trimesh.sample.sample_surface(mesh, n, seed=seed)
        pts = np.asarray(pts, float)
        return cls(points=pts, normals=np.asarray(mesh.face_normals[face_idx], float), tree=cKDTree(pts),
                   area_m2=float(mesh.area))


@dataclass(frozen=True)
class Patch:
    """One pad's contact patch: ``mean_radius_m`` (mean lever arm about its centre), ``area_m2`` (from the
    sample density) and ``n_points``."""

    mean_radius_m: float
    area_m2: float
    n_points: int


def pad_patch(samples: SurfaceSamples, world_T_object: np.ndarray, pad_centre: np.ndarray, pad_R: np.ndarray,
              pad_half_size: np.ndarray, inward: np.ndarray, depth_m: float) -> Patch:
    """The contact patch of one pad (module docstring).

    ``pad_centre`` (3,), ``pad_R`` (3, 3): the pad box's pose in the world; ``pad_half_size``: its half extents
    along its own axes (x: across the hand, y: thickness, z: along the finger); ``inward``: the unit normal of
    its inner face, toward the other pad (world)."""
    R, t = world_T_object[:3, :3], world_T_object[:3, 3]
    # only the surface within reach of the pad's face can touch it
    reach = float(np.linalg.norm(pad_half_size)) + _CONTACT_RANGE_M + depth_m
    near = np.asarray(samples.tree.query_ball_point(R.T @ (pad_centre - t), reach), dtype=np.int64)
    if near.size == 0:
        return Patch(0.0, 0.0, 0)
    p = samples.points[near] @ R.T + t
    n = samples.normals[near] @ R.T
    face = pad_centre + pad_half_size[1] * inward
    rel = p - face
    d = rel @ inward
    u = rel @ pad_R[:, 0]
    w = rel @ pad_R[:, 2]
    facing = (np.abs(u) <= pad_half_size[0]) & (np.abs(w) <= pad_half_size[2]) & (n @ inward <= -_FACING_COS)
    if not facing.any():
        return Patch(0.0, 0.0, 0)
    d_min = float(d[facing].min())
    if d_min > _CONTACT_RANGE_M:
        return Patch(0.0, 0.0, 0)
    on = facing & (d <= d_min + depth_m)
    k = int(on.sum())
    if k == 0:
        return Patch(0.0, 0.0, 0)
    uv = np.stack([u[on], w[on]], axis=1)
    r = np.linalg.norm(uv - uv.mean(axis=0), axis=1)
    density = len(samples.points) / max(samples.area_m2, 1e-12)      # samples per m^2, as drawn
    return Patch(mean_radius_m=float(r.mean()), area_m2=k / density, n_points=k)
