"""crank_publisher over real DDS between processes (isolated localhost domain).

Timing is judged by the messages' own stamps (and the node's own counts), with wall-time bounds only
as wide as a loaded 2-core machine needs; the publisher's rate and latency figures belong to
benchmarks/, not here.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from valvetrain_twin.units import RPM

pytestmark = pytest.mark.ros


def _collect(ros_env, params, seconds, clock=False, recv=None, diag=None):
    """(returncode, output, [(stamp, names, angle, speed)], [clock stamps]); ``recv``: a list that gets
    the receive wall times of the crank messages; ``diag``: a list that gets the key-values of the
    node's ``crank_publisher: output`` diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from valvetrain_twin.ros.common import stamp_to_sec

    col = Collector()
    crank = None
    try:
        msgs = col.sub("crank_angle", JointState, "sensor",
                       lambda m: (stamp_to_sec(m.header.stamp), list(m.name), m.position[0], m.velocity[0]))
        clk = col.sub("/clock", Clock, "clock", lambda m: stamp_to_sec(m.clock)) if clock else []
        if diag is not None:
            col.sub("/diagnostics", DiagnosticArray, "diagnostics",
                    lambda m: [diag.append({kv.key: kv.value for kv in st.values}) for st in m.status
                               if st.name == "crank_publisher: output"])
        crank = spawn("crank", ros_env, {"wait_for_subscribers": 1, **params})
        col.spin(seconds, until=lambda: crank.poll() is not None)
        col.spin(0.3)
        crank.wait(20)
        if recv is not None:
            recv.extend(t for t, _ in msgs)
        return crank.returncode, output(crank), [m for _, m in msgs], [c for _, c in clk]
    finally:
        stop(crank)
        col.close()


def _count(out: str, label: str) -> int:
    """The number before ``label`` in the node's end-of-run log line ('... 1500 readings published (1500 messages), ...')."""
    import re

    m = re.search(r"(\d+) " + re.escape(label), out)
    assert m, f"{label!r} not in the node's output:\n{out}"
    return int(m.group(1))


def test_constant_speed_stream_and_exit_after_duration(ros_env):
    diag = []
    rc, out, msgs, clk = _collect(ros_env, {"profile": "constant", "rpm": 1200.0, "duration": 1.5,
                                            "fluctuation_amplitudes_deg": [0.0, 0.0]}, 30, clock=True, diag=diag)
    assert rc == 0, out
    # its own count, published before it exits: what it sent, readings skipped when it was too late
    assert diag and int(diag[-1]["published"]) == _count(out, "readings published")
    assert int(diag[-1]["published"]) + int(diag[-1]["skipped_late"]) == 1499   # the 1 ms grid below 1.5 s
    assert diag[-1]["stamps"] == "grid" and float(diag[-1]["stamp_period_s"]) == pytest.approx(1e-3)
    assert "duration 1.5 s reached" in out
    published = _count(out, "readings published")
    # a 1 kHz timer never publishes more than 1 + 1500 in 1.5 s (a loaded machine publishes fewer),
    # and nothing is lost on the way or sent after the end: stamps span at most the duration
    assert 300 <= len(msgs) <= published <= 1501, (len(msgs), published)
    assert len(msgs) >= 0.8 * published          # reliable QoS, depth 200: at most a stalled tail lost
    t = np.array([m[0] for m in msgs])
    ang = np.array([m[2] for m in msgs])
    assert t[-1] - t[0] <= 1.5
    assert all(m[1] == ["crankshaft"] for m in msgs)
    assert np.all(np.diff(t) > 0) and np.all(np.diff(ang) > 0)
    assert np.median(np.diff(t)) >= 0.9e-3      # never faster than rate_hz (slower when loaded)
    # stamps on the 1 ms grid of profile time: a gap is a whole number of periods (a lost message)
    steps = np.diff(t) * 1e3
    np.testing.assert_allclose(steps, np.rint(steps), atol=1e-3)
    # angle = integral of the speed, referred to the stamps
    # (to the float64 resolution of epoch-second stamps, ~0.24 µs: 1 µs of rotation allowed)
    assert np.max(np.abs(ang - ang[0] - 1200 * RPM * (t - t[0]))) < 1200 * RPM * 1e-6
    assert (ang[-1] - ang[0]) / (t[-1] - t[0]) == pytest.approx(1200 * RPM, rel=1e-6)
    assert all(m[3] == pytest.approx(1200 * RPM) for m in msgs)
    # stamps are wall-clock time at time_scale 1 (profile time from 0 would be ~1.7e9 s off)
    assert abs(t[-1] - time.time()) < 30.0
    assert len(clk) > 50 and np.all(np.diff(clk) > 0)


def test_time_scale_runs_profile_faster_than_wall_clock(ros_env):
    recv = []
    rc, out, msgs, clk = _collect(ros_env, {"profile": "ramp", "low_rpm": 600.0, "high_rpm": 1800.0,
                                            "ramp_s": 2.0, "time_scale": 4.0, "duration": 2.0}, 30, clock=True,
                                  recv=recv)
    assert rc == 0, out
    t = np.array([m[0] for m in msgs])
    w = np.array([m[3] for m in msgs])
    assert 1.8 <= t[-1] - t[0] <= 2.0                      # 2 s of profile time ...
    # ... in ~0.5 s of wall time: stamps advance 4x as fast as the messages arrive (time_scale 1
    # would give 1; the bounds leave room for delivery jitter on a loaded machine)
    ratio = (t[-1] - t[0]) / (recv[-1] - recv[0])
    assert 2.5 < ratio < 8.0, ratio
    # the ramp reached its end speed (within the firing-order ripple)
    assert w[-1] == pytest.approx(1800 * RPM, rel=0.03) and w[0] == pytest.approx(600 * RPM, rel=0.03)


def test_imperfections_on_demand(ros_env):
    rc, out, msgs, _ = _collect(ros_env, {"profile": "constant", "rpm": 900.0, "duration": 1.0,
                                          "drop_prob": 0.2, "nan_at_s": 0.5, "nan_count": 4,
                                          "stall_at_s": 0.2, "stall_s": 0.1, "stall_mode": "silent",
                                          "jump_at_s": 0.7, "jump_deg": -20.0}, 30)
    assert rc == 0, out
    # the node's own counts: ~10 % of the ticks silent (stall), then ~20 % dropped: ~28 % of the ticks
    published, dropped = _count(out, "readings published"), _count(out, "dropped on purpose")
    assert 0.15 <= dropped / (published + dropped) <= 0.45, (published, dropped)
    assert 0.8 * published <= len(msgs) <= published
    nan = [m for m in msgs if math.isnan(m[2])]
    assert len(nan) == 4
    t = np.array([m[0] for m in msgs if not math.isnan(m[2])])
    ang = np.array([m[2] for m in msgs if not math.isnan(m[2])])
    gap = np.diff(t)
    assert gap.max() > 0.09                   # the silent stall
    assert np.sum(np.diff(ang) < 0) == 1      # the jump back (20 deg against <= ~0.2 rad of motion per gap)


def test_sigint_stops_cleanly_and_bad_parameter_is_one_line(ros_env):
    p = spawn("crank", ros_env, {"profile": "constant"})
    try:
        # SIGINT once it runs (its first log line), not while a loaded machine still imports rclpy
        end = time.monotonic() + 60.0
        while time.monotonic() < end and "profile constant" not in (p.stdout.readline() or "profile constant"):
            pass
        time.sleep(0.5)
        assert p.poll() is None
        p.send_signal(signal.SIGINT)
        p.wait(10)
        assert p.returncode == 0, output(p)
    finally:
        stop(p)
    bad = spawn("crank", ros_env, {"profile": "swep"})
    try:
        bad.wait(20)
        out = output(bad)
        assert bad.returncode == 2
        assert "did you mean 'sweep'" in out and "Traceback" not in out
    finally:
        stop(bad)


def test_events_executor_is_driven_by_spin_once(ros_env):
    """rclpy 9.1.2's EventsExecutor runs callbacks through spin_once (our loop), see DESIGN.md."""
    import rclpy
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor

    from valvetrain_twin.ros.common import spin_until

    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("timer_probe", context=ctx)
    try:
        hits = []
        node.create_timer(0.002, lambda: hits.append(time.monotonic()))
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        t0 = time.monotonic()
        assert spin_until(ex, stop=lambda: len(hits) >= 200, timeout=60.0, context=ctx)
        assert len(hits) >= 200 and time.monotonic() - t0 < 60.0
        assert np.median(np.diff(hits)) >= 1.5e-3          # a 2 ms timer, not a busy loop
        ex.shutdown(timeout_sec=1.0)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_late_wakeups_publish_the_readings_of_their_own_instants(monkeypatch):
    """Stamp and angle of one instant, whatever the lateness (fake clock, no DDS traffic): a wake-up
    37 ms late publishes the 36 instants it missed, each stamped on the 1 ms grid with the profile's
    angle and speed at that stamp; 0.6 s late, only the last catch_up_s (0.1 s) of them, the older
    ones counted as skipped; the counts and the achieved rate are in its diagnostics."""
    import rclpy
    from rclpy.context import Context

    from _crank_fakes import FakeClock, FakePub, hand_driven_crank
    from valvetrain_twin import crank_profile as cp
    from valvetrain_twin.ros import crank_publisher as mod

    params = {"profile": "ramp", "low_rpm": 600.0, "high_rpm": 1800.0, "ramp_s": 2.0, "rate_hz": 1000.0,
              "fluctuation_orders": [3.0], "fluctuation_amplitudes_deg": [0.15], "duration": 0.75,
              "catch_up_s": 0.1}
    ctx = Context()
    rclpy.init(context=ctx)
    node = hand_driven_crank(ctx, params)   # drive it by hand: the encoder thread waits for 5 subscribers
    try:
        clock = FakeClock()
        monkeypatch.setattr(mod, "time", clock)
        node.pub, node.pub_diag = FakePub(), FakePub()
        node._start()
        for t in (100.0005, 100.0012, 100.0372, 100.6, 100.68, 100.76):
            clock.t = t
            node._tick()
        ref = cp.CrankSignal(cp.ramp(600.0, 1800.0, 2.0), [3.0], [0.15])
        ks = [1] + list(range(2, 38)) + list(range(500, 601)) + list(range(601, 681)) + list(range(681, 750))
        got = node.pub.msgs
        assert len(got) == len(ks) == node.published
        for k, m in zip(ks, got):
            ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec - clock.time_ns()
            assert ns == k * 1_000_000                       # on the grid, exactly
            ang, w = ref.ideal(k * 1e-3)
            assert m.position[0] == pytest.approx(float(ang), abs=1e-12)   # the angle of that instant
            assert m.velocity[0] == pytest.approx(float(w), rel=1e-12)
        v = node.status_values()
        assert v["skipped_late"] == 500 - 38 and v["late_wakeups"] == 4 and node.done
        assert v["published"] + v["skipped_late"] == 749
        assert v["late_max_ms"] == pytest.approx(100.0, abs=1e-6)
        assert v["achieved_rate_hz"] == pytest.approx(1000.0 * 287 / 749, rel=1e-3)
        final = {kv.key: kv.value for kv in node.pub_diag.msgs[-1].status[0].values}
        assert final["published"] == str(len(ks)) and final["skipped_late"] == "462"
        assert node.pub_diag.msgs[-1].status[0].level == bytes([1])   # WARN: readings were skipped
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
