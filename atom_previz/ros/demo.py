"""The pusher demo over real DDS: start `sim` and `controller` as processes, watch, judge.

The episode starts at the simulation time of the controller's first command
(the scene is at rest until then) and lasts the task's EPISODE_TIME; the
outcome is judged from the sim's own ~/cloud, as in PushTask.
"""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import tempfile
import time

import numpy as np

from atom_previz.control import tasks


def _stop(procs, timeout=15.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    end = time.monotonic() + timeout
    for p in procs:
        try:
            p.wait(max(0.1, end - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def run(args) -> int:
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import PointCloud2
    from std_msgs.msg import Float64MultiArray

    from atom_previz.console import fail
    from atom_previz.engine import load_scene
    from atom_previz.ros import messages

    episode = tasks.EPISODE_TIME if args.time is None else args.time
    if not (math.isfinite(episode) and episode > 0) or not (math.isfinite(args.rtf) and args.rtf >= 0):
        return fail("--time must be > 0 and --real-time-factor >= 0")
    model = load_scene("pusher")
    puck = model.component("puck")
    py = [sys.executable, "-m", "atom_previz"]
    sim_cmd = py + ["sim", "pusher", "--real-time-factor", str(args.rtf)]
    if args.record:
        sim_cmd += ["--record", args.record]
    ctl_cmd = py + ["controller"] + (["--weights", args.weights] if args.weights else [])
    logs = tempfile.TemporaryDirectory(prefix="atom_previz_demo_")
    procs = []
    try:
        for name, cmd in (("sim", sim_cmd), ("controller", ctl_cmd)):
            log = open(os.path.join(logs.name, name + ".log"), "w")
            procs.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL))
        rclpy.init(args=["demo"])
        node = Node("atom_previz_demo")
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        seen = {"cloud": None, "t": -1.0, "start": None, "commands": 0}

        def on_cloud(msg):
            seen["cloud"] = msg
            seen["t"] = messages.to_seconds(msg.header.stamp)

        def on_actuators(msg):
            seen["commands"] += 1
            if seen["start"] is None:
                seen["start"] = max(seen["t"], 0.0)

        node.create_subscription(PointCloud2, "/atom_previz/cloud", on_cloud, qos)
        node.create_subscription(Float64MultiArray, "/atom_previz/actuators", on_actuators, 10)
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
            if any(p.poll() is not None for p in procs):
                break
            if seen["start"] is not None and seen["t"] >= seen["start"] + episode:
                break
        done = seen["start"] is not None and seen["t"] >= seen["start"] + episode
        node.destroy_node()
        rclpy.try_shutdown()
        dead = [(n, p.returncode) for n, p in zip(("sim", "controller"), procs) if p.poll() is not None]
        _stop(procs)
        if not done:
            why = (f"{dead[0][0]} exited with code {dead[0][1]}" if dead else
                   f"no result within {args.timeout:g} s of wall time (sim time {seen['t']:.2f}, "
                   f"{seen['commands']} commands seen)")
            tail = ""
            if dead:
                with open(os.path.join(logs.name, dead[0][0] + ".log")) as f:
                    lines = [ln.strip() for ln in f if ln.strip()]
                tail = f": {lines[-1]}" if lines else ""
            return fail(f"demo: {why}{tail}", 1)
        a = messages.cloud_array(seen["cloud"])
        sel = a["atom"] >= puck.start
        sel &= a["atom"] < puck.stop
        pos = np.stack([a["x"][sel], a["y"][sel], a["z"][sel]], axis=1).astype(float).mean(axis=0)
        score = float(np.linalg.norm(pos - tasks.TARGET))
        result = {"success": bool(score < tasks.SUCCESS_RADIUS), "score": score,
                  "sim_time": seen["t"] - seen["start"], "commands": seen["commands"]}
        if args.record:
            result["bag"] = args.record
        if args.json:
            print(json.dumps(result))
        else:
            print(f"pusher demo: {'success' if result['success'] else 'failure'}: the puck ended "
                  f"{score:.2f} from the target after {result['sim_time']:.2f} s of simulation "
                  f"({seen['commands']} controller commands)" + (f"; bag in {args.record}" if args.record else ""))
        return 0 if result["success"] else 1
    finally:
        _stop(procs)
        logs.cleanup()
