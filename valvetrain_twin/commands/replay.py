"""``valvetrain-twin replay BAG [--rate X]``: publish a bag back onto its topics (like ``ros2 bag play``)."""

from __future__ import annotations

import argparse

from ..errors import BagError, TwinError


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("replay", help="publish a bag back onto its topics with the original timing scaled",
                       description="Publish the messages of BAG on their topics at their recorded times "
                                   "divided by --rate (2.0 = twice as fast), so that a live monitor_node, RViz "
                                   "or PlotJuggler can run over a recording.")
    p.add_argument("bag", metavar="BAG")
    p.add_argument("--rate", type=float, default=1.0, help="time scale: 2.0 plays twice as fast (default 1.0)")
    p.add_argument("--wait-subscribers", type=int, default=0, metavar="N",
                   help="hold the start until N subscribers listen on valvetrain/samples and at least one on "
                        "each topic named by --topics, then 0.5 s for them to match back (max 10 s)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    p.set_defaults(func=run)
    return p


def _preflight(args) -> None:
    """Check what can be checked before ROS starts, so that a fault is the command's one line
    (``valvetrain-twin: error: ...``) and not the node's log: the bag opens, --topics selects something."""
    from ..record.bag import BagReader

    reader = BagReader(args.bag)
    names = list(reader.topics)
    if not names:
        raise BagError(f"bag {args.bag!r} has no topics", "record one with `valvetrain-twin record` or the demo")
    if args.topics:
        chosen = [n for n in names if n.lstrip("/") in args.topics or n in args.topics]
        if not chosen:
            raise BagError(f"--topics {' '.join(args.topics)}: none of them is in {args.bag!r}",
                           f"the bag has: {', '.join(n.lstrip('/') for n in names)}")


def run(args) -> int:
    if not args.rate > 0:
        raise TwinError(f"--rate {args.rate!r} must be > 0", "e.g. --rate 0.5 for half speed")
    if args.wait_subscribers < 0:
        raise TwinError(f"--wait-subscribers {args.wait_subscribers}: must be >= 0")
    _preflight(args)
    try:
        from ..ros import replay_node
    except ImportError as exc:
        raise TwinError(f"replay needs rclpy, which is not importable ({exc})",
                        "install the [ros] extra or source a ROS 2 distro") from None
    argv = [args.bag, "--rate", str(args.rate), "--wait-subscribers", str(args.wait_subscribers)]
    if args.topics:
        argv += ["--topics", *args.topics]
    # no ROS log file in ~/.ros/log (messages still go to the console)
    return replay_node.main([*argv, "--ros-args", "--disable-external-lib-logs"])
