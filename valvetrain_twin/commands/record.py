"""``valvetrain-twin record``: record the twin's topics to a rosbag2 bag (runs the ``recorder`` node),
or ``--repair BAG``: rewrite a bag cut by a kill / crash as a clean one."""

from __future__ import annotations

import argparse

from ..errors import TwinError


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("record", help="record the twin's topics to a rosbag2 bag (MCAP / sqlite3)",
                       description="Record every topic of the twin to a bag under bags/<timestamp>/ "
                                   "until Ctrl-C / SIGTERM (or --duration). After a hard kill the bag "
                                   "is readable up to ~0.5 s before it; --repair rewrites it as a clean bag.")
    p.add_argument("--out", metavar="DIR", default="", help="bag folder to create (default: bags/<timestamp>)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap")
    p.add_argument("--compress", choices=("none", "zstd"), default="none", help="zstd: MCAP chunks / sqlite3 messages")
    p.add_argument("--split-size-mb", type=float, default=0.0, metavar="MB", help="new file every MB (0: never)")
    p.add_argument("--split-duration", type=float, default=0.0, metavar="S", help="new file every S seconds (0: never)")
    p.add_argument("--flush-period", type=float, default=0.5, metavar="S",
                   help="flush to disk every S seconds: the most a hard kill can lose (default 0.5)")
    p.add_argument("--duration", type=float, default=0.0, metavar="S", help="stop after S seconds (0: until Ctrl-C)")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="topics to record (default: all of the contract)")
    p.add_argument("--repair", metavar="BAG", help="do not record: rewrite BAG (e.g. cut by a kill) as a clean bag in --out")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    if args.repair:
        from ..record.bag import repair_bag

        dst, reader = repair_bag(args.repair, args.out or None)
        for w in reader.warnings:
            print(f"warning: {w}")
        print(f"repaired {reader.message_count} messages of {args.repair} into {dst}")
        return 0
    from ..config import check_number

    # the recorder node's parameter ranges, checked here so that a bad value is one line, not a node failure
    check_number(args.duration, "--duration", lo=0.0, hi=1e9, unit="s")
    check_number(args.flush_period, "--flush-period", lo=0.01, hi=10.0, unit="s")
    check_number(args.split_size_mb, "--split-size-mb", lo=0.0, hi=1e6, unit="MB")
    check_number(args.split_duration, "--split-duration", lo=0.0, hi=1e9, unit="s")
    try:
        from ..ros import recorder_node
    except ImportError as exc:
        raise TwinError(f"recording needs rclpy, which is not importable ({exc})",
                        "install the [ros] extra or source a ROS 2 distro") from None
    # --disable-external-lib-logs: no ROS log file in ~/.ros/log (messages still go to the console)
    from ..demo import ros_value

    ros = ["--ros-args", "--disable-external-lib-logs", "-p", f"output:={ros_value(args.out)}",
           "-p", f"storage:={args.storage}",
           "-p", f"compression:={args.compress}", "-p", f"split_size_mb:={float(args.split_size_mb)}",
           "-p", f"split_duration_s:={float(args.split_duration)}", "-p", f"flush_period_s:={float(args.flush_period)}",
           "-p", f"duration_s:={float(args.duration)}"]
    if args.topics:
        ros += ["-p", "topics:=[" + ",".join(f"'{t}'" for t in args.topics) + "]"]
    return recorder_node.main(["valvetrain-twin-record", *ros])
