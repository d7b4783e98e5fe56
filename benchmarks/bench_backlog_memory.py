"""Does a publisher give back the memory of a backlog? (issue 11 §6, the soak's growth)

    .venv/bin/python benchmarks/bench_backlog_memory.py [--profile FILE] [--stop-s 4] [--json]

This process publishes sample blocks of 900 samples (100 kB) on ``valvetrain/samples`` as fast as
it can to a real monitor_node process on a fresh localhost domain; the monitor is frozen
(SIGSTOP) for ``--stop-s`` seconds, so the writer's history (depth 1000) fills, then resumed. The
RSS of this process is printed before, at the end of the freeze, 6 s after it resumed, and once the
reader has acknowledged every sample (``wait_for_all_acked``, up to 20 s) and
:func:`valvetrain_twin.ros.common.trim_heap` (what every node runs every 10 s) ran. Without
``--profile`` the twin's Fast DDS profile is used (``use_twin_dds_profile``); ``--profile FILE``
loads another one (with ``RMW_FASTRTPS_USE_QOS_FROM_XML=1``). Measured figures:
docs/reliability.md, "Recorder memory over 2 engine hours".
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--profile", default="", help="Fast DDS XML profile (default: the twin's)")
    ap.add_argument("--stop-s", type=float, default=4.0, help="how long the reader is frozen [s]")
    ap.add_argument("--json", action="store_true", help="print one JSON line")
    a = ap.parse_args(argv)
    import numpy as np
    import psutil

    if a.profile:
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = a.profile
        os.environ["RMW_FASTRTPS_USE_QOS_FROM_XML"] = "1"
    else:
        from valvetrain_twin.ros.common import use_twin_dds_profile

        use_twin_dds_profile()
    os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 100)))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import make_executor, pack_block, qos_profile, trim_heap

    env = {k: v for k, v in os.environ.items() if k not in ("FASTDDS_DEFAULT_PROFILES_FILE",
                                                            "RMW_FASTRTPS_USE_QOS_FROM_XML")}
    mon = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.monitor_node"], env=env,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("backlog_publisher")
    pub = node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))
    ex = make_executor()
    ex.add_node(node)
    me = psutil.Process()
    n, th = 900, [0.0]

    def run(sec: float) -> None:
        end = time.monotonic() + sec
        while time.monotonic() < end:
            b = np.zeros((n, 14))
            b[:, 1] = th[0] + np.arange(n) * 1e-3
            th[0] += n * 1e-3
            pub.publish(pack_block(b))
            ex.spin_once(timeout_sec=0.005)

    try:
        end = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
        if pub.get_subscription_count() < 1:
            print("monitor_node did not subscribe within 60 s", file=sys.stderr)
            return 1
        run(3.0)
        r0 = me.memory_info().rss
        os.kill(mon.pid, signal.SIGSTOP)
        run(a.stop_s)
        r1 = me.memory_info().rss
        os.kill(mon.pid, signal.SIGCONT)
        run(6.0)
        r2 = me.memory_info().rss
        # the backlog sent: every sample acknowledged by the reader (it may still be catching up after 6 s
        # of publishing beside it on a busy machine; the history then still holds the blocks, which no trim
        # gives back), at most 20 s
        from rclpy.duration import Duration

        acked = bool(pub.wait_for_all_acked(Duration(seconds=20)))
        trim_heap()
        time.sleep(0.2)
        r3 = me.memory_info().rss
    finally:
        try:
            os.kill(mon.pid, signal.SIGCONT)
        except OSError:
            pass
        mon.send_signal(signal.SIGINT)
        try:
            mon.wait(10)
        except subprocess.TimeoutExpired:
            mon.kill()
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown()
    res = {"profile": a.profile or "shipped", "rss_mb": [round(r / 1e6, 1) for r in (r0, r1, r2, r3)],
           "all_acked": acked}
    if a.json:
        print(json.dumps(res))
    else:
        print(f"profile {res['profile']}: publisher RSS {r0 / 1e6:.0f} MB, reader frozen {a.stop_s:g} s: "
              f"{r1 / 1e6:.0f} MB, 6 s after it resumed: {r2 / 1e6:.0f} MB, all acknowledged: {acked}, after "
              f"trim_heap {r3 / 1e6:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
