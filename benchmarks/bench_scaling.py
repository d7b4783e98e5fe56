"""How the twin's CPU per engine second grows with spacing, speed, model and number of valvetrains
(issue 17), measured in one process without DDS, beside the real-time budget.

    .venv/bin/python benchmarks/bench_scaling.py [--seconds 2] [--valvetrains 1 2 4]

For each model (1dof, 2dof, ohc) x spacing (0.5, 0.25, 0.1 cam deg) x engine speed (1000, 2100,
2300 rpm): a 1 kHz crank stream with the demo's firing-order ripple (orders 3 and 6, 0.15° / 0.05°),
5 readings a message as the demo sends them, fed to ``LiveSim`` (guard + Stepper, what sim_node
runs per reading) and its blocks to a ``StreamMonitor`` (what monitor_node runs per block) for
``--seconds`` of engine time after one second of warm-up. Printed per case: CPU time
(``time.process_time``) per engine second of the dynamics and of the monitor [ms/s = % of one
core], and the samples per second. Then the same crank drives N independent valvetrains (one
LiveSim + StreamMonitor each, the shape of the whole camshaft), and the last lines project the
whole camshaft (12 valvetrains) at rated speed from the measured per-valvetrain cost plus the
per-message DDS cost that ``bench_e2e.py`` prints (not measured here).

CPU time, not wall time: it is what a busy machine's other work does not change much, but the
figures still depend on the machine (timings differ up to 4x between machines of this kind).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from valvetrain_twin import crank_profile as cp  # noqa: E402
from valvetrain_twin.config import load_config  # noqa: E402
from valvetrain_twin.contract import CHANNELS  # noqa: E402
from valvetrain_twin.dynamics import Stepper, load_valvetrain, warmup  # noqa: E402
from valvetrain_twin.live_sim import LiveSim  # noqa: E402
from valvetrain_twin.monitor import MonitorConfig, StreamMonitor  # noqa: E402
from valvetrain_twin.dynamics.derived import derived_quantities  # noqa: E402

RATE_HZ = 1000.0
BATCH = 5


def run_case(vt, model: str, spacing: float, rpm: float, seconds: float, n_trains: int = 1) -> dict:
    """CPU per engine second [s/s] of the dynamics and the monitor for ``n_trains`` valvetrains."""
    sig = cp.CrankSignal(cp.constant(rpm), [3.0, 6.0], [0.15, 0.05], cp.Imperfections(), seed=0)
    der = derived_quantities(vt)
    trains = [(LiveSim(Stepper(vt, model, spacing)),
               StreamMonitor(MonitorConfig(), derived=der, clock=None, keep_events=False)) for _ in range(n_trains)]
    dt = 1.0 / RATE_HZ
    n_warm, n_run = int(1.0 * RATE_HZ), int(seconds * RATE_HZ)
    cpu_dyn = cpu_mon = 0.0
    samples = 0
    k = 1
    for phase, n in (("warm", n_warm), ("run", n_run)):
        for _ in range(0, n, BATCH):
            batch = [sig.sample(j * dt) for j in range(k, k + BATCH)]
            k += BATCH
            for live, mon in trains:
                c0 = time.process_time()
                blocks = []
                for x in batch:
                    blocks.extend(live.feed(x.time, x.angle, x.speed).blocks)
                c1 = time.process_time()
                if blocks:   # one block a message, as sim_node sends a batch's samples
                    mon.feed(blocks[0] if len(blocks) == 1 else np.concatenate(blocks), CHANNELS)
                c2 = time.process_time()
                if phase == "run":
                    cpu_dyn += c1 - c0
                    cpu_mon += c2 - c1
                    samples += sum(len(b) for b in blocks)
    return {"dyn": cpu_dyn / seconds, "mon": cpu_mon / seconds, "samples_per_s": samples / seconds / n_trains}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="engine seconds per case after 1 s warm-up")
    ap.add_argument("--valvetrains", type=int, nargs="+", default=[1, 2, 4], help="N for the multi-train rows")
    ap.add_argument("--models", nargs="+", default=["1dof", "2dof", "ohc"])
    ap.add_argument("--spacings", type=float, nargs="+", default=[0.5, 0.25, 0.1])
    ap.add_argument("--rpms", type=float, nargs="+", default=[1000.0, 2100.0, 2300.0])
    a = ap.parse_args(argv)
    data, _ = load_config(None)
    vt = load_valvetrain(data, valve="exhaust")
    t0 = time.monotonic()
    warmup.warm_up(models=tuple(a.models), valvetrain=vt)
    print(f"kernels ready in {time.monotonic() - t0:.1f} s; crank {RATE_HZ:g} Hz, {BATCH} readings a message; "
          f"{a.seconds:g} engine s per case; CPU [% of one core] = ms of CPU per engine second / 10")
    print(f"{'model':6} {'spacing°':>8} {'rpm':>6} {'samples/s':>10} {'dynamics %':>11} {'monitor %':>10} "
          f"{'ns/sample':>10}")
    res = {}
    for model in a.models:
        for sp in a.spacings:
            for rpm in a.rpms:
                r = run_case(vt, model, sp, rpm, a.seconds)
                res[(model, sp, rpm)] = r
                tot = r["dyn"] + r["mon"]
                print(f"{model:6} {sp:8.3g} {rpm:6.0f} {r['samples_per_s']:10.0f} {100 * r['dyn']:11.1f} "
                      f"{100 * r['mon']:10.1f} {1e9 * tot / r['samples_per_s']:10.0f}")
    print("\nN valvetrains on one crank (ohc, 0.1°, 2100 rpm): CPU grows with N")
    per = None
    for n in a.valvetrains:
        r = run_case(vt, "ohc", 0.1, 2100.0, a.seconds, n_trains=n)
        tot = r["dyn"] + r["mon"]
        per = tot / n
        print(f"  N = {n}: dynamics {100 * r['dyn']:.1f} %, monitor {100 * r['mon']:.1f} %, together "
              f"{100 * tot:.1f} % ({100 * per:.1f} % a valvetrain)")
    if per is not None:
        print(f"whole camshaft, 12 valvetrains at 2100 rpm, 0.1°, ohc: {100 * 12 * per:.0f} % of one core for "
              f"the dynamics and the monitors alone (x {12 * per:.2f} cores), plus the DDS messages "
              f"(bench_e2e.py's raw cost per message x 12 block streams, or one stream of 12 x wider blocks)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
