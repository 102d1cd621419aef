"""Playback: republish a bag's topics at recorded (simulated) speed, for RViz without the ros2 CLI.

    Player(Bag("run1"), publish, rate=1.0, loop=False).run()

`publish(topic, type_name, cdr_bytes)` is called at wall time start + (log_time - first) / rate.
The ROS side (`ros_publisher`) publishes the CDR bytes as they are (rclpy's publish_raw), so
nothing is deserialized; the bag's own /clock messages carry simulation time, and a bag
without /clock gets one published at each message's log time.
"""
from __future__ import annotations

import time


class Player:
    def __init__(self, bag, publish, rate: float = 1.0, loop: bool = False, topics=None,
                 sleep=time.sleep, clock=time.monotonic, should_stop=lambda: False):
        if not rate > 0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.bag = bag
        self.publish = publish
        self.rate = float(rate)
        self.loop = loop
        self.topics = list(topics) if topics else None
        self._sleep = sleep
        self._clock = clock
        self._stop = should_stop
        self.published = 0
        self.loops = 0
        all_topics = bag.topics
        chosen = self.topics or list(all_topics)
        self.synth_clock = "/clock" not in all_topics
        self.types = {t: all_topics[t] for t in chosen if t in all_topics}

    def run(self) -> int:
        """Play once (or until stopped when looping); returns the number of messages published."""
        while True:
            if not self._play_once() or not self.loop:
                return self.published
            self.loops += 1

    def _play_once(self) -> bool:
        start_wall = None
        first = None
        for topic, type_name, log_ns, data in self.bag.raw_messages(topics=list(self.types)):
            if first is None:
                first, start_wall = log_ns, self._clock()
            due = start_wall + (log_ns - first) * 1e-9 / self.rate
            while True:
                if self._stop():
                    return False
                left = due - self._clock()
                if left <= 0:
                    break
                self._sleep(min(left, 0.05))
            if self.synth_clock:
                self.publish("/clock", "rosgraph_msgs/msg/Clock", _clock_cdr(log_ns))
            self.publish(topic, type_name, data)
            self.published += 1
        return not self._stop()


def _clock_cdr(ns: int) -> bytes:
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock

    c = Clock()
    c.clock.sec, c.clock.nanosec = ns // 1_000_000_000, ns % 1_000_000_000
    return serialize_message(c)


def ros_publisher(node, types: dict, offered: dict | None = None, depth: int = 10):
    """A publish(topic, type, data) for Player that creates one rclpy publisher per topic.

    QoS: reliable, depth 10; transient local where the bag's offered QoS says so (the node's
    ~/markers and ~/cloud), so that RViz joining late still gets the last state."""
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    from .reader import message_class

    pubs = {}
    for topic, type_name in list(types.items()) + [("/clock", "rosgraph_msgs/msg/Clock")]:
        if topic in pubs:
            continue
        profiles = (offered or {}).get(topic) or [{}]
        latched = all(p.get("durability") == "transient_local" for p in profiles)
        best_effort = all(p.get("reliability") == "best_effort" for p in profiles)
        qos = QoSProfile(depth=depth,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
        pubs[topic] = node.create_publisher(message_class(type_name), topic, qos)

    def publish(topic, type_name, data):
        pubs[topic].publish(data)

    return publish
