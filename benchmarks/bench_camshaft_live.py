"""The whole camshaft live over real DDS (issue 16 §2/§3), against the single-valve twin in the same run.

    .venv/bin/python benchmarks/bench_camshaft_live.py [--camshaft FILE] [--rpm 2100] [--spacing 0.25]
                                                      [--coupling 0] [--duration 30] [--no-single]
                                                      [--inproc 5] [--no-monitor] [--readings-per-message N]

For each case — the camshaft (sim_node ``camshaft_config`` = ``--camshaft``, default the shipped 12-lobe
``config/camshaft/dmu_qsk19.yaml``; monitor_node ``camshaft_mode``) and then the single-valve twin
(sim_node's default exhaust valve, 1dof; monitor_node) — crank_publisher (constant ``--rpm``, 1 kHz, the
default firing-order ripple) drives sim_node → monitor_node, each its own process on an isolated
localhost domain; this process subscribes to the sample stream like any other node. Over ``--duration``
seconds after a 3 s warm-up it reports: samples lost (steps in the stream ≠ one spacing, and samples never
produced up to the last crank reading), latency (reception − the block's last sample time, p50 / p99 /
max; the sample time is interpolated between crank stamps, which are wall-clock), CPU per process
(psutil, % of one core), and sim_node's cost per lobe and sample [µs] (sim CPU / (lobes × samples/s)),
the camshaft's against the single valve's.

First (``--inproc`` s, no DDS): the same two dynamics in this process, LiveSim fed 1 kHz crank readings:
the share of one core each needs (process CPU time per second of crank), less sensitive to what else runs.

Timing figures depend on the machine and on what else runs on it; the output says what it saw.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from benchmarks.bench_e2e import cpu_sample, spawn, stop  # noqa: E402
from valvetrain_twin.contract import CAMSHAFT_SAMPLES, CHANNEL_INDEX, N_CHANNELS  # noqa: E402
from valvetrain_twin.units import DEG  # noqa: E402

TH = CHANNEL_INDEX["cam_angle"]
TT = CHANNEL_INDEX["time"]


class Sink:
    """Subscribes the sample stream (camshaft or single) and the crank; keeps per-block figures."""

    def __init__(self, topic: str, camshaft: bool, batch: int = 1):
        import rclpy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String

        from valvetrain_twin.ros.common import make_executor, qos_profile, use_twin_dds_profile

        if not rclpy.ok():
            use_twin_dds_profile()      # the same transport settings as the twin's nodes
            rclpy.init()
        self.node = rclpy.create_node("bench_camshaft_live")
        self.camshaft = camshaft
        self.topic = topic
        self.node.create_subscription(Float64MultiArray, topic, self._on_block, qos_profile("samples"))
        if batch > 1:   # crank_readings: the newest reading of each message
            self.node.create_subscription(Float64MultiArray, "crank_readings", self._on_crank_batch,
                                          qos_profile("sensor"))
        else:
            self.node.create_subscription(JointState, "crank_angle", self._on_crank, qos_profile("sensor"))
        self.node.create_subscription(String, "valvetrain/events", self._on_event, qos_profile("events"))
        from diagnostic_msgs.msg import DiagnosticArray

        from valvetrain_twin.contract import DIAGNOSTICS_TOPIC

        self.node.create_subscription(DiagnosticArray, DIAGNOSTICS_TOPIC, self._on_diag, qos_profile("diagnostics"))
        self.ex = make_executor()
        self.ex.add_node(self.node)
        self.reset(1.0)

    def reset(self, spacing_deg: float) -> None:
        self.blocks: list[tuple] = []     # recv wall, first θ, last θ, last t, n
        self.gaps = 0
        self.lost_inside = 0
        self.crank: list[tuple[float, float]] = []
        self.floats: dict[str, int] = {}
        self._last_th = None
        self.spacing = spacing_deg * DEG
        self.lobes = 1
        self.sim_lag_ms: list[float] = []   # sim_node's own input_lag_ms (its diagnostics): its lag, not the sink's

    def _on_diag(self, m):
        for st in m.status:
            if st.name == "sim_node: dynamics":
                for kv in st.values:
                    if kv.key == "input_lag_ms":
                        try:
                            self.sim_lag_ms.append(float(kv.value))
                        except ValueError:
                            pass

    def _on_block(self, m):
        now = time.time()
        d = m.layout.dim
        if self.camshaft:
            L, n, c = d[0].size, d[1].size, d[2].size
            a = np.frombuffer(m.data, dtype=np.float64).reshape(L, n, c)[0]   # lobe 0 (the lobes share the stream)
            self.lobes = L
        else:
            n = d[0].size
            a = np.frombuffer(m.data, dtype=np.float64).reshape(n, N_CHANNELS)
        th = a[:, TH]
        if self._last_th is not None:
            step = (th[0] - self._last_th) / self.spacing
            if abs(step - 1.0) > 1e-6:
                self.gaps += 1
                self.lost_inside += max(0, int(round(step)) - 1)
        self._last_th = float(th[-1])
        self.blocks.append((now, float(th[0]), float(th[-1]), float(a[-1, TT]), n))

    def _on_crank_batch(self, m):
        from valvetrain_twin.contract import parse_crank_batch

        a = parse_crank_batch(m)
        if len(a):
            self.crank.append((float(a[-1, 0]), float(a[-1, 1])))

    def _on_crank(self, m):
        self.crank.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.position[0]))

    def _on_event(self, m):
        import json

        try:
            e = json.loads(m.data)
        except ValueError:
            return
        if e.get("kind") == "float":
            k = e.get("lobe", "valve")
            self.floats[k] = self.floats.get(k, 0) + 1

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
        return False

    def result(self, offset0: float = 0.0) -> dict:
        b = self.blocks
        if not b:
            return {"blocks": 0}
        lat = np.array([x[0] - x[3] for x in b]) * 1e3
        n = sum(x[4] for x in b)
        span = b[-1][3] - b[0][3] if len(b) > 1 else float("nan")
        tail = 0
        if self.crank:   # samples the last crank reading allowed but never came (drive angle = crank / 2)
            th_c = max(p for _, p in self.crank) / 2.0
            tail = max(0, math.floor(th_c / self.spacing + 1e-9) - math.floor((b[-1][2] + offset0) / self.spacing + 1e-9))
        return {"blocks": len(b), "samples": n, "samples_per_s": n / span if span > 0 else float("nan"),
                "mean_block": n / len(b), "lost_inside": self.lost_inside, "gaps": self.gaps,
                "not_produced_at_end": tail, "lat_p50_ms": float(np.percentile(lat, 50)),
                "lat_p99_ms": float(np.percentile(lat, 99)), "lat_max_ms": float(lat.max()), "floats": dict(self.floats),
                "lat_p90_ms": float(np.percentile(lat, 90)), "lat_p95_ms": float(np.percentile(lat, 95)),
                "lat_within_10ms": float(np.mean(lat <= 10.0)), "lat_over_100ms": int(np.sum(lat > 100.0)),
                "sim_lag_ms": list(self.sim_lag_ms)}

    def close(self):
        try:
            self.ex.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()


def run_case(env, args, camshaft_file: str | None) -> dict:
    cam = camshaft_file is not None
    topic = CAMSHAFT_SAMPLES if cam else "valvetrain/samples"
    sink = Sink(topic, cam, args.batch)
    procs = {}
    offset0 = 0.0
    try:
        sim_params = {"spacing_deg": args.spacing}
        if cam:
            sim_params.update(camshaft_config=camshaft_file, coupling_samples=args.coupling)
            from valvetrain_twin.camshaft import build_camshaft, load_camshaft_config

            doc, _ = load_camshaft_config(camshaft_file)
            offset0 = build_camshaft(doc, spacing_deg=args.spacing).lobes[0].offset
        procs["sim_node"] = spawn("sim_node", env, sim_params)
        if not args.no_monitor:
            procs["monitor_node"] = spawn("monitor_node", env, {"camshaft_mode": cam})
        readers = 1 if args.no_monitor else 2
        crank_topic = "crank_readings" if args.batch > 1 else "crank_angle"
        ok = sink.spin(180, until=lambda: sink.node.count_subscribers(crank_topic) >= 2
                       and sink.node.count_publishers(topic) >= 1 and sink.node.count_subscribers(topic) >= readers)
        if not ok:
            raise SystemExit(f"{'camshaft' if cam else 'single-valve'} sim_node / monitor_node did not come up")
        total = args.duration + 10.0
        procs["crank_publisher"] = spawn("crank_publisher", env, {"profile": "constant", "rpm": args.rpm,
                                                                  "duration": total, "wait_for_subscribers": 2,
                                                                  "readings_per_message": args.batch})
        sink.spin(60, until=lambda: len(sink.blocks) > 10)
        sink.spin(3.0)                   # warm-up (the first restart settles the cycle) left out
        sink.reset(args.spacing)
        c0, w0 = cpu_sample(procs), time.monotonic()
        sink.spin(args.duration)
        c1, w1 = cpu_sample(procs), time.monotonic()
        res = sink.result(offset0)
        res["cpu_pct"] = {k: 100.0 * (c1[k] - c0[k]) / (w1 - w0) for k in procs}
        res["lobes"] = sink.lobes
        return res
    finally:
        stop(procs.get("crank_publisher"), procs.get("sim_node"), procs.get("monitor_node"))
        sink.close()


def inproc_cost(args, camshaft_file: str | None) -> dict:
    """sim_node's compute without DDS: LiveSim + the camshaft (or the single valve's Stepper) fed ``--inproc``
    seconds of 1 kHz crank readings at ``--rpm`` (constant speed, stamps and angles as the crank_publisher's);
    CPU time of this process (time.process_time) per second of crank, i.e. the share of one core it needs."""
    from valvetrain_twin.live_sim import LiveSim
    from valvetrain_twin.units import RPM

    if camshaft_file is not None:
        from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper

        st = CamshaftStepper(CamshaftConfig(camshaft_file, [], args.spacing, args.coupling).camshaft)
        lobes = st.n_lobes
    else:
        from valvetrain_twin.config import load_config
        from valvetrain_twin.dynamics import Stepper, load_valvetrain

        st = Stepper(load_valvetrain(load_config(None)[0], valve="exhaust"), model="1dof", spacing_deg=args.spacing)
        lobes = 1
    live = LiveSim(st)
    w = args.rpm * RPM
    n_read = int(args.inproc * 1000)
    t_start = 1.7e9
    n = 0
    c0 = None
    for i in range(n_read + 1000):          # the first second: restart (settled cycle) and warm caches
        if i == 1000:
            c0 = time.process_time()
        t = t_start + i * 1e-3
        r = live.feed(t, w * (t - t_start) + 0.1, w)
        if r.error:
            raise SystemExit(f"in-process run failed: {r.error}")
        if i >= 1000:
            n += sum(len(b) for b in r.blocks)
    cpu = time.process_time() - c0
    return {"lobes": lobes, "samples": n, "cpu_s": cpu, "core_share": cpu / args.inproc,
            "us_per_lobe_sample": cpu / (n * lobes) * 1e6}


def report(name: str, r: dict, args) -> float:
    if not r.get("blocks"):
        print(f"{name}: no block received")
        return float("nan")
    cpu = r["cpu_pct"]
    per = cpu["sim_node"] / 100.0 / (r["lobes"] * r["samples_per_s"]) * 1e6 if r["samples_per_s"] > 0 else math.nan
    print(f"{name}: {r['lobes']} lobe(s), {r['samples']} samples in {r['blocks']} blocks ({r['mean_block']:.1f} a block), "
          f"{r['samples_per_s']:.0f} samples/s per lobe")
    print(f"  lost: {r['lost_inside']} inside the stream ({r['gaps']} gaps), {r['not_produced_at_end']} not produced "
          f"at the end")
    print(f"  latency crank stamp -> block received: p50 {r['lat_p50_ms']:.2f} ms, p90 {r['lat_p90_ms']:.2f} ms, "
          f"p95 {r['lat_p95_ms']:.2f} ms, p99 {r['lat_p99_ms']:.2f} ms, max {r['lat_max_ms']:.2f} ms; "
          f"{100 * r['lat_within_10ms']:.1f} % of the blocks within 10 ms, {r['lat_over_100ms']} over 100 ms")
    lag = r.get("sim_lag_ms") or []
    print("  sim_node's own lag behind the crank (its diagnostics, max per second): "
          + (f"median {np.median(lag):.1f} ms, max {max(lag):.1f} ms over {len(lag)} reports" if lag else "not reported")
          + " (the latency above minus this: the way to this benchmark's subscriber)")
    print("  CPU [% of one core]: " + ", ".join(f"{k} {v:.1f}" for k, v in cpu.items()))
    print(f"  sim_node per lobe and sample: {per:.2f} us; float events: {r['floats'] or 'none'}")
    return per


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camshaft", default=str(REPO / "config" / "camshaft" / "dmu_qsk19.yaml"), help="camshaft file")
    ap.add_argument("--rpm", type=float, default=2100.0, help="engine speed [rpm]")
    ap.add_argument("--spacing", type=float, default=0.25, help="sample spacing [cam deg]")
    ap.add_argument("--coupling", type=int, default=0, help="coupling_samples of sim_node (0: auto, <= 1 cam deg)")
    ap.add_argument("--duration", type=float, default=30.0, help="measured window per case [s]")
    ap.add_argument("--no-single", action="store_true", help="skip the single-valve twin")
    ap.add_argument("--readings-per-message", dest="batch", type=int, default=1, metavar="N",
                    help="crank_publisher's readings_per_message (1: crank_angle, one JointState a reading; "
                         "N > 1: crank_readings, N readings a message)")
    ap.add_argument("--no-monitor", action="store_true", help="run without monitor_node")
    ap.add_argument("--inproc", type=float, default=5.0,
                    help="seconds of crank for the in-process compute measurement (0: skip)")
    args = ap.parse_args(argv)
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(101, 200)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    from valvetrain_twin.live_camshaft import auto_coupling_samples

    cs = args.coupling or auto_coupling_samples(args.spacing)
    print(f"{args.rpm:g} rpm, {args.spacing:g} cam deg, coupling every {cs} sample(s), {args.duration:g} s per case; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores")
    if args.inproc > 0:   # compute demand without DDS, both in this process (share of one core)
        a = inproc_cost(args, args.camshaft)
        b = inproc_cost(args, None)
        print(f"in-process (LiveSim, no DDS), {args.inproc:g} s of 1 kHz crank: camshaft {a['lobes']} lobes "
              f"{a['core_share'] * 100:.0f} % of a core ({a['us_per_lobe_sample']:.2f} us per lobe and sample); "
              f"single valve {b['core_share'] * 100:.1f} % ({b['us_per_lobe_sample']:.2f} us per sample); per lobe "
              f"{a['us_per_lobe_sample'] / b['us_per_lobe_sample']:.1f}x the single valve")
    if args.duration <= 0:
        return 0
    r_cam = run_case(env, args, args.camshaft)
    per_cam = report(f"camshaft ({Path(args.camshaft).name})", r_cam, args)
    if not args.no_single:
        r_one = run_case(env, args, None)
        per_one = report("single-valve twin (exhaust, 1dof)", r_one, args)
        print(f"per lobe and sample: camshaft {per_cam:.2f} us against single valve {per_one:.2f} us "
              f"({per_cam / per_one:.1f}x)")
    print(f"load average at the end {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
