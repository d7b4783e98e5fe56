"""twin_node: the monitor fed every crank message in process, the blocks sent every 2nd message, and
``twin_node --record`` (the recorder in the same process, fed the crank batches and blocks as bytes).
Real processes over real DDS; the bag read back with the package's reader and checked against what an
outside subscriber received (issue 17)."""

from __future__ import annotations

import json
import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

from valvetrain_twin.config import default_config_path
from valvetrain_twin.contract import N_CHANNELS, parse_crank_batch
from valvetrain_twin.record.bag import BagReader

from _ros_helpers import Collector, spawn, stop

pytestmark = pytest.mark.ros

SPACING_DEG = 0.5
READINGS = 5


def _twin(env, bag, record=True):
    cmd = [sys.executable, "-m", "valvetrain_twin.ros.twin_node"] + (["--record"] if record else []) + [
        "--ros-args", "--params-file", str(default_config_path("twin.yaml")),
        "-p", f"spacing_deg:={SPACING_DEG}", "-p", f"output:={bag}"]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _crank_when_up(col, env, crank_readers: int, duration: float):
    """Wait until twin_node is in the graph (its samples publisher, ``crank_readers`` subscriptions of
    crank_readings with the twin's own), then start the crank publisher waiting for them."""
    assert col.spin(90, until=lambda: col.node.count_subscribers("crank_readings") >= crank_readers
                    and col.node.count_publishers("valvetrain/samples") >= 1), "twin_node did not come up"
    return spawn("crank", env, {"profile": "constant", "rpm": 1500.0, "duration": duration,
                                "readings_per_message": READINGS, "wait_for_subscribers": crank_readers})


def test_twin_node_record_writes_every_crank_batch_and_block_it_handled(tmp_path, ros_env):
    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "bag"
    col = Collector("twin_record_test")
    blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples",
                     keep=lambda m: np.array(m.data).reshape(-1, N_CHANNELS))
    crank = col.sub("crank_readings", Float64MultiArray, "sensor", keep=lambda m: parse_crank_batch(m))
    twin = cr = None
    try:
        twin = _twin(ros_env, bag)
        # up when its samples publisher and the crank subscription are in the graph (the recorder is in it)
        cr = _crank_when_up(col, ros_env, 2, 3.0)
        col.spin(60, until=lambda: cr.poll() is not None)
        assert cr.returncode == 0
        col.spin(1.0)
        twin.send_signal(signal.SIGINT)
        out, _ = twin.communicate(timeout=60)
        assert twin.returncode == 0, out
    finally:
        stop(twin, cr)
        col.close()
    assert "closed" in out and "in process" in out, out
    r = BagReader(bag)
    assert not r.recovered
    got: dict[str, list] = {}
    for t, _, _, m in r.messages():
        got.setdefault(t, []).append(m)
    bag_blocks = [m.data.reshape(-1, N_CHANNELS) for m in got["/valvetrain/samples"]]
    bag_crank = [parse_crank_batch(m) for m in got["/crank_readings"]]
    # every crank batch the twin took is in the bag, in order (the collector heard the same stream)
    heard = np.vstack([c for _, c in crank])
    assert len(bag_crank) == len(crank) > 400
    np.testing.assert_array_equal(np.vstack(bag_crank), heard)
    # every block the twin sent over DDS is in the bag, byte for byte: contiguous, none lost
    assert len(bag_blocks) == len(blocks)
    a = np.vstack(bag_blocks)
    np.testing.assert_array_equal(a, np.vstack([b for _, b in blocks]))
    np.testing.assert_allclose(np.diff(a[:, 1]), np.deg2rad(SPACING_DEG), rtol=1e-9)
    # a block every 2nd crank message (publish_every_messages 2 in twin_node), not every one
    assert 0.35 * len(bag_crank) <= len(bag_blocks) <= 0.65 * len(bag_crank), (len(bag_blocks), len(bag_crank))
    # the other topics still come over DDS; the in-process ones are named in the recorder's counts
    assert "/valvetrain/derived" in got and "/diagnostics" in got
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    st = json.loads(meta["custom_data"]["recorder_stats"])
    assert st["history_depth"]["/valvetrain/samples"] == 0 and st["history_depth"]["/crank_readings"] == 0
    assert st["received"]["/valvetrain/samples"] == len(bag_blocks)


def test_twin_node_without_record_writes_no_bag_and_still_batches(tmp_path, ros_env):
    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "bag"
    col = Collector("twin_norecord_test")
    blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", keep=lambda m: m.layout.dim[0].size)
    crank = col.sub("crank_readings", Float64MultiArray, "sensor", keep=lambda m: 0)
    twin = cr = None
    try:
        twin = _twin(ros_env, bag, record=False)
        cr = _crank_when_up(col, ros_env, 2, 2.0)
        col.spin(60, until=lambda: cr.poll() is not None)
        col.spin(1.0)
    finally:
        stop(twin, cr)
        col.close()
    assert not bag.exists()
    assert len(crank) > 300 and 0.35 * len(crank) <= len(blocks) <= 0.65 * len(crank)


def test_twin_node_record_killed_hard_its_writer_child_closes_the_bag(tmp_path, ros_env):
    """The bag is written by a child process of twin_node (record/writer_proc.py): a SIGKILL of twin_node
    ends the child's input and the child closes the bag (metadata.yaml, no recovery needed) with every
    block the twin had sent up to a moment before the kill, contiguous."""
    import os
    import time

    from std_msgs.msg import Float64MultiArray

    bag = tmp_path / "bag"
    col = Collector("twin_record_kill_test")
    blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples",
                     keep=lambda m: np.array(m.data).reshape(-1, N_CHANNELS))
    twin = cr = None
    try:
        twin = _twin(ros_env, bag)
        cr = _crank_when_up(col, ros_env, 1, 30.0)
        assert col.spin(60, until=lambda: len(blocks) > 150), len(blocks)
        heard_before = len(blocks)
        col.spin(1.0)
        twin.send_signal(signal.SIGKILL)
        twin.wait(10)
        end = time.monotonic() + 60
        while time.monotonic() < end and not (bag / "metadata.yaml").exists():
            time.sleep(0.05)
    finally:
        stop(twin, cr)
        col.close()
    out = twin.stdout.read()
    assert "written by a child process" in out, out[-2000:]
    assert (bag / "metadata.yaml").exists(), f"the writer child did not close the bag; twin_node said: {out[-1500:]}"
    assert not os.path.exists(bag / "metadata.yaml.tmp")
    r = BagReader(bag)
    assert not r.recovered
    got = [m.data.reshape(-1, N_CHANNELS) for _, _, _, m in r.messages(["/valvetrain/samples"])]
    assert len(got) >= heard_before, (len(got), heard_before)
    a = np.vstack(got)
    np.testing.assert_allclose(np.diff(a[:, 1]), np.deg2rad(SPACING_DEG), rtol=1e-9)   # a gap-free prefix
    np.testing.assert_array_equal(a[: sum(len(b) for _, b in blocks[:heard_before])],
                                  np.vstack([b for _, b in blocks[:heard_before]]))
