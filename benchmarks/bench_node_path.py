"""twin_node's callback path without DDS reception (issue 17): where a crank message's CPU goes.

Builds sim_node and monitor_node in this process as twin_node does (the monitor fed in process,
blocks every 2nd message) and calls sim_node's ``crank_readings`` callback directly with synthetic
batches (2100 rpm constant, 1 kHz readings): the physics, the guard, the batching, the monitor,
block packing and publishing (to no subscriber). Prints the CPU per message and per engine second;
``bench_e2e.py --composed`` measures the same nodes over DDS, so the difference between the two is
the cost of receiving the messages (rclpy take, executor, wake-ups) and of the subscribers.

    .venv/bin/python benchmarks/bench_node_path.py [--readings-per-message 5 10] [--spacing 0.1]
                                                   [--model ohc] [--profile]
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import time


def run(n_per_msg: int, spacing: float, model: str, profile: bool, engine_s: float = 10.0,
        ripple: bool = False, gap_s: float = 0.0) -> dict:
    import numpy as np
    from rclpy.parameter import Parameter
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from valvetrain_twin.contract import crank_batch_label
    from valvetrain_twin.ros.monitor_node import MonitorNode
    from valvetrain_twin.ros.sim_node import SimNode

    mon = MonitorNode(samples_in_process=True)
    sim = SimNode(publish_every_default=2, parameter_overrides=[
        Parameter("spacing_deg", value=spacing), Parameter("model", value=model)])
    sim.add_block_sink(mon.feed_block)
    w = 2100.0 * 2.0 * math.pi / 60.0
    t0 = time.time()
    lay = [MultiArrayDimension(label="reading", size=n_per_msg, stride=3 * n_per_msg),
           MultiArrayDimension(label=crank_batch_label(), size=3, stride=3)]

    sig = None
    if ripple:      # the mock crank's default firing-order fluctuation (crank_params: orders 3, 6)
        from valvetrain_twin import crank_profile as cp

        sig = cp.CrankSignal(cp.constant(2100.0), [3.0, 6.0], [0.15, 0.05])

    def batch(k: int):
        m = Float64MultiArray()
        m.layout.dim = lay
        ts = (k * n_per_msg + np.arange(n_per_msg)) * 1e-3
        if sig is None:
            m.data = np.column_stack([t0 + ts, w * ts, np.full(n_per_msg, w)]).ravel().tolist()
        else:
            rs = [sig.sample(float(x)) for x in ts]
            m.data = np.array([[t0 + r.time, r.angle, r.speed] for r in rs]).ravel().tolist()
        return m

    n_msgs = int(engine_s * 1000 / n_per_msg)
    warm = max(1, n_msgs // 5)
    msgs = [batch(k) for k in range(n_msgs + warm)]
    for m in msgs[:warm]:
        sim._on_crank_batch(m)
    pr = None
    if profile:
        import cProfile

        pr = cProfile.Profile()
        pr.enable()
    if gap_s > 0.0:     # as live: the executor thread sleeps between messages; the callback's own CPU
        timed = msgs[warm:warm + min(n_msgs, int(4.0 / gap_s))]
        cpu = 0
        for m in timed:
            time.sleep(gap_s)
            t = time.thread_time_ns()
            sim._on_crank_batch(m)
            cpu += time.thread_time_ns() - t
        us = cpu / len(timed) / 1e3
        out = {"us_per_message": us, "pct_core": us * 1e-6 * n_msgs / engine_s * 100.0, "blocks": sim.blocks_published}
        for node in (sim, mon):
            node.on_shutdown()
            node.destroy_node()
        return out
    c0 = time.process_time()
    for m in msgs[warm:]:
        sim._on_crank_batch(m)
    c1 = time.process_time()
    if pr is not None:
        import pstats

        pr.disable()
        pstats.Stats(pr).sort_stats(os.environ.get("VT_PROFILE_SORT", "cumulative")).print_stats(25)
    out = {"us_per_message": (c1 - c0) / n_msgs * 1e6, "pct_core": (c1 - c0) / engine_s * 100.0,
           "blocks": sim.blocks_published}
    for node in (sim, mon):
        node.on_shutdown()         # stops the parameter service's thread (without: std::terminate at exit)
        node.destroy_node()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--readings-per-message", type=int, nargs="+", default=[5, 10])
    ap.add_argument("--spacing", type=float, default=0.1, help="sample spacing [cam deg]")
    ap.add_argument("--model", default="ohc")
    ap.add_argument("--profile", action="store_true", help="also print a cProfile of the timed part")
    ap.add_argument("--ripple", action="store_true", help="readings with the mock crank's default firing-order "
                    "fluctuation (orders 3 and 6, 0.15 / 0.05 deg) instead of a constant speed")
    ap.add_argument("--gap-ms", type=float, default=0.0,
                    help="also time each message after this long asleep, as live (the crank's message period: "
                         "20 ms at 20 readings a message), beside back to back")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import rclpy

    from valvetrain_twin.ros.common import use_twin_dds_profile

    use_twin_dds_profile()
    rclpy.init()
    try:
        print(f"twin_node's callback path in process, 2100 rpm{' with the firing-order ripple' if args.ripple else ''}, "
              f"{args.spacing:g} cam deg, {args.model}, 10 engine s a case (CPU of this process, no DDS reception)")
        for n in args.readings_per_message:
            r = run(n, args.spacing, args.model, args.profile, ripple=args.ripple)
            print(f"  {n:3d} readings a message: {r['us_per_message']:6.0f} µs CPU a message = "
                  f"{r['pct_core']:4.1f} % of one core per engine second ({r['blocks']} blocks)")
            if args.gap_ms > 0.0:
                g = run(n, args.spacing, args.model, False, ripple=args.ripple, gap_s=args.gap_ms * 1e-3)
                print(f"      after {args.gap_ms:g} ms asleep each: {g['us_per_message']:6.0f} µs a message "
                      f"({g['us_per_message'] / r['us_per_message']:.2f}x back to back; the callback's thread CPU)")
    finally:
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
