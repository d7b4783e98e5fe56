"""``valvetrain-twin demo``: run the whole twin (crank -> sim -> monitor [+ recorder]) and report.

See :mod:`valvetrain_twin.demo` for the orchestration and its hooks (extra processes, post-run hooks).
"""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    from ..demo import PROFILES

    p = sub.add_parser("demo", help="run the twin end to end and print what the monitor found",
                       description="Start crank_publisher, sim_node and monitor_node as separate processes on an "
                                   "isolated localhost DDS domain, run a speed profile, stop them cleanly and "
                                   "print the monitor's findings. Ends by itself.")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="profile length in seconds of profile time (default 40; with --camshaft 20)")
    p.add_argument("--profile", default="overspeed", choices=PROFILES,
                   help="speed profile (default overspeed: idle -> past overspeed -> idle)")
    p.add_argument("--trace", metavar="CSV", default=None,
                   help="speed trace for --profile csv (columns time_s,engine_rpm; default the shipped example)")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="run folder for logs, events and recordings (default runs/demo_<date>_<time>)")
    p.add_argument("--time-scale", dest="time_scale", type=float, default=1.0, metavar="X",
                   help="profile seconds per wall second (default 1)")
    p.add_argument("--domain-id", dest="domain_id", type=int, default=None, metavar="N",
                   help="ROS_DOMAIN_ID to use (default: a random one, localhost-only discovery)")
    p.add_argument("--params-file", dest="params_file", default=None, metavar="YAML",
                   help="ROS params file for the nodes (default the shipped config/twin.yaml)")
    p.add_argument("--composed", action="store_true",
                   help="run sim_node and monitor_node in one process (twin_node; the monitor takes the blocks by a "
                        "direct call): less CPU on a slow machine, the same topics for the recorder and outside tools")
    p.add_argument("--camshaft", nargs="?", const="", default=None, metavar="CAMSHAFT.yaml",
                   help="the whole camshaft: every lobe of this camshaft file (default the shipped 12-lobe "
                        "config/camshaft/dmu_qsk19.yaml) on one torsional shaft in sim_node, a monitor per lobe, "
                        "the bag analysed per lobe; --set applies to the camshaft document")
    p.add_argument("--spacing-deg", dest="spacing_deg", type=float, default=None, metavar="DEG",
                   help="sim_node's sample spacing [cam deg] (default the params file's 0.5; with --camshaft 1.0: "
                        "docs/camshaft.md \"The demo\" for what keeps up)")
    # recorder + Rerun (valvetrain_twin.demo_hooks)
    p.add_argument("--no-record", dest="record", action="store_false",
                   help="do not record the run to <run folder>/bag (nor analyse it)")
    p.add_argument("--rerun", choices=("off", "spawn", "serve"), default="off",
                   help="live Rerun view: spawn a viewer, or serve gRPC for one elsewhere (demo.rrd is always written)")
    from ..cli import add_config_args

    add_config_args(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..demo import CAMSHAFT_DURATION_S, run_demo
    from ..demo_hooks import install

    install(record=getattr(args, "record", True), rerun=getattr(args, "rerun", "off"))
    camshaft = getattr(args, "camshaft", None)
    duration = args.duration if args.duration is not None else (CAMSHAFT_DURATION_S if camshaft is not None else 40.0)
    run_demo(duration=duration, profile=args.profile, out_dir=args.out, time_scale=args.time_scale,
             domain_id=args.domain_id, params_file=args.params_file, trace=args.trace,
             config=args.config, overrides=args.overrides, composed=args.composed,
             camshaft=camshaft, spacing_deg=getattr(args, "spacing_deg", None))
    return 0
