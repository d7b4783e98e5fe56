"""Where a crank message's CPU goes in camshaft mode, in this process (no DDS): sim_node's and monitor_node's
work per message of ``--readings-per-message`` crank readings, timed part by part.

    .venv/bin/python benchmarks/bench_camshaft_path.py [--camshaft FILE] [--spacing 0.25] [--rpm 2100]
                                                      [--ramp-to 0 --ramp-s 20] [--seconds 10]
                                                      [--readings-per-message 10] [--profile sim|monitor]

The crank is crank_publisher's own signal (:class:`valvetrain_twin.crank_profile.CrankSignal`: the
profile ``constant`` at ``--rpm``, or ``ramp`` from ``--rpm`` to ``--ramp-to`` over ``--ramp-s``, with the
node's default firing-order fluctuation), sampled at 1 kHz and cut into messages. Per message, as the
nodes do it:

* **sim**: every reading into :class:`~valvetrain_twin.live_sim.LiveSim` (guard, pieces, the camshaft's
  advance: ``dyn``), the rows joined, turned lobe-major and serialised to the bytes sim_node publishes
  (``pack``);
* **monitor**: the bytes deserialised as rclpy does for monitor_node, the block unpacked and handed to
  monitor_node's own ``feed_camshaft_block`` (each lobe's slice to its own
  :class:`~valvetrain_twin.monitor.StreamMonitor`, with the derived quantities and cam orders of its
  valvetrain; the lobes' levels before and after), on a stand-in for the node (no ROS node, no DDS).

Prints per part the mean, p50, p99 and max wall time per message [ms], the same of the thread's CPU time
(what another process's load does not add) and its CPU share (per second of crank), the worst messages and what they did; ``--profile`` runs cProfile over one side and
prints its top functions. The machine's load average is printed with the figures.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from valvetrain_twin.contract import CAMSHAFT_CHANNELS, channel_label, multiarray_to_cdr  # noqa: E402
from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper, lobe_major  # noqa: E402
from valvetrain_twin.live_sim import LiveSim  # noqa: E402


def crank_messages(rpm: float, ramp_to: float, ramp_s: float, seconds: float, per_msg: int, t0: float = 1.7e9,
                   hold_s: float = 1.0):
    """Yield lists of (t, φ, ω) readings, ``per_msg`` a message, 1 kHz, as crank_publisher samples them
    (a ramp holds ``rpm`` for ``hold_s``, the warm-up, then ramps to ``ramp_to`` in ``ramp_s``)."""
    from valvetrain_twin import crank_profile as cp
    from valvetrain_twin.crank_params import crank_defaults

    d = crank_defaults()
    prof = cp.ramp(rpm, ramp_to, ramp_s, hold_s) if ramp_to else cp.constant(rpm)
    sig = cp.CrankSignal(prof, d["fluctuation_orders"], d["fluctuation_amplitudes_deg"])
    n = int(round(seconds * 1000))
    msg = []
    for i in range(n):
        s = sig.sample(i * 1e-3)
        if s is None:
            continue
        msg.append((t0 + s.time, s.angle, s.speed))
        if len(msg) == per_msg:
            yield msg
            msg = []



class SimSide:
    """sim_node's camshaft-mode work per crank message (no ROS)."""

    def __init__(self, camshaft: str, spacing: float, coupling: int = 0):
        self.conf = CamshaftConfig(camshaft, [], spacing, coupling)
        self.st = CamshaftStepper(self.conf.camshaft)
        self.st.warm_up()
        self.live = LiveSim(self.st)
        self.labels = (",".join(self.st.lobe_names), "sample", channel_label(CAMSHAFT_CHANNELS))
        self.t_dyn = self.t_pack = 0.0

    def message(self, readings) -> tuple[bytes | None, np.ndarray | None]:
        c0 = time.perf_counter()
        rows = []
        for t, phi, w in readings:
            r = self.live.feed(t, phi, w)
            if r.error:
                raise SystemExit(f"dynamics failed: {r.error}")
            rows.extend(r.blocks)
        c1 = time.perf_counter()
        if not rows:
            self.t_dyn, self.t_pack = c1 - c0, 0.0
            return None, None
        flat = rows[0] if len(rows) == 1 else np.concatenate(rows)
        data = multiarray_to_cdr(lobe_major(flat, self.st.n_lobes), self.labels)
        self.t_dyn, self.t_pack = c1 - c0, time.perf_counter() - c1
        return data, flat


class _Publisher:
    def publish(self, msg) -> None:
        pass


class MonitorSide:
    """monitor_node's camshaft-mode work per block without a ROS node: the node's own
    ``feed_camshaft_block`` and ``_level`` (MonitorNode's functions, bound to this object), one
    StreamMonitor per lobe with the derived quantities and cam orders of its valvetrain, as the node sets
    them from ``valvetrain/derived``."""

    def __init__(self, conf: CamshaftConfig):
        from valvetrain_twin.contract import unpack_camshaft_block
        from valvetrain_twin.monitor import MonitorConfig, StreamMonitor
        from valvetrain_twin.ros.monitor_node import MonitorNode

        for f in ("feed_camshaft_block", "_level", "_lobe_monitor", "_lobe_derived", "_stagger_estimates"):
            if hasattr(MonitorNode, f):   # (an older tree, for an A/B, may lack the last)
                setattr(self, f, getattr(MonitorNode, f).__get__(self))
        self.unpack = unpack_camshaft_block
        self.camshaft = True
        self.mon = StreamMonitor(MonitorConfig(), clock=time.monotonic)
        self.config_roots = None
        self.lobe_mons, self.lobe_info = {}, {}
        self.bad_blocks = self.events_published = 0
        self._last_level = "OK"
        self.pub_events = _Publisher()
        for info in conf.derived()["lobes"]:      # as MonitorNode._on_derived
            self.lobe_info[info["lobe"]] = info
            self._lobe_derived(self._lobe_monitor(info["lobe"]), info)
        if hasattr(self, "_stagger_estimates"):
            self._stagger_estimates()
        from rclpy.serialization import deserialize_message
        from std_msgs.msg import Float64MultiArray

        self.deser = lambda b: deserialize_message(b, Float64MultiArray)
        self.how = "rclpy deserialize_message + MonitorNode.feed_camshaft_block"

    # what feed_camshaft_block calls on its node
    def _publish_status(self, force: bool = False) -> None:
        self._last_level = self._level()

    def _log_event(self, ev, prefix: str = "") -> None:
        pass

    def _warn_once(self, key: str, text: str) -> None:
        print(f"monitor: {text}")

    @property
    def events(self) -> int:
        return self.events_published

    def message(self, data: bytes, flat: np.ndarray) -> None:
        block, lobes, channels = self.unpack(self.deser(data))
        self.feed_camshaft_block(block, lobes, channels)


def stats(x) -> str:
    a = np.asarray(x) * 1e3
    return (f"mean {a.mean():.3f}  p50 {np.percentile(a, 50):.3f}  p99 {np.percentile(a, 99):.3f}  "
            f"max {a.max():.3f} ms")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camshaft", default=str(REPO / "config" / "camshaft" / "dmu_qsk19.yaml"))
    ap.add_argument("--spacing", type=float, default=0.25, help="sample spacing [cam deg]")
    ap.add_argument("--coupling", type=int, default=0, help="coupling_samples (0: auto)")
    ap.add_argument("--rpm", type=float, default=2100.0, help="engine speed (ramp: start) [rpm]")
    ap.add_argument("--ramp-to", type=float, default=0.0, help="ramp to this engine speed [rpm] (0: constant)")
    ap.add_argument("--ramp-s", type=float, default=20.0, help="ramp duration [s]")
    ap.add_argument("--seconds", type=float, default=10.0, help="crank time measured [s] (after 1 s of warm-up)")
    ap.add_argument("--readings-per-message", dest="batch", type=int, default=10)
    ap.add_argument("--no-monitor", action="store_true")
    ap.add_argument("--profile", choices=("sim", "monitor"), default=None, help="cProfile one side")
    ap.add_argument("--top", type=int, default=25)
    args = ap.parse_args(argv)
    print(f"{Path(args.camshaft).name}, {args.spacing:g} cam deg, {args.rpm:g} rpm"
          + (f" -> {args.ramp_to:g} rpm over {args.ramp_s:g} s" if args.ramp_to else " constant")
          + f", {args.batch} readings a message, {args.seconds:g} s; load average "
          + "/".join(f"{x:.1f}" for x in os.getloadavg()) + f" on {os.cpu_count()} cores")
    sim = SimSide(args.camshaft, args.spacing, args.coupling)
    mon = None if args.no_monitor else MonitorSide(sim.conf)
    warm = 1.0
    total = args.seconds + warm
    prof = None
    if args.profile:
        import cProfile

        prof = cProfile.Profile()
    rec = []   # (dyn, pack, mon, samples, omega)
    cpu_sim = cpu_mon = 0.0
    for k, msg in enumerate(crank_messages(args.rpm, args.ramp_to, args.ramp_s, total, args.batch)):
        measured = msg[0][0] - 1.7e9 >= warm
        p0 = time.thread_time()
        if prof is not None and args.profile == "sim" and measured:
            prof.enable()
        data, flat = sim.message(msg)
        if prof is not None and args.profile == "sim":
            prof.disable()
        p1 = time.thread_time()
        tm = 0.0
        if mon is not None and data is not None:
            if prof is not None and args.profile == "monitor" and measured:
                prof.enable()
            m0 = time.perf_counter()
            mon.message(data, flat)
            tm = time.perf_counter() - m0
            if prof is not None and args.profile == "monitor":
                prof.disable()
        p2 = time.thread_time()
        if measured:
            cpu_sim += p1 - p0
            cpu_mon += p2 - p1
            rec.append((sim.t_dyn, sim.t_pack, tm, 0 if flat is None else len(flat), msg[-1][2], p1 - p0, p2 - p1))
    a = np.array(rec)
    n_msg = len(a)
    secs = n_msg * args.batch / 1000.0
    print(f"{n_msg} messages, {int(a[:, 3].sum())} samples a lobe, {sim.st.n_lobes} lobes")
    print(f"  sim dyn   : {stats(a[:, 0])}")
    print(f"  sim pack  : {stats(a[:, 1])}")
    print(f"  sim total : {stats(a[:, 0] + a[:, 1])}; CPU {100 * cpu_sim / secs:.1f} % of one core")
    print(f"  sim CPU   : {stats(a[:, 5])} (thread CPU time a message: what the machine's load does not add)")
    if mon is not None:
        print(f"  monitor   : {stats(a[:, 2])}; CPU {100 * cpu_mon / secs:.1f} % of one core ({mon.how})")
        print(f"  mon CPU   : {stats(a[:, 6])}")
    worst = np.argsort(a[:, 5])[-5:][::-1]
    print("  worst sim messages (CPU): " + "; ".join(
        f"#{i} {1e3 * a[i, 5]:.2f} ms ({1e3 * (a[i, 0] + a[i, 1]):.2f} wall, {int(a[i, 3])} samples, "
        f"{a[i, 4] * 30 / math.pi:.0f} rpm)" for i in worst))
    if mon is not None:
        worst = np.argsort(a[:, 6])[-5:][::-1]
        print("  worst monitor messages (CPU): " + "; ".join(f"#{i} {1e3 * a[i, 6]:.2f} ms" for i in worst))
    print("load average at the end " + "/".join(f"{x:.1f}" for x in os.getloadavg()))
    if prof is not None:
        import pstats

        pstats.Stats(prof).sort_stats("tottime").print_stats(args.top)
    return 0


if __name__ == "__main__":
    sys.exit(main())
