"""Read speed of MCAP bags by record/bag.py (issue 12): the record-by-record scan of a recovered bag
(``scan_mcap``), the chunk CRC check that precedes every complete bag's read (``check_mcap_chunks``)
and a whole ``BagReader`` pass, on the synthetic 10-minute bag of bench_record.py (700 → 2400 rpm,
0.25°, MCAP + zstd, 11.2 M samples).

``--baseline REV`` also loads ``valvetrain_twin/record/bag.py`` as it was at git revision REV (e.g. the
hand-written parser before issue 12) and times the same calls on the same files, interleaved (A B A B
...), so that both see the same machine load; the best of ``--repeat`` runs is reported.

Run: .venv/bin/python benchmarks/bench_bag_scan.py [--minutes 10] [--repeat 3] [--baseline main]
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # benchmarks._synthetic_bags (test fixture, not shipped)


def _module_at(rev: str, tmp: Path):
    """record/bag.py of git revision ``rev``, imported as a sibling of the current one."""
    src = subprocess.run(["git", "-C", str(REPO), "show", f"{rev}:valvetrain_twin/record/bag.py"],
                         capture_output=True, text=True, check=True).stdout
    path = tmp / "bag_baseline.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("valvetrain_twin.record._bag_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    return mod


def _time(fn) -> tuple[float, float, object]:
    """(wall s, CPU s of this process, result): the CPU time is the figure to compare on a shared
    machine, where the wall time also counts the other processes' turns."""
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return time.perf_counter() - t0, time.process_time() - c0, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the bag [min]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--baseline", default="", help="git revision whose record/bag.py is timed beside this one")
    a = ap.parse_args()
    from benchmarks._synthetic_bags import twin_messages
    from valvetrain_twin.record import bag as current

    tmp = Path(tempfile.mkdtemp(prefix="bench_bag_scan_"))
    try:
        mods = {"current": current}
        if a.baseline:
            mods[f"baseline {a.baseline}"] = _module_at(a.baseline, tmp)
        t0 = time.perf_counter()
        msgs = twin_messages(rpm_start=700, rpm_end=2400, duration=60.0 * a.minutes, spacing_deg=0.25,
                             block_samples=144, float_rpm=1800.0, crank_rate_hz=50.0)
        with current.BagWriter(tmp / "long", compression="zstd") as bw:
            bw.add_contract_topics()
            for topic, t, m in msgs:
                bw.write_msg(topic, t, m)
        n_msgs = len(msgs)
        del msgs
        f = next((tmp / "long").glob("*.mcap"))
        mb = f.stat().st_size / 1e6
        print(f"built a {a.minutes:g}-minute bag: {n_msgs:,} messages, {mb:.0f} MB zstd, "
              f"in {time.perf_counter() - t0:.1f} s")
        shutil.copytree(tmp / "long", tmp / "killed")
        (tmp / "killed" / "metadata.yaml").unlink()      # read as a killed recorder's bag: by the scan

        def n_read(mod, p):
            with mod.BagReader(p) as r:
                return sum(1 for _ in r.raw_messages())

        cases = {
            "scan_mcap (recovery scan)": lambda mod: len(mod.scan_mcap(f).messages),
            "check_mcap_chunks (CRC check)": lambda mod: len(mod.check_mcap_chunks(f)),
            "BagReader, complete bag": lambda mod: n_read(mod, tmp / "long"),
            "BagReader, no metadata.yaml": lambda mod: n_read(mod, tmp / "killed"),
        }
        best: dict[tuple[str, str], tuple[float, float]] = {}
        result: dict[tuple[str, str], object] = {}
        for _ in range(a.repeat):
            for case, fn in cases.items():
                for name, mod in mods.items():
                    dt, cpu, out = _time(lambda: fn(mod))
                    old = best.get((case, name), (dt, cpu))
                    best[case, name] = (min(dt, old[0]), min(cpu, old[1]))
                    result[case, name] = out
        print(f"best of {a.repeat}: wall s / CPU s (MB/s of the file by CPU time)")
        for case in cases:
            line = [f"{case:30s}"]
            for name in mods:
                dt, cpu = best[case, name]
                line.append(f"{name}: {dt:5.2f} / {cpu:5.2f} s ({mb / cpu:4.0f} MB/s; {result[case, name]})")
            print("  ".join(line))
            outs = {repr(result[case, name]) for name in mods}
            if len(outs) > 1:
                print(f"  !! results differ: {outs}")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
