"""Several encoder readings a message (``crank_readings``, issue 17): the contract's parser, the mock
encoder's batches (fake clock) and sim_node fed batches over real DDS, against the same model run
offline on the same readings one by one."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valvetrain_twin.contract import (CRANK_READING_CHANNELS, CRANK_TOPICS, TOPIC_BY_NAME, crank_batch_from_cdr,
                                      crank_batch_label, parse_crank_batch)


class _Dim:
    def __init__(self, label, size, stride):
        self.label, self.size, self.stride = label, size, stride


class _Layout:
    def __init__(self, dims, offset=0):
        self.dim, self.data_offset = dims, offset


class _Msg:
    """Duck-typed Float64MultiArray (what rosbags deserialises to has the same attributes)."""

    def __init__(self, rows, label=None, n=None, offset=0, extra=()):
        rows = np.asarray(rows, dtype=float).reshape(-1, 3 if label is None else len(label.split(",")))
        c = rows.shape[1]
        self.layout = _Layout([_Dim("reading", len(rows) if n is None else n, len(rows) * c),
                               _Dim(label or crank_batch_label(), c, c)], offset)
        self.data = np.concatenate([np.asarray(extra, float), rows.ravel()])


def test_contract_has_both_crank_topics_and_the_batch_label():
    assert CRANK_TOPICS == ("crank_angle", "crank_readings")
    assert TOPIC_BY_NAME["crank_readings"].type == "std_msgs/msg/Float64MultiArray"
    assert TOPIC_BY_NAME["crank_readings"].qos == TOPIC_BY_NAME["crank_angle"].qos == "sensor"
    assert crank_batch_label() == "time[s],crank_angle[rad],crank_speed[rad/s]"
    assert [n for n, _ in CRANK_READING_CHANNELS] == ["time", "crank_angle", "crank_speed"]


def test_parse_crank_batch_reads_the_layout_and_names_what_is_wrong():
    rows = [[10.0, 1.0, 100.0], [10.001, 1.1, 101.0], [10.002, 1.2, math.nan]]
    a = parse_crank_batch(_Msg(rows))
    assert a.shape == (3, 3) and a[1].tolist() == [10.001, 1.1, 101.0] and math.isnan(a[2, 2])
    # columns found by name, in any order; extra columns ignored; data_offset honoured
    swapped = _Msg([[1.0, 10.0, 100.0, 7.0]], label="crank_angle[rad],time[s],crank_speed[rad/s],quality[1]",
                   offset=2, extra=[99.0, 98.0])
    assert parse_crank_batch(swapped).tolist() == [[10.0, 1.0, 100.0]]
    assert parse_crank_batch(_Msg(np.zeros((0, 3)))).shape == (0, 3)
    with pytest.raises(ValueError, match="needs 9 values, data has 6"):
        parse_crank_batch(_Msg(rows[:2], n=3))
    with pytest.raises(ValueError, match="no column 'crank_speed'"):
        parse_crank_batch(_Msg([[1.0, 2.0, 3.0]], label="time[s],crank_angle[rad],speed[rad/s]"))
    with pytest.raises(ValueError, match="more than the 10,000 a batch may carry"):
        parse_crank_batch(_Msg(np.zeros((10001, 3))))
    bad = _Msg(rows)
    bad.layout.dim = bad.layout.dim[:1]
    with pytest.raises(ValueError, match="1 dims, expected 2"):
        parse_crank_batch(bad)


def test_encoder_batches_on_the_grid_and_the_last_partial_batch_is_sent(monkeypatch):
    """readings_per_message 5, fake clock: each message holds 5 readings of consecutive 1 ms grid
    instants with the profile's angle and speed of each; the thread sleeps to the batch's last instant
    (one wake-up a message); a wake-up 23 ms late sends the 23 due readings as 4 full batches and keeps
    3 for the next; at the end of the run the partial batch goes out; ``published`` counts readings,
    ``messages`` messages."""
    import rclpy
    from rclpy.context import Context

    from _crank_fakes import FakeClock, FakePub, hand_driven_crank
    from valvetrain_twin import crank_profile as cp
    from valvetrain_twin.ros import crank_publisher as mod

    params = {"profile": "ramp", "low_rpm": 600.0, "high_rpm": 1800.0, "ramp_s": 2.0, "rate_hz": 1000.0,
              "fluctuation_orders": [3.0], "fluctuation_amplitudes_deg": [0.15], "duration": 0.0502,
              "readings_per_message": 5}
    ctx = Context()
    rclpy.init(context=ctx)
    node = hand_driven_crank(ctx, params)
    try:
        assert node.topic == "crank_readings"
        clock = FakeClock()
        monkeypatch.setattr(mod, "time", clock)
        node.pub, node.pub_diag = FakePub(lambda m: crank_batch_from_cdr(m).copy()), FakePub()   # bytes, as published
        node._start()
        assert node._k_wake() == 5                       # sleeps to the 5th instant, not the 1st
        clock.t = 100.0051
        node._tick()
        assert len(node.pub.msgs) == 1 and node._k_wake() == 10
        clock.t = 100.0281                               # 23 instants due (6..28): 4 batches, 3 kept
        node._tick()
        assert len(node.pub.msgs) == 5 and len(node._buf) == 3 and node._k_wake() == 30
        clock.t = 100.0601                               # past the duration (t >= 0.0502 s ends at k = 51)
        node._tick()
        assert node.done
        batches = node.pub.msgs
        assert [len(b) for b in batches] == [5] * 10     # 50 readings (k = 1..50), the last batch full
        a = np.vstack(batches)
        ref = cp.CrankSignal(cp.ramp(600.0, 1800.0, 2.0), [3.0], [0.15])
        k = np.arange(1, 51)
        np.testing.assert_allclose(a[:, 0] - 1.7e9, k * 1e-3, atol=5e-7)   # float64 epoch seconds: ~0.24 µs
        ang, w = ref.ideal(k * 1e-3)
        np.testing.assert_allclose(a[:, 1], ang, atol=1e-12)
        np.testing.assert_allclose(a[:, 2], w, rtol=1e-12)
        v = node.status_values()
        assert v["published"] == 50 and v["messages"] == 10 and v["readings_per_message"] == 5
        assert v["late_wakeups"] == 2 and v["topic"] == "crank_readings"   # the 23 ms one and the last
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def test_partial_batch_at_shutdown_is_published(monkeypatch):
    """A run stopped mid-batch (SIGINT path: on_shutdown) publishes the readings already taken."""
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from valvetrain_twin.ros import crank_publisher as mod

    sent = []
    ctx = Context()
    rclpy.init(context=ctx)
    node = mod.CrankPublisher(context=ctx, parameter_overrides=[
        Parameter("profile", value="constant"), Parameter("readings_per_message", value=8),
        Parameter("publish_clock", value=False), Parameter("wait_for_subscribers", value=5),
        Parameter("wait_timeout_s", value=3600.0)])
    try:
        node._stop.set()
        node._thread.join(5)
        node.pub = type("P", (), {"publish": lambda self, m: sent.append(crank_batch_from_cdr(m).copy())})()
        node._epoch0_ns = 0
        for k in (1, 2, 3):
            node._publish(k * 1e-3)
        assert not sent and len(node._buf) == 3
        node.on_shutdown()
        assert len(sent) == 1 and sent[0].shape == (3, 3) and node.messages == 1
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)


@pytest.mark.ros
def test_sim_node_fed_batches_over_dds_equals_the_model_offline_on_the_same_readings(ros_env):
    """crank_publisher (readings_per_message 5) -> sim_node over real DDS: every sample in order with
    no gap, one block per batch at most block_max apart, and the samples equal LiveSim run offline
    on the readings this process received, fed one at a time (sim_node's own path for crank_angle)."""
    from std_msgs.msg import Float64MultiArray

    from _ros_helpers import Collector, output, spawn, stop
    from valvetrain_twin.config import load_config
    from valvetrain_twin.contract import CHANNEL_INDEX as CI
    from valvetrain_twin.crank_input import CrankInputGuard
    from valvetrain_twin.dynamics import Stepper, load_valvetrain
    from valvetrain_twin.live_sim import LiveSim
    from valvetrain_twin.ros.common import unpack_block
    from valvetrain_twin.units import DEG

    col = Collector()
    sim = crank = None
    try:
        blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", lambda m: unpack_block(m)[0])
        batches = col.sub("crank_readings", Float64MultiArray, "sensor", parse_crank_batch)
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5})
        ok = col.spin(60, until=lambda: col.node.count_publishers("valvetrain/samples") >= 1 or sim.poll() is not None)
        assert ok and sim.poll() is None, output(sim)
        crank = spawn("crank", ros_env, {"profile": "ramp", "low_rpm": 900.0, "high_rpm": 2100.0, "ramp_s": 2.0,
                                         "duration": 2.0, "wait_for_subscribers": 2, "readings_per_message": 5})
        col.spin(40, until=lambda: crank.poll() is not None)
        col.spin(1.5)
        assert crank.returncode == 0, output(crank)
        assert sim.poll() is None, output(sim)
    finally:
        stop(crank, sim)
        col.close()
    readings = np.vstack([b for _, b in batches])
    assert len(batches) >= 300 and all(len(b) == 5 for _, b in batches[:-1])
    assert np.all(np.diff(readings[:, 0]) > 0)
    a = np.vstack([b for _, b in blocks])
    th = a[:, CI["cam_angle"]]
    np.testing.assert_allclose(np.diff(th), 0.5 * DEG, rtol=1e-9)          # uniform, in order, no gap
    # the same model offline, one reading at a time
    data, _ = load_config(None)
    vt = load_valvetrain(data, valve="exhaust")
    live = LiveSim(Stepper(vt, "1dof", 0.5), CrankInputGuard(), settle=True)
    ref = []
    for t, phi, w in readings.tolist():
        ref.extend(live.feed(t, phi, w).blocks)
    r = np.vstack(ref)
    assert len(r) == len(a)
    np.testing.assert_allclose(a[:, CI["cam_angle"]], r[:, CI["cam_angle"]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[:, CI["valve_lift"]], r[:, CI["valve_lift"]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(a[:, CI["contact_force"]], r[:, CI["contact_force"]], rtol=1e-9, atol=1e-6)


_ORDER_CHILD = r"""
import json, math, sys
import numpy as np
import rclpy
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from valvetrain_twin.contract import crank_batch_label
from valvetrain_twin.ros.monitor_node import MonitorNode
from valvetrain_twin.ros.sim_node import SimNode

rclpy.init()
mon = MonitorNode(samples_in_process=True)
every, spacing = int(sys.argv[1]), float(sys.argv[2])
sim = SimNode(publish_every_default=every, parameter_overrides=[Parameter("spacing_deg", value=spacing),
                                                                Parameter("model", value="1dof")])
log = []
pub = sim.pub_samples.publish
sim.pub_samples.publish = lambda data: (log.append("publish"), pub(data))
sim.raw_sinks["crank_readings"].append(lambda data: log.append(("crank", len(data))))
sim.raw_sinks["valvetrain/samples"].append(lambda data: log.append("samples_bytes"))
sim.add_block_sink(lambda rows: (log.append(("monitor", len(rows))), mon.feed_block(rows)))
w = 2100.0 * math.pi / 30.0
lay = [MultiArrayDimension(label="reading", size=20, stride=60),
       MultiArrayDimension(label=crank_batch_label(), size=3, stride=3)]
msgs = []
for k in range(6):
    ts = (k * 20 + np.arange(20)) * 1e-3
    m = Float64MultiArray()
    m.layout.dim = lay
    m.data = np.column_stack([1.7e9 + ts, w * ts, np.full(20, w)]).ravel().tolist()
    msgs.append(bytes(serialize_message(m)))
msgs.insert(3, b"\x00\x01\x00\x00 truncated")          # a malformed message: ignored, still recorded
for data in msgs:
    log.append("message")
    sim._on_crank_batch(data)
print(json.dumps({"log": log, "samples": sim.samples_published}), flush=True)
for node in (sim, mon):
    node.on_shutdown()
    node.destroy_node()
rclpy.shutdown()
"""


def _order_run(tmp_path, env, every: int, spacing: float):
    """Run _ORDER_CHILD: (the events of each crank message, the child's result)."""
    import json
    import subprocess
    import sys

    script = tmp_path / "order.py"
    script.write_text(_ORDER_CHILD)
    p = subprocess.run([sys.executable, str(script), str(every), str(spacing)], env=env, capture_output=True,
                       text=True, timeout=240)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    per_msg, cur = [], None
    for e in res["log"]:
        if e == "message":
            cur = []
            per_msg.append(cur)
        else:
            cur.append(e if isinstance(e, str) else e[0])
    return per_msg, res


def test_every_second_message_sends_the_block_even_when_one_message_holds_more_than_block_min(ros_env, tmp_path):
    """publish_every_messages 2 (twin_node) at 0.1 deg: a message of 20 readings holds 1260 samples, more
    than block_min_samples (1024), and still the block goes out every 2nd message (it went out every one,
    twice the blocks for the recorder and every subscriber); the monitor gets every message's rows."""
    per_msg, res = _order_run(tmp_path, ros_env, 2, 0.1)
    valid = [m for k, m in enumerate(per_msg) if k != 3]          # the malformed one left out
    sent = [k for k, m in enumerate(valid) if "publish" in m]
    assert sent == [1, 3, 5], [m for m in valid]
    assert all(m.count("monitor") == 1 for m in valid)
    rows = [e[1] for e in res["log"] if isinstance(e, list) and e[0] == "monitor"]
    assert min(rows) > 1024                                     # a message's rows: over block_min_samples


def test_a_crank_messages_block_is_published_before_the_recorder_and_the_monitor_get_it(ros_env, tmp_path):
    """twin_node's order of work a crank message (issue 17): the block is published first, then the recorder
    gets the crank message's bytes and then the block's (the bag keeps their order), then the in-process
    monitor gets the rows; a malformed crank message is still recorded. In process, the real nodes."""
    per_msg, res = _order_run(tmp_path, ros_env, 1, 0.5)
    assert len(per_msg) == 7
    assert per_msg[3] == ["crank"]                         # the malformed one: recorded, nothing else
    sent = [m for m in per_msg if "publish" in m]
    assert len(sent) >= 4 and res["samples"] > 0
    for m in sent:
        assert m == ["publish", "crank", "samples_bytes", "monitor"], m
    for m in per_msg:                                      # every message's bytes reach the recorder once
        assert m.count("crank") == 1, m
