"""`controller`: the controller node, the pusher MLP or a script (as `ros2 run atom_previz controller`). Needs rclpy."""
from __future__ import annotations

import argparse
import sys


def add_arguments(p) -> None:
    p.add_argument("--weights", help="controller weights (JSON; default: the packaged pusher_mlp.json)")
    p.add_argument("--script", help="a scripted controller instead of the MLP: a script file or a packaged script's "
                                    "name (config/controllers/NAME.yaml, e.g. gripper_lift)")
    p.add_argument("--rate", type=float, default=20.0, help="commands per second of simulation time (20)")
    p.add_argument("--sim", default="/atom_previz", help="the sim node's name (its topics lie under it)")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS arguments (remapping, -p name:=value), as for any node")


def run(args, ros_argv) -> int:
    from atom_previz.ros.controller import ControllerNode, StartupError
    from atom_previz.ros.spin import spin

    return spin(lambda: ControllerNode(args.weights, args.rate, args.sim,
                                                script=args.script), ros_argv, (StartupError,))


def main(args) -> int:
    ros_argv = ["controller"] + (["--ros-args", *args.ros_args] if args.ros_args is not None else [])
    return run(args, ros_argv)


def console(argv=None) -> int:
    """Console script `controller` (what `ros2 run atom_previz controller` executes)."""
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()
    from rclpy.utilities import remove_ros_args

    from atom_previz.console import OneLineParser

    argv = list(sys.argv if argv is None else argv)
    parser = OneLineParser(prog="controller", description="the atom_previz controller node (MLP or --script)")
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    return run(args, argv)
