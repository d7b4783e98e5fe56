"""Memory per message bounded by design (issue 11 §6).

The nodes take their inputs as CDR bytes (``raw=True``) and read the sizes in the header first
(``contract.block_from_cdr``, ``crank_batch_from_cdr``, ``joint_state_from_cdr``,
``string_from_cdr``): a message over its limit is refused before anything proportional to it is
allocated, an accepted one is read in place. The decoders agree with rclpy's own deserialisation
on any layout (seeded property test). Over real DDS, monitor_node fed blocks of 112 MB refuses
them, keeps running and ends within a few MB of its start RSS: before, 20 such blocks took it to
2.6 GB and it kept 2.4 GB (rclpy built each block, the monitor took it, rmw's reader payload pool
kept a 112 MB buffer per history slot it had used).
"""

from __future__ import annotations

import array
import os
import time
import tracemalloc

import numpy as np
import pytest

from _ros_helpers import output, spawn, stop
from valvetrain_twin.contract import (CHANNELS, MAX_BLOCK_SAMPLES, MAX_CRANK_BATCH, block_from_cdr, channel_label,
                                      crank_batch_from_cdr, joint_state_from_cdr, parse_crank_batch,
                                      string_from_cdr, unpack_block)
from valvetrain_twin.errors import InputError

pytestmark = pytest.mark.ros
hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

FUZZ = settings(max_examples=120, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow])


def _multiarray(dims, data, offset=0):
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    m = Float64MultiArray()
    m.layout.dim = [MultiArrayDimension(label=lb, size=n, stride=s) for lb, n, s in dims]
    m.layout.data_offset = offset
    m.data = array.array("d", data)
    return m


def _ser(msg) -> bytes:
    from rclpy.serialization import serialize_message

    return serialize_message(msg)


LABEL14 = channel_label(CHANNELS)


@FUZZ
@given(st.integers(0, 3), st.integers(0, 60), st.integers(0, 16),
       st.sampled_from([LABEL14, "time[s],crank_angle[rad],crank_speed[rad/s]", "a,b", "", "x" * 300]),
       st.integers(0, 40), st.lists(st.floats(allow_nan=True, allow_infinity=True), max_size=400))
def test_the_cdr_decoders_agree_with_rclpy_on_any_layout(ndims, n, c, label, offset, values):
    dims = [("sample", n, n * c), (label, c, c), ("extra", 1, 1)][:ndims]
    msg = _multiarray(dims, values, offset)
    raw = _ser(msg)
    try:
        want = unpack_block(msg)
    except InputError:
        with pytest.raises(InputError):
            block_from_cdr(raw)
    else:
        got = block_from_cdr(raw)
        assert got[1] == want[1]
        np.testing.assert_array_equal(got[0], want[0])
        assert not got[0].flags.writeable          # a view of the message bytes
    try:
        want_b = parse_crank_batch(msg)
    except ValueError:
        with pytest.raises(ValueError):
            crank_batch_from_cdr(raw)
    else:
        np.testing.assert_array_equal(crank_batch_from_cdr(raw), want_b)


def test_joint_state_and_string_decoders_agree_with_rclpy():
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    for names, pos, vel in ((["crankshaft"], [1.5], [2.5]), (["a", "crankshaft"], [0.0, -3.25], []), ([], [], [])):
        j = JointState(name=names, position=pos, velocity=vel)
        j.header.stamp.sec, j.header.stamp.nanosec, j.header.frame_id = 1_700_000_123, 456_000_789, "crank"
        t, n2, p2, v2 = joint_state_from_cdr(_ser(j))
        assert t == pytest.approx(1_700_000_123.456000789, abs=1e-6) and n2 == names
        assert list(p2) == pos and list(v2) == vel
    for text in ("", "{\"valve\": \"exhaust\"}", "Ω ° é" * 100):
        assert string_from_cdr(_ser(String(data=text))) == text


def test_an_oversized_message_is_refused_from_its_header_without_allocating_for_it():
    big = _ser(_multiarray([("sample", MAX_BLOCK_SAMPLES + 1, 14 * (MAX_BLOCK_SAMPLES + 1)), (LABEL14, 14, 14)],
                           np.zeros(14 * (MAX_BLOCK_SAMPLES + 1))))
    assert len(big) > 7_000_000
    tracemalloc.start()
    try:
        with pytest.raises(InputError, match="larger than the 65,536"):
            block_from_cdr(big)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100_000, f"{peak} bytes allocated to refuse a {len(big)}-byte block"
    # a header that claims more than the message holds, or more readings than a batch may carry
    lying = _ser(_multiarray([("sample", 1000, 14000), (LABEL14, 14, 14)], np.zeros(14)))
    with pytest.raises(InputError, match="does not match"):
        block_from_cdr(lying)
    batch = _ser(_multiarray([("reading", MAX_CRANK_BATCH + 1, 3), ("time[s],crank_angle[rad],crank_speed[rad/s]",
                                                                    3, 3)], np.zeros(3 * (MAX_CRANK_BATCH + 1))))
    with pytest.raises(ValueError, match="more than the 10,000"):
        crank_batch_from_cdr(batch)
    with pytest.raises(InputError, match="more than the 5,242,880"):
        string_from_cdr(b"\x00\x01\x00\x00" + (6 * 2 ** 20).to_bytes(4, "little") + b"x" * (6 * 2 ** 20))
    for junk in (b"", b"\x00\x01", b"\x00\x09\x00\x00abcd", b"\x00\x01\x00\x00\xff\xff\xff\xff"):
        with pytest.raises(InputError):
            block_from_cdr(junk)


@pytest.mark.skipif("fastrtps" not in os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"),
                    reason="the reader memory policy is set in the Fast DDS profile")
def test_monitor_node_fed_112_mb_blocks_refuses_them_and_keeps_its_memory(ros_env):
    psutil = pytest.importorskip("psutil")
    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import make_executor, pack_block, qos_profile

    K, N = 6, 1_000_000                       # 6 blocks of 10^6 samples x 14 channels = 112 MB each
    mon = spawn("monitor", ros_env, {})
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("big_block_publisher", context=ctx)
    ex = make_executor()
    try:
        pub = node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))
        ex = type(ex)(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 60
        while pub.get_subscription_count() < 1 and time.monotonic() < end and mon.poll() is None:
            ex.spin_once(timeout_sec=0.1)
        assert pub.get_subscription_count() >= 1, output(mon)
        time.sleep(1.0)
        proc = psutil.Process(mon.pid)
        rss0 = proc.memory_info().rss
        blk = np.zeros((N, len(CHANNELS)))
        blk[:, 1] = np.arange(N) * 1e-4
        msg = pack_block(blk)
        del blk
        peak = rss0
        for _ in range(K):
            pub.publish(msg)
            peak = max(peak, proc.memory_info().rss)
        end = time.monotonic() + 60
        while time.monotonic() < end and not pub.wait_for_all_acked(rclpy.duration.Duration(seconds=0.2)):
            peak = max(peak, proc.memory_info().rss)
        end = time.monotonic() + 20      # acked = in the reader's history: give the node time to take them
        while True:
            time.sleep(0.5)
            rss1 = proc.memory_info().rss
            if rss1 - rss0 < 30e6 or time.monotonic() > end:
                break
        assert mon.poll() is None, output(mon)
        growth = (rss1 - rss0) / 1e6
        print(f"monitor_node RSS {rss0 / 1e6:.0f} MB -> peak {peak / 1e6:.0f} MB -> {rss1 / 1e6:.0f} MB "
              f"after {K} blocks of 112 MB")
        assert growth < 30.0, f"monitor_node kept {growth:.0f} MB after {K} refused 112 MB blocks"
    finally:
        ex.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        stop(mon)
    log = output(mon)
    assert "sample block rejected" in log and "larger than" in log, log[-2000:]
    assert "Traceback" not in log


def test_trim_heap_gives_freed_heap_memory_back():
    """What every node does every 10 s (common.trim_heap): freed heap memory below a live block is
    kept by glibc until malloc_trim; after a backlog that was tens of MB per node."""
    psutil = pytest.importorskip("psutil")
    from valvetrain_twin.ros.common import trim_heap

    proc = psutil.Process()
    keep = []
    blobs = [bytes(1000 + i % 7) for i in range(100_000)]      # ~100 MB of 1 kB heap chunks
    keep.append(bytes(1000))                                    # one live chunk above them
    high = proc.memory_info().rss
    del blobs
    freed = proc.memory_info().rss
    if not trim_heap():
        pytest.skip("no glibc malloc_trim")
    trimmed = proc.memory_info().rss
    print(f"RSS {high / 1e6:.0f} MB, after free {freed / 1e6:.0f} MB, after trim_heap {trimmed / 1e6:.0f} MB")
    assert high - trimmed > 50e6, "the freed heap memory did not go back to the system"
    assert keep


def test_a_publisher_gives_the_memory_of_a_backlog_back(ros_env):
    """benchmarks/bench_backlog_memory.py: its reader frozen 4 s, a publisher's writer history fills
    with 100 kB blocks; once they are sent (every sample acknowledged) and the heap trimmed, the
    publisher is back within 15 MB of its start. With rmw's writer memory (PREALLOCATED_WITH_REALLOC) it kept +30-56 MB."""
    import json
    import subprocess
    import sys

    from conftest import REPO

    out = subprocess.run([sys.executable, str(REPO / "benchmarks" / "bench_backlog_memory.py"), "--json"],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    rss = res["rss_mb"]
    print("publisher RSS before / frozen reader / after / trimmed [MB]:", rss)
    assert rss[1] - rss[0] > 5, f"the backlog did not show ({rss}): the test does not test"
    assert res["all_acked"], f"monitor_node did not take the backlog within 26 s of its resume ({rss})"
    assert rss[3] - rss[0] < 15, f"the publisher kept {rss[3] - rss[0]:.0f} MB of its backlog"


_PUB_FAULTS = r"""
import os, resource, sys, time
import numpy as np
import rclpy
from std_msgs.msg import Float64MultiArray
from valvetrain_twin.contract import CHANNELS, channel_label, multiarray_to_cdr
from valvetrain_twin.ros.common import qos_profile, tune_malloc, use_twin_dds_profile
if sys.argv[1] == "tuned":
    assert tune_malloc()
use_twin_dds_profile()
rclpy.init()
node = rclpy.create_node("faults_pub")
pub = node.create_publisher(Float64MultiArray, "faults_blocks", qos_profile("samples"))
end = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < end:
    time.sleep(0.05)
time.sleep(0.5)
data = multiarray_to_cdr(np.ones((2520, len(CHANNELS))), ("sample", channel_label(CHANNELS)))
for _ in range(20):
    pub.publish(data)
    time.sleep(0.005)
f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(200):
    pub.publish(data)
    time.sleep(0.005)
print("FAULTS", resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0, flush=True)
"""

_SUB = r"""
import time, rclpy
from std_msgs.msg import Float64MultiArray
from valvetrain_twin.ros.common import make_executor, qos_profile, use_twin_dds_profile
use_twin_dds_profile()
rclpy.init()
node = rclpy.create_node("faults_sub")
node.create_subscription(Float64MultiArray, "faults_blocks", lambda m: None, qos_profile("samples"), raw=True)
ex = make_executor(); ex.add_node(node)
end = time.monotonic() + 40
while time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
"""


def test_tune_malloc_publishes_blocks_without_page_faults(ros_env):
    """ros.common.tune_malloc (every node at start): publishing 200 sample blocks of 2520 x 14 doubles
    (282 kB, what twin_node sends at 0.1°) to a reader in another process over real DDS. With glibc's
    own thresholds each published block cost the publisher tens of page faults (Fast DDS's DYNAMIC
    history allocates and frees every payload; bench_ros_overheads: 1150-1250 -> 700-800 µs a block);
    tuned, a small fraction of that. The user's own MALLOC_*_ setting is left alone."""
    import subprocess
    import sys

    from valvetrain_twin.ros.common import tune_malloc

    assert tune_malloc({"MALLOC_MMAP_THRESHOLD_": "1"}) is False          # the user's choice stays
    faults = {}
    for mode in ("default", "tuned"):
        sub = subprocess.Popen([sys.executable, "-c", _SUB], env=ros_env)
        try:
            out = subprocess.run([sys.executable, "-c", _PUB_FAULTS, mode], env=ros_env, capture_output=True,
                                 text=True, timeout=90)
        finally:
            sub.kill()
            sub.wait()
        line = [ln for ln in out.stdout.splitlines() if ln.startswith("FAULTS")]
        assert line, out.stdout + out.stderr
        faults[mode] = int(line[0].split()[1])
    print("page faults of the publisher for 200 blocks:", faults)
    assert faults["default"] > 2000, faults          # the cost this removes is there without it
    assert faults["tuned"] < faults["default"] / 4, faults


HEAP_SETTLED = """
import gc, sys, weakref
from rclpy.node import Node
from valvetrain_twin.ros.common import run_node
from valvetrain_twin.ros.ticks import create_tick

class Probe(Node):
    def __init__(self):
        super().__init__("heap_probe")
        self.done = False
        create_tick(self, 0.01, self.check)

    def check(self):
        class Cycle: pass
        a, b = Cycle(), Cycle()
        a.other, b.other = b, a
        ref = weakref.ref(a)
        del a, b
        gc.collect()
        print("frozen", gc.get_freeze_count(), "cycle collected", ref() is None, flush=True)
        self.done = True

sys.exit(run_node(Probe, name="heap_probe"))
"""


def test_run_node_freezes_the_start_ups_objects_and_still_collects_new_garbage(tmp_path, ros_env):
    """run_node moves what a started node holds into the collector's permanent generation (settle_heap:
    full collections no longer walk the start-up's objects, which stalled the stream on a quarter core,
    docs/benchmarks.md §7l), and cyclic garbage made afterwards is still collected (a real node process)."""
    import subprocess
    import sys

    script = tmp_path / "probe.py"
    script.write_text(HEAP_SETTLED)
    p = subprocess.run([sys.executable, str(script)], env=ros_env, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr
    line = [x for x in p.stdout.splitlines() if x.startswith("frozen")][0]
    frozen = int(line.split()[1])
    assert frozen > 10_000, line                 # rclpy, numpy and the package's modules: tens of thousands
    assert line.endswith("cycle collected True"), line



THAW = """
import gc, math, weakref
import numpy as np
from valvetrain_twin.config import load_config
from valvetrain_twin.dynamics import Stepper, load_valvetrain
from valvetrain_twin.ros.common import settle_heap

data, _ = load_config(None)
st = Stepper(load_valvetrain(data, valve="exhaust"), "ohc", 0.5)
w = 2100 / 60 * math.pi
st.reset(0.0, w, 0.0)
st.advance(2 * math.pi, w)
model = weakref.ref(st.model)

class Cycle:
    def __init__(self):
        self.tables = np.ones(1000)
        self.me = self                      # a cycle: only the collector frees it
c = Cycle()
cycle = weakref.ref(c)
settle_heap()                               # at start: both frozen with everything else
st.reconfigure(valvetrain=load_valvetrain(data, valve="exhaust"), model="2dof", spacing_deg=0.25)
st.advance(4 * math.pi, w)                  # the new model applied
del c
gc.collect()
print("old model alive", model() is not None)
print("cycle alive after collect", cycle() is not None)
settle_heap()
print("cycle alive after settle", cycle() is not None)
"""


def test_a_frozen_heap_still_frees_the_replaced_model_and_settle_heap_frees_cycles(tmp_path):
    """With the start-up frozen (settle_heap), the Stepper's model replaced by a parameter change is freed
    at once (reference counts: no cycle holds it, so sim_node need not thaw the heap on the executor); a
    frozen reference cycle survives collections until settle_heap is called again."""
    import subprocess
    import sys

    script = tmp_path / "thaw.py"
    script.write_text(THAW)
    p = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split("\n")[:3] == ["old model alive False", "cycle alive after collect True",
                                        "cycle alive after settle False"], p.stdout
