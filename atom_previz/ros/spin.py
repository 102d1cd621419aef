"""Run one node until Ctrl-C / SIGTERM: the start-up and shutdown every executable here shares.

Signals are Python handlers that only set a flag (rclpy's own C handler is not installed): the
loop sees the flag between callbacks, then the node is destroyed and the context shut down in
that order, on the main thread. rclpy's handler shuts the context down from another thread at
any moment, in the middle of a callback (a publish on a dead context) or of a numba step, which
under load ended in hangs and segmentation faults (docs/node.md, "Stopping").
"""
from __future__ import annotations

import re
import signal
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

STOP_POLL = 0.1  # s: the longest the loop waits for work before it looks at the stop flag again


def ros_error(e: Exception) -> str:
    """rcl's error text without the C source locations."""
    if type(e).__name__ == "UnknownROSArgsError":
        return "unknown ROS argument(s): " + str(e).strip("[]").replace("'", "").replace(",", "")
    text = " ".join(str(e).split())
    text = re.split(r", at /\S+:\d+", text)[0]
    return text.replace("failed to initialize rcl: ", "")


def stop_on_signals() -> tuple[threading.Event, dict]:
    """SIGINT and SIGTERM set the returned event; -> (event, the previous handlers)."""
    stop = threading.Event()

    def handler(signum, frame):
        stop.set()

    return stop, {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}


def spin(make_node, ros_argv: list[str], user_errors: tuple = ()) -> int:
    """rclpy.init(ros_argv); node = make_node(); spin. A user error while starting is one line (exit 2)."""
    from atom_previz.console import fail

    stop, old = stop_on_signals()
    try:
        try:
            rclpy.init(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
        except Exception as e:  # noqa: BLE001 - bad --ros-args: one line
            return fail(f"--ros-args: {ros_error(e)}")
        node = executor = None
        try:
            try:
                node = make_node()
            except user_errors as e:
                return fail(str(e))
            executor = SingleThreadedExecutor()
            executor.add_node(node)
            while not stop.is_set() and rclpy.ok():
                executor.spin_once(timeout_sec=STOP_POLL)
            return 0
        except ExternalShutdownException:
            return 0
        finally:
            if executor is not None:  # its suspended wait holds the node's handles: release them first
                executor.shutdown(timeout_sec=0)
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
    finally:
        for s, h in old.items():
            signal.signal(s, h)
