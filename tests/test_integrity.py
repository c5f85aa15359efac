"""Campaign integrity against a hostile user: damaged files, two writers, signals, resume that verifies, malformed
data, impossible settings, full disks and read-only folders. Each test names the case it covers."""

import contextlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import ROOT, children, collect, comparable, default_signals, last_line, refused, tree

from rig.campaign import protocol
from rig.campaign.check import check_campaign
from rig.campaign.journal import read_journal
from rig.campaign.lock import CampaignLock
from rig.config import config_from_dict
from rig.errors import InputError

ARGS = ["--objects", "salt", "--attempts", "3", "--upright", "1", "--seed", "5"]
ARGS2 = ["--objects", "salt,soap_box", "--attempts", "4", "--upright", "2", "--seed", "5"]


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    d = tmp_path_factory.mktemp("integrity") / "ref"
    collect("run", *ARGS, "--out", d, "--no-progress", check=True)
    return d


@pytest.fixture
def copy(small, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(small, d)
    return d


def spawn_run(args, out, *extra):
    return subprocess.Popen([sys.executable, str(ROOT / "collect.py"), "run", *args, "--out", str(out),
                             "--no-progress", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=default_signals)


def spawn_running(args, out):
    """A run of ``args`` into ``out``, seen running: it has journalled an attempt and has not ended (killed
    when it is not seen so)."""
    p = spawn_run(args, out)
    try:
        assert wait_for(lambda: journal_lines(out) >= 1, proc=p), p.stderr.read() if p.poll() is not None else ""
        assert p.poll() is None, "the run ended before the test could see it running"
    except BaseException:
        p.kill()
        p.communicate(timeout=60)
        raise
    return p


def wait_for(cond, timeout=300, proc=None):
    t0 = time.time()
    while time.time() - t0 < timeout:
        if cond():
            return True
        if proc is not None and proc.poll() is not None:
            return cond()
        time.sleep(0.05)
    return False


def journal_lines(d):
    j = Path(d) / "episodes.jsonl"
    return len(j.read_text().splitlines()) if j.exists() else 0


def alive(pid):
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def temporaries(d):
    return [p for p in Path(d).rglob("*.tmp")]


# ------------------------------------------------------------------------------------ 1. check reads every byte


def test_check_catches_a_flipped_byte_a_cut_file_and_swapped_files(copy):
    f1 = copy / "episodes" / "salt" / "001.mcap"
    data = bytearray(f1.read_bytes())
    data[len(data) // 3] ^= 0x40
    f1.write_bytes(bytes(data))
    f2 = copy / "episodes" / "salt" / "002.mcap"
    f2.write_bytes(f2.read_bytes()[: f2.stat().st_size // 2])
    r = collect("check", copy)
    assert r.returncode == 1, r.stdout
    assert any(line.startswith("salt/001:") for line in r.stdout.splitlines()), r.stdout
    assert any(line.startswith("salt/002:") and "truncated" in line for line in r.stdout.splitlines()), r.stdout
    assert "ok: no violations" not in r.stdout


def test_check_catches_swapped_files_and_files_without_a_line(copy):
    a, b = copy / "episodes" / "salt" / "000.mcap", copy / "episodes" / "salt" / "001.mcap"
    da, db = a.read_bytes(), b.read_bytes()
    a.write_bytes(db)
    b.write_bytes(da)
    shutil.copy(a, copy / "episodes" / "salt" / "007.mcap")
    v = check_campaign(copy)
    text = "\n".join(v)
    assert "salt/000: the MCAP's record on /episode/result differs from the journal line" in text, text
    assert "salt/001:" in text and "episodes/salt/007.mcap: an episode file without a journal line" in text
    # the quick mode (summary and metadata only) is there on request and still sees the episode ids
    assert any("episode_id" in x for x in check_campaign(copy, quick=True))


def test_check_quick_flag(small):
    r = collect("check", "--quick", small)
    assert r.returncode == 0 and "ok: no violations" in r.stdout


# ------------------------------------------------------------------------------------ 2. one writer per campaign


def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    d = tmp_path / "held"
    d.mkdir()
    with CampaignLock.acquire(d):
        r = collect("run", *ARGS, "--out", d)
        refused(r, f"pid {os.getpid()}")
        assert sorted(p.name for p in d.iterdir()) == [".lock"]   # nothing written


def test_a_fresh_run_into_a_campaign_being_written_names_the_writer(copy):
    # the writer has written its config already: the refusal still names it (not "use --resume")
    before = tree(copy)
    with CampaignLock.acquire(copy):
        r = collect("run", *ARGS, "--out", copy)
        refused(r, f"pid {os.getpid()}")
        assert "being written by another run" in last_line(r.stderr)
    assert tree(copy) == before


@pytest.mark.slow
def test_a_running_campaign_refuses_writers_and_readers(tmp_path):
    d = tmp_path / "live"
    p = spawn_running(ARGS2, d)
    try:
        refused(collect("run", *ARGS2, "--out", d, "--resume"), f"pid {p.pid}")
        refused(collect("run", *ARGS2, "--out", d), None)
        for cmd in (["check", d], ["report", d], ["export", d, "--format", "supermarket6dof", "--to",
                                                   tmp_path / "ds"]):
            r = collect(*cmd)
            refused(r, "still running")
            assert f"pid {p.pid}" in last_line(r.stderr)
        assert not (tmp_path / "ds").exists() and not (d / "report.md").exists()
    finally:
        out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-3000:]
    assert check_campaign(d) == []


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["fresh", "resume"])
def test_two_writers_at_once_one_wins(small, tmp_path, mode):
    d = tmp_path / "two"
    extra = []
    if mode == "resume":
        shutil.copytree(small, d)
        lines = (d / "episodes.jsonl").read_text().splitlines()
        (d / "episodes.jsonl").write_text(lines[0] + "\n")     # two attempts left to run
        extra = ["--resume"]
    procs = [spawn_run(ARGS, d, *extra) for _ in range(2)]
    results = [p.communicate(timeout=600) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], [(p.returncode, e[-2000:]) for p, (_, e) in zip(procs, results)]
    loser = next(e for p, (_, e) in zip(procs, results) if p.returncode == 2)
    assert "pid" in last_line(loser) and "Traceback" not in loser
    assert check_campaign(d) == [] and comparable(d) == comparable(small)
    assert temporaries(d) == []


# ------------------------------------------------------------------------------------ 3. signals


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_stop_like_ctrl_c(tmp_path, sig):
    d = tmp_path / "sig"
    p = spawn_run(ARGS2, d, "--workers", "2")
    workers = []
    try:
        assert wait_for(lambda: journal_lines(d) >= 2, proc=p)
        assert p.poll() is None
        workers = children(p.pid)
        assert len(workers) >= 2
        t0 = time.time()
        p.send_signal(sig)
        _, err = p.communicate(timeout=30)
        took = time.time() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, err[-3000:]                      # what Ctrl-C gives
    assert took < 10
    last = last_line(err)
    assert last.startswith("error: interrupted by " + sig.name) and "Traceback" not in err
    assert "--resume" in last and f"--out {d}" in last
    assert wait_for(lambda: not any(alive(w) for w in workers), timeout=5), "a worker outlived the run"
    assert temporaries(d) == []
    from rig.io.mcap_reader import read_episode
    for f in (d / "episodes").rglob("*.mcap"):
        read_episode(f)                                         # every final name is whole
    cmd = last.split("resume with: ", 1)[1]
    assert cmd.startswith("python ") and "collect.py run " in cmd
    import shlex
    r = subprocess.run([sys.executable, *shlex.split(cmd)[1:]], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert check_campaign(d) == []


@pytest.mark.slow
def test_ctrl_c_with_two_workers_stops_at_once(tmp_path):
    d = tmp_path / "int"
    p = subprocess.Popen([sys.executable, str(ROOT / "collect.py"), "run", *ARGS2, "--out", str(d), "--no-progress",
                          "--workers", "2"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True, preexec_fn=default_signals)
    try:
        assert wait_for(lambda: journal_lines(d) >= 1, proc=p)
        workers = children(p.pid)
        t0 = time.time()
        os.killpg(p.pid, signal.SIGINT)                        # a terminal's Ctrl-C: the whole process group
        _, err = p.communicate(timeout=30)
        took = time.time() - t0
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1 and "--resume" in last_line(err), err[-2000:]
    # at once: well before the episodes running at the signal could have finished (the slowest journalled one
    # measures this machine's pace), however loaded the machine is
    slowest_s = max(r.wall_time_s for r in read_journal(d))
    assert took < max(1.5, 1.5 * slowest_s), (took, slowest_s)
    assert wait_for(lambda: not any(alive(w) for w in workers), timeout=10)
    assert temporaries(d) == []


@pytest.mark.slow
def test_workers_die_with_a_killed_parent(tmp_path):
    d = tmp_path / "k9"
    long = ["--objects", "salt,soap_box", "--attempts", "12", "--upright", "4", "--seed", "5"]
    p = spawn_run(long, d, "--workers", "2")
    try:
        assert wait_for(lambda: journal_lines(d) >= 1, proc=p)
        workers = children(p.pid)
        assert workers
        p.kill()
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    # each worker has ten episodes left (over 10 s): it must stop now, not when its work is done
    assert wait_for(lambda: not any(alive(w) for w in workers), timeout=4), "orphaned workers"
    n = journal_lines(d)
    time.sleep(1.0)
    assert journal_lines(d) == n
    names = {f.name for f in (d / "episodes").rglob("*.mcap")}
    time.sleep(0.5)
    assert {f.name for f in (d / "episodes").rglob("*.mcap")} == names   # nothing goes on writing


def _forked_child_under_stop_handlers(sig: int) -> tuple[bool, int]:
    """Fork inside :func:`rig.signals.stop_on_signals` after the parent took one stop signal; the child sends
    itself ``sig`` twice. Returns (the parent raised ``Interrupted``, the child's wait status)."""
    from rig.errors import Interrupted
    from rig.signals import stop_on_signals
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    signal.signal(signal.SIGINT, signal.default_int_handler)   # as in a terminal, however pytest was started
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    raised = False
    try:
        with stop_on_signals():
            try:
                os.kill(os.getpid(), sig)                       # the parent's first signal: later ones ignored
                time.sleep(1)
            except Interrupted:
                raised = True
            pid = os.fork()
            if pid == 0:                                        # the child: nothing but os calls, then _exit
                code = 4
                try:
                    os.kill(os.getpid(), sig)
                    os.kill(os.getpid(), sig)
                    time.sleep(2)
                except Interrupted:
                    code = 3                                    # took the parent's path
                except KeyboardInterrupt:
                    code = 5                                    # Python's own SIGINT path
                except BaseException:
                    code = 6
                os._exit(code)
            _, status = os.waitpid(pid, 0)
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
    return raised, status


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_process_forked_under_the_stop_handlers_takes_the_signal_as_before(sig):
    """Only the process that installed the stop handlers turns a signal into ``Interrupted`` and ignores the next:
    a forked worker that kept them survived its pool's terminate (a hang). In the fork, SIGTERM ends the process
    and SIGINT raises Python's ``KeyboardInterrupt``."""
    raised, status = _forked_child_under_stop_handlers(sig)
    assert raised
    if sig == signal.SIGTERM:
        assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGTERM, status
    else:
        assert os.WIFEXITED(status) and os.WEXITSTATUS(status) == 5, status


# ------------------------------------------------------------------------------------ 4. resume verifies


def _edit_line(d, episode_id, **changes):
    lines = (d / "episodes.jsonl").read_text().splitlines()
    out = []
    for line in lines:
        r = json.loads(line)
        if r["episode_id"] == episode_id:
            r.update(changes)
        out.append(json.dumps(r))
    (d / "episodes.jsonl").write_text("\n".join(out) + "\n")


@pytest.mark.parametrize("damage", ["other_seed", "truncated", "swapped", "bad_type", "labels"])
def test_resume_verifies_what_it_keeps_and_redoes_what_fails(small, copy, damage):
    eps = copy / "episodes" / "salt"
    if damage == "other_seed":
        _edit_line(copy, "salt/001", seed=protocol.episode_seed(6, 19, 1))
    elif damage == "truncated":
        f = eps / "001.mcap"
        f.write_bytes(f.read_bytes()[:-100])
    elif damage == "swapped":
        a, b = (eps / "001.mcap").read_bytes(), (eps / "002.mcap").read_bytes()
        (eps / "001.mcap").write_bytes(b)
        (eps / "002.mcap").write_bytes(a)
    elif damage == "bad_type":
        _edit_line(copy, "salt/001", seed="12")
    elif damage == "labels":
        rec = next(r for r in read_journal(copy) if r.episode_id == "salt/001")
        _edit_line(copy, "salt/001", success=not rec.success, stable=False)
    r = collect("run", *ARGS, "--out", copy, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "salt runs again from attempt 1" in r.stderr or "dropped" in r.stderr, r.stderr
    assert comparable(copy) == comparable(small)
    assert check_campaign(copy) == []


def test_resume_keeps_a_whole_campaign_untouched(small, copy):
    before = {p.name: p.stat().st_mtime_ns for p in (copy / "episodes" / "salt").iterdir()}
    r = collect("run", *ARGS, "--out", copy, "--resume", "--no-progress")
    assert r.returncode == 0 and "resume:" not in r.stderr, r.stderr
    assert {p.name: p.stat().st_mtime_ns for p in (copy / "episodes" / "salt").iterdir()} == before


def test_resume_removes_a_dead_writers_temporary_files(copy):
    junk = copy / "episodes" / "salt" / ".003.mcap.0123456789ab.tmp"
    junk.write_bytes(b"half")
    r = collect("run", *ARGS, "--out", copy, "--resume", "--no-progress")
    assert r.returncode == 0 and not junk.exists()


# ------------------------------------------------------------------------------------ 5. malformed data


def test_binary_and_directory_config_files_are_refused(tmp_path):
    b = tmp_path / "bin.toml"
    b.write_bytes(b"\xff\xfe\x00[gripper]\nforce_n = 60\n")
    for cmd in (["run", *ARGS, "--out", tmp_path / "o", "--config", b],
                ["trial", "--object", "salt", "--config", b],
                ["run", *ARGS, "--out", tmp_path / "o", "--config", tmp_path]):
        r = collect(*cmd)
        refused(r)
        assert "UTF-8" in last_line(r.stderr) or "directory" in last_line(r.stderr)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("damage, needle", [
    ("seed_type", "line 2: seed = 'x' is not a integer"),
    ("missing_key", "line 2: missing key 'pool'"),
    ("not_an_object", "line 2: expected a JSON object"),
    ("null_attempt", "line 2: attempt is null"),
    ("garbage", "line 2: not a JSON line"),
])
def test_malformed_journal_lines_name_the_file_and_line(copy, tmp_path, damage, needle):
    lines = (copy / "episodes.jsonl").read_text().splitlines()
    r = json.loads(lines[1])
    if damage == "seed_type":
        r["seed"] = "x"
    elif damage == "missing_key":
        del r["pool"]
    elif damage == "null_attempt":
        r["attempt"] = None
    lines[1] = {"not_an_object": "[1, 2]", "garbage": "{\"episode_id\": \x01"}.get(damage, json.dumps(r))
    (copy / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    c = collect("check", copy)
    assert c.returncode == 1 and needle in c.stdout and "Traceback" not in c.stderr, c.stdout + c.stderr
    refused(collect("report", copy), needle)
    refused(collect("export", copy, "--format", "supermarket6dof", "--to", tmp_path / "ds"), needle)
    assert not (tmp_path / "ds").exists() and not (copy / "report.md").exists()


def test_journal_or_config_that_is_a_directory(copy, tmp_path):
    (copy / "episodes.jsonl").unlink()
    (copy / "episodes.jsonl").mkdir()
    for cmd in (["check", copy], ["report", copy], ["export", copy, "--format", "supermarket6dof", "--to",
                                                     tmp_path / "ds"], ["run", *ARGS, "--out", copy, "--resume"]):
        refused(collect(*cmd), "directory")
    shutil.rmtree(copy / "episodes.jsonl")
    (copy / "config.toml").unlink()
    (copy / "config.toml").mkdir()
    for cmd in (["check", copy], ["report", copy], ["run", *ARGS, "--out", copy, "--resume"]):
        refused(collect(*cmd), "directory")


def test_binary_campaign_config(copy):
    (copy / "config.toml").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xff")
    for cmd in (["check", copy], ["report", copy], ["run", *ARGS, "--out", copy, "--resume"]):
        refused(collect(*cmd), "UTF-8")


def test_report_and_export_refuse_inconsistent_labels(copy, tmp_path):
    target = next(r for r in read_journal(copy) if r.invalid is None)
    _edit_line(copy, target.episode_id, success=False, stable=True)
    refused(collect("report", copy), "stable without success")
    refused(collect("export", copy, "--format", "supermarket6dof", "--to", tmp_path / "ds"), "stable without success")
    assert not (tmp_path / "ds").exists()


def test_a_non_utf8_config_attachment_is_refused(tmp_path, small):
    from mcap.writer import Writer

    from rig.io.episode_record import metadata_strings
    rec = comparable(small)[0]
    p = tmp_path / "bad.mcap"
    with open(p, "wb") as f:
        w = Writer(f)
        w.start()
        w.add_metadata("episode", metadata_strings(rec))
        w.add_attachment(0, 0, "config.toml", "application/toml", b"\xff\xfe[physics]\n")
        w.finish()
    refused(collect("replay", p), "UTF-8")


# ------------------------------------------------------------------------------------ 6. other cases


@pytest.mark.parametrize("value", [[-math.inf, 0.0], [0.0, math.inf], [math.nan, 0.1]])
def test_list_settings_must_be_finite(value):
    with pytest.raises(InputError, match="cloud.crop_x_m"):
        config_from_dict({"cloud": {"crop_x_m": value}})


@pytest.mark.parametrize("toml", [
    "[camera]\nwidth_px = 16\nheight_px = 16\ncx_px = 7.5\ncy_px = 7.5\n",
    "[camera]\nmin_range_m = 9.9\nmax_range_m = 12.0\n",
])
def test_a_configuration_that_can_never_work_is_refused_before_writing(tmp_path, toml):
    cfg = tmp_path / "c.toml"
    cfg.write_text(toml)
    d = tmp_path / "o"
    refused(collect("run", *ARGS, "--out", d, "--config", cfg), "camera")
    assert not d.exists()


def test_out_into_a_directory_that_is_not_a_campaign(tmp_path):
    d = tmp_path / "mine"
    d.mkdir()
    (d / "thesis.tex").write_text("precious")
    (d / "episodes.jsonl.bak").write_text("x")
    before = tree(d)
    refused(collect("run", *ARGS, "--out", d), "not empty")
    assert tree(d) == before
    refused(collect("run", *ARGS, "--out", ""), "--out ''")
    refused(collect("export", d, "--format", "supermarket6dof", "--to", ""), "--to ''")


def test_seeds_above_the_toml_range_are_refused(tmp_path):
    r = collect("run", *ARGS[:-1], str(2**63), "--out", tmp_path / "o")
    assert r.returncode == 2 and "2^63-1" in last_line(r.stderr) and not (tmp_path / "o").exists()
    import tomllib

    from rig.campaign.spec import CampaignSpec
    spec = CampaignSpec.from_args("salt", 3, 1, 2**63 - 1, None, tmp_path / "o")
    assert tomllib.loads(spec.config_text())["campaign"]["seed"] == 2**63 - 1
    with pytest.raises(InputError, match="2\\^63-1"):
        CampaignSpec.from_args("salt", 3, 1, 2**63, None, tmp_path / "o")


def test_a_failed_export_leaves_nothing(copy, tmp_path):
    f = copy / "episodes" / "salt" / "002.mcap"
    data = bytearray(f.read_bytes())
    data[len(data) // 2] ^= 0x01
    f.write_bytes(bytes(data))
    out = tmp_path / "new" / "ds"
    r = collect("export", copy, "--format", "supermarket6dof", "--to", out)
    refused(r, "002.mcap")
    assert not (tmp_path / "new").exists()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    refused(collect("export", copy, "--format", "supermarket6dof", "--to", blocker / "ds"), "--to")


@contextlib.contextmanager
def mounted_tmpfs(path, options):
    path.mkdir(parents=True, exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode(errors='replace').strip()})")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], capture_output=True)


def test_export_into_a_read_only_directory(small, tmp_path):
    with mounted_tmpfs(tmp_path / "ro", "ro,size=1m") as ro:
        r = collect("export", small, "--format", "supermarket6dof", "--to", ro)
        refused(r, "not writable")
        r = collect("export", small, "--format", "supermarket6dof", "--to", ro / "sub")
        refused(r, "--to")


def test_a_full_disk_is_one_line_naming_the_file_and_resume_finishes(small, tmp_path):
    """A real full disk: a 1.3 MB tmpfs (two episode files of about 0.6 MB fit, not three)."""
    with mounted_tmpfs(tmp_path / "tiny", "size=1300k") as tiny:
        d = tiny / "c"
        r = collect("run", *ARGS, "--out", d, "--no-progress")
        assert r.returncode == 1
        assert len(r.stderr.strip().splitlines()) <= 2, r.stderr[:3000]
        last = last_line(r.stderr)
        assert "no space left on device" in last and str(d / "episodes" / "salt") in last and "--resume" in last
        assert temporaries(d) == []
        n = len(read_journal(d))
        assert n >= 1
        subprocess.run(["mount", "-o", "remount,size=64m", str(tiny)], check=True)
        r = collect("run", *ARGS, "--out", d, "--resume", "--no-progress")
        assert r.returncode == 0, r.stderr[-2000:]
        assert comparable(d) == comparable(small) and check_campaign(d) == []


def test_full_disk_on_the_first_write_leaves_no_temporary_file(tmp_path, monkeypatch):
    """ENOSPC simulated (monkeypatched ``os.replace`` of the atomic writer) on config.toml."""
    import errno

    import rig.atomic as atomic

    def full(src, dst):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(atomic.os, "replace", full)
    d = tmp_path / "o"
    r = collect("run", *ARGS, "--out", d)
    assert r.returncode == 1 and last_line(r.stderr) == f"error: no space left on device: {d / 'config.toml'}"
    assert "Traceback" not in r.stderr
    assert not d.exists() or [p.name for p in d.iterdir()] == [], list(d.iterdir())


def test_report_is_written_atomically(small, tmp_path, monkeypatch):
    import errno

    import rig.atomic as atomic
    d = tmp_path / "r"
    shutil.copytree(small, d)
    collect("report", d, check=True)
    before = (d / "report.md").read_bytes()
    real = atomic.os.replace

    def full(src, dst):
        if str(dst).endswith("report.md"):
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst)

    monkeypatch.setattr(atomic.os, "replace", full)
    r = collect("report", d)
    assert r.returncode == 1 and "no space left on device" in last_line(r.stderr)
    assert (d / "report.md").read_bytes() == before and temporaries(d) == []


def test_the_sdks_logged_write_failures_become_one_oserror(capsys):
    """The MCAP SDK logs a failed write (a full disk) per message instead of raising: one OSError instead."""
    import errno
    import logging

    from rig.io.sdk_errors import SDK_LOGGER, raise_write_errors
    log = logging.getLogger(SDK_LOGGER)
    with pytest.raises(OSError) as e:
        with raise_write_errors("episodes/salt/001.mcap"):
            for _ in range(300):
                log.warning('error logging message: McapError(Io(Os { code: 28, kind: StorageFull, '
                            'message: "No space left on device" }))')
    assert e.value.errno == errno.ENOSPC and e.value.filename == "episodes/salt/001.mcap"
    assert "error logging message" not in capsys.readouterr().err
    with raise_write_errors("x.mcap"):
        pass                                                    # no failure, nothing raised
