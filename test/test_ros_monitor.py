"""monitor_node across processes over real DDS (isolated localhost domain, ``ros_env``).

The test process publishes sample blocks with a float whose cam-angle range is known (the
synthetic recordings of ``_monitor_synth``) and the derived quantities; a real ``monitor_node``
process must report the float on ``valvetrain/events`` and as ERROR on ``diagnostics``, go STALE
within 1 s of the input stopping, refuse bad parameter changes with a reason, apply good ones, and
exit cleanly on SIGTERM.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import pytest

import _monitor_synth as syn

pytestmark = pytest.mark.ros

W_CAM = 2 * math.pi * 10.0
DERIVED = {"omega_n_rad_s": 2 * math.pi * 2000.0, "surge_hz": 733.0}   # far from any low order at 10 Hz cam


def _start_monitor(env, repo, tmp_path, *params: str) -> tuple[subprocess.Popen, object]:
    log = open(tmp_path / "monitor_node.log", "w")  # noqa: SIM115
    args = [sys.executable, "-m", "valvetrain_twin.ros.monitor_node", "--ros-args",
            "--params-file", str(repo / "config" / "monitor_node.yaml")]
    for p in params:
        args += ["-p", p]
    proc = subprocess.Popen(args, env=env, stdout=log, stderr=subprocess.STDOUT, cwd=str(repo))
    return proc, log


def _stop(proc: subprocess.Popen, log) -> int | None:
    rc = None
    try:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            rc = proc.wait(timeout=10)
        else:
            rc = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=5)
    finally:
        log.close()
    return rc


class Harness:
    """In-test node: publishes samples/derived, collects events and the monitor's diagnostics."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float64MultiArray, String

        from valvetrain_twin.ros.common import make_executor, qos_profile

        rclpy.init()
        self.rclpy = rclpy
        self.node = rclpy.create_node("monitor_test_harness")
        self.pub = self.node.create_publisher(Float64MultiArray, "valvetrain/samples", qos_profile("samples"))
        self.pub_derived = self.node.create_publisher(String, "valvetrain/derived", qos_profile("latched"))
        self.events: list[dict] = []
        self.diag: list[tuple[float, str, str, dict]] = []   # (t_monotonic, level, message, values)
        self.node.create_subscription(String, "valvetrain/events", lambda m: self.events.append(json.loads(m.data)),
                                      qos_profile("events"))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos_profile("diagnostics"))
        self.ex = make_executor()
        self.ex.add_node(self.node)

    def _on_diag(self, msg) -> None:
        from valvetrain_twin.ros.common import level_name

        for st in msg.status:
            if "valvetrain monitor" in st.name:
                self.diag.append((time.monotonic(), level_name(st.level), st.message,
                                  {kv.key: kv.value for kv in st.values}))

    def spin(self, seconds: float, until=None) -> bool:
        from valvetrain_twin.ros.common import spin_until

        return spin_until(self.ex, until, timeout=seconds, period=0.01)

    def wait_for_monitor(self, timeout: float = 30.0) -> None:
        ok = self.spin(timeout, lambda: self.pub.get_subscription_count() > 0 and bool(self.diag))
        assert ok, "monitor_node did not subscribe to valvetrain/samples / publish diagnostics in time"

    def publish_recording(self, rec, block: int = 120, pace_s: float = 0.005) -> None:
        from valvetrain_twin.ros.common import pack_block

        for i in range(0, len(rec), block):
            self.pub.publish(pack_block(rec[i:i + block]))
            self.spin(pace_s)

    def close(self) -> None:
        try:
            self.ex.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            if self.rclpy.ok():
                self.rclpy.shutdown()


def _float_recording():
    rec = syn.recording(6, W_CAM)
    syn.add_float(rec, 2, 150.0, 170.0, gap=0.3e-3, slope_n_per_deg=100.0)
    return rec


def test_monitor_node_reports_float_then_stale(ros_env, repo, tmp_path):
    from valvetrain_twin.ros.common import json_msg

    proc, log = _start_monitor(ros_env, repo, tmp_path, "stale_timeout_s:=0.5", "event_hold_s:=60.0")
    h = None
    try:
        h = Harness()
        h.pub_derived.publish(json_msg(DERIVED))
        h.wait_for_monitor()
        assert h.diag[-1][1] == "STALE"                # nothing received yet
        # the latched derived message reaches the monitor on its own time (it once came after the float's
        # diagnostics under CI): the stream starts once the monitor says it has Ω from it
        assert h.spin(10.0, lambda: h.diag[-1][3].get("Omega [rad/s]", "").endswith("(derived)")), h.diag[-1]
        h.publish_recording(_float_recording())
        t_stop = time.monotonic()
        assert h.spin(5.0, lambda: any(e["kind"] == "float" for e in h.events)), \
            (tmp_path / "monitor_node.log").read_text()
        floats = [e for e in h.events if e["kind"] == "float"]
        assert len(floats) == 1
        e = floats[0]
        assert e["cam_start_deg"] == pytest.approx(149.99, abs=1e-6)
        assert e["cam_end_deg"] == pytest.approx(170.01, abs=1e-6)
        assert e["crank_start_deg"] == pytest.approx(299.98, abs=1e-6)
        assert e["speed_rpm"] == pytest.approx(1200.0, rel=1e-9)
        assert e["min_contact_force_n"] == 0.0 and e["cycle"] == 2
        # diagnostics: ERROR with the float range while the input flows, Ω from the derived topic
        errors = [d for d in h.diag if d[1] == "ERROR" and d[0] <= t_stop + 0.3]
        assert errors and "valve float at cam 149.99-170.01" in errors[-1][2]
        assert errors[-1][3]["Omega [rad/s]"].startswith(f"{DERIVED['omega_n_rad_s']:.1f} (derived)")
        # input stopped -> STALE within 1 s (stale_timeout 0.5 s)
        assert h.spin(3.0, lambda: any(d[1] == "STALE" and d[0] > t_stop for d in h.diag))
        t_stale = min(d[0] for d in h.diag if d[1] == "STALE" and d[0] > t_stop)
        assert 0.3 <= t_stale - t_stop <= 1.0, t_stale - t_stop
        # 1 Hz while nothing changes
        n0 = len(h.diag)
        h.spin(2.2)
        assert 2 <= len(h.diag) - n0 <= 3
    finally:
        if h is not None:
            h.close()
        rc = _stop(proc, log)
    assert rc == 0, (tmp_path / "monitor_node.log").read_text()
    text = (tmp_path / "monitor_node.log").read_text()
    # the event logged once (the status-change line quotes it too, at INFO)
    assert sum(1 for ln in text.splitlines() if ln.startswith("[WARN]") and "valve float at cam" in ln) == 1
    assert "Traceback" not in text


def _set_params(node, executor_spin, target: str, params: list) -> list:
    from rcl_interfaces.srv import SetParameters

    cli = node.create_client(SetParameters, f"/{target}/set_parameters")
    assert executor_spin(10.0, cli.service_is_ready), "set_parameters service not available"
    fut = cli.call_async(SetParameters.Request(parameters=params))
    assert executor_spin(10.0, fut.done)
    return list(fut.result().results)


def _param(name: str, value):
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue

    if isinstance(value, str):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
    elif isinstance(value, int):
        v = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    return Parameter(name=name, value=v)


def test_monitor_node_parameters_validated_and_applied(ros_env, repo, tmp_path):
    proc, log = _start_monitor(ros_env, repo, tmp_path)
    h = None
    try:
        h = Harness()
        h.wait_for_monitor()
        res = _set_params(h.node, h.spin, "monitor_node", [_param("stale_timeout_s", 2.0)])
        assert not res[0].successful                              # outside the descriptor range
        res = _set_params(h.node, h.spin, "monitor_node", [_param("float_source", "magic")])
        assert not res[0].successful and "choose one of" in res[0].reason
        res = _set_params(h.node, h.spin, "monitor_node", [_param("resonance_band_pct", 0.0)])
        assert not res[0].successful and "resonance_band_pct" in res[0].reason
        res = _set_params(h.node, h.spin, "monitor_node", [_param("harmonic_max", 2.5)])
        assert not res[0].successful                              # wrong type
        # a good change takes effect: min span 30 deg hides the 20 deg float
        res = _set_params(h.node, h.spin, "monitor_node", [_param("float_min_span_deg", 30.0)])
        assert res[0].successful, res[0].reason
        h.publish_recording(_float_recording())
        h.spin(1.5)
        assert not [e for e in h.events if e["kind"] == "float"]
        assert proc.poll() is None                                # still alive after the refusals
    finally:
        if h is not None:
            h.close()
        rc = _stop(proc, log)
    assert rc == 0
    text = (tmp_path / "monitor_node.log").read_text()
    assert "parameter change refused" in text and "Traceback" not in text


# ------------------------------------------------------------- crank -> sim -> monitor, end to end over DDS
def _twin_run(ros_env, rpm: float, duration: float, monitor_params: dict | None = None):
    """crank_publisher (constant ``rpm``, no torsional fluctuation) -> sim_node (1dof exhaust, 0.5°) ->
    monitor_node, each its own process; returns (events, monitor_params JSON, derived JSON, diagnostics)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import String

    from _ros_helpers import Collector, output, spawn, stop
    from valvetrain_twin.ros.common import level_name

    col = Collector("e2e_collector")
    sim = mon = crank = None
    try:
        events = col.sub("valvetrain/events", String, "events", lambda m: json.loads(m.data))
        params = col.sub("valvetrain/monitor_params", String, "latched", lambda m: json.loads(m.data))
        derived = col.sub("valvetrain/derived", String, "latched", lambda m: json.loads(m.data))
        diag = col.sub("/diagnostics", DiagnosticArray, "diagnostics",
                       lambda m: [(level_name(s.level), s.message) for s in m.status if "valvetrain monitor" in s.name])
        sim = spawn("sim", ros_env, {"spacing_deg": 0.5})
        mon = spawn("monitor", ros_env, monitor_params or {})
        up = col.spin(60, until=lambda: (col.node.count_subscribers("valvetrain/samples") >= 1
                                         and col.node.count_subscribers("crank_angle") >= 1
                                         and bool(derived) and any(p[1]["cam_orders"]["amplitude_m_rad2"] for p in params))
                      or sim.poll() is not None or mon.poll() is not None)
        assert up and sim.poll() is None and mon.poll() is None, output(sim) + output(mon)
        crank = spawn("crank", ros_env, {"profile": "constant", "rpm": float(rpm), "duration": float(duration),
                                         "fluctuation_amplitudes_deg": [0.0, 0.0], "wait_for_subscribers": 1})
        col.spin(60, until=lambda: crank.poll() is not None)
        col.spin(1.5)
        assert crank.returncode == 0, output(crank)
        assert sim.poll() is None and mon.poll() is None
    finally:
        stop(crank, mon, sim)
        col.close()
    return [e for _, e in events], params[-1][1], derived[-1][1], [x for _, d in diag for x in d]


def _offline(derived: dict, rpm: float, duration: float, params: dict | None = None) -> list:
    """The same speed through the ROS-free Stepper + StreamMonitor (crank messages at 1 kHz, as live)."""
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import Stepper, load_valvetrain
    from valvetrain_twin.monitor import MonitorConfig, StreamMonitor, cam_orders_from_derived
    from valvetrain_twin.units import CRANK_PER_CAM, RPM

    data, _ = load_config(derived.get("config_file") or None, derived.get("overrides") or [])
    st = Stepper(load_valvetrain(data, valve=derived["valve"]), model=derived["model"],
                 spacing_deg=derived["spacing_deg"])
    w = rpm * RPM / CRANK_PER_CAM
    st.reset(cam_angle=0.0, cam_speed=w, time=0.0)
    m = StreamMonitor(MonitorConfig.from_params(params or {}), derived=derived, clock=None)
    m.set_cam_orders(*cam_orders_from_derived(derived))
    ev = []
    for i in range(1, int(duration * 1000) + 1):
        ev += m.feed(st.advance(cam_angle=w * i / 1000, cam_speed=w, time=i / 1000))
    return [e.to_dict() for e in ev]


def test_overspeed_through_the_twin_reports_float_at_the_stepper_cam_angles(ros_env):
    """2600 rpm (past the dynamic separation speed): the live twin reports float every cycle at the
    cam-angle ranges the ROS-free Stepper + StreamMonitor give at that speed (settled cycles, within
    one 0.5° sample spacing), at the right speed, and the monitor's verdict is ERROR."""
    rpm, T = 2600.0, 2.0
    live, params, derived, diag = _twin_run(ros_env, rpm, T)
    floats = [e for e in live if e["kind"] == "float"]
    assert floats, live[:3]
    first = min(e["cycle"] for e in floats)
    settled = [e for e in floats if e["cycle"] >= first + 10]          # the start from rest has rung out
    off = [e for e in _offline(derived, rpm, T) if e["kind"] == "float"]
    off_settled = [e for e in off if e["cycle"] >= 10]
    patterns = sorted({(round(e["cam_start_deg"], 1), round(e["cam_end_deg"], 1)) for e in off_settled})
    assert 1 <= len(patterns) <= 3 and len(settled) >= 10
    seen, off_pattern = set(), []
    for e in settled:
        near = [p for p in patterns if abs(e["cam_start_deg"] - p[0]) <= 0.5 and abs(e["cam_end_deg"] - p[1]) <= 0.5]
        if near:
            seen.add(near[0])
        else:
            off_pattern.append((e["cycle"], round(e["cam_start_deg"], 2), round(e["cam_end_deg"], 2)))
        assert e["speed_rpm"] == pytest.approx(rpm, abs=1.0)
        assert e["crank_start_deg"] == pytest.approx(2 * e["cam_start_deg"], abs=1e-6)
    # on 2 shared cores a late crank message can make sim_node resynchronise (it says so on its
    # diagnostics), and the dynamics ring again for a few cycles: allow a few such floats, not more
    assert len(off_pattern) <= 0.2 * len(settled), (off_pattern[:5], patterns)
    assert seen == set(patterns)                                       # every float phase of the cycle
    assert any(lv == "ERROR" and "valve float at cam" in msg for lv, msg in diag)
    assert params["params"]["float_force_threshold_n"] == 1.0


def test_speed_at_a_harmonic_of_the_surge_reports_resonance(ros_env):
    """A constant speed at which a strong cam order k (the strongest met below overspeed) puts k·ω on
    the spring-surge frequency: the live monitor reports that resonance once, with the order's
    amplitude from the cam spectrum, and WARNs; the weak orders around it are not flagged."""
    from valvetrain_twin import demo
    from valvetrain_twin.monitor import cam_orders_from_derived
    from valvetrain_twin.units import CRANK_PER_CAM, RPM

    d0 = demo.valvetrain_derived()
    amps = cam_orders_from_derived({"valve": "exhaust"})[0]
    idle, _, over = demo.engine_speeds()
    rpm = demo.resonance_rpm(d0, idle, over, kmax=20, amplitudes=amps, min_fraction=0.02)
    k = round(2 * math.pi * d0["surge_hz"] / (rpm * RPM / CRANK_PER_CAM))
    assert amps[k - 1] / amps.max() > 0.1                              # a strong order, not a 2 % one
    live, params, derived, diag = _twin_run(ros_env, rpm, 1.5, {"harmonic_max": 20})
    res = [e for e in live if e["kind"] == "resonance"]
    assert [(e["order"], e["target"]) for e in res] == [(k, "surge")], res
    e = res[0]
    assert e["target_hz"] == pytest.approx(derived["surge_hz"]) and abs(e["detuning"]) < 1e-3
    assert e["relative_amplitude"] == pytest.approx(amps[k - 1] / amps.max(), rel=1e-9)
    assert e["speed_rpm"] == pytest.approx(rpm, abs=1.0)
    assert any(lv == "WARN" and f"order {k} x omega" in msg for lv, msg in diag)
    assert params["params"]["harmonic_max"] == 20 and "exhaust" in params["cam_orders"]["source"]
    off = [x for x in _offline(derived, rpm, 1.5, {"harmonic_max": 20}) if x["kind"] == "resonance"]
    assert [(x["order"], x["target"]) for x in off] == [(k, "surge")]
