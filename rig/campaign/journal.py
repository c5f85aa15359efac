"""The campaign directory's files: the configuration, the journal, the episode paths, the summary.

Layout (a fixed interface):
- ``config.toml``: the resolved configuration plus a ``[campaign]`` table (seed, objects); written first.
- ``episodes/<object>/<attempt:03d>.mcap``: one whole MCAP per finished episode (written atomically).
- ``episodes.jsonl``: the journal, one episode record per line, flushed and fsynced before the next episode
  is journalled. While a campaign runs, lines arrive in completion order; when it ends the journal is rewritten
  (atomically) in canonical order (object id, attempt).
- ``summary.json``: counts and rates per object and in total (``invalid_tries``: the tries that ended invalid
  and were retried, not counted in ``attempts``).
- ``.lock``: the lock a running ``run`` holds (:mod:`rig.campaign.lock`).
"""

from __future__ import annotations

import json
import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rig.atomic import atomic_write
from rig.config import Config, config_from_dict, parse_toml, read_toml_text
from rig.episode.record import EpisodeRecord
from rig.errors import InputError

JOURNAL = "episodes.jsonl"
SUMMARY = "summary.json"
CONFIG = "config.toml"


def read_campaign_config(directory: Path) -> tuple[Config, dict[str, Any]]:
    """The configuration and the ``[campaign]`` table of a campaign directory (InputError naming the file when
    it is missing, unreadable, not UTF-8, not TOML, or its ``[campaign]`` table is malformed)."""
    p = Path(directory) / CONFIG
    if not p.exists() and not p.is_symlink():
        inner = seed_campaigns(Path(directory))
        if inner:
            raise InputError(f"{directory}: not a campaign directory (no {CONFIG}) but a run of several seeds: give "
                             f"one of its campaigns ({', '.join(inner[:3])}{', ...' if len(inner) > 3 else ''})")
        raise InputError(f"{directory}: not a campaign directory (no {CONFIG})")
    _regular(p, "campaign config")
    text = read_toml_text(p, what="campaign config")
    data = parse_toml(text, str(p), f"{p}: not valid TOML")
    camp = data.pop("campaign", None)
    if not isinstance(camp, dict):
        raise InputError(f"{p}: no [campaign] table")
    _check_campaign_table(camp, p)
    return config_from_dict(data, source=str(p), retired="ignore"), camp


def seed_campaigns(directory: Path) -> list[str]:
    """The campaign directories ``seed_<seed>/`` of a run of several seeds (``run --seed 0,1,...``), by seed."""
    try:
        names = [e.name for e in directory.iterdir() if e.name.startswith("seed_") and (e / CONFIG).is_file()]
    except OSError:
        return []
    return sorted(names, key=lambda n: (len(n), n))


def _check_campaign_table(camp: dict[str, Any], p: Path) -> None:
    seed = camp.get("seed")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise InputError(f"{p}: campaign.seed = {seed!r}: expected a non-negative integer")
    objects, ids = camp.get("objects"), camp.get("object_ids")
    if not isinstance(objects, list) or not objects or not all(isinstance(o, str) and o for o in objects):
        raise InputError(f"{p}: campaign.objects = {objects!r}: expected a list of object names")
    if len(set(objects)) != len(objects):
        raise InputError(f"{p}: campaign.objects = {objects!r}: an object is listed twice")
    if (not isinstance(ids, list) or len(ids) != len(objects)
            or not all(isinstance(i, int) and not isinstance(i, bool) for i in ids)):
        raise InputError(f"{p}: campaign.object_ids = {ids!r}: expected one integer id per object")


def _regular(p: Path, what: str) -> None:
    """The campaign's own files are regular files (a FIFO or a device would block or never end)."""
    try:
        st = p.stat()
    except OSError as e:
        raise InputError(f"{what} {p}: cannot read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{what} {p}: is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise InputError(f"{what} {p}: not a regular file")


@dataclass(frozen=True)
class JournalLine:
    """One line of the journal: its 1-based number, its record (None when the line is bad) and what is
    wrong with it (None when the record is well formed)."""

    lineno: int
    record: dict | None
    problem: str | None


def read_journal_lines(directory: Path) -> list[JournalLine]:
    """Every non-blank line of the journal, each parsed and type-checked
    (:meth:`rig.episode.record.EpisodeRecord.from_json`). A last line cut short by a kill (not JSON, nothing
    but blank or NUL bytes after it) is dropped; any other bad line is returned with its problem."""
    p = Path(directory) / JOURNAL
    if not p.exists() and not p.is_symlink():
        return []
    _regular(p, "journal")
    try:
        raw = p.read_bytes()
    except IsADirectoryError:
        raise InputError(f"{p}: is a directory, not a journal") from None
    except OSError as e:
        raise InputError(f"{p}: cannot read ({e.strerror})") from None
    lines = raw.split(b"\n")
    out: list[JournalLine] = []

    def blank(b: bytes) -> bool:
        return not b.strip(b" \t\r\x00")

    for i, line in enumerate(lines):
        if blank(line):
            continue
        where = f"{p}: line {i + 1}"
        try:
            data = json.loads(line.decode("utf-8"))
        except (UnicodeDecodeError, json.JSONDecodeError, RecursionError):   # RecursionError: nested too deeply
            if all(blank(rest) for rest in lines[i + 1:]):
                break  # a line cut by a kill
            out.append(JournalLine(i + 1, None, f"{where}: not a JSON line"))
            continue
        try:
            EpisodeRecord.from_json(data, where=where)
        except InputError as e:
            out.append(JournalLine(i + 1, data if isinstance(data, dict) else None, str(e)))
            continue
        out.append(JournalLine(i + 1, data, None))
    return out


def read_journal(directory: Path) -> list[EpisodeRecord]:
    """The records of the journal (typed: read by attribute, ``r.invalid``; ``r.to_json()`` is the line's
    values), every line type-checked; a last line cut short by a kill is dropped, any other bad line is an
    InputError naming the file and the line."""
    out = []
    for line in read_journal_lines(directory):
        if line.problem is not None:
            raise InputError(line.problem)
        out.append(EpisodeRecord.from_json(line.record))
    return out


def wall_times_s(records: list[EpisodeRecord], where: Path) -> list[float]:
    """The records' measured ``wall_time_s`` (every line this rig writes has one); InputError naming the first
    record without one (``where``: the journal's campaign directory)."""
    out = []
    for r in records:
        if r.wall_time_s is None:
            raise InputError(f"{Path(where) / JOURNAL}: episode {r.episode_id} has no wall_time_s")
        out.append(r.wall_time_s)
    return out


def mcap_path(directory: Path, object_name: str, attempt: int) -> Path:
    return Path(directory) / "episodes" / object_name / f"{attempt:03d}.mcap"


def canonical_order(records: list[dict], object_ids: dict[str, int]) -> list[dict]:
    return sorted(records, key=lambda r: (object_ids.get(r["object"], 10**6), r["object"], r["attempt"]))


def summarize(records: list[dict], objects: list[str]) -> dict[str, Any]:
    """Counts and rates per object and in total."""
    def block(rs: list[dict]) -> dict[str, Any]:
        valid = [r for r in rs if r.get("invalid") is None]
        s = sum(1 for r in valid if r.get("success"))
        st = sum(1 for r in valid if r.get("stable"))
        n = len(valid)
        return {"attempts": len(rs), "valid": n, "invalid": len(rs) - n, "success": s, "stable": st,
                "success_not_stable": s - st,
                "success_rate": s / n if n else None, "stable_rate": st / n if n else None,
                "upright": sum(1 for r in rs if r.get("placement") == "upright"),
                "drop": sum(1 for r in rs if r.get("placement") == "drop"),
                "invalid_tries": sum(len(r.get("retries") or []) for r in rs)}
    per = {name: block([r for r in records if r["object"] == name]) for name in objects}
    return {"objects": per, "total": block(records)}


def write_journal(directory: Path, records: list[dict]) -> None:
    """Rewrite the whole journal atomically (one JSON line per record, in the given order)."""
    atomic_write(Path(directory) / JOURNAL, "".join(json.dumps(r) + "\n" for r in records))


class JournalAppender:
    """Appends records to the journal, each flushed and fsynced before the next (a kill loses at most the
    line being written, which :func:`read_journal` drops)."""

    def __init__(self, directory: Path):
        self._path = Path(directory) / JOURNAL
        self._f = open(self._path, "a", encoding="utf-8")

    def append(self, record: dict) -> None:
        try:
            self._f.write(json.dumps(record) + "\n")
            self._f.flush()
            os.fsync(self._f.fileno())
        except OSError as e:
            raise OSError(e.errno, e.strerror, str(self._path)) from None

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> JournalAppender:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            self.close()
        except OSError:
            if exc_type is None:
                raise             # else the error in flight is the one to report
