"""Benchmark of ``valvetrain-twin calibrate`` (issue 15 §4): time and accuracy on synthetic rig data.

The rig data are those of ``test/test_calibrate.py``: an MDF4 written with asammdf's writer from the
1dof model of config/paper_fig2b.yaml with the spring rate +5 % (50 -> 52.5 N/mm) and the train damping
+50 % (400 -> 600 N·s/m), over a 2600 -> 3000 rpm ramp of ``--duration`` s at 50 kHz, with sensor noise
(lift σ 2 µm, acceleration σ 5 g, spring force σ 2 N; angle channel LSB 0.001 crank deg), imported with
config/bench/mdf4_angle_channel.yaml. The fit of the three parameters (the spring mass, which the
data cannot determine, included) starts from the shipped values. Printed: the wall and CPU time of
``calibrate`` (the file making and the import are not in it), the model runs, each estimate against
its truth with its 95 % interval, and the residual RMS before and after.

Run: nice -n 15 .venv/bin/python benchmarks/bench_calibrate.py [--duration 0.4] [--seed 11]
"""

from __future__ import annotations

import argparse
import resource
import shutil
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent
CFG = REPO / "config" / "paper_fig2b.yaml"
V = "valvetrains.paper.reduced."
TRUTH = {f"{V}spring_rate_n_per_mm": 52.5, f"{V}train_damping_n_s_per_m": 600.0, f"{V}spring_mass_kg": None}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=0.4, help="recording length [s] (default 0.4, as the test)")
    ap.add_argument("--seed", type=int, default=11)
    a = ap.parse_args()
    from valvetrain_twin.bench import synthetic as sy
    from valvetrain_twin.bench.calibrate import calibrate
    from valvetrain_twin.bench.importer import import_bench
    from valvetrain_twin.bench.mapping import mapping_from_dict

    d = Path(tempfile.mkdtemp(prefix="bench_calibrate_"))
    try:
        ov = [f"{k}={v}" for k, v in TRUTH.items() if v is not None]
        rec = sy.make_recording(str(CFG), "paper", rpm=lambda t: 2600.0 + 1000.0 * t, duration=a.duration, fs=50e3,
                                seed=a.seed, overrides=ov, angle_lsb_deg=0.001)
        sy.write_mdf4(rec, d / "run.mf4")
        m = yaml.safe_load((REPO / "config" / "bench" / "mdf4_angle_channel.yaml").read_text())
        m["valve"] = "paper"
        imp = import_bench(d / "run.mf4", mapping_from_dict(m), d / "bag")
        print(f"rig data: {a.duration:g} s at 50 kHz, {imp.samples:,} grid samples, "
              f"{imp.speed_rpm[0]:.0f}-{imp.speed_rpm[1]:.0f} rpm")
        c0, t0 = time.process_time(), time.perf_counter()
        cal = calibrate(d / "bag", str(CFG), list(TRUTH))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        print(f"calibrate: {wall:.1f} s wall, {cpu:.1f} s CPU, {cal.evaluations} model runs, "
              f"{cal.n_residuals:,} residuals on {', '.join(cal.channels)}; max RSS {rss:.0f} MB")
        for e in cal.estimates:
            tr = TRUTH[e.path]
            name = e.path.rsplit(".", 1)[-1]
            if e.identifiable:
                inside = e.ci95[0] <= tr <= e.ci95[1]
                print(f"  {name}: {e.value:.6g} (truth {tr:g}, {100 * (e.value / tr - 1):+.3f} %; 95 % CI "
                      f"{e.ci95[0]:.6g} .. {e.ci95[1]:.6g}, truth {'inside' if inside else 'OUTSIDE'})")
            else:
                print(f"  {name}: not identifiable ({e.reason})" + ("" if tr is None else f" -- truth {tr:g}!"))
        for ch in cal.channels:
            b, af = cal.residual_before[ch], cal.residual_after[ch]
            print(f"  residual RMS {ch}: {b['rms']:.4g} -> {af['rms']:.4g} {b['unit']}")
    finally:
        shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
