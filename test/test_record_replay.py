"""replay between real processes: the sample bag published back at rate 4 and recorded again by the
recorder arrives complete, in order, with its messages 4x closer together (judged by the stamps the
recorder gave them against the original stamps, not by the replay's wall time); a live monitor_node
over the replay reports the float events of the original run. Replay timing precision is a
benchmark figure, not a test."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin.record.bag import BagReader

pytestmark = pytest.mark.ros
SAMPLE = Path(__file__).resolve().parent.parent / "bags" / "sample_demo"


def _stop(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.mark.skipif(not (SAMPLE / "metadata.yaml").exists(), reason="sample bag not committed")
def test_replay_rate_4_into_recorder_and_live_monitor(tmp_path, ros_env):
    out = tmp_path / "again"
    rec = mon = rep = None
    try:
        rec = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args", "-p",
                                f"output:={out}"], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        mon = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.monitor_node"], env=ros_env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(2.0)
        rep = subprocess.run([sys.executable, "-m", "valvetrain_twin.ros.replay_node", str(SAMPLE), "--rate", "4",
                              "--wait-subscribers", "2", "--topics", "valvetrain/samples", "valvetrain/derived",
                              "crank_angle"], env=ros_env, capture_output=True, text=True, timeout=120)
        assert rep.returncode == 0, rep.stderr
        time.sleep(1.5)
    finally:
        _stop(rec, mon)
    line = [x for x in rep.stdout.splitlines() if "done:" in x][0]
    secs = float(line.split(" in ")[1].split()[0])
    orig = BagReader(SAMPLE)
    t = [t for _, _, t, _ in orig.raw_messages(["/valvetrain/samples", "/crank_angle", "/valvetrain/derived"])]
    span = (t[-1] - t[0]) * 1e-9
    # never ahead of the schedule (span / rate); late only as far as a loaded machine makes it
    assert span / 4 * 0.95 <= secs <= span / 4 * 3 + 5.0, (secs, span)
    a = [m.data for tp, _, _, m in orig.messages(["/valvetrain/samples"])]
    r = BagReader(out)
    b = [m.data for tp, _, _, m in r.messages(["/valvetrain/samples"])]
    # rate 4: the recorded samples are 1/4 as far apart as the original ones. Judged over windows of
    # 50 messages (the 1 ms replay timer groups single messages) and by the median window (robust
    # to a delivery hiccup); rate 1 would give 1, rate 2 0.5
    t_then = np.array([t for _, _, t, _ in orig.raw_messages(["/valvetrain/samples"])], dtype=float)
    t_now = np.array([t for _, _, t, _ in r.raw_messages(["/valvetrain/samples"])], dtype=float)
    k = 50
    ratio = np.median((t_now[k:] - t_now[:-k]) / (t_then[k:] - t_then[:-k]))
    assert 0.2 <= ratio <= 0.4, ratio
    assert len(b) == len(a)
    np.testing.assert_array_equal(np.concatenate(a), np.concatenate(b))
    # the live monitor over the replay: its events were recorded on /valvetrain/events
    live_now = [json.loads(m.data) for tp, _, _, m in r.messages(["/valvetrain/events"])]
    live_then = [json.loads(m.data) for tp, _, _, m in orig.messages(["/valvetrain/events"])]
    k_now = sorted((e["kind"], round(e["cam_start_rad"], 6)) for e in live_now if e["kind"] == "float")
    k_then = sorted((e["kind"], round(e["cam_start_rad"], 6)) for e in live_then if e["kind"] == "float")
    assert k_now == k_then and len(k_now) > 10


@pytest.mark.skipif(not (SAMPLE / "metadata.yaml").exists(), reason="sample bag not committed")
def test_replay_waits_for_every_named_topic_then_lets_discovery_settle(ros_env):
    """--wait-subscribers with --topics: the start waits until every named topic is listened to (a
    monitor on the samples alone is not enough when a sim_node needs the crank), then ``settle`` seconds
    for the subscribers to match back; a publisher counts a subscriber before that subscriber has matched
    it, so without both a loaded machine's twin missed the bench's first crank messages (real rclpy)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import qos_profile
    from valvetrain_twin.ros.replay_node import Replay

    ctx = Context()
    rclpy.init(context=ctx)
    try:
        rep = Replay(str(SAMPLE), rate=1.0, wait_subscribers=1, wait_timeout=60.0, settle=0.4,
                     topics=["valvetrain/samples", "crank_angle"], context=ctx)
        lis = rclpy.create_node("listener", context=ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(rep)
        ex.add_node(lis)

        def spin(seconds, until=lambda: False):
            end = time.monotonic() + seconds
            while time.monotonic() < end and not until():
                ex.spin_once(timeout_sec=0.01)

        lis.create_subscription(Float64MultiArray, "valvetrain/samples", lambda m: None, qos_profile("samples"))
        spin(20.0, lambda: not any(k.endswith("samples") for k in rep.waiting_for()))
        spin(1.0)
        assert [k.lstrip("/") for k in rep.waiting_for()] == ["crank_angle"]
        assert rep.t0_wall is None and rep.count == 0           # held: the crank has no listener yet
        lis.create_subscription(JointState, "crank_angle", lambda m: None, qos_profile("sensor"))
        spin(20.0, lambda: not rep.waiting_for())
        matched = time.monotonic()
        assert rep.waiting_for() == []
        spin(20.0, lambda: rep.t0_wall is not None)
        assert rep.t0_wall is not None and rep.t0_wall - matched >= 0.4 - 0.05    # the settle time
        spin(1.0)
        assert rep.count > 0
        ex.shutdown()
        rep.destroy_node()
        lis.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
