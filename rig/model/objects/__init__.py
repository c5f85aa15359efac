"""The Supermarket object set: catalogue, shape recipes, collision hulls, mesh import, loading, attaching.

Object frame (see the README): origin at the centre of the bottom face of the object's upright bounding box, z up
along its height, x along its longest horizontal extent. All vertices here are in that frame, metres.

The catalogue is ``objects/catalog.toml`` (the 20 objects of the real dataset, facts §2) plus
``objects/imported.toml`` (objects added by :func:`import_mesh`; an import under a catalogue name with
``force`` replaces that object's shape and keeps its id). Each object's generated files live in
``objects/<name>/``: ``visual.ply`` (the watertight visual mesh with its colour parts), ``hulls.npz`` (the
convex collision hulls from CoACD) and ``meta.json`` (mass properties, hull fit, settings, source).

The modules, in the order an object passes through them:

- :mod:`~rig.model.objects.catalog`: the two catalogue files, read and checked; ``objects list``;
- :mod:`~rig.model.objects.loft` and :mod:`~rig.model.objects.recipes`: one recipe per product kind, a loft
  of cross-sections closed by flat end caps (a handle loop: a tube stitched into two patches of the wall), so
  every generated mesh is watertight by construction; the recipes are in ``recipe_bottle``,
  ``recipe_trigger_spray``, ``recipe_angled_neck``, ``recipe_handled_jug`` and ``recipe_simple``, the
  ``[shape]`` table's reading in :mod:`~rig.model.objects.shape_table`;
- :mod:`~rig.model.objects.meshio`: mesh files, repair, the object frame, PLY bytes;
- :mod:`~rig.model.objects.hulls`: CoACD decomposition and the hull fit;
- :mod:`~rig.model.objects.folder`: the files of ``objects/<name>/`` and writing them whole;
- :mod:`~rig.model.objects.build` (``objects build``) and :mod:`~rig.model.objects.importer`
  (``objects import``): an object folder from a recipe or from a mesh file;
- :mod:`~rig.model.objects.load`: an :class:`ObjectModel` from its folder, cached;
- :mod:`~rig.model.objects.model`: :class:`ObjectModel`, its mass properties and its MuJoCo body.

The names below are the package's interface; the rest of the rig imports them from here.
"""

from __future__ import annotations

from rig.model.objects.build import GENERATED_HULLS, IMPORTED_HULLS, build_object, build_objects
from rig.model.objects.catalog import (
                                       CATALOG_FILE,
                                       DEFAULT_FRICTION,
                                       DEFAULT_RGB,
                                       IMPORTED_FILE,
                                       OBJECTS_DIR,
                                       catalog,
                                       list_objects_json,
                                       objects_table,
                                       resolve_objects,
)
from rig.model.objects.folder import HULLS_FILE, META_FILE, VISUAL_FILE
from rig.model.objects.importer import import_mesh
from rig.model.objects.load import clear_cache, load_object
from rig.model.objects.model import OBJECT_BODY, OBJECT_JOINT, ObjectModel, attach_object, box_object, mass_properties
from rig.model.objects.recipes import RECIPES, generate_shape

__all__ = [
    "CATALOG_FILE", "DEFAULT_FRICTION", "DEFAULT_RGB", "GENERATED_HULLS", "HULLS_FILE", "IMPORTED_FILE",
    "IMPORTED_HULLS", "META_FILE", "OBJECTS_DIR", "OBJECT_BODY", "OBJECT_JOINT", "RECIPES", "VISUAL_FILE",
    "ObjectModel", "attach_object", "box_object", "build_object", "build_objects", "catalog", "clear_cache",
    "generate_shape", "import_mesh", "list_objects_json", "load_object", "mass_properties", "objects_table",
    "resolve_objects",
]
