"""What a campaign's episodes depend on in files, by content digest (SHA-256): each object's catalogue entry and
generated files, and the robot's assets.

The behaviour version and the libraries' versions (:mod:`rig.behaviour`) cover the rig's code; these digests cover
its data. A campaign records them in its ``[campaign]`` table (:func:`rig_digests`):

- ``[campaign.object_digests.<name>]``: ``entry``, the digest of the object's catalogue entry as the catalogue
  reads it (:func:`rig.model.objects.catalog.catalog_entries`: ``catalog.toml``, or ``imported.toml`` for an
  imported object) less its prose (every ``*_note`` and ``*_source`` key); so a comment, whitespace, key order
  or an edited justification changes nothing, and any value (mass, friction, material, colours, the recipe's
  dimensions) changes the digest. Beside it one digest per file of the object's folder ``objects/<name>/``
  (``visual.ply``, ``hulls.npz``, ``meta.json``), of its bytes;
- ``[campaign.asset_digests]``: one digest per file of the robot's assets (``assets/ur5_robotiq/``: the arm, the
  gripper and the rig's MJCF), of its bytes; the folder's documentation (``*.md``) aside.

``run --resume`` refuses a campaign whose digests differ from the files it would run with, and ``check`` reports
it (:func:`digest_problems`). A campaign made before campaigns carried digests has none (:func:`has_digests`):
resume continues it with a warning and records the digests of the files it continues with; ``check`` says it
cannot verify them.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from rig.model import scene
from rig.model.objects.catalog import catalog_entries, objects_path

__all__ = ["asset_digests", "digest_problems", "entry_digest", "has_digests", "object_digests", "rig_digests"]

OBJECT_DIGESTS = "object_digests"
ASSET_DIGESTS = "asset_digests"
#: The key of the catalogue entry's digest among an object's file digests.
ENTRY = "entry"
#: Keys of a catalogue entry that are prose (why a value is what it is), not a value an episode reads.
PROSE_SUFFIXES = ("_note", "_source")


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def file_digest(path: Path) -> str:
    """The SHA-256 of a file's bytes (hex)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _values(entry: Any) -> Any:
    if isinstance(entry, dict):
        return {k: _values(v) for k, v in entry.items() if not str(k).endswith(PROSE_SUFFIXES)}
    if isinstance(entry, (list, tuple)):
        return [_values(v) for v in entry]
    return entry


def entry_digest(entry: dict) -> str:
    """The digest of a checked catalogue entry's values (its prose keys left out, see the module docstring)."""
    return _sha256(json.dumps(_values(entry), sort_keys=True, separators=(",", ":")).encode("utf-8"))


def _folder_digests(folder: Path) -> dict[str, str]:
    if not folder.is_dir():
        return {}
    return {f.name: file_digest(f) for f in sorted(folder.iterdir()) if f.is_file()}


def object_digests(names, objects_dir=None, entries: list[dict] | None = None) -> dict[str, dict[str, str]]:
    """``{name: {"entry": digest, file name: digest, ...}}`` for the objects ``names`` (``entries``: the
    catalogue's, when the caller has read them already)."""
    d = objects_path(objects_dir)
    by_name = {e["name"]: e for e in (entries if entries is not None else catalog_entries(d))}
    return {n: {ENTRY: entry_digest(by_name[n]), **_folder_digests(d / n)} for n in names}


def asset_digests(asset_dir=None) -> dict[str, str]:
    """``{file name: digest}`` of the robot's assets (every file of ``assets/ur5_robotiq/`` but ``*.md``)."""
    d = Path(asset_dir) if asset_dir is not None else scene.ASSET_DIR
    return {k: v for k, v in _folder_digests(d).items() if not k.endswith(".md")}


def rig_digests(names) -> dict[str, Any]:
    """The digest tables of a campaign of the objects ``names`` (the keys it adds to its ``[campaign]`` table)."""
    return {OBJECT_DIGESTS: object_digests(names), ASSET_DIGESTS: asset_digests()}


def has_digests(campaign_table: dict[str, Any]) -> bool:
    """Whether a ``[campaign]`` table records the digests (a campaign made before them does not)."""
    return isinstance(campaign_table.get(OBJECT_DIGESTS), dict) and isinstance(campaign_table.get(ASSET_DIGESTS),
                                                                               dict)


def _changed(old: dict, new: dict) -> list[str]:
    return [k for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]


def _object_problem(name: str, old: Any, new: dict[str, str]) -> str | None:
    if not isinstance(old, dict):
        return f"object {name}: the campaign's stamp records no digests for it"
    where = objects_path(None)
    if old.get(ENTRY) != new.get(ENTRY):
        return (f"object {name}: its catalogue entry (in {where}) is not the one the campaign was made with "
                f"(a value such as the mass, friction, material or shape was edited, or the object re-imported)")
    files = [k for k in _changed(old, new) if k != ENTRY]
    if files:
        return (f"object {name}: its files {', '.join(files)} in {where / name} are not the ones the campaign "
                f"was made with (rebuilt or re-imported since)")
    return None


def digest_problems(campaign_table: dict[str, Any]) -> list[str]:
    """What differs between the digests a campaign's ``[campaign]`` table records and the files this rig would
    run its objects with: one line per object that changed, and one for the robot's assets (empty: none, or a
    table without digests: :func:`has_digests`)."""
    if not has_digests(campaign_table):
        return []
    names = list(campaign_table.get("objects", []))
    recorded = campaign_table[OBJECT_DIGESTS]
    entries = catalog_entries()
    known = {e["name"] for e in entries}
    now = object_digests([n for n in names if n in known], entries=entries)
    out = []
    for n in names:
        if n not in now:
            out.append(f"object {n}: no longer in the catalogue")
            continue
        p = _object_problem(n, recorded.get(n), now[n])
        if p:
            out.append(p)
    assets = _changed(campaign_table[ASSET_DIGESTS], asset_digests())
    if assets:
        out.append(f"the robot's assets {', '.join(assets)} in {scene.ASSET_DIR} are not the ones the campaign "
                   f"was made with")
    return out
