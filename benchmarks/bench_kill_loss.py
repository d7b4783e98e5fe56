"""Benchmark: how much of a bag a SIGKILL of the writing process loses (BagWriter flush period).

test/test_record_bag.py::test_hard_kill_keeps_all_but_the_last_second only asks for what was written
2.5 s before the kill (robust on a loaded machine); this prints the measured loss: the time between
the last recovered message and the kill, against the flush period, for MCAP and sqlite3. The kills
come at random moments (uniform in ``--seconds`` ± 1 s of writing, seeded): a kill right after a
flush loses almost nothing, one just before the next flush a whole period, so the figures are a
distribution (min / median / p90 / max over ``--runs`` kills), not one number.

Run: .venv/bin/python benchmarks/bench_kill_loss.py [--runs 30] [--flush-period 0.5] [--seed 1]
"""

from __future__ import annotations

import argparse
import random
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))  # benchmarks._synthetic_bags (test fixture, not shipped)

CHILD = textwrap.dedent("""
    import sys, time
    sys.path.insert(0, sys.argv[4])  # the repository: benchmarks._synthetic_bags
    from benchmarks._synthetic_bags import twin_messages
    from valvetrain_twin.record.bag import BagWriter
    w = BagWriter(sys.argv[1], storage=sys.argv[2], flush_period=float(sys.argv[3])).open()
    w.add_contract_topics()
    for i, (topic, t, m) in enumerate(twin_messages(rpm_start=1200, duration=600.0)):
        w.write_msg(topic, t, m)
        print(time.monotonic(), i + 1, flush=True)
        time.sleep(0.0005)
""")


def one(tmp: Path, storage: str, flush: float, seconds: float) -> tuple[float, int, int]:
    from valvetrain_twin.record.bag import BagReader

    script = tmp / "child.py"
    script.write_text(CHILD)
    bag = tmp / f"bag_{storage}_{time.monotonic_ns()}"
    p = subprocess.Popen([sys.executable, str(script), str(bag), storage, str(flush), str(REPO)],
                         stdout=subprocess.PIPE, text=True)
    progress = []
    try:
        t0 = None
        while True:
            t, n = p.stdout.readline().split()
            progress.append((float(t), int(n)))
            t0 = t0 or float(t)
            if float(t) - t0 > seconds:
                break
        p.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    n = sum(1 for _ in BagReader(bag).messages())
    t_last = max((t for t, c in progress if c <= n), default=progress[0][0])
    return t_kill - t_last, n, progress[-1][1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=30, help="kills per storage (default 30)")
    ap.add_argument("--flush-period", type=float, default=0.5)
    ap.add_argument("--seconds", type=float, default=2.5, help="mean writing time before the kill [s] (± 1 s)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the kill moments")
    ap.add_argument("--verbose", action="store_true", help="one line per kill")
    a = ap.parse_args()
    import numpy as np

    rng = random.Random(a.seed)
    with tempfile.TemporaryDirectory(prefix="bench_kill_") as d:
        for storage in ("mcap", "sqlite3"):
            lost = []
            for _ in range(a.runs):
                dt, n, written = one(Path(d), storage, a.flush_period, a.seconds + rng.uniform(-1.0, 1.0))
                lost.append(dt)
                if a.verbose:
                    print(f"{storage:8s} recovered {n} of >= {written} messages, lost the last {dt:.3f} s")
            q = np.percentile(lost, [0, 50, 90, 100])
            print(f"{storage:8s} {a.runs} kills at random moments: lost min {q[0]:.3f} s, median {q[1]:.3f} s, "
                  f"p90 {q[2]:.3f} s, max {q[3]:.3f} s (flush period {a.flush_period:g} s; "
                  f"max / period = {q[3] / a.flush_period:.2f})")


if __name__ == "__main__":
    main()
