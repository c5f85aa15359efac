"""The object set's catalogue: ``objects/catalog.toml`` and ``objects/imported.toml``, read and checked.

``catalog.toml`` holds the 20 objects of the real dataset (facts §2): id, name, height, mass, material,
friction, colours, the ``[shape]`` table of a recipe (:mod:`rig.model.objects.recipes`), where every
dimension comes from (``height_source``, and a ``<dimension>_source`` beside each length or angle of the
shape: :data:`DIMENSION_SOURCES`) and the notes justifying each estimate. ``imported.toml`` holds the objects
added by :func:`rig.model.objects.import_mesh` (the same keys without ``[shape]`` and its sources; the mesh
file gives the shape); an import under a catalogue name replaces that object's shape and keeps its id.
Unknown keys are refused, so a misspelt key cannot fall back to a default unseen.

:func:`catalog` merges both with what each built folder's ``meta.json`` says (hull count, volume, ...);
:func:`list_objects_json` and :func:`objects_table` are the two forms of ``objects list``;
:func:`resolve_objects` turns ``"all"``, names and ids into names. Malformed files raise
:class:`rig.errors.InputError` naming the file, the entry and the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

from rig.errors import InputError
from rig.model.objects.folder import read_meta
from rig.model.objects.recipes import COMMON_SHAPE_KEYS, RECIPES, SHAPE_KEYS, is_dimension, source_key

# The repository's object set (this file is rig/model/objects/catalog.py).
OBJECTS_DIR: Path = Path(__file__).resolve().parents[3] / "objects"
CATALOG_FILE = "catalog.toml"
IMPORTED_FILE = "imported.toml"

NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,63}$")
RESERVED_NAMES = frozenset({"all"})
# where an object's shape and mass come from, as `objects list` reports it: "measured" is kept for
# a catalogue entry measured in full; every generated object is "estimated" (its height alone is published)
SOURCES = ("measured", "estimated", "imported")
# where one dimension comes from: "published" (the dataset repository's configuration, facts §2), "photo"
# (measured on the dataset's product photo, facts §2), "estimate" (from the product kind); written as the
# kind alone or followed by ": " and the detail (the measured mm, the reason). "photo" and "estimate" need the
# detail. Legacy height_source values: "measured" (= published by the dataset) and "estimated" still read.
DIMENSION_SOURCES = ("published", "photo", "estimate")
LEGACY_HEIGHT_SOURCES = {"measured": "published", "estimated": "estimate"}
# the surface the gripper's pads touch on the object's body (the contact model's pad-object friction pairs)
MATERIALS = ("pet", "hdpe", "pp", "cardboard", "tinplate", "glass")
DEFAULT_MATERIAL = "pp"
# top-level keys of an entry; imported.toml adds what `objects import` records about the file
ENTRY_KEYS = frozenset({
    "id", "name", "height_m", "height_source", "mass_kg", "mass_note", "source", "material", "material_note",
    "friction", "friction_note", "colors", "hull_threshold", "hull_note", "shape"})
IMPORTED_KEYS = frozenset({"source_file", "scale"})
# sliding; torsional 5 mm; rolling 1 mm: enough rolling resistance that a round object dropped on the table
# stops within about two seconds, as the real drops came to rest inside the workspace (facts §1)
DEFAULT_FRICTION = (0.5, 0.005, 0.001)
DEFAULT_RGB = (0.7, 0.7, 0.7)


def objects_path(objects_dir=None) -> Path:
    """The objects folder: ``objects_dir``, or the repository's :data:`OBJECTS_DIR` when None."""
    return Path(objects_dir) if objects_dir is not None else OBJECTS_DIR


def read_toml(path: Path) -> dict:
    """A TOML file's table, ``{}`` when the file does not exist; InputError when it is not valid TOML."""
    if not path.is_file():
        return {}
    try:
        return tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{path}: not valid TOML: {e}") from None


def _rgb(value, where: str) -> tuple[float, float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 3
            or not all(isinstance(c, (int, float)) and 0.0 <= c <= 1.0 for c in value)):
        raise InputError(f"{where} = {value!r}: expected [r, g, b] in 0..1")
    r, g, b = (float(c) for c in value)
    return r, g, b


def source_kind(value, where: str, detail: bool = True) -> str:
    """The kind of a dimension's source string (:data:`DIMENSION_SOURCES`); InputError when it is not one,
    or when a "photo" or "estimate" source gives no detail after the colon (with ``detail``)."""
    if not isinstance(value, str):
        raise InputError(f"{where} = {value!r}: expected a source string")
    kind, _, rest = value.partition(":")
    kind = kind.strip()
    if kind not in DIMENSION_SOURCES:
        raise InputError(f"{where} = {value!r}: expected one of {', '.join(DIMENSION_SOURCES)} "
                         f"(optionally followed by ': detail')")
    if detail and kind != "published" and not rest.strip():
        raise InputError(f"{where} = {value!r}: a {kind} source needs its detail ('{kind}: ...')")
    return kind


def check_material(value, where: str = "material") -> str:
    """``value`` if it is one of :data:`MATERIALS`, else InputError."""
    if value not in MATERIALS:
        raise InputError(f"{where} = {value!r}: expected one of {', '.join(MATERIALS)}")
    return value


def _check_shape(shape, where: str) -> dict:
    """A [shape] table: a known recipe, only that recipe's keys, and a source beside every dimension."""
    if not isinstance(shape, dict):
        raise InputError(f"{where} = {shape!r}: expected a table")
    kind = shape.get("kind")
    if kind not in RECIPES:
        raise InputError(f"{where}.kind = {kind!r}: expected one of {', '.join(sorted(RECIPES))}")
    allowed = SHAPE_KEYS[kind] | COMMON_SHAPE_KEYS
    dims = [k for k in shape if is_dimension(k)]
    for k in shape:
        if k.endswith("_source"):
            if k not in {source_key(d) for d in dims}:
                raise InputError(f"{where}.{k}: no dimension {k[:-len('_source')]}_m (or _deg) to be the source of")
            source_kind(shape[k], f"{where}.{k}")
        elif k not in allowed:
            raise InputError(f"{where}.{k}: not a key of the {kind!r} recipe "
                             f"(known: {', '.join(sorted(SHAPE_KEYS[kind]))})")
    for d in dims:
        if source_key(d) not in shape:
            raise InputError(f"{where}.{d}: no {source_key(d)} (every dimension says where it comes from)")
    if "inverted" in shape and not isinstance(shape["inverted"], bool):
        raise InputError(f"{where}.inverted = {shape['inverted']!r}: expected true or false")
    return shape


def _check_identity(e: dict, where: str, imported: bool) -> None:
    """Only known keys, and a positive integer ``id``, a lower-case ``name`` and a ``mass_kg``."""
    known = ENTRY_KEYS | (IMPORTED_KEYS if imported else frozenset())
    for key in e:
        if key not in known:
            raise InputError(f"{where}.{key}: unknown key (known: {', '.join(sorted(known))})")
    for key in ("id", "name", "mass_kg"):
        if key not in e:
            raise InputError(f"{where}: missing key {key!r}")
    if not isinstance(e["id"], int) or isinstance(e["id"], bool) or e["id"] < 1:
        raise InputError(f"{where}.id = {e['id']!r}: expected a positive integer")
    if not isinstance(e["name"], str) or not NAME_RE.match(e["name"]):
        raise InputError(f"{where}.name = {e['name']!r}: expected a lower-case identifier")


def _fill_physical(e: dict, where: str, out: dict) -> None:
    """Mass (kg) and height (m), source, friction, colours and material, checked and with defaults, into ``out``."""
    for key in ("mass_kg", "height_m"):
        if key in e:
            v = e[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"{where}.{key} = {v!r}: expected a positive number")
            out[key] = float(v)
    src = e.get("source", "estimated")
    if src not in SOURCES:
        raise InputError(f"{where}.source = {src!r}: expected one of {', '.join(SOURCES)}")
    out["source"] = src
    fr = e.get("friction", list(DEFAULT_FRICTION))
    if (not isinstance(fr, list) or len(fr) != 3
            or not all(isinstance(x, (int, float)) and x >= 0 for x in fr)):
        raise InputError(f"{where}.friction = {fr!r}: expected [sliding, torsional, rolling] >= 0")
    out["friction"] = [float(x) for x in fr]
    colors = e.get("colors", {"body": list(DEFAULT_RGB)})
    if not isinstance(colors, dict) or not colors:
        raise InputError(f"{where}.colors = {colors!r}: expected a table of part = [r, g, b]")
    out["colors"] = {k: list(_rgb(v, f"{where}.colors.{k}")) for k, v in colors.items()}
    out["material"] = check_material(e.get("material", DEFAULT_MATERIAL), f"{where}.material")


def _fill_provenance(e: dict, where: str, out: dict, imported: bool) -> None:
    """The height's source and the hull threshold, and for a catalogue entry the notes that justify what it
    estimates, checked into ``out``."""
    if "height_source" in e:
        hs = LEGACY_HEIGHT_SOURCES.get(e["height_source"], e["height_source"])
        source_kind(hs, f"{where}.height_source", detail=hs not in LEGACY_HEIGHT_SOURCES.values())
        out["height_source"] = hs
    if "hull_threshold" in e:
        v = e["hull_threshold"]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 < v < 1.0:
            raise InputError(f"{where}.hull_threshold = {v!r}: expected a CoACD threshold in (0, 1)")
    if not imported:
        # a catalogue entry justifies what it estimates and says where its height comes from
        for key in ("height_source", "mass_note", "friction_note", "material", "material_note"):
            if key not in e:
                raise InputError(f"{where}: missing key {key!r}")
        if "hull_threshold" in e and "hull_note" not in e:
            raise InputError(f"{where}: hull_threshold needs a hull_note saying why")


def _check_entry(e: dict, where: str, imported: bool = False) -> dict:
    """Validate one catalogue entry and fill defaults; raises InputError naming the key."""
    _check_identity(e, where, imported)
    out = dict(e)
    _fill_physical(e, where, out)
    _fill_provenance(e, where, out, imported)
    if "shape" in e:
        if imported:
            raise InputError(f"{where}.shape: an imported object's shape is its mesh file")
        out["shape"] = _check_shape(e["shape"], f"{where}.shape")
        if "shape_note" not in e["shape"]:
            raise InputError(f"{where}.shape: missing key 'shape_note'")
    return out


def catalog_entries(objects_dir=None) -> list[dict]:
    """Merged entries of catalog.toml and imported.toml (an import replaces a catalogue entry of its name)."""
    d = objects_path(objects_dir)
    by_name: dict[str, dict] = {}
    for fname in (CATALOG_FILE, IMPORTED_FILE):
        data = read_toml(d / fname)
        for i, e in enumerate(data.get("object", [])):
            e = _check_entry(e, f"{fname} object[{i}]", imported=fname == IMPORTED_FILE)
            if fname == CATALOG_FILE:
                if "shape" not in e or "height_m" not in e:
                    raise InputError(f"{fname} object[{i}] ({e['name']}): needs height_m and a [shape] table")
                if e["name"] in by_name:
                    raise InputError(f"{fname}: object name {e['name']!r} appears twice")
            else:
                e["source"] = "imported"
                if e["name"] in by_name:
                    e["id"] = by_name[e["name"]]["id"]
                    e["replaces"] = "generated"
            e["catalog_file"] = fname
            by_name[e["name"]] = e
    entries = sorted(by_name.values(), key=lambda e: e["id"])
    ids = [e["id"] for e in entries]
    if len(set(ids)) != len(ids):
        dup = sorted({i for i in ids if ids.count(i) > 1})
        raise InputError(f"{d / CATALOG_FILE}: object id {dup[0]} used twice")
    return entries


def find_entry(name: str, objects_dir=None) -> dict:
    """The checked catalogue entry of object ``name``; InputError when there is none."""
    for e in catalog_entries(objects_dir):
        if e["name"] == name:
            return e
    raise InputError(f"unknown object {name!r}")


def check_name(name) -> str:
    """``name`` if it can name a new object (a plain lower-case identifier, not ``all``); else InputError."""
    if not isinstance(name, str) or not NAME_RE.match(name) or name in RESERVED_NAMES:
        raise InputError(f"object name {name!r}: expected a plain lower-case identifier "
                         f"(letters, digits, underscores; starting with a letter; not 'all')")
    return name


def catalog(objects_dir=None) -> list[dict]:
    """The catalogue, sorted by id: ``[{id, name, height_m, mass_kg, hulls, source, ...}]``.

    ``hulls`` is the committed hull count (0 when the object has not been built). Further keys: ``kind``,
    ``shape`` (the recipe's table, with its ``*_source`` keys), ``height_source``, ``material``, ``friction``,
    ``colors``, ``built``, ``volume_m3``,
    ``extents_m``, the ``*_note`` justifications of the estimates, ``hull_protrusion_mm``, ``hull_gap_mm``,
    ``catalog_file`` (catalog.toml or imported.toml).
    """
    d = objects_path(objects_dir)
    out = []
    for e in catalog_entries(d):
        meta = read_meta(d / e["name"])
        row = {"id": e["id"], "name": e["name"],
               "height_m": float(e.get("height_m", meta["height_m"] if meta else 0.0)),
               "mass_kg": e["mass_kg"], "hulls": int(meta["hulls"]) if meta else 0, "source": e["source"]}
        row.update({k: v for k, v in e.items() if k not in row})
        row["kind"] = e.get("shape", {}).get("kind", "imported")
        if "shape_note" in row.get("shape", {}):
            row["shape_note"] = row["shape"]["shape_note"]
        row["built"] = meta is not None
        if meta:
            for k in ("volume_m3", "extents_m", "hull_protrusion_mm", "hull_gap_mm", "faces"):
                row[k] = meta.get(k)
        out.append(row)
    return out


def list_objects_json(objects_dir=None) -> list[dict]:
    """Exactly ``{id, name, height_m, mass_kg, hulls, source}`` per object, sorted by id (`objects list --json`)."""
    return [{k: r[k] for k in ("id", "name", "height_m", "mass_kg", "hulls", "source")}
            for r in catalog(objects_dir)]


def objects_table(objects_dir=None) -> str:
    """A plain-text table of the catalogue for `objects list` (one line per object)."""
    lines = [f"{'id':>3}  {'name':<24} {'height_mm':>9} {'mass_g':>7} {'hulls':>5}  {'source':<9} "
             f"{'material':<9} kind"]
    for r in catalog(objects_dir):
        lines.append(f"{r['id']:>3}  {r['name']:<24} {r['height_m'] * 1000:>9.1f} {r['mass_kg'] * 1000:>7.0f} "
                     f"{r['hulls']:>5}  {r['source']:<9} {r['material']:<9} "
                     f"{r['kind']}{'' if r['built'] else '  (not built)'}")
    return "\n".join(lines)


def resolve_objects(spec: str, objects_dir=None) -> list[str]:
    """Object names from ``"all"``, ``"name,name"``, ``"7,19"`` or a mix; InputError names an unknown one."""
    if not isinstance(spec, str) or not spec.strip():
        raise InputError(f"objects {spec!r}: expected 'all', names or ids separated by commas")
    entries = catalog_entries(objects_dir)
    by_name = {e["name"]: e for e in entries}
    by_id = {e["id"]: e for e in entries}
    out: list[str] = []
    for tok in (t.strip() for t in spec.split(",")):
        if not tok:
            raise InputError(f"objects {spec!r}: empty item")
        if tok.lower() == "all":
            names = [e["name"] for e in entries]
        elif tok.isdigit():
            if int(tok) not in by_id:
                raise InputError(f"unknown object id {tok} (ids: {', '.join(str(i) for i in sorted(by_id))})")
            names = [by_id[int(tok)]["name"]]
        else:
            if tok.lower() not in by_name:
                raise InputError(f"unknown object {tok!r} (known: {', '.join(by_name)})")
            names = [tok.lower()]
        out.extend(n for n in names if n not in out)
    return out
