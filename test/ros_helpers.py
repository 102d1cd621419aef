"""Helpers for tests that talk to a `sim` node over real DDS (a separate process)."""
from __future__ import annotations

import os
import textwrap
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def domain_id(offset: int) -> int:
    """A ROS_DOMAIN_ID for one test session: distinct per test (offset) and per pytest process."""
    base = int(os.environ.get("ATOM_PREVIZ_TEST_DOMAIN", 0)) or 20 + (os.getpid() % 50) * 4
    return 20 + (base - 20 + offset) % 200  # 20..219: valid Fast DDS domains, 4 per pytest process


def ros_env(domain: int, extra: dict | None = None) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    env.update(extra or {})
    return env


def start_sim(args: list[str], domain: int, cmd: list[str] | None = None, env: dict | None = None,
              cwd=None) -> subprocess.Popen:
    """Start the node; its stdout/stderr go to temporary files (a full pipe would block the node)."""
    if cmd is None and not any(a.startswith("--foxglove-port") for a in args):
        args = ["--foxglove-port", "0", *args]  # several nodes at once: no Foxglove server unless a test asks
    cmd = cmd or [sys.executable, "-m", "atom_previz", "sim"]
    out, err = tempfile.TemporaryFile("w+"), tempfile.TemporaryFile("w+")
    proc = subprocess.Popen(cmd + args, env=env or ros_env(domain, {"PYTHONPATH": str(ROOT)}),
                            cwd=cwd or ROOT, stdout=out, stderr=err, text=True)
    proc.out_file, proc.err_file = out, err
    return proc


def output(proc: subprocess.Popen) -> tuple[str, str]:
    if not hasattr(proc, "out_file"):  # a process started with pipes (e.g. test_controller_node)
        out, err = proc.communicate(timeout=15)
        return out or "", err or ""
    texts = []
    for f in (proc.out_file, proc.err_file):
        f.flush()
        f.seek(0)
        texts.append(f.read())
    return texts[0], texts[1]


def stop_cleanly(*procs: subprocess.Popen) -> None:
    """Stop every process (stop), then check none of them printed a traceback."""
    codes = [stop(p) for p in procs]
    for _, _, err in codes:
        assert "Traceback" not in err, err


def stop(proc: subprocess.Popen, timeout: float = 60.0, sig=signal.SIGTERM) -> tuple[int, str, str]:
    """Signal the node (SIGTERM by default), wait for it; -> (exit code, stdout, stderr)."""
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return (proc.returncode, *output(proc))


class Client:
    """An rclpy node in its own Context on one domain, with a spin-until helper."""

    def __init__(self, domain: int, name: str = "tester"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["RMW_IMPLEMENTATION"] = "rmw_fastrtps_cpp"
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.last = {}
        self.count = {}

    def subscribe(self, msg_type, topic: str, qos=None, raw: bool = False):
        from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

        qos = qos or QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE,
                                durability=DurabilityPolicy.VOLATILE)
        self.count[topic] = 0

        def cb(msg, topic=topic):
            self.last[topic] = msg
            self.count[topic] += 1

        return self.node.create_subscription(msg_type, topic, cb, qos, raw=raw)

    def spin_until(self, cond, timeout: float = 20.0, what: str = "condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
            value = cond()
            if value:
                return value
        raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")

    def spin_for(self, seconds: float):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)

    def fresh(self, topic: str, timeout: float = 20.0):
        """The next message on topic received after now."""
        n = self.count.get(topic, 0)
        self.spin_until(lambda: self.count.get(topic, 0) > n, timeout, f"a message on {topic}")
        return self.last[topic]

    def call(self, srv_type, name: str, request, timeout: float = 20.0):
        cli = self.node.create_client(srv_type, name)
        self.spin_until(lambda: cli.service_is_ready(), timeout, f"service {name}")
        fut = cli.call_async(request)
        self.spin_until(lambda: fut.done(), timeout, f"a response from {name}")
        self.node.destroy_client(cli)
        return fut.result()

    def close(self):
        import rclpy

        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# the small scene the node and reliability tests share
TWO_STRINGS_SCENE = textwrap.dedent("""\
    name: two_strings
    description: two strings at rest, far apart, no collisions (node and reliability tests)
    tau: 0.01
    components:
      - name: a
        string: {count: 5, start: [-10, 0, 0], step: [1, 0, 0]}
        bonds: {nearest: 1}
        actuators: {tip: [4], whole: all}
      - name: b
        string: {count: 3, start: [10, 0, 0], step: [0, 1, 0]}
        bonds: {nearest: 1}
    collide: none
    """)


def in_process_sim(scene_path, domain_offset: int, **params):
    """A SimNode in this process with its own context (tests that drive its tick themselves); no Foxglove
    server unless foxglove_port is given. close_in_process_sim ends it."""
    import rclpy

    from atom_previz.ros.node import SimNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain_id(domain_offset))
    n = SimNode({"scene": str(scene_path), "foxglove_port": 0, **params}, context=ctx)
    n.ctx = ctx
    return n


def close_in_process_sim(n) -> None:
    import rclpy

    n.destroy_node()
    rclpy.try_shutdown(context=n.ctx)


def world_of(n):
    """The in-process node's World once no batch is in flight (the stepper's guarded entry): for reading."""
    with n.stepper.world() as w:
        return w
