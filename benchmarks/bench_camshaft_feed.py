"""The whole camshaft's live dynamics in this process: the CPU sim_node's LiveSim + CamshaftStepper need.

    .venv/bin/python benchmarks/bench_camshaft_feed.py [--camshaft FILE] [--spacing 1.0] [--rpm 2100]
                                                      [--sweep-to 0] [--seconds 4] [--ripple 0.013]
                                                      [--speed-quantum 1e-3]

LiveSim is fed 1 kHz crank readings (no DDS): at ``--rpm`` with a 3rd-order (crank) firing ripple of
±``--ripple`` (the crank publisher's default is of this size), or, with ``--sweep-to``, a linear speed
ramp from ``--rpm`` to that speed over ``--seconds`` (every reading a new speed: new propagator bins).
Prints the process CPU time per second of crank (% of one core): above 100 % sim_node cannot keep up
even with a core to itself. A warm-up second (first speed bins) is not counted in the constant case.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper  # noqa: E402
from valvetrain_twin.live_sim import LiveSim  # noqa: E402
from valvetrain_twin.units import RPM  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--camshaft", default=str(REPO / "config" / "camshaft" / "dmu_qsk19.yaml"))
    ap.add_argument("--spacing", type=float, default=1.0, help="sample spacing [cam deg]")
    ap.add_argument("--rpm", type=float, default=2100.0, help="engine speed (sweep: start) [rpm]")
    ap.add_argument("--sweep-to", type=float, default=0.0, help="sweep to this engine speed [rpm] (0: constant)")
    ap.add_argument("--seconds", type=float, default=4.0, help="measured crank time [s]")
    ap.add_argument("--ripple", type=float, default=0.013, help="relative speed ripple, 3rd crank order")
    ap.add_argument("--speed-quantum", type=float, default=1e-3, help="sim_node's speed_quantum")
    a = ap.parse_args()
    st = CamshaftStepper(CamshaftConfig(a.camshaft, [], a.spacing, 0).camshaft, speed_quantum=a.speed_quantum)
    st.warm_up()
    live = LiveSim(st)
    phi, n = 0.0, 0

    def feed(seconds: float, w0: float, w1: float) -> None:
        nonlocal phi, n
        m = int(seconds * 1000)
        for i in range(m):
            w = (w0 + (w1 - w0) * i / m) * (1.0 + a.ripple * math.sin(3.0 * phi))
            phi += w * 1e-3
            n += 1
            live.feed(1000.0 + n * 1e-3, phi, w)

    w0 = a.rpm * RPM
    w1 = (a.sweep_to or a.rpm) * RPM
    if not a.sweep_to:
        feed(1.0, w0, w0)
    c0 = time.process_time()
    feed(a.seconds, w0, w1)
    cpu = time.process_time() - c0
    what = f"sweep {a.rpm:.0f} -> {a.sweep_to:.0f} rpm" if a.sweep_to else f"{a.rpm:.0f} rpm ±{a.ripple * 100:g} %"
    print(f"{st.n_lobes} lobes at {a.spacing:g} cam deg, {what} over {a.seconds:g} s, speed_quantum "
          f"{a.speed_quantum:g}: {100 * cpu / a.seconds:.0f} % of one core")
    return 0


if __name__ == "__main__":
    sys.exit(main())
