"""`demo`: sim + controller as two processes on one ROS graph; the pusher task end to end."""
from __future__ import annotations


def add_arguments(p) -> None:
    p.add_argument("--record", metavar="DIR", help="the sim records an MCAP bag (rosbag2 layout) into DIR")
    p.add_argument("--json", action="store_true", help='print {"success", "score", "sim_time"} as one JSON object')
    p.add_argument("--time", type=float, default=None, help="simulated seconds of the task (default: the task's 20)")
    p.add_argument("--real-time-factor", "--rtf", dest="rtf", type=float, default=1.0)
    p.add_argument("--weights", help="controller weights (default: the packaged pusher_mlp.json)")
    p.add_argument("--timeout", type=float, default=120.0, help="wall seconds before giving up (120)")


def main(args) -> int:
    from atom_previz.ros.demo import run

    return run(args)
