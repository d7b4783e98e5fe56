"""Benchmark of the coupled camshaft (issue 16 §1/§3 groundwork): wall time per cam revolution of the
shipped layout (config/camshaft/dmu_qsk19.yaml) at constant speed, against the number of lobes, the
model, the coupling interval, and the single-valve Stepper in the same run.

    .venv/bin/python benchmarks/bench_camshaft.py [--rpm 2100] [--spacing-deg 0.25] [--repeats 7]

Printed per case: median [min-max] seconds per cam revolution, µs per lobe and output sample, and the
real-time factor (engine time covered / wall time; > 1 = faster than the engine). Steady state: the
kernels are compiled and the shaft settled before the timing. Every case runs the fused numba kernel
(Camshaft(fast=True)); ``--python`` adds the Python loop of the same steps.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time


def _time_revs(cam, w, repeats):
    cam.reset(0.0, w)
    cam.advance(2 * math.pi, w)
    ts = []
    for k in range(repeats):
        t = time.perf_counter()
        cam.advance(2 * math.pi * (k + 2), w)
        ts.append(time.perf_counter() - t)
    return ts


def main() -> None:
    from valvetrain_twin.camshaft import Camshaft, build_camshaft, load_camshaft_config
    from valvetrain_twin.dynamics import Stepper

    ap = argparse.ArgumentParser()
    ap.add_argument("--rpm", type=float, default=2100.0)
    ap.add_argument("--spacing-deg", type=float, default=0.25)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--python", action="store_true", help="also time the Python loop")
    a = ap.parse_args()
    w = a.rpm * math.pi / 60.0
    revs_per_s = w / (2 * math.pi)
    nsamp = int(round(360.0 / a.spacing_deg))
    doc, _ = load_camshaft_config(None)

    def line(label, ts, lobes):
        med = statistics.median(ts)
        print(f"{label:<44} {med * 1e3:7.1f} ms/rev [{min(ts) * 1e3:.1f}-{max(ts) * 1e3:.1f}]  "
              f"{med / nsamp / lobes * 1e6:6.2f} us/lobe/sample  real-time x{1.0 / (med * revs_per_s):6.2f}")

    print(f"{a.rpm:g} rpm, {a.spacing_deg:g} deg spacing, {nsamp} samples/rev, {a.repeats} repeats (median [min-max])")
    full = build_camshaft(doc, a.spacing_deg)
    for n in (1, 2, 6, 12):
        sub = Camshaft(full.lobes[:n], _chain_of(full, n), a.spacing_deg)
        line(f"{n:2d} lobes 1dof, coupling every sample", _time_revs(sub, w, a.repeats), n)
    for cs in (2, 4):
        line(f"12 lobes 1dof, coupling every {cs} samples",
             _time_revs(build_camshaft(doc, a.spacing_deg, coupling_samples=cs), w, a.repeats), 12)
    line("12 lobes 1dof, rigid shaft", _time_revs(build_camshaft(doc, a.spacing_deg, rigid=True), w, a.repeats), 12)
    for m in ("2dof", "ohc"):
        line(f"12 lobes {m}", _time_revs(build_camshaft(doc, a.spacing_deg, model=m), w, a.repeats), 12)
    if a.python:
        cam = build_camshaft(doc, a.spacing_deg)
        cam.fast = False
        line("12 lobes 1dof, Python loop", _time_revs(cam, w, max(2, a.repeats // 3)), 12)
    for m in ("1dof", "ohc"):
        st = Stepper(full.lobes[0].vt, m, a.spacing_deg, speed_quantum=0.0)
        st.reset(0.0, w)
        st.advance(2 * math.pi, w)
        ts = []
        for k in range(a.repeats):
            t = time.perf_counter()
            st.advance(2 * math.pi * (k + 2), w)
            ts.append(time.perf_counter() - t)
        line(f"single-valve Stepper {m}, one call per rev", ts, 1)
        # sim_node-like: one call per 1 kHz crank message
        step = w * 1e-3
        th = 2 * math.pi * (a.repeats + 2)
        t = time.perf_counter()
        for i in range(1, 1001):
            st.advance(th + i * step, w)
        dt = time.perf_counter() - t
        print(f"{'  same, one call per 1 kHz message':<44} {dt * 1e3:7.1f} ms per engine second (x{1 / dt:.1f})")


def _chain_of(full, n):
    from valvetrain_twin.camshaft.chain import TorsionChain

    ch = full.chain
    keep = [i for i, (a, b) in enumerate(ch.ends) if max(a, b) < n]
    return TorsionChain(ch.J[:n], ch.k[keep], ch.c[keep], [ch.ends[i] for i in keep])


if __name__ == "__main__":
    main()
