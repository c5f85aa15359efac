"""What a viewer makes of the rig's messages: each message checked against the schema its channel advertises,
in an episode file and on the live stream, with Lichtblick's rules for the schemas themselves.

- :func:`message_checker`: a callable that returns the problems of one payload (a protobuf message must parse
  with the advertised ``FileDescriptorSet``; a JSON one must parse and validate against the advertised JSON
  Schema, draft 2020-12).
- :func:`lichtblick_schema_problems`: what Lichtblick 1.28's ``parseJsonSchema``
  (packages/mcap-support/src/parseJsonSchema.ts) refuses in a JSON Schema (it then refuses the whole channel):
  one type per property, ``oneOf`` only of numeric constants, array items of one type.
- :func:`file_problems`: every message of an episode file checked against its channel's schema.
- :class:`LichtblickClient`: a Foxglove WebSocket client that keeps the state Lichtblick 1.28's WebSocket player
  keeps (packages/suite-base/src/players/FoxgloveWebSocketPlayer/index.ts): each ``serverInfo`` empties its
  message definitions, which each ``advertise`` and ``unadvertise`` rebuilds from the channels it knows; it
  subscribes to every channel as it is advertised (again after an unadvertise), and checks every message
  against its channel's schema and that the viewer holds a definition of that schema when the message arrives
  (Lichtblick carries the ``foxglove.*`` schemas itself); per session, it notes the topics whose messages came
  on a subscription made in that session (``fresh``).
"""

from __future__ import annotations

import asyncio
import base64
import json
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

#: The schemas Lichtblick knows without an advertisement (its basicDatatypes hold Foxglove's schemas).
BUILT_IN_PREFIX = "foxglove."
#: The subprotocols Lichtblick 1.28 offers, in its order.
LICHTBLICK_SUBPROTOCOLS = ("foxglove.websocket.v1", "foxglove.sdk.v1")

Checker = Callable[[bytes], list]


def lichtblick_schema_problems(schema: dict, where: str = "") -> list[str]:
    """What Lichtblick's parseJsonSchema refuses in ``schema`` (an object schema), as messages; [] when none."""
    if schema.get("type") != "object":
        return [f"{where or 'root'}: expected \"type\": \"object\", got {schema.get('type')!r}"]
    out = []
    for name, sub in (schema.get("properties") or {}).items():
        path = f"{where}.{name}" if where else name
        if isinstance(sub.get("oneOf"), list):
            if not all(isinstance(a.get("const"), (int, float)) for a in sub["oneOf"]):
                out.append(f"{path}: oneOf alternatives must have number values")
            continue
        kind = sub.get("type")
        if kind in ("boolean", "number", "integer"):
            continue
        if kind == "string":
            if sub.get("contentEncoding") not in (None, "base64"):
                out.append(f"{path}: unsupported contentEncoding {sub['contentEncoding']!r}")
        elif kind == "object":
            out += lichtblick_schema_problems(sub, path)
        elif kind == "array":
            item = sub.get("items") or {}
            if item.get("type") == "object":
                out += lichtblick_schema_problems(item, path)
            elif item.get("type") not in ("boolean", "string", "number", "integer"):
                out.append(f"{path}: unsupported type {item.get('type')!r} for array items")
        else:
            out.append(f"{path}: unsupported type {kind!r}")
    return out


def message_checker(schema_name: str, schema_encoding: str, schema_data: bytes, message_encoding: str) -> Checker:
    """A function giving the problems of one payload on a channel with this schema (ValueError when the schema
    itself is unusable: malformed, or a JSON Schema Lichtblick refuses)."""
    if message_encoding == "json" and schema_encoding == "jsonschema":
        import jsonschema

        schema = json.loads(schema_data)
        jsonschema.Draft202012Validator.check_schema(schema)
        refused = lichtblick_schema_problems(schema)
        if refused:
            raise ValueError(f"{schema_name}: Lichtblick refuses this JSON Schema: {refused[0]}")
        validator = jsonschema.Draft202012Validator(schema)

        def check_json(payload: bytes) -> list:
            try:
                value = json.loads(payload)
            except ValueError as e:
                return [f"not JSON: {e}"]
            return [f"{'/'.join(map(str, e.absolute_path)) or '(root)'}: {e.message}"
                    for e in validator.iter_errors(value)]
        return check_json
    if message_encoding == "protobuf" and schema_encoding == "protobuf":
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        fds = descriptor_pb2.FileDescriptorSet.FromString(schema_data)
        pool = descriptor_pool.DescriptorPool()
        for fd in fds.file:
            pool.Add(fd)
        cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name))

        def check_protobuf(payload: bytes) -> list:
            try:
                cls.FromString(payload)
            except Exception as e:      # noqa: BLE001 - any decode error is the finding
                return [f"does not parse as {schema_name}: {e}"]
            return []
        return check_protobuf
    raise ValueError(f"{schema_name}: message encoding {message_encoding!r} with schema encoding "
                     f"{schema_encoding!r}")


def file_problems(path) -> list[str]:
    """Every message of the MCAP file ``path`` checked against its channel's schema: the problems found."""
    from mcap.reader import make_reader

    out, checkers = [], {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            if channel.id not in checkers:
                checkers[channel.id] = message_checker(schema.name, schema.encoding, schema.data,
                                                       channel.message_encoding)
            out += [f"{channel.topic} @ {message.log_time}: {p}" for p in checkers[channel.id](message.data)]
    return out


class WebSocketClient(threading.Thread):
    """A Foxglove WebSocket client in a thread: :meth:`frames` connects (retrying until the server is up) and
    yields each frame received until the server goes away, :meth:`stop` or ``timeout_s``; a subclass's
    :meth:`_main` handles them. An exception ends the thread and is kept in ``error`` for the test."""

    def __init__(self, port: int, subprotocols, timeout_s: float = 300):
        super().__init__(daemon=True)
        self.url = f"ws://127.0.0.1:{port}"
        self.subprotocols = list(subprotocols)
        self.timeout_s = timeout_s
        self.error: BaseException | None = None
        self.subscribed = threading.Event()
        self._halt = threading.Event()

    def stop(self) -> None:
        self._halt.set()

    def run(self) -> None:
        try:
            asyncio.run(self._main())
        except BaseException as e:          # reported by the test
            self.error = e

    async def _main(self) -> None:
        raise NotImplementedError

    async def frames(self):
        """``(ws, frame)`` for every frame received (text: str, binary: bytes), from one connection."""
        import websockets

        deadline = time.monotonic() + self.timeout_s
        while True:
            try:
                ws = await websockets.connect(self.url, subprotocols=self.subprotocols, max_size=None,
                                              open_timeout=5)
                break
            except OSError:
                if time.monotonic() > deadline or self._halt.is_set():
                    raise
                await asyncio.sleep(0.05)
        async with ws:
            while not self._halt.is_set() and time.monotonic() < deadline:
                try:
                    raw = await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    continue
                except websockets.ConnectionClosed:
                    return
                yield ws, raw


@dataclass
class _PlayerState:
    """What Lichtblick's WebSocket player holds of the server's channels: channel id -> advertised channel,
    their message checkers, subscription id -> channel id, subscription id -> the session it was made in, the
    schema names the viewer holds a definition of, and the next subscription id."""

    channels: dict[int, dict] = field(default_factory=dict)
    checkers: dict[int, Checker] = field(default_factory=dict)
    subscriptions: dict[int, int] = field(default_factory=dict)
    subscribed_in: dict[int, int] = field(default_factory=dict)
    definitions: set[str] = field(default_factory=set)
    next_sub: int = 1


class LichtblickClient(WebSocketClient):
    """A WebSocket client keeping the state Lichtblick's WebSocket player keeps (module docstring): records
    ``problems`` (a message its channel's schema refuses, or one the viewer holds no definition for) and the
    messages received, until the server goes away or :meth:`stop`."""

    def __init__(self, port: int, timeout_s: float = 300):
        super().__init__(port, LICHTBLICK_SUBPROTOCOLS, timeout_s)
        self.problems: list[str] = []
        self.messages: list[tuple[str, int, bytes]] = []      # (topic, log time ns, payload)
        self.sessions: list[str] = []
        #: per session, the topics whose messages came on a subscription made in that session: what comes on an
        #: older one may come before the viewer has taken in the new session, whose seek clears the 3D panel
        self.fresh: list[set[str]] = []

    async def _advertise(self, ws, op: dict, st: _PlayerState) -> None:
        subs = []
        for c in op["channels"]:
            data = (c["schema"].encode() if c.get("schemaEncoding") == "jsonschema"
                    else base64.b64decode(c["schema"]))
            try:
                st.checkers[c["id"]] = message_checker(c["schemaName"], c.get("schemaEncoding"), data,
                                                       c["encoding"])
            except Exception as e:      # noqa: BLE001 - the viewer refuses the channel
                self.problems.append(f"{c['topic']}: the channel's schema is refused: {e}")
                continue
            st.channels[c["id"]] = c
            st.subscriptions[st.next_sub] = c["id"]
            st.subscribed_in[st.next_sub] = len(self.sessions) - 1
            subs.append({"id": st.next_sub, "channelId": c["id"]})
            st.next_sub += 1
        st.definitions = {c["schemaName"] for c in st.channels.values()}
        if subs:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
            self.subscribed.set()

    @staticmethod
    def _unadvertise(op: dict, st: _PlayerState) -> None:
        gone = set(op["channelIds"])
        for sid in [s for s, cid in st.subscriptions.items() if cid in gone]:
            del st.subscriptions[sid]
        for cid in gone:
            st.channels.pop(cid, None)
        st.definitions = {c["schemaName"] for c in st.channels.values()}

    def _message(self, raw: bytes, st: _PlayerState) -> None:
        """Message data: subscription id, log time, payload."""
        sub, t_ns = struct.unpack_from("<IQ", raw, 1)
        if sub not in st.subscriptions:
            return                                # a subscription just cancelled
        c = st.channels[st.subscriptions[sub]]
        payload = bytes(raw[13:])
        self.messages.append((c["topic"], t_ns, payload))
        if st.subscribed_in[sub] == len(self.sessions) - 1:
            self.fresh[-1].add(c["topic"])
        name = c["schemaName"]
        if not name.startswith(BUILT_IN_PREFIX) and name not in st.definitions:
            self.problems.append(f"{c['topic']} @ {t_ns}: the viewer holds no definition of {name} "
                                 f"(a new session since it was advertised)")
        self.problems += [f"{c['topic']} @ {t_ns}: {p}" for p in st.checkers[c["id"]](payload)]

    async def _main(self) -> None:
        st = _PlayerState()
        async for ws, raw in self.frames():
            if isinstance(raw, str):
                op = json.loads(raw)
                if op["op"] == "serverInfo":
                    self.sessions.append(str(op.get("sessionId")))
                    self.fresh.append(set())
                    st.definitions = set()                          # the player's `#datatypes = new Map()`
                elif op["op"] == "advertise":
                    await self._advertise(ws, op, st)
                elif op["op"] == "unadvertise":
                    self._unadvertise(op, st)
            elif raw[0] == 0x01:
                self._message(raw, st)
