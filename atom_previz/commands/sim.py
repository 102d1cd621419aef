"""`sim [SCENE]`: the ROS 2 node (same as `ros2 run atom_previz sim`). Needs rclpy."""
from __future__ import annotations

import argparse
import sys


def add_arguments(p) -> None:
    """One flag per node parameter, from its table (atom_previz.ros.params, no rclpy: --help works without ROS)."""
    from atom_previz.ros.params import PARAMETERS

    for prm in PARAMETERS:
        if prm.name == "scene":
            p.add_argument("scene", metavar="SCENE", nargs="?",
                           help=f"parameter `scene`: {prm.description} (default from config/sim.yaml)")
        elif prm.type is bool:
            p.add_argument(prm.flag, *prm.flags, dest=prm.name, action="store_false" if prm.default else "store_true",
                           default=None, help=f"parameter `{prm.name}` := {str(not prm.default).lower()} "
                                              f"(true: {prm.description})")
        else:
            values = f" ({prm.range_text})" if prm.range_text else ""
            p.add_argument(prm.flag, *prm.flags, dest=prm.name, type=prm.type,
                           help=f"parameter `{prm.name}`: {prm.description}{values}")
    p.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=None,
                   help="ROS arguments (remapping, -p name:=value, --params-file FILE), as for any node")


def overrides(args) -> dict:
    """The parameters given as flags (flags win over --ros-args -p)."""
    from atom_previz.ros.params import NAMES

    return {k: getattr(args, k) for k in NAMES if getattr(args, k, None) is not None}


def run(args, ros_argv: list[str]) -> int:
    """Start the node with CLI flags `args` (override parameters) and ROS arguments; spin until stopped."""
    from atom_previz.console import fail
    from atom_previz.ros.node import StartupError, make_node
    from atom_previz.ros.params import ParamError, check
    from atom_previz.ros.spin import spin

    given = overrides(args)
    for name, value in given.items():
        error = check(name, value)
        if error is not None:
            return fail(error)
    return spin(lambda: make_node(given), ros_argv, (ParamError, StartupError))


def main(args) -> int:
    ros_argv = ["atom_previz"] + (["--ros-args", *args.ros_args] if args.ros_args is not None else [])
    return run(args, ros_argv)


def console(argv: list[str] | None = None) -> int:
    """Console script `sim` (what `ros2 run atom_previz sim` executes): flags, then --ros-args."""
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()
    from rclpy.utilities import remove_ros_args

    from atom_previz.console import OneLineParser

    argv = list(sys.argv if argv is None else argv)
    parser = OneLineParser(prog="sim", description="the atom_previz ROS 2 node")
    add_arguments(parser)
    try:
        user = remove_ros_args(argv)[1:]
    except Exception as e:  # noqa: BLE001 - a malformed --ros-args: one line
        print(f"sim: error: --ros-args: {e}", file=sys.stderr)
        return 2
    args = parser.parse_args(user)
    args.ros_args = None
    return run(args, argv)
