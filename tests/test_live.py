"""The live view: a real WebSocket client (``websockets``, speaking the Foxglove WebSocket protocol as Foxglove
and Lichtblick do) connects, subscribes to every topic and receives the episode as it is simulated: the same
topics and payloads as the file, with the server's clock on the episode's time."""

from __future__ import annotations

import json
import logging
import socket
import struct
import time
from collections import defaultdict

import pytest
from conftest import collect
from viewer_model import WebSocketClient

from rig.io import live as live_mod
from rig.io.live import LiveOptions, LiveServer
from rig.io.mcap_reader import read_episode
from rig.io.topics import TOPICS


def _ephemeral_low() -> int:
    """The lowest port the kernel gives a client socket as its own (Linux's ``ip_local_port_range``)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        return 32768                                            # Linux's default


def free_port(n: int = 1) -> int:
    """A port p such that p .. p + n - 1 are free now, below the ephemeral range: a viewer retrying to connect
    to a port inside that range can be given that very port as its own and connect to itself (TCP's
    simultaneous open), and the server's bind then fails with "address already in use"."""
    import random
    low = _ephemeral_low()
    start = 10000 if low - n > 11000 else 1024
    rng = random.Random()
    for _ in range(200):
        p = rng.randrange(start, max(start + 1, low - n))
        ok = True
        for q in range(p, p + n):
            with socket.socket() as s:
                try:
                    s.bind(("127.0.0.1", q))
                except OSError:
                    ok = False
        if ok:
            return p
    raise RuntimeError("no free ports")


class Viewer(WebSocketClient):
    """A WebSocket client in a thread: connects (retrying until the server is up), subscribes to every
    advertised channel (or to ``topics``), and records the messages and time broadcasts until the server
    goes away or ``stop()``."""

    def __init__(self, port: int, topics=None, subprotocols=("foxglove.sdk.v1",), timeout_s: float = 300):
        super().__init__(port, subprotocols, timeout_s)
        self.topics = None if topics is None else set(topics)
        self.messages: list[tuple[str, int, bytes]] = []   # (topic, log time ns, payload)
        self.times: list[int] = []
        self.server_info: list[dict] = []
        self.subprotocol = None

    async def _main(self) -> None:
        channels: dict[int, str] = {}
        async for ws, raw in self.frames():
            self.subprotocol = ws.subprotocol
            if isinstance(raw, str):
                op = json.loads(raw)
                if op["op"] == "serverInfo":
                    self.server_info.append(op)
                elif op["op"] == "advertise":
                    new = [c for c in op["channels"] if self.topics is None or c["topic"] in self.topics]
                    channels.update({c["id"]: c["topic"] for c in new})
                    await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                        {"id": c["id"], "channelId": c["id"]} for c in new]}))
                    self.subscribed.set()
            elif raw[0] == 0x01:                      # message data: sub id, log time, payload
                sub, t_ns = struct.unpack_from("<IQ", raw, 1)
                self.messages.append((channels[sub], t_ns, bytes(raw[13:])))
            elif raw[0] == 0x02:                      # time
                self.times.append(struct.unpack_from("<Q", raw, 1)[0])

    def by_topic(self) -> dict[str, list[tuple[int, bytes]]]:
        out = defaultdict(list)
        for topic, t, data in self.messages:
            if not out[topic] or out[topic][-1] != (t, data):     # a message sent again to a late subscriber
                out[topic].append((t, data))
        return dict(out)


def file_by_topic(path) -> dict[str, list[tuple[int, bytes]]]:
    out = defaultdict(list)
    for m in read_episode(path, decode=False)["messages"]:
        out[m.topic].append((m.log_time_ns, m.data))
    return dict(out)


@pytest.fixture
def no_servers_left():
    yield
    live_mod.close_all()


def test_trial_live_streams_the_files_messages(tmp_path, no_servers_left):
    port = free_port()
    viewer = Viewer(port)
    viewer.start()
    out = tmp_path / "live.mcap"
    r = collect("trial", "--object", "salt", "--seed", "2", "--live", "--live-port", port, "--live-speed", "0",
                "--out", out)
    assert r.returncode == 0, r.stderr[-3000:]
    assert f"live: serving ws://127.0.0.1:{port}" in r.stderr and "warning" not in r.stderr
    live_mod.close_all()                  # the process would stop its server at exit
    viewer.join(30)
    assert not viewer.is_alive() and viewer.error is None, viewer.error
    assert viewer.subprotocol == "foxglove.sdk.v1"
    assert "time" in viewer.server_info[0]["capabilities"]

    got, want = viewer.by_topic(), file_by_topic(out)
    assert set(got) == set(want) == set(TOPICS)
    for topic in ("/tf", "/tf_static", "/scene", "/camera/color/image", "/camera/depth/image"):
        assert got[topic] and got[topic][0][1], topic
    for topic in set(TOPICS) - {"/tf"}:   # the same payloads at the same times, in the same order
        assert got[topic] == want[topic], topic
    # /tf: every sample of the file, in order, grouped into messages at most 15 per second of sim time, each at
    # its newest sample's time (a FrameTransforms holding the samples' transforms: their messages concatenated)
    assert b"".join(d for _, d in got["/tf"]) == b"".join(d for _, d in want["/tf"])
    tf_times = [t for t, _ in want["/tf"]]
    sent_times = [t for t, _ in got["/tf"]]
    assert set(sent_times) <= set(tf_times) and sent_times == sorted(sent_times) and sent_times[-1] == tf_times[-1]
    duration_s = (tf_times[-1] - tf_times[0]) / 1e9
    phases = len(want["/episode/phase"])           # a group goes out early before a phase line or record
    assert len(sent_times) <= 1 + 15 * duration_s + phases + len(want["/episode/result"])
    assert len(sent_times) < len(tf_times) / 2
    # the clock: 1 s before the episode's start (the viewers' estimate of a rate counts from there), then
    # the time of every /tf message, never backwards within the episode
    start = want["/tf_static"][0][0]
    assert viewer.times[:2] == [start - 1_000_000_000, start] and viewer.times == sorted(viewer.times)
    assert set(viewer.times[2:]) <= set(sent_times) | {start}
    assert viewer.messages[-1][0] == "/episode/result"                  # the final record comes last


def test_a_late_viewer_gets_the_latest_of_each_topic_again():
    server = LiveServer(LiveOptions(port=0, speed=0.0))
    try:
        server.begin_episode(1_000)
        server.publish("/tf_static", 1_000, b"static")
        server.publish("/episode/phase", 1_000, b"a log line")
        server.publish("/episode/result", 1_000, b"first")
        server.publish("/episode/result", 2_000, b"second")
        server.advance(2_000)
        server.publish("/tf", 2_000, b"tf")
        viewer = Viewer(server.port, topics={"/tf_static", "/episode/result", "/episode/phase", "/tf"})
        viewer.start()
        assert viewer.subscribed.wait(20)
        time.sleep(0.5)
        server.advance(3_000)
        server.publish("/tf", 3_000, b"tf2")
        time.sleep(0.5)
        viewer.stop()
        viewer.join(10)
        assert viewer.error is None, viewer.error
        got = viewer.by_topic()
        assert got["/tf_static"] == [(1_000, b"static")] and got["/episode/result"] == [(2_000, b"second")]
        assert got["/tf"] == [(3_000, b"tf2")] and "/episode/phase" not in got     # not sent again
        # a new episode: the clock steps back (a seek for the viewer) and what was kept is dropped
        server.begin_episode(500)
        assert server._latched == {}
    finally:
        server.close()
        server.close()                    # idempotent


def _wait_for(condition, timeout_s: float = 10.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def test_a_subscription_the_sdk_refuses_gets_its_channel_advertised_again():
    """The SDK can refuse a subscription to a channel it has just advertised (rig.io.live, "Refused
    subscriptions"): its log line for a refusal is read (from a real refusal: a channel it never advertised), a
    refused served channel is advertised again on the next message, and the viewer subscribes to the new one
    and gets the topic's latest message on it; a refused channel not served changes nothing; and the topic is
    advertised again at most READVERTISE_LIMIT times in an episode."""
    from websockets.sync.client import connect

    server = LiveServer(LiveOptions(port=0, speed=0.0))
    try:
        server.begin_episode(1_000)
        server.publish("/scene", 1_000, b"scene")
        served = {t: server.channel_id(t) for t in TOPICS}
        unknown = max(served.values()) + 10_000
        with connect(f"ws://127.0.0.1:{server.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=5,
                     close_timeout=0.5) as ws:
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": unknown}]}))
            assert _wait_for(lambda: unknown in server._refusals.refused), "the SDK's refusal was not read"
        server.advance(2_000)
        assert {t: server.channel_id(t) for t in TOPICS} == served and not server._refusals.refused

        viewer = Viewer(server.port, topics={"/scene"})
        viewer.start()
        assert viewer.subscribed.wait(20)
        scenes = lambda: [m for m in viewer.messages if m[0] == "/scene"]      # noqa: E731
        assert _wait_for(lambda: len(scenes()) == 1)                            # the latest, on subscribing
        refuse = logging.getLogger(live_mod.SDK_CLIENT_LOGGER)
        refuse.error("Client 127.0.0.1:1 attempted to subscribe to unknown channel: %d", served["/scene"])
        server.advance(3_000)
        assert server.channel_id("/scene") != served["/scene"]
        assert {t: server.channel_id(t) for t in TOPICS if t != "/scene"} == \
            {t: c for t, c in served.items() if t != "/scene"}
        assert _wait_for(lambda: len(scenes()) == 2), "the viewer did not get the scene on the new channel"
        assert scenes()[1][1:] == (1_000, b"scene")
        ids = {server.channel_id("/scene")}
        for _ in range(live_mod.READVERTISE_LIMIT + 2):
            refuse.error("Client 127.0.0.1:1 attempted to subscribe to unknown channel: %d",
                         server.channel_id("/scene"))
            server.publish("/tf", 3_000, b"tf")
            ids.add(server.channel_id("/scene"))
        assert len(ids) == live_mod.READVERTISE_LIMIT          # one advertised again already, then two more
        viewer.stop()
        viewer.join(10)
        assert viewer.error is None, viewer.error
        server.begin_episode(4_000)                            # a new episode: the count starts again
        before = server.channel_id("/scene")
        refuse.error("Client 127.0.0.1:1 attempted to subscribe to unknown channel: %d", before)
        server.advance(4_000)
        assert server.channel_id("/scene") != before
    finally:
        server.close()
    assert not logging.getLogger(live_mod.SDK_CLIENT_LOGGER).filters        # the filter goes with the server


def test_viewers_without_the_sdk_subprotocol_are_refused():
    server = LiveServer(LiveOptions(port=0, speed=0.0))
    try:
        viewer = Viewer(server.port, subprotocols=["foxglove.websocket.v1"], timeout_s=5)
        viewer.start()
        viewer.join(20)
        assert viewer.error is not None and "400" in str(viewer.error)     # e.g. Foxglove Studio, Lichtblick < 1.22.1
    finally:
        server.close()


def test_live_pace_follows_sim_time():
    server = LiveServer(LiveOptions(port=0, speed=2.0))
    try:
        server.begin_episode(0)
        t0 = time.perf_counter()
        for k in range(1, 11):
            server.advance(k * 40_000_000)          # 0.4 s of sim time at 2x: 0.2 s
        assert 0.18 < time.perf_counter() - t0 < 3.0     # paced, not free-running (the lower bound); a loaded
                                                          # machine may add to the upper one
    finally:
        server.close()


def test_bad_live_options_are_refused(tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        cases = [
            (["--live-port", "9000"], "--live-port: needs --live"),
            (["--live", "--live-speed", "-1"], "--live-speed -1.0"),
            (["--live", "--live-port", str(port)], f"--live-port {port}: cannot listen"),
            (["--live", "--live-host", "no.such.host.invalid"], "--live-host no.such.host.invalid"),
        ]
        for args, message in cases:
            r = collect("trial", "--object", "salt", *args)
            assert r.returncode == 2, (args, r.stderr)
            last = r.stderr.strip().splitlines()[-1]
            assert last.startswith("error:") and message in last, (args, last)
    r = collect("trial", "--object", "salt", "--live", "--live-port", "0")
    assert r.returncode == 2 and "not a port" in r.stderr
    r = collect("run", "--objects", "salt", "--live", "--backend", "ray", "--out", tmp_path / "c")
    assert r.returncode == 2 and "--backend ray" in r.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "c").exists()
    # another address than loopback: said to be unauthenticated (the object is refused after that)
    r = collect("trial", "--object", "no_such_object", "--live", "--live-host", "0.0.0.0",
                "--live-port", str(free_port()))
    assert r.returncode == 2
    assert "warning: --live-host 0.0.0.0: the live stream is unauthenticated" in r.stderr


def test_off_by_default_nothing_is_served(monkeypatch, tmp_path):
    def no_server(*a, **k):
        raise AssertionError("a live server was started")

    monkeypatch.setattr(live_mod.LiveServer, "__init__", no_server)
    r = collect("trial", "--object", "salt", "--seed", "1", "--out", tmp_path / "x.mcap")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "live" not in r.stderr


@pytest.mark.slow
def test_run_live_worker_k_serves_port_plus_k(tmp_path, no_servers_left):
    port = free_port(2)
    viewers = [Viewer(port + k, topics={"/episode/result", "/tf", "/scene", "/camera/color/image"})
               for k in range(2)]
    for v in viewers:
        v.start()
    r = collect("run", "--objects", "salt,soap_box", "--attempts", "1", "--workers", "2", "--live",
                "--live-port", port, "--live-speed", "0", "--no-progress", "--out", tmp_path / "c")
    assert r.returncode == 0, r.stderr[-3000:]
    for v in viewers:                       # the worker processes ended: their servers are gone
        v.join(30)
        assert v.error is None, v.error
    objects = []
    for v in viewers:
        got = v.by_topic()
        assert got["/tf"] and got["/scene"] and got["/camera/color/image"]
        objects.append({json.loads(d)["object"] for _, d in got["/episode/result"]})
    assert sorted(o for s in objects for o in s) == ["salt", "soap_box"]      # one object per worker
