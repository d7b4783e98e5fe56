"""What a wake-up costs on this machine: the same ~1 ms of Python and numpy work, timed back to back and
after the thread slept (or spun) between calls (issue 17: the twin's nodes sleep between crank messages).

    .venv/bin/python benchmarks/bench_wake.py

Prints the thread's CPU a call for each case and its ratio to back to back. No twin code runs: the
ratio is the machine's (a virtual CPU that halts loses its caches and predictors to whatever the host
runs meanwhile), the same factor bench_node_path --gap-ms shows for twin_node's callback.
"""

from __future__ import annotations

import sys
import time

import numpy as np


def _work(a: np.ndarray, b: np.ndarray, z: np.ndarray) -> float:
    s = 0.0
    for i in range(300):                         # interpreter-bound part
        s += (i * 1.5) % 7
    for i in range(40):                          # small numpy calls, as the monitor's
        s += float(np.maximum.accumulate(a[:, i % a.shape[1]]).sum())
    for _ in range(200):                         # small matrix-vector products, as a propagator's
        z[:] = (b @ z) * 0.01
    return s


def run(mode: str, gap_s: float, n: int = 300) -> float:
    """Mean thread CPU of one call [µs] after ``mode`` (none | sleep | spin) for ``gap_s`` [s]."""
    rng = np.random.default_rng(1)
    a, b, z = rng.random((1260, 14)), rng.random((22, 22)), rng.random(22)
    tot = 0
    for _ in range(n):
        if mode == "sleep":
            time.sleep(gap_s)
        elif mode == "spin":
            end = time.perf_counter() + gap_s
            while time.perf_counter() < end:
                pass
        t0 = time.thread_time_ns()
        _work(a, b, z)
        tot += time.thread_time_ns() - t0
    return tot / n / 1e3


def main() -> int:
    run("none", 0.0, 100)                        # warm-up
    base = run("none", 0.0)
    print("the same work a call, thread CPU [µs] (ratio to back to back):")
    print(f"  back to back          {base:7.0f}")
    for mode, gap in (("sleep", 0.001), ("sleep", 0.005), ("sleep", 0.020), ("spin", 0.020)):
        us = run(mode, gap)
        print(f"  after {gap * 1e3:3.0f} ms {mode:5s}     {us:7.0f}  ({us / base:.2f}x)")
    print(f"  back to back again    {run('none', 0.0):7.0f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
