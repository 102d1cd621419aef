"""Run one node until Ctrl-C / SIGTERM: the start-up and shutdown every executable here shares."""
from __future__ import annotations

import re

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor


def ros_error(e: Exception) -> str:
    """rcl's error text without the C source locations."""
    if type(e).__name__ == "UnknownROSArgsError":
        return "unknown ROS argument(s): " + str(e).strip("[]").replace("'", "").replace(",", "")
    text = " ".join(str(e).split())
    text = re.split(r", at /\S+:\d+", text)[0]
    return text.replace("failed to initialize rcl: ", "")


def spin(make_node, ros_argv: list[str], user_errors: tuple = ()) -> int:
    """rclpy.init(ros_argv); node = make_node(); spin. A user error while starting is one line (exit 2)."""
    from atom_previz.console import fail

    try:
        rclpy.init(args=ros_argv)
    except Exception as e:  # noqa: BLE001 - bad --ros-args: one line
        return fail(f"--ros-args: {ros_error(e)}")
    node = None
    try:
        try:
            node = make_node()
        except user_errors as e:
            return fail(str(e))
        except Exception:
            if not rclpy.ok():  # SIGTERM while starting up: the context is gone, just stop
                return 0
            raise
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        try:
            executor.spin()
        except Exception:
            # SIGINT / SIGTERM shut the context down from a signal handler, possibly in the middle
            # of a callback, whose next publish then fails ("publisher's context is invalid"):
            # that is the shutdown, not an error
            if not rclpy.ok():
                return 0
            raise
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
