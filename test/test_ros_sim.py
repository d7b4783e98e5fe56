"""sim_node over real DDS between processes: every sample in order, runtime parameters, bad crank input."""

from __future__ import annotations

import json
import math
import time

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from valvetrain_twin.contract import CHANNEL_INDEX, N_CHANNELS
from valvetrain_twin.units import DEG, RPM

pytestmark = pytest.mark.ros
TH = CHANNEL_INDEX["cam_angle"]


def _subs(col):
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from valvetrain_twin.ros.common import level_name, stamp_to_sec, unpack_block

    blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", lambda m: unpack_block(m)[0])
    crank = col.sub("crank_angle", JointState, "sensor", lambda m: (stamp_to_sec(m.header.stamp), m.position[0] if len(m.position) else math.nan))
    derived = col.sub("valvetrain/derived", String, "latched", lambda m: json.loads(m.data))
    js = col.sub("valvetrain/joint_states", JointState, "sensor", lambda m: (list(m.name), list(m.position)))
    diag = col.sub("/diagnostics", DiagnosticArray, "diagnostics",
                   lambda m: {s.name: (level_name(s.level), s.message, {k.key: k.value for k in s.values})
                              for s in m.status})
    return blocks, crank, derived, js, diag


def _wait_sim_up(col, sim, timeout=60):
    ok = col.spin(timeout, until=lambda: col.node.count_publishers("valvetrain/samples") >= 1 or sim.poll() is not None)
    assert ok and sim.poll() is None, output(sim)


def test_every_sample_in_order_and_latched_derived(ros_env):
    col = Collector()
    sim = crank = None
    try:
        blocks, cr, derived, js, diag = _subs(col)
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5})
        _wait_sim_up(col, sim)
        crank = spawn("crank", ros_env, {"profile": "ramp", "low_rpm": 900.0, "high_rpm": 2100.0, "ramp_s": 2.5,
                                         "duration": 2.5, "wait_for_subscribers": 2})
        col.spin(40, until=lambda: crank.poll() is not None)
        col.spin(1.5)
        assert crank.returncode == 0, output(crank)
        assert sim.poll() is None
    finally:
        stop(crank, sim)
        col.close()
    a = np.vstack([b for _, b in blocks])
    assert a.shape[1] == N_CHANNELS and np.isfinite(a).all()
    th = a[:, TH]
    np.testing.assert_allclose(np.diff(th), 0.5 * DEG, rtol=1e-9)          # uniform, in order, no gap
    th0, th1 = cr[0][1][1] / 2, cr[-1][1][1] / 2                              # crank -> cam
    assert len(th) == math.floor(th1 / (0.5 * DEG) + 1e-9) - math.floor(th0 / (0.5 * DEG) + 1e-9)
    assert np.all(np.diff(a[:, CHANNEL_INDEX["time"]]) > 0)
    speed = a[:, CHANNEL_INDEX["cam_speed"]] * 2 / RPM
    assert speed.min() == pytest.approx(900, rel=0.03) and speed.max() == pytest.approx(2100, rel=0.03)
    # latched derived reached a late joiner (we subscribed before sim started, so also check content)
    d = derived[-1][1]
    assert d["model"] == "1dof" and d["spacing_deg"] == 0.5 and d["f_n_hz"] > 0
    assert [c["name"] for c in d["channels"]][:2] == ["time", "cam_angle"]
    assert js and js[-1][1][0] == ["camshaft", "valve"]
    # joint_states is a display topic, throttled to joint_states_rate_hz (20 Hz) while blocks come at ~200 Hz
    # (sim_node published them between the first crank stamp, wall time at time_scale 1, and the last receipt)
    window = max(t for t, _ in js) - cr[0][1][0]
    assert len(js) < len(blocks) and len(js) <= 20.0 * window + 2, (len(js), len(blocks), window)
    assert diag[-1][1]["sim_node: crank input"][0] in ("OK", "STALE")


def _set_params(col, params, timeout=15.0):
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = col.node.create_client(SetParameters, "/sim_node/set_parameters")
    assert col.spin(20, until=cli.service_is_ready)
    fut = cli.call_async(SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                           for k, v in params.items()]))
    assert col.spin(timeout, until=fut.done)
    return fut.result().results


def test_runtime_parameter_changes(ros_env):
    col = Collector()
    sim = crank = None
    try:
        blocks, cr, derived, js, diag = _subs(col)
        sim = spawn("sim", ros_env)
        _wait_sim_up(col, sim)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1500.0, "duration": 30.0,
                                         "wait_for_subscribers": 2})
        col.spin(20, until=lambda: len(blocks) > 20)
        r = _set_params(col, {"spacing_deg": 0.25})
        assert r[0].successful, r[0].reason
        n_change = len(blocks)
        for bad, why in (({"model": "7dof"}, "7dof"), ({"spacing_deg": 50.0}, ""),
                         ({"set": ["valvetrains.exhaust.no_such_key=1.0"]}, "no_such_key"),
                         ({"valve": "sideways"}, "sideways")):
            res = _set_params(col, bad)
            assert not res[0].successful, bad
            assert why in res[0].reason
        col.spin(1.0)
        assert sim.poll() is None
    finally:
        stop(crank, sim)
        col.close()
    sp = [np.diff(b[:, TH]) / DEG for _, b in blocks if len(b) > 1]
    assert all(np.allclose(s, 0.5) for s in sp[:n_change - 1])
    assert np.allclose(sp[-1], 0.25)                            # applied, and only from a block boundary
    assert all(np.allclose(s, 0.5) or np.allclose(s, 0.25) for s in sp)
    assert derived[-1][1]["spacing_deg"] == 0.25                # re-latched after the change


def test_bad_crank_input_never_crashes_and_is_reported(ros_env):
    from sensor_msgs.msg import JointState

    from valvetrain_twin.ros.common import qos_profile, sec_to_stamp

    col = Collector()
    sim = None
    try:
        blocks, cr, derived, js, diag = _subs(col)
        sim = spawn("sim", ros_env, {"stale_s": 0.5})
        _wait_sim_up(col, sim)
        pub = col.node.create_publisher(JointState, "crank_angle", qos_profile("sensor"))
        col.spin(10, until=lambda: pub.get_subscription_count() >= 1)
        w = 1500 * RPM
        t0 = time.time()

        def send(t, phi, v=w, name="crankshaft"):
            m = JointState()
            sec_to_stamp(t0 + t, m.header.stamp)
            m.name, m.position, m.velocity = [name], [phi], [v]
            pub.publish(m)
            time.sleep(5e-4)
            col.executor.spin_once(timeout_sec=0.0)

        seq = [(k * 1e-3, w * k * 1e-3) for k in range(300)]
        bad = [(0.3, math.nan), (0.3, math.inf), (0.299, w * 0.299),                # NaN, inf, duplicate
               (0.1, w * 0.1), (0.3005, w * 0.3 - 40 * DEG),                         # out of order, jump back
               (0.301, w * 0.3 + 180 * DEG)]                                          # skip
        for t, p in seq:
            send(t, p)
        for t, p in bad:
            send(t, p)
        send(0.302, w * 0.3 + 180 * DEG, v=-1.0)  # negative speed: speed from the angle steps
        for k in range(1, 100):                   # a stall: angle frozen, speed 0
            send(0.302 + k * 1e-3, w * 0.3 + 180 * DEG, v=0.0)
        for k in range(1, 300):                   # and resume
            send(0.401 + k * 1e-3, w * (0.3 + k * 1e-3) + 180 * DEG + 0.5)
        col.spin(0.3)
        pub.publish(JointState())                 # an empty message
        col.spin(3.0)                              # input stops -> STALE
        assert sim.poll() is None, output(sim)
    finally:
        stop(sim)
        col.close()
    log = output(sim)
    a = np.vstack([b for _, b in blocks])
    assert np.isfinite(a).all() and len(a) > 100
    levels = [d["sim_node: crank input"] for _, d in diag]
    assert any(lv == "WARN" for lv, _, _ in levels)
    assert levels[-1][0] == "STALE"
    counts = levels[-1][2]
    for kind in ("nonfinite", "duplicate", "out_of_order", "jump_back", "skip", "stall"):
        assert int(counts[f"{kind}_count"]) >= 1, (kind, counts)
        assert log.count(f"crank input: {kind}") == 1, (kind, log)   # logged once
    assert int(counts["nonfinite_count"]) == 2


def test_bad_start_parameter_is_one_line(ros_env):
    p = spawn("sim", ros_env, {"model": "7dof"})
    try:
        p.wait(60)
        out = output(p)
    finally:
        stop(p)
    assert p.returncode == 2 and "7dof" in out and "Traceback" not in out


@pytest.mark.parametrize("node", ["sim", "monitor", "crank"])
def test_malformed_params_file_is_one_error_naming_the_file(ros_env, tmp_path, node):
    """Was an RCLError traceback and exit 1 (issue 11 §8)."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("sim_node:\n  ros__parameters:\n    spacing_deg: [1, 2\n")
    p = spawn(node, ros_env, params_file=bad)
    try:
        p.wait(60)
        out = output(p)
    finally:
        stop(p)
    assert p.returncode == 2, out
    assert "Traceback" not in out and "error: the ROS arguments were refused" in out and str(bad) in out


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_clean_shutdown_on_signal(ros_env, sig):
    import signal

    col = Collector()
    sim = None
    try:
        sim = spawn("sim", ros_env)
        _wait_sim_up(col, sim)
        sim.send_signal(getattr(signal, sig))
        sim.wait(20)
        out = output(sim)
    finally:
        stop(sim)
        col.close()
    assert sim.returncode == 0 and "stopping:" in out and "Traceback" not in out
