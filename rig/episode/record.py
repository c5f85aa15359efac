"""The episode record: one typed definition from which every other form is derived.

:class:`EpisodeRecord` is what one attempt of the protocol produced. It is written as one line of the
campaign journal (``episodes.jsonl``), printed by ``collect.py trial``, published on ``/episode/result`` and
stored as the ``episode`` metadata record of the episode's MCAP file (a fixed interface). From the
dataclass come: the JSON form (:meth:`EpisodeRecord.to_json`, keys in field order), the keys the contract
requires (:data:`CONTRACT_KEYS`, read by ``check``), the field types of the JSON schema on ``/episode/result``
(:func:`rig.io.episode_record.result_json_schema`) and the parsing of a journal line with its types checked
(:meth:`EpisodeRecord.from_json`).

Poses are ``{"position": [x, y, z], "orientation": [x, y, z, w]}`` in ``base_link`` (metres, ROS quaternion
order). ``wall_time_s`` is measured, not simulated: it goes into the journal and the ``trial`` output, never
into the episode file (the same seed gives byte-identical files).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, TypedDict

from rig.errors import InputError

EPOCH_NS = 1_704_067_200 * 1_000_000_000   # 2024-01-01T00:00:00Z: episode start = epoch + f(object, attempt)
PLACEMENTS = ("upright", "drop")
POOLS = ("top", "bottom", "given")


def episode_id(object_name: str, attempt: int) -> str:
    """``<object>/<attempt:03d>``: the episode's name in the journal and its file's path."""
    return f"{object_name}/{attempt:03d}"


def start_ns_for(object_id: int, attempt: int) -> int:
    """A reproducible episode start time: one minute per attempt, a day per object, from :data:`EPOCH_NS`."""
    return EPOCH_NS + (int(object_id) * 86_400 + int(attempt) * 60) * 1_000_000_000


def _f(kind: str, contract: bool = True, omit_none: bool = False, doc: str = "", since: int = 0,
       identity: bool = False) -> Any:
    """A record field: its JSON kind (string, integer, number, boolean, pose, retries: a list of
    ``{retry, seed, invalid}``, or contacts: a list of ``{link, peak_force_n}``), whether every record must have
    it (from behaviour version ``since`` on: records of earlier rigs may lack it), whether it is left out
    of the JSON while unset (a value only some phases produce), and whether it is part of the episode's identity
    (what the episode is and how it was chosen: a journal line always has a value for it)."""
    return field(default=None, metadata={"kind": kind, "contract": contract, "omit_none": omit_none, "doc": doc,
                                         "since": since, "identity": identity})


@dataclass
class EpisodeRecord:
    """One attempt's record. Every field may be None until the phase that sets it has run, except the identity
    fields (``identity=True``), which are set from the start and typed without None (a journal line without one
    is refused)."""

    episode_id: str = _f("string", identity=True, doc="<object>/<attempt:03d>")
    object: str = _f("string", identity=True, doc="object name (lower case, the dataset's names)")
    object_id: int = _f("integer", identity=True, doc="the dataset's object id (1..20; imported objects above)")
    attempt: int = _f("integer", identity=True, doc="0-based attempt within the object")
    placement: str = _f("string", identity=True, doc="upright | drop")
    scan_index: int = _f("integer", identity=True, doc="scan pose 0..3 (attempt mod 4 in a campaign)")
    seed: int = _f("integer", identity=True, doc="the episode seed every random draw is spawned from")
    retry: int | None = _f("integer", contract=False, omit_none=True,
                    doc="a campaign's tries of this attempt before this one, all invalid (0 = the first try)")
    n_candidates: int | None = _f("integer", doc="candidates generated (500 unless the cloud allows fewer)")
    pool: str | None = _f("string", doc="top | bottom (the 80% rule) | given")
    success_ratio_before: float = _f("number", identity=True,
                                           doc="successes / valid attempts of the object so far")
    candidate_rank: int | None = _f("integer", doc="0-based rank of the executed candidate, best first")
    candidate_score: float | None = _f("number", doc="its estimated probability of success")
    grasp_pose: dict | None = _f("pose", doc="the executed grasp (tcp frame), base_link")
    robot_pose: dict | None = _f("pose", doc="the UR5 tool flange at the grasp, base_link")
    success: bool | None = _f("boolean", doc="closed on the object and lifted it")
    stable: bool | None = _f("boolean", doc="still secure through the stability test")
    invalid: str | None = _f("string", doc="why the episode could not be labelled (null when valid)")
    retries: list | None = _f("retries", contract=False, omit_none=True,
                       doc="the attempt's earlier tries, each invalid: [{retry, seed, invalid}]")
    sim_time_s: float | None = _f("number", doc="simulated time of the episode, s")
    wall_time_s: float | None = _f("number", doc="measured wall time, s (journal and trial output only)")
    grip_force_n: float | None = _f("number", doc="mean pad normal force while the object is held, before any loss of"
                                           " contact, N (null if nothing was held)")
    other_contacts: list | None = _f("contacts", since=5,
                              doc="robot bodies other than the pads that touched the object during the close,"
                                  " the lift and the stability test: [{link, peak_force_n}], empty when none")
    slip_mm: float | None = _f("number", doc="largest object motion relative to the tcp in the stability test, mm")
    replacements: int | None = _f("integer", contract=False, doc="infeasible picks replaced from the same pool")
    placement_tries: int | None = _f("integer", contract=False, doc="placements made until one was accepted")
    object_pose: dict | None = _f("pose", contract=False, doc="the object's resting pose before the scan")
    camera_pose: dict | None = _f("pose", contract=False, doc="the wrist camera's optical frame at the scan")
    grip_force_setting_n: float | None = _f("number", contract=False, doc="the commanded grip force, N")
    protocol: str | None = _f("string", contract=False, doc="the protocol preset (paper | web)")
    calibration_seed: int | None = _f("integer", contract=False,
                               doc="the seed of the rig's calibration errors (the campaign seed; 0 for a trial)")
    errors: dict | None = _f("object", contract=False,
                      doc="the reality-gap model's draws: the rig's calibration errors, this episode's camera"
                          " pose error, grip force, pad friction and contact patches, pivot and contact loss")
    candidates_exhausted: bool | None = _f("boolean", contract=False, omit_none=True,
                                    doc="fewer candidates because every observed point was sampled")
    object_detected: bool | None = _f("boolean", contract=False, omit_none=True,
                               doc="the gripper's object-detected status after the lift")
    final_object_pose: dict | None = _f("pose", contract=False, doc="the object's pose at the end of the episode")
    behaviour_version: int | None = _f("integer", contract=False, omit_none=True,
                                doc="the behaviour version of the rig that made the episode (rig.behaviour)")

    def to_json(self, wall_time: bool = True) -> dict[str, Any]:
        """The record as JSON values, keys in field order; ``wall_time=False`` for the episode file. A record read
        by :meth:`from_json` gives the values it was read from (a key the line lacked stays out while unset)."""
        absent = self.__dict__.get("_absent", ())
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None and (f.metadata["omit_none"] or f.name in absent):
                continue
            if f.name == "wall_time_s" and not wall_time:
                continue
            out[f.name] = v
        return out

    @classmethod
    def from_json(cls, data: Any, where: str = "record") -> EpisodeRecord:
        """A record from its JSON form, every field type-checked; InputError naming the first bad field.

        The contract's keys must all be present; other keys may be missing (older files) and unknown keys
        are refused (a record from something else); the identity fields must have a value, the attempt one of
        at least 0."""
        if not isinstance(data, dict):
            raise InputError(f"{where}: expected a JSON object, got {type(data).__name__}")
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(data) - set(known))
        if unknown:
            raise InputError(f"{where}: unknown key {unknown[0]!r}")
        version = data.get("behaviour_version")
        version = version if isinstance(version, int) and not isinstance(version, bool) else 0
        missing = [k for k in CONTRACT_KEYS if k not in data and FIELD_SINCE[k] <= version]
        if missing:
            raise InputError(f"{where}: missing key {missing[0]!r}")
        for name, value in data.items():
            if value is not None and not _is_kind(value, known[name].metadata["kind"]):
                raise InputError(f"{where}: {name} = {value!r} is not a {known[name].metadata['kind']}")
        for k in IDENTITY_KEYS:
            if data.get(k) is None:
                raise InputError(f"{where}: {k} is null")
        if data["attempt"] < 0:
            raise InputError(f"{where}: attempt = {data['attempt']} is negative")
        record = cls(**data)
        record.__dict__["_absent"] = frozenset(known) - set(data)   # (no field: what to_json leaves out while unset)
        return record

    def replace(self, **changes: Any) -> EpisodeRecord:
        return dataclasses.replace(self, **changes)


class RecordFields(TypedDict, total=False):
    """The record fields a phase measures, which the runner writes into the :class:`EpisodeRecord` after the
    phase (:meth:`rig.episode.phase.PhaseResult.record_fields`); each key is a field of the record."""

    placement_tries: int
    object_pose: dict
    camera_pose: dict
    n_candidates: int
    candidates_exhausted: bool
    pool: str
    candidate_rank: int
    candidate_score: float
    replacements: int
    grasp_pose: dict
    robot_pose: dict
    success: bool
    object_detected: bool
    stable: bool
    slip_mm: float


class Draws(TypedDict, total=False):
    """The reality-gap model's draws and measurements of one episode that a phase logs, which the runner adds to
    the record's ``errors`` in the order the phases give them (:meth:`rig.episode.phase.PhaseResult.draws`)."""

    camera_pose_true: dict
    camera_error_mm: float
    camera_error_deg: float
    grip_force_n: float
    pad_friction: float
    pivot_deg: float
    longest_contact_loss_s: float


CONTRACT_KEYS: tuple[str, ...] = tuple(f.name for f in fields(EpisodeRecord) if f.metadata["contract"])
#: The identity fields, which a journal line always has a value for: what the episode is and how it was chosen.
IDENTITY_KEYS: tuple[str, ...] = tuple(f.name for f in fields(EpisodeRecord) if f.metadata["identity"])
FIELD_KINDS: dict[str, str] = {f.name: f.metadata["kind"] for f in fields(EpisodeRecord)}
FIELD_SINCE: dict[str, int] = {f.name: f.metadata["since"] for f in fields(EpisodeRecord)}


def _is_kind(value: Any, kind: str) -> bool:
    if kind == "string":
        return isinstance(value, str)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "number":
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if kind == "boolean":
        return isinstance(value, bool)
    if kind == "object":
        return isinstance(value, dict)
    if kind == "retries":
        return isinstance(value, list) and all(
            isinstance(t, dict) and set(t) == {"retry", "seed", "invalid"} and _is_kind(t["retry"], "integer")
            and _is_kind(t["seed"], "integer") and isinstance(t["invalid"], str) for t in value)
    if kind == "contacts":
        return isinstance(value, list) and all(
            isinstance(c, dict) and set(c) == {"link", "peak_force_n"} and isinstance(c["link"], str)
            and _is_kind(c["peak_force_n"], "number") for c in value)
    if kind == "pose":
        return (isinstance(value, dict) and set(value) == {"position", "orientation"}
                and _numbers(value["position"], 3) and _numbers(value["orientation"], 4))
    raise ValueError(f"unknown field kind {kind!r}")


def _numbers(v: Any, n: int) -> bool:
    return isinstance(v, list) and len(v) == n and all(_is_kind(x, "number") for x in v)
