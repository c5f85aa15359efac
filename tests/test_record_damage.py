"""Episode MCAP files that must not be: a write that fails midway, inconsistent streams, damaged files (refused by
rig.io.mcap_reader and by the independent Node.js checker)."""

from __future__ import annotations

import dataclasses
import json
import struct
import subprocess
from pathlib import Path

import foxglove
import pytest
from conftest import node_checker
from foxglove.messages import Log, Timestamp
from record_scene import (  # noqa: F401 - model, sim, streams, episode: the module fixtures
    episode,
    make_streams,
    model,
    sim,
    streams,
)

from rig import atomic
from rig.errors import InputError
from rig.io import mcap_writer as rec
from rig.io.episode_record import metadata_strings
from rig.io.mcap_reader import read_episode
from rig.io.mcap_writer import write_episode_mcap


def test_an_error_mid_write_leaves_no_file(model, streams, tmp_path, monkeypatch):
    path = tmp_path / "ep.mcap"
    write_episode_mcap(path, model, streams)
    before = path.read_bytes()

    class FailingChannel(foxglove.Channel):
        logged = 0

        def log(self, msg, **kw):
            FailingChannel.logged += 1
            if FailingChannel.logged == 20:
                raise RuntimeError("disk on fire")
            return super().log(msg, **kw)

    monkeypatch.setattr(rec, "Channel", FailingChannel)
    with pytest.raises(RuntimeError, match="disk on fire"):
        write_episode_mcap(path, model, streams)
    assert path.read_bytes() == before                        # the old whole file is untouched
    new = tmp_path / "new.mcap"
    with pytest.raises(RuntimeError):
        FailingChannel.logged = 0
        write_episode_mcap(new, model, streams)
    assert not new.exists() and list(tmp_path.iterdir()) == [path]   # no temp file left behind
    monkeypatch.undo()

    def no_rename(*a, **k):
        raise OSError("rename failed")

    monkeypatch.setattr(atomic.os, "replace", no_rename)
    with pytest.raises(OSError):
        write_episode_mcap(new, model, streams)
    assert list(tmp_path.iterdir()) == [path]


def test_inconsistent_streams_are_refused(model, streams, tmp_path):
    bad = dataclasses.replace(streams, body_names=["world", "wrong"] + streams.body_names[2:])
    with pytest.raises(ValueError, match="body_names"):
        write_episode_mcap(tmp_path / "x.mcap", model, bad)
    bad = dataclasses.replace(streams, tf_xpos=streams.tf_xpos[:-1])
    with pytest.raises(ValueError, match="tf"):
        write_episode_mcap(tmp_path / "x.mcap", model, bad)
    assert not list(tmp_path.iterdir())


def _chunk_offset(data: bytes) -> int:
    pos = 8
    while pos < len(data) - 8:
        op, length = data[pos], struct.unpack_from("<Q", data, pos + 1)[0]
        if op == 0x06:
            return pos
        pos += 9 + length
    raise AssertionError("no chunk")


def _flip(data: bytes, at: int) -> bytes:
    b = bytearray(data)
    b[at] ^= 0x5A
    return bytes(b)


def _corrupt_files(episode, tmp_path) -> dict[str, Path]:
    path, _, ep = episode
    data = path.read_bytes()
    footer_summary_start = struct.unpack_from("<Q", data, len(data) - 8 - 20)[0]
    chunk = _chunk_offset(data)
    files = {
        "not an MCAP file": b"[physics]\ntimestep_s = 0.002\n" * 10,
        "truncated": data[: len(data) // 2],
        "chunk": _flip(data, chunk + 9 + 200),                       # inside the compressed records
        "attachment": _flip(data, data.index(ep["config_toml"].encode()) + 3),
        "summary": _flip(data, footer_summary_start + 12),
    }
    out = {}
    for name, content in files.items():
        p = tmp_path / f"{name.replace(' ', '_')}.mcap"
        p.write_bytes(content)
        out[name] = p
    return out


def test_bad_files_raise_input_error(episode, tmp_path):
    files = _corrupt_files(episode, tmp_path)
    with pytest.raises(InputError, match="not an MCAP file"):
        read_episode(files["not an MCAP file"])
    with pytest.raises(InputError, match="truncated"):
        read_episode(files["truncated"])
    for name in ("chunk", "attachment", "summary"):
        with pytest.raises(InputError, match="corrupt"):
            read_episode(files[name])
    with pytest.raises(InputError, match="cannot read"):
        read_episode(tmp_path / "missing.mcap")
    # a whole MCAP file without an episode record
    ctx = foxglove.Context()
    other = tmp_path / "other.mcap"
    with foxglove.open_mcap(other, context=ctx):
        ch = foxglove.Channel("/log", schema=Log.get_schema(), message_encoding="protobuf", context=ctx)
        ch.log(Log(timestamp=Timestamp(1, 0), message="hello").encode(), log_time=1_000_000_000)
    with pytest.raises(InputError, match="no episode record"):
        read_episode(other)
    # without /episode/result the record comes from the metadata strings
    only_meta = tmp_path / "meta.mcap"
    ctx = foxglove.Context()
    with foxglove.open_mcap(only_meta, context=ctx) as w:
        ch = foxglove.Channel("/log", schema=Log.get_schema(), message_encoding="protobuf", context=ctx)
        ch.log(Log(timestamp=Timestamp(1, 0), message="hello").encode(), log_time=1_000_000_000)
        w.write_metadata("episode", metadata_strings({"success": True, "pool": "top", "slip_mm": None}))
    assert read_episode(only_meta)["record"] == {"success": True, "pool": "top", "slip_mm": None}


def test_node_checker_agrees(episode, tmp_path):
    checker = node_checker()
    path, _, ep = episode
    run = subprocess.run([*checker, "--json", str(path)], capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    out = json.loads(run.stdout)
    assert out["topics"] == ep["topics"] and out["schemas"] == ep["schemas"]
    assert out["metadata"] == ["episode"] and out["attachments"] == ["config.toml"]
    for name, bad in _corrupt_files(episode, tmp_path).items():
        run = subprocess.run([*checker, str(bad)], capture_output=True, text=True, timeout=60)
        assert run.returncode == 1 and "error:" in run.stderr, name
    # a JSON schema a viewer cannot type (a type list) is refused too
    ctx = foxglove.Context()
    bad = tmp_path / "union.mcap"
    with foxglove.open_mcap(bad, context=ctx):
        ch = foxglove.Channel("/r", context=ctx, schema={"type": "object", "title": "r",
                                                         "properties": {"a": {"type": ["string", "null"]}}})
        ch.log({"a": None}, log_time=1)
    run = subprocess.run([*checker, str(bad)], capture_output=True, text=True, timeout=60)
    assert run.returncode == 1 and "JSON schema r.a" in run.stderr
