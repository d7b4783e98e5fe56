"""``valvetrain-twin export BAG --out OUT [--format mcap|csv] [--every N]``: one message (or CSV row)
per sample, with named fields stamped with the sample time, for PlotJuggler, Foxglove and spreadsheets.

The live twin keeps its block stream (``valvetrain/samples``); this rewrites a recorded bag offline
(``valvetrain_twin.record.export``)."""

from __future__ import annotations

import argparse
import time

from ..errors import InputError


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "export", help="a bag's sample blocks as one message / CSV row per sample (PlotJuggler, Foxglove)",
        description="Rewrite the sample blocks (valvetrain/samples) of BAG as one message per sample, stamped with "
                    "the sample time: --format mcap writes a bag with /valvetrain/export/joint_states (joints "
                    "camshaft and valve: position, velocity, effort) and /valvetrain/export/channels (the other "
                    "channels by name, value in position) beside the bag's other topics (events, diagnostics, ...); "
                    "--format csv writes one row per sample, first column time[s]. SI units throughout. "
                    "Open the result in PlotJuggler or Foxglove (config/foxglove/valvetrain_twin.json); "
                    "docs/usage.md 'PlotJuggler / Foxglove'.")
    p.add_argument("bag", metavar="BAG", help="a bag folder (or .mcap / .db3 file) recorded by the twin")
    p.add_argument("--out", required=True, metavar="OUT",
                   help="the bag folder (mcap) or the .csv file to write; must not exist")
    p.add_argument("--format", choices=("mcap", "csv"), default=None,
                   help="mcap (a rosbag2 bag, the default) or csv (default: csv when OUT ends in .csv)")
    p.add_argument("--every", type=int, default=1, metavar="N",
                   help="export every N-th sample (default 1: all); e.g. 8 at 0.25° spacing = one per 2 cam°")
    p.add_argument("--compression", choices=("zstd", "none"), default="zstd",
                   help="MCAP chunk compression (default zstd; Foxglove and PlotJuggler read both)")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..record.export import CHANNELS_TOPIC, JOINTS_TOPIC, export_bag

    fmt = args.format or ("csv" if str(args.out).lower().endswith(".csv") else "mcap")
    if fmt == "mcap" and str(args.out).lower().endswith(".csv"):
        raise InputError(f"--out {args.out!r} ends in .csv but --format is mcap", "drop --format or give a folder name")
    t0 = time.perf_counter()
    res = export_bag(args.bag, args.out, fmt=fmt, every=args.every, compression=args.compression)
    dt = time.perf_counter() - t0
    for w in res.warnings:
        print(f"warning: {w}")
    span = (f", {res.t_first:.6f}–{res.t_last:.6f} s" if res.samples_written else "")
    every = f" (one in {args.every})" if args.every > 1 else ""
    print(f"{res.samples_written:,} of {res.samples_read:,} samples{every} from {res.blocks:,} blocks{span} "
          f"-> {res.path} ({fmt}, {dt:.1f} s)")
    if fmt == "mcap":
        copied = sum(res.passthrough.values())
        print(f"  {JOINTS_TOPIC}, {CHANNELS_TOPIC}: {res.samples_written:,} messages each; "
              f"{copied:,} messages of {len(res.passthrough)} other topics copied"
              + (f" ({', '.join(sorted(res.passthrough))})" if res.passthrough else ""))
    return 0
