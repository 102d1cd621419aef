"""Message definitions, type hashes and QoS text, built the way rosbag2 (Jazzy) builds them.

- `full_definition(type)` ports rosbag2_cpp's LocalMessageDefinitionSource::get_full_text
  (encoding `ros2msg`): the type's `.msg` file as installed, then every dependency, depth
  first in std::set (sorted) order, each after a line of 80 `=` and `MSG: pkg/Type`.
- `type_hash(type)` reads the RIHS01 hash that rosidl installs next to the `.msg` (`.json`),
  which rosbag2 stores as `topic_type_hash` / `type_description_hash`.
- `qos_profiles(...)` is an offered QoS list in metadata version 9 form (policy names as
  strings), `qos_yaml(...)` the same as yaml-cpp's YAML::Dump for the MCAP channel metadata.
"""
from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

DELIMITER = "=" * 80 + "\n"
# the three regexes of local_message_definition_source.cpp
PACKAGE_TYPENAME = re.compile(r"^([a-zA-Z0-9_]+)/(?:msg/|srv/)?([a-zA-Z0-9_]+)$")
MSG_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
PRIMITIVE_TYPES = {"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
                   "int32", "uint32", "int64", "uint64", "string"}

# rmw_time_t of RMW_DURATION_INFINITE as a Jazzy recorder writes it (sec, nsec)
INFINITE = {"sec": 9223372036, "nsec": 854775807}


class DefinitionNotFound(LookupError):
    pass


def share_dirs() -> list[Path]:
    """Where installed packages' share/<pkg> live: AMENT_PREFIX_PATH, then this interpreter's prefix."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    seen, out = set(), []
    for p in prefixes:
        d = Path(p) / "share"
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


@functools.lru_cache(maxsize=None)
def _interface_file(package: str, name: str, ext: str) -> Path:
    for share in share_dirs():
        f = share / package / "msg" / f"{name}{ext}"
        if f.is_file():
            return f
    raise DefinitionNotFound(f"{package}/msg/{name}{ext} not found under {', '.join(map(str, share_dirs()))}")


def _split(type_name: str) -> tuple[str, str]:
    m = PACKAGE_TYPENAME.match(type_name)
    if not m:
        raise DefinitionNotFound(f"message type name {type_name!r} not understood")
    return m.group(1), m.group(2)


# message types the project encodes itself (their packages are not on PyPI): their .msg text, as ROS has it
PROVIDED = {"tf2_msgs/msg/TFMessage": "geometry_msgs/TransformStamped[] transforms\n"}


def msg_text(type_name: str) -> str:
    """The installed .msg file of a type, byte for byte (or the project's copy of one it encodes itself)."""
    if type_name in PROVIDED:
        return PROVIDED[type_name]
    package, name = _split(type_name)
    return _interface_file(package, name, ".msg").read_text(encoding="utf-8")


def msg_dependencies(text: str, package_context: str) -> list[str]:
    """parse_msg_dependencies: the non-primitive field types, as a sorted set."""
    deps = set()
    for m in MSG_FIELD_TYPE.finditer(text):
        t = m.group(1)
        if t in PRIMITIVE_TYPES:
            continue
        deps.add(t if "/" in t else f"{package_context}/{t}")
    return sorted(deps)


@functools.lru_cache(maxsize=None)
def full_definition(root_type: str) -> str:
    """The complete `ros2msg` definition text of a message type (rosbag2's get_full_text)."""
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise RuntimeError(f"reached max recursion depth resolving definition of {root_type}")
        package, _ = _split(type_name)
        text = msg_text(type_name)
        result = text
        for dep in msg_dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return result

    return append(root_type, 50)


@functools.lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """RIHS01_... type description hash of a message type, '' if not installed."""
    try:
        package, name = _split(type_name)
        data = json.loads(_interface_file(package, name, ".json").read_text(encoding="utf-8"))
    except (DefinitionNotFound, OSError, ValueError):
        return ""
    for entry in data.get("type_hashes", []):
        if entry.get("type_name") == f"{package}/msg/{name}":
            return entry.get("hash_string", "")
    return ""


def type_name_of(msg_or_class) -> str:
    """'pkg/msg/Type' of an rclpy message instance or class."""
    cls = msg_or_class if isinstance(msg_or_class, type) else type(msg_or_class)
    module = cls.__module__.split(".")  # e.g. sensor_msgs.msg._point_cloud2
    return f"{module[0]}/msg/{cls.__name__}"


def qos_profile(reliability: str = "reliable", durability: str = "volatile") -> dict:
    """One offered QoS profile as `ros2 bag record` (Jazzy) stores it, metadata version 9.

    A recorder learns offered QoS from the graph, which carries no history or depth, hence
    history `unknown`, depth 0 and the infinite durations, as in Jazzy-recorded bags.
    """
    return {"history": "unknown", "depth": 0, "reliability": reliability, "durability": durability,
            "deadline": dict(INFINITE), "lifespan": dict(INFINITE), "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE), "avoid_ros_namespace_conventions": False}


def qos_yaml(profiles: list[dict]) -> str:
    """serialize_rclcpp_qos_vector(profiles, 9): YAML::Dump of the list (block style, no trailing newline)."""
    lines = []
    for p in profiles:
        first = True
        for key in ("history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                    "liveliness_lease_duration", "avoid_ros_namespace_conventions"):
            val = p[key]
            lead = "- " if first else "  "
            first = False
            if isinstance(val, dict):
                lines.append(f"{lead}{key}:")
                lines.append(f"    sec: {val['sec']}")
                lines.append(f"    nsec: {val['nsec']}")
            elif isinstance(val, bool):
                lines.append(f"{lead}{key}: {'true' if val else 'false'}")
            else:
                lines.append(f"{lead}{key}: {val}")
    return "\n".join(lines)
