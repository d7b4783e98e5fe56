"""End-to-end benchmark of the twin over real DDS (issue 4 §6), with raw rclpy rates in the same run.

    .venv/bin/python benchmarks/bench_e2e.py [--duration 60] [--rpm 2100] [--spacing 0.25] [--no-monitor]
                                             [--search 5] [--raw 5] [--model ohc] [--block-max N]

1. crank_publisher (constant ``--rpm``, 1 kHz) -> sim_node (``--spacing`` cam deg) -> monitor_node,
   each its own process on an isolated localhost domain (sim_node runs ``--model``, default the demo's,
   ``config/twin.yaml``); this process subscribes to
   ``crank_angle`` and ``valvetrain/samples`` like any other node. Reported: samples lost (gaps
   inside the stream + samples never produced up to the last crank reading), CPU per node
   (psutil, % of one core), latency crank stamp -> block received (block's last sample time,
   which is interpolated between crank stamps, to reception; p50 / p99 / max).
2. Highest sustainable speed x resolution: the same sim_node is re-parameterised at runtime to
   finer spacings (halved down to sim_node's 0.001°, ``--search`` s each), then the crank is
   restarted at doubled engine speeds (to the crank's 10 000 rpm); after the first step that fails,
   three geometric bisections (ratio 2^(1/2), 2^(1/4), 2^(1/8)). A step is sustained when no sample is
   lost and p99 ≤ 10 ms. CPU of every process is printed per step.
3. Raw rclpy rate for the same message sizes: a bare publisher process sends Float64MultiArray
   of the mean block size (and JointState, the crank's message) flat out for ``--raw`` s to a bare
   subscriber here (same QoS, executor and Fast DDS profile as the nodes); publish and deliver
   rates are printed side by side, with the CPU each raw process spends per message. From the CPU
   of every twin process at its highest sustained point (ns per sample) the benchmark prints the
   most the twin could carry on this machine's cores at 100 % CPU, and so the smallest raw / twin
   ratio reachable here at any latency.

Timing figures depend on the machine and on what else runs on it; the output says what it saw.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from valvetrain_twin.contract import CHANNEL_INDEX, N_CHANNELS  # noqa: E402
from valvetrain_twin.demo import ros_value  # noqa: E402
from valvetrain_twin.dynamics.stepper import SPACING_RANGE_DEG  # noqa: E402
from valvetrain_twin.units import DEG  # noqa: E402

TH = CHANNEL_INDEX["cam_angle"]
TT = CHANNEL_INDEX["time"]

RAW_PUB = textwrap.dedent('''
    import array, sys, time, rclpy
    import numpy as np
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    from sensor_msgs.msg import JointState
    from valvetrain_twin.ros.common import qos_profile, make_executor, spin_until, use_twin_dds_profile
    kind, n, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    use_twin_dds_profile()  # the same transport settings as the twin's nodes
    rclpy.init()
    node = rclpy.create_node("raw_pub")
    if kind == "block":
        pub = node.create_publisher(Float64MultiArray, "raw_block", qos_profile("samples"))
        data = np.random.rand(n * 14)
    else:
        pub = node.create_publisher(JointState, "raw_js", qos_profile("sensor"))
    ex = make_executor(); ex.add_node(node)
    end = time.monotonic() + 20
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        spin_until(ex, timeout=0.05)
    time.sleep(0.5)
    sent = busy = 0
    t0, c0 = time.monotonic(), time.process_time()
    while time.monotonic() - t0 < seconds:
        if kind == "block":
            m = Float64MultiArray()
            m.layout.dim = [MultiArrayDimension(label="sample", size=n, stride=n * 14),
                            MultiArrayDimension(label="c", size=14, stride=14)]
            d = array.array("d"); d.frombytes(memoryview(data).cast("B"))   # as pack_block does
            m.data = d
        else:
            m = JointState(); m.name = ["crankshaft"]; m.position = [1.0]; m.velocity = [2.0]
        try:
            pub.publish(m)
            sent += 1
        except Exception:  # reliable history full: back-pressure, retry
            busy += 1
            time.sleep(1e-4)
    dt, cpu = time.monotonic() - t0, time.process_time() - c0
    print(f"SENT {sent} {dt} {busy} {cpu}", flush=True)
    time.sleep(1.0)
''')


#: the spring preload of the demo's exhaust train lowered 550 -> 150 N: dynamic separation at 1975 rpm (ohc,
#: `valvetrain-twin float-speed --model ohc --set ...`), so the valve floats in every cycle at 2100 rpm
ALARM_SET = "valvetrains.exhaust.springs.0.preload_n=150"


def spawn(module, env, params, head=()):
    cmd = [sys.executable, "-m", f"valvetrain_twin.ros.{module}", *head, "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={ros_value(v)}"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def stop(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(8)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


class Bench:
    def __init__(self):
        import rclpy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from valvetrain_twin.ros.common import make_executor, qos_profile, use_twin_dds_profile

        use_twin_dds_profile()  # the same transport settings as the twin's nodes
        rclpy.init()
        self.node = rclpy.create_node("bench_e2e")
        self.blocks: list[tuple[float, float, float, float, int]] = []  # recv, first θ, last θ, last t, n
        self.gaps = 0
        self.lost_inside = 0
        self.crank: list[tuple[float, float]] = []
        self.raw: list[tuple[float, int]] = []
        self._last_th = None
        self.spacing = None
        self.node.create_subscription(Float64MultiArray, "valvetrain/samples", self._on_block, qos_profile("samples"))
        self.node.create_subscription(JointState, "crank_angle", self._on_crank, qos_profile("sensor"))
        self.node.create_subscription(Float64MultiArray, "crank_readings", self._on_crank_batch, qos_profile("sensor"))
        from std_msgs.msg import String

        self.alarms: list[tuple[float, float]] = []   # float events: recv wall, time_end_s (sample time)
        self.node.create_subscription(String, "valvetrain/events", self._on_event, qos_profile("events"))
        self.ex = make_executor()
        self.ex.add_node(self.node)

    def _on_block(self, m):
        now = time.time()
        n = m.layout.dim[0].size
        a = np.frombuffer(m.data, dtype=np.float64).reshape(n, N_CHANNELS)
        th = a[:, TH]
        if self._last_th is not None and self.spacing:
            step = (th[0] - self._last_th) / self.spacing
            if abs(step - 1.0) > 1e-6:
                self.gaps += 1
                self.lost_inside += max(0, int(round(step)) - 1)
        self._last_th = float(th[-1])
        self.blocks.append((now, float(th[0]), float(th[-1]), float(a[-1, TT]), n, float(a[0, TT])))

    def _on_event(self, m):
        import json

        now = time.time()
        try:
            d = json.loads(m.data)
        except ValueError:
            return
        if d.get("kind") == "float" and isinstance(d.get("time_end_s"), (int, float)):
            self.alarms.append((now, float(d["time_end_s"])))

    def _on_crank(self, m):
        self.crank.append((m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec, m.position[0]))

    def _on_crank_batch(self, m):
        from valvetrain_twin.contract import parse_crank_batch

        a = parse_crank_batch(m)
        if len(a):
            self.crank.append((float(a[-1, 0]), float(a[-1, 1])))

    def spin(self, seconds, until=None):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)
            if until is not None and until():
                return True
        return False

    def phase(self, spacing_deg):
        self.blocks, self.crank, self.gaps, self.lost_inside, self._last_th = [], [], 0, 0, None
        self.alarms = []
        self.spacing = spacing_deg * DEG

    def result(self):
        b = self.blocks
        if not b:
            return {"blocks": 0}
        lat = np.array([x[0] - x[3] for x in b]) * 1e3
        lat_first = np.array([x[0] - x[5] for x in b]) * 1e3   # the block's first sample: every wait included
        n = sum(x[4] for x in b)
        span = b[-1][3] - b[0][3] if len(b) > 1 else float("nan")
        tail = 0
        if self.crank:
            th_c = max(p for _, p in self.crank) / 2.0
            tail = max(0, math.floor(th_c / self.spacing + 1e-9) - math.floor(b[-1][2] / self.spacing + 1e-9))
        # late episodes: runs of blocks above 20 ms, as (start s into the window, blocks, worst ms)
        episodes, t_start = [], b[0][0]
        for (recv, *_), ms in zip(b, lat):
            if ms <= 20.0:
                continue
            if episodes and recv - t_start - episodes[-1][3] < 0.2:
                e = episodes[-1]
                e[1] += 1
                e[2] = max(e[2], ms)
                e[3] = recv - t_start
            else:
                episodes.append([recv - t_start, 1, ms, recv - t_start])
        return {"blocks": len(b), "samples": n, "samples_per_s": n / span if span > 0 else float("nan"),
                "late_episodes": [(round(a, 2), k, round(m, 1)) for a, k, m, _ in episodes],
                "mean_block": n / len(b), "lost_inside": self.lost_inside, "gaps": self.gaps,
                "not_produced_at_end": tail, "lat_p50_ms": float(np.percentile(lat, 50)),
                "lat_p99_ms": float(np.percentile(lat, 99)), "lat_max_ms": float(lat.max()),
                "lat_first_p50_ms": float(np.percentile(lat_first, 50)),
                "lat_first_p99_ms": float(np.percentile(lat_first, 99)),
                "alarms": len(self.alarms),
                "alarm_p50_ms": float(np.percentile([r - t for r, t in self.alarms], 50)) * 1e3 if self.alarms else None,
                "alarm_p99_ms": float(np.percentile([r - t for r, t in self.alarms], 99)) * 1e3 if self.alarms else None,
                "alarm_max_ms": max(r - t for r, t in self.alarms) * 1e3 if self.alarms else None}


class CpuQuota:
    """A cgroup (v1 ``cpu`` controller or v2 ``cpu.max``) holding processes to a fraction of one core."""

    PERIOD_US = 10_000

    def __init__(self, path: Path, v2: bool, period_us: int = PERIOD_US):
        self.path, self.v2, self.period_us = path, v2, period_us

    @classmethod
    def start(cls, fraction: float, pids, period_us: int = PERIOD_US) -> "CpuQuota | None":
        """``period_us``: the CFS bandwidth period. The group runs at most ``fraction`` of each period and
        then waits for the next one: with 10 ms a burst above 2.5 ms of CPU (fraction 0.25) stalls up to
        7.5 ms, which a slow core never does. The kernel takes no quota below 1 ms, so at 0.25 the
        shortest period is 4 ms (stalls up to 3 ms): the closer likeness of one core 4x slower."""
        quota = int(fraction * period_us)
        if quota < 1000:
            print(f"cpu quota: {fraction:g} of a {period_us / 1000:g} ms period is below the kernel's 1 ms "
                  f"least quota: use a period of at least {1000 / fraction / 1000:g} ms; the run goes on without it")
            return None
        v1 = Path("/sys/fs/cgroup/cpu")
        try:
            if v1.is_dir() and (v1 / "cpu.cfs_quota_us").exists():
                q = cls(v1 / f"bench_e2e_{os.getpid()}", False, period_us)
                q.path.mkdir(exist_ok=True)
                (q.path / "cpu.cfs_period_us").write_text(str(period_us))
                (q.path / "cpu.cfs_quota_us").write_text(str(quota))
            else:
                q = cls(Path("/sys/fs/cgroup") / f"bench_e2e_{os.getpid()}", True, period_us)
                q.path.mkdir(exist_ok=True)
                (q.path / "cpu.max").write_text(f"{quota} {period_us}")
            import psutil

            for pid in pids:       # with their children (twin_node --record's bag writer process)
                kids = []
                try:
                    kids = [c.pid for c in psutil.Process(pid).children(recursive=True)]
                except psutil.Error:
                    pass
                for p in (pid, *kids):
                    (q.path / "cgroup.procs").write_text(str(p))
        except OSError as exc:
            print(f"cpu quota: not applied ({exc}); the run goes on without it")
            return None
        return q

    def stat(self) -> dict:
        out = {}
        for line in (self.path / "cpu.stat").read_text().splitlines():
            k, _, v = line.partition(" ")
            out[k] = int(v)
        if "throttled_time" in out:           # v1: ns
            out["throttled_usec"] = out["throttled_time"] // 1000
        return out

    def remove(self) -> None:
        try:
            self.path.rmdir()
        except OSError:
            pass


def cpu_sample(procs):
    import psutil

    out = {}
    for name, p in procs.items():
        try:
            ps = psutil.Process(p.pid)
            t = ps.cpu_times()
            out[name] = t.user + t.system
            for c in ps.children(recursive=True):      # a node's helper processes count as the node's
                try:
                    tc = c.cpu_times()
                    out[name] += tc.user + tc.system
                except psutil.Error:
                    pass
        except Exception:  # noqa: BLE001
            out[name] = float("nan")
    return out


def set_spacing(bench, spacing):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = bench.node.create_client(SetParameters, "/sim_node/set_parameters")
    bench.spin(20, until=cli.service_is_ready)
    fut = cli.call_async(SetParameters.Request(parameters=[Parameter("spacing_deg", value=float(spacing))
                                                           .to_parameter_msg()]))
    bench.spin(10, until=fut.done)
    if not fut.done() or fut.result() is None:
        raise RuntimeError(f"sim_node did not answer set_parameters(spacing_deg={spacing}) within 10 s")
    r = fut.result().results[0]
    if not r.successful:
        raise RuntimeError(r.reason)


def raw_rate(bench, env, kind, n, seconds):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import qos_profile

    got = [0, None, None, None, None]   # count, first / last reception (wall), same in CPU time

    def cb(_m):
        now, cpu = time.monotonic(), time.process_time()
        got[0] += 1
        if got[1] is None:
            got[1], got[3] = now, cpu
        got[2], got[4] = now, cpu

    mt, q = (Float64MultiArray, "samples") if kind == "block" else (JointState, "sensor")
    sub = bench.node.create_subscription(mt, "raw_block" if kind == "block" else "raw_js", cb, qos_profile(q))
    p = subprocess.Popen([sys.executable, "-c", RAW_PUB, kind, str(n), str(seconds)], env=env,
                         stdout=subprocess.PIPE, text=True)
    try:
        bench.spin(seconds + 30, until=lambda: p.poll() is not None)
        out = p.stdout.read()
    finally:
        stop(p)
        bench.node.destroy_subscription(sub)
    sent, dt, busy, cpu = 0, float("nan"), 0, float("nan")
    for line in out.splitlines():
        if line.startswith("SENT"):
            _, s, d, b, c = line.split()
            sent, dt, busy, cpu = int(s), float(d), int(b), float(c)
    deliver = got[0] / (got[2] - got[1]) if got[0] > 1 else float("nan")
    # CPU per message: the publisher over its send loop, the subscriber (this process) between its
    # first and last reception
    return {"sent": sent, "publish_per_s": sent / dt if dt else float("nan"), "received": got[0],
            "deliver_per_s": deliver, "lost": sent - got[0], "busy": busy,
            "pub_cpu_per_msg": cpu / sent if sent else float("nan"),
            "sub_cpu_per_msg": (got[4] - got[3]) / (got[0] - 1) if got[0] > 1 else float("nan")}


def demo_params(node):
    """``node``'s ros__parameters in the demo's params file config/twin.yaml."""
    import yaml

    return yaml.safe_load((REPO / "config" / "twin.yaml").read_text()).get(node, {}).get("ros__parameters", {})


def demo_model() -> str:
    """sim_node's model in the demo's params file config/twin.yaml (the benchmark measures what the demo runs)."""
    import yaml

    return yaml.safe_load((REPO / "config" / "twin.yaml").read_text())["sim_node"]["ros__parameters"]["model"]



def measure_window(bench, procs, seconds: float):
    """Spin `seconds`, then (result, CPU % of one core per process, sustained?) of that window.

    The CPU dict has every node and ``bench`` (this process: the subscriber that counts samples)."""
    import psutil

    me = psutil.Process()
    t = me.cpu_times()
    c0, w0, b0 = cpu_sample(procs), time.monotonic(), t.user + t.system
    bench.spin(seconds)
    t = me.cpu_times()
    c1, w1, b1 = cpu_sample(procs), time.monotonic(), t.user + t.system
    r = bench.result()
    sim_cpu = {k: 100.0 * (c1[k] - c0[k]) / (w1 - w0) for k in procs}
    sim_cpu["bench"] = 100.0 * (b1 - b0) / (w1 - w0)
    ok = r.get("lost_inside", 1) == 0 and r.get("lat_p99_ms", 99) <= 10.0 and r.get("blocks", 0) > 0
    return r, sim_cpu, ok

SPACING_MIN_DEG = SPACING_RANGE_DEG[0]   # sim_node's spacing_deg range
RPM_MAX = 10000.0         # crank_publisher's rpm range


def search_ceiling(bench, procs, env, args, need, best, best_block, best_cpu):
    """Highest sustained samples/s: halve sim_node's spacing at ``args.rpm`` (runtime parameter) until a
    step is not sustained or the spacing range ends; then three geometric bisections between the last
    sustained and the first failed spacing (steps of 2^(1/2), 2^(1/4), 2^(1/8): the ceiling to within 9 %);
    past the finest spacing, double the engine speed (crank restarted) up to the crank's range.
    Returns ((spacing, samples/s, rpm), mean block size there)."""
    print(f"\n== highest sustainable speed x resolution ({args.rpm:g} rpm, finer spacing, {args.search:g} s each) ==")
    best = (best[0], best[1], args.rpm)

    current = [args.spacing]

    def step(sp, rpm):
        nonlocal best, best_block
        if sp != current[0]:
            set_spacing(bench, sp)
            current[0] = sp
            bench.spin(1.0)
        bench.phase(sp)
        r, cpu, ok = measure_window(bench, procs, args.search)
        print(f"{rpm:g} rpm at {sp:.6g} deg: {r.get('samples_per_s', 0):.0f} samples/s in blocks of "
              f"{r.get('mean_block', 0):.0f}, lost {r.get('lost_inside')}, p99 {r.get('lat_p99_ms', float('nan')):.1f} ms, "
              f"CPU % {fmt_cpu(cpu)} -> {'sustained' if ok else 'NOT sustained'}", flush=True)
        if ok and r["samples_per_s"] > best[1]:
            best, best_block = (sp, r["samples_per_s"], rpm), r["mean_block"]
            best_cpu.clear()
            best_cpu.update(cpu)
        return ok

    sp_ok, sp_bad = args.spacing, None
    sp = args.spacing / 2
    while sp >= SPACING_MIN_DEG * (1 - 1e-9):
        if not step(sp, args.rpm):
            sp_bad = sp
            break
        sp_ok, sp = sp, sp / 2
    if sp_bad is not None:
        for _ in range(3):
            # a whole number of samples per revolution (the Stepper's periodic tables; others are slower)
            mid = 360.0 / round(360.0 / math.sqrt(sp_ok * sp_bad))
            if step(mid, args.rpm):
                sp_ok = mid
            else:
                sp_bad = mid
        return best, best_block
    # every spacing sustained down to the range's end: raise the engine speed (x2, then three
    # geometric bisections like the spacing's)
    def at_rpm(rpm):
        stop(procs.pop("crank_publisher"))
        procs["crank_publisher"] = spawn("crank_publisher", env, {
            "profile": "constant", "rpm": rpm, "duration": 3 * args.search + 30, "wait_for_subscribers": need,
            "readings_per_message": args.batch})
        bench.spin(20, until=lambda: len(bench.blocks) > 0)
        bench.spin(1.5)
        return step(sp_ok, rpm)

    rpm_ok, rpm_bad = args.rpm, None
    while rpm_ok < RPM_MAX:
        rpm = float(min(2 * rpm_ok, RPM_MAX))
        if not at_rpm(rpm):
            rpm_bad = rpm
            break
        rpm_ok = rpm
    if rpm_bad is not None:
        for _ in range(3):
            mid = float(round(math.sqrt(rpm_ok * rpm_bad)))
            if at_rpm(mid):
                rpm_ok = mid
            else:
                rpm_bad = mid
    return best, best_block


def fmt_cpu(cpu: dict) -> str:
    return ", ".join(f"{k.replace('_node', '').replace('_publisher', '')} {v:.0f}" for k, v in cpu.items())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=60.0, help="main run [s] (default 60)")
    ap.add_argument("--rpm", type=float, default=2100.0, help="engine speed [rpm]")
    ap.add_argument("--spacing", type=float, default=0.25, help="sample spacing [cam deg]")
    ap.add_argument("--search", type=float, default=5.0, help="seconds per step of the finer-spacing search (0: skip)")
    ap.add_argument("--raw", type=float, default=5.0, help="seconds of each raw rclpy rate run (0: skip)")
    ap.add_argument("--no-monitor", action="store_true", help="run without monitor_node")
    ap.add_argument("--composed", action="store_true",
                    help="sim_node and monitor_node in one process (twin_node, as `demo --composed`)")
    ap.add_argument("--block-max", type=int, default=None,
                    help="sim_node's block_max_samples (default: the node's own)")
    ap.add_argument("--model", default=None, choices=("1dof", "2dof", "ohc"),
                    help="sim_node's dynamics model (default: the demo's, config/twin.yaml)")
    ap.add_argument("--readings-per-message", dest="batch", type=int, default=None, metavar="N",
                    help="crank_publisher's readings_per_message (default: the demo's, config/twin.yaml; "
                         "1 = crank_angle, one JointState a reading)")
    ap.add_argument("--record", action="store_true",
                    help="also run recorder_node (a bag of every contract topic, in a temporary folder)")
    ap.add_argument("--record-in-process", action="store_true",
                    help="with --composed --record: the recorder inside twin_node (twin_node --record: fed the "
                         "crank batches and blocks as bytes, no DDS hop), as `demo --composed` records")
    ap.add_argument("--publish-every", type=int, default=0, metavar="N",
                    help="sim_node's publish_every_messages (default: the node's own, 1 standalone, 2 in twin_node)")
    ap.add_argument("--alarm", action="store_true",
                    help=f"weaken the valve spring (sim_node set: {ALARM_SET}) so that the valve floats "
                         "in every cycle at the rated speed, and time each float alarm: its last sample's "
                         "crank stamp -> the event received (valvetrain/events)")
    ap.add_argument("--cpu-quota", type=float, default=0.0, metavar="F",
                    help="after the warm-up, hold the twin's processes together to F of one core (a Linux "
                         "cgroup CPU quota, 10 ms period; needs root): F = 0.25 asks whether the twin fits in "
                         "one core of a machine 4x slower in Python (issue 17)")
    ap.add_argument("--quota-period-ms", type=float, default=10.0, metavar="MS",
                    help="the quota's period (default 10): the group waits for the next period once it has used "
                         "F of one, so a burst stalls up to (1 - F) periods; the kernel's least quota is 1 ms, so "
                         "4 ms is the shortest at F = 0.25, the closer likeness of a slow core (10 ms: harsher)")
    ap.add_argument("--burners", type=int, default=0, metavar="N",
                    help="N CPU burners beside the twin for the whole run (a busy bench PC; benchmarks/_load.py)")
    args = ap.parse_args(argv)
    args.model = args.model or demo_model()
    args.batch = args.batch or int(demo_params("crank_publisher").get("readings_per_message", 1))
    crank_topic = "crank_readings" if args.batch > 1 else "crank_angle"

    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(random.SystemRandom().randint(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    os.environ.update(ROS_DOMAIN_ID=env["ROS_DOMAIN_ID"], ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    from _load import start_burners, stop_burners

    burners = start_burners(args.burners) if args.burners else []
    try:
        return _run(args, crank_topic, env)
    finally:
        stop_burners(burners)


def _run(args, crank_topic, env):
    bench = Bench()
    procs = {}
    quota = None
    total = args.duration + (14 * (args.search + 3) if args.search else 0) + 30
    try:
        sim_params = {"spacing_deg": args.spacing, "model": args.model}
        if args.block_max:
            sim_params["block_max_samples"] = args.block_max
        if args.alarm:
            sim_params["set"] = [ALARM_SET]
        if args.publish_every:
            sim_params["publish_every_messages"] = args.publish_every
        composed = args.composed and not args.no_monitor
        in_process = bool(composed and args.record and args.record_in_process)
        tmp = None
        if args.record:
            import tempfile

            tmp = tempfile.mkdtemp(prefix="bench_e2e_")
        if in_process:                     # the recorder inside twin_node (twin_node --record)
            procs["twin_node"] = spawn("twin_node", env, {**sim_params, "output": str(Path(tmp) / "bag")},
                                       head=["--record"])
        elif composed:
            procs["twin_node"] = spawn("twin_node", env, sim_params)
        else:
            procs["sim_node"] = spawn("sim_node", env, sim_params)
        if not args.no_monitor and not composed:
            procs["monitor_node"] = spawn("monitor_node", env, {})
        need = 2                          # crank subscribers: sim_node and this process (+ the recorder)
        dds_recorder = bool(args.record and not in_process)
        if dds_recorder:
            procs["recorder_node"] = spawn("recorder_node", env, {"output": str(Path(tmp) / "bag")})
            need += 1
        bench.spin(90, until=lambda: bench.node.count_subscribers(crank_topic) >= need
                   and bench.node.count_publishers("valvetrain/samples") >= 1
                   and bench.node.count_subscribers("valvetrain/samples") >= 1 + (not args.no_monitor and not composed)
                   + dds_recorder)
        procs["crank_publisher"] = spawn("crank_publisher", env, {
            "profile": "constant", "rpm": args.rpm, "duration": total, "wait_for_subscribers": need,
            "readings_per_message": args.batch})
        bench.phase(args.spacing)
        bench.spin(30, until=lambda: len(bench.blocks) > 10)
        time.sleep(0)  # warm: drop the start-up
        bench.spin(2.0)
        quota = CpuQuota.start(args.cpu_quota, [p.pid for p in procs.values()],
                               int(round(args.quota_period_ms * 1000))) if args.cpu_quota else None
        if quota is not None:
            bench.spin(2.0)           # settle into the quota before measuring
        bench.phase(args.spacing)
        c0, w0 = cpu_sample(procs), time.monotonic()
        t0 = quota.stat() if quota is not None else {}
        bench.spin(args.duration)
        c1, w1 = cpu_sample(procs), time.monotonic()
        if quota is not None:
            t1 = quota.stat()
            n = t1.get("nr_periods", 0) - t0.get("nr_periods", 0)
            thr = t1.get("nr_throttled", 0) - t0.get("nr_throttled", 0)
            thr_s = (t1.get("throttled_usec", 0) - t0.get("throttled_usec", 0)) / 1e6
            print(f"cpu quota: the twin's processes held to {args.cpu_quota:g} of one core ({quota.path}); "
                  f"throttled in {thr} of {n} periods of {quota.period_us / 1000:g} ms ({thr_s:.2f} s throttled in all)")
        main_res = bench.result()
        cpu = {k: 100.0 * (c1[k] - c0[k]) / (w1 - w0) for k in procs}
        import psutil

        me = psutil.Process().cpu_times()
        print(f"\n== end to end: {args.rpm:g} rpm engine, {args.spacing:g} cam deg, {args.duration:g} s, "
              f"sim_node model {args.model} (monitor {'off' if args.no_monitor else 'on'}"
              f"{', composed with sim_node in twin_node' if composed else ''}, recorder "
              f"{'on' if args.record else 'off'}), crank 1 kHz on {crank_topic}"
              + (f", {args.batch} readings a message" if args.batch > 1 else "")
              + (f", {args.burners} CPU burner(s) beside" if args.burners else "") + " ==")
        print(f"samples {main_res.get('samples')} in {main_res.get('blocks')} blocks "
              f"(mean {main_res.get('mean_block', 0):.1f}/block), {main_res.get('samples_per_s', 0):.0f} samples/s")
        print(f"samples lost: {main_res.get('lost_inside')} inside the stream ({main_res.get('gaps')} gaps), "
              f"{main_res.get('not_produced_at_end')} still in flight at the window's end (sim_node's open block, not lost)")
        print(f"latency crank stamp -> block received: p50 {main_res.get('lat_p50_ms', 0):.2f} ms, "
              f"p99 {main_res.get('lat_p99_ms', 0):.2f} ms, max {main_res.get('lat_max_ms', 0):.1f} ms (target p99 <= 10)")
        ep = main_res.get("late_episodes") or []
        print(f"  late episodes (blocks above 20 ms, 0.2 s apart at most): {len(ep)}"
              + (": " + ", ".join(f"at {a:g} s {k} blocks worst {m:g} ms" for a, k, m in ep[:12]) if ep else "")
              + (" ..." if len(ep) > 12 else ""))
        if args.alarm:
            print(f"alarm latency float's last sample -> event received: {main_res.get('alarms')} float events"
                  + (f", p50 {main_res['alarm_p50_ms']:.2f} ms, p99 {main_res['alarm_p99_ms']:.2f} ms, "
                     f"max {main_res['alarm_max_ms']:.1f} ms" if main_res.get("alarms") else " (none received)"))
        print(f"  from the block's first sample (the crank's batch of {args.batch} and the block's "
              f"messages waited for): p50 {main_res.get('lat_first_p50_ms', 0):.2f} ms, "
              f"p99 {main_res.get('lat_first_p99_ms', 0):.2f} ms")
        print("CPU per node [% of one core]: " + ", ".join(f"{k} {v:.0f}" for k, v in cpu.items())
              + f" (bench subscriber process, whole life: {me.user + me.system:.1f} s CPU)")
        print(f"CPU of the twin's processes together: {sum(cpu.values()):.0f} % of one core (target <= 100, "
              f"the machine has {os.cpu_count()} cores)")
        print(f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} (other work shares them)")

        best = (args.spacing, main_res.get("samples_per_s", 0.0), args.rpm) if (
            main_res.get("lost_inside") == 0 and main_res.get("lat_p99_ms", 99) <= 10) else (None, 0.0, args.rpm)
        best_block = main_res.get("mean_block", 64)
        best_cpu: dict = {}   # CPU % of one core per process at the highest sustained step
        if args.search > 0:
            best, best_block = search_ceiling(bench, procs, env, args, need, best, best_block, best_cpu)
        if args.search > 0 and best[0] is not None:
            sp_b, sps_b, rpm_b = best
            # speed x resolution in engine rpm per cam degree of spacing
            print(f"highest sustained: {sps_b:.0f} samples/s = {rpm_b:g} rpm at {sp_b:.6g} deg "
                  f"(equivalent {rpm_b * args.spacing / sp_b:.0f} rpm at {args.spacing:g} deg), blocks of {best_block:.0f}")
        mean_block = int(round(main_res.get("mean_block", 64)))
        sizes = [mean_block] + ([int(round(best_block))] if args.search > 0 and int(round(best_block)) != mean_block
                                else [])
        twin_cpu = sum(cpu.values())
    finally:
        stop(*procs.values())
        if quota is not None:
            quota.remove()
    if args.raw > 0:
        print(f"\n== raw rclpy, same run, same QoS and executor ({args.raw:g} s each) ==")
        raws = {}
        crank_kind = ("jointstate", 1) if args.batch == 1 else ("block", max(1, round(args.batch * 3 / N_CHANNELS)))
        for kind, n in [("block", n) for n in sizes] + [("jointstate", 1)] + ([crank_kind] if args.batch > 1 else []):
            r = raw_rate(bench, env, kind, n, args.raw)
            raws[(kind, n)] = r
            per = n if kind == "block" else 1
            if args.batch > 1 and (kind, n) == crank_kind and n not in sizes:
                print(f"crank batch ({n} x {N_CHANNELS} doubles, the size of {args.batch} readings): publish "
                      f"{r['publish_per_s']:.0f} msg/s, deliver {r['deliver_per_s']:.0f} msg/s, lost {r['lost']} of "
                      f"{r['sent']}")
                continue
            print(f"{kind} ({n} x {N_CHANNELS} doubles)" if kind == "block" else "JointState (crank message)",
                  f": publish {r['publish_per_s']:.0f} msg/s, deliver {r['deliver_per_s']:.0f} msg/s "
                  f"({r['deliver_per_s'] * per:.0f} samples/s), lost {r['lost']} of {r['sent']}, "
                  f"{r['busy']} publish calls refused (reliable history full)")
            if kind == "block" and n == mean_block:
                print(f"  twin at {args.rpm:g} rpm / {args.spacing:g} deg sends {main_res.get('blocks', 0) / args.duration:.0f}"
                      f" msg/s of this size ({100 * main_res.get('blocks', 0) / args.duration / r['deliver_per_s']:.1f} % "
                      f"of the raw deliver rate)")
            if kind == "block" and best[1] > 0 and (n != mean_block or len(sizes) == 1):
                raw_sps = r["deliver_per_s"] * per
                print(f"  raw deliverable samples/s at this size / twin's highest sustained samples/s = "
                      f"{raw_sps / best[1]:.2f} (target <= 2)")
                print(f"  raw CPU per sample: publisher {1e9 * r['pub_cpu_per_msg'] / n:.1f} ns, "
                      f"subscriber {1e9 * r['sub_cpu_per_msg'] / n:.1f} ns")
                if best_cpu:
                    per_sample = {k: 1e7 * v / best[1] for k, v in best_cpu.items() if k != "crank_publisher"}
                    fixed = best_cpu.get("crank_publisher", 0.0) / 100.0   # cores, independent of the rate
                    cores = os.cpu_count() or 1
                    cap = (cores - fixed) / (1e-9 * sum(per_sample.values()))
                    print("  twin CPU per sample at its highest sustained point: "
                          + ", ".join(f"{k} {v:.1f} ns" for k, v in per_sample.items())
                          + f" (+ crank_publisher {100 * fixed:.0f} % of a core at any rate)")
                    print(f"  -> on {cores} cores at 100 % CPU the twin carries at most {cap:.0f} samples/s: "
                          f"raw / that = {raw_sps / cap:.2f}, the smallest ratio reachable on this machine")
        # the twin's DDS messages at raw rclpy's CPU per message: the messaging floor under its CPU
        rb, rc = raws.get(("block", mean_block)), raws.get(crank_kind)
        if rb and rc:
            n_crank_subs = 1 + bool(args.record)                         # sim_node (+ the recorder)
            n_block_subs = (not args.no_monitor) + bool(args.record)      # monitor (+ the recorder)
            crank_ps = 1000.0 / args.batch
            blocks_ps = main_res.get("blocks", 0) / args.duration
            floor = 100.0 * (crank_ps * (rc["pub_cpu_per_msg"] + n_crank_subs * rc["sub_cpu_per_msg"])
                             + blocks_ps * (rb["pub_cpu_per_msg"] + n_block_subs * rb["sub_cpu_per_msg"]))
            print(f"raw rclpy cost per message, same run: crank message publish {1e6 * rc['pub_cpu_per_msg']:.0f} µs + "
                  f"take {1e6 * rc['sub_cpu_per_msg']:.0f} µs CPU; block of {mean_block} publish "
                  f"{1e6 * rb['pub_cpu_per_msg']:.0f} µs + take {1e6 * rb['sub_cpu_per_msg']:.0f} µs")
            print(f"  the twin's {crank_ps:.0f} crank messages/s to {n_crank_subs} and {blocks_ps:.0f} blocks/s to "
                  f"{n_block_subs} subscriber(s) at that cost: {floor:.0f} % of one core, of the twin's "
                  f"{twin_cpu:.0f} % (twin / raw messaging = {twin_cpu / floor:.1f})")
    bench.node.destroy_node()


if __name__ == "__main__":
    main()
