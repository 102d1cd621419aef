"""`play BAG`: republish a bag's topics (with /clock) at recorded speed, for RViz users without ros2 CLI."""
from __future__ import annotations

import sys


def add_arguments(p) -> None:
    p.add_argument("bag", metavar="BAG", help="a bag directory (or its .mcap file)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1 = simulated speed)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")


def main(args) -> int:
    import math

    from atom_previz.console import fail
    from atom_previz.record.reader import Bag, BagError

    if not (math.isfinite(args.rate) and args.rate > 0):
        return fail(f"--rate must be a positive number, got {args.rate}")
    try:
        bag = Bag(args.bag)
    except BagError as e:
        return fail(str(e))
    missing = [t for t in (args.topics or []) if t not in bag.topics]
    if missing:
        return fail(f"{args.bag}: no topic {', '.join(missing)} (the bag has {', '.join(sorted(bag.topics))})")

    import rclpy
    from rclpy.executors import ExternalShutdownException

    from atom_previz.record.player import Player, ros_publisher

    rclpy.init(args=getattr(args, "ros_argv", None))
    node = rclpy.create_node("atom_previz_player")
    code = 0
    try:
        player = Player(bag, None, rate=args.rate, loop=args.loop, topics=args.topics,
                        should_stop=lambda: not rclpy.ok())
        player.publish = ros_publisher(node, player.types, bag.offered_qos())
        st = bag.summary.statistics
        span = (st.message_end_time - st.message_start_time) * 1e-9
        print(f"playing {args.bag}: {st.message_count} messages on {len(player.types)} topic(s), "
              f"{span:.3g} s of simulation at {args.rate:g}x{' (looping)' if args.loop else ''}; Ctrl-C stops",
              file=sys.stderr)
        player.run()
        print(f"played {player.published} messages", file=sys.stderr)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = 0
    finally:
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return code


def console() -> int:
    """Console script `play` (`ros2 run atom_previz play BAG [--ros-args ...]`)."""
    from rclpy.utilities import remove_ros_args

    from atom_previz.console import OneLineParser

    argv = list(sys.argv)
    parser = OneLineParser(prog="play", description=__doc__.split(":", 1)[1].strip())
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    args.ros_argv = argv
    return int(main(args) or 0)
