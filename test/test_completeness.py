"""Nothing lost without a word (issue 10 item 5): a bag is compared with what the publishers say
they published; crank gaps on the publisher's stamp grid, cam-angle holes of the sample blocks
(a restart's deliberate break apart), missing events; the demo's report says it. ROS-free: the
bags are synthetic (benchmarks/_synthetic_bags.py) with the publishers' diagnostics written into them."""

from __future__ import annotations

import json
import math

import pytest

from valvetrain_twin.analysis.bag_analysis import (analyze_bag, completeness, load_bag, publisher_counts,
                                                   summary_text)
from valvetrain_twin.contract import CHANNEL_INDEX as CI, N_CHANNELS
from valvetrain_twin.record.bag import BagReader, BagWriter, typestore
from benchmarks._synthetic_bags import string_msg, twin_messages

SPACING = math.radians(0.5)
CRANK_HZ = 200.0


def _diag(t_ns: int, name: str, values: dict):
    T = typestore().types
    st = T["diagnostic_msgs/msg/DiagnosticStatus"](
        level=0, name=name, message="running", hardware_id="test",
        values=[T["diagnostic_msgs/msg/KeyValue"](key=k, value=str(v)) for k, v in values.items()])
    sec = t_ns // 1_000_000_000
    hdr = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=t_ns % 1_000_000_000),
                                   frame_id="")
    return T["diagnostic_msgs/msg/DiagnosticArray"](header=hdr, status=[st])


def _run(drop_blocks=(), drop_crank=(), restart_at_block=None, events=3, extra_restarts=0):
    """Messages of a synthetic run with the publishers' counts (of the whole run) in diagnostics at
    the end, and the given blocks / crank readings left out (lost on the way to the bag)."""
    msgs = twin_messages(rpm_start=900, duration=1.0, crank_rate_hz=CRANK_HZ)
    blocks = [m for m in msgs if m[0] == "valvetrain/samples"]
    cranks = [m for m in msgs if m[0] == "crank_angle"]
    first = blocks[0][2].data.reshape(-1, N_CHANNELS)[0]
    t0 = msgs[0][1]
    evs = [("valvetrain/events", t0 + 1, string_msg({"kind": "restart", "reason": "first_reading", "source": "sim_node",
                                                     "cam_angle_rad": float(first[CI["cam_angle"]]) - SPACING}))]
    if restart_at_block is not None:  # sim_node restarted: the block after starts a new stretch
        b = blocks[restart_at_block][2].data.reshape(-1, N_CHANNELS)
        evs.append(("valvetrain/events", blocks[restart_at_block][1] - 10,
                    string_msg({"kind": "restart", "reason": "skip", "source": "sim_node",
                                "cam_angle_rad": float(b[0, CI["cam_angle"]]) - 0.3 * SPACING})))
    for i in range(events):
        evs.append(("valvetrain/events", t0 + 1000 + i, string_msg({"kind": "float", "cam_start_rad": 1.0 + i,
                                                                   "cam_end_rad": 1.1 + i})))
    n_samples = sum(len(m[2].data) // N_CHANNELS for m in blocks)
    t_end = msgs[-1][1] + 1_000_000
    diags = [("/diagnostics", t_end, _diag(t_end, "crank_publisher: output",
                                         {"published": len(cranks), "stamp_period_s": 1.0 / CRANK_HZ,
                                          "skipped_late": 0, "dropped_on_purpose": 0, "rate_hz": CRANK_HZ,
                                          "achieved_rate_hz": CRANK_HZ, "stamps": "grid"})),
             ("/diagnostics", t_end + 1, _diag(t_end + 1, "sim_node: dynamics",
                                             {"blocks_published": len(blocks), "samples_published": n_samples,
                                              "restarts": 1 + (restart_at_block is not None) + extra_restarts})),
             ("/diagnostics", t_end + 2, _diag(t_end + 2, "monitor_node: valvetrain monitor",
                                             {"events published": events}))]
    lost = {id(blocks[i]) for i in drop_blocks} | {id(cranks[i]) for i in drop_crank}
    kept = [m for m in msgs if id(m) not in lost]
    return sorted(kept + evs + diags, key=lambda r: r[1]), blocks, cranks


def _write(path, msgs, custom=None):
    w = BagWriter(path)
    w.open()
    w.add_contract_topics()
    for topic, t, m in msgs:
        w.write_msg(topic, t, m)
    w.close(custom_data=custom)
    return path


def test_complete_bag_says_so_with_the_publishers_counts(tmp_path):
    msgs, blocks, cranks = _run()
    c = completeness(load_bag(_write(tmp_path / "b", msgs)))
    assert c["complete"] is True, c["lines"]
    assert c["crank"]["published"] == c["crank"]["recorded"] == len(cranks) and c["crank"]["gaps"] == 0
    assert c["samples"]["blocks_published"] == c["samples"]["blocks_recorded"] == len(blocks)
    assert c["samples"]["holes"] == 0 and c["samples"]["missing_before_first_block"] == 0
    assert c["events"] == {"recorded": 3, "published": 3, "missing": 0, "restarts_recorded": 1,
                           "restarts_published": 1, "restarts_missing": 0}
    assert c["lines"][0].startswith("recording: complete, nothing published is missing")
    assert f"crank readings {len(cranks):,} of {len(cranks):,}" in c["lines"][0]


def test_a_lost_block_and_lost_crank_readings_are_named_where_they_are(tmp_path):
    msgs, blocks, cranks = _run(drop_blocks=(5,), drop_crank=range(40, 47), events=3)
    a = analyze_bag(_write(tmp_path / "b", msgs))
    c = a.summary["completeness"]
    assert c["complete"] is False
    # the block: a hole in cam angle exactly where the lost block's samples were
    lost = blocks[5][2].data.reshape(-1, N_CHANNELS)
    assert c["samples"]["holes"] == 1 and c["samples"]["blocks_missing"] == 1
    h = c["samples"]["largest_holes"][0]
    assert h["samples"] == len(lost) == c["samples"]["samples_missing"] == c["samples"]["samples_in_holes"]
    assert h["cam_from_deg"] == pytest.approx(math.degrees(lost[0, CI["cam_angle"]] - SPACING))
    assert h["cam_to_deg"] == pytest.approx(math.degrees(lost[-1, CI["cam_angle"]] + SPACING))
    assert c["samples"]["not_located"] == 0
    # the crank: 7 readings missing, one gap of 8 periods on the publisher's 5 ms grid, where they were
    assert c["crank"]["missing"] == 7 and c["crank"]["gaps"] == 1 and c["crank"]["readings_in_gaps"] == 7
    g = c["crank"]["largest_gaps"][0]
    assert g["gap_ms"] == pytest.approx(8 * 1e3 / CRANK_HZ, abs=0.01)   # epoch-second floats: ~1 µs
    t_first = cranks[0][2].header.stamp.sec + 1e-9 * cranks[0][2].header.stamp.nanosec
    t_before = cranks[39][2].header.stamp.sec + 1e-9 * cranks[39][2].header.stamp.nanosec
    assert g["at_s"] == pytest.approx(t_before - t_first, abs=1e-5)
    text = summary_text(a)
    assert "recording: INCOMPLETE" in text
    assert f"{len(cranks) - 7:,} of {len(cranks):,} readings recorded, 7 missing" in text
    assert "1 hole(s) in cam angle" in text and f"({len(lost):,}, at " in text


def test_a_hole_at_a_restart_is_the_restart_not_a_loss(tmp_path):
    # block 6 is not in the bag because sim_node never published it: it restarted after a skip at the
    # angle where block 7 begins (its own count says so: one block fewer)
    msgs, blocks, cranks = _run(drop_blocks=(6,), restart_at_block=7)
    n6 = len(blocks[6][2].data) // N_CHANNELS
    for i, (topic, t, m) in enumerate(msgs):   # the publisher's counts without the never-published block
        if topic == "/diagnostics" and m.status[0].name == "sim_node: dynamics":
            vals = {kv.key: kv.value for kv in m.status[0].values}
            vals["blocks_published"] = int(vals["blocks_published"]) - 1
            vals["samples_published"] = int(vals["samples_published"]) - n6
            msgs[i] = (topic, t, _diag(t, m.status[0].name, vals))
    c = completeness(load_bag(_write(tmp_path / "b", msgs)))
    assert c["samples"]["restart_breaks"] == 1 and c["samples"]["holes"] == 0
    assert c["complete"] is True, c["lines"]


def test_the_same_hole_without_its_restart_event_is_a_loss(tmp_path):
    msgs, blocks, _ = _run(drop_blocks=(6,), restart_at_block=None)
    c = completeness(load_bag(_write(tmp_path / "b", msgs)))
    assert c["samples"]["restart_breaks"] == 0 and c["samples"]["holes"] == 1
    assert c["complete"] is False


def test_blocks_lost_before_the_recorder_matched_are_counted_from_the_dynamics_start(tmp_path):
    msgs, blocks, _ = _run(drop_blocks=(0, 1, 2))
    c = completeness(load_bag(_write(tmp_path / "b", msgs)))
    n = sum(len(blocks[i][2].data) // N_CHANNELS for i in (0, 1, 2))
    assert c["samples"]["missing_before_first_block"] == n == c["samples"]["samples_missing"]
    assert c["samples"]["holes"] == 0 and c["complete"] is False
    assert any("before the first recorded block" in ln for ln in c["lines"])


def test_missing_events_and_the_recorders_own_counts(tmp_path):
    msgs, _, _ = _run(events=3)
    ev = [i for i, m in enumerate(msgs) if m[0] == "valvetrain/events" and json.loads(m[2].data)["kind"] == "float"]
    del msgs[ev[1]]
    stats = {"received": {"/crank_angle": 1}, "dropped_queue_full": {"/crank_angle": 4},
             "lost_in_middleware": {"/valvetrain/samples": 2}}
    bag = _write(tmp_path / "b", msgs, custom={"recorder_stats": json.dumps(stats)})
    assert json.loads(BagReader(bag).custom_data["recorder_stats"]) == stats
    c = completeness(load_bag(bag))
    assert c["events"]["published"] == 3 and c["events"]["recorded"] == 2 and c["events"]["missing"] == 1
    assert c["recorder"]["dropped"] == 4 and c["recorder"]["lost_in_middleware"] == 2
    assert c["complete"] is False
    assert any("2 of 3 monitor events recorded, 1 missing" in ln for ln in c["lines"])


def test_a_bag_without_the_publishers_counts_is_not_called_complete(tmp_path):
    msgs, _, _ = _run()
    msgs = [m for m in msgs if m[0] != "/diagnostics"]
    c = completeness(load_bag(_write(tmp_path / "b", msgs)))
    assert c["complete"] is None and set(c["unchecked"]) == {"crank", "samples", "events"}
    assert c["lines"][0].startswith("recording: no hole found, but not checked")
    # the caller may give what the publishers said live (the demo heard their diagnostics)
    b = load_bag(tmp_path / "b")
    live = publisher_counts({"sim_node: dynamics": {"values": {"blocks_published": "999", "samples_published": "1"}}})
    assert live["blocks"] == 999 and live["crank"] is None
    c = completeness(b, published=live)
    assert c["samples"]["blocks_published"] == 999 and c["samples"]["blocks_missing"] == 999 - len(b.blocks)


def test_demo_report_compares_with_what_was_published():
    from valvetrain_twin.demo import format_summary

    s = {"profile": "overspeed", "crank_params": {}, "duration_s": 20.0, "wall_s": 30.0, "samples": 1000,
         "blocks": 10, "blocks_out_of_order": 0, "max_engine_rpm": 2000.0, "events": [], "event_counts": {},
         "diagnostics": {}, "out_dir": "/tmp/x",
         "published": {"blocks": 12, "events": 5}, "heard_live": {"blocks": 10, "events": 4},
         "crank_output": {"published": "19959", "achieved_rate_hz": "998", "rate_hz": "1000",
                          "stamp_period_s": "0.001", "late_readings": "7998", "late_max_ms": "100.6",
                          "skipped_late": "40"},
         "extras": {"live_events_found_offline": "3/4", "live_events_in_bag": 3, "monitor_config": "recorded",
                    "recording_lines": ["recording: INCOMPLETE: what was published and is not in the bag:",
                                        "  samples: 900 of 1,000 recorded"]}}
    text = format_summary(s)
    assert "crank: 19,959 readings published, achieved 998.0 Hz of 1000 Hz" in text and "40 skipped" in text
    assert "heard live only sample blocks 10 of 12, monitor events 4 of 5 published" in text
    assert "recording: INCOMPLETE" in text and "  samples: 900 of 1,000 recorded" in text
    assert "found 3 of the 5 events the monitor published live (heard live 4, in the bag 3)" in text
