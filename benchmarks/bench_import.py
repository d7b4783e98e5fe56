"""Benchmark of ``valvetrain-twin import`` (issue 15 §4): samples/s for an MDF4 and a TDMS file,
beside the raw library read time (asammdf / npTDMS opening the file and reading the same channels)
in the same run.

The files: ``--minutes`` of a DAQ at ``--fs`` Hz (default: 0.1 cam deg per sample at 2100 rpm =
63 kHz) with a wrapped crank-angle channel (float32), lift, acceleration and spring force (float64)
and an engine-speed channel at 100 Hz; the lift is the kinematic cycloidal law of
``benchmarks/_synthetic_bags.lift_law`` (content does not matter for speed). Imported onto a 0.1 cam deg grid
(mapping config/bench/mdf4_angle_channel.yaml / an angle-channel TDMS mapping), MCAP bag.

Run: nice -n 15 .venv/bin/python benchmarks/bench_import.py [--minutes 1] [--rpm 2100] [--spacing-deg 0.1]
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # benchmarks._synthetic_bags (test fixture, not shipped)


def make_channels(minutes, fs, rpm):
    from benchmarks._synthetic_bags import lift_law

    n = int(minutes * 60 * fs)
    t = np.arange(n) / fs
    w = rpm * math.pi / 60.0
    th = w * t
    x, _xp, xpp = lift_law(th)
    rng = np.random.default_rng(1)
    ch = {"CrankAngle": np.mod(np.degrees(2 * th), 720.0).astype(np.float32),
          "Lift": x * 1e3 + rng.normal(0, 0.002, n), "Acc": w * w * xpp / 9.80665 + rng.normal(0, 5, n),
          "F_Spring": (0.25 + 60.0 * x) + rng.normal(0, 0.002, n)}
    ts = np.arange(0, t[-1], 0.01)
    return t, ch, ts, {"n_Mot": np.full(ts.size, rpm)}


UNITS = {"CrankAngle": "°", "Lift": "mm", "Acc": "g", "F_Spring": "kN", "n_Mot": "1/min"}


def write_files(d, t, ch, ts, slow):
    from asammdf import MDF, Signal
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    mdf = MDF(version="4.10")
    mdf.header.start_time = datetime.datetime(2026, 1, 1, tzinfo=datetime.timezone.utc)
    mdf.append([Signal(v, t, name=k, unit=UNITS[k]) for k, v in ch.items()])
    mdf.append([Signal(v, ts, name=k, unit=UNITS[k]) for k, v in slow.items()])
    mdf.save(str(d / "run.mf4"), overwrite=True)
    mdf.close()
    dt = float(t[1] - t[0])
    seg = 1_000_000
    with TdmsWriter(str(d / "run.tdms")) as w:
        for a in range(0, t.size, seg):
            w.write_segment([RootObject({}), GroupObject("Fast")] + [
                ChannelObject("Fast", k, np.ascontiguousarray(v[a:a + seg]),
                              properties={"unit_string": UNITS[k], "wf_increment": dt, "wf_start_offset": 0.0})
                for k, v in ch.items()])
        w.write_segment([GroupObject("Slow")] + [
            ChannelObject("Slow", k, v, properties={"unit_string": UNITS[k], "wf_increment": 0.01, "wf_start_offset": 0.0})
            for k, v in slow.items()])


def raw_mdf(path, names):
    from asammdf import MDF

    t0 = time.perf_counter()
    m = MDF(str(path))
    n = 0
    for k in names:
        s = m.get(k)
        n += s.samples.size
        _ = s.timestamps
    m.close()
    return time.perf_counter() - t0, n


def raw_tdms(path, names):
    from nptdms import TdmsFile

    t0 = time.perf_counter()
    f = TdmsFile.read(str(path))
    n = 0
    for k in names:
        g, c = k.split("/")
        v = f[g][c][:]
        _ = f[g][c].time_track()
        n += v.size
    return time.perf_counter() - t0, n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=1.0)
    ap.add_argument("--rpm", type=float, default=2100.0, help="engine speed [rpm]")
    ap.add_argument("--spacing-deg", type=float, default=0.1, help="grid and DAQ resolution [cam deg]")
    ap.add_argument("--fs", type=float, default=None, help="DAQ rate [Hz] (default: one sample per grid step)")
    a = ap.parse_args()
    from valvetrain_twin.bench.importer import import_bench
    from valvetrain_twin.bench.mapping import mapping_from_dict

    fs = a.fs or (a.rpm * 3.0 / a.spacing_deg)        # cam deg/s = rpm * 360 / 60 / 2 = 3 rpm
    d = Path(tempfile.mkdtemp(prefix="bench_import_"))
    try:
        t, ch, ts, slow = make_channels(a.minutes, fs, a.rpm)
        n_in = t.size
        t0 = time.perf_counter()
        write_files(d, t, ch, ts, slow)
        print(f"files: {a.minutes:g} min at {fs:,.0f} Hz = {n_in:,} samples x {len(ch)} channels + n_Mot at 100 Hz; "
              f"MDF4 {os.path.getsize(d / 'run.mf4') / 2**20:.0f} MiB, TDMS {os.path.getsize(d / 'run.tdms') / 2**20:.0f} "
              f"MiB (written in {time.perf_counter() - t0:.1f} s)")
        del t, ch
        base = {"valve": "exhaust", "spacing_cam_deg": a.spacing_deg, "block_cam_deg": 30.0,
                "angle": {"channel": "CrankAngle", "unit": "deg", "shaft": "crank", "wrap_deg": 720}}
        maps = {
            "mdf4": {**base, "format": "mdf4", "channels": {"valve_lift": {"channel": "Lift", "unit": "mm"},
                     "valve_acceleration": {"channel": "Acc", "unit": "g"},
                     "spring_force_seat": {"channel": "F_Spring", "unit": "kN"},
                     "crank_speed": {"channel": "n_Mot", "unit": "rpm"}}},
            "tdms": {**base, "format": "tdms", "angle": {**base["angle"], "channel": "Fast/CrankAngle"},
                     "channels": {"valve_lift": {"channel": "Fast/Lift", "unit": "mm"},
                                  "valve_acceleration": {"channel": "Fast/Acc", "unit": "g"},
                                  "spring_force_seat": {"channel": "Fast/F_Spring", "unit": "kN"},
                                  "crank_speed": {"channel": "Slow/n_Mot", "unit": "rpm"}}},
        }
        for fmt, fname, raw, names in (("mdf4", "run.mf4", raw_mdf, ["CrankAngle", "Lift", "Acc", "F_Spring", "n_Mot"]),
                                       ("tdms", "run.tdms", raw_tdms, ["Fast/CrankAngle", "Fast/Lift", "Fast/Acc",
                                                                       "Fast/F_Spring", "Slow/n_Mot"])):
            rt, nv = raw(d / fname, names)
            t0 = time.perf_counter()
            r = import_bench(d / fname, mapping_from_dict(maps[fmt]), d / f"{fmt}_bag")
            it = time.perf_counter() - t0
            bag_mb = sum(p.stat().st_size for p in (d / f"{fmt}_bag").rglob("*") if p.is_file()) / 2**20
            print(f"{fmt}: raw library read of the 5 channels {rt:.2f} s ({nv / rt:,.0f} values/s); import {it:.2f} s "
                  f"(read + resample {r.timings_s['read_resample']:.2f} s, bag write {r.timings_s['write']:.2f} s): "
                  f"{n_in / it:,.0f} DAQ samples/s in, {r.samples / it:,.0f} grid samples/s out "
                  f"({r.samples:,} samples, {r.blocks:,} blocks, bag {bag_mb:.0f} MiB); import / raw read = {it / rt:.1f}")
            shutil.rmtree(d / f"{fmt}_bag", ignore_errors=True)
    finally:
        shutil.rmtree(d, ignore_errors=True)


if __name__ == "__main__":
    main()
