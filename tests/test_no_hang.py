"""No command waits for ever on something outside it: a live-view client that connects and does nothing, never
reads or sends garbage; a campaign worker that stops making progress (SIGSTOP); a bug in a worker, which stops
the run with its traceback in a log rather than being retried as an invalid episode; a huge mesh in ``objects
import``. Each command is a separate process with a timeout, so a hang fails the test instead of stalling it."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import struct
import subprocess
import sys
import time

from conftest import ROOT, default_signals, last_line
from test_live import free_port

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
