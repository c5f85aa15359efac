"""No command waits for ever on something outside it: a live-view client that connects and does nothing, never
reads or sends garbage; a campaign worker that stops making progress (SIGSTOP); a bug in a worker, which stops
the run with its traceback in a log rather than being retried as an invalid episode; a huge mesh in ``objects
import``. Each command is a separate process with a timeout, so a hang fails the test instead of stalling it."""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import trimesh
from conftest import ROOT, children, collect, comparable, default_signals, last_line
from test_live import free_port

from rig.atomic import is_temporary
from rig.campaign.check import check_campaign
from rig.campaign.journal import read_journal
from rig.campaign.pool import STALL_ENV
from rig.model.objects.importer import MAX_IMPORT_FACES

HANG_S = 240          # a command that has not ended by then hangs (its work takes well under a minute)


def _spawn(*args, env=None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, str(ROOT / "collect.py"), *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, preexec_fn=default_signals, env=env)


def _connect(port: int, proc: subprocess.Popen | None = None, timeout_s: float = HANG_S) -> socket.socket:
    """A TCP connection to ``port`` once something listens there (while ``proc`` runs)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s and (proc is None or proc.poll() is None):
        try:
            return socket.create_connection(("127.0.0.1", port), timeout=5)
        except OSError:
            time.sleep(0.02)
    raise AssertionError(f"nothing listened on port {port}")


def _slow_client(port: int, proc=None) -> socket.socket:
    """A client that completes the WebSocket handshake, subscribes to every channel, and then never reads: its
    receive buffer fills, and the server's writes to it wait."""
    s = _connect(port, proc)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(("GET / HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
               "Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
    payload = json.dumps({"op": "subscribe",
                          "subscriptions": [{"id": i, "channelId": i} for i in range(1, 40)]}).encode()
    mask = os.urandom(4)
    s.sendall(bytes([0x81, 0x80 | 126]) + struct.pack(">H", len(payload)) + mask
              + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))
    return s


def _garbage_client(port: int, proc=None) -> socket.socket:
    s = _connect(port, proc)
    s.sendall(os.urandom(2000))
    return s


def _half_request_client(port: int, proc=None) -> socket.socket:
    """The start of an HTTP request, never finished (the handshake waits for the rest)."""
    s = _connect(port, proc)
    s.sendall(b"GET / HTTP/1.1\r\nHost: localhost\r\nUpgrade: websocket\r\nX-Filler: ")
    return s


# ------------------------------------------------------------------------------------------- 1. the live view


@pytest.mark.slow
def test_trial_live_ends_with_idle_slow_and_garbage_clients(tmp_path):
    port = free_port()
    out = tmp_path / "e.mcap"
    p = _spawn("trial", "--object", "salt", "--seed", "2", "--live", "--live-port", port, "--live-speed", "0",
               "--out", out)
    clients = []
    try:
        clients = [_connect(port, p), _slow_client(port, p), _garbage_client(port, p), _half_request_client(port, p)]
        _, err = p.communicate(timeout=HANG_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
        for c in clients:
            c.close()
    assert p.returncode == 0, err[-3000:]
    assert out.is_file() and "Traceback" not in err


@pytest.mark.slow
def test_sigterm_while_the_live_server_stops_gives_the_promised_line(tmp_path):
    """The work is done (the episode file is written) and an idle client holds the server's stop: SIGTERM then
    takes the path of every other stop (exit 1, ``error: interrupted by SIGTERM``)."""
    port = free_port()
    out = tmp_path / "e.mcap"
    p = _spawn("trial", "--object", "salt", "--seed", "2", "--live", "--live-port", port, "--live-speed", "0",
               "--out", out)
    idle = None
    try:
        idle = _connect(port, p)
        t0 = time.monotonic()
        while not out.exists() and p.poll() is None and time.monotonic() - t0 < HANG_S:
            time.sleep(0.01)
        assert out.exists(), p.communicate(timeout=HANG_S)[1][-3000:]
        p.send_signal(signal.SIGTERM)    # the stop gives the idle connection 3 s before it shuts it down
        _, err = p.communicate(timeout=HANG_S)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
        if idle is not None:
            idle.close()
    assert p.returncode == 1, (p.returncode, err[-3000:])
    assert last_line(err) == "error: interrupted by SIGTERM" and "Traceback" not in err


_CLOSE_WITH_CLIENTS = """
import socket, sys
sys.path.insert(0, sys.argv[1])
from test_no_hang import _connect, _slow_client, _garbage_client, _half_request_client
from rig.io.live import LiveOptions, LiveServer
server = LiveServer(LiveOptions(port=0, speed=0.0))
clients = [_connect(server.port), _slow_client(server.port), _garbage_client(server.port),
           _half_request_client(server.port)]
server.begin_episode(1_000)
for k in range(2000):                       # more than the slow client's buffers take
    server.publish("/tf", 1_000 + k, bytes(20_000))
port = server.port
server.close()
with socket.socket() as s:                  # the port is free again
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind(("127.0.0.1", port))
clients[0].settimeout(10)
print("closed", server.port, clients[0].recv(1))    # the idle connection was ended, not left open
"""


def test_a_server_stops_whatever_its_clients_do(tmp_path):
    r = subprocess.run([sys.executable, "-c", _CLOSE_WITH_CLIENTS, str(ROOT / "tests")], capture_output=True,
                       text=True, timeout=HANG_S, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.strip() == "closed 0 b''", r.stderr[-3000:]


# ------------------------------------------------------------------------------------------- 2. campaign workers

ARGS = ["--objects", "diced_tomatoes_can,salt", "--attempts", "4", "--upright", "2", "--seed", "5"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    d = tmp_path_factory.mktemp("nohang") / "ref"
    collect("run", *ARGS, "--workers", "1", "--no-progress", "--out", d, check=True)
    return d


def _workers(pid: int) -> list[int]:
    return [c for c in children(pid) if b"resource_tracker" not in Path(f"/proc/{c}/cmdline").read_bytes()]


def _journal_lines(d: Path) -> int:
    j = d / "episodes.jsonl"
    return len(j.read_text().splitlines()) if j.exists() else 0


def _wait_for(cond, proc) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < HANG_S and proc.poll() is None:
        if cond():
            return True
        time.sleep(0.05)
    return False


def _finish(p: subprocess.Popen) -> str:
    try:
        return p.communicate(timeout=HANG_S)[1]
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()


def _signal_a_worker(d: Path, sig: int, env=None) -> tuple[subprocess.Popen, int, str]:
    """A two-worker run of ARGS into ``d``; once it has journalled an attempt, ``sig`` to its first worker; the
    run waited for: (the process, the worker's pid, its stderr)."""
    p = _spawn("run", *ARGS, "--workers", "2", "--no-progress", "--out", d, env=env)
    try:
        assert _wait_for(lambda: _journal_lines(d) >= 1 and len(_workers(p.pid)) >= 2, p)
        worker = _workers(p.pid)[0]
        os.kill(worker, sig)
    finally:
        err = _finish(p)
    return p, worker, err


@pytest.mark.slow
def test_a_stopped_worker_is_killed_and_its_stream_moves(reference, tmp_path):
    """SIGSTOP on a worker: the watchdog reports it in one line, kills it and gives its stream to a fresh
    worker; the run ends as an undisturbed one (the same records)."""
    d = tmp_path / "stall"
    env = dict(os.environ, **{STALL_ENV: "45"})      # over any attempt's time here, under the 60 s floor
    p, stopped, err = _signal_a_worker(d, signal.SIGSTOP, env)
    assert p.returncode == 0, err[-3000:]
    stalls = [line for line in err.splitlines() if "made no progress" in line]
    assert len(stalls) == 1 and f"(pid {stalled_pid(stalls[0])})" in stalls[0], err[-3000:]
    assert stalled_pid(stalls[0]) == stopped and not Path(f"/proc/{stopped}").exists()
    assert comparable(d) == comparable(reference) and check_campaign(d) == []
    assert not [f for f in d.rglob("*") if is_temporary(f.name)]


def stalled_pid(line: str) -> int:
    return int(line.split("(pid ", 1)[1].split(")", 1)[0])


def test_a_bad_stall_limit_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv(STALL_ENV, "soon")
    r = collect("run", *ARGS, "--workers", "2", "--out", tmp_path / "c")
    assert r.returncode == 2 and last_line(r.stderr) == f"error: {STALL_ENV}=soon: expected a number of seconds > 0"
    assert not (tmp_path / "c").exists()


def _copy_of_the_rig(tmp_path: Path) -> Path:
    """The program and its objects in a folder of their own (an object's files can be broken there)."""
    copy = tmp_path / "rig_copy"
    copy.mkdir()
    for name in ("rig", "objects", "assets"):
        shutil.copytree(ROOT / name, copy / name, ignore=shutil.ignore_patterns("__pycache__"))
    for name in ("collect.py", "pyproject.toml"):
        shutil.copy2(ROOT / name, copy / name)
    return copy


@pytest.mark.slow
@pytest.mark.parametrize("workers", [2, 1])
def test_a_fault_in_a_worker_stops_the_run_with_its_traceback_in_a_log(reference, tmp_path, workers):
    """An exception that is not the rig's "attempt cannot be run" (here: a bug planted in a copy of the rig's
    code, a ValueError in the close of salt's episodes, which the episode runner used to record as an invalid
    episode and retry) stops the run with exit 1: one line naming the object, the attempt, the log and the
    resume command; the traceback in the log; nothing retried as invalid. Resume, once the bug is gone,
    completes the campaign as an undisturbed run. The same with one worker (the command's own process)."""
    copy = _copy_of_the_rig(tmp_path)
    close = copy / "rig" / "episode" / "phases" / "close.py"
    fixed = close.read_text()
    planted = fixed.replace("def run(ctx: EpisodeContext) -> CloseResult:\n",
                            "def run(ctx: EpisodeContext) -> CloseResult:\n"
                            "    if ctx.rig.obj.name == 'salt':\n"
                            "        raise ValueError('a bug planted by the test')\n", 1)
    assert planted != fixed
    close.write_text(planted)
    d = tmp_path / "fault"
    env = dict(os.environ, PYTHONPATH=str(copy))
    cmd = [sys.executable, str(copy / "collect.py"), "run", *ARGS, "--workers", str(workers), "--no-progress",
           "--out", str(d)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=HANG_S, cwd=copy, env=env)
    assert r.returncode == 1, r.stderr[-3000:]
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr[-3000:]
    line = last_line(r.stderr)
    logs = sorted((d / "logs").glob("error-*.log"))
    assert len(logs) == 1
    assert "salt attempt 0" in line and "ValueError" in line and str(logs[0]) in line and "--resume" in line
    text = logs[0].read_text()
    assert "Traceback" in text and "close.py" in text and "a bug planted by the test" in text
    assert not [rec for rec in read_journal(d) if rec.object == "salt"]     # not an invalid episode
    close.write_text(fixed)
    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=HANG_S, cwd=copy, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert comparable(d) == comparable(reference)


@pytest.mark.slow
def test_a_killed_worker_is_reported_in_one_line(reference, tmp_path):
    d = tmp_path / "killed"
    p, victim, err = _signal_a_worker(d, signal.SIGKILL)
    assert p.returncode == 1 and "Traceback" not in err, err[-3000:]
    assert len(err.strip().splitlines()) == 1, err
    line = last_line(err)
    logs = sorted((d / "logs").glob("error-*.log"))
    assert f"pid {victim}" in line and "SIGKILL" in line and len(logs) == 1 and str(logs[0]) in line
    assert "--resume" in line
    r = collect("run", *ARGS, "--workers", "2", "--no-progress", "--out", d, "--resume")
    assert r.returncode == 0, r.stderr[-3000:]
    assert comparable(d) == comparable(reference)


# ------------------------------------------------------------------------------------------- 3. objects import


def _write_ply(path: Path, vertices, faces) -> None:
    """A binary little-endian PLY of a triangle mesh."""
    v = np.asarray(vertices, "<f4")
    f = np.zeros(len(faces), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    f["n"], f["i"] = 3, faces
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(v)}\nproperty float x\n"
              f"property float y\nproperty float z\nelement face {len(f)}\n"
              "property list uchar int vertex_indices\nend_header\n")
    path.write_bytes(header.encode() + v.tobytes() + f.tobytes())


def _bumpy_sphere(subdivisions: int) -> tuple[np.ndarray, np.ndarray]:
    """A closed, concave all over (a sphere of 5 cm with bumps of 30%): CoACD works long on it."""
    m = trimesh.creation.icosphere(subdivisions=subdivisions)
    v = np.asarray(m.vertices)
    theta, phi = np.arctan2(v[:, 1], v[:, 0]), np.arccos(np.clip(v[:, 2], -1.0, 1.0))
    return v * (0.05 * (1 + 0.3 * np.sin(5 * theta) * np.sin(4 * phi)))[:, None], np.asarray(m.faces)


def _import(copy: Path, *args) -> list[str]:
    return [sys.executable, str(copy / "collect.py"), "objects", "import", *map(str, args)]


def test_an_import_over_the_face_limit_is_refused_at_once(tmp_path):
    copy = _copy_of_the_rig(tmp_path)
    v, f = _bumpy_sphere(8)                               # 1,310,720 faces
    ply = tmp_path / "scan.ply"
    _write_ply(ply, v, f)
    obj = tmp_path / "scan.obj"                           # no count in the header: refused once read
    v7, f7 = _bumpy_sphere(7)                             # 327,680 faces
    trimesh.Trimesh(v7, f7, process=False).export(obj)
    for mesh, faces in ((ply, len(f)), (obj, len(f7))):
        r = subprocess.run(_import(copy, mesh, "--name", "scan", "--mass", "0.3"), capture_output=True, text=True,
                           timeout=HANG_S, cwd=copy, env=dict(os.environ, PYTHONPATH=str(copy)))
        assert r.returncode == 2, r.stderr[-3000:]
        assert last_line(r.stderr) == (f"error: {mesh}: {faces:,} faces, over the import limit of "
                                       f"{MAX_IMPORT_FACES:,}: decimate the mesh first (e.g. MeshLab's Quadric "
                                       "Edge Collapse Decimation) to 50,000 faces or fewer"), r.stderr[-3000:]
        assert not (copy / "objects" / "scan").exists()


@pytest.mark.slow
def test_sigterm_during_the_convex_decomposition_ends_the_import(tmp_path):
    copy = _copy_of_the_rig(tmp_path)
    v, f = _bumpy_sphere(5)                               # 20,480 faces: minutes of CoACD
    ply = tmp_path / "bumpy.ply"
    _write_ply(ply, v, f)
    p = subprocess.Popen(_import(copy, ply, "--name", "bumpy", "--mass", "0.3"), stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True, cwd=copy, preexec_fn=default_signals,
                         env=dict(os.environ, PYTHONPATH=str(copy)))
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(p.stderr.readline, "")), daemon=True)
    reader.start()
    try:
        assert _wait_for(lambda: any("into convex hulls" in line for line in lines), p), "".join(lines)[-3000:]
        assert _wait_for(lambda: children(p.pid), p)       # CoACD's own process
        decomposing = children(p.pid)
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=HANG_S)
        reader.join(30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    err = "".join(lines)
    assert p.returncode == 1 and last_line(err) == "error: interrupted by SIGTERM", err[-3000:]
    assert "Traceback" not in err and "objects import: reading" in err
    assert not (copy / "objects" / "bumpy").exists() and not (copy / "objects" / "imported.toml").exists()
    t0 = time.monotonic()
    while any(Path(f"/proc/{c}").exists() for c in decomposing) and time.monotonic() - t0 < 30:
        time.sleep(0.05)
    assert not any(Path(f"/proc/{c}").exists() for c in decomposing)
