"""A valvetrain loaded by a parameter change does not stop the crank input (issue 11 §7).

Real processes over real DDS (``ros_env``): crank_publisher at 1500 rpm -> sim_node, a collector
in this process. A SetParameters call names a 1 MiB config file (the shipped valvetrain padded
with comment lines, valid; PyYAML needs seconds for it on this machine). The check runs in
sim_node's parameter-service worker: the sample blocks keep coming while it runs (no gap in the
sample stream's cam angle, no gap in their arrival longer than ``MAX_GAP_S``, 100 ms, or on a
machine noisier than that, twice the largest gap seen without a check), and the reply is
the truthful result once the check is done (successful; the parameter then holds the new file and
valvetrain/derived names it). A refusal of a large file (a negative overspeed at its end) comes back
``successful = false`` with the loader's reason, the old file kept, the stream likewise unbroken.
Before the fix the executor was held for the whole check (4.3-4.8 s for 1 MiB): no block arrived.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from test_ros_params_bad import _ready, get_params
from valvetrain_twin.config import MAX_YAML_BYTES, default_config_path
from valvetrain_twin.contract import CHANNEL_INDEX
from valvetrain_twin.units import DEG

pytestmark = pytest.mark.ros
TH = CHANNEL_INDEX["cam_angle"]
#: largest gap between two sample blocks arriving while the large config is checked [s wall]
MAX_GAP_S = 0.1


def _big_config(path, bad_tail: bool = False):
    """The shipped valvetrain YAML padded with comments to just under the size limit (valid);
    ``bad_tail``: with an engine section at the end whose overspeed is negative (YAML keeps the last
    of two equal keys), so that only the whole parse and the load find it."""
    src = default_config_path().read_bytes()
    tail = b"engine: {overspeed_rpm: -5.0}\n" if bad_tail else b""
    line = b"# padding: the check must not hold the node's executor " + b"x" * 40 + b"\n"
    n = (MAX_YAML_BYTES - 4096 - len(src) - len(tail)) // len(line)
    path.write_bytes(src + line * n + tail)
    return path


def _call_while_streaming(col, blocks, arrivals, params: dict, timeout: float = 120.0):
    """SetParameters(params) while the stream runs: (result, wall seconds to the reply, the arrival
    times of the blocks during the call)."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = _ready(col, "sim_node", "set")
    n0 = len(arrivals)
    t0 = time.monotonic()
    fut = cli.call_async(SetParameters.Request(
        parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]))
    assert col.spin(timeout, until=fut.done), "set_parameters did not answer"
    t1 = time.monotonic()
    during = [t for t in arrivals[n0:] if t <= t1]
    return fut.result().results[0], t1 - t0, [t0, *during, t1], blocks[n0:]


def _baseline_gap(col, arrivals, seconds: float) -> float:
    """Largest gap between block arrivals over ``seconds`` with no check running (this machine's own
    scheduling noise: the tests run niced beside other jobs)."""
    n0 = len(arrivals)
    t0 = time.monotonic()
    col.spin(seconds)
    return float(np.diff([t0, *arrivals[n0:], time.monotonic()]).max())


def _check_unbroken(times, blks, what: str, baseline: float):
    """No hole in the stream, and no gap longer than MAX_GAP_S, or (on a machine whose own noise is
    larger) than twice the largest gap seen without a check."""
    gaps = np.diff(times)
    k = int(np.argmax(gaps))
    print(f"{what}: {len(blks)} blocks, largest gap {gaps[k] * 1e3:.0f} ms at {times[k] - times[0]:.2f} s of "
          f"{times[-1] - times[0]:.2f} s (without a check: {baseline * 1e3:.0f} ms)")
    assert len(blks) > 20, f"{what}: only {len(blks)} blocks while the check ran"
    limit = max(MAX_GAP_S, 2.0 * baseline)
    assert gaps.max() < limit, f"{what}: a gap of {gaps.max():.3f} s in the blocks while the check ran"
    th = np.concatenate([b[:, TH] for b in blks])
    np.testing.assert_allclose(np.diff(th), 0.5 * DEG, rtol=1e-6, err_msg=f"{what}: a hole in the stream")


def test_a_large_config_is_checked_off_the_executor_and_the_reply_is_truthful(ros_env, tmp_path):
    from std_msgs.msg import Float64MultiArray, String

    from valvetrain_twin.ros.common import parse_json_msg, qos_profile, unpack_block

    good = _big_config(tmp_path / "big_good.yaml")
    bad = _big_config(tmp_path / "big_bad.yaml", bad_tail=True)
    col = Collector()
    sim = crank = None
    arrivals: list[float] = []
    blocks: list = []

    def keep(m):
        arrivals.append(time.monotonic())
        blocks.append(unpack_block(m)[0])

    try:
        col.node.create_subscription(Float64MultiArray, "valvetrain/samples", keep, qos_profile("samples"))
        derived = col.sub("valvetrain/derived", String, "latched", parse_json_msg)
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5, "allowed_config_roots": [str(tmp_path)]})
        assert col.spin(60, until=lambda: col.node.count_publishers("valvetrain/samples") >= 1
                        or sim.poll() is not None), output(sim)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1500.0, "duration": 90.0,
                                         "wait_for_subscribers": 1})
        assert col.spin(30, until=lambda: len(blocks) > 50), output(sim)

        base = _baseline_gap(col, arrivals, 4.0)
        res, took, times, blks = _call_while_streaming(col, blocks, arrivals, {"config_file": str(bad)})
        assert not res.successful and "overspeed_rpm" in res.reason, res.reason
        _check_unbroken(times, blks, "refused 1 MiB config", base)
        assert get_params(col, "sim_node", ["config_file"])["config_file"] == ""   # the old value kept

        res, took, times, blks = _call_while_streaming(col, blocks, arrivals, {"config_file": str(good)})
        assert res.successful, res.reason
        assert took > 0.5, f"the 1 MiB config was checked in {took:.2f} s: the test does not load the executor"
        _check_unbroken(times, blks, "accepted 1 MiB config", base)
        assert get_params(col, "sim_node", ["config_file"])["config_file"] == str(good)
        assert col.spin(10, until=lambda: any(d.get("config_file") == str(good) for _, d in derived))
        n0 = len(blocks)
        assert col.spin(20, until=lambda: len(blocks) > n0 + 20), "samples stopped after the change"
        assert sim.poll() is None, output(sim)
    finally:
        stop(crank, sim)
        col.close()
    log = output(sim)
    assert "Traceback" not in log
    print(*[ln for ln in log.splitlines() if "on the executor" in ln], sep="\n")
    print(f"1 MiB config checked in {took:.2f} s; largest block gap meanwhile {np.diff(times).max() * 1e3:.0f} ms")


def test_the_monitor_loads_the_cam_spectrum_of_a_large_config_off_the_executor(ros_env, tmp_path):
    """monitor_node reads the config a valvetrain/derived message names (for the cam spectrum): the
    callback returns at once, the worker loads the 1 MiB file, the next tick swaps the orders in.
    Before, the callback itself took the whole load (seconds) on the executor thread."""
    import json

    import rclpy
    from rclpy.context import Context
    from std_msgs.msg import String

    from valvetrain_twin.ros.monitor_node import MonitorNode

    big = _big_config(tmp_path / "big_good.yaml")
    ctx = Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = MonitorNode(context=ctx, parameter_overrides=[
            rclpy.parameter.Parameter("allowed_config_roots", value=[str(tmp_path)])])
        assert node.mon.effective()["cam_orders"]["source"] != f"{big}: exhaust"
        msg = String(data=json.dumps({"valve": "exhaust", "config_file": str(big), "overrides": [],
                                      "omega_n_rad_s": 3000.0}))
        t0 = time.monotonic()
        node._on_derived(msg)
        took = time.monotonic() - t0
        assert took < 0.2, f"the derived callback held the executor {took:.3f} s"
        end = time.monotonic() + 60
        while node.mon.effective()["cam_orders"]["source"] != f"{big}: exhaust" and time.monotonic() < end:
            time.sleep(0.02)
            node._tick()                 # what the executor's 50 ms timer does
        loaded = time.monotonic() - t0
        eff = node.mon.effective()["cam_orders"]
        assert eff["source"] == f"{big}: exhaust", eff["source"]
        assert any(a > 0 for a in eff["amplitude_m_rad2"])
        assert loaded > 0.2, f"loaded in {loaded:.2f} s: the file is not large enough to show the point"
        print(f"derived callback {took * 1e3:.1f} ms; cam spectrum of the 1 MiB config in {loaded:.2f} s")
    finally:
        if node is not None:
            node.on_shutdown()
            node.destroy_node()
        rclpy.shutdown(context=ctx)
