"""Bad ROS parameter changes at runtime (issue 6 §1): refused, the old value kept, the reason returned.

Every node of the twin over real DDS (isolated domain, ``ros_env``): a SetParameters call with a value
out of range, of the wrong type, NaN / inf, or one that would make the model invalid must come back
``successful = False`` with a reason naming the fault; a GetParameters call afterwards must still
return the old value, the node must keep running and keep using it (sim_node: the sample spacing of
the stream is unchanged). test_ros_sim.py / test_ros_monitor.py hold the happy paths (a good change
applied from the next block) and a first set of refusals; these are the rows they do not cover.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from _ros_helpers import Collector, output, spawn, stop
from valvetrain_twin.contract import CHANNEL_INDEX
from valvetrain_twin.units import DEG

pytestmark = pytest.mark.ros
TH = CHANNEL_INDEX["cam_angle"]


def _ready(col, node: str, srv: str, timeout: float = 60.0):
    from rcl_interfaces.srv import GetParameters, SetParameters

    cls = {"set": SetParameters, "get": GetParameters}[srv]
    cli = col.node.create_client(cls, f"/{node}/{srv}_parameters")
    assert col.spin(timeout, until=cli.service_is_ready), f"/{node}/{srv}_parameters not available"
    return cli


def set_params(col, node: str, params: dict, timeout: float = 90.0) -> list:
    """SetParameters on ``node``: one result (successful, reason) per parameter, in order."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter

    cli = _ready(col, node, "set")
    req = SetParameters.Request(parameters=[Parameter(k, value=v).to_parameter_msg() for k, v in params.items()])
    fut = cli.call_async(req)
    assert col.spin(timeout, until=fut.done), f"set_parameters on {node} did not answer"
    return list(fut.result().results)


def get_params(col, node: str, names: list[str], timeout: float = 90.0) -> dict:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    cli = _ready(col, node, "get")
    fut = cli.call_async(GetParameters.Request(names=list(names)))
    assert col.spin(timeout, until=fut.done), f"get_parameters on {node} did not answer"
    return {n: parameter_value_to_python(v) for n, v in zip(names, fut.result().values)}


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


def check_refusals(col, node: str, cases: list[tuple[dict, str]]) -> list[str]:
    """Each case ({name: bad value}, text the reason must contain): refused, old value kept.
    Returns the reasons (for the report)."""
    names = sorted({k for params, _ in cases for k in params})
    before = get_params(col, node, names)
    reasons = []
    for params, why in cases:
        res = set_params(col, node, params)
        assert len(res) == len(params)
        for r in res:
            assert not r.successful, (node, params)
            assert r.reason.strip(), (node, params, "no reason")
            assert why.lower() in r.reason.lower(), (node, params, r.reason)
            reasons.append(r.reason)
        now = get_params(col, node, list(params))
        for k in params:
            assert _same(now[k], before[k]), (node, k, before[k], now[k])   # the old value is kept
    return reasons


def test_sim_node_refuses_bad_changes_and_keeps_running_on_the_old_values(ros_env):
    from std_msgs.msg import Float64MultiArray

    from valvetrain_twin.ros.common import unpack_block

    col = Collector()
    sim = crank = None
    try:
        blocks = col.sub("valvetrain/samples", Float64MultiArray, "samples", lambda m: unpack_block(m)[0])
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5})
        assert col.spin(60, until=lambda: col.node.count_publishers("valvetrain/samples") >= 1 or sim.poll() is not None)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1500.0, "duration": 60.0,
                                         "wait_for_subscribers": 1})
        assert col.spin(30, until=lambda: len(blocks) > 10), output(sim)
        reasons = check_refusals(col, "sim_node", [
            # out of the descriptor range
            ({"spacing_deg": 0.0005}, "spacing_deg"),
            ({"block_min_samples": 0}, "block_min_samples"),
            # inside the descriptor range but not a usable spacing for the dynamics / not a number
            ({"spacing_deg": 7.5}, "spacing"),
            ({"spacing_deg": math.nan}, "spacing"),
            ({"spacing_deg": math.inf}, "spacing"),
            # wrong type
            ({"spacing_deg": "0.25"}, "type"),
            ({"model": 2}, "type"),
            ({"set": "valvetrains.exhaust.valve.mass_kg=0.2"}, "type"),
            # a change that would make the model invalid
            ({"set": ["valvetrains.exhaust.valve.mass_kg=-0.2"]}, "mass_kg"),
            ({"set": ["valvetrains.exhaust.valve.mass_kg=nan"]}, "mass_kg"),
            ({"set": ["valvetrains.exhaust.springs.0.rate_n_per_mm=0.0"]}, "rate_n_per_mm"),
            ({"set": ["valvetrains.exhaust.springs.0.rate_n_per_mm=abc"]}, "rate_n_per_mm"),
            ({"config_file": "/nonexistent/dmu.yaml"}, "dmu.yaml"),
            # a file outside the allowed roots is not even read (anyone on the domain may send this)
            ({"config_file": "/etc/hostname"}, "allowed_config_roots"),
            ({"model": "ohcc"}, "ohcc"),
            # read-only settings
            ({"jump_tol_deg": 5.0}, "read-only"),
            ({"stale_s": 2.0}, "read-only"),
        ])
        n0 = len(blocks)
        assert col.spin(20, until=lambda: len(blocks) > n0 + 20), "samples stopped after the refusals"
        assert sim.poll() is None, output(sim)
    finally:
        stop(crank, sim)
        col.close()
    log = output(sim)
    assert "Traceback" not in log
    steps = np.concatenate([np.diff(b[:, TH]) for _, b in blocks if len(b) > 1])
    np.testing.assert_allclose(steps, 0.5 * DEG, rtol=1e-9)     # the old spacing, all along
    assert any("finite" in r or "nan" in r.lower() for r in reasons)


def test_monitor_node_refuses_non_finite_and_out_of_range_changes(ros_env, repo):
    mon = None
    col = Collector()
    try:
        mon = spawn("monitor", ros_env, params_file=repo / "config" / "monitor_node.yaml")
        check_refusals(col, "monitor_node", [
            ({"float_force_threshold_n": math.nan}, "float_force_threshold_n"),
            ({"float_force_threshold_n": math.inf}, "float_force_threshold_n"),
            ({"float_force_threshold_n": -1.0}, "float_force_threshold_n"),
            ({"float_min_span_deg": "2"}, "type"),
            ({"harmonic_max": 0}, "harmonic_max"),
            ({"delta_d_limit": 0.0}, "delta_d_limit"),
            ({"max_gap_deg": math.nan}, "max_gap_deg"),
            ({"omega_source": "guess"}, "choose one of"),
            ({"stale_timeout_s": 0.0}, "stale_timeout_s"),
            ({"diagnostics_period_s": 2.0}, "read-only"),
        ])
        assert mon.poll() is None, output(mon)
    finally:
        stop(mon)
        col.close()
    assert mon.returncode == 0 and "Traceback" not in output(mon)


def test_crank_publisher_and_recorder_refuse_every_runtime_change(ros_env, tmp_path):
    """Their parameters are read-only (a profile changed mid-run would break the angle's continuity;
    the bag's settings are fixed once it is open)."""
    import subprocess
    import sys

    col = Collector()
    crank = rec = None
    try:
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": 1200.0})
        rec = subprocess.Popen([sys.executable, "-m", "valvetrain_twin.ros.recorder_node", "--ros-args",
                                "-p", f"output:={tmp_path / 'bag'}"], env=ros_env, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        check_refusals(col, "crank_publisher", [
            ({"rpm": 2000.0}, "read-only"), ({"rpm": math.nan}, "read-only"), ({"rpm": -5.0}, "read-only"),
            ({"time_scale": 1000.0}, "read-only"), ({"profile": 3}, "read-only"),
        ])
        check_refusals(col, "recorder", [
            ({"output": str(tmp_path / "other")}, "read-only"), ({"flush_period_s": 0.0}, "read-only"),
        ])
        time.sleep(0.3)
        assert crank.poll() is None and rec.poll() is None
    finally:
        stop(crank, rec)
        col.close()
    assert crank.returncode == 0 and rec.returncode == 0
    assert not (tmp_path / "other").exists()


def _start(env, node, params):
    """Start ``node`` with ``params`` and wait for it to exit: (exit code, its output)."""
    p = spawn(node, env, params)
    try:
        p.wait(60)
        out = output(p)
    finally:
        stop(p)
    return p.returncode, out


@pytest.mark.parametrize("params, why", [
    ({"rpm": math.nan, "profile": "constant"}, "rpm"),
    ({"low_rpm": 900.0, "high_rpm": math.inf}, "high_rpm"),
    ({"time_scale": math.nan}, "time_scale"),
])
def test_crank_publisher_non_finite_start_parameter_is_one_line(ros_env, params, why):
    """rclpy's range check lets NaN through (it compares): the node must still refuse it."""
    code, out = _start(ros_env, "crank", params)
    assert code == 2, out
    assert why in out and "Traceback" not in out


@pytest.mark.parametrize("node, params, why", [
    ("crank", {"rpm": 20000.0, "profile": "constant"}, "rpm"),
    ("crank", {"rate_hz": "fast"}, "rate_hz"),
    ("sim", {"spacing_deg": 7.5}, "spacing_deg"),
    ("sim", {"block_max_samples": 0}, "block_max_samples"),
    ("monitor", {"harmonic_max": 1.5}, "harmonic_max"),
])
def test_out_of_range_or_mistyped_start_parameter_is_one_line(ros_env, node, params, why):
    code, out = _start(ros_env, node, params)
    assert code == 2, out
    assert why in out and "Traceback" not in out
    assert len([ln for ln in out.splitlines() if "error" in ln.lower()]) == 1, out
