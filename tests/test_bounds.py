"""Readers with bounds, and bad input that must be one ``error:`` line: episode files that are zstd bombs, FIFOs,
directories or implausibly large; malformed records given to ``replay``; deeply nested TOML; over-long names;
settings that would exhaust the memory. Each command runs in its own process under a memory limit and a
timeout, so that a reader without bounds fails the test instead of exhausting the machine."""

import json
import os
import resource
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import zstandard
from conftest import ROOT, collect, refused
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, DataEnd, Footer, Header

from rig.campaign.journal import mcap_path
from rig.io import mcap_bounds
from rig.io.mcap_crc import MCAP_MAGIC

ARGS = ["--objects", "salt", "--attempts", "2", "--upright", "1", "--seed", "5"]
MEMORY_LIMIT = 3 << 30        # bytes of address space: enough for any command, far below a bomb's 4 GiB
TIMEOUT_S = 120               # a hang fails the test (a bounded refusal takes seconds)
BOMB_BYTES = 4 << 30


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


def bounded(*args, cwd=None):
    """``python collect.py ARGS`` in a process limited to :data:`MEMORY_LIMIT` and :data:`TIMEOUT_S`."""
    env = dict(os.environ, MUJOCO_GL="egl", PYOPENGL_PLATFORM="egl")
    return subprocess.run([sys.executable, str(ROOT / "collect.py"), *map(str, args)], capture_output=True,
                          text=True, cwd=cwd, timeout=TIMEOUT_S, env=env, preexec_fn=_limit_memory)


def zstd_bomb(declared: int | None = None, size: int = BOMB_BYTES) -> bytes:
    """A small MCAP file whose one chunk decompresses to ``size`` zero bytes (declaring ``declared``)."""
    c = zstandard.ZstdCompressor(level=1).compressobj()
    zeros = bytes(1 << 24)
    data = b"".join(c.compress(zeros) for _ in range(size // len(zeros))) + c.flush()
    b = RecordBuilder()
    Header(profile="", library="bomb").write(b)
    Chunk(compression="zstd", data=data, message_start_time=0, message_end_time=0, uncompressed_crc=0,
          uncompressed_size=size if declared is None else declared).write(b)
    DataEnd(data_section_crc=0).write(b)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(b)
    return MCAP_MAGIC + b.end() + MCAP_MAGIC


@pytest.fixture(scope="module")
def bomb(tmp_path_factory):
    p = tmp_path_factory.mktemp("bomb") / "bomb.mcap"
    p.write_bytes(zstd_bomb())
    return p


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("bounds") / "ref"
    collect("run", *ARGS, "--out", d, "--no-progress", check=True)
    return d


@pytest.fixture
def copy(small, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(small, d)
    return d


def make_bad(kind: str, path: Path, bomb: Path) -> str:
    """Put a bad episode file of ``kind`` at ``path``; returns the words its refusal names."""
    if path.exists() or path.is_symlink():
        path.unlink()
    if kind == "bomb":
        shutil.copyfile(bomb, path)
        return "more than the rig's largest chunk"
    if kind == "fifo":
        os.mkfifo(path)
        return "not a regular file (a FIFO)"
    if kind == "directory":
        path.mkdir()
        return "not a regular file (a directory)"
    with open(path, "wb") as f:           # sparse: no disk used
        f.truncate(100 << 30)
    return "larger than any episode file the rig writes"


KINDS = ["bomb", "fifo", "directory", "sparse"]
# the quick tier runs each command on the bomb; the other kinds of file run in the slow tier (each command is a
# process of its own)
TIERED_KINDS = [pytest.param(k, marks=() if k == "bomb" else pytest.mark.slow) for k in KINDS]


def test_the_bounds_follow_from_what_the_rig_writes(small):
    sizes = [p.stat().st_size for p in Path(small).rglob("*.mcap")]
    assert sizes and max(sizes) < mcap_bounds.MAX_FILE_BYTES // 100
    assert mcap_bounds.MAX_CHUNK_BYTES >= mcap_bounds.WRITER_CHUNK_BYTES + 3 * 1920 * 1080
    assert mcap_bounds.MAX_CHUNK_BYTES < BOMB_BYTES // 10
    assert mcap_bounds.MAX_FILE_BYTES < 1 << 30


@pytest.mark.parametrize("kind", TIERED_KINDS)
def test_replay_refuses_a_bad_episode_file_at_once(tmp_path, bomb, kind):
    needle = make_bad(kind, tmp_path / "x.mcap", bomb)
    refused(bounded("replay", tmp_path / "x.mcap"), needle)


def test_a_chunk_that_decompresses_to_more_than_it_declares(tmp_path):
    p = tmp_path / "liar.mcap"
    p.write_bytes(zstd_bomb(declared=2_000_000))
    refused(bounded("replay", p), "decompresses to more than the 2000000 bytes it declares")


@pytest.mark.parametrize("kind", TIERED_KINDS)
def test_check_reports_a_bad_episode_file_as_a_violation(copy, bomb, kind):
    needle = make_bad(kind, mcap_path(copy, "salt", 1), bomb)
    for quick in ([], ["--quick"]):
        r = bounded("check", copy, *quick)
        assert r.returncode == 1 and "Traceback" not in r.stderr, (r.stdout, r.stderr[-2000:])
        want = "no summary" if quick and kind == "bomb" else needle    # the quick check reads no chunk
        assert any("salt/001" in line and want in line for line in r.stdout.splitlines()), r.stdout


@pytest.mark.parametrize("kind", TIERED_KINDS)
def test_export_refuses_a_bad_episode_file(copy, tmp_path, bomb, kind):
    needle = make_bad(kind, mcap_path(copy, "salt", 1), bomb)
    refused(bounded("export", copy, "--format", "supermarket6dof", "--to", tmp_path / "ds"), needle)
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["bomb", "sparse"])
def test_resume_redoes_an_episode_whose_file_is_beyond_the_bounds(copy, small, bomb, kind):
    path = mcap_path(copy, "salt", 1)
    needle = make_bad(kind, path, bomb)
    r = bounded("run", *ARGS, "--out", copy, "--no-progress", "--resume")
    assert r.returncode == 0, r.stderr[-2000:]
    assert needle in r.stderr and "salt runs again from attempt 1" in r.stderr, r.stderr[-2000:]
    assert path.read_bytes() == mcap_path(small, "salt", 1).read_bytes()


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["fifo", "directory"])
def test_resume_refuses_an_episode_file_that_is_no_regular_file(copy, bomb, kind):
    make_bad(kind, mcap_path(copy, "salt", 1), bomb)
    refused(bounded("run", *ARGS, "--out", copy, "--no-progress", "--resume"), "not a regular file")


# ------------------------------------------------------------------------------- malformed records, bad input


def rewrite_record(src: Path, dst: Path, **changes) -> None:
    """``src`` written again to ``dst`` with ``changes`` in its episode record (on ``/episode/result`` and in
    the ``episode`` metadata record), every CRC valid."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    from rig.io.episode_record import metadata_strings
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metas = list(reader.iter_metadata())
        attachments = list(reader.iter_attachments())
        items = list(reader.iter_messages(log_time_order=False))
    with open(dst, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start(profile="", library="rewritten")
        for s in summary.schemas.values():
            w.register_schema(s.name, s.encoding, s.data)
        for c in summary.channels.values():
            w.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata)
        for _, ch, m in items:
            data = m.data
            if ch.topic == "/episode/result":
                data = json.dumps({**json.loads(data), **changes}).encode()
            w.add_message(m.channel_id, m.log_time, data, m.publish_time, m.sequence)
        for md in metas:
            meta = dict(md.metadata)
            if md.name == "episode":
                meta.update(metadata_strings(changes))
            w.add_metadata(md.name, meta)
        for a in attachments:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()


# the quick tier keeps the three the integrity issue named (a seed beyond 2^63-1, a fractional seed, a negative
# attempt); the other fields run in the slow tier (each replay is a process of its own)
@pytest.mark.parametrize("changes, needle", [
    pytest.param({"seed": 2**63}, "seed = 9223372036854775808"),
    pytest.param({"seed": -1}, "seed = -1", marks=pytest.mark.slow),
    pytest.param({"seed": 3.5}, "seed = 3.5"),
    pytest.param({"seed": "abc"}, "seed = 'abc'", marks=pytest.mark.slow),
    pytest.param({"attempt": -2}, "attempt = -2"),
    pytest.param({"attempt": [1]}, "attempt = [1]", marks=pytest.mark.slow),
    pytest.param({"scan_index": 7}, "scan_index = 7", marks=pytest.mark.slow),
    pytest.param({"success_ratio_before": "x"}, "success_ratio_before = 'x'", marks=pytest.mark.slow),
    pytest.param({"calibration_seed": 1.5}, "calibration_seed = 1.5", marks=pytest.mark.slow),
    pytest.param({"placement": 3}, "placement = 3", marks=pytest.mark.slow),
    pytest.param({"object": 5}, "object = 5", marks=pytest.mark.slow),
    pytest.param({"grip_force_setting_n": "strong"}, "grip_force_setting_n = 'strong'", marks=pytest.mark.slow),
])
def test_replay_refuses_a_malformed_record(small, tmp_path, changes, needle):
    p = tmp_path / "bad.mcap"
    rewrite_record(mcap_path(small, "salt", 0), p, **changes)
    refused(bounded("replay", p), needle)


@pytest.mark.slow
def test_a_rewritten_record_still_replays(small, tmp_path):
    p = tmp_path / "same.mcap"
    rewrite_record(mcap_path(small, "salt", 0), p)
    r = bounded("replay", p)
    assert r.returncode == 0 and r.stdout.startswith("match: salt/000"), (r.stdout, r.stderr[-2000:])


NESTED = "[camera]\nwidth_px = 640\n[x]\ny = " + "[" * 5000 + "]" * 5000 + "\n"


def test_a_deeply_nested_config_is_one_line(tmp_path):
    cfg = tmp_path / "deep.toml"
    cfg.write_text(NESTED)
    refused(bounded("trial", "--object", "salt", "--seed", "1", "--config", cfg), "nested too deeply")


@pytest.mark.parametrize("command", ["check", pytest.param("resume", marks=pytest.mark.slow)])
def test_a_deeply_nested_campaign_config_is_one_line(copy, command):
    (copy / "config.toml").write_text((copy / "config.toml").read_text() + NESTED.replace("[camera]", "[zz]"))
    args = ["check", copy] if command == "check" else ["run", *ARGS, "--out", copy, "--no-progress", "--resume"]
    refused(bounded(*args), "nested too deeply")


@pytest.mark.parametrize("what", [pytest.param("trial", marks=pytest.mark.slow), "run"])
def test_an_over_long_out_is_one_line(tmp_path, what):
    long = tmp_path / ("x" * 300)
    args = (["trial", "--object", "salt", "--seed", "1", "--out", f"{long}.mcap"] if what == "trial"
            else ["run", *ARGS, "--out", long, "--no-progress"])
    refused(bounded(*args), "file name too long")


def test_a_fifo_as_config_is_refused_at_once(tmp_path):
    fifo = tmp_path / "config.toml"
    os.mkfifo(fifo)
    refused(bounded("trial", "--object", "salt", "--seed", "1", "--config", fifo), "not a regular file")


def test_a_fifo_as_a_campaigns_config_is_refused_at_once(copy):
    (copy / "config.toml").unlink()
    os.mkfifo(copy / "config.toml")
    refused(bounded("check", copy), "not a regular file")


def test_out_of_memory_is_one_line(monkeypatch):
    from rig import cli

    def exhausted(a):
        raise MemoryError
    monkeypatch.setitem(cli.COMMANDS, "check", exhausted)     # what an input too large for the machine raises
    refused(collect("check", "somewhere"), "out of memory")


def test_a_deeply_nested_journal_line_is_a_violation(copy):
    j = copy / "episodes.jsonl"
    j.write_text("[" * 100000 + "]" * 100000 + "\n" + j.read_text())
    r = bounded("check", copy)
    assert r.returncode == 1 and "Traceback" not in r.stderr, r.stderr[-2000:]
    assert "line 1: not a JSON line" in r.stdout, r.stdout
