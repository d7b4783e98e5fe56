"""``valvetrain-twin simulate``: one engine speed, settled cycle, summary / CSV / plot.

    valvetrain-twin simulate --config FILE --rpm RPM [--model 1dof|2dof|ohc|pushrod] [--json] [--csv FILE] [--plot FILE]

The report ends with the design checks (:mod:`valvetrain_twin.dynamics.checks`): each a value, its
limit and a verdict; ``--json`` has them under ``checks`` (keys with their unit) and ``check_verdicts``.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from ..errors import InputError
from ._common import check_output_file, save_figure
from ._dyn_common import add_model_args, dump_json, load, positive


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args

    p = sub.add_parser("simulate", help="simulate the valvetrain at one engine speed",
                       description="Run a valvetrain model at constant engine speed until the cam cycle is "
                                   "periodic and report peak acceleration, contact and seat forces, float, "
                                   "bounce, spring surge and drive torque of the settled cycle.")
    p.add_argument("--rpm", type=float, required=True, help="engine (crank) speed [rpm]; cam speed = rpm/2")
    add_model_args(p)
    p.add_argument("--cycles", type=int, default=1, help="cam revolutions to output after settling (default 1)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    p.add_argument("--csv", metavar="FILE", help="write the samples (SI, columns of the topic contract)")
    p.add_argument("--plot", metavar="FILE", help="write a PNG of lift, acceleration and forces")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def write_csv(path, samples: np.ndarray) -> None:
    from ..contract import channel_label

    try:
        np.savetxt(path, samples, delimiter=",", header=channel_label(), comments="", fmt="%.9g")
    except OSError as exc:
        raise InputError(f"--csv {str(path)!r}: cannot write the file ({exc.strerror or exc})",
                         "choose a writable path") from None


def plot_result(path, res, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = res.samples
    from ..contract import CHANNEL_INDEX as C

    crank = np.degrees(2 * np.mod(s[:, C["cam_angle"]], 2 * math.pi))
    o = np.argsort(crank, kind="stable") if res.samples.shape[0] else slice(None)
    fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
    ax[0].plot(crank[o], s[o, C["kinematic_lift"]] * 1e3, "k--", lw=0.8, label="kinematic")
    ax[0].plot(crank[o], s[o, C["valve_lift"]] * 1e3, lw=1.0, label="dynamic")
    ax[0].set_ylabel("valve lift [mm]")
    ax[0].legend()
    ax[1].plot(crank[o], s[o, C["valve_acceleration"]], lw=0.8)
    ax[1].set_ylabel("valve acceleration [m/s²]")
    ax[2].plot(crank[o], s[o, C["contact_force"]], lw=0.8, label="cam contact")
    ax[2].plot(crank[o], s[o, C["seat_force"]], lw=0.8, label="seat")
    ax[2].plot(crank[o], s[o, C["spring_force_retainer"]], lw=0.8, label="spring (retainer)")
    ax[2].set_ylabel("force [N]")
    ax[2].set_xlabel("crank angle [deg]")
    ax[2].legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, "--plot")


def run(args) -> int:
    from ..config import check_engine_rpm
    from ..dynamics import simulate
    from ..dynamics.checks import design_checks, verdicts

    rpm = positive("--rpm", args.rpm)
    positive("--spacing-deg", args.spacing_deg)
    if args.cycles < 1 or args.cycles > 1000:
        raise InputError(f"--cycles {args.cycles}: must be 1..1000")
    vt, path = load(args)
    for opt, out in (("--csv", args.csv), ("--plot", args.plot)):
        if out:
            check_output_file(out, opt)  # after the config check, before the run
    check_engine_rpm(rpm, "--rpm", vt.engine.get("overspeed_rpm"))
    res = simulate(vt, args.model, rpm, cycles=args.cycles, spacing_deg=args.spacing_deg)
    summ = res.summary()
    d = res.derived
    if args.csv:
        write_csv(args.csv, res.samples)
    if args.plot:
        plot_result(args.plot, res, f"{vt.name} valvetrain, {args.model}, {rpm:g} rpm (config {path.name})")
    checks = design_checks(vt, res.samples, summ)
    if args.json:
        dump_json({"config": str(path), "valve": vt.name, "spacing_deg": args.spacing_deg, "summary": summ,
                   "derived": d, "checks": checks, "check_verdicts": verdicts(checks)})
        return 0
    print(f"{vt.name} valvetrain, model {args.model}, {rpm:g} rpm engine ({rpm / 2:g} rpm cam), "
          f"config {path}")
    print(f"  f_n {d['f_n_hz']:.0f} Hz, surge {d['surge_hz']:.0f} Hz, delta_d (w/W)^2 "
          f"{(rpm * math.pi / 60 / d['omega_n_rad_s']) ** 2:.2e}, quasi-static separation "
          f"{d['qs_separation_speed_rpm']:.0f} rpm")
    print(f"  settled: {'yes' if summ['settled'] else 'NO'} after {summ['cycles_run']} cycles")
    print(f"  peak lift {summ['peak_lift_mm']:.3f} mm, peak |acceleration| {summ['peak_acceleration_m_s2']:.0f} m/s^2")
    print(f"  min contact force while open {summ['min_contact_force_n']:.1f} N, peak spring force "
          f"{summ['peak_spring_force_n']:.0f} N, surge amplitude {summ['surge_amplitude_n']:.1f} N")
    if summ["float"]:
        rng = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in summ["float_ranges_crank_deg"][:6])
        print(f"  FLOAT: {summ['float_total_cam_deg']:.1f} cam deg per cycle at crank deg {rng}")
    else:
        print("  no float")
    print(f"  seatings per cycle {summ['seatings_per_cycle']:g} (bounces >= 5 um {summ['bounces_per_cycle']:g}; "
          f"highest rebound {summ['max_rebound_height_m'] * 1e6:.1f} um), "
          f"seating velocity {summ['seating_velocity_m_s']:.3f} m/s")
    print(f"  peak drive torque {summ['peak_drive_torque_n_m']:.1f} N*m")
    if summ.get("coil_bind"):
        print("  COIL BIND: the valve reached the spring's solid length (the stop engaged)")
    print("  design checks:")
    for key, c in checks.items():
        if c["verdict"] == "n/a":
            print(f"    {key:28s} n/a   ({c['reason']})")
        else:
            op = "<=" if c["limit_kind"] == "max" else ">="
            print(f"    {key:28s} {c['verdict']:4s}  {c['value']:.4g} (limit {op} {c['limit']:.4g})")
    if args.csv:
        print(f"  samples: {args.csv} ({len(res.samples)} rows)")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0
