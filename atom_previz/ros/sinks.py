"""Where the node's messages go: DDS and the Foxglove server, one list a frame goes to (ros/outbox.py builds
the frames). A sink says which topics it wants now, so nothing is built for a topic nobody listens to; the
bag records the world at its own rate in simulation time (ros/recording.py, `Recording`).

Each sink: wants(topic, always) -> bool, send(topic, data, ns) with data an rclpy message or its CDR bytes,
time(ns) the simulation time, serve() what its clients sent (on the node's thread), values() its
/diagnostics values, stop()."""
from __future__ import annotations

from rclpy.serialization import serialize_message


class DdsSink:
    """The node's publishers (full topic name -> rclpy publisher)."""

    def __init__(self, publishers: dict):
        self.publishers = publishers

    def wants(self, topic: str, always: bool = False) -> bool:
        """`always`: published whether or not anyone listens (/clock, /diagnostics, a forced state); a topic
        with no DDS publisher (/tf) never."""
        pub = self.publishers.get(topic)
        return pub is not None and (always or pub.get_subscription_count() > 0)

    def send(self, topic: str, data, ns: int) -> None:
        self.publishers[topic].publish(data)

    def time(self, ns: int) -> None:
        pass

    def serve(self) -> None:
        pass

    def values(self, stats) -> dict:
        return {}

    def stop(self) -> bool:
        return True


class FoxgloveSink:
    """A running ros/foxglove.FoxgloveServer: a topic is wanted while a client subscribes to its channel."""

    def __init__(self, server):
        self.server = server

    def wants(self, topic: str, always: bool = False) -> bool:
        return self.server.wanted(topic)

    def send(self, topic: str, data, ns: int) -> None:
        self.server.log(topic, data if isinstance(data, (bytes, bytearray, memoryview)) else serialize_message(data),
                        ns)

    def time(self, ns: int) -> None:
        self.server.time(ns)  # the server's time is simulation time

    def serve(self) -> None:
        self.server.serve()

    def values(self, stats) -> dict:
        clients, behind = self.server.clients()
        return dict(foxglove_rejected=stats.foxglove_rejected, foxglove_dropped=self.server.dropped(),
                    foxglove_clients=clients, foxglove_clients_behind=behind, pokes=stats.pokes)

    def stop(self) -> bool:
        return self.server.stop()


LOOPBACK = ("127.0.0.1", "localhost", "::1")


def foxglove_sink(node, handlers: dict, services: dict):
    """The node's Foxglove server on foxglove_host:foxglove_port as a sink, or None (port 0, or it cannot bind:
    one warning). `handlers`: topic key -> callback of what the node takes; `services`: short name ->
    (srv type name, srv class, rclpy service, callback). Parameters are read and set as `ros2 param` does."""
    from rclpy.parameter import Parameter

    from atom_previz.engine.resources import packaged_file
    from atom_previz.ros import foxglove, qos
    from atom_previz.ros.params import BY_NAME
    from atom_previz.topics import SUB, TOPICS

    log = node.get_logger()
    port, host = node.p["foxglove_port"], node.p["foxglove_host"]
    if not port:
        return None
    if host not in LOOPBACK:
        log.warning(f"foxglove_host {host}: the Foxglove server is open beyond this machine; "
                    "anyone who can reach it can push the atoms and reset the simulation")

    def set_param(name: str, value) -> str:
        """A parameter set from Foxglove's Parameters panel, through the same path as `ros2 param set`:
        '' when applied, else the reason it was refused."""
        prm = BY_NAME.get(name)
        if prm is None:
            return f"unknown parameter {name} (parameters: {', '.join(BY_NAME)})"
        if prm.type is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)  # the panel sends 2 for 2.0
        try:
            result = node.set_parameters([Parameter(name, value=value)])[0]
        except Exception as e:  # noqa: BLE001 - e.g. a value type rclpy has no parameter type for
            return f"parameter {name}: {' '.join(str(e).split())}"
        return "" if result.successful else (result.reason or f"parameter {name}: refused")

    namespace = node.get_fully_qualified_name()
    inputs = {t.resolve(namespace): (qos.message_class(t.type), handlers[t.key]) for t in TOPICS
              if t.direction == SUB and (node.model.joints or not t.robot)}
    served = {node.resolve_service_name(srv.srv_name): (type_name, cls, callback)
              for type_name, cls, srv, callback in services.values()}
    served_files = mesh_files(node.model)

    def asset(uri: str):
        """A mesh file the robot descriptions name (file://), nothing else: the server reads no other file."""
        path = served_files.get(uri)
        if path is None:
            return None
        try:
            return path.read_bytes()
        except OSError:
            return None

    try:
        server = foxglove.FoxgloveServer(host, port, name=namespace, inputs=inputs, services=served,
                                         get_params=lambda: dict(node.p), set_param=set_param,
                                         reject=lambda kind, text: node.stats.reject(text, f"foxglove {kind}",
                                                                                     foxglove=True),
                                         assets=asset if served_files else None)
    except RuntimeError as e:
        reason = " ".join(str(e).split()).replace("FoxgloveError: ", "")
        log.warning(f"foxglove: cannot serve on {host}:{port} ({reason}); running without the "
                    "Foxglove server (--foxglove-port PORT to choose another, 0 for none)")
        return None
    for t in TOPICS:
        if t.key in node.pubs:  # the published topics (a robot's only in a scene with one)
            server.channel(node.pubs[t.key].topic_name, t.type)
    for key, pub in node.pubs.items():  # several robots: one description each
        if key.endswith("/robot_description"):
            server.channel(pub.topic_name, "std_msgs/msg/String")
    for topic, type_name in node.foxglove_only.items():  # e.g. /tf: no DDS publisher
        server.channel(topic, type_name)
    layout = packaged_file("foxglove/atom_previz.json")
    log.info(f"Foxglove: open ws://{host}:{server.port} (Open connection > Foxglove WebSocket)"
             + (f", layout {layout}" if layout is not None else ""))
    return FoxgloveSink(server)


def mesh_files(model) -> dict:
    """file:// URI -> path of every mesh file the model's robot descriptions name (what Foxglove may fetch)."""
    import re
    from pathlib import Path

    out = {}
    for _, text in model.descriptions:
        for uri in re.findall(r'filename="(file://[^"]+)"', text):
            out[uri] = Path(uri[len("file://"):])
    return out
