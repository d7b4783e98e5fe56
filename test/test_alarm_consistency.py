"""Alarms a bench engineer can act on, and numbers that agree with each other (docs/alarms.md).

* δ_d above its limit is a note (level OK), not a WARN; resonance and low Ω/ω WARN, float ERROR.
* A float's ``max_separation_m`` is never negative.
* ``sweep``/``simulate`` (dynamics.batch.summarize): the minimum contact force is over the valve-open
  event and a bounce is a lift-off >= 5 µm after the closing seating, as in the monitor.
* config/monitor_node.yaml, config/twin.yaml's monitor_node section and MonitorConfig's defaults
  give the same monitor parameters.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import _monitor_synth as syn
from valvetrain_twin.analysis.findings import float_lines, ratio_lines
from valvetrain_twin.contract import CHANNEL_INDEX as CI
from valvetrain_twin.contract import CHANNELS, N_CHANNELS
from valvetrain_twin.dynamics import batch
from valvetrain_twin.monitor import (PARAMS, FloatEvent, MonitorConfig, ResonanceEvent, StreamMonitor,
                                     UNWEIGHTED_HARMONIC_MAX, cam_orders_from_derived, monitor_recording,
                                     weighted_resonance_order)

REPO = Path(__file__).resolve().parent.parent
W_CAM = 2 * math.pi * 10.0      # 1200 engine rpm


def _ros_params(name: str) -> dict:
    data = yaml.safe_load((REPO / "config" / name).read_text())
    return data["monitor_node"]["ros__parameters"]


# ---------------------------------------------------------------------------------- severities
def test_delta_d_above_limit_is_a_note_not_a_warn():
    """Ω/ω = 30: δ_d = 1.1e-3 > 1e-4 but Ω/ω above 10 and no resonance (order 30 is above the
    unweighted cap): OK with the note (was WARN "delta_d = ... above 0.0001")."""
    Om = 30 * W_CAM
    rec = syn.recording(4, W_CAM)
    mon = StreamMonitor(MonitorConfig(), derived={"omega_n_rad_s": Om}, clock=None)
    ev = mon.feed(rec)
    assert not ev
    st = mon.status()
    assert st.level == "OK", st.message
    assert "note: delta_d = 1.11e-03 above 0.0001 (cam law adequacy" in st.message
    assert "cam law adequacy" in st.values["note"]
    assert st.values["delta_d = (omega/Omega)^2"].startswith("1.111e-03")
    # below the limit: no note
    mon = StreamMonitor(MonitorConfig.from_params({"delta_d_limit": 0.01}), derived={"omega_n_rad_s": Om}, clock=None)
    mon.feed(rec)
    st = mon.status()
    assert st.level == "OK" and "note" not in st.message and st.values["note"] == "none"


def test_resonance_and_low_ratio_warn_float_errors_without_the_note_in_the_message():
    k = 8
    Om = k * W_CAM                                  # order 8 x ω = Ω; δ_d = 1/64
    rec = syn.recording(4, W_CAM)
    mon = StreamMonitor(MonitorConfig.from_params({"omega_ratio_min": 5.0}), derived={"omega_n_rad_s": Om},
                        clock=None)
    mon.feed(rec)
    st = mon.status()
    assert st.level == "WARN" and st.message.startswith("spring resonance: order 8") and "delta_d" not in st.message
    assert "cam law adequacy" in st.values["note"]
    mon = StreamMonitor(MonitorConfig.from_params({"omega_ratio_min": 10.0}), derived={"omega_n_rad_s": 7.5 * W_CAM},
                        clock=None)
    mon.feed(rec)
    st = mon.status()
    assert st.level == "WARN" and st.message == "Omega/omega = 7.50 below 10"
    rec = syn.recording(4, W_CAM)
    syn.add_float(rec, 2, 150.0, 170.0)
    mon = StreamMonitor(MonitorConfig(), derived={"omega_n_rad_s": 30 * W_CAM}, clock=None)
    mon.feed(rec)
    assert mon.status().level == "ERROR"


def test_unweighted_orders_are_capped_weighted_ones_reach_harmonic_max():
    """Without the cam spectrum the bands of high orders overlap (WARN at every speed): orders above
    12 are not checked; with the spectrum harmonic_max (40) applies."""
    fs = 30 * W_CAM / (2 * math.pi)                 # order 30 x ω = surge
    rec = syn.recording(4, W_CAM)
    mon = StreamMonitor(MonitorConfig(), derived={"surge_hz": fs}, clock=None)
    assert not [e for e in mon.feed(rec) if isinstance(e, ResonanceEvent)]
    assert mon.status().level == "OK"
    assert mon.status().values["resonance orders checked"].startswith(f"1-{UNWEIGHTED_HARMONIC_MAX}, unweighted")
    mon = StreamMonitor(MonitorConfig(), derived={"surge_hz": fs}, clock=None)
    mon.set_cam_orders(np.ones(40), "test")
    res = [e for e in mon.feed(rec) if isinstance(e, ResonanceEvent)]
    assert [(e.order, e.target) for e in res] == [(30, "surge")]
    assert mon.status().level == "WARN"
    assert mon.status().values["resonance orders checked"] == "1-40, weighed: >= 6 % of the strongest cam order"


# -------------------------------------------------------------------------------- float separation
def test_float_separation_is_never_negative():
    """Contact lost while the valve stays 20 µm behind the kinematic lift (a compressed compliant
    train): max separation 0, not -20 µm; a valve ahead of the cam keeps its positive value."""
    rec = syn.recording(4, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0, gap=0.0)
    th = rec[:, CI["cam_angle"]]
    w = (th >= syn.cam_phase_to_theta(rec, 1, 145.0)) & (th <= syn.cam_phase_to_theta(rec, 1, 175.0))
    rec[w, CI["valve_lift"]] -= 20e-6
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig())
    fl = [e for e in ev if isinstance(e, FloatEvent)]
    assert len(fl) == 1
    assert fl[0].max_separation_m == 0.0 and "max separation 0.000 mm" in fl[0].describe()
    rec = syn.recording(4, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0, gap=0.3e-3)
    fl = [e for e in monitor_recording(rec, CHANNELS, MonitorConfig())[0] if isinstance(e, FloatEvent)]
    assert fl[0].max_separation_m == pytest.approx(0.3e-3, rel=1e-3)


def test_findings_clamp_old_negative_separations_and_call_delta_d_a_note():
    ev = [{"kind": "float", "speed_rpm": 2620.0, "cam_start_deg": 111.9, "cam_end_deg": 113.0,
           "crank_start_deg": 223.8, "crank_end_deg": 226.0, "span_cam_deg": 1.1,
           "min_contact_force_n": 0.0, "max_separation_m": -16.65e-6}]
    text = "\n".join(float_lines(ev))
    assert "max separation 0.000 mm" in text and "-0.0" not in text
    line = ratio_lines({"omega_n_rad_s": 2 * math.pi * 819.0}, 2100.0, {"omega_ratio_min": 10.0,
                                                                         "delta_d_limit": 1e-4})[0]
    assert "note: above 0.0001 from 983 rpm, cam law adequacy, not an alarm" in line


# ---------------------------------------------------------------------------------- sweep metrics
def _closing_with_rebound(rebound_m: float) -> np.ndarray:
    """One cam revolution at 0.5°: a lobe, the closing seating, then one sample off the seat by
    ``rebound_m`` with the cam contact force 0 N and the kinematic lift still 3 µm (the seat's
    micro-rebound of a compliant train that the old summary counted)."""
    n = 720
    s = np.zeros((n, N_CHANNELS))
    th = np.arange(n) * math.radians(0.5)
    s[:, CI["cam_angle"]] = th
    phi = np.degrees(th)
    kin = np.where((phi > 60) & (phi < 200), 10e-3 * np.sin(np.radians((phi - 60) * 180 / 140)) ** 2, 0.0)
    s[:, CI["kinematic_lift"]] = kin
    lift = np.maximum(kin - 40e-6, 0.0)            # the train compression: the valve seats before kin = 0
    seated = lift <= 0.0
    s[:, CI["contact_force"]] = np.where(kin > 0, 800.0 + 1e5 * kin, 0.0)
    j = int(np.flatnonzero((phi > 130) & seated)[0]) + 2    # two samples after the closing seating
    kin[j] = s[j, CI["kinematic_lift"]] = 3e-6
    lift[j] = rebound_m
    seated[j] = False
    s[j, CI["contact_force"]] = 0.0
    s[:, CI["valve_lift"]] = lift
    s[:, CI["seated"]] = seated.astype(float)
    s[:, CI["valve_velocity"]] = np.gradient(lift, th) * 50.0
    return s


def test_summary_open_event_excludes_the_seat_rebound_and_small_rebounds_are_no_bounce():
    s = _closing_with_rebound(0.4e-6)
    r = batch.summarize(s, {})
    assert r["min_contact_force_n"] >= 800.0                     # old: 0.0 (the rebound sample)
    assert r["bounces_per_cycle"] == 0 and r["seatings_per_cycle"] == 1   # old: 1 and 2
    assert r["max_rebound_height_m"] == pytest.approx(0.4e-6)
    r = batch.summarize(_closing_with_rebound(8e-6), {})       # >= 5 µm: a bounce, as in the monitor
    assert r["bounces_per_cycle"] == 1 and r["seatings_per_cycle"] == 2
    assert r["min_contact_force_n"] >= 800.0


def test_summary_thresholds_are_the_monitors():
    cfg = MonitorConfig()
    assert batch.BOUNCE_MIN_HEIGHT_M == pytest.approx(cfg.bounce_min_height)
    assert batch.SEAT_LIFT_EPS_M == pytest.approx(cfg.seat_lift_eps)


@pytest.fixture(scope="module")
def vt():
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import load_valvetrain

    return load_valvetrain(load_config(None)[0], "exhaust")


def test_shipped_1dof_at_1400_rpm_table_agrees_with_the_monitor(vt):
    """The shipped 1dof exhaust at 1400 rpm: the table said minFc 0.0 N and 1 bounce per cycle (a
    0.4 µm seat rebound); now the open-event minimum (the closing ramp, ≈ i × preload) and no
    bounce, which is what the monitor finds in the same samples."""
    r = batch.simulate(vt, "1dof", 1400.0, cycles=2)
    summ = r.summary()
    assert summ["min_contact_force_n"] > 700.0
    assert summ["bounces_per_cycle"] == 0 and summ["seatings_per_cycle"] == 1 and not summ["float"]
    assert summ["max_rebound_height_m"] < batch.BOUNCE_MIN_HEIGHT_M
    ev, st = monitor_recording(r.samples, CHANNELS, MonitorConfig(), derived=r.derived)
    assert not [e for e in ev if e.kind in ("float", "bounce")]
    assert st.level == "OK" and "cam law adequacy" in st.message      # δ_d 2.0e-4: a note only


def test_shipped_1dof_at_idle_seating_velocity_is_the_ramp_velocity(vt):
    """At 700 rpm the 0.5° samples straddle the closing impact and show its rebound: the seating
    velocity is still the closing ramp's 0.0347 mm/cam° × ω (was 0.004 m/s)."""
    summ = batch.simulate(vt, "1dof", 700.0).summary()
    v_ramp = 0.0347e-3 * 700.0 * 6.0 / 2.0        # mm/cam deg -> m/s at 2100 cam deg/s
    assert summ["seating_velocity_m_s"] == pytest.approx(v_ramp, rel=0.05)
    assert summ["min_contact_force_n"] > 800.0                  # was 394 N (the rebound sample)


# ------------------------------------------------------------------------------------ the two files
def test_monitor_node_yaml_twin_yaml_and_defaults_agree():
    node = _ros_params("monitor_node.yaml")
    twin = _ros_params("twin.yaml")
    default = MonitorConfig().to_params()
    mon_keys = {k: v for k, v in node.items() if k in PARAMS}
    assert set(mon_keys) == set(PARAMS), "config/monitor_node.yaml lists every monitor parameter"
    for k, v in mon_keys.items():
        assert v == pytest.approx(default[k]) if isinstance(v, float) else v == default[k], k
    for k, v in twin.items():
        if k in PARAMS:
            assert v == node[k], f"config/twin.yaml monitor_node.{k} = {v!r}, config/monitor_node.yaml {node[k]!r}"
    assert (MonitorConfig.from_params({k: v for k, v in twin.items() if k in PARAMS})
            == MonitorConfig.from_params(mon_keys))


def test_documented_monitor_flags_the_surge_orders_the_demo_reports():
    """The shipped exhaust surge (252 Hz) at the speeds where orders 13-21 meet it: the monitor of
    config/monitor_node.yaml flags exactly the orders carrying >= 6 % (with 12 orders it missed them)."""
    cfg = MonitorConfig.from_params({k: v for k, v in _ros_params("monitor_node.yaml").items() if k in PARAMS})
    amps, _ = cam_orders_from_derived({"valve": "exhaust"})
    rel = amps / amps.max()
    fs = 252.0
    flagged = []
    for k in range(13, 22):
        w = 2 * math.pi * fs / k
        got, _ = weighted_resonance_order(w, 2 * math.pi * fs, cfg.harmonic_max, cfg.resonance_band, rel,
                                          cfg.harmonic_min_fraction)
        if got:
            flagged.append(got)
    strong = [k for k in range(13, 22) if rel[k - 1] >= cfg.harmonic_min_fraction]
    assert flagged == strong and {13, 14, 15, 16, 19, 20, 21} <= set(flagged)
