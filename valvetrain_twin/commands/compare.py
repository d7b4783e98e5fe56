"""``valvetrain-twin compare BAG --config CFG``: the model on the bag's own speed trace beside the
measured lift / acceleration / forces, per cycle (valvetrain_twin.bench.compare)."""

from __future__ import annotations

import argparse


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args
    from ..dynamics.models import model_names

    p = sub.add_parser("compare", help="model against a measured (bench) bag: error per channel, phase, float onset",
                       description="Run the model of --config on the bag's own speed trace (as `analyze --model`) "
                                   "and compare it with the measured channels cycle by cycle: RMS and largest "
                                   "error per channel, correlation, the phase of the measured lift, the float "
                                   "onset speed measured vs predicted. The first --skip-cycles cycles (model "
                                   "start-up) are left out. Method: docs/bench_data.md.")
    p.add_argument("bag", metavar="BAG", help="bag of `valvetrain-twin import` (or any bag of the twin's topics)")
    p.add_argument("--model", choices=model_names(), help="dynamics model (default: the bag's, else 1dof)")
    p.add_argument("--skip-cycles", type=int, default=1, metavar="N", help="cycles left out at the start (default 1)")
    p.add_argument("--float-tol-mm", type=float, default=0.02, metavar="MM",
                   help="measured float: lift above the model's cam lift by more than this on 3 consecutive "
                        "samples (default 0.02 mm)")
    p.add_argument("--plot", metavar="FILE", help="write a PNG: measured vs model over the last cycle, error per cycle")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..bench.compare import compare_bench, compare_figure
    from ..config import default_config_path
    from ..errors import InputError
    from ._common import check_output_file, save_figure
    from ._dyn_common import dump_json

    if args.skip_cycles < 0:
        raise InputError(f"--skip-cycles {args.skip_cycles}: must be >= 0")
    if not (args.float_tol_mm > 0):
        raise InputError(f"--float-tol-mm {args.float_tol_mm:g}: must be > 0")
    if args.plot:
        check_output_file(args.plot, "--plot")
    cfg = args.config or str(default_config_path())
    res = compare_bench(args.bag, cfg, args.overrides, args.model, args.skip_cycles, args.float_tol_mm)
    if args.plot:
        save_figure(compare_figure(res), args.plot, "--plot")
    if args.json:
        dump_json({k: v for k, v in res.items() if not k.startswith("_")})
    else:
        print("\n".join(res["lines"]))
        if args.plot:
            print(f"wrote: {args.plot}")
    return 0
