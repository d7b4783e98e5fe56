"""Benchmark of recording, bag analysis and Rerun logging (issue 5, §5). Prints measured ratios.

* recorder throughput: BagWriter.write of CDR-serialised sample blocks (MCAP, none / zstd) against
  the twin's sample rate at 2100 rpm and 0.25 cam degree spacing (target >= 10x headroom);
* analysis speed: load_bag + analyze_bag of a synthetic 10-minute bag (``--minutes``), samples/s;
* Rerun cost per sample: TwinRerun.log_block (send_columns) vs one rr.log per sample.

Run: .venv/bin/python benchmarks/bench_record.py [--minutes 10]
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # benchmarks._synthetic_bags (test fixture, not shipped)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the analysed bag [min]")
    ap.add_argument("--rpm", type=float, default=2100.0)
    ap.add_argument("--spacing-deg", type=float, default=0.25)
    a = ap.parse_args()
    from benchmarks._synthetic_bags import block_msg, sample_blocks, twin_messages
    from valvetrain_twin.analysis.bag_analysis import analyze_bag
    from valvetrain_twin.record.bag import BagWriter, typestore
    from valvetrain_twin.record.rerun_log import TwinRerun
    from valvetrain_twin.units import engine_rpm_to_cam_rad_s

    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    try:
        w = engine_rpm_to_cam_rad_s(a.rpm)
        rate = w / np.radians(a.spacing_deg)          # samples/s the twin produces
        block = 144
        blocks_s = rate / block
        print(f"twin at {a.rpm:.0f} rpm, {a.spacing_deg} cam deg: {rate:,.0f} samples/s "
              f"= {blocks_s:,.0f} blocks/s of {block} samples (+ crank/joint-state messages)")
        ts = typestore()
        blocks = list(sample_blocks(a.rpm, duration=2.0, spacing_deg=a.spacing_deg, block_samples=block))
        raw = [ts.serialize_cdr(block_msg(b), "std_msgs/msg/Float64MultiArray") for b in blocks]
        for comp in ("none", "zstd"):
            bw = BagWriter(tmp / f"w_{comp}", compression=comp).open()
            bw.add_contract_topics()
            t0 = time.perf_counter()
            reps = 5
            for r in range(reps):
                for i, d in enumerate(raw):
                    bw.write("valvetrain/samples", (r * len(raw) + i) * 1000, d)
            bw.close()
            dt = time.perf_counter() - t0
            n_blocks = reps * len(raw)
            sps = n_blocks * block / dt
            print(f"recorder write ({comp:>4}): {n_blocks / dt:,.0f} blocks/s = {sps:,.0f} samples/s "
                  f"-> headroom {sps / rate:.1f}x the twin's sample rate")
        # with serialisation from rosbags objects (what write_msg costs)
        bw = BagWriter(tmp / "w_msg").open()
        t0 = time.perf_counter()
        for i, b in enumerate(blocks):
            bw.write_msg("valvetrain/samples", i * 1000, block_msg(b))
        bw.close()
        dt = time.perf_counter() - t0
        print(f"recorder write_msg (build + serialise + write): {len(blocks) * block / dt / rate:.1f}x headroom")

        # analysis of a long bag
        dur = 60.0 * a.minutes
        t0 = time.perf_counter()
        msgs = twin_messages(rpm_start=700, rpm_end=2400, duration=dur, spacing_deg=a.spacing_deg,
                             block_samples=block, float_rpm=1800.0, crank_rate_hz=50.0)
        bw = BagWriter(tmp / "long", compression="zstd").open()
        bw.add_contract_topics()
        for topic, t, m in msgs:
            bw.write_msg(topic, t, m)
        bw.close()
        n_samples = sum(m.data.size // 14 for tp, _, m in msgs if tp == "valvetrain/samples")
        del msgs
        print(f"built a {a.minutes:g}-minute bag: {n_samples:,} samples in {time.perf_counter() - t0:.1f} s "
              f"({sum(p.stat().st_size for p in (tmp / 'long').iterdir()) / 1e6:.0f} MB zstd)")
        t0 = time.perf_counter()
        an = analyze_bag(tmp / "long")
        dt = time.perf_counter() - t0
        print(f"analyze (read + fold + monitor + peaks + harmonics): {dt:.1f} s = {n_samples / dt:,.0f} samples/s "
              f"= {dur / dt:.0f}x real time; {sum(an.summary['event_counts'].values())} events")

        # Rerun
        sb = np.vstack(blocks)
        t0 = time.perf_counter()
        with TwinRerun(tmp / "cols.rrd") as tr:
            for b in blocks:
                tr.log_block(b)
        dt_cols = (time.perf_counter() - t0) / sb.shape[0]
        import rerun as rr

        rec = rr.RecordingStream("bench_per_sample")
        rec.save(str(tmp / "each.rrd"))
        n_each = 5000
        t0 = time.perf_counter()
        for row in sb[:n_each]:
            rec.set_time("cam_angle", sequence=int(np.degrees(row[1]) * 1e3))
            rec.log("signals/lift/valve_lift", rr.Scalars(row[3] * 1e3))
        rec.flush()
        dt_each = (time.perf_counter() - t0) / n_each
        print(f"Rerun send_columns (12 series + 3D frames per block): {dt_cols * 1e6:.2f} us/sample "
              f"({1 / dt_cols:,.0f} samples/s, {1 / dt_cols / rate:.1f}x the twin's rate); "
              f"one rr.log per sample, 1 series: {dt_each * 1e6:.1f} us/sample ({1 / dt_each:,.0f} /s); "
              f"ratio per series value {dt_each / (dt_cols / 12):.0f}x")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
