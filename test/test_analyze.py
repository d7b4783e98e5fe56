"""``analyze``: bag -> per-cycle arrays, the live monitor's events found again, peaks, separation speed,
harmonic orders, files; truncated / foreign bags; the model against a bag."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from valvetrain_twin.analysis.bag_analysis import analyze_bag, harmonic_orders, load_bag, per_cycle
from valvetrain_twin.cli import main as cli_main
from valvetrain_twin.contract import CHANNEL_INDEX as CI, CHANNELS, N_CHANNELS
from valvetrain_twin.errors import BagError
from valvetrain_twin.record.bag import BagWriter
from benchmarks._synthetic_bags import string_msg, twin_messages, write_synthetic_bag

FLOAT_RPM = 1800.0


def _with_live_events(msgs):
    """Add what a live monitor_node would have published on valvetrain/events while the run went on."""
    from valvetrain_twin.monitor import StreamMonitor

    mon = StreamMonitor(derived=json.loads(msgs[0][2].data), clock=None)
    out = []
    for topic, t, m in msgs:
        out.append((topic, t, m))
        if topic == "valvetrain/samples":
            for e in mon.feed(m.data.reshape(-1, N_CHANNELS), CHANNELS):
                out.append(("valvetrain/events", t + 1, string_msg(e.to_dict())))
    return out, mon


@pytest.fixture(scope="module")
def ramp_bag(tmp_path_factory):
    p = tmp_path_factory.mktemp("an") / "ramp"
    msgs, mon = _with_live_events(twin_messages(rpm_start=600, rpm_end=2400, duration=4.0, float_rpm=FLOAT_RPM))
    write_synthetic_bag(p, msgs, compression="zstd")
    return p, mon


def test_per_cycle_folding_is_exact():
    msgs = twin_messages(rpm_start=900, duration=1.0, spacing_deg=0.5)
    s = np.vstack([m.data.reshape(-1, N_CHANNELS) for t, _, m in msgs if t == "valvetrain/samples"])
    c = per_cycle(s)
    assert c.angle.size == 720 and math.isclose(math.degrees(c.spacing), 0.5)
    # every sample lands in its own (cycle, bin): nothing lost or doubled
    assert np.isfinite(c.data["cam_angle"]).sum() == s.shape[0]
    i = 3
    np.testing.assert_allclose(c.data["cam_angle"][i] - 2 * np.pi * c.index[i], c.angle, atol=1e-9)
    np.testing.assert_allclose(c.speed_rpm[c.complete], 900.0, rtol=1e-9)


def test_harmonic_orders_of_a_known_signal():
    """x'' = cos(3φ) + 0.5 sin(7φ) per unit ω²: amplitudes 1 and 0.5 at orders 3 and 7, ~0 elsewhere."""
    n = 1440
    th = np.arange(1, 4 * n + 1) * (2 * np.pi / n)
    s = np.zeros((th.size, N_CHANNELS))
    w = 50.0
    s[:, CI["cam_angle"]] = th
    s[:, CI["cam_speed"]] = w
    s[:, CI["valve_acceleration"]] = w * w * (np.cos(3 * th) + 0.5 * np.sin(7 * th))
    h = harmonic_orders(per_cycle(s))
    amp = np.asarray(h["amplitude"]).mean(axis=0)
    assert amp[2] == pytest.approx(1.0, abs=1e-6) and amp[6] == pytest.approx(0.5, abs=1e-6)
    assert np.delete(amp, [2, 6]).max() < 1e-6


def test_analyze_finds_the_live_events_and_the_separation_speed(ramp_bag):
    path, mon = ramp_bag
    a = analyze_bag(path)
    s = a.summary
    live = s["live_events"]
    assert len(live) == len(mon.events) > 5
    cmp = s["live_vs_offline"]
    assert cmp["matched"] == cmp["live"], cmp["unmatched_live"][:3]
    floats = [e for e in s["events"] if e["kind"] == "float"]
    assert floats and all(e["speed_rpm"] > FLOAT_RPM - 30 for e in floats)
    for e in floats:  # imposed window: 60..70 deg after the opening at 100 deg
        assert 159.0 <= e["cam_start_deg"] <= 161.5 and 169.0 <= e["cam_end_deg"] <= 171.0
    sep = s["separation"]
    assert sep["crossed"]
    assert abs(sep["separation_speed_rpm"] - FLOAT_RPM) < 40.0  # one cycle of the ramp is ~29 rpm
    pk = [p for p in s["peaks_per_cycle"] if p["complete"]]
    assert all(abs(p["max_lift_mm"] - 12.0) < 0.25 for p in pk)  # synthetic 12 mm lift (+0.2 mm float)
    # the cycloid acceleration peak 2π h ω²/β² grows with ω²
    fast, slow = max(pk, key=lambda p: p["speed_rpm"]), min(pk, key=lambda p: p["speed_rpm"])
    assert fast["max_acceleration_m_s2"] / slow["max_acceleration_m_s2"] == pytest.approx(
        (fast["speed_rpm"] / slow["speed_rpm"]) ** 2, rel=0.03)


def test_analyze_cli_writes_every_file(ramp_bag, tmp_path):
    path, _ = ramp_bag
    out = tmp_path / "out"
    assert cli_main(["analyze", str(path), "--out", str(out), "--json"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"summary.txt", "summary.json", "cycles.png", "peaks.png", "harmonics.png", "analysis.rrd"} <= names
    js = json.loads((out / "summary.json").read_text())
    assert js["event_counts"]["float"] == len([e for e in js["events"] if e["kind"] == "float"]) > 0
    assert "separation (float) speed crossed" in (out / "summary.txt").read_text()
    for png in ("cycles.png", "peaks.png", "harmonics.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and (out / png).stat().st_size > 10_000
    from valvetrain_twin.record.rerun_log import rrd_verify

    ok, text = rrd_verify(out / "analysis.rrd")
    assert ok, text


def test_truncated_bag_is_analysed_with_a_warning(tmp_path):
    msgs = twin_messages(rpm_start=1500, duration=2.0)
    write_synthetic_bag(tmp_path / "b", msgs, flush_period=1e-3)
    f = next((tmp_path / "b").glob("*.mcap"))
    f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    a = analyze_bag(tmp_path / "b")
    assert a.summary["recovered"] and any("recover" in w for w in a.summary["warnings"])
    n_all = sum(m.data.size // N_CHANNELS for t, _, m in msgs if t == "valvetrain/samples")
    assert 0.3 * n_all < a.summary["samples"] < n_all
    assert a.summary["complete_cycles"] >= 4


def test_foreign_bag_missing_topic_and_wrong_type(tmp_path, capsys):
    T = __import__("valvetrain_twin.record.bag", fromlist=["typestore"]).typestore().types
    # 1) nothing of the twin: one clear line, exit 2, no traceback
    with BagWriter(tmp_path / "foreign") as w:
        w.add_topic("/chatter", "std_msgs/msg/String", qos=[])
        w.write_msg("/chatter", 1, T["std_msgs/msg/String"](data="hi"))
    with pytest.raises(BagError, match="none of the twin's topics.*chatter"):
        load_bag(tmp_path / "foreign")
    assert cli_main(["analyze", str(tmp_path / "foreign"), "--out", str(tmp_path / "o1")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    # 2) samples under a wrong type + crank only: warnings, and what can be read is analysed
    msgs = [m for m in twin_messages(duration=0.5) if m[0] == "crank_angle"]
    with BagWriter(tmp_path / "partial") as w:
        w.add_topic("/bench/valvetrain/samples", "std_msgs/msg/String", qos=[])
        w.write_msg("/bench/valvetrain/samples", 5, T["std_msgs/msg/String"](data="x"))
        for topic, t, m in msgs:
            w.write_msg("/bench/" + topic, t, m, "sensor_msgs/msg/JointState")
    a = analyze_bag(tmp_path / "partial")
    assert any("has type 'std_msgs/msg/String', expected 'std_msgs/msg/Float64MultiArray'" in x for x in a.summary["warnings"])
    assert a.summary["samples"] == 0 and a.summary["speed_rpm"]["max"] == pytest.approx(600.0, rel=1e-6)
    assert cli_main(["analyze", str(tmp_path / "partial"), "--out", str(tmp_path / "o2")]) == 0


def test_bench_bag_with_fewer_channels(tmp_path):
    """A bench records only time, cam angle, speed, measured lift and acceleration (its own label)."""
    msgs = twin_messages(rpm_start=1200, duration=1.0)
    T = __import__("valvetrain_twin.record.bag", fromlist=["typestore"]).typestore().types
    keep = ["time", "cam_angle", "cam_speed", "valve_lift", "valve_acceleration"]
    with BagWriter(tmp_path / "bench") as w:
        for topic, t, m in msgs:
            if topic != "valvetrain/samples":
                continue
            b = m.data.reshape(-1, N_CHANNELS)[:, [CI[k] for k in keep]]
            dims = [T["std_msgs/msg/MultiArrayDimension"](label="sample", size=b.shape[0], stride=b.size),
                    T["std_msgs/msg/MultiArrayDimension"](label="time[s],cam_angle[rad],cam_speed[rad/s],"
                                                          "valve_lift[m],valve_acceleration[m/s^2]", size=5, stride=5)]
            msg = T["std_msgs/msg/Float64MultiArray"](layout=T["std_msgs/msg/MultiArrayLayout"](dim=dims, data_offset=0),
                                                      data=b.ravel())
            w.write_msg("/valvetrain/samples", t, msg)
    a = analyze_bag(tmp_path / "bench")
    assert set(a.summary["channels_present"]) == set(keep)
    assert np.isnan(a.bag.samples[:, CI["contact_force"]]).all()
    assert a.summary["complete_cycles"] >= 8
    assert all(abs(p["max_lift_mm"] - 12.0) < 0.05 for p in a.summary["peaks_per_cycle"] if p["complete"])


def test_model_against_its_own_bag_and_a_perturbed_one(tmp_path):
    """A bag made by the Stepper itself is matched to rounding; +0.1 mm on the lift shows as 0.1 mm rms."""
    from valvetrain_twin.config import default_config_path, load_config
    from valvetrain_twin.dynamics import Stepper, load_valvetrain
    from benchmarks._synthetic_bags import block_msg

    cfg, _ = load_config(None)
    st = Stepper(load_valvetrain(cfg, "exhaust"), model="1dof", spacing_deg=0.5)
    w0 = 1200 * math.pi / 60
    st.reset(cam_angle=-0.25 * math.pi / 180, cam_speed=w0, time=0.0)
    blocks, th, t = [], 0.0, 0.0
    for i in range(60):                  # speed stepping up block by block, as a bench trace would
        w = w0 * (1 + 0.004 * i)
        th += 144 * math.radians(0.5)
        t += 144 * math.radians(0.5) / w
        blocks.append(st.advance(cam_angle=th, cam_speed=w, time=t))
    for name, delta in (("own", 0.0), ("perturbed", 1e-4)):
        with BagWriter(tmp_path / name) as bw:
            for i, b in enumerate(blocks):
                b = b.copy()
                b[:, CI["valve_lift"]] += delta
                bw.write_msg("valvetrain/samples", 1_000_000 * (i + 1), block_msg(b))
            bw.write_msg("valvetrain/derived", 0, string_msg({"model": "1dof", "valve": "exhaust"}))
        m = analyze_bag(tmp_path / name, model_config=str(default_config_path())).summary["model_comparison"]
        assert m["compared_samples"] == sum(len(b) for b in blocks)
        assert m["valve_lift"]["rms_diff"] == pytest.approx(delta * 1e3, abs=1e-6)
        assert m["valve_acceleration"]["rms_diff"] < 1e-6 * max(abs(x) for x in m["valve_acceleration"]["bag_range"])


def _live_with_params(msgs, cfg0, cfg1, switch_at: float, cam_orders=None):
    """A live monitor with settings cfg0, changed at runtime to cfg1 at fraction ``switch_at`` of the
    blocks; publishes valvetrain/monitor_params (effective config) as monitor_node does."""
    from valvetrain_twin.monitor import StreamMonitor

    mon = StreamMonitor(cfg0, derived=json.loads(msgs[0][2].data), clock=None)
    if cam_orders is not None:
        mon.set_cam_orders(cam_orders, "test")
    n_blocks = sum(1 for t, _, _ in msgs if t == "valvetrain/samples")
    out = [("valvetrain/monitor_params", msgs[0][1] + 1, string_msg(mon.effective()))]
    i = 0
    for topic, t, m in msgs:
        if topic == "valvetrain/samples":
            if i == int(switch_at * n_blocks):
                mon.reconfigure(cfg1)
                out.append(("valvetrain/monitor_params", t - 1, string_msg(mon.effective())))
            i += 1
        out.append((topic, t, m))
        if topic == "valvetrain/samples":
            for e in mon.feed(m.data.reshape(-1, N_CHANNELS), CHANNELS):
                out.append(("valvetrain/events", t + 1, string_msg(e.to_dict())))
    return out, mon


def test_analyze_reruns_with_the_recorded_monitor_settings_and_runtime_change(tmp_path):
    """The live monitor ran with non-default settings (resonance orders weighed at 2 %, not 6 %) and a
    runtime change (float_min_span 1 -> 15 deg halfway): analyze reproduces every live event from the
    recorded valvetrain/monitor_params, and only those settings do (defaults, or an override, do not)."""
    from valvetrain_twin.monitor import MonitorConfig

    cfg0 = MonitorConfig.from_params({"harmonic_min_pct": 2.0})
    cfg1 = MonitorConfig.from_params({"harmonic_min_pct": 2.0, "float_min_span_deg": 15.0})
    amps = np.full(40, 0.04)                  # every order at 4 % of the strongest (order 1): 2 % flags them
    amps[0] = 1.0
    msgs, mon = _live_with_params(twin_messages(rpm_start=600, rpm_end=2400, duration=4.0, float_rpm=1500.0),
                                  cfg0, cfg1, 0.75, cam_orders=amps)
    write_synthetic_bag(tmp_path / "bag", msgs)
    kinds = {e.kind for e in mon.events}
    assert {"float", "resonance"} <= kinds
    s = analyze_bag(tmp_path / "bag").summary
    assert s["monitor"]["source"] == "recorded" and s["monitor"]["runtime_changes"] == 1
    assert s["monitor"]["params"]["harmonic_min_pct"] == 2.0
    c = s["live_vs_offline"]
    assert c["live"] == len(mon.events) and c["matched"] == c["live"] and c["offline_only"] == 0, c["unmatched_live"][:2]
    # the change mattered: floats stop after the switch, and a run with the first settings throughout differs
    s_over = analyze_bag(tmp_path / "bag", monitor_config=cfg0).summary
    assert s_over["monitor"]["source"] == "override"
    assert s_over["event_counts"]["float"] > s["event_counts"]["float"]
    d = analyze_bag(tmp_path / "bag", monitor_config=MonitorConfig()).summary
    assert d["event_counts"].get("resonance", 0) < s["event_counts"]["resonance"]
    assert d["live_vs_offline"]["matched"] < c["live"]


def test_compare_events_tolerances():
    from valvetrain_twin.analysis.bag_analysis import compare_events

    sp = math.radians(0.5)
    e = {"kind": "float", "cam_start_rad": 10.0, "cam_end_rad": 10.2, "speed_rpm": 2500.0}
    assert compare_events([e], [dict(e, cam_start_rad=10.0 + 0.9 * sp)], tol_rad=sp)["matched"] == 1
    assert compare_events([e], [dict(e, cam_end_rad=10.2 + 1.1 * sp)], tol_rad=sp)["matched"] == 0
    assert compare_events([e], [dict(e, speed_rpm=2502.0)], tol_rad=sp)["matched"] == 0
    assert compare_events([e], [dict(e, kind="bounce")], tol_rad=sp)["matched"] == 0
    r = {"kind": "resonance", "cam_start_rad": 0.0, "cam_end_rad": 6.28, "speed_rpm": 2000.0, "order": 11,
         "target": "surge"}
    assert compare_events([r], [dict(r, order=12)], tol_rad=sp)["matched"] == 0


def test_live_verdicts_final_is_the_last_before_stale_and_worst_prefers_float():
    from valvetrain_twin.analysis.bag_analysis import live_verdicts

    n = "monitor_node: valvetrain monitor: "
    d = [(0.0, "STALE", n + "no sample blocks received yet"), (1.0, "OK", n + "no float"),
         (2.0, "ERROR", n + "valve bounce"), (3.0, "ERROR", n + "valve float at cam 110-112 deg"),
         (4.0, "ERROR", n + "valve bounce"), (5.0, "WARN", n + "delta_d above"),
         (6.0, "STALE", n + "no sample blocks for 0.6 s"), (6.5, "OK", "sim_node: crank input: fine")]
    v = live_verdicts(d)
    assert v["final"] == {"level": "WARN", "message": "delta_d above"}
    assert v["worst"] == {"level": "ERROR", "message": "valve float at cam 110-112 deg"}
    assert v["ended_stale"]
