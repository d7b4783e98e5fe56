"""``valvetrain-twin float-speed``: quasi-static and dynamic separation (valve float) speeds.

    valvetrain-twin float-speed --config FILE [--json]
"""

from __future__ import annotations

import argparse

from ..errors import InputError
from ._dyn_common import Progress, add_model_args, dump_json, load


def register(sub) -> argparse.ArgumentParser:
    from ..cli import add_config_args

    p = sub.add_parser("float-speed", help="quasi-static and dynamic valve-float speeds",
                       description="Quasi-static separation speed (rigid train: preload + spring force "
                                   "against the inertia force of the cam law) and the dynamic one (lowest "
                                   "speed whose settled cycle floats: coarse sweep, then bisection), with "
                                   "the reduced quantities of the paper (m_rv, k_r, Omega, f, surge).")
    add_model_args(p)
    p.add_argument("--rpm-from", type=float, default=None, help="lowest speed searched (default: idle or 500)")
    p.add_argument("--rpm-to", type=float, default=None,
                   help="highest speed searched (default: 1.5 x overspeed, or 4000)")
    p.add_argument("--rpm-step", type=float, default=50.0, help="coarse search step [rpm] (default 50)")
    p.add_argument("--resolution", type=float, default=2.0, help="bisection resolution [rpm] (default 2)")
    p.add_argument("--processes", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    add_config_args(p)
    p.set_defaults(func=run)
    return p


def run(args) -> int:
    from ..config import check_engine_rpm
    from ..dynamics import derived_quantities
    from ..dynamics.batch import dynamic_separation_speed

    vt, path = load(args)
    lo = args.rpm_from if args.rpm_from is not None else vt.engine.get("idle_speed_rpm", 500.0)
    hi = args.rpm_to if args.rpm_to is not None else 1.5 * vt.engine.get("overspeed_rpm", 4000.0 / 1.5)
    check_engine_rpm(lo, "--rpm-from", vt.engine.get("overspeed_rpm"))
    check_engine_rpm(hi, "--rpm-to", vt.engine.get("overspeed_rpm"))
    if not args.resolution > 0:
        raise InputError(f"--resolution {args.resolution}: must be > 0 rpm")
    d = derived_quantities(vt)
    dyn = dynamic_separation_speed(vt, args.model, lo, hi, args.rpm_step, args.resolution, args.spacing_deg,
                                   args.processes, Progress("float-speed"))
    out = {"config": str(path), "valve": vt.name, "model": args.model,
           "qs_separation_speed_rpm": d["qs_separation_speed_rpm"],
           "qs_separation_gas_speed_rpm": d["qs_separation_gas_speed_rpm"],
           "dynamic_separation_speed_rpm": dyn, "searched_rpm": [lo, hi],
           "m_rv_kg": d["m_rv_kg"], "k_r_n_m": d["k_r_n_m"], "k_rv_n_m": d["k_rv_n_m"],
           "omega_n_rad_s": d["omega_n_rad_s"], "f_n_hz": d["f_n_hz"], "surge_hz": d["surge_hz"]}
    for k in ("gas_model", "gas_force_max_n", "gas_force_at_opening_n", "gas_force_open_min_n",
              "gas_force_open_max_n", "cylinder_pressure_at_evo_bar", "cylinder_peak_pressure_bar",
              "cylinder_imep_bar", "cylinder_heat_release_j"):
        if k in d:
            out[k] = d[k]
    for k in ("rated_speed_rpm", "overspeed_rpm"):
        if k in vt.engine:
            out[k] = vt.engine[k]
    if args.json:
        dump_json(out)
        return 0
    print(f"{vt.name} valvetrain (config {path})")
    print(f"  m_rv {d['m_rv_kg']:.3f} kg, k_r {d['k_r_n_m'] / 1e3:.0f} N/mm, k_rv {d['k_rv_n_m'] / 1e3:.1f} N/mm, "
          f"f_n {d['f_n_hz']:.0f} Hz, surge {d['surge_hz']:.0f} Hz")
    print(f"  quasi-static separation speed: {d['qs_separation_speed_rpm']:.0f} rpm (engine)")
    if vt.gas is not None:
        print(f"  quasi-static separation speed with the gas force ({d['gas_model']}): "
              f"{d['qs_separation_gas_speed_rpm']:.0f} rpm (engine)")
    if dyn is None:
        print(f"  dynamic separation speed ({args.model}): none between {lo:g} and {hi:g} rpm")
    else:
        print(f"  dynamic separation speed ({args.model}): {dyn:.0f} rpm (engine, +-{args.resolution:g})")
    if "overspeed_rpm" in vt.engine:
        margin = (dyn if dyn is not None else hi) / vt.engine["overspeed_rpm"]
        print(f"  margin over the overspeed {vt.engine['overspeed_rpm']:g} rpm: x{margin:.2f}"
              f"{' (at least)' if dyn is None else ''}")
    return 0
