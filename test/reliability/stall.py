#!/usr/bin/env python3
"""A subscriber that stops reading: reliable KEEP_LAST 1000 on ~/cloud, ~/markers and /clock, never spun."""
import os
import sys
import time

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
import rclpy  # noqa: E402
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import PointCloud2  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

rclpy.init(domain_id=int(sys.argv[1]))
node = rclpy.create_node("stalled")
qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)
subs = [node.create_subscription(t, n, lambda m: None, qos) for t, n in
        ((PointCloud2, "/atom_previz/cloud"), (MarkerArray, "/atom_previz/markers"), (Clock, "/clock"))]
print("stalled", flush=True)
time.sleep(float(sys.argv[2]) if len(sys.argv) > 2 else 3600)
