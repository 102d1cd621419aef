#!/usr/bin/env python3
"""A command flood: publish --rate commands/s on ~/wrench and ~/actuators for --seconds, then one release.

    python test/reliability/flood.py --domain 42 --rate 10000 --seconds 10

Mix: 70 % valid wrenches on the components, 15 % actuator vectors, 15 % garbage (NaN, unknown names,
wrong lengths). Paced in 5 ms batches on the steady clock. The last messages are a zero wrench on each
component and zero actuators (release: nothing active afterwards if the latest command wins).
Prints one JSON object {sent, seconds, rate}.
"""
import argparse
import json
import os
import random
import time

ap = argparse.ArgumentParser()
ap.add_argument("--domain", type=int, required=True)
ap.add_argument("--rate", type=float, default=10000.0)
ap.add_argument("--seconds", type=float, default=10.0)
ap.add_argument("--components", default="left,right")
ap.add_argument("--actuators", type=int, default=1)
args = ap.parse_args()

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
import rclpy  # noqa: E402
from geometry_msgs.msg import WrenchStamped  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

rclpy.init(domain_id=args.domain)
node = rclpy.create_node("flood")
wp = node.create_publisher(WrenchStamped, "/atom_previz/wrench", 10)
ap_ = node.create_publisher(Float64MultiArray, "/atom_previz/actuators", 10)
end = time.monotonic() + 60
while (wp.get_subscription_count() == 0 or ap_.get_subscription_count() == 0) and time.monotonic() < end:
    time.sleep(0.05)
time.sleep(1.0)  # discovery settles both ways
comps = args.components.split(",")
rng = random.Random(0)
nan = float("nan")
msgs = []
for _ in range(4096):  # pre-built: the flood measures the node, not message construction here
    r = rng.random()
    if r < 0.85:
        m = WrenchStamped()
        m.header.frame_id = rng.choice(comps) if r < 0.7 else rng.choice(["nope", "", comps[0]])
        m.wrench.force.x = rng.uniform(-20, 20) if r < 0.7 else nan
        m.wrench.force.y = rng.uniform(-20, 20)
        msgs.append((wp, m))
    else:
        n = 3 * args.actuators if rng.random() < 0.8 else 2
        msgs.append((ap_, Float64MultiArray(data=[rng.uniform(-20, 20) for _ in range(n)])))
print(json.dumps({"ready": True}), flush=True)
batch = max(1, int(args.rate * 0.005))
sent = 0
t0 = time.monotonic()
nxt = t0
while True:
    now = time.monotonic()
    if now - t0 >= args.seconds:
        break
    for _ in range(batch):
        pub, m = msgs[sent & 4095]
        pub.publish(m)
        sent += 1
    nxt += 0.005
    delay = nxt - time.monotonic()
    if delay > 0:
        time.sleep(delay)
elapsed = time.monotonic() - t0
for c in comps:
    m = WrenchStamped()
    m.header.frame_id = c
    wp.publish(m)
ap_.publish(Float64MultiArray(data=[0.0] * (3 * args.actuators)))
print(json.dumps({"sent": sent, "seconds": round(elapsed, 3), "rate": round(sent / elapsed, 1)}), flush=True)
time.sleep(3.0)  # let reliable delivery finish before the participant goes
node.destroy_node()
rclpy.shutdown()
