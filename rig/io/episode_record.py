"""The episode record in an episode file (its fields are defined once, in
:mod:`rig.episode.record`): ``/episode/result`` carries it as JSON with :data:`RESULT_JSON_SCHEMA`, the
metadata record ``episode`` as strings (:func:`metadata_strings`, read back by :func:`decode_metadata_value`).
Poses in the record are ``{"position": [x, y, z] (metres, base_link), "orientation": [x, y, z, w]}`` (ROS
quaternion order, :func:`rig.frames.pose_dict`).

**The schema on ``/episode/result``** (:func:`result_json_schema`) is a JSON Schema every record of the topic
validates against, in the file and live, and one that Lichtblick and Foxglove read. Both derive the message's
field types from the schema's ``properties`` and accept one type per property there: a type list such as
``["boolean", "null"]``, ``anyOf`` or a ``oneOf`` of anything but numeric constants makes them refuse the whole
channel (Lichtblick's ``parseJsonSchema``, packages/mcap-support/src/parseJsonSchema.ts). Yet a record holds
null wherever a phase has not set its field yet (``success`` before the lift, ``invalid`` on every valid
attempt). So:

- ``properties`` holds the fields every record has set from the episode's start (:data:`ALWAYS_SET`: the
  episode's identity and inputs), each with its one type: the viewer's message paths reach them;
- ``patternProperties`` types every other field by its exact name as ``[type, "null"]``: validators apply it,
  the viewers ignore it (the Raw Messages panel shows the whole record whatever the schema types);
- ``required`` lists the contract's keys (the episode file leaves out ``wall_time_s``), and a key that is no
  field of the record is refused.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import fields
from typing import Any

import numpy as np

from rig.episode.record import CONTRACT_KEYS, EpisodeRecord
from rig.errors import MAX_SEED, InputError
from rig.io.topics import RESULT_SCHEMA_NAME

#: Fields set in every record on ``/episode/result``, from the episode's start (never null): who and what.
ALWAYS_SET: tuple[str, ...] = ("episode_id", "object", "object_id", "attempt", "placement", "scan_index", "seed",
                               "success_ratio_before", "sim_time_s")
#: Keys of the record that the episode file leaves out (measured, not simulated).
FILE_OMITS: tuple[str, ...] = ("wall_time_s",)

_POSE = {"type": "object", "required": ["position", "orientation"], "additionalProperties": False, "properties": {
    "position": {"type": "array", "items": {"type": "number"}, "minItems": 3, "maxItems": 3,
                 "description": "metres, base_link"},
    "orientation": {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
                    "description": "quaternion x y z w"}}}
_RETRIES = {"type": "array", "items": {
    "type": "object", "required": ["retry", "seed", "invalid"], "additionalProperties": False,
    "properties": {"retry": {"type": "integer"}, "seed": {"type": "integer"}, "invalid": {"type": "string"}}}}
_CONTACTS = {"type": "array", "items": {
    "type": "object", "required": ["link", "peak_force_n"], "additionalProperties": False,
    "properties": {"link": {"type": "string", "description": "the robot body (MuJoCo body name)"},
                   "peak_force_n": {"type": "number", "description": "peak normal force, N"}}}}


def _kind_schema(kind: str) -> dict[str, Any]:
    """The JSON Schema of one field kind of :mod:`rig.episode.record` (not nullable)."""
    if kind in ("string", "integer", "number", "boolean", "object"):
        return {"type": kind}
    if kind == "pose":
        return json.loads(json.dumps(_POSE))
    if kind == "retries":
        return json.loads(json.dumps(_RETRIES))
    if kind == "contacts":
        return json.loads(json.dumps(_CONTACTS))
    raise ValueError(f"record field kind {kind!r} has no JSON Schema")


def result_json_schema(title: str = RESULT_SCHEMA_NAME) -> dict[str, Any]:
    """The JSON Schema of the record on ``/episode/result`` (module docstring), from the record's fields."""
    props: dict[str, Any] = {}
    nullable: dict[str, Any] = {}
    for f in fields(EpisodeRecord):
        sub = _kind_schema(f.metadata["kind"])
        if f.metadata.get("doc"):
            sub["description"] = f.metadata["doc"]
        if f.name in ALWAYS_SET:
            props[f.name] = sub
        else:
            sub["type"] = [sub["type"], "null"]
            nullable[f"^{re.escape(f.name)}$"] = sub
    unknown = sorted(set(ALWAYS_SET) - set(props))
    if unknown:
        raise ValueError(f"ALWAYS_SET names {unknown[0]!r}, no field of the episode record")
    return {"title": title, "type": "object", "properties": props, "patternProperties": nullable,
            "additionalProperties": False, "required": [k for k in CONTRACT_KEYS if k not in FILE_OMITS]}


#: The JSON schema of the record on ``/episode/result``, from the record's one definition.
RESULT_JSON_SCHEMA: dict[str, Any] = result_json_schema(RESULT_SCHEMA_NAME)


def jsonable(value: Any) -> Any:
    """Plain JSON values: numpy scalars and arrays become Python ones, tuples lists, NaN/inf null."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def metadata_strings(record: dict) -> dict[str, str]:
    """The record as MCAP metadata: strings stay as they are, every other value is JSON-encoded
    (``True`` -> ``"true"``, ``0.5`` -> ``"0.5"``, ``None`` -> ``"null"``, dicts and lists -> JSON)."""
    out = {}
    for k, v in jsonable(record).items():
        out[k] = v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))
    return out


def decode_metadata_value(text: str) -> Any:
    """Invert :func:`metadata_strings`: JSON where it parses, else the string itself."""
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return text


def _integer_in(rec: dict, key: str, lo: int, hi: int, where: str, optional: bool = False) -> int | None:
    v = rec.get(key)
    if v is None and optional:
        return None
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise InputError(f"{where}: the episode record's {key} = {v!r}: expected an integer {lo}..{hi}")
    return v


def _number_in(rec: dict, key: str, lo: float, hi: float, where: str, optional: bool = False) -> float | None:
    v = rec.get(key)
    if v is None and optional:
        return None
    if (isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v)
            or not lo <= v <= hi):
        raise InputError(f"{where}: the episode record's {key} = {v!r}: expected a number {lo:g}..{hi:g}")
    return float(v)


def replay_inputs(rec: Any, where: str) -> dict[str, Any]:
    """What re-simulating an episode takes from its record, each value checked: ``object`` (a string),
    ``attempt`` (an integer >= 0), ``placement`` (upright | drop), ``scan_index`` (0..3), ``seed`` and
    ``calibration_seed`` (integers 0..2^63-1, the latter may be null), ``success_ratio_before`` (0..1), the grip
    force setting (a number or null) and, for a given grasp, its ``grasp_pose``. InputError naming ``where`` and
    the first bad field: a malformed record is refused rather than replayed as something else."""
    if not isinstance(rec, dict):
        raise InputError(f"{where}: the episode record is not a JSON object")
    missing = [k for k in ("object", "attempt", "placement", "scan_index", "seed", "success_ratio_before")
               if k not in rec]
    if missing:
        raise InputError(f"{where}: the episode record has no {missing[0]!r}")
    if not isinstance(rec["object"], str) or not rec["object"]:
        raise InputError(f"{where}: the episode record's object = {rec['object']!r}: expected an object name")
    if rec["placement"] not in ("upright", "drop"):
        raise InputError(f"{where}: the episode record's placement = {rec['placement']!r}: expected upright or drop")
    out = {"object": rec["object"], "placement": rec["placement"],
           "attempt": _integer_in(rec, "attempt", 0, MAX_SEED, where),
           "scan_index": _integer_in(rec, "scan_index", 0, 3, where),
           "seed": _integer_in(rec, "seed", 0, MAX_SEED, where),
           "calibration_seed": _integer_in(rec, "calibration_seed", 0, MAX_SEED, where, optional=True) or 0,
           "success_ratio_before": _number_in(rec, "success_ratio_before", 0.0, 1.0, where),
           "force_n": _number_in(rec, "grip_force_setting_n", 0.0, math.inf, where, optional=True),
           "grasp_pose": None}
    if rec.get("pool") == "given":
        pose = rec.get("grasp_pose")
        if not (isinstance(pose, dict) and set(pose) == {"position", "orientation"}
                and _finite_list(pose["position"], 3) and _finite_list(pose["orientation"], 4)):
            raise InputError(f"{where}: a given-grasp episode whose grasp_pose = {pose!r} is not a pose")
        out["grasp_pose"] = pose
    return out


def _finite_list(v: Any, n: int) -> bool:
    return (isinstance(v, list) and len(v) == n
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v))
