"""Faults (issue 6 §2) over real DDS between real processes (isolated domain, ``ros_env``).

* SIGINT / SIGTERM: the rows not in test_ros_*.py / test_record_node.py — crank_publisher SIGTERM,
  monitor_node SIGINT (each while traffic flows), the recorder writing a Rerun file (bag closed with
  its summary, ``rerun rrd verify`` passes), and ``valvetrain-twin demo`` itself (exit 0, every node
  stopped with exit 0, the bag complete, ``demo.rrd`` verified, the summary marked interrupted).
  (sim_node both signals: test_ros_sim.py; recorder both + SIGKILL: test_record_node.py.)
* A node killed (SIGKILL) and started again while the others run — sim_node, monitor_node,
  crank_publisher: the twin resumes without a manual step. sim_node resynchronises on the crank (the
  first samples after the restart sit at the crank's angle / 2 at their stamps), the monitor goes
  STALE within 1 s of the samples stopping and back to its verdict when they return, events and
  diagnostics resume after a monitor restart, a restarted encoder (angle back to its start) is a
  jump back that sim_node resynchronises on.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from valvetrain_twin.contract import CHANNEL_INDEX
from valvetrain_twin.units import DEG

pytestmark = pytest.mark.ros
TH, TT = CHANNEL_INDEX["cam_angle"], CHANNEL_INDEX["time"]


# ------------------------------------------------------------------------------ helpers

def _subs(col):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from valvetrain_twin.ros.common import level_name, stamp_to_sec, unpack_block

    blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", lambda m: unpack_block(m)[0])
    crank = col.sub("crank_angle", JointState, "sensor", lambda m: (stamp_to_sec(m.header.stamp), m.position[0]))
    events = col.sub("valvetrain/events", String, "events", lambda m: json.loads(m.data))
    diag = col.sub("/diagnostics", DiagnosticArray, "diagnostics",
                   lambda m: {s.name: (level_name(s.level), s.message, {k.key: k.value for k in s.values})
                              for s in m.status})
    return blocks, crank, events, diag


def _monitor_levels(diag, since: float = -math.inf):
    return [(t, d["monitor_node: valvetrain monitor"][0]) for t, d in diag
            if "monitor_node: valvetrain monitor" in d and t >= since]


def _sim_input(diag):
    return [(t, d["sim_node: crank input"]) for t, d in diag if "sim_node: crank input" in d]


class Twin:
    """crank_publisher (constant speed) -> sim_node -> monitor_node, plus the test's collector."""

    CRANK = {"profile": "constant", "rpm": 2700.0, "duration": 600.0}   # past separation: float events flow

    def __init__(self, env, repo):
        self.env, self.params = env, repo / "config" / "twin.yaml"
        self.col = Collector()
        self.blocks, self.crank_msgs, self.events, self.diag = _subs(self.col)
        self.p: dict[str, subprocess.Popen] = {}

    def start(self, name: str, **extra):
        node = {"sim_node": "sim", "monitor_node": "monitor", "crank_publisher": "crank"}[name]
        params = {**(self.CRANK if name == "crank_publisher" else {}), **extra}
        self.p[name] = spawn(node, self.env, params, params_file=self.params if name != "crank_publisher" else None)
        return self.p[name]

    def up(self, timeout: float = 60.0):
        self.start("sim_node")
        self.start("monitor_node")
        n = self.col.node
        assert self.col.spin(timeout, until=lambda: n.count_subscribers("crank_angle") >= 2
                             and n.count_subscribers("valvetrain/samples") >= 2), self.logs()
        self.start("crank_publisher")
        assert self.spin_until(lambda: self.n_samples() > 5000 and self.events, 60), self.logs()

    def spin_until(self, cond, timeout: float) -> bool:
        return self.col.spin(timeout, until=cond)

    def n_samples(self) -> int:
        return sum(len(b) for _, b in self.blocks)

    def kill(self, name: str) -> float:
        p = self.p[name]
        p.send_signal(signal.SIGKILL)
        p.wait(10)
        return time.time()

    def logs(self) -> str:
        return "\n".join(f"--- {n} (rc {p.poll()}):\n{output(p)[-3000:]}" for n, p in self.p.items())

    def close(self):
        stop(*self.p.values())
        self.col.close()


def _crank_angle_at(crank_msgs, t: np.ndarray) -> np.ndarray:
    """The crank angle at stamps ``t`` from the crank messages received (linear between readings),
    over the stretch of messages after the last jump back (a restarted encoder)."""
    c = np.array([m for _, m in crank_msgs])
    back = np.flatnonzero(np.diff(c[:, 1]) < 0)
    if back.size:
        c = c[back[-1] + 1:]
    return np.interp(t, c[:, 0], c[:, 1], left=np.nan, right=np.nan)


def _check_resynced(twin: Twin, t_after: float, label: str):
    """Samples received after wall time ``t_after``: evenly spaced, finite, and at θ = φ/2 of the crank."""
    later = [b for t, b in twin.blocks if t > t_after]
    assert later, f"{label}: no samples after the restart\n{twin.logs()}"
    a = np.vstack(later)
    assert np.isfinite(a).all()
    np.testing.assert_allclose(np.diff(a[:, TH]), 0.5 * DEG, rtol=1e-9)
    phi = _crank_angle_at(twin.crank_msgs, a[:, TT])
    ok = np.isfinite(phi)
    assert ok.sum() > 100, label
    # the sample angle is the crank's angle at the sample's stamp, halved (to the angle step of a reading)
    assert np.max(np.abs(a[ok, TH] - phi[ok] / 2)) < 2 * DEG, label
    return a


# ------------------------------------------------------------------------------ signals

@pytest.mark.parametrize("node, sig", [("crank", signal.SIGTERM), ("monitor", signal.SIGINT)])
def test_signal_while_traffic_flows_is_a_clean_exit(ros_env, repo, node, sig):
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import pack_block, qos_profile

    col = Collector()
    p = None
    try:
        p = spawn(node, ros_env, {"profile": "constant", "rpm": 1500.0} if node == "crank" else {},
                  params_file=repo / "config" / "monitor_node.yaml" if node == "monitor" else None)
        if node == "crank":
            from sensor_msgs.msg import JointState

            got = col.sub("crank_angle", JointState, "sensor")
            assert col.spin(30, until=lambda: len(got) > 200), output(p)
        else:
            pub = col.node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))
            assert col.spin(30, until=lambda: pub.get_subscription_count() >= 1)
            import _monitor_synth as syn

            rec = syn.recording(4, 2 * math.pi * 10.0)
            for i in range(0, len(rec), 100):
                pub.publish(pack_block(rec[i:i + 100]))
                col.spin(0.002)
        p.send_signal(sig)
        p.wait(20)
        out = output(p)
    finally:
        stop(p)
        col.close()
    assert p.returncode == 0, out
    assert "Traceback" not in out


@pytest.mark.parametrize("sig,writer", [(signal.SIGINT, "thread"), (signal.SIGTERM, "thread"), (signal.SIGINT, "process")])
def test_recorder_with_rerun_file_closes_bag_and_rrd_on_signal(ros_env, tmp_path, sig, writer):
    """Also with the bag and the Rerun view written by the recorder's child process (writer:=process,
    what twin_node --record uses)."""
    from valvetrain_twin.record.bag import BagReader
    from valvetrain_twin.record.rerun_log import rrd_verify

    bag, rrd = tmp_path / "bag", tmp_path / "live.rrd"
    col = Collector()
    rec = crank = sim = None
    try:
        rec = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args",
                                "-p", f"output:={bag}", "-p", "rerun:=file", "-p", f"rerun_rrd:={rrd}",
                                "-p", f"writer:={writer}"],
                               env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        sim = spawn("sim", ros_env)
        n = col.node
        assert col.spin(60, until=lambda: n.count_subscribers("crank_angle") >= 2
                        and n.count_subscribers("valvetrain/samples") >= 1), output(rec) + output(sim)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1500.0, "duration": 2.0,
                                         "wait_for_subscribers": 2})
        assert col.spin(60, until=lambda: crank.poll() is not None)
        col.spin(0.5)
        rec.send_signal(sig)
        rec.wait(30)
        out = output(rec)
    finally:
        stop(crank, sim, rec)
        col.close()
    assert rec.returncode == 0, out
    assert "closed" in out and "Traceback" not in out
    assert ("written by a child process" in out) is (writer == "process"), out
    r = BagReader(bag)
    assert not r.recovered and (bag / "metadata.yaml").is_file()        # closed with summary + metadata
    n_blocks = sum(1 for t, *_ in r.messages() if t.endswith("valvetrain/samples"))
    assert n_blocks > 10
    ok, text = rrd_verify(rrd)
    assert ok, text


def _wait_file(path, timeout: float, proc=None) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if path.exists():
            return
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"process ended early ({proc.returncode}): {proc.stdout.read()}")
        time.sleep(0.1)
    raise AssertionError(f"{path} did not appear in {timeout} s")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_demo_interrupted_stops_everything_and_keeps_bag_and_rrd(ros_env, tmp_path, sig):
    from rosbags.rosbag2 import Reader

    from valvetrain_twin.record.bag import BagReader
    from valvetrain_twin.record.rerun_log import rrd_verify

    out = tmp_path / "run"
    p = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.cli", "demo", "--duration", "60", "--out", str(out),
                          "--domain-id", ros_env["ROS_DOMAIN_ID"]], env=ros_env, stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True)
    try:
        _wait_file(out / "crank_publisher.log", 90, p)       # the crank is started once the others are up
        time.sleep(4.0)                                        # samples, events, bag chunks flowing
        assert p.poll() is None
        t_sig = time.monotonic()
        p.send_signal(sig)
        text, _ = p.communicate(timeout=150)
        t_exit = time.monotonic() - t_sig
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)
    assert p.returncode == 0, text
    assert "Traceback" not in text and "(interrupted)" in text
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True
    assert set(s["exit_codes"]) >= {"sim_node", "monitor_node", "crank_publisher", "recorder"}
    assert all(v == 0 for v in s["exit_codes"].values()), s["exit_codes"]
    assert s["samples"] > 1000 and s["blocks_out_of_order"] == 0
    # the bag: closed with its summary and metadata (rosbags reads it as a complete bag)
    bag = out / "bag"
    with Reader(bag) as r:
        counts = {c.topic: c.msgcount for c in r.connections}
        assert r.message_count > 0
    assert counts.get("/valvetrain/samples", 0) > 10
    br = BagReader(bag)
    assert not br.recovered and not br.warnings
    assert s["extras"]["bag_recovered"] is False and s["extras"]["rrd_verify"] == "ok"
    ok, vtext = rrd_verify(out / "demo.rrd")
    assert ok, vtext
    # every sample the demo heard went to the bag (the recorder stops after the crank and sim_node)
    n_bag = sum(len(m.data) for t, _, _, m in br.messages() if t.endswith("valvetrain/samples")) // 14
    assert n_bag >= 0.99 * s["samples"], (n_bag, s["samples"])
    assert t_exit < 120


# ------------------------------------------------------------------------------ restarts

def test_sim_node_killed_and_restarted_twin_resumes_monitor_stale_then_back(ros_env, repo):
    tw = Twin(ros_env, repo)
    try:
        tw.up()
        assert tw.spin_until(lambda: _monitor_levels(tw.diag) and _monitor_levels(tw.diag)[-1][1] != "STALE", 10)
        verdict = _monitor_levels(tw.diag)[-1][1]
        tw.kill("sim_node")
        t_kill_mono = time.monotonic()
        assert tw.spin_until(lambda: any(lv == "STALE" for _, lv in _monitor_levels(tw.diag, time.time() - 0.05)), 5)
        t_last_block = tw.blocks[-1][0]
        t_stale = min(t for t, lv in _monitor_levels(tw.diag, t_last_block) if lv == "STALE")
        assert t_stale - t_last_block <= 1.0, t_stale - t_last_block          # STALE within 1 s
        assert time.monotonic() - t_kill_mono < 5.0
        t_restart = time.time()
        tw.start("sim_node")
        assert tw.spin_until(lambda: any(t > t_restart for t, _ in tw.blocks) and
                             any(lv != "STALE" for _, lv in _monitor_levels(tw.diag, t_restart)), 90), tw.logs()
        n_ev = len(tw.events)
        assert tw.spin_until(lambda: len(tw.events) > n_ev + 3, 20), "no events after the sim restart"
        tw.col.spin(1.5)
        back = [lv for _, lv in _monitor_levels(tw.diag, t_restart) if lv != "STALE"]
        assert back[-1] == verdict                                               # the same verdict again
        assert _monitor_levels(tw.diag)[-1][1] != "STALE"
        _check_resynced(tw, t_restart, "sim restart")
        for n in ("monitor_node", "crank_publisher"):
            assert tw.p[n].poll() is None, tw.logs()
    finally:
        tw.close()
    assert "Traceback" not in tw.logs()


def test_monitor_node_killed_and_restarted_events_and_diagnostics_resume(ros_env, repo):
    tw = Twin(ros_env, repo)
    try:
        tw.up()
        tw.kill("monitor_node")
        t_restart = time.time()
        tw.col.spin(0.5)
        assert tw.p["sim_node"].poll() is None
        tw.start("monitor_node")
        # wait for what is asserted: a float from the new monitor (its first event may be a resonance)
        assert tw.spin_until(lambda: any(t > t_restart and e["kind"] == "float" for t, e in tw.events) and
                             any(lv in ("OK", "WARN", "ERROR") for _, lv in _monitor_levels(tw.diag, t_restart)),
                             60), tw.logs()
        new = [e for t, e in tw.events if t > t_restart]
        assert any(e["kind"] == "float" for e in new)
        assert all(e["speed_rpm"] == pytest.approx(2700.0, rel=0.02) for e in new)
        # the restarted monitor got the latched derived quantities of the running sim_node again
        tw.col.spin(1.2)
        lv = [d for t, d in tw.diag if t > t_restart and "monitor_node: valvetrain monitor" in d]
        assert "(derived)" in lv[-1]["monitor_node: valvetrain monitor"][2]["Omega [rad/s]"]
    finally:
        tw.close()
    assert "Traceback" not in tw.logs()


def test_crank_publisher_restarted_sim_resyncs_on_the_new_angle(ros_env, repo):
    tw = Twin(ros_env, repo)
    try:
        tw.up()
        th_before = tw.blocks[-1][1][-1, TH]
        tw.kill("crank_publisher")
        tw.col.spin(0.3)
        t_restart = time.time()
        # a new encoder: its angle starts at 0 again. It holds t = 0 until sim and the collector have
        # discovered it, so that a slow DDS discovery on a loaded machine cannot hide the jump back.
        tw.start("crank_publisher", wait_for_subscribers=2)
        assert tw.spin_until(lambda: sum(len(b) for t, b in tw.blocks if t > t_restart) > 3000, 60), tw.logs()
        tw.col.spin(1.5)
        a = _check_resynced(tw, t_restart + 0.2, "crank restart")
        assert a[0, TH] < th_before                        # the stream went back with the encoder
        counts = _sim_input(tw.diag)[-1][1][2]
        assert int(counts["jump_back_count"]) + int(counts["gap_count"]) >= 1, counts
        assert _monitor_levels(tw.diag)[-1][1] in ("OK", "WARN", "ERROR")
        assert tw.p["sim_node"].poll() is None and tw.p["monitor_node"].poll() is None
    finally:
        tw.close()
    assert "Traceback" not in tw.logs()


# ------------------------------------------------------------------------------ a frozen sim_node

@pytest.mark.parametrize("freeze_s", [1.0, 3.0])
def test_sim_node_frozen_catches_up_without_a_hole_restart_or_false_float(ros_env, repo, freeze_s):
    """A bench PC that stops sim_node for a while (SIGSTOP: swapping, a debugger, a GC of another
    program) below the separation speed. After SIGCONT the readings queued in DDS are taken in order:
    the twin catches up to the crank (latency back to milliseconds), every sample is published, in
    cam-angle order, with no hole, no restart and no float. 3 s is longer than the crank's history
    (2000 readings = 2 s at 1 kHz): the oldest second is overwritten in DDS, so sim_node meets one late
    span of about 1 s, shorter than its gap_s (2 s), and integrates through it (counted ``late``)."""
    tw = Twin(ros_env, repo)
    tw.CRANK = {"profile": "constant", "rpm": 1800.0, "duration": 600.0}    # separation ~2600 rpm
    try:
        tw.start("sim_node")
        tw.start("monitor_node")
        n = tw.col.node
        assert tw.col.spin(60, until=lambda: n.count_subscribers("crank_angle") >= 2
                           and n.count_subscribers("valvetrain/samples") >= 2), tw.logs()
        tw.start("crank_publisher")
        assert tw.spin_until(lambda: tw.n_samples() > 5000, 60), tw.logs()
        tw.col.spin(1.0)
        sim = tw.p["sim_node"]
        sim.send_signal(signal.SIGSTOP)
        t_stop = time.time()
        tw.col.spin(freeze_s)
        sim.send_signal(signal.SIGCONT)
        t_cont = time.time()

        def caught_up() -> bool:        # O(1): called after every message the collector takes
            t, a = tw.blocks[-1]
            return t > t_cont and t - a[-1, TT] < 0.1
        if not tw.spin_until(caught_up, 30):
            lag = {}
            for t, b in tw.blocks:
                lag.setdefault(int(t - t_stop), []).append(t - b[-1, TT])
            pytest.fail("sim_node did not catch up after the freeze; lag [s] by second after SIGSTOP: "
                        + ", ".join(f"{k}: {np.median(v):.2f} ({len(v)})" for k, v in sorted(lag.items()) if k >= -2)
                        + "; sim_node's own input_lag_ms by diagnostics: "
                        + ", ".join(f"{t - t_stop:.0f}: {d['sim_node: dynamics'][2].get('input_lag_ms')}"
                                    for t, d in tw.diag if "sim_node: dynamics" in d and t > t_stop - 1)
                        + f"\n{tw.logs()}")
        tw.col.spin(3.0)
        recent = [t - a[-1, TT] for t, a in tw.blocks if t > tw.blocks[-1][0] - 2.0]
        assert max(recent) < 0.5, f"still behind the crank: {max(recent):.3f} s"
        # sim_node measured and reported its own lag: behind by about the freeze, WARN, then back to OK
        dyn = [(t, d["sim_node: dynamics"]) for t, d in tw.diag if "sim_node: dynamics" in d]
        lags = [(t, float(v["input_lag_ms"]) * 1e-3) for t, (lv, msg, v) in dyn if v.get("input_lag_ms") not in (None, "n/a")]
        # behind by the freeze, or by the crank's history (2000 readings = 2 s) when the freeze was longer:
        # the readings older than that were overwritten in DDS
        assert max(lg for _, lg in lags) > 0.7 * min(freeze_s, 2.0), lags[-10:]
        assert any(lv == "WARN" and "behind the crank" in msg for t, (lv, msg, v) in dyn if t > t_cont), dyn[-5:]
        assert dyn[-1][1][0] == "OK" and lags[-1][1] < 0.5, dyn[-1]
        # the monitor says how late its samples came (its alarms were that late), then live again
        mon = [v for _, d in tw.diag for name, (lv, msg, v) in d.items() if name == "monitor_node: valvetrain monitor"]
        lagged = [v["samples lag [ms]"] for v in mon if v.get("samples lag [ms]", "n/a") != "n/a"]
        assert lagged and float(lagged[-1].split()[0]) < 500.0, lagged[-3:]
        assert float(lagged[-1].rsplit("worst ", 1)[1].rstrip(")")) > 700.0 * min(freeze_s, 2.0), lagged[-1]
        # every sample, in order, no hole across the freeze
        a = np.vstack([b for _, b in tw.blocks])
        d = np.diff(a[:, TH])
        sp = float(np.median(d))
        assert np.all(np.abs(d - sp) < 1e-6 * sp), (
            f"a hole or a step back in the cam angle: {np.unique(np.round(d / sp, 3))[:10]}")
        assert a[-1, TT] > t_cont + 2.0
        kinds = [e.get("kind") for t, e in tw.events if t > t_stop - 0.5]
        assert "restart" not in kinds, tw.events
        assert "float" not in [e.get("kind") for _, e in tw.events], tw.events
        if freeze_s > 2.0:       # the overwritten readings: one late span, counted
            late = [float(v.get("late_max_s", "0")) for t, (lv, msg, v) in dyn]
            assert max(late) > 0.5, {k: v for k, v in dyn[-1][1][2].items() if "late" in k or "restart" in k}
        for name, p in tw.p.items():
            assert p.poll() is None, f"{name} ended\n{tw.logs()}"
    finally:
        try:
            tw.p["sim_node"].send_signal(signal.SIGCONT)
        except Exception:  # noqa: BLE001
            pass
        tw.close()
    assert "Traceback" not in tw.logs()
