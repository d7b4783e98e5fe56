"""``valvetrain-twin import FILE --map MAP.yaml --out BAG``: a bench measurement (MDF4, TDMS, CSV) -> a bag
of the twin's topics (docs/bench_data.md)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..errors import InputError


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args

    p = sub.add_parser("import", help="import a bench measurement (MDF4, TDMS, CSV) into a bag of the twin's topics",
                       description="Read a bench file with asammdf (MDF4), npTDMS (TDMS) or as CSV, take the "
                                   "channels the mapping names (crank angle or encoder pulses, speed, lift, "
                                   "acceleration, spring force, cylinder pressure), resample them from time to the "
                                   "cam-angle grid and write a bag with valvetrain/samples (measured channels, "
                                   "the others NaN), crank_readings and valvetrain/derived, which `analyze`, "
                                   "`compare`, `calibrate` and `replay` read. Format: docs/bench_data.md.")
    p.add_argument("file", metavar="FILE", help="bench file (.mf4, .tdms, .csv)")
    p.add_argument("--map", dest="mapping", metavar="MAP.yaml", help="channel mapping (examples: config/bench/)")
    p.add_argument("--out", metavar="BAG", help="bag folder to create (default: <FILE>_bag)")
    p.add_argument("--spacing-deg", type=float, metavar="DEG", help="cam-angle grid [cam deg] (default: the mapping's)")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap", help="bag storage (default mcap)")
    p.add_argument("--list", action="store_true", help="list the file's channels and exit (needs --format or a "
                                                       "known suffix)")
    p.add_argument("--format", choices=("mdf4", "tdms", "csv"), help="file format (default: mapping's, else the suffix)")
    p.add_argument("--json", action="store_true", help="print the import summary as JSON")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..bench.importer import import_bench, list_channels
    from ..bench.mapping import SUFFIXES, load_mapping
    from ._dyn_common import dump_json

    if args.list:
        fmt = args.format or (load_mapping(args.mapping).file_format(args.file) if args.mapping else
                              SUFFIXES.get(Path(args.file).suffix.lower()))
        if fmt is None:
            raise InputError(f"{args.file}: unknown file format", "give --format mdf4|tdms|csv")
        for n in list_channels(args.file, fmt):
            print(n)
        return 0
    if not args.mapping:
        raise InputError("import: --map MAP.yaml is required", "start from an example in config/bench/")
    m = load_mapping(args.mapping)
    if args.format:
        from dataclasses import replace

        m = replace(m, format=args.format)
    out = Path(args.out) if args.out else Path(str(Path(args.file).resolve()) + "_bag")
    if args.spacing_deg is not None and not (0.001 <= args.spacing_deg <= 5.0):
        raise InputError(f"--spacing-deg {args.spacing_deg:g}: must be >= 0.001 and <= 5 cam deg")
    res = import_bench(args.file, m, out, config=args.config, overrides=args.overrides, spacing_deg=args.spacing_deg,
                       storage=args.storage)
    if args.json:
        dump_json(res.to_dict())
    else:
        print("\n".join(res.lines()))
    sys.stdout.flush()
    return 0
