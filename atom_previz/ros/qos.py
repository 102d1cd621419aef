"""The topic table (atom_previz.topics) for rclpy: each topic's QoS and message class."""
from __future__ import annotations

import importlib

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def offered(topic) -> QoSProfile:
    """The node's own QoS for the topic: what its publisher offers, or its subscription asks."""
    durability = DurabilityPolicy.TRANSIENT_LOCAL if topic.latched else DurabilityPolicy.VOLATILE
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=durability)


def requested(topic) -> QoSProfile:
    """What another node's subscription asks of the topic: reliable and volatile (the live stream only)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=topic.depth, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def message_class(type_name: str):
    """'sensor_msgs/msg/PointCloud2' -> the rclpy message class."""
    package, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)
