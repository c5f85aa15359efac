"""The live view: the episode stream served over the Foxglove WebSocket protocol while it is simulated.

A :class:`LiveServer` owns a ``foxglove.Context`` with one channel per topic of an episode file (the same
names and schemas, :func:`rig.io.mcap_writer.channel_schemas`) and the ``foxglove-sdk`` WebSocket server
sharing it. The episode runner feeds it the messages of :mod:`rig.io.episode_messages` as they are made
(:mod:`rig.io.live_episode`), so a viewer connected to ``ws://HOST:PORT`` sees the topics and payloads the file
gets, while the file is written as before. Nothing here runs unless the live view was asked for.

- **Protocol.** The SDK (0.30) speaks the subprotocol ``foxglove.sdk.v1`` only: Foxglove, and Lichtblick 1.22.1
  or later, connect; older Lichtblick and Foxglove Studio builds (``foxglove.websocket.v1`` only) are refused
  during the handshake.
- **Clock.** The server advertises the ``time`` capability and broadcasts the episode's time (episode start +
  sim time, the file's clock) with every ``/tf`` sample, so the viewer's clock, the message timestamps and the
  transforms agree as they do when the file is played back. At each episode start the clock is stepped back
  and the session cleared, which a viewer treats like a seek: it drops the previous episode's entities and
  transforms, and its time bar starts at the new episode.
- **Schemas after a new session.** A viewer that receives the new session's ``serverInfo`` forgets the message
  definitions it had parsed from the advertised channels and parses them again only when a channel is
  advertised or unadvertised (Lichtblick 1.28's WebSocket player:
  packages/suite-base/src/players/FoxgloveWebSocketPlayer/index.ts, its ``serverInfo`` and ``advertise``
  handlers). It carries the Foxglove schemas itself, but without a definition of ``rig.EpisodeRecord`` its
  message paths into ``/episode/result`` do not resolve, and the Raw Messages panel waits for ever. And the
  new session's seek clears the 3D panel when the viewer next renders, after the episode's opening (fixed
  frames, scene) sent right after the session may have come in: the robot, the table and the object were gone
  from the second episode on. So the channels of :data:`READVERTISED` (every topic but the streams of
  :data:`NOT_LATCHED`) are advertised again, as new channels, right after the session is cleared; a viewer
  subscribes to them again once it has taken in the session and gets their latest message then (late
  viewers, below).
- **Pace.** ``speed`` is simulated seconds per wall second: 1 plays the episode at the real rig's pace (the
  simulation is faster), 0 streams as fast as it simulates.
- **Rates.** The stream carries every pose sample of the file (``/tf`` at the file's 30 Hz or more of sim time),
  grouped into at most :data:`rig.io.live_episode.TF_MESSAGES_HZ` messages per second of sim time
  (:mod:`rig.io.live_episode`), and the clock moves with each group. A live viewer estimates a topic's rate as its
  messages since the session began over the time since, with the time read when it last updated its panels
  (Lichtblick 1.28: ``isTopicHighFrequency`` and ``calculateStaticItemFrequency`` under
  packages/suite-base/src/players/utils/ and .../util/, the WebSocket player's ``message`` handler), and warns
  "High frequency topics detected" above 60 Hz. Counted from the first message, the file's own ``/tf`` reads
  66 Hz at its second sample; and while a viewer's panels are busy (seconds, for a software renderer on a
  loaded machine) the messages it takes in meanwhile all count against the time it read before. So each
  session's clock starts :data:`LEAD_IN_NS` (1 s) before the episode's first message (the time bar shows that
  second, empty), and with groups of ``/tf`` at 15 Hz the estimate stays under 60 Hz through a viewer stall of
  up to 3.9 s of sim time (1 + 15 s <= 60 x 1 s); per-sample messages (42 Hz) would warn after 1.4 s.
- **Late viewers.** The server keeps nothing a client missed, so the latest message of every topic sent once
  or rarely (everything but ``/tf`` and ``/episode/phase``) is kept for the episode and sent again when a
  client subscribes to its topic: a viewer connecting mid-episode still gets the fixed frames, the scene,
  the images and the record.
- **Refused subscriptions.** The SDK (0.30) sends a channel's advertisement before it records the channel as
  advertised to that client (rust/foxglove/src/websocket/connected_client.rs, ``advertise_channels``), so a
  client that answers at once, on a loaded machine, can have its subscription refused as one to an unknown
  channel: the SDK logs the refusal (logger ``foxglove.websocket.connected_client``), sends the client an error
  and nothing more, and that topic stayed empty in the viewer for the whole episode. The server reads those log
  records (:class:`_RefusalLog`) and advertises a refused topic's channel again, as a new channel, the next time
  the episode sends a message or moves the clock (at most :data:`READVERTISE_LIMIT` times a topic and episode);
  the viewer subscribes again and gets the topic's latest message. A refusal for a channel no longer served (a
  slow viewer subscribing after the channel was advertised again) needs nothing: the new channel's
  advertisement follows. With the SDK's logging turned off (``FOXGLOVE_LOG_LEVEL=off``) no refusal is seen.
- **Address.** 127.0.0.1 unless another host is named; the stream is unauthenticated and unencrypted, so the
  command line warns when the address is not a loopback one.
- **Clients cannot hold the command.** Nothing the rig does waits on a client: sending never blocks (the SDK
  queues at most 1024 messages per client and drops the oldest of a client that does not read), the wait for
  a first viewer is bounded (``wait_s``), and so is the stop. The SDK's own ``stop()`` waits for every
  connection's task, and it puts no time limit on a WebSocket handshake: one idle TCP connection (or a client
  that never reads, or one that sent half a request) kept it, and the command, waiting for ever. So
  :meth:`LiveServer.close` runs ``stop()`` in a thread and gives the connections :data:`CLOSE_GRACE_S` to
  close; the connections still open then are shut down (``shutdown(2)`` on their sockets: their tasks end at
  once), and a stop still not done :data:`CLOSE_GRACE_S` later is left behind with one line on stderr (the
  process exits all the same). The servers stop at the end of the command, while a stop signal still takes the
  command's path (:func:`rig.signals.at_command_end`): SIGTERM during the stop ends it with the usual line.
"""

from __future__ import annotations

import atexit
import contextlib
import ipaddress
import logging
import math
import os
import re
import socket
import stat
import sys
import threading
import time
from dataclasses import dataclass, replace

from foxglove.websocket import ChannelView, Client, ServerListener

from rig import signals
from rig.errors import InputError, say
from rig.io.mcap_writer import channel_schemas, forget_channel
from rig.io.topics import TOPIC_PHASE, TOPIC_TF, TOPICS

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
#: The WebSocket subprotocol of the foxglove-sdk server, and the viewers that offer it.
SUBPROTOCOL = "foxglove.sdk.v1"
VIEWERS = "Foxglove, or Lichtblick 1.22.1 or later"
#: Topics not sent again to a client that subscribes late (a new message comes within 1/30 s, or the topic is
#: a log whose earlier lines would be repeated to every other client).
NOT_LATCHED = frozenset({TOPIC_TF, TOPIC_PHASE})
#: Topics advertised again after each new session, so that a viewer subscribes again and gets their latest
#: message after it has taken in the session (module docstring); not the streams, whose next message comes soon.
READVERTISED = frozenset(TOPICS) - NOT_LATCHED
#: Each session's clock starts this long before its episode's first message (module docstring, "Rates").
LEAD_IN_NS = 1_000_000_000
_LINGER_S = 0.3          # time given to the server to send what is queued before it stops
#: How long a stopping server waits for its connections to close before it shuts them down, s (and again for
#: its stop to end after that); a viewer closes at once (module docstring, "Clients cannot hold the command").
CLOSE_GRACE_S = 3.0
_SETTLE_S = 0.5          # after a viewer's first subscription, time for its other panels to subscribe
#: How many times a topic's channel is advertised again in one episode after the SDK refused a subscription
#: to it (module docstring, "Refused subscriptions").
READVERTISE_LIMIT = 3
#: The SDK's logger, and its line, for a subscription to a channel it does not hold as advertised.
SDK_CLIENT_LOGGER = "foxglove.websocket.connected_client"
_REFUSED = re.compile(r"attempted to subscribe to unknown channel: (\d+)")


@dataclass(frozen=True)
class LiveOptions:
    """Where and how fast to serve (picklable: local campaign workers get their own copy)."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    speed: float = 1.0       # sim s per wall s; 0 = as fast as the simulation runs
    wait_s: float = 5.0      # before the first episode, wait this long for a viewer to subscribe

    def for_worker(self, k: int) -> LiveOptions:
        """The options of local campaign worker ``k`` (port + k)."""
        return replace(self, port=self.port + int(k))

    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_live_options(host: str, port: int, speed: float, ports: int = 1) -> LiveOptions:
    """The options of ``--live-host``, ``--live-port``, ``--live-speed`` for ``ports`` servers (port,
    port + 1, ...); InputError naming the value when one is bad or a port is already in use."""
    if not host:
        raise InputError("--live-host '': expected a host name or address")
    if not 1 <= port <= 65535 - (ports - 1):
        raise InputError(f"--live-port {port}: expected 1..{65535 - (ports - 1)}"
                         + (f" ({ports} workers serve port .. port + {ports - 1})" if ports > 1 else ""))
    if not math.isfinite(speed) or speed < 0:
        raise InputError(f"--live-speed {speed}: expected a number >= 0 (0 = as fast as it simulates)")
    for p in range(port, port + ports):
        try:
            infos = socket.getaddrinfo(host, p, type=socket.SOCK_STREAM)
        except socket.gaierror as e:
            raise InputError(f"--live-host {host}: {e.strerror}") from None
        family, kind, proto, _, addr = infos[0]
        with socket.socket(family, kind, proto) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind(addr)
            except OSError as e:
                what = f"--live-port {port}" if p == port else f"--live-port {port} (port {p}, worker {p - port})"
                raise InputError(f"{what}: cannot listen on {host}: {e.strerror}") from None
    return LiveOptions(host=host, port=int(port), speed=float(speed))


class _Listener(ServerListener):
    """The server's callbacks: a subscription latches the topic's last message to the new subscriber; every
    other callback is ``ServerListener``'s (nothing to do)."""

    def __init__(self, server: LiveServer):
        self._server = server

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self._server._on_subscribe(channel.topic)


class _RefusalLog(logging.Filter):
    """Collects the channel ids of the subscriptions the SDK refused as unknown (module docstring, "Refused
    subscriptions"). A filter on the SDK's logger, not a handler, so the records go where they went before
    (stderr, when logging is not set up); it lets every record through. Called on the SDK's threads, with its
    locks held: it only records."""

    def __init__(self) -> None:
        super().__init__()
        self.refused: set[int] = set()
        self._ids_lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        with contextlib.suppress(Exception):          # a log filter must never raise into the SDK
            m = _REFUSED.search(record.getMessage())
            if m:
                with self._ids_lock:
                    self.refused.add(int(m.group(1)))
        return True

    def take(self) -> set[int]:
        with self._ids_lock:
            ids, self.refused = self.refused, set()
        return ids


class LiveServer:
    """A Foxglove WebSocket server with the channels of an episode file; see the module docstring."""

    def __init__(self, options: LiveOptions, name: str = "supermarket6dof-rig", color_format: str = "raw"):
        import foxglove
        from foxglove import Context
        from foxglove.websocket import Capability


        self.options = options
        self._ctx = Context()
        self._schemas = channel_schemas(color_format)
        self._channels = {t: self._channel(t) for t in TOPICS}
        self._lock = threading.Lock()
        self._latched: dict[str, tuple[int, bytes]] = {}
        self._subscribed = threading.Event()
        self._clock_ns: int | None = None
        self._origin: tuple[float, int] | None = None    # (wall s, episode ns) the pace counts from
        self._refusals = _RefusalLog()
        self._readvertised: dict[str, int] = {}          # topic -> times advertised again this episode
        logging.getLogger(SDK_CLIENT_LOGGER).addFilter(self._refusals)
        try:
            self._server = foxglove.start_server(name=name, host=options.host, port=options.port,
                                                 capabilities=[Capability.Time], server_listener=_Listener(self),
                                                 context=self._ctx)
        except RuntimeError as e:
            logging.getLogger(SDK_CLIENT_LOGGER).removeFilter(self._refusals)
            raise InputError(f"--live-port {options.port}: cannot serve on {options.host} ({e})") from None

    def _channel(self, topic: str):
        from foxglove import Channel
        schema, encoding = self._schemas[topic]
        return Channel(topic, schema=schema, message_encoding=encoding, context=self._ctx)

    @property
    def port(self) -> int:
        return self._server.port

    def wait_for_viewer(self, timeout_s: float) -> bool:
        """Block until a client has subscribed to a topic (then a moment more, for the rest of its
        subscriptions), at most ``timeout_s``; whether one did."""
        if timeout_s <= 0 or not self._subscribed.wait(float(timeout_s)):
            return self._subscribed.is_set()
        time.sleep(_SETTLE_S)
        return True

    def begin_episode(self, start_ns: int) -> None:
        """A new episode starts at ``start_ns``: viewers drop the previous one (see the module docstring)."""
        with self._lock:
            self._latched.clear()
        self._readvertised.clear()
        if self._clock_ns is not None:            # a previous episode to drop (the first needs no new session)
            self._server.broadcast_time(max(0, self._clock_ns - 1))   # back in time: a seek for the viewer
            self._server.clear_session()
            for topic in sorted(READVERTISED):    # the viewers forgot these schemas (module docstring)
                self._advertise_again(topic)
        self._server.broadcast_time(max(0, int(start_ns) - LEAD_IN_NS))    # the lead-in (module docstring)
        self._clock_ns = int(start_ns)
        self._server.broadcast_time(self._clock_ns)
        self._origin = (time.perf_counter(), int(start_ns))

    def _advertise_again(self, topic: str) -> None:
        """Replace ``topic``'s channel by a new one: unadvertised first, one channel per topic at any time."""
        with self._lock:
            forget_channel(self._channels[topic])
            self._channels[topic] = self._channel(topic)

    def _answer_refusals(self) -> None:
        """Advertise again the served channels whose subscription the SDK refused (module docstring)."""
        if not self._refusals.refused:
            return
        ids = self._refusals.take()
        for topic in sorted(t for t, ch in self._channels.items() if ch.id() in ids):
            if self._readvertised.get(topic, 0) < READVERTISE_LIMIT:
                self._readvertised[topic] = self._readvertised.get(topic, 0) + 1
                self._advertise_again(topic)

    def channel_id(self, topic: str) -> int:
        """The id of the channel now serving ``topic``."""
        return int(self._channels[topic].id())

    def advance(self, t_ns: int) -> None:
        """The episode reached ``t_ns``: wait for the pace, then move the viewers' clock."""
        self._answer_refusals()
        if self.options.speed > 0 and self._origin is not None:
            wall0, ns0 = self._origin
            ahead = wall0 + (int(t_ns) - ns0) / 1e9 / self.options.speed - time.perf_counter()
            if ahead > 0:
                time.sleep(ahead)
        if self._clock_ns is None or t_ns > self._clock_ns:
            self._clock_ns = int(t_ns)
            self._server.broadcast_time(self._clock_ns)

    def publish(self, topic: str, t_ns: int, payload: bytes) -> None:
        """Send one message (kept for late subscribers unless its topic is in :data:`NOT_LATCHED`)."""
        self._answer_refusals()
        if topic not in NOT_LATCHED:
            with self._lock:
                self._latched[topic] = (int(t_ns), payload)
        self._channels[topic].log(payload, log_time=int(t_ns))

    def _on_subscribe(self, topic: str) -> None:
        with self._lock:
            kept, channel = self._latched.get(topic), self._channels[topic]
        if kept is not None:
            channel.log(kept[1], log_time=kept[0])
        self._subscribed.set()

    def close(self) -> None:
        """Stop serving (after a moment for what is queued to go out), within about 2 x :data:`CLOSE_GRACE_S`
        whatever the clients do; idempotent. A stop signal meanwhile raises as anywhere else, and the
        connections are shut down all the same."""
        port = self._server.port
        if port:
            stopper = threading.Thread(target=self._server.stop, name=f"live-stop-{port}", daemon=True)
            try:
                if self._subscribed.is_set():
                    time.sleep(_LINGER_S)
            finally:
                stopper.start()                 # (a stop signal in the linger: stopped all the same)
                try:
                    stopper.join(CLOSE_GRACE_S)
                finally:
                    if stopper.is_alive():      # a client holds the stop (or a signal came): end its connection
                        shut = shut_down_connections(port)
                        stopper.join(CLOSE_GRACE_S)
                        if stopper.is_alive():
                            say(f"live: {self.options.url()}: the server did not stop ({shut} connection(s) "
                                f"shut down); leaving it")
        logging.getLogger(SDK_CLIENT_LOGGER).removeFilter(self._refusals)
        for ch in self._channels.values():
            forget_channel(ch)


def shut_down_connections(port: int) -> int:
    """Shut down (``shutdown(2)``, both ways; the descriptor stays its owner's) every TCP connection of this
    process whose local port is ``port``: the accepted connections of a server listening there. The tasks of
    the SDK's server reading or writing them then end at once. Returns how many there were."""
    shut = 0
    for fd in _open_fds():
        with contextlib.suppress(OSError):
            if not stat.S_ISSOCK(os.fstat(fd).st_mode):
                continue
            sock = socket.socket(fileno=fd)
            try:
                if sock.family in (socket.AF_INET, socket.AF_INET6) and sock.getsockname()[1] == port:
                    sock.getpeername()          # connected (OSError for the listening socket)
                    sock.shutdown(socket.SHUT_RDWR)
                    shut += 1
            finally:
                sock.detach()                   # not closed: the server closes its own descriptor
    return shut


def _open_fds() -> list[int]:
    """This process's open file descriptors (``/proc/self/fd`` on Linux, else every number below the limit)."""
    try:
        return sorted(int(n) for n in os.listdir("/proc/self/fd") if n.isdigit())
    except OSError:
        return list(range(3, os.sysconf("SC_OPEN_MAX")))


_SERVERS: dict[tuple[str, int], LiveServer] = {}
_AT_EXIT: list = []          # close_all, once registered with atexit (the fallback outside a command)


def serve(options: LiveOptions) -> LiveServer:
    """This process's server for ``options`` (started on first use and kept for every later episode, so that a
    viewer stays connected from one object to the next); on start it says where it serves (stderr) and waits up
    to ``options.wait_s`` for a viewer. Stopped at the end of the command (:func:`rig.signals.at_command_end`),
    else at exit."""
    key = (options.host, options.port)
    server = _SERVERS.get(key)
    if server is not None:
        server.options = options
    else:
        server = LiveServer(options)
        _SERVERS[key] = server
        print(f"live: serving {options.url()} for {VIEWERS}", file=sys.stderr, flush=True)
        if len(_SERVERS) == 1:
            signals.at_command_end(close_all)
            if not _AT_EXIT:
                _AT_EXIT.append(atexit.register(close_all))
        server.wait_for_viewer(options.wait_s)
    return server


def close_all() -> None:
    """Stop every server this process started."""
    while _SERVERS:
        _, server = _SERVERS.popitem()
        server.close()
