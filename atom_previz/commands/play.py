"""`play BAG`: republish a bag's topics (with /clock) at recorded speed, for RViz users without ros2 CLI."""
from __future__ import annotations

import signal
import sys


def add_arguments(p) -> None:
    p.add_argument("bag", metavar="BAG", help="a bag directory (or its .mcap file)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1 = simulated speed)")
    p.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics (default: all)")
    p.add_argument("--foxglove", action="store_true",
                   help="serve the bag to Foxglove (WebSocket, its /clock as server time) instead of DDS")
    p.add_argument("--foxglove-port", dest="foxglove_port", type=int, default=8765, metavar="PORT",
                   help="with --foxglove: the server's port (default 8765)")
    p.add_argument("--foxglove-host", dest="foxglove_host", default="127.0.0.1", metavar="HOST",
                   help="with --foxglove: the address it binds (default 127.0.0.1, this machine only)")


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

    if args.foxglove:
        return _play_foxglove(args, bag)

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


def _play_foxglove(args, bag) -> int:
    """`play BAG --foxglove`: the Player's messages go to a Foxglove server; no DDS, no rclpy context."""
    from atom_previz.console import fail
    from atom_previz.record.player import Player
    from atom_previz.ros.foxglove import PlaybackServer
    from atom_previz.ros.spin import stop_on_signals

    if not 0 < args.foxglove_port <= 65535:
        return fail(f"--foxglove-port must be a port 1..65535, got {args.foxglove_port}")
    stop, old = stop_on_signals()
    player = Player(bag, None, rate=args.rate, loop=args.loop, topics=args.topics, should_stop=stop.is_set)
    types = dict(player.types)
    types.setdefault("/clock", "rosgraph_msgs/msg/Clock")
    try:
        server = PlaybackServer(args.foxglove_host, args.foxglove_port, types)
    except RuntimeError as e:
        return fail(f"--foxglove-port {args.foxglove_port}: {' '.join(str(e).split()).replace('FoxgloveError: ', '')}")
    if args.foxglove_host not in ("127.0.0.1", "localhost", "::1"):
        print(f"warning: --foxglove-host {args.foxglove_host}: the bag is served beyond this machine", file=sys.stderr)
    player.publish = server.publish
    try:
        st = bag.summary.statistics
        span = (st.message_end_time - st.message_start_time) * 1e-9
        print(f"playing {args.bag} to Foxglove: open ws://{args.foxglove_host}:{server.port}; "
              f"{st.message_count} messages on {len(player.types)} topic(s), {span:.3g} s of simulation at "
              f"{args.rate:g}x{' (looping)' if args.loop else ''}; Ctrl-C stops", file=sys.stderr)
        player.run()
        print(f"played {player.published} messages", file=sys.stderr)
    finally:
        server.stop()
        for s, h in old.items():
            signal.signal(s, h)
    return 0


def console() -> int:
    """Console script `play` (`ros2 run atom_previz play BAG [--ros-args ...]`)."""
    from atom_previz.engine.jit import prepare_cache

    prepare_cache()
    from rclpy.utilities import remove_ros_args

    from atom_previz.console import OneLineParser

    argv = list(sys.argv)
    parser = OneLineParser(prog="play", description=__doc__.split(":", 1)[1].strip())
    add_arguments(parser)
    args = parser.parse_args(remove_ros_args(argv)[1:])
    args.ros_argv = argv
    return int(main(args) or 0)
