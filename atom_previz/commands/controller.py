"""`controller`: the MLP controller node (same as `ros2 run atom_previz controller`). Needs rclpy."""
from __future__ import annotations

import argparse


def add_arguments(p) -> None:
    p.add_argument("--weights", help="controller weights (JSON; default: the packaged pusher_mlp.json)")
    p.add_argument("--rate", type=float, default=20.0, help="commands per second of simulation time (20)")
    p.add_argument("--sim", default="/atom_previz", help="the sim node's name (its topics lie under it)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS arguments (remapping, -p name:=value), as for any node")


def main(args) -> int:
    from atom_previz.ros.controller import run

    ros_argv = ["controller"] + (["--ros-args", *args.ros_args] if args.ros_args is not None else [])
    return run(args, ros_argv)
