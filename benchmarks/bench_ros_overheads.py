"""What one rclpy operation costs on this machine (issue 17): timers, ticks, receiving and publishing.

Side by side in one run, each as CPU time of this process (all its threads: the middleware's too) per
operation, with the idle process's own cost taken off:

* a 200 Hz rclpy timer under the EventsExecutor and the SingleThreadedExecutor, against the same
  callback as a tick of ``spin_until`` (``valvetrain_twin.ros.ticks``) — why the nodes have no timers;
* receiving a 30-double ``Float64MultiArray`` (a crank batch of 10) from another process at 100 msg/s
  (raw subscription, EventsExecutor);
* publishing a 2520 × 14 sample block to a subscriber in another process at 50 msg/s: the message
  object (``pack_block``) against its bytes (``contract.multiarray_to_cdr``).

    .venv/bin/python benchmarks/bench_ros_overheads.py [--seconds 6] [--malloc tuned|default]

The twin pays these per DDS message and per wake-up, whatever the message holds; on a machine 4x
slower in Python they are 4x as large (docs/benchmarks.md §7h).
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import time

RATE_TIMER = 200.0


def _peer(kind: str, seconds: float) -> None:
    """The other process: a crank-batch publisher (``pub``) or a raw block subscriber (``sub``)."""
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import make_executor, qos_profile, use_twin_dds_profile

    use_twin_dds_profile()
    rclpy.init()
    node = rclpy.create_node(f"overheads_{kind}")
    end = time.monotonic() + seconds
    if kind == "pub":
        pub = node.create_publisher(Float64MultiArray, "overheads_in", qos_profile("sensor"))
        m = Float64MultiArray()
        m.data = [1.0] * 30
        k, t0 = 0, time.monotonic()
        while time.monotonic() < end:
            k += 1
            d = t0 + k / 100.0 - time.monotonic()
            if d > 0:
                time.sleep(d)
            pub.publish(m)
    else:
        node.create_subscription(Float64MultiArray, "overheads_out", lambda _m: None, qos_profile("samples"), raw=True)
        ex = make_executor()
        ex.add_node(node)
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
    rclpy.shutdown()


def _cpu(step, seconds: float) -> tuple[float, float]:
    c0, w0 = time.process_time(), time.monotonic()
    while time.monotonic() < w0 + seconds:
        step()
    return time.process_time() - c0, time.monotonic() - w0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=6.0, help="measured seconds per case")
    ap.add_argument("--malloc", choices=("tuned", "default"), default="tuned",
                    help="tuned: glibc malloc as the twin's nodes set it (ros.common.tune_malloc; also in the peer "
                         "process); default: glibc's own thresholds")
    ap.add_argument("--peer", choices=("pub", "sub"), help=argparse.SUPPRESS)
    ap.add_argument("--peer-seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.malloc == "tuned":
        from valvetrain_twin.ros.common import tune_malloc

        tune_malloc()
    if args.peer:
        _peer(args.peer, args.peer_seconds)
        return 0
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    import numpy as np
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.contract import CHANNELS, channel_label, multiarray_to_cdr
    from valvetrain_twin.ros.common import pack_block, qos_profile, spin_until, use_twin_dds_profile
    from valvetrain_twin.ros.ticks import create_tick, soft_ticks

    use_twin_dds_profile()
    rclpy.init()
    s = args.seconds
    print(f"rclpy operations, CPU of this process per operation (idle cost taken off), {s:g} s a case, "
          f"malloc {args.malloc}; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")

    # idle: the loop with nothing to do (spin_until's 50 ms period)
    node = rclpy.create_node("overheads")
    ex = EventsExecutor()
    ex.add_node(node)
    c, w = _cpu(lambda: ex.spin_once(timeout_sec=0.05), s)
    idle = c / w
    print(f"  idle loop (EventsExecutor, spin_once 50 ms): {100 * idle:.2f} % of one core")

    hits = [0]

    def cb():
        hits[0] += 1

    for name, make in (("EventsExecutor", EventsExecutor), ("SingleThreadedExecutor", SingleThreadedExecutor)):
        n = rclpy.create_node(f"overheads_timer_{name}")
        n.create_timer(1.0 / RATE_TIMER, cb)
        e = make()
        e.add_node(n)
        hits[0] = 0
        c, w = _cpu(lambda e=e: e.spin_once(timeout_sec=0.05), s)
        print(f"  rclpy timer at {RATE_TIMER:g} Hz, {name}: {1e6 * (c - idle * w) / max(hits[0], 1):.0f} µs a call "
              f"({100 * c / w:.1f} % of one core)")
        e.shutdown()
        n.destroy_node()
    n = rclpy.create_node("overheads_tick")
    with soft_ticks():
        create_tick(n, 1.0 / RATE_TIMER, cb)
    e = EventsExecutor()
    e.add_node(n)
    hits[0] = 0
    c0, w0 = time.process_time(), time.monotonic()
    spin_until(e, timeout=s)
    c, w = time.process_time() - c0, time.monotonic() - w0
    print(f"  the same as a tick of spin_until (EventsExecutor): {1e6 * (c - idle * w) / max(hits[0], 1):.0f} µs a call "
          f"({100 * c / w:.1f} % of one core; the loop's wake-up included)")
    e.shutdown()
    n.destroy_node()

    # receiving
    got = [0]
    node.create_subscription(Float64MultiArray, "overheads_in", lambda _m: got.__setitem__(0, got[0] + 1),
                             qos_profile("sensor"), raw=True)
    peer = subprocess.Popen([sys.executable, __file__, "--peer", "pub", "--peer-seconds", str(s + 6), "--malloc", args.malloc])
    try:
        end = time.monotonic() + 10
        while got[0] == 0 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        g0 = got[0]
        c, w = _cpu(lambda: ex.spin_once(timeout_sec=0.05), s)
        k = got[0] - g0
        print(f"  receiving 100 msg/s of 30 doubles (raw, EventsExecutor): {1e6 * (c - idle * w) / max(k, 1):.0f} µs "
              f"a message ({k / w:.0f} msg/s)")
    finally:
        peer.wait(30)

    # publishing
    pub = node.create_publisher(Float64MultiArray, "overheads_out", qos_profile("samples"))
    peer = subprocess.Popen([sys.executable, __file__, "--peer", "sub", "--peer-seconds", str(2 * s + 10),
                             "--malloc", args.malloc])
    try:
        end = time.monotonic() + 10
        while pub.get_subscription_count() == 0 and time.monotonic() < end:
            time.sleep(0.05)
        time.sleep(1.0)
        block = np.random.default_rng(0).normal(size=(2520, len(CHANNELS)))
        labels = ("sample", channel_label(CHANNELS))
        for name, make in (("message object (pack_block)", lambda: pack_block(block)),
                           ("bytes (multiarray_to_cdr)", lambda: multiarray_to_cdr(block, labels))):
            k = [0]
            t0 = time.monotonic()

            def step(make=make, k=k, t0=t0):
                k[0] += 1
                d = t0 + k[0] / 50.0 - time.monotonic()
                if d > 0:
                    time.sleep(d)
                pub.publish(make())

            c, w = _cpu(step, s)
            print(f"  publishing 50 blocks/s of 2520 x 14 doubles, {name}: {1e6 * (c - idle * w) / k[0]:.0f} µs a block "
                  "(the 50 Hz sleep's wake-up included)")
    finally:
        peer.wait(60)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
    sys.exit(main())
