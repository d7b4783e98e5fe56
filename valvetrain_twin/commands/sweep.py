"""``valvetrain-twin sweep``: speed sweep, settled cycle per speed, dynamic separation speed, orders.

    valvetrain-twin sweep --config FILE --rpm-from A --rpm-to B --rpm-step C [--json] [--plot FILE]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from ..errors import InputError
from ._common import check_output_file, save_figure
from ._dyn_common import Progress, add_model_args, dump_json, load, positive


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args

    p = sub.add_parser("sweep", help="speed sweep of a valvetrain model",
                       description="Simulate every speed from --rpm-from to --rpm-to by --rpm-step to its "
                                   "settled cycle; print per speed the peak acceleration, minimum cam contact "
                                   "force while the valve is open (lift-off to closing seating), float, bounces "
                                   "(lift-offs >= 5 um after the closing seating, as the monitor's), seating "
                                   "velocity, spring force and surge, drive torque; the dynamic separation "
                                   "speed and the cam harmonic orders.")
    p.add_argument("--rpm-from", type=float, required=True, metavar="A", help="first engine speed [rpm]")
    p.add_argument("--rpm-to", type=float, required=True, metavar="B", help="last engine speed [rpm]")
    p.add_argument("--rpm-step", type=float, required=True, metavar="C", help="speed step [rpm]")
    add_model_args(p)
    p.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--plot", metavar="FILE", help="write a PNG of the sweep")
    p.add_argument("--progress", action="store_true", help="progress bar on stderr even when not a terminal")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def sweep_figure(res: dict, title: str, rated_rpm: float | None = None, overspeed_rpm: float | None = None):
    """The figure of ``sweep --plot``: one unit per axis (twin axes labelled on both sides), every line
    in a legend, the separation speeds (dynamic, quasi-static) and rated / overspeed marked."""
    import matplotlib

    from ..dynamics.batch import BOUNCE_MIN_HEIGHT_M

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    r = res["results"]
    rpm = np.array(res["rpm"], float)
    get = lambda k: np.array([np.nan if x.get(k) is None else x[k] for x in r], float)  # noqa: E731
    fig, ax = plt.subplots(5, 1, figsize=(8.5, 12), sharex=True)
    ax[0].plot(rpm, get("peak_acceleration_m_s2"), "C0.-", ms=3, label="peak |a|")
    ax[0].set_ylabel("peak |a| [m/s²]")
    ax[1].plot(rpm, get("min_contact_force_n"), "C0.-", ms=3, label="min contact force while open")
    ax[1].axhline(0.0, color="0.3", lw=0.6, gid="reference")
    ax[1].set_ylabel("contact force [N]")
    axf = ax[1].twinx()
    width = (rpm[1] - rpm[0]) * 0.8 if len(rpm) > 1 else 1.0
    axf.bar(rpm, get("float_total_cam_deg"), width=width, color="r", alpha=0.3, label="float (right)")
    axf.set_ylabel("float [cam deg / cycle]", color="r")
    ax[2].plot(rpm, get("seating_velocity_m_s"), "C0.-", ms=3, label="seating velocity")
    ax[2].set_ylabel("seating velocity [m/s]")
    axb = ax[2].twinx()
    axb.plot(rpm, get("bounces_per_cycle"), "C1s--", ms=3,
             label=f"bounces ≥ {BOUNCE_MIN_HEIGHT_M * 1e6:g} µm (right)")
    axb.set_ylabel("bounces per cycle [1]", color="C1")
    ax[3].plot(rpm, get("surge_amplitude_n"), "C0.-", ms=3, label="spring surge amplitude")
    ax[3].set_ylabel("surge amplitude [N]")
    ax[4].plot(rpm, get("peak_drive_torque_n_m"), "C0.-", ms=3, label="peak cam drive torque")
    ax[4].set_ylabel("drive torque [N·m]")
    ax[4].set_xlabel("engine speed [rpm]")
    marks = []
    if res.get("dynamic_separation_speed_rpm"):
        marks.append((res["dynamic_separation_speed_rpm"], dict(color="r", lw=0.9, ls="--"),
                      f"separation (dynamic) {res['dynamic_separation_speed_rpm']:.0f} rpm"))
    qs = res.get("qs_separation_speed_rpm")
    if qs is not None and math.isfinite(qs) and qs <= rpm.max():
        marks.append((qs, dict(color="k", lw=0.9, ls=":"), f"separation (quasi-static) {qs:.0f} rpm"))
    if rated_rpm:
        marks.append((rated_rpm, dict(color="g", lw=1.2, ls="-", alpha=0.6), f"rated {rated_rpm:g} rpm"))
    if overspeed_rpm:
        marks.append((overspeed_rpm, dict(color="m", lw=1.2, ls="-.", alpha=0.7), f"overspeed {overspeed_rpm:g} rpm"))
    for a in ax:
        for x, style, lab in marks:
            a.axvline(x, label=lab, **style)
    for a, tw in ((ax[0], None), (ax[1], axf), (ax[2], axb), (ax[3], None), (ax[4], None)):
        h, lab = a.get_legend_handles_labels()
        if tw is not None:
            h2, l2 = tw.get_legend_handles_labels()
            h, lab = h + h2, lab + l2
        if a is not ax[0]:  # the speed marks are listed once, in the top panel
            keep = [i for i, t in enumerate(lab) if t not in {m[2] for m in marks}]
            h, lab = [h[i] for i in keep], [lab[i] for i in keep]
        a.legend(h, lab, fontsize=7.5, loc="upper left")
        a.grid(alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def plot_sweep(path, res: dict, title: str, rated_rpm: float | None = None,
               overspeed_rpm: float | None = None) -> None:
    save_figure(sweep_figure(res, title, rated_rpm, overspeed_rpm), path, "--plot")


def run(args) -> int:
    from ..config import check_engine_rpm
    from ..dynamics import sweep

    positive("--spacing-deg", args.spacing_deg)
    if args.processes < 1 or args.processes > 64:
        raise InputError(f"--processes {args.processes}: must be 1..64")
    from ..dynamics.batch import BOUNCE_MIN_HEIGHT_M, speed_range

    rpms = speed_range(args.rpm_from, args.rpm_to, args.rpm_step)
    vt, path = load(args)
    if args.plot:
        check_output_file(args.plot, "--plot")  # after the config check, before the run
    check_engine_rpm(args.rpm_to, "--rpm-to", vt.engine.get("overspeed_rpm"))
    bar = Progress(f"sweep {args.model}", True if args.progress else None)
    t0 = time.perf_counter()
    res = sweep(vt, args.model, args.rpm_from, args.rpm_to, args.rpm_step, spacing_deg=args.spacing_deg,
                processes=args.processes, progress=bar)
    wall = time.perf_counter() - t0
    sim_time = sum(r["cycles_run"] * 120.0 / r["rpm"] for r in res["results"])
    res["wall_s"] = wall
    res["simulated_s"] = sim_time
    if args.plot:
        plot_sweep(args.plot, res, f"{vt.name} valvetrain, {args.model}, sweep {args.rpm_from:g}-{args.rpm_to:g} rpm",
                   rated_rpm=vt.engine.get("rated_speed_rpm"), overspeed_rpm=vt.engine.get("overspeed_rpm"))
    if args.json:
        dump_json({"config": str(path), **res})
        return 0
    print(f"{vt.name} valvetrain, model {args.model}, {len(rpms)} speeds, config {path}")
    print(f"{'rpm':>7} {'peak|a|':>8} {'minFc':>7} {'float':>6} {'bnc':>4} {'rebnd':>5} {'v_seat':>6} "
          f"{'Fspr':>6} {'surge':>6} {'T_max':>6} settled")
    print(f"{'':>7} {'m/s2':>8} {'N,open':>7} {'camdeg':>6} {'/cyc':>4} {'um':>5} {'m/s':>6} {'N':>6} {'N':>6} "
          f"{'N*m':>6}")
    for r in res["results"]:
        print(f"{r['rpm']:7.0f} {r['peak_acceleration_m_s2']:8.0f} {r['min_contact_force_n']:7.1f} "
              f"{r['float_total_cam_deg']:6.1f} {r['bounces_per_cycle']:4.0f} {r['max_rebound_height_m'] * 1e6:5.1f} "
              f"{r['seating_velocity_m_s']:6.3f} {r['peak_spring_force_n']:6.0f} {r['surge_amplitude_n']:6.1f} "
              f"{r['peak_drive_torque_n_m']:6.1f} {'yes' if r['settled'] else 'NO'}")
    print("minFc: lowest cam contact force while the valve is open (kinematic lift > 0, valve off its seat,\n"
          "  from lift-off to the closing seating)")
    print(f"bnc: lift-offs >= {BOUNCE_MIN_HEIGHT_M * 1e6:g} um after the closing seating, per cycle (as the monitor's "
          f"bounce_min_height_mm);\n  rebnd: highest valve lift after the closing, counted or not")
    sep = res["dynamic_separation_speed_rpm"]
    print(f"dynamic separation speed: {'none in the sweep' if sep is None else f'{sep:.0f} rpm'}; "
          f"quasi-static: {res['qs_separation_speed_rpm']:.0f} rpm")
    d = res["derived"]
    print(f"harmonic orders (cam acceleration) vs f_n {d['f_n_hz']:.0f} Hz and surge {d['surge_hz']:.0f} Hz:")
    print(f"{'order':>6} {'rel.amp':>8} {'rpm@f_n':>8} {'rpm@surge':>9}")
    for h in res["harmonics"]:
        if h["relative"] >= 0.02:
            print(f"{h['order']:6d} {h['relative']:8.3f} {h['resonance_rpm_train']:8.0f} {h['resonance_rpm_surge']:9.0f}")
    print(f"wall {wall:.2f} s for {sim_time:.1f} s simulated ({sim_time / wall:.0f}x)")
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
