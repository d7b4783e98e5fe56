"""The recorder node between real processes over DDS: clean stop (SIGINT/SIGTERM) and hard kill."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import yaml

from valvetrain_twin.contract import N_CHANNELS, RECORD_DEPTH
from valvetrain_twin.record.bag import BagReader

pytestmark = pytest.mark.ros

# publishes sample blocks (cam angle k·0.5°, consecutive) at ~200 Hz and crank_angle at ~400 Hz,
# once the recorder is matched; prints "<monotonic> <blocks published>" as it goes
PUBLISHER = textwrap.dedent("""
    import sys, time
    import numpy as np
    import rclpy
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray
    from valvetrain_twin.contract import N_CHANNELS
    from valvetrain_twin.ros.common import pack_block, qos_profile, json_msg
    from std_msgs.msg import String
    n_blocks = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('test_pub')
    pub = node.create_publisher(Float64MultiArray, 'valvetrain/samples', qos_profile('samples'))
    crank = node.create_publisher(JointState, 'crank_angle', qos_profile('sensor'))
    der = node.create_publisher(String, 'valvetrain/derived', qos_profile('latched'))
    der.publish(json_msg({'f_n_hz': 600.0}))
    t_end = time.monotonic() + 20
    while (pub.get_subscription_count() < 1 or crank.get_subscription_count() < 1) and time.monotonic() < t_end:
        time.sleep(0.05)
    time.sleep(0.3)
    k = 0
    js = JointState(name=['crankshaft'], position=[0.0], velocity=[100.0])
    for i in range(n_blocks):
        b = np.zeros((72, N_CHANNELS))
        b[:, 1] = (np.arange(72) + k + 1) * np.deg2rad(0.5)
        b[:, 0] = time.time()
        k += 72
        pub.publish(pack_block(b))
        js.position = [2 * float(b[-1, 1])]
        crank.publish(js); time.sleep(0.0025); crank.publish(js)
        if i % 10 == 0:
            print(time.monotonic(), i + 1, flush=True)
        time.sleep(0.0025)
    print(time.monotonic(), n_blocks, flush=True)
    time.sleep(0.5)
    node.destroy_node(); rclpy.shutdown()
""")


def _start(cmd, env, **kw):
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _stop(*procs):
    for p in procs:
        if p is not None and p.poll() is None:
            p.kill()
            p.wait(timeout=10)


def _blocks(bag):
    r = BagReader(bag)
    blocks = [m.data.reshape(-1, N_CHANNELS) for t, _, _, m in r.messages() if t.endswith("valvetrain/samples")]
    return r, blocks


def _wait_line(p, text, timeout=30):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = p.stdout.readline()
        if not line:
            break
        if text in line:
            return line
    raise AssertionError(f"{text!r} not seen; stderr: {p.stderr.read() if p.poll() is not None else ''}")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_recorder_clean_stop_keeps_every_message(tmp_path, ros_env, sig):
    bag = tmp_path / "bag"
    script = tmp_path / "pub.py"
    script.write_text(PUBLISHER)
    rec = pub = None
    try:
        rec = _start([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args", "-p",
                      f"output:={bag}", "-p", "compression:=zstd"], ros_env)
        _wait_line(rec, "[recorder] bag:")
        pub = _start([sys.executable, str(script), "200"], ros_env)
        out, err = pub.communicate(timeout=60)
        assert pub.returncode == 0, err
        time.sleep(0.5)
        rec.send_signal(sig)
        rout, rerr = rec.communicate(timeout=30)
        assert rec.returncode == 0, rerr
        assert "closed" in rout
    finally:
        _stop(rec, pub)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    names = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert names["/valvetrain/samples"]["message_count"] == 200
    assert names["/crank_angle"]["message_count"] == 400
    assert names["/valvetrain/derived"]["message_count"] == 1  # latched, got it late-joining
    # offered QoS of the real publisher embedded
    assert names["/valvetrain/derived"]["topic_metadata"]["offered_qos_profiles"][0]["durability"] == "transient_local"
    r, blocks = _blocks(bag)
    assert not r.recovered
    th = np.vstack(blocks)[:, 1]
    np.testing.assert_allclose(np.diff(th), np.deg2rad(0.5), rtol=1e-9)  # every sample, in order, none lost
    assert th.size == 200 * 72


def test_recorder_hard_kill_loses_at_most_about_a_second(tmp_path, ros_env):
    bag = tmp_path / "bag"
    script = tmp_path / "pub.py"
    script.write_text(PUBLISHER)
    rec = pub = None
    progress = []
    try:
        rec = _start([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args", "-p",
                      f"output:={bag}"], ros_env)
        _wait_line(rec, "[recorder] bag:")
        pub = _start([sys.executable, str(script), "100000"], ros_env)
        while True:
            line = pub.stdout.readline()
            assert line, pub.stderr.read()
            t, n = line.split()
            progress.append((float(t), int(n)))
            if progress[-1][0] - progress[0][0] > 3.0:
                break
        rec.send_signal(signal.SIGKILL)
        t_kill = time.monotonic()
        rec.wait(timeout=10)
    finally:
        _stop(rec, pub)
    assert rec.returncode == -signal.SIGKILL
    assert not (bag / "metadata.yaml").exists()
    r, blocks = _blocks(bag)
    assert r.recovered
    published_1s_before = max(n for t, n in progress if t <= t_kill - 1.0)
    assert len(blocks) >= published_1s_before, (len(blocks), published_1s_before, progress[-1])
    th = np.vstack(blocks)[:, 1]
    np.testing.assert_allclose(np.diff(th), np.deg2rad(0.5), rtol=1e-9)  # a gap-free prefix


# publishes N crank_angle messages as fast as it can (a writer history deep enough to hold them all,
# so that only the recorder's side can lose any), waits for the acknowledgements, prints "done"
BURST = textwrap.dedent("""
    import sys, time
    import rclpy
    from rclpy.duration import Duration
    from sensor_msgs.msg import JointState
    from valvetrain_twin.ros.common import qos_profile
    n = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('burst')
    pub = node.create_publisher(JointState, 'crank_angle', qos_profile('sensor', depth=n))
    t_end = time.monotonic() + 30
    while pub.get_subscription_count() < 1 and time.monotonic() < t_end:
        time.sleep(0.05)
    time.sleep(0.3)
    t0 = time.monotonic()
    for i in range(n):
        m = JointState(name=['crankshaft'], position=[i * 0.01], velocity=[100.0])
        m.header.stamp.sec, m.header.stamp.nanosec = 1_700_000_000 + i // 1000, (i % 1000) * 1_000_000
        pub.publish(m)
    print('published', n, 'in', round(time.monotonic() - t0, 4), 's', flush=True)
    pub.wait_for_all_acked(Duration(seconds=10))
    print('done', flush=True)
    node.destroy_node(); rclpy.shutdown()
""")


def test_recorder_keeps_a_burst_far_faster_than_its_callback_and_drains_it_at_stop(tmp_path, ros_env):
    """3000 crank messages in a few ms (the recorder's Python callback takes ~3-4k/s): the old
    contract depth of 200 kept ~200 of them; the recorder's own depth keeps all, and a SIGINT right
    after the burst first drains what DDS still holds (judged by the messages' own stamps and the
    recorder's counts in the bag's metadata, not by wall time)."""
    bag = tmp_path / "bag"
    script = tmp_path / "burst.py"
    script.write_text(BURST)
    rec = pub = None
    n = 3000
    try:
        rec = _start([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args", "-p", f"output:={bag}",
                      "-p", "topics:=[crank_angle]", "-p", "drain_max_s:=30.0"], ros_env)
        _wait_line(rec, "[recorder] bag:")
        pub = _start([sys.executable, str(script), str(n)], ros_env)
        _wait_line(pub, "done", timeout=60)
        rec.send_signal(signal.SIGINT)          # at once: most of the burst is still in DDS's history
        rout, rerr = rec.communicate(timeout=60)
        assert rec.returncode == 0, rerr
    finally:
        _stop(rec, pub)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    stats = json.loads(meta["custom_data"]["recorder_stats"])
    assert stats["history_depth"]["/crank_angle"] == RECORD_DEPTH["sensor"] >= n
    assert stats["received"]["/crank_angle"] == n and stats["dropped_queue_full"]["/crank_angle"] == 0
    r = BagReader(bag)
    stamps = [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for t, _, _, m in r.messages()
              if t == "/crank_angle"]
    assert len(stamps) == n and np.all(np.diff(stamps) == 1_000_000), "every message, in order, none twice"
    assert "received 3000 messages" in rout


def test_recorder_subscribes_with_its_own_depths_and_closes_with_its_counts(tmp_path):
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from valvetrain_twin.contract import QOS, TOPICS
    from valvetrain_twin.ros.recorder_node import Recorder

    ctx = Context()
    rclpy.init(context=ctx)
    node = Recorder(context=ctx, parameter_overrides=[Parameter("output", value=str(tmp_path / "bag"))])
    try:
        depth = {s.topic_name: s.qos_profile.depth for s in node._subs}
        rel = {s.topic_name: s.qos_profile.reliability.name for s in node._subs}
        for t in TOPICS:   # resolved in the root namespace (/diagnostics is absolute already)
            name = "/" + t.name.lstrip("/")
            assert depth[name] == RECORD_DEPTH[t.qos] >= QOS[t.qos][2], t.name
            assert rel[name] == QOS[t.qos][0].upper()   # same reliability as the publishers offer
        assert RECORD_DEPTH["sensor"] >= 10 * 1000 and RECORD_DEPTH["samples"] >= 10 * 150   # ~10 s of the demo
        node.on_shutdown()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    stats = json.loads(meta["custom_data"]["recorder_stats"])
    assert stats["received"] == {"/" + t.name.lstrip("/"): 0 for t in TOPICS} and stats["drained_at_stop"] == 0
