"""Soak of the whole twin at a high time scale (issue 6 §3): memory, lost samples, verdicts.

    .venv/bin/python benchmarks/bench_soak.py [--hours 1.0] [--time-scale 50] [--spacing 1.0]
                                              [--period 60] [--low 700] [--high 2700] [--record]
                                              [--rate 500] [--readings-per-message 5]
                                              [--reference-cycles 6] [--out DIR]

crank_publisher (up/down sweep ``--low`` → ``--high`` → ``--low`` every ``--period`` s of engine
time, repeated for ``--hours`` of engine running, ``time_scale`` ``--time-scale`` with ``/clock``) →
sim_node → monitor_node (+ the recorder with ``--record``), each its own process on an isolated
localhost domain (the ``config/twin.yaml`` settings of the demo, spacing ``--spacing`` cam deg).
This process subscribes to ``valvetrain/samples``, ``valvetrain/events`` and ``diagnostics`` and

* checks **sample continuity** block by block: every cam-angle step of the spacing present, in
  order (a missing step, a step back or a resync counts; nothing is kept in memory);
* samples the **RSS of every node** (psutil) once per wall second; the growth after warm-up
  (the first 20 % of the run) is the largest RSS after warm-up minus the RSS at its end;
* collects the monitor's **verdicts per sweep cycle**: events per kind, the lowest engine speed of
  a float, the diagnostics levels seen; they are compared with a short reference run of
  ``--reference-cycles`` cycles at the same settings, made first.

All processes are stopped with SIGINT at the end (exit codes reported). ``run_soak`` is also the
body of test/test_soak.py (short form in CI, full form marked slow). Figures depend on the machine
and on what else runs on it; the output says what it saw.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from valvetrain_twin.contract import CHANNEL_INDEX  # noqa: E402
from valvetrain_twin.demo import ros_value  # noqa: E402
from valvetrain_twin.units import DEG  # noqa: E402

TH = CHANNEL_INDEX["cam_angle"]
TT = CHANNEL_INDEX["time"]
NODES = ("sim_node", "monitor_node", "crank_publisher", "recorder")


@dataclass
class SoakResult:
    engine_s: float                     # engine time covered by the samples [s]
    wall_s: float                       # wall time of the crank's run [s]
    samples: int
    blocks: int
    lost_samples: int                   # cam-angle steps missing inside the stream
    backwards: int                      # blocks starting at or before the previous block's end
    resyncs: int                        # discontinuities of any kind
    expected_samples: int               # grid points between the first and the last sample
    cycles: list[dict]                  # per sweep cycle: events per kind, float onset speed, levels
    rss_mb: dict[str, list[tuple[float, float]]]   # node -> [(engine s, RSS MB)]
    growth_mb: dict[str, float]         # node -> RSS growth after warm-up [MB]
    exit_codes: dict[str, int]
    sim_faults: dict[str, str] = field(default_factory=dict)
    monitor_levels: dict[str, int] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = dict(self.__dict__)
        d["rss_mb"] = {k: [(round(a, 1), round(b, 2)) for a, b in v] for k, v in self.rss_mb.items()}
        return d


class _Stream:
    """The test's subscriber: continuity of the samples, events and levels per cycle (O(1) memory per block)."""

    def __init__(self, node, spacing_rad: float, period_s: float):
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float64MultiArray, String

        from valvetrain_twin.ros.common import qos_profile

        self.sp = spacing_rad
        self.period = period_s
        self.t0: float | None = None       # first sample time = the crank's start epoch (+ one reading)
        self.last_th: float | None = None
        self.last_t = math.nan
        self.samples = self.blocks = self.lost = self.backwards = self.resyncs = 0
        self.first_th = math.nan
        self.segments_expected = 0
        self._seg_first = math.nan
        self.cycles: dict[int, dict] = {}
        self.sim_faults: dict[str, str] = {}
        self.levels: dict[str, int] = {}
        node.create_subscription(Float64MultiArray, "valvetrain/samples", self._on_samples, qos_profile("samples"))
        node.create_subscription(String, "valvetrain/events", self._on_event, qos_profile("events"))
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos_profile("diagnostics"))

    def _cycle(self, t: float) -> dict:
        k = int(math.floor((t - (self.t0 or t)) / self.period)) if math.isfinite(t) else -1
        c = self.cycles.get(k)
        if c is None:
            c = self.cycles[k] = {"cycle": k, "events": {}, "float_min_rpm": math.nan, "float_max_rpm": math.nan,
                                  "levels": set()}
        return c

    def _on_samples(self, msg) -> None:
        d = msg.layout.dim
        n, c = int(d[0].size), int(d[1].size)
        if n == 0:
            return
        a = np.frombuffer(msg.data, dtype=np.float64, count=n * c).reshape(n, c)
        th = a[:, TH]
        if self.t0 is None:
            self.t0 = float(a[0, TT])
            self.first_th = self._seg_first = float(th[0])
        steps = np.diff(th) / self.sp
        if self.last_th is not None:
            s0 = (th[0] - self.last_th) / self.sp
            steps = np.concatenate(([s0], steps))
        bad = np.abs(steps - 1.0) > 1e-6
        if bad.any():
            for s in steps[bad]:
                if s <= 0:
                    self.backwards += 1
                else:
                    self.lost += int(round(s)) - 1
                self.resyncs += 1
        self.last_th = float(th[-1])
        self.last_t = float(a[-1, TT])
        self.samples += n
        self.blocks += 1

    def _on_event(self, msg) -> None:
        try:
            ev = json.loads(msg.data)
        except ValueError:
            return
        c = self._cycle(float(ev.get("time_start_s", math.nan)))
        k = str(ev.get("kind"))
        c["events"][k] = c["events"].get(k, 0) + 1
        if k == "float" and ev.get("speed_rpm") is not None:
            c["float_min_rpm"] = float(np.fmin(c["float_min_rpm"], ev["speed_rpm"]))
            c["float_max_rpm"] = float(np.fmax(c["float_max_rpm"], ev["speed_rpm"]))

    def _on_diag(self, msg) -> None:
        from valvetrain_twin.ros.common import level_name

        for st in msg.status:
            lvl = level_name(st.level)
            if "valvetrain monitor" in st.name:
                self.levels[lvl] = self.levels.get(lvl, 0) + 1
                if self.t0 is not None and lvl != "STALE":
                    self._cycle(self.last_t)["levels"].add(lvl)
            elif st.name == "sim_node: crank input":
                self.sim_faults = {kv.key: kv.value for kv in st.values if kv.key.endswith("_count")}


def _spawn(module: str, params: dict, env: dict, log: Path, params_file: Path | None = None) -> subprocess.Popen:
    argv = [sys.executable, "-m", f"valvetrain_twin.ros.{module}", "--ros-args"]
    if params_file is not None:
        argv += ["--params-file", str(params_file)]
    for k, v in params.items():
        argv += ["-p", f"{k}:={ros_value(v)}"]
    return subprocess.Popen(argv, env=env, stdout=open(log, "wb"), stderr=subprocess.STDOUT)  # noqa: SIM115


def _stop(p: subprocess.Popen, grace: float = 20.0) -> int:
    if p.poll() is None:
        p.send_signal(signal.SIGINT)
        try:
            p.wait(grace)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(10)
    return p.returncode


def soak_env(domain_id: int | None = None) -> dict:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain_id if domain_id is not None else random.SystemRandom().randint(1, 100)),
               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1", RCUTILS_COLORIZED_OUTPUT="0")
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    return env


def _warmup_index(v: list, engine_s: float) -> int:
    """First RSS sample after ``engine_s`` of engine time (1 .. len - 1). Warm-up by engine time: the first
    samples are taken while the crank starts (engine time 0), and sim_node's propagator cache (up to
    64 MB for ohc) fills in the first sweep."""
    k = next((i for i, (e, _) in enumerate(v) if e >= engine_s), len(v) - 1)
    return min(max(1, k), len(v) - 1)


def run_soak(engine_s: float, time_scale: float, out_dir: Path, env: dict, spacing_deg: float = 1.0,
             period_s: float = 60.0, low_rpm: float = 700.0, high_rpm: float = 2700.0, rate_hz: float = 500.0,
             readings_per_message: int = 5, record: bool = False, rss_period_s: float = 1.0, warmup_fraction: float = 0.2,
             printer=print) -> SoakResult:
    """One soak run (see module docstring); ``engine_s`` is rounded up to whole sweep cycles."""
    import psutil
    import rclpy
    from rclpy.context import Context

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    env = {**env, "ROS_LOG_DIR": str(out_dir / "ros_log")}
    cycles = max(1, int(math.ceil(engine_s / period_s - 1e-9)))
    duration = cycles * period_s
    twin = REPO / "config" / "twin.yaml"
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    node = rclpy.create_node("soak_probe", context=ctx)
    try:
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor(context=ctx)
    except ImportError:
        from rclpy.executors import SingleThreadedExecutor

        ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stream = _Stream(node, spacing_deg * DEG, period_s)
    procs: dict[str, subprocess.Popen] = {}
    rss: dict[str, list[tuple[float, float]]] = {}
    stop_rss = threading.Event()
    codes: dict[str, int] = {}
    t_wall = math.nan
    try:
        # sim_node: stamps are engine time, so a wall hiccup of the crank is time_scale x longer there
        procs["sim_node"] = _spawn("sim_node", {"spacing_deg": float(spacing_deg), "gap_s": 30.0}, env,
                                   out_dir / "sim_node.log", twin)
        procs["monitor_node"] = _spawn("monitor_node", {}, env, out_dir / "monitor_node.log", twin)
        if record:
            procs["recorder"] = _spawn("recorder_node", {"output": str(out_dir / "bag"), "compression": "zstd"},
                                       env, out_dir / "recorder.log")
        need = 2 + (1 if record else 0)   # samples subscribers: monitor, us (+ recorder)
        need_crank = 1 + (1 if record else 0)   # crank subscribers: sim (+ recorder)
        batch = int(readings_per_message)
        crank_topic = "crank_readings" if batch > 1 else "crank_angle"
        end = time.monotonic() + 90.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.1)
            for n, p in procs.items():
                if p.poll() is not None:
                    raise RuntimeError(f"{n} exited with {p.returncode}: {(out_dir / f'{n}.log').read_text()[-2000:]}")
            if node.count_subscribers("valvetrain/samples") >= need and \
                    node.count_subscribers(crank_topic) >= need_crank:
                break
        else:
            raise RuntimeError("sim_node / monitor_node did not come up in 90 s")
        crank = {"profile": "sweep", "low_rpm": float(low_rpm), "high_rpm": float(high_rpm),
                 "period_s": float(period_s), "cycles": cycles, "duration": float(duration),
                 "time_scale": float(time_scale), "rate_hz": float(rate_hz), "wait_for_subscribers": need_crank,
                 "readings_per_message": batch,
                 "wait_timeout_s": 60.0}
        procs["crank_publisher"] = _spawn("crank_publisher", crank, env, out_dir / "crank_publisher.log")
        ps = {n: psutil.Process(p.pid) for n, p in procs.items()}

        def sample_rss():
            while not stop_rss.wait(rss_period_s):
                e = (stream.last_t - stream.t0) if stream.t0 is not None else 0.0
                for n, pp in ps.items():
                    try:
                        r = pp.memory_info().rss
                    except psutil.Error:
                        continue
                    if r > 0:  # 0: the process has exited (a zombie until reaped), e.g. the crank at its end
                        rss.setdefault(n, []).append((e, r / 2**20))

        th = threading.Thread(target=sample_rss, daemon=True)
        th.start()
        t0 = time.monotonic()
        wall = duration / time_scale
        next_print = t0 + 10.0
        limit = t0 + wall + 120.0
        while procs["crank_publisher"].poll() is None and time.monotonic() < limit:
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() >= next_print:
                next_print += 10.0
                e = (stream.last_t - stream.t0) if stream.t0 is not None else 0.0
                mem = ", ".join(f"{n} {v[-1][1]:.0f}" for n, v in rss.items() if v)
                printer(f"  soak: {e / 3600:.3f} h engine, {stream.samples} samples, {stream.lost} lost; RSS MB {mem}")
            for n, p in procs.items():
                if n != "crank_publisher" and p.poll() is not None:
                    raise RuntimeError(f"{n} died with {p.returncode}: {(out_dir / f'{n}.log').read_text()[-2000:]}")
        t_wall = time.monotonic() - t0
        # the last blocks and events: sim_node may still be working through the crank's backlog (at x50 on
        # a loaded machine it was 165 engine s = 3.3 s wall behind when the crank ended, and a fixed 3 s
        # drain cut the run short): wait until the stream reaches the end or stops growing for 3 s
        end_cap = time.monotonic() + 120.0
        seen, quiet_since = stream.samples, time.monotonic()
        while time.monotonic() < end_cap:
            ex.spin_once(timeout_sec=0.05)
            if stream.samples != seen:
                seen, quiet_since = stream.samples, time.monotonic()
            reached = stream.t0 is not None and stream.last_t - stream.t0 >= 0.99 * duration
            if time.monotonic() - quiet_since >= (1.0 if reached else 3.0):
                break
    finally:
        stop_rss.set()
        for n in ("crank_publisher", "sim_node", "monitor_node", "recorder"):
            if n in procs:
                codes[n] = _stop(procs[n])
        try:
            ex.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    growth = {}
    for n, v in rss.items():
        if len(v) < 3:
            continue
        k0 = _warmup_index(v, warmup_fraction * duration)
        base = v[k0 - 1][1]
        growth[n] = max(b for _, b in v[k0:]) - base
    engine = (stream.last_t - stream.t0) if stream.t0 is not None else 0.0
    expected = int(round((stream.last_th - stream.first_th) / (spacing_deg * DEG))) + 1 if stream.samples else 0
    cyc = []
    for k in sorted(stream.cycles):
        if 0 <= k < cycles:
            c = dict(stream.cycles[k])
            c["levels"] = sorted(c["levels"])
            cyc.append(c)
    return SoakResult(engine_s=engine, wall_s=t_wall, samples=stream.samples, blocks=stream.blocks,
                      lost_samples=stream.lost, backwards=stream.backwards, resyncs=stream.resyncs,
                      expected_samples=expected, cycles=cyc, rss_mb=rss, growth_mb=growth, exit_codes=codes,
                      sim_faults=stream.sim_faults, monitor_levels=stream.levels)


METRICS = ("float", "bounce", "resonance", "float_min_rpm")


def _metric(c: dict, m: str) -> float:
    return float(c["float_min_rpm"]) if m == "float_min_rpm" else float(c["events"].get(m, 0))


def verdict_stats(cycles: list[dict]) -> dict[str, tuple[float, float, int]]:
    """metric -> (mean, std, n) over the cycles (events per kind per cycle, float onset speed)."""
    out = {}
    for m in METRICS:
        v = np.array([_metric(c, m) for c in cycles])
        v = v[np.isfinite(v)]
        out[m] = (float(v.mean()) if v.size else math.nan, float(v.std(ddof=1)) if v.size > 1 else 0.0, int(v.size))
    return out


def compare_verdicts(ref: list[dict], soak: list[dict], floors: dict | None = None) -> list[str]:
    """Differences between the monitor's verdicts in a soak and in a short reference run (empty = unchanged).

    Every soak cycle must show the same kinds of events and the same monitor levels as the reference
    cycles. The verdict figures of a cycle (events per kind, float onset speed) scatter from cycle to
    cycle (the onset falls on one revolution or the next: ±30 rpm, bimodal), so the means are
    compared, not single cycles: the mean over the **last quarter** of the soak must match the
    reference mean within 3 standard errors of the difference plus a floor (2 events, 20 rpm)."""
    floors = {"float": 2.0, "bounce": 2.0, "resonance": 2.0, "float_min_rpm": 20.0, **(floors or {})}
    if not ref or not soak:
        return ["no cycles to compare"]
    diffs = []
    kinds = set().union(*(c["events"] for c in ref))
    levels = set().union(*(set(c["levels"]) for c in ref))
    for c in soak:
        if set(c["events"]) != kinds:
            diffs.append(f"cycle {c['cycle']}: event kinds {sorted(c['events'])} vs reference {sorted(kinds)}")
        if set(c["levels"]) != levels:
            diffs.append(f"cycle {c['cycle']}: monitor levels {sorted(c['levels'])} vs reference {sorted(levels)}")
    late = soak[len(soak) - max(1, len(soak) // 4):]
    sr, sl = verdict_stats(ref), verdict_stats(late)
    for m in METRICS:
        (mr, dr, nr), (ml, dl, nl) = sr[m], sl[m]
        if not (nr and nl):
            if nr or nl:
                diffs.append(f"{m}: present in {'reference' if nr else 'soak'} only")
            continue
        tol = 3.0 * math.sqrt(dr ** 2 / nr + dl ** 2 / nl) + floors[m]
        if abs(ml - mr) > tol:
            diffs.append(f"{m}: {ml:.1f} per cycle in the last quarter vs reference {mr:.1f} (tolerance {tol:.1f})")
    return diffs


def summary_lines(res: SoakResult, ref: SoakResult | None, diffs: list[str]) -> list[str]:
    lines = [f"engine time {res.engine_s / 3600:.3f} h ({res.engine_s:.0f} s) in {res.wall_s:.0f} s wall "
             f"(x{res.engine_s / max(res.wall_s, 1e-9):.1f}); {res.samples} samples in {res.blocks} blocks; "
             f"lost {res.lost_samples}, steps back {res.backwards}, discontinuities {res.resyncs}; "
             f"expected {res.expected_samples} (first..last sample)"]
    for n, v in res.rss_mb.items():
        if v:
            lines.append(f"RSS {n}: start {v[0][1]:.1f} MB, after warm-up {v[_warmup_index(v, 0.2 * res.engine_s) - 1][1]:.1f} MB, "
                         f"end {v[-1][1]:.1f} MB, max {max(b for _, b in v):.1f} MB; growth after warm-up "
                         f"{res.growth_mb.get(n, math.nan):.1f} MB ({len(v)} samples)")
    c = res.cycles
    if c:
        kinds = sorted(set().union(*(x["events"] for x in c)))
        for k in kinds:
            ns = [x["events"].get(k, 0) for x in c]
            lines.append(f"{k} events per cycle: mean {np.mean(ns):.1f}, min {min(ns)}, max {max(ns)}")
        f = [x["float_min_rpm"] for x in c if math.isfinite(x["float_min_rpm"])]
        if f:
            lines.append(f"float onset per cycle: {np.mean(f):.0f} rpm (min {min(f):.0f}, max {max(f):.0f}, "
                         f"{len(f)}/{len(c)} cycles)")
        lines.append("monitor levels per cycle: " + ", ".join(sorted({"/".join(x["levels"]) for x in c})))
    if len(c) >= 8:
        q = max(2, len(c) // 4)
        a, b = verdict_stats(c[:q]), verdict_stats(c[-q:])
        lines.append(f"drift, first vs last {q} cycles: " + ", ".join(
            f"{m} {a[m][0]:.1f}±{a[m][1]:.1f} -> {b[m][0]:.1f}±{b[m][1]:.1f}" for m in METRICS))
    if ref is not None:
        st = verdict_stats(ref.cycles)
        lines.append(f"reference run: {len(ref.cycles)} cycle(s): " + ", ".join(
            f"{m} {st[m][0]:.1f}±{st[m][1]:.1f}" for m in METRICS) + "; verdicts " +
                     ("UNCHANGED" if not diffs else f"CHANGED in {len(diffs)} place(s): " + "; ".join(diffs[:5])))
    lines.append(f"sim_node input faults: {', '.join(f'{k}={v}' for k, v in res.sim_faults.items() if v != '0') or 'none'}")
    lines.append(f"exit codes: {res.exit_codes}")
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--hours", type=float, default=1.0, help="engine time of the soak [h] (default 1)")
    ap.add_argument("--time-scale", type=float, default=50.0, help="engine seconds per wall second (default 50)")
    ap.add_argument("--spacing", type=float, default=1.0, help="sample spacing [cam deg] (default 1)")
    ap.add_argument("--period", type=float, default=60.0, help="sweep cycle [s of engine time] (default 60)")
    ap.add_argument("--low", type=float, default=700.0, help="sweep low engine speed [rpm]")
    ap.add_argument("--high", type=float, default=2700.0, help="sweep high engine speed [rpm]")
    ap.add_argument("--rate", type=float, default=500.0, help="crank readings per wall second (default 500)")
    ap.add_argument("--readings-per-message", dest="batch", type=int, default=5,
                    help="crank readings a message (default 5, as the demo; 1 = crank_angle, one a message)")
    ap.add_argument("--record", action="store_true", help="run the recorder too (bag in --out)")
    ap.add_argument("--reference-cycles", type=int, default=6, help="cycles of the short reference run (0: none)")
    ap.add_argument("--out", default=None, help="folder for logs and soak.json (default a temp folder)")
    a = ap.parse_args(argv)
    import tempfile

    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="soak_"))
    env = soak_env()
    kw = dict(time_scale=a.time_scale, spacing_deg=a.spacing, period_s=a.period, low_rpm=a.low, high_rpm=a.high,
              rate_hz=a.rate, readings_per_message=a.batch)
    print(f"soak: {a.hours:g} h engine at x{a.time_scale:g}, sweep {a.low:g}-{a.high:g}-{a.low:g} rpm every "
          f"{a.period:g} s, spacing {a.spacing:g} cam deg, crank {a.rate:g} Hz, record {a.record}; out {out}")
    ref = None
    if a.reference_cycles:
        print(f"reference run: {a.reference_cycles} cycle(s) ...")
        ref = run_soak(a.reference_cycles * a.period, out_dir=out / "reference", env=env, record=a.record, **kw)
        for ln in summary_lines(ref, None, []):
            print("  ref: " + ln)
    print("soak run ...")
    res = run_soak(a.hours * 3600.0, out_dir=out / "soak", env=env, record=a.record, **kw)
    diffs = compare_verdicts(ref.cycles, res.cycles) if ref is not None else []
    print("== soak ==")
    for ln in summary_lines(res, ref, diffs):
        print(ln)
    (out / "soak.json").write_text(json.dumps({"soak": res.to_dict(), "reference": ref.to_dict() if ref else None,
                                               "verdict_diffs": diffs}, indent=1, default=str))
    print(f"figures: {out / 'soak.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
