"""Benchmark of the coupled camshaft (issue 16 §1/§3 groundwork): wall time per cam revolution of the
shipped layout (config/camshaft/dmu_qsk19.yaml) at constant speed, against the number of lobes, the
model, the coupling interval, and the single-valve Stepper in the same run.

    .venv/bin/python benchmarks/bench_camshaft.py [--rpm 2100] [--spacing-deg 0.25] [--repeats 7]
    .venv/bin/python benchmarks/bench_camshaft.py --convergence [--model 1dof|2dof|ohc]   # docs/camshaft.md table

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
    ap.add_argument("--convergence", action="store_true",
                    help="instead: the coupling error against the monolithic solve_ivp (2 lobes, shaft G/10)")
    ap.add_argument("--model", default="1dof")
    a = ap.parse_args()
    if a.convergence:
        convergence(a.model)
        return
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


def convergence(model: str) -> None:
    """The error table of docs/camshaft.md: 2 lobes (DMU exhaust at 0°, intake at 60° phase) on a shaft of
    G/10 (twist ~0.09°), 2100 rpm, 200 cam deg from rest; errors at the 1° points against
    camshaft.reference.coupled_reference (DOP853, rtol 1e-10)."""
    import numpy as np

    from valvetrain_twin.camshaft import Camshaft, Lobe, build_chain
    from valvetrain_twin.camshaft.reference import coupled_reference
    from valvetrain_twin.config import load_config
    from valvetrain_twin.contract import CHANNEL_INDEX as C
    from valvetrain_twin.dynamics import load_valvetrain

    cfg, _ = load_config(None)
    ex, inn = load_valvetrain(cfg, "exhaust"), load_valvetrain(cfg, "intake")
    lobes = [Lobe("ex", ex, model, 0.0, position=0.3, inertia=4e-4),
             Lobe("in", inn, model, math.radians(60), position=0.4, inertia=4e-4)]
    ch = build_chain(np.array([0.3, 0.4]), 0.0, np.full(2, 4e-4), 8e9, 7850.0, 0.06, damping_ratio=0.05)
    w = 2100 * math.pi / 60
    end = math.radians(200.0)
    cases = [(1.0, 1), (0.5, 1), (0.25, 1), (0.125, 1), (0.0625, 1), (0.25, 2), (0.25, 4), (0.25, 8)]
    runs = {}
    for sp, cs in cases:
        cam = Camshaft(lobes, ch, sp, max_step_deg=min(sp, 0.25), coupling_samples=cs)
        cam.reset(0.0, w)
        if sp == 1.0:
            z0, y0 = [st.state for st in cam.steppers], cam._y.copy()
        b = cam.advance(end, w)
        step = int(round(1.0 / sp))
        runs[(sp, cs)] = (b.lobes[:, step - 1::step, C["valve_lift"]], b.twist[:, step - 1::step])
    theta = math.radians(1.0) * np.arange(1, runs[(1.0, 1)][0].shape[1] + 1)
    t = time.perf_counter()
    lift, twist, sol = coupled_reference(cam, w, z0, y0, 0.0, theta)
    print(f"reference: {time.perf_counter() - t:.1f} s, {sol.nfev} evaluations; max twist {np.abs(twist).max():.3e} rad")
    ow = Camshaft(lobes, ch, 1.0, max_step_deg=0.25, feedback=False)
    ow.reset(0.0, w)
    print(f"feedback effect on the lift (one-way cascade - reference): "
          f"{np.abs(ow.advance(end, w).lobes[:, :, C['valve_lift']] - lift).max() * 1e6:.1f} um")
    for (sp, cs), (lf, tw) in runs.items():
        print(f"{model} spacing {sp:6.4f} deg, coupling every {cs} samples: lift error {np.abs(lf - lift).max() * 1e9:7.1f} nm, "
              f"twist error {np.abs(tw - twist).max():.2e} rad")


def _chain_of(full, n):
    from valvetrain_twin.camshaft.chain import TorsionChain

    ch = full.chain
    keep = [i for i, (a, b) in enumerate(ch.ends) if max(a, b) < n]
    return TorsionChain(ch.J[:n], ch.k[keep], ch.c[keep], [ch.ends[i] for i in keep])


if __name__ == "__main__":
    main()
