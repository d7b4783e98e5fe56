"""``valvetrain-twin analyze BAG``: offline analysis of a recording (summary, JSON, plots, Rerun .rrd)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..cli import add_config_args
from ..errors import ConfigError, InputError


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("analyze", help="analyse a bag: events, peaks per cycle, separation speed, plots, .rrd",
                       description="Read a bag of the twin's topics (its own or a bench's; also one cut by a "
                                   "kill), say what of the published stream is missing from it (against the "
                                   "publishers' own counts in its diagnostics: crank stamp gaps, cam-angle holes "
                                   "of the sample blocks, events), fold the samples per cam cycle, run the live "
                                   "monitor's code over it and write summary.txt, summary.json, cycles.png, "
                                   "peaks.png, harmonics.png and analysis.rrd to --out. A bag of sim_node's camshaft "
                                   "mode (camshaft/samples) is analysed per lobe, with the drive torque and twist "
                                   "of the shaft, camshaft.png and a Rerun view of the whole camshaft.")
    p.add_argument("bag", metavar="BAG", help="bag folder (metadata.yaml + .mcap/.db3) or one .mcap/.db3 file")
    p.add_argument("--out", metavar="DIR", help="output folder (default: <BAG>_analysis)")
    p.add_argument("--json", action="store_true", help="print the JSON summary on stdout instead of the text")
    p.add_argument("--model", metavar="CONFIG", help="run the model of CONFIG on the bag's speed trace and "
                                                      "report the differences against the recorded lift/acceleration "
                                                      "(a camshaft bag: CONFIG a camshaft file, every lobe re-simulated "
                                                      "on the coupled shaft and compared per lobe)")
    p.add_argument("--model-kind", metavar="NAME", help="dynamics model for --model (1dof, 2dof, ohc, pushrod; default: "
                                                        "the config's; a camshaft: every lobe's)")
    p.add_argument("--monitor-params", metavar="FILE",
                   help="monitor thresholds: a YAML mapping of monitor parameters or a ROS params file "
                        "(config/monitor_node.yaml); default: the live monitor's settings recorded on "
                        "valvetrain/monitor_params, else the monitor's defaults")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    p.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    p.add_argument("--rrd-full", action="store_true",
                   help="every sample and a 3D frame per 2° in analysis.rrd (~10x larger; default: one sample "
                        "per ~4° of cam, full resolution around event onsets and over the last cycles)")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def _monitor_config(path):
    if not path:
        return None
    from ..config import load_yaml
    from ..monitor import MonitorConfig

    data = load_yaml(path)
    # a ROS params file: {node_name: {ros__parameters: {...}}}
    for v in list(data.values()):
        if isinstance(v, dict) and isinstance(v.get("ros__parameters"), dict):
            data = v["ros__parameters"]
            break
    from ..monitor import PARAMS

    params = {k: v for k, v in data.items() if k in PARAMS}
    if not params and data:
        raise ConfigError(f"{path}: no monitor parameters found", f"known keys: {', '.join(PARAMS)}")
    return MonitorConfig.from_params(params, path=str(path))


def run(args) -> int:
    from ..analysis.recording import analyze_bag, summary_text
    from ..analysis.report import _clean, write_report
    from ..config import load_config

    mon = _monitor_config(args.monitor_params)
    out = Path(args.out) if args.out else Path(str(Path(args.bag).resolve()).rstrip("/") + "_analysis")
    from ..live_camshaft import run_camshaft_on_trace

    a = analyze_bag(args.bag, monitor_config=mon, model_config=args.model, model_overrides=args.overrides,
                    model=args.model_kind, camshaft_runner=run_camshaft_on_trace)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot create the folder ({exc.strerror or exc})",
                         "choose a writable folder with --out") from None
    cfg = None
    try:
        cfg, _ = load_config(args.config or args.model, args.overrides)
    except ConfigError:
        cfg = None  # the 3D view then draws the cam from the recorded kinematic lift
    try:
        files = write_report(a, out, plots=not args.no_plots, rrd=not args.no_rrd, config=cfg,
                             rrd_full=args.rrd_full)
    except OSError as exc:
        raise InputError(f"--out {str(out)!r}: cannot write {exc.filename or 'the report'} ({exc.strerror or exc})",
                         "free space or choose another folder with --out") from None
    if args.json:
        json.dump(_clean(a.summary), sys.stdout, indent=1, allow_nan=False)
        print()
    else:
        print(summary_text(a))
        print("wrote: " + ", ".join(str(p) for p in files.values()))
    return 0
