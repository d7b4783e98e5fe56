"""``valvetrain-twin explore``: a design study (DOE, Monte Carlo tolerances) on Dask, results as Zarr.

    valvetrain-twin explore STUDY.yaml --out RESULT.zarr [--scheduler URL | --workers N] [--resume]
                            [--csv FILE] [--plots DIR] [--rank-by RESPONSE] [--top N]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from ..errors import InputError
from ._common import check_output_file, save_figure
from ._dyn_common import Progress


def register(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("explore", help="design study (DOE / Monte Carlo) on Dask, results as xarray/Zarr",
                       description="Run every design of a study file (factors by config path, a full-factorial, "
                                   "Latin-hypercube, Sobol or Monte Carlo design; docs/studies.md) through the "
                                   "speed sweep of its model, on a Dask cluster (a local one by default), and write "
                                   "the responses per design and speed to a Zarr store as they finish; print the "
                                   "ranked designs.")
    p.add_argument("study", metavar="STUDY.yaml", help="study file (examples: config/studies/)")
    p.add_argument("--out", required=True, metavar="RESULT.zarr", help="Zarr store to write (must not exist unless "
                   "--resume)")
    p.add_argument("--resume", action="store_true", help="continue the study in --out: run the designs not yet in it")
    p.add_argument("--scheduler", metavar="URL", default=None,
                   help="address of a running Dask scheduler, e.g. tcp://HOST:8786 (default: start a local cluster)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: the machine's cores); 0: run in this "
                        "process without Dask")
    p.add_argument("--csv", metavar="FILE", help="also write one row per design to a CSV file")
    p.add_argument("--plots", metavar="DIR", help="write main_effects.png, scatter_matrix.png (and for a "
                   "Monte Carlo separation_speed.png) into DIR")
    p.add_argument("--rank-by", default="separation_speed_rpm", metavar="RESPONSE",
                   help="response the table is ranked by (default separation_speed_rpm)")
    p.add_argument("--top", type=int, default=10, metavar="N", help="designs shown in the ranked table (default 10)")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr even when not a terminal")
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..studies import design_count, load_study
    from ..studies.evaluate import RESPONSES

    if args.workers is not None and not 0 <= args.workers <= 256:
        raise InputError(f"--workers {args.workers}: must be 0..256")
    if args.scheduler is not None and args.workers is not None:
        raise InputError("--workers: the cluster of --scheduler has its own workers", "give one of the two")
    if args.top < 1:
        raise InputError(f"--top {args.top}: must be >= 1")
    if args.rank_by not in RESPONSES:
        raise InputError(f"--rank-by {args.rank_by!r}: not a response", f"choose one of: {', '.join(RESPONSES)}")
    st = load_study(args.study)
    if st.design_type == "optimize":
        raise InputError(f"study {args.study!r} has no design: section (it is for `valvetrain-twin optimize`)",
                         "add a design: section to explore it")
    out = Path(args.out)
    if out.exists() and not args.resume:
        raise InputError(f"--out {str(out)!r} exists", "add --resume to continue that study, or choose another path")
    if args.csv:
        check_output_file(args.csv, "--csv")
    if args.plots:
        try:
            os.makedirs(args.plots, exist_ok=True)
        except OSError as exc:
            raise InputError(f"--plots {args.plots!r}: cannot make the folder ({exc.strerror or exc})") from None
    n = design_count(st)
    where = ("in this process" if args.workers == 0 else f"scheduler {args.scheduler}" if args.scheduler
             else f"local cluster of {args.workers or 'all'} worker processes")
    print(f"study {st.name}: {n} designs ({st.design_type}, {len(st.factors)} factors), {len(st.eval_speeds())} "
          f"speeds {st.eval_speeds()[0]:g}-{st.eval_speeds()[-1]:g} rpm, model {st.model}, valve {st.valve}; {where}")
    from ..studies.runner import run_study

    try:
        info = run_study(st, out, scheduler=args.scheduler, workers=args.workers, serial=args.workers == 0,
                         resume=args.resume, progress=Progress(f"explore {st.name}", True if args.progress else None))
    except KeyboardInterrupt:
        print(f"interrupted: the finished batches are in {out}; `valvetrain-twin explore {args.study} --out {out} "
              "--resume` continues", flush=True)
        raise
    print(f"{info['designs_run']} designs run in {info['wall_s']:.1f} s"
          + (f" ({info['batches_before']} of {info['batches']} batches were already in the store)"
             if info["batches_before"] else "") + f"; results: {out}")
    _report(args, st, out)
    return 0


def _report(args, st, out: Path) -> None:
    from ..studies import open_store
    from ..studies import report

    ds = open_store(out).load()
    print(report.ranked_table(ds, args.rank_by, args.top))
    bad = report.invalid_summary(ds)
    if bad:
        print(bad)
    if st.design_type == "monte-carlo":
        p1, nv, cens = report.percentile_1(ds)
        top = float(ds["speed_rpm"].values.max())
        txt = f"> {top:.0f} rpm (above the study's speeds)" if p1 == float("inf") else f"{p1:.0f} rpm"
        print(f"separation speed, 1st percentile of {nv} valid designs: {txt}; {cens} without float up to "
              f"{top:.0f} rpm")
    if args.csv:
        report.write_csv(ds, args.csv)
        print(f"csv: {args.csv}")
    if args.plots:
        paths = [save_figure(report.plot_main_effects(ds), Path(args.plots) / "main_effects.png", "--plots"),
                 save_figure(report.plot_scatter_matrix(ds), Path(args.plots) / "scatter_matrix.png", "--plots")]
        if st.design_type == "monte-carlo":
            paths.append(save_figure(report.plot_separation_distribution(ds), Path(args.plots) /
                                     "separation_speed.png", "--plots"))
        print("plots: " + ", ".join(map(str, paths)))
