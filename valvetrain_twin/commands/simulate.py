"""``valvetrain-twin simulate``: one engine speed, settled cycle, summary / CSV / plot.

    valvetrain-twin simulate --config FILE --rpm RPM [--model 1dof|2dof|ohc] [--json] [--csv FILE] [--plot FILE]
    valvetrain-twin simulate --camshaft [--config CAMSHAFT_FILE] --rpm RPM [--model M] [--json]   (docs/camshaft.md)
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
    p.set_defaults(model=None)       # None: 1dof, or with --camshaft each lobe's model from the config
    p.add_argument("--camshaft", action="store_true",
                   help="run the whole camshaft of a camshaft config (default config/camshaft/dmu_qsk19.yaml): every "
                        "lobe on the torsional chain of the shaft, coupled both ways (docs/camshaft.md)")
    p.add_argument("--coupling-samples", type=int, default=1, metavar="N",
                   help="with --camshaft: output samples per shaft/lobe coupling interval (default 1)")
    p.add_argument("--rigid-shaft", action="store_true",
                   help="with --camshaft: a rigid shaft (no twist), the single-valve twin's assumption")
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

    if args.camshaft:
        return run_camshaft(args)
    for opt, val in (("--coupling-samples", args.coupling_samples != 1), ("--rigid-shaft", args.rigid_shaft)):
        if val:
            raise InputError(f"{opt} needs --camshaft")
    args.model = args.model or "1dof"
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
    if args.json:
        dump_json({"config": str(path), "valve": vt.name, "spacing_deg": args.spacing_deg, "summary": summ,
                   "derived": d})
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
        print("  WARNING: the valve lift exceeds the spring's solid length (coil bind is not modelled)")
    if args.csv:
        print(f"  samples: {args.csv} ({len(res.samples)} rows)")
    if args.plot:
        print(f"  plot: {args.plot}")
    return 0


def run_camshaft(args) -> int:
    """``simulate --camshaft``: the whole camshaft of the config at one speed, per-lobe report."""
    from ..camshaft import build_camshaft, load_camshaft_config, simulate_camshaft
    from ..camshaft.report import camshaft_summary
    from ..config import check_engine_rpm

    rpm = positive("--rpm", args.rpm)
    positive("--spacing-deg", args.spacing_deg)
    if args.cycles < 1 or args.cycles > 100:
        raise InputError(f"--cycles {args.cycles}: must be 1..100 with --camshaft")
    if not 1 <= args.coupling_samples <= 64:
        raise InputError(f"--coupling-samples {args.coupling_samples}: must be 1..64")
    for opt, val in (("--valve", args.valve), ("--csv", args.csv), ("--plot", args.plot)):
        if val:
            raise InputError(f"{opt} is not available with --camshaft", "the lobes are named in the camshaft config")
    doc, path = load_camshaft_config(args.config, args.overrides)
    eng = doc.get("engine") if isinstance(doc.get("engine"), dict) else {}
    check_engine_rpm(rpm, "--rpm", eng.get("overspeed_rpm"))
    cam = build_camshaft(doc, spacing_deg=args.spacing_deg, coupling_samples=args.coupling_samples,
                         rigid=args.rigid_shaft, model=args.model)
    res = simulate_camshaft(cam, rpm, cycles=args.cycles)
    summ = camshaft_summary(res, args.coupling_samples, args.spacing_deg)
    if args.json:
        dump_json({"config": str(path), **summ})
        return 0
    sh, rn = summ["shaft"], summ["run"]
    eig = ", ".join(f"{f:.0f}" for f in sh["eigenfrequencies_hz"][:3])
    print(f"camshaft of {path}: {rn['lobes']} lobes, {rpm:g} rpm engine ({rpm / 2:g} rpm cam), "
          f"{'rigid shaft' if sh['rigid'] else 'torsion modes ' + eig + ' Hz'}")
    print(f"  settled: {'yes' if rn['settled'] else 'NO'} after {rn['cycles_run']} cycles; drive torque "
          f"{sh['min_drive_torque_n_m']:.1f} .. {sh['peak_drive_torque_n_m']:.1f} N*m (mean {sh['mean_drive_torque_n_m']:.2f}); "
          f"largest twist {sh['max_abs_twist_deg']:.4f} deg at {sh['max_abs_twist_lobe']}")
    print(f"  {'lobe':<12} {'cyl':>3} {'phase':>6} {'model':>5} {'lift mm':>8} {'float':>5} {'minFc N':>8} "
          f"{'Tpk N*m':>8} {'twist deg (min..max)':>22}")
    for r in summ["lobes"]:
        print(f"  {r['lobe']:<12} {r['cylinder']:>3} {r['phase_cam_deg']:>6.1f} {r['model']:>5} {r['peak_lift_mm']:>8.3f} "
              f"{'YES' if r['float'] else 'no':>5} {r['min_contact_force_n']:>8.1f} {r['peak_lobe_torque_n_m']:>8.1f} "
              f"{r['min_twist_deg']:>10.4f} .. {r['max_twist_deg']:.4f}")
    return 0
