"""A Foxglove WebSocket server inside the node (foxglove-sdk), no bridge to install. docs/foxglove.md.

- Out: one channel per published topic, `cdr` messages with `ros2msg` schemas holding the full
  definition text (the bag writer's, record/schema.py); simulation time goes out as server time.
  A channel no client subscribes to is never built (`wanted`).
- In: client publish on the command topics (`cdr` or `json`) is checked here (size, channel,
  schema, encoding, decoding), turned into the rclpy message the DDS subscription would receive
  and queued for the node's own thread, which hands it to the same callback as DDS. What is
  refused here is queued too, so counting and warning happen on the node's thread.
- Services and parameters: a request is queued as a call for the node's thread; the server's
  thread waits for its answer.

The SDK calls the listener from its own threads; nothing here touches the world directly.
"""
from __future__ import annotations

import collections
import json
import os
import socket
import threading
import time
from concurrent.futures import Future, TimeoutError as FutureTimeout

import foxglove
from foxglove import Capability, Channel, Schema
from foxglove.websocket import ServerListener

from atom_previz.record.schema import share_dirs, full_definition

MAX_CLIENT_MESSAGE = 65536  # bytes: a client message larger than this is refused (a wrench is ~100)
INBOX_SIZE = 256  # client messages and calls waiting for the node's thread; beyond, new ones are dropped
CALL_TIMEOUT = 5.0  # s the server's thread waits for the node to answer a service call or parameter set
SEND_BACKLOG = 16  # per client: beyond, data drops its oldest; a full control queue disconnects the client
STOP_TIMEOUT = 1.0  # s the server gets to close its connections before those of clients not reading are cut
TIME_PERIOD = 0.2  # s wall between server-time broadcasts: a full control queue (SEND_BACKLOG) is 3 s unread
BEHIND_BYTES = 65536  # bytes waiting in a client connection's socket: that client is not keeping up
ENCODINGS = ("cdr", "json")


class ClientReject(ValueError):
    """A client message refused before it reaches the node's command path; .kind groups warnings."""

    def __init__(self, kind: str, text: str):
        super().__init__(text)
        self.kind = kind


def _type_names(type_name: str) -> set[str]:
    """'pkg/msg/T' and 'pkg/T': the two spellings clients use for a ROS 2 message type."""
    pkg, _, name = type_name.partition("/msg/")
    return {type_name, f"{pkg}/{name}"}


def srv_definitions(type_name: str) -> tuple[str, str]:
    """(request, response) definition texts of a service type 'pkg/srv/Name' (primitive fields only)."""
    pkg, _, name = type_name.partition("/srv/")
    for share in share_dirs():
        f = share / pkg / "srv" / f"{name}.srv"
        if f.is_file():
            lines = f.read_text(encoding="utf-8").splitlines()
            cut = next(i for i, ln in enumerate(lines) if ln.strip() == "---")
            return "\n".join(lines[:cut]).strip() + "\n", "\n".join(lines[cut + 1:]).strip() + "\n"
    raise LookupError(f"{type_name}: .srv not found")


# --- json -> rclpy message --------------------------------------------------------------------------
def _fill(msg, data, path: str):
    """Set the fields of rclpy message `msg` from a json object, checking names and types."""
    if not isinstance(data, dict):
        raise ValueError(f"{path or 'message'} must be an object")
    fields = msg.get_fields_and_field_types()
    for key, value in data.items():
        if key not in fields:
            raise ValueError(f"{path}{key}: no such field (fields: {', '.join(fields)})")
        kind = fields[key]
        current = getattr(msg, key)
        if hasattr(current, "get_fields_and_field_types"):
            _fill(current, value, f"{path}{key}.")
        elif kind in ("double", "float"):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{path}{key} must be a number")
            setattr(msg, key, float(value))
        elif kind.startswith("sequence<double") or kind.startswith("double["):
            if not isinstance(value, list) or any(isinstance(v, bool) or not isinstance(v, (int, float))
                                                  for v in value):
                raise ValueError(f"{path}{key} must be an array of numbers")
            setattr(msg, key, [float(v) for v in value])
        elif kind == "string":
            if not isinstance(value, str):
                raise ValueError(f"{path}{key} must be a string")
            setattr(msg, key, value)
        elif kind in ("int32", "uint32", "int64", "uint64", "uint8", "int8", "int16", "uint16"):
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{path}{key} must be an integer")
            setattr(msg, key, value)
        elif kind == "boolean":
            if not isinstance(value, bool):
                raise ValueError(f"{path}{key} must be true or false")
            setattr(msg, key, value)
        else:  # e.g. layout dimensions of a multi-array: accepted only when empty
            if value not in ([], {}, None):
                raise ValueError(f"{path}{key}: {kind} fields are not accepted over json")
    return msg


def decode(msg_class, encoding: str, data: bytes):
    """Client bytes -> an rclpy message; ValueError naming what is wrong."""
    if encoding == "cdr":
        from rclpy.serialization import deserialize_message

        try:
            return deserialize_message(data, msg_class)
        except Exception as e:  # noqa: BLE001 - rclpy raises plain exceptions on truncated/garbled CDR
            raise ValueError(f"undecodable cdr ({' '.join(str(e).split())[:120]})") from None
    try:
        obj = json.loads(bytes(data).decode("utf-8"), parse_constant=lambda c: float(c))
    except (UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"undecodable json ({e})") from None
    return _fill(msg_class(), obj, "")


# --- the server ---------------------------------------------------------------------------------------
class Inbox:
    """Bounded queue from the server's threads to the node's thread."""

    def __init__(self, size: int = INBOX_SIZE):
        self._q = collections.deque()
        self._size = size
        self._lock = threading.Lock()
        self.dropped = 0

    def put(self, item) -> bool:
        with self._lock:
            if len(self._q) >= self._size:
                self.dropped += 1
                return False
            self._q.append(item)
            return True

    def drain(self):
        with self._lock:
            items, self._q = list(self._q), collections.deque()
        return items


class FoxgloveServer(ServerListener):
    """The server, its channels, client publish, services and parameters for one node.

    `inputs`: topic -> (rclpy message class, handler(msg)) for client publish;
    `services`: name -> (srv type name, rclpy srv class, handler(request) -> response);
    `get_params()` -> {name: value}; `set_param(name, value)` -> '' or the reason it was refused;
    `reject(kind, text)` counts and warns (called on the node's thread); `assets(uri)` -> the bytes of a
    file a client asks for (a robot's meshes), or None (the SDK answers with an error)."""

    def __init__(self, host: str, port: int, *, name: str, inputs: dict, services: dict, get_params, set_param,
                 reject, assets=None):
        self.inputs = inputs
        self.get_params = get_params
        self.set_param = set_param
        self.reject = reject
        self.inbox = Inbox()
        self.client_channels: dict[tuple[int, int], tuple[str, str, str]] = {}  # (client, ch) -> topic, enc, schema
        self.channels: dict[str, Channel] = {}
        self._services = services
        self._server = foxglove.start_server(
            name=name, host=host, port=port, server_listener=self,
            capabilities=[Capability.ClientPublish, Capability.Parameters, Capability.Services, Capability.Time],
            supported_encodings=list(ENCODINGS), services=[self._service(n, *s) for n, s in services.items()],
            message_backlog_size=SEND_BACKLOG, asset_handler=assets)
        self.port = self._server.port
        self._time_sent = -TIME_PERIOD

    def dropped(self) -> int:
        """Client messages and calls dropped for a full inbox (the SDK does not report its own drops)."""
        return self.inbox.dropped

    def clients(self) -> tuple[int, int]:
        """(connected clients, those not keeping up): see connections()."""
        queued = connections(self.port)
        return len(queued), sum(q >= BEHIND_BYTES for q in queued)

    # --- out -------------------------------------------------------------------------------------
    def channel(self, topic: str, type_name: str) -> Channel:
        ch = self.channels.get(topic)
        if ch is None:
            schema = Schema(name=type_name, encoding="ros2msg", data=full_definition(type_name).encode())
            ch = self.channels[topic] = Channel(topic, schema=schema, message_encoding="cdr")
        return ch

    def wanted(self, topic: str) -> bool:
        ch = self.channels.get(topic)
        return ch is not None and ch.has_sinks()

    def log(self, topic: str, data: bytes, time_ns: int) -> None:
        ch = self.channels.get(topic)
        if ch is not None and ch.has_sinks():
            ch.log(bytes(data), log_time=time_ns)

    def time(self, time_ns: int) -> None:
        """Server time, at most every TIME_PERIOD s: it is a control message, and the SDK disconnects a client
        whose control queue is full (with every frame at 30 Hz: after half a second without reading)."""
        now = time.monotonic()
        if now - self._time_sent >= TIME_PERIOD:
            self._time_sent = now
            self._server.broadcast_time(time_ns)

    def stop(self) -> bool:
        return stop_server(self._server, self.port)

    # --- in: client publish (server threads) -------------------------------------------------------
    def on_client_advertise(self, client, channel) -> None:
        self.client_channels[(client.id, channel.id)] = (channel.topic, channel.encoding, channel.schema_name)
        try:
            self._check_channel(channel.topic, channel.encoding, channel.schema_name)
        except ClientReject as e:
            self.inbox.put(("reject", e.kind, str(e)))

    def on_client_unadvertise(self, client, client_channel_id: int) -> None:
        self.client_channels.pop((client.id, client_channel_id), None)

    def _check_channel(self, topic: str, encoding: str, schema_name: str):
        entry = self.inputs.get(topic)
        if entry is None:
            raise ClientReject("channel", f"foxglove: client channel {topic!r} is not a command topic "
                                          f"({', '.join(self.inputs)})")
        cls = entry[0]
        want = f"{cls.__module__.split('.')[0]}/msg/{cls.__name__}"
        if schema_name not in _type_names(want):
            raise ClientReject("schema", f"foxglove: client channel {topic}: schema {schema_name!r}, expected {want}")
        if encoding not in ENCODINGS:
            raise ClientReject("encoding", f"foxglove: client channel {topic}: encoding {encoding!r}, "
                                           f"expected one of {', '.join(ENCODINGS)}")
        return entry

    def on_message_data(self, client, client_channel_id: int, data: bytes) -> None:
        try:
            if len(data) > MAX_CLIENT_MESSAGE:
                raise ClientReject("size", f"foxglove: client message of {len(data)} bytes refused "
                                           f"(limit {MAX_CLIENT_MESSAGE})")
            info = self.client_channels.get((client.id, client_channel_id))
            if info is None:
                raise ClientReject("channel", f"foxglove: message on unadvertised client channel {client_channel_id}")
            topic, encoding, schema_name = info
            cls, handler = self._check_channel(topic, encoding, schema_name)
            try:
                msg = decode(cls, encoding, data)
            except ValueError as e:
                raise ClientReject("decode", f"foxglove: {topic}: {e}") from None
        except ClientReject as e:
            self.inbox.put(("reject", e.kind, str(e)))
            return
        self.inbox.put(("call", lambda: handler(msg), None))

    # --- services and parameters (server threads wait for the node's thread) --------------------------
    def _ask(self, fn):
        fut: Future = Future()
        if not self.inbox.put(("call", fn, fut)):
            raise RuntimeError("the node is busy (request queue full)")
        try:
            return fut.result(timeout=CALL_TIMEOUT)
        except FutureTimeout:
            raise RuntimeError(f"the node did not answer within {CALL_TIMEOUT:g} s") from None

    def _service(self, name: str, type_name: str, srv, handler):
        req_text, resp_text = srv_definitions(type_name)
        base = type_name.replace("/srv/", "/srv/")
        schema = foxglove.ServiceSchema(
            type_name,
            request=foxglove.MessageSchema(encoding="cdr", schema=Schema(
                name=base + "_Request", encoding="ros2msg", data=req_text.encode())),
            response=foxglove.MessageSchema(encoding="cdr", schema=Schema(
                name=base + "_Response", encoding="ros2msg", data=resp_text.encode())))

        def call(request):
            from rclpy.serialization import serialize_message

            enc = request.encoding
            payload = bytes(request.payload)
            if enc == "json" or (enc != "cdr" and not payload):
                req = _fill(srv.Request(), json.loads(payload.decode() or "{}"), "")
            elif enc == "cdr":  # a request without fields (Trigger) carries nothing to decode
                fields = srv.Request.get_fields_and_field_types()
                req = decode(srv.Request, "cdr", payload) if fields and payload else srv.Request()
            else:
                raise ValueError(f"service {name}: encoding {enc!r} not supported ({', '.join(ENCODINGS)})")
            resp = self._ask(lambda: handler(req, srv.Response()))
            if enc == "json":
                return json.dumps({k: getattr(resp, k) for k in resp.get_fields_and_field_types()}).encode()
            return serialize_message(resp)

        return foxglove.Service(name, schema=schema, handler=call)

    def _param_list(self, names=None) -> list:
        values = self._ask(self.get_params)
        out = []
        for k, v in values.items():
            if names and k not in names:
                continue
            if isinstance(v, float):
                out.append(foxglove.Parameter(k, value=v, type=foxglove.ParameterType.Float64))
            else:
                out.append(foxglove.Parameter(k, value=v))
        return out

    def on_get_parameters(self, client, param_names, request_id=None):
        return self._param_list(set(param_names))

    def on_set_parameters(self, client, parameters, request_id=None):
        def apply():
            reasons = []
            for prm in parameters:
                reason = self.set_param(prm.name, prm.get_value())
                if reason:
                    reasons.append(reason)
            return reasons

        reasons = self._ask(apply)
        for reason in reasons:
            self._server.publish_status(f"refused: {reason}", foxglove.StatusLevel.Warning)
        current = self._param_list()
        self._server.publish_parameter_values(current)
        return current

    # --- the node's thread -----------------------------------------------------------------------------
    def serve(self) -> None:
        """Run what the server's threads queued (called on the node's thread, every tick)."""
        for kind, a, b in self.inbox.drain():
            if kind == "reject":
                self.reject(a, b)
                continue
            try:
                result = a()
            except Exception as e:  # noqa: BLE001 - a failing request answers its caller, the node goes on
                if b is None:
                    raise
                b.set_exception(e)
                continue
            if b is not None:
                b.set_result(result)


def connections(port: int) -> list[int]:
    """Bytes waiting to be sent on each established connection of the server on `port` (Linux /proc/net/tcp;
    [] elsewhere). foxglove-sdk drops a slow client's oldest messages once its socket and queue are full,
    without saying how many, so the node counts the clients it is dropping for."""
    queued = []
    for name in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            with open(name) as f:
                rows = f.read().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            cols = row.split()
            if len(cols) > 4 and cols[3] == "01" and int(cols[1].rsplit(":", 1)[1], 16) == port:  # 01: ESTABLISHED
                queued.append(int(cols[4].split(":")[0], 16))
    return queued


def cut_connections(port: int) -> int:
    """Shut down this process's accepted connections on `port` (the SDK owns the descriptors; shutdown() on a
    duplicate acts on the socket). -> how many."""
    n = 0
    try:
        fds = os.listdir("/proc/self/fd")
    except OSError:
        return 0
    for name in fds:
        try:
            s = socket.socket(fileno=os.dup(int(name)))
        except (OSError, ValueError):
            continue
        try:
            if s.family in (socket.AF_INET, socket.AF_INET6) and s.getsockname()[1] == port:
                s.getpeername()  # accepted connections only, not the listening socket
                s.shutdown(socket.SHUT_RDWR)
                n += 1
        except OSError:
            pass
        finally:
            s.close()
    return n


def stop_server(server, port: int) -> bool:
    """Stop a foxglove-sdk server without hanging: its stop() waits for every connection to close, forever
    for a client that stopped reading. After STOP_TIMEOUT s those connections are cut. -> stopped."""
    th = threading.Thread(target=server.stop, name="foxglove_stop", daemon=True)
    th.start()
    th.join(STOP_TIMEOUT)
    if th.is_alive():
        cut_connections(port)
        th.join(STOP_TIMEOUT)
    return not th.is_alive()


class PlaybackServer:
    """A Foxglove server for `play BAG --foxglove`: the bag's topics as channels, its /clock as server time."""

    def __init__(self, host: str, port: int, types: dict, name: str = "atom_previz play"):
        self._server = foxglove.start_server(name=name, host=host, port=port, capabilities=[Capability.Time],
                                             message_backlog_size=SEND_BACKLOG)
        self.port = self._server.port
        self.channels = {}
        for topic, type_name in types.items():
            schema = Schema(name=type_name, encoding="ros2msg", data=full_definition(type_name).encode())
            self.channels[topic] = Channel(topic, schema=schema, message_encoding="cdr")

    def publish(self, topic: str, type_name: str, data: bytes) -> None:
        """Player's publish: a /clock message (CDR: 4-byte header, int32 sec, uint32 nanosec) sets server time."""
        if topic == "/clock" and len(data) >= 12:
            sec = int.from_bytes(data[4:8], "little", signed=True)
            ns = sec * 1_000_000_000 + int.from_bytes(data[8:12], "little")
            self._server.broadcast_time(ns)
            self.now = ns
        ch = self.channels.get(topic)
        if ch is not None and ch.has_sinks():
            ch.log(bytes(data), log_time=getattr(self, "now", None))

    def stop(self) -> bool:
        return stop_server(self._server, self.port)
