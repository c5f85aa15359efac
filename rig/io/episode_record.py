"""The episode record in an episode file (its fields are defined once, in
:mod:`rig.episode.record`): ``/episode/result`` carries it as JSON with :data:`RESULT_JSON_SCHEMA`, the
metadata record ``episode`` as strings (:func:`metadata_strings`, read back by :func:`decode_metadata_value`).
Poses in the record are ``{"position": [x, y, z] (metres, base_link), "orientation": [x, y, z, w]}`` (ROS
quaternion order, :func:`rig.frames.pose_dict`).
"""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from rig.episode.record import json_schema
from rig.io.topics import RESULT_SCHEMA_NAME

#: The JSON schema of the record on ``/episode/result``, from the record's one definition.
RESULT_JSON_SCHEMA: dict[str, Any] = json_schema(RESULT_SCHEMA_NAME)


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
