"""The committed sample bag (bags/sample_demo, from the default demo `valvetrain-twin demo --duration 2.5`:
ohc exhaust train, shipped config/twin.yaml): read back by rosbags and independently by mcap +
mcap-ros2-support, and `analyze` finds every live monitor event. The 2.5 s sweep has float and spring-surge
resonances but no bounce (the ohc bounces only near the top of a slower sweep); the bounce path of
analyze (live bounce events in a bag found again) is checked here on a synthetic bag with known bounces,
the bounce detection itself in test_monitor_logic.py and test_monitor_dynamics.py."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin.contract import CHANNEL_INDEX as CI, N_CHANNELS, TOPICS

SAMPLE = Path(__file__).resolve().parent.parent / "bags" / "sample_demo"
pytestmark = pytest.mark.skipif(not (SAMPLE / "metadata.yaml").exists(), reason="sample bag not committed")


def _demo():
    return json.loads((SAMPLE / "demo_summary.json").read_text())


def test_sample_is_small_and_read_by_rosbags_and_mcap_alike():
    assert sum(p.stat().st_size for p in SAMPLE.iterdir()) < 2_000_000
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    # the contract's topics, each of its contract type; the sample was recorded before crank_readings
    # existed (one reading a message, crank_angle): every other topic is there
    # and sim_node's camshaft mode (camshaft/samples) is not the single valve's
    want = {"/" + t.name.lstrip("/"): t.type for t in TOPICS if t.name not in ("crank_readings", "camshaft/samples")}
    with AnyReader([SAMPLE], default_typestore=get_typestore(Stores.ROS2_KILTED)) as r:
        assert {c.topic: c.msgtype for c in r.connections} == want
        a = [(c.topic, t) for c, t, _ in r.messages()]
        blocks_a = [r.deserialize(d, c.msgtype).data for c, _, d in r.messages() if c.topic == "/valvetrain/samples"]
    b, blocks_b, types = [], [], {}
    with open(next(SAMPLE.glob("*.mcap")), "rb") as fh:
        for schema, ch, msg, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                log_time_order=True):
            types[ch.topic] = schema.name
            b.append((ch.topic, msg.log_time))
            if ch.topic == "/valvetrain/samples":
                blocks_b.append(np.asarray(ros.data, float))
    assert types == want
    assert sorted(a) == sorted(b) and len(a) == len(b)
    sa = np.concatenate(blocks_a).reshape(-1, N_CHANNELS)
    sb = np.concatenate(blocks_b).reshape(-1, N_CHANNELS)
    np.testing.assert_array_equal(sa, sb)
    assert sa.shape[0] == _demo()["samples"]  # every sample the demo's listener heard
    th = sa[:, CI["cam_angle"]]
    d = np.diff(th)
    assert np.all(d > 0)                                     # in order
    np.testing.assert_allclose(d, np.median(d), rtol=1e-6)   # uniform spacing: none missing


def test_analyze_sample_finds_every_live_event_with_the_recorded_settings(tmp_path):
    """analyze reruns the bag with the live monitor's recorded valvetrain/monitor_params and finds
    every live event again: same kind, cam-angle start and end within one sample spacing, same speed
    (and order/target for a resonance)."""
    from valvetrain_twin.analysis.bag_analysis import analyze_bag, compare_events
    from valvetrain_twin.analysis.report import write_report
    from valvetrain_twin.record.rerun_log import rrd_verify

    a = analyze_bag(SAMPLE)
    s = a.summary
    demo = _demo()
    assert s["monitor"]["source"] == "recorded" and s["monitor"]["params"] == demo["monitor_params"]
    assert "recorded" in s["monitor"]["cam_orders_source"]
    live = s["live_events"]
    assert len(live) == sum(demo["events_by_kind"].values()) > 0
    kinds = {e["kind"] for e in live}
    assert kinds >= {"float", "resonance"}                # what the 2.5 s ohc sweep has
    assert kinds == set(demo["events_by_kind"])           # a bounce too, when a regenerated sample has one
    assert demo["model"] == "ohc"                         # the default demo's model (config/twin.yaml)
    c = s["live_vs_offline"]
    assert c["matched"] == c["live"] == len(live), c["unmatched_live"][:3]
    assert c["tolerance"]["cam_angle_deg"] == pytest.approx(s["spacing_deg"], rel=1e-5)
    # independently of compare_events' loop: each live event has an offline twin within one spacing
    sp = np.radians(s["spacing_deg"])
    for e in live:
        twins = [o for o in s["events"] if o["kind"] == e["kind"] and abs(o["cam_start_rad"] - e["cam_start_rad"]) <= sp
                 and abs(o["cam_end_rad"] - e["cam_end_rad"]) <= sp and abs(o["speed_rpm"] - e["speed_rpm"]) <= 1.0]
        assert twins, e["summary"]
    # the defaults are the demo's settings (MonitorConfig() = config/monitor_node.yaml = config/twin.yaml,
    # test_alarm_consistency): they reproduce the run; the former default of 12 orders would not
    from valvetrain_twin.monitor import MonitorConfig

    d = analyze_bag(SAMPLE, monitor_config=MonitorConfig()).summary
    assert compare_events(live, d["events"], tol_rad=sp)["matched"] == len(live)
    d = analyze_bag(SAMPLE, monitor_config=MonitorConfig.from_params({"harmonic_max": 12})).summary
    assert compare_events(live, d["events"], tol_rad=sp)["matched"] < len(live)
    assert s["separation"]["crossed"]
    files = write_report(a, tmp_path, plots=False)
    ok, text = rrd_verify(files["analysis.rrd"])
    assert ok, text


def test_analyze_finds_every_live_bounce_in_a_synthetic_bag(tmp_path):
    """The sample has no bounce: a bag of a synthetic run with bounces of known height (test/_monitor_synth,
    seating at 0.6 m/s, lift-off at 0.2 m/s against 400 m/s^2: 50 um) and the events a live StreamMonitor
    published while it ran; analyze finds each live bounce again within one sample spacing."""
    import math

    import _monitor_synth as syn

    from valvetrain_twin.analysis.bag_analysis import analyze_bag
    from valvetrain_twin.contract import CHANNELS
    from valvetrain_twin.monitor import StreamMonitor
    from benchmarks._synthetic_bags import block_msg, string_msg, write_synthetic_bag

    t0 = 1.7e9
    rec = syn.recording(14, 2 * math.pi * 20.0, spacing_deg=0.5, t0=t0)   # 2400 rpm engine
    truth = [syn.add_bounce(rec, c, v0=0.6, u=0.2, decel=400.0) for c in (2, 5, 8, 11)]
    derived = {"omega_n_rad_s": 2 * math.pi * 600.0, "f_n_hz": 600.0, "surge_hz": 450.0, "model": "synthetic",
               "channels": [n for n, _ in CHANNELS], "spacing_deg": 0.5}
    mon = StreamMonitor(derived=derived, clock=None)
    msgs = [("valvetrain/derived", int(t0 * 1e9), string_msg(derived))]
    for i in range(0, len(rec), 144):
        b = rec[i:i + 144]
        t_ns = int(b[-1, CI["time"]] * 1e9) + 1000
        msgs.append(("valvetrain/samples", t_ns, block_msg(b)))
        msgs += [("valvetrain/events", t_ns + 1, string_msg(e.to_dict())) for e in mon.feed(b, CHANNELS)]
    write_synthetic_bag(tmp_path / "bounce", msgs, compression="zstd")
    s = analyze_bag(tmp_path / "bounce").summary
    live_b = [e for e in s["live_events"] if e["kind"] == "bounce"]
    assert len(live_b) == len(truth)
    for e, tr in zip(live_b, truth):
        assert e["bounce_height_m"] == pytest.approx(tr["height"], rel=0.1)
    c = s["live_vs_offline"]
    assert c["matched"] == c["live"] == len(s["live_events"]), c["unmatched_live"][:3]
    sp = np.radians(s["spacing_deg"])
    for e in live_b:
        assert [o for o in s["events"] if o["kind"] == "bounce" and abs(o["cam_start_rad"] - e["cam_start_rad"]) <= sp
                and abs(o["cam_end_rad"] - e["cam_end_rad"]) <= sp], e["summary"]
