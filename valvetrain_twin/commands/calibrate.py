"""``valvetrain-twin calibrate BAG --config CFG --fit PATH[,PATH...]``: least-squares fit of config
parameters to a measured bag, with confidence intervals, correlations and identifiability
(valvetrain_twin.bench.calibrate)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args
    from ..dynamics.models import model_names

    p = sub.add_parser("calibrate", help="fit config parameters to a measured (bench) bag",
                       description="Fit the YAML paths of --fit (damping, stiffnesses, lash, masses, spring "
                                   "parameters) so that the model on the bag's own speed trace matches the measured "
                                   "channels (scipy.optimize.least_squares, bounds from the config loader's "
                                   "ranges); report each estimate with its 95 %% confidence interval, the "
                                   "correlations, the residuals before and after, flag parameters the data cannot "
                                   "determine, and write the calibrated config. Method: docs/bench_data.md.")
    p.add_argument("bag", metavar="BAG", help="bag of `valvetrain-twin import`")
    p.add_argument("--fit", required=True, metavar="PATH[,PATH...]",
                   help="dotted YAML paths of the parameters, e.g. valvetrains.exhaust.train.damping_n_s_per_m")
    p.add_argument("--channels", metavar="NAME[,NAME...]", help="measured channels to fit (default: every measured "
                                                                "one of lift, velocity, acceleration, forces)")
    p.add_argument("--model", choices=model_names(), help="dynamics model (default: the bag's, else 1dof)")
    p.add_argument("--skip-cycles", type=int, default=1, metavar="N", help="cycles left out at the start (default 1)")
    p.add_argument("--max-runs", type=int, default=60, metavar="N", help="residual evaluations per fit stage, finite-difference Jacobian runs not counted (default 60)")
    p.add_argument("--out", metavar="FILE", help="calibrated config to write (default: <CONFIG>_calibrated.yaml)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    add_config_args(p, required=True)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from dataclasses import asdict

    from ..bench.calibrate import calibrate, write_calibrated
    from ..errors import InputError
    from ._common import check_output_file
    from ._dyn_common import dump_json

    fit = [x.strip() for x in args.fit.split(",") if x.strip()]
    chans = [x.strip() for x in args.channels.split(",") if x.strip()] if args.channels else None
    if args.skip_cycles < 0 or args.max_runs < 1:
        raise InputError("--skip-cycles must be >= 0 and --max-runs >= 1")
    out = Path(args.out) if args.out else Path(args.config).with_name(Path(args.config).stem + "_calibrated.yaml")
    check_output_file(out, "--out")
    cal = calibrate(args.bag, args.config, fit, args.overrides, args.model, chans, args.skip_cycles, args.max_runs)
    write_calibrated(args.config, str(out), cal)
    if args.json:
        d = asdict(cal)
        d["written"] = str(out)
        dump_json(d)
    else:
        print("\n".join(cal.lines()))
        print(f"wrote: {out}")
    return 0
