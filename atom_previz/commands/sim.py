"""`sim [SCENE]`: the ROS 2 node (same as `ros2 run atom_previz sim`). Needs rclpy."""
from __future__ import annotations

import argparse


def add_arguments(p) -> None:
    # no rclpy here: `python -m atom_previz --help` must work without ROS
    p.add_argument("scene", metavar="SCENE", nargs="?",
                   help="a scene file or a packaged scene's name (parameter `scene`; default from config/sim.yaml)")
    p.add_argument("--integrator", help="parameter `integrator` (default: the scene's)")
    p.add_argument("--dt", type=float, help="parameter `dt` (default: the scene's)")
    p.add_argument("--real-time-factor", "--rtf", dest="real_time_factor", type=float,
                   help="parameter `real_time_factor` (1 = real time, 0 = as fast as possible)")
    p.add_argument("--publish-rate", dest="publish_rate", type=float, help="parameter `publish_rate` (Hz)")
    p.add_argument("--frame-id", dest="frame_id", help="parameter `frame_id`")
    p.add_argument("--command-timeout", dest="command_timeout", type=float, help="parameter `command_timeout`")
    p.add_argument("--max-force", dest="max_force", type=float, help="parameter `max_force`")
    p.add_argument("--no-markers", dest="markers", action="store_false", default=None, help="do not publish ~/markers")
    p.add_argument("--no-cloud", dest="cloud", action="store_false", default=None, help="do not publish ~/cloud")
    p.add_argument("--bonds", dest="bonds", action="store_true", default=None, help="add bonds to ~/markers")
    p.add_argument("--paused", dest="paused", action="store_true", default=None, help="start paused")
    p.add_argument("--record", metavar="DIR", help="parameter `record`: record a bag into DIR")
    p.add_argument("--record-rate", dest="record_rate", type=float, help="parameter `record_rate` (Hz of sim time)")
    p.add_argument("--foxglove-port", dest="foxglove_port", type=int, metavar="PORT",
                   help="parameter `foxglove_port`: the Foxglove WebSocket server's port (default 8765; 0 = none)")
    p.add_argument("--foxglove-host", dest="foxglove_host", metavar="HOST",
                   help="parameter `foxglove_host`: the address it binds (default 127.0.0.1, this machine only)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS arguments (remapping, -p name:=value, --params-file FILE), as for any node")


FLAG_PARAMS = ("scene", "integrator", "dt", "real_time_factor", "publish_rate", "frame_id", "command_timeout",
               "max_force", "markers", "cloud", "bonds", "paused", "record", "record_rate", "foxglove_port",
               "foxglove_host")


def main(args) -> int:
    from atom_previz.ros.node import run

    ros_argv = ["atom_previz"] + (["--ros-args", *args.ros_args] if args.ros_args is not None else [])
    return run(args, ros_argv)
