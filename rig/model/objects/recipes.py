"""Shape recipes: one per product kind, from the ``[shape]`` table of a catalogue entry to a visual mesh.

Each recipe (:data:`RECIPES`) draws a product as a :class:`~rig.model.objects.loft.Loft` of horizontal (or,
for a tilted neck, tilted) cross-sections tagged with colour parts (body, cap, rim, ...); the handled jug adds
a handle loop, a tube stitched into two patches of its wall (:class:`~rig.model.objects.loft.HandleLoft`).
Bodies can follow a front-view profile measured on a product photo (``profile_m``: knots of width, or of back
and front edges, against height; the depth estimated). :func:`generate_shape` runs the recipe of an entry and
puts the mesh into the object frame at the catalogued height, turned over when the shape says
``inverted`` (a bottle standing on its cap). Pure geometry: no randomness, no files. Lengths in metres (the
``_m`` keys of the table), angles in degrees where a key says ``_deg``; :data:`SHAPE_KEYS` lists each recipe's
keys, and ``objects/catalog.toml`` gives every dimension's source (facts §2).

The recipes live in their own modules: :mod:`~rig.model.objects.recipe_bottle`,
:mod:`~rig.model.objects.recipe_trigger_spray`, :mod:`~rig.model.objects.recipe_angled_neck`,
:mod:`~rig.model.objects.recipe_handled_jug` and :mod:`~rig.model.objects.recipe_simple` (can, box, tube, glow
pack); :mod:`~rig.model.objects.shape_table` reads the table's keys and profiles.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from rig.model.objects.loft import HandleLoft, Loft
from rig.model.objects.recipe_angled_neck import recipe_angled_neck
from rig.model.objects.recipe_bottle import recipe_bottle
from rig.model.objects.recipe_handled_jug import recipe_handled_jug
from rig.model.objects.recipe_simple import recipe_box, recipe_can, recipe_glow_pack, recipe_tube
from rig.model.objects.recipe_trigger_spray import recipe_trigger_spray

Recipe = Callable[[float, dict], Loft | HandleLoft]
RECIPES: dict[str, Recipe] = {
    "bottle": recipe_bottle,
    "can": recipe_can,
    "box": recipe_box,
    "tube": recipe_tube,
    "glow_pack": recipe_glow_pack,
    "trigger_spray": recipe_trigger_spray,
    "angled_neck": recipe_angled_neck,
    "handled_jug": recipe_handled_jug,
}

# The keys each recipe reads from its [shape] table (besides kind, shape_note, inverted and the *_source
# keys): the catalogue refuses any other, so a misspelt dimension cannot fall back to a default unseen.
SHAPE_KEYS: dict[str, frozenset] = {
    "bottle": frozenset({
        "width_m", "depth_m", "exponent", "base_radius_m", "profile_m", "top_scale", "waist_m", "waist_z_m",
        "waist_half_m", "shoulder_z_m", "neck_z_m", "neck_diameter_m", "cap_z_m", "cap_diameter_m",
        "cap_depth_m", "cap_exponent", "cap_style", "dome_m", "spout_diameter_m", "nozzle_z_m",
        "nozzle_diameter_m", "nozzle_tip_m"}),
    "can": frozenset({"diameter_m", "body_inset_m", "seam_m", "bottom_recess_m", "top_recess_m", "beads",
                      "spout_m", "spout_height_m"}),
    "box": frozenset({"width_m", "depth_m", "corner_radius_m", "edge_radius_m"}),
    "tube": frozenset({"width_m", "depth_m", "cap_width_m", "cap_depth_m", "cap_height_m", "crimp_height_m",
                       "crimp_thickness_m"}),
    "glow_pack": frozenset({"width_m", "depth_m", "sticks", "stick_diameter_m", "bag_m", "card_height_m",
                            "card_thickness_m"}),
    "trigger_spray": frozenset({"width_m", "body_width_m", "depth_m", "exponent", "profile_m", "base_radius_m",
                                "neck_z_m", "nozzle_x_m"}),
    "angled_neck": frozenset({"body_width_m", "depth_m", "exponent", "profile_m", "neck_angle_deg",
                              "neck_diameter_m", "cap_diameter_m", "bend_radius_m", "neck_length_m",
                              "cap_length_m", "neck_back_m", "shoulder_m"}),
    "handled_jug": frozenset({
        "width_m", "depth_m", "body_width_m", "corner_radius_m", "base_radius_m", "shoulder_z_m", "neck_z_m",
        "neck_diameter_m", "cap_z_m", "cap_diameter_m", "hole_width_m", "hole_bottom_z_m", "hole_top_z_m",
        "hole_radius_m", "handle_top_z_m", "handle_shoulder_z_m", "handle_corner_radius_m",
        "handle_edge_radius_m", "handle_depth_m"}),
}
COMMON_SHAPE_KEYS = frozenset({"kind", "shape_note", "inverted"})


def is_dimension(key: str) -> bool:
    """A shape key holding a length (``_m``, also a profile of lengths) or an angle (``_deg``)."""
    return key.endswith("_m") or key.endswith("_deg")


def source_key(key: str) -> str:
    """The key recording where a dimension comes from: ``width_m`` -> ``width_source``."""
    return key[: key.rindex("_")] + "_source"


def generate_shape(entry: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The visual mesh of a catalogue entry in the object frame: ``(V, F, face_part, part_names)``.

    The loft is moved so the bounding box's bottom centre is the origin and scaled along z (by at most a
    few per cent, for the tilted neck) to the catalogued height exactly.
    """
    shape = entry["shape"]
    H = float(entry["height_m"])
    V, F, parts = RECIPES[shape["kind"]](H, shape).mesh()
    if shape.get("inverted", False):
        V = V * np.array([1.0, -1.0, -1.0])       # turned 180 deg about x: it stands on its cap
    lo, hi = V.min(axis=0), V.max(axis=0)
    V = V - np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])
    scale_z = H / (hi[2] - lo[2])
    if abs(scale_z - 1.0) > 0.05:
        raise RuntimeError(f"{entry['name']}: recipe height {hi[2] - lo[2]:.4f} m far from {H} m")
    V[:, 2] *= scale_z
    ext = V.max(axis=0) - V.min(axis=0)
    if ext[1] > ext[0] * (1 + 1e-9):
        V = V[:, [1, 0, 2]] * np.array([-1.0, 1.0, 1.0])   # -90 deg about z: x along the longest extent
    names = list(dict.fromkeys(parts))
    if "body" in names:
        names.remove("body")
        names.insert(0, "body")
    pid = np.array([names.index(p) for p in parts], np.int32)
    return V, F, pid, names
