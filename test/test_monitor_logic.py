"""Monitor logic without ROS: float, bounce, resonance, bench mode, Ω estimate, streaming = batch, STALE."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import _monitor_synth as syn
from valvetrain_twin.contract import CHANNEL_INDEX as CI
from valvetrain_twin.contract import CHANNELS
from valvetrain_twin.errors import ConfigError, InputError
from valvetrain_twin.monitor import (BounceEvent, FloatEvent, MonitorConfig, OmegaRatioEvent, ResonanceEvent,
                                     StreamMonitor, delta_d, estimate_omega_spectrum, event_from_dict,
                                     monitor_recording, resonance_orders)
from valvetrain_twin.units import cam_rad_s_to_engine_rpm

W_CAM = 2 * math.pi * 10.0      # cam 10 rev/s = 1200 engine rpm


def kinds(events, cls):
    return [e for e in events if isinstance(e, cls)]


# ------------------------------------------------------------------------------------------ float
def test_float_between_known_angles_threshold_crossing_exact():
    rec = syn.recording(4, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0, gap=0.3e-3, slope_n_per_deg=100.0)
    thr = 1.0  # N: with F = 100 N/deg * distance the crossing is 0.01 deg outside the window
    cfg = MonitorConfig.from_params({"float_force_threshold_n": thr, "float_min_span_deg": 1.0})
    events, _ = monitor_recording(rec, CHANNELS, cfg)
    fl = kinds(events, FloatEvent)
    assert len(fl) == 1
    e = fl[0]
    assert e.cam_start_deg == pytest.approx(150.0 - thr / 100.0, abs=1e-6)
    assert e.cam_end_deg == pytest.approx(170.0 + thr / 100.0, abs=1e-6)
    assert e.crank_start_deg == pytest.approx(2 * e.cam_start_deg, abs=1e-9)
    assert e.cycle == 1
    assert e.span_cam_deg == pytest.approx(20.0 + 2 * thr / 100.0, abs=1e-6)
    assert e.speed_rpm == pytest.approx(cam_rad_s_to_engine_rpm(W_CAM), rel=1e-12)
    assert e.min_contact_force_n == 0.0
    assert e.max_separation_m == pytest.approx(0.3e-3, rel=1e-3)   # sampled peak of gap*sin
    assert e.source == "force"
    # time follows the angle at constant speed
    assert e.time_start_s == pytest.approx(e.cam_start_rad / W_CAM, rel=1e-9)
    d = e.to_dict()
    assert d["kind"] == "float" and json.loads(json.dumps(d, allow_nan=False)) == d
    assert event_from_dict(d).to_dict() == d


def test_float_shorter_than_min_span_is_not_reported():
    rec = syn.recording(3, W_CAM)
    syn.add_float(rec, 1, 150.0, 151.5)
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig.from_params({"float_min_span_deg": 3.0}))
    assert not kinds(ev, FloatEvent)
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig.from_params({"float_min_span_deg": 1.0}))
    assert len(kinds(ev, FloatEvent)) == 1


def test_base_circle_zero_force_is_not_float():
    """Lash open on the base circle (contact force 0, cam closed) must not count as float."""
    rec = syn.recording(3, W_CAM)
    base = rec[:, CI["kinematic_lift"]] == 0
    rec[base, CI["contact_force"]] = 0.0
    ev, st = monitor_recording(rec, CHANNELS, MonitorConfig())
    assert not kinds(ev, FloatEvent)
    assert st.level != "ERROR"


def test_float_straddling_blocks_is_joined_once():
    rec = syn.recording(3, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0)
    th = rec[:, CI["cam_angle"]] / syn.DEG
    cut = int(np.searchsorted(th, 360 + 160.0))
    mon = StreamMonitor(MonitorConfig(), clock=None)
    e1 = mon.feed(rec[:cut])
    assert not kinds(e1, FloatEvent) and mon.floats.active
    assert mon.status().level == "ERROR" and "in progress" in mon.status().message
    e2 = mon.feed(rec[cut:])
    fl = kinds(e2, FloatEvent)
    assert len(fl) == 1 and fl[0].cam_start_deg == pytest.approx(149.99, abs=1e-6)


def test_bench_mode_float_from_lift_deviation():
    rec = syn.recording(3, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0, gap=0.3e-3)
    rec[:, CI["contact_force"]] = np.nan          # no force measured
    thr = 0.1e-3
    cfg = MonitorConfig.from_params({"lift_deviation_threshold_mm": thr * 1e3})
    ev, _ = monitor_recording(rec, CHANNELS, cfg)
    fl = kinds(ev, FloatEvent)
    assert len(fl) == 1
    e = fl[0]
    # gap*sin(pi*(x-a)/(b-a)) = thr at x = a + (b-a)/pi*asin(thr/gap)
    off = 20.0 / math.pi * math.asin(thr / 0.3e-3)
    assert e.cam_start_deg == pytest.approx(150.0 + off, abs=0.02)
    assert e.cam_end_deg == pytest.approx(170.0 - off, abs=0.02)
    assert e.source == "lift" and math.isnan(e.min_contact_force_n)
    assert e.to_dict()["min_contact_force_n"] is None
    # a missing contact_force channel works the same way
    names = [n for n, _ in CHANNELS if n != "contact_force"]
    ev2, st = monitor_recording(np.delete(rec, CI["contact_force"], axis=1), names, cfg)
    assert [x.to_dict() for x in kinds(ev2, FloatEvent)] == [e.to_dict()]
    assert st.values["float criterion"] == "lift deviation"


# ----------------------------------------------------------------------------------------- bounce
@pytest.mark.parametrize("with_seated_channel", [True, False])
def test_bounce_with_known_impact_speed_and_height(with_seated_channel):
    rec = syn.recording(3, W_CAM)
    truth = syn.add_bounce(rec, 1, v0=0.6, u=0.2, decel=400.0)
    if not with_seated_channel:
        rec[:, CI["seated"]] = np.nan
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig())
    b = kinds(ev, BounceEvent)
    assert len(b) == 1
    e = b[0]
    assert e.seating_velocity_m_s == pytest.approx(truth["v0"], rel=1e-12)
    dt = 0.5 * syn.DEG / W_CAM
    assert e.bounce_height_m == pytest.approx(truth["height"], abs=0.5 * 400.0 * dt ** 2)
    assert e.reseat_velocity_m_s == pytest.approx(truth["u"], abs=400.0 * dt + 1e-12)
    assert e.bounce_index == 1
    # lift-off / landing located where the lift crosses the seat epsilon (5 µm): within one sample
    assert e.time_start_s == pytest.approx(truth["t_liftoff"], abs=dt)
    assert e.time_end_s == pytest.approx(truth["t_land"], abs=dt)
    assert e.cam_start_rad == pytest.approx(truth["theta_liftoff"], abs=0.5 * syn.DEG)
    assert not kinds(ev, FloatEvent)   # bounce happens on the base circle: not a float


def test_bounce_lower_than_min_height_ignored_and_normal_openings_are_not_bounces():
    rec = syn.recording(3, W_CAM)
    syn.add_bounce(rec, 1, v0=0.6, u=0.05, decel=400.0)      # 3.1 µm high
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig.from_params({"bounce_min_height_mm": 0.005}))
    assert not kinds(ev, BounceEvent)
    ev, _ = monitor_recording(rec, CHANNELS, MonitorConfig.from_params({"bounce_min_height_mm": 0.001,
                                                                        "seat_lift_eps_mm": 0.0}))
    assert len(kinds(ev, BounceEvent)) == 1
    clean = syn.recording(5, W_CAM)
    ev, st = monitor_recording(clean, CHANNELS, MonitorConfig())
    assert not kinds(ev, BounceEvent) and st.level in ("OK", "WARN")


# -------------------------------------------------------------------------------------- resonance
def test_resonance_orders_and_delta_d_closed_form():
    Om = 2 * math.pi * 600.0
    assert resonance_orders(Om / 8, Om, 12) == (8, pytest.approx(0.0, abs=1e-15))
    k, det = resonance_orders(Om / 8 * 1.02, Om, 12)
    assert k == 8 and det == pytest.approx(0.02, rel=1e-12)
    assert resonance_orders(Om / 20, Om, 12)[0] == 0          # above harmonic_max
    assert delta_d(50.0, 500.0) == pytest.approx(0.01)        # (ω/Ω)², not (Ω/ω)²


def _res_events(rec, derived, **params):
    mon = StreamMonitor(MonitorConfig.from_params(params), derived=derived, clock=None)
    ev = mon.feed(rec)
    return ev, mon


def test_speed_at_harmonic_of_eigenfrequency_reports_resonance_once():
    Om = 2 * math.pi * 600.0
    k = 8
    rec = syn.recording(6, Om / k)
    ev, mon = _res_events(rec, {"omega_n_rad_s": Om}, omega_ratio_min=5.0)
    res = kinds(ev, ResonanceEvent)
    assert len(res) == 1, [e.describe() for e in res]
    e = res[0]
    assert e.order == k and e.target == "eigenfrequency"
    assert e.detuning == pytest.approx(0.0, abs=1e-9)
    assert e.excitation_hz == pytest.approx(600.0, rel=1e-9)
    assert e.omega_ratio == pytest.approx(k, rel=1e-9) and e.delta_d == pytest.approx(1 / k ** 2, rel=1e-9)
    st = mon.status()
    assert st.level == "WARN" and "order 8" in st.message
    assert st.values["Omega/omega"].startswith("8.00")


def test_speed_outside_band_no_resonance_and_surge_target():
    Om = 2 * math.pi * 600.0
    rec = syn.recording(6, Om / 8 * 1.05)           # 5 % off, band 3 %
    ev, mon = _res_events(rec, {"omega_n_rad_s": Om}, omega_ratio_min=5.0, delta_d_limit=0.5)
    assert not kinds(ev, ResonanceEvent) and mon.status().level == "OK"
    fs = 210.0          # Ω/ω = 8.57: 6 % from orders 8 and 9 of Ω
    rec = syn.recording(6, 2 * math.pi * fs / 3)
    ev, mon = _res_events(rec, {"omega_n_rad_s": Om, "surge_hz": fs}, omega_ratio_min=5.0, delta_d_limit=0.5)
    res = kinds(ev, ResonanceEvent)
    assert [(e.order, e.target) for e in res] == [(3, "surge")]
    assert res[0].target_hz == pytest.approx(fs)


def test_sweep_through_band_enters_once_and_leaves():
    Om = 2 * math.pi * 600.0
    w0, w1 = Om / 8 * 0.95, Om / 8 * 1.05   # orders 7 and 9 stay out of band
    T = 3.0
    rec = syn.recording(int((w0 + w1) / 2 * T / (2 * math.pi)), w0, alpha=(w1 - w0) / T)
    ev, mon = _res_events(rec, {"omega_n_rad_s": Om}, omega_ratio_min=5.0, delta_d_limit=0.5)
    res = kinds(ev, ResonanceEvent)
    assert [e.order for e in res] == [8]
    assert abs(res[0].detuning) <= 0.03 and res[0].detuning < -0.02   # entered at the low edge
    assert mon.cycles.active["eigenfrequency"] == 0                   # and left again


def test_low_omega_ratio_warns_with_event():
    Om = 2 * math.pi * 300.0
    rec = syn.recording(4, Om / 7.5)                 # Ω/ω = 7.5, between orders: no resonance
    ev, mon = _res_events(rec, {"omega_n_rad_s": Om}, omega_ratio_min=10.0, harmonic_max=5)
    low = kinds(ev, OmegaRatioEvent)
    assert len(low) == 1 and low[0].omega_ratio == pytest.approx(7.5, rel=1e-9)
    st = mon.status()
    assert st.level == "WARN" and "below 10" in st.message
    assert float(st.values["delta_d = (omega/Omega)^2"].split()[0]) == pytest.approx(1 / 7.5 ** 2, rel=1e-3)


def test_omega_param_overrides_derived():
    mon = StreamMonitor(MonitorConfig.from_params({"omega_n_rad_s": 1000.0}), derived={"omega_n_rad_s": 5.0})
    assert mon.omega_source() == (1000.0, "param")
    mon = StreamMonitor(MonitorConfig(), derived={"omega_n_rad_s": 5.0})
    assert mon.omega_source() == (5.0, "derived")
    mon.set_derived({"derived": {"omega_n_rad_s": 7.0}})
    assert mon.omega_source() == (7.0, "derived")


# --------------------------------------------------------------------------------- Ω from spectrum
def _bench_with_vibration(Om, zeta=0.03, A=400.0, n_cycles=10, omega=W_CAM, spacing_deg=0.5):
    rec = syn.recording(n_cycles, omega, spacing_deg=spacing_deg)
    t = rec[:, CI["time"]]
    th = rec[:, CI["cam_angle"]]
    acc = rec[:, CI["valve_acceleration"]]
    wd = Om * math.sqrt(1 - zeta ** 2)
    for c in range(n_cycles):
        t_o = float(np.interp((c * 360 + syn.OPEN_DEG) * syn.DEG, th, t))
        tau = t - t_o
        m = tau >= 0
        acc[m] += A * np.exp(-zeta * Om * tau[m]) * np.sin(wd * tau[m])
    rec[:, CI["contact_force"]] = np.nan
    rec[:, CI["seated"]] = np.nan
    return rec, wd


def test_omega_estimated_from_acceleration_spectrum():
    Om = 2 * math.pi * 470.0      # order 47 of the 10 Hz cam
    rec, wd = _bench_with_vibration(Om)
    th, w = rec[:, CI["cam_angle"]], rec[:, CI["cam_speed"]]
    est = estimate_omega_spectrum(th, w, rec[:, CI["valve_acceleration"]], rec[:, CI["kinematic_lift"]])
    assert est is not None
    assert est[0] == pytest.approx(wd, rel=5e-3)
    # without the vibration there is no clear peak: no estimate
    clean = syn.recording(10, W_CAM)
    assert estimate_omega_spectrum(clean[:, CI["cam_angle"]], clean[:, CI["cam_speed"]],
                                   clean[:, CI["valve_acceleration"]], clean[:, CI["kinematic_lift"]]) is None
    # in the monitor: bench data, no Ω given -> estimated after the window, used for the ratio
    mon = StreamMonitor(MonitorConfig.from_params({"estimate_window_cycles": 8}), clock=None)
    mon.feed(rec)
    Om_used, src = mon.omega_source()
    assert src == "estimate" and Om_used == pytest.approx(wd, rel=5e-3)
    assert mon.cycles.last["omega_ratio"] == pytest.approx(wd / W_CAM, rel=5e-3)


def test_omega_estimate_at_fine_spacing_is_decimated_and_agrees():
    """At 0.01° (36 000 samples per revolution) the estimator averages groups of q = 12 samples
    as the blocks arrive: its window holds ≤ 5760 points per revolution, and Ω agrees with the
    estimate over every sample (and with the true damped frequency)."""
    from valvetrain_twin.monitor.detectors import ESTIMATE_MAX_POINTS_PER_REV

    Om = 2 * math.pi * 470.0
    rec, wd = _bench_with_vibration(Om, n_cycles=9, spacing_deg=0.01)
    th, w = rec[:, CI["cam_angle"]], rec[:, CI["cam_speed"]]
    full = estimate_omega_spectrum(th[:36000 * 8], w[:36000 * 8], rec[:36000 * 8, CI["valve_acceleration"]],
                                   rec[:36000 * 8, CI["kinematic_lift"]])
    assert full is not None and full[0] == pytest.approx(wd, rel=5e-3)
    mon = StreamMonitor(MonitorConfig.from_params({"estimate_window_cycles": 8}), clock=None)
    held = 0
    for blk in syn.split_random(rec, np.random.default_rng(3), max_block=5000):
        mon.feed(blk)
        held = max(held, sum(len(p[0]) for p in mon.cycles._buf))
    assert mon.cycles._dec_q == 12
    assert held <= 8 * ESTIMATE_MAX_POINTS_PER_REV
    Om_used, src = mon.omega_source()
    assert src == "estimate"
    assert Om_used == pytest.approx(full[0], rel=1e-3)
    assert Om_used == pytest.approx(wd, rel=5e-3)


def test_omega_estimate_at_fine_spacing_survives_angle_jitter():
    """Measured angles are not exactly uniform (here ±0.01 % of the 0.01° spacing, as a bench's
    encoder or a rounded export gives): the decimated window is kept across blocks and Ω is found."""
    Om = 2 * math.pi * 470.0
    rec, wd = _bench_with_vibration(Om, n_cycles=9, spacing_deg=0.01)
    rng = np.random.default_rng(5)
    rec[:, CI["cam_angle"]] += rng.uniform(-1e-4, 1e-4, len(rec)) * 0.01 * syn.DEG
    mon = StreamMonitor(MonitorConfig.from_params({"estimate_window_cycles": 8}), clock=None)
    for blk in syn.split_random(rec, np.random.default_rng(3), max_block=5000):
        mon.feed(blk)
    Om_used, src = mon.omega_source()
    assert src == "estimate"
    assert Om_used == pytest.approx(wd, rel=5e-3)


# ------------------------------------------------------------------------ streaming = batch
def _rich_recording():
    """Speed ramp from 1200 to 3000 rpm with floats, bounces and resonance crossings."""
    w0, w1 = 2 * math.pi * 10.0, 2 * math.pi * 25.0
    T = 2.0
    rec = syn.recording(int((w0 + w1) / 2 * T / (2 * math.pi)), w0, alpha=(w1 - w0) / T, spacing_deg=0.5)
    n_cyc = int(rec[-1, CI["cam_angle"]] // (2 * math.pi))
    for c in range(5, n_cyc - 1, 3):
        syn.add_float(rec, c, 140.0 + c % 7, 160.0 + c % 5, slope_n_per_deg=50.0)
    for c in range(4, n_cyc - 1, 4):
        syn.add_bounce(rec, c, v0=0.5, u=0.15, decel=600.0)
    return rec


def _as_dicts(events):
    return sorted((e.to_dict() for e in events), key=lambda d: (d["time_start_s"], d["kind"]))


def _same(a, b):
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert x.keys() == y.keys()
        for k in x:
            if isinstance(x[k], float):
                assert y[k] == pytest.approx(x[k], rel=1e-12, abs=1e-12), k
            else:
                assert x[k] == y[k], k


def test_streaming_equals_batch_random_block_sizes():
    rec = _rich_recording()
    derived = {"omega_n_rad_s": 2 * math.pi * 300.0, "surge_hz": 140.0}
    cfg = MonitorConfig.from_params({"omega_ratio_min": 5.0})
    batch, _ = monitor_recording(rec, CHANNELS, cfg, derived)
    kinds_found = {e.kind for e in batch}
    assert {"float", "bounce", "resonance"} <= kinds_found, kinds_found
    ref = _as_dicts(batch)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        mon = StreamMonitor(cfg, derived=derived, clock=None)
        ev = []
        for blk in syn.split_random(rec, rng, max_block=[3, 50, 400, 2000][seed]):
            ev.extend(mon.feed(blk))
        ev.extend(mon.finish())
        _same(ref, _as_dicts(ev))


def test_discontinuity_restarts_tracking_without_crash():
    rec = syn.recording(3, W_CAM)
    syn.add_float(rec, 1, 150.0, 170.0)
    th = rec[:, CI["cam_angle"]] / syn.DEG
    cut = int(np.searchsorted(th, 360 + 160.0))
    mon = StreamMonitor(MonitorConfig(), clock=None)
    mon.feed(rec[:cut])
    assert mon.floats.active
    back = rec[cut - 50:].copy()                    # angle jumps back by 25 deg
    back[5, CI["cam_angle"]] = np.nan              # and a NaN row
    mon.feed(back)
    assert mon.n_discontinuities == 1 and mon.n_bad_samples == 1
    # the float restarted after the jump back: reported once, from the re-fed samples' own start
    fl = kinds(mon.events, FloatEvent)
    assert len(fl) == 1 and fl[0].cam_start_deg > 150.0 - 0.02
    with pytest.raises(InputError):
        mon.feed(np.zeros((3, 4)))


# ------------------------------------------------------------------------------------- status
def test_stale_timing_with_fake_clock():
    now = [100.0]
    mon = StreamMonitor(MonitorConfig.from_params({"stale_timeout_s": 0.5}), clock=lambda: now[0])
    assert mon.status().level == "STALE"           # nothing received yet
    mon.feed(syn.recording(0.5, W_CAM))
    assert mon.status().level != "STALE"
    now[0] = 100.49
    assert mon.status().level != "STALE"
    now[0] = 100.51
    st = mon.status()
    assert st.level == "STALE" and "0.51" in st.message
    mon.feed(np.zeros((0, len(CHANNELS))))         # an empty block is still input
    assert mon.status().level != "STALE"
    assert mon.status(now=101.2).level == "STALE"
    with pytest.raises(ConfigError, match="stale_timeout_s"):
        MonitorConfig.from_params({"stale_timeout_s": 1.5})


def test_error_level_holds_for_event_hold_then_clears():
    rec = syn.recording(30, W_CAM)                 # 3 s of sample time
    syn.add_float(rec, 2, 150.0, 170.0)
    mon = StreamMonitor(MonitorConfig.from_params({"event_hold_s": 1.0, "delta_d_limit": 0.5}), clock=None)
    t = rec[:, CI["time"]]
    t_end = (2 * 360 + 170.01) * syn.DEG / W_CAM
    i1 = int(np.searchsorted(t, t_end + 0.9))
    mon.feed(rec[:i1])
    assert mon.status().level == "ERROR" and "valve float at cam 149.99-170.01" in mon.status().message
    mon.feed(rec[i1:])
    st = mon.status()
    assert st.level == "OK" and st.values["float events"] == "1"
    assert st.values["last float"].startswith("cam 149.99-170.01 deg at 1200 rpm")


def test_config_validation_names_the_key():
    with pytest.raises(ConfigError, match="resonance_band_pct"):
        MonitorConfig.from_params({"resonance_band_pct": -1.0})
    with pytest.raises(ConfigError, match="did you mean 'float_source'"):
        MonitorConfig.from_params({"float_sourse": "force"})
    with pytest.raises(ConfigError, match="choose one of"):
        MonitorConfig.from_params({"omega_source": "guess"})
    c = MonitorConfig.from_params({"float_min_span_deg": 2.0, "harmonic_max": 6})
    assert c.float_min_span == pytest.approx(math.radians(2.0)) and c.harmonic_max == 6
    assert MonitorConfig.from_params(c.to_params()) == c


# ------------------------------------------------------------------- resonance weighed by the cam spectrum
def test_cam_order_amplitudes_of_a_known_trig_polynomial():
    """x(θ) = Σ c_k cos kθ has x'' amplitudes k² c_k exactly (FFT of a band-limited signal)."""
    from valvetrain_twin.monitor import cam_order_amplitudes

    coef = {2: 1e-3, 5: 2e-4, 11: 1e-6}

    class Ev:
        def valve(self, th):
            acc = sum(-k * k * c * np.cos(k * th) for k, c in coef.items())
            return type("K", (), {"acceleration": acc})()

    a = cam_order_amplitudes(Ev(), n_orders=20)
    want = np.zeros(20)
    for k, c in coef.items():
        want[k - 1] = k * k * c
    np.testing.assert_allclose(a, want, atol=1e-15)


def test_weak_cam_order_at_the_surge_is_not_flagged_strong_one_is():
    fs = 300.0
    w = 2 * math.pi * fs / 7                     # order 7 x ω = surge exactly
    rec = syn.recording(6, w)
    amps = np.ones(40)
    amps[6] = 0.055                              # order 7: 5.5 % of the strongest (< 6 % default)
    mon = StreamMonitor(MonitorConfig.from_params({"omega_ratio_min": 1.0, "delta_d_limit": 0.5}),
                        derived={"surge_hz": fs}, clock=None)
    mon.set_cam_orders(amps, "test")
    assert not kinds(mon.feed(rec), ResonanceEvent)
    amps[6] = 0.065                              # 6.5 %: flagged, with its amplitude in the event
    mon = StreamMonitor(MonitorConfig.from_params({"omega_ratio_min": 1.0, "delta_d_limit": 0.5}),
                        derived={"surge_hz": fs}, clock=None)
    mon.set_cam_orders(amps * 3e-3, "test")
    res = kinds(mon.feed(rec), ResonanceEvent)
    assert [(e.order, e.target) for e in res] == [(7, "surge")]
    assert res[0].relative_amplitude == pytest.approx(0.065) and res[0].amplitude_m_rad2 == pytest.approx(0.065 * 3e-3)
    assert "6.5 % of the strongest" in res[0].describe()
    # the parameter moves the line; 0 flags every order
    for pct, n in ((7.0, 0), (0.0, 1)):
        mon = StreamMonitor(MonitorConfig.from_params({"omega_ratio_min": 1.0, "delta_d_limit": 0.5,
                                                       "harmonic_min_pct": pct}), derived={"surge_hz": fs}, clock=None)
        mon.set_cam_orders(amps, "test")
        assert len(kinds(mon.feed(rec), ResonanceEvent)) == n, pct


def test_weighted_order_picks_the_strong_one_where_bands_overlap():
    from valvetrain_twin.monitor import weighted_resonance_order

    # Ω/ω = 20.4: orders 20 (-2 %) and 21 (+2.9 %) both in a 3 % band
    rel = np.ones(30)
    assert weighted_resonance_order(1.0, 20.4, 30, 0.03, rel, 0.02)[0] == 20
    rel[19] = 0.001
    k, det = weighted_resonance_order(1.0, 20.4, 30, 0.03, rel, 0.02)
    assert k == 21 and det == pytest.approx(21 / 20.4 - 1)
    assert weighted_resonance_order(1.0, 20.4, 20, 0.03, rel, 0.02)[0] == 0     # 21 > harmonic_max


def test_shipped_exhaust_cam_spectrum_and_effective_config_roundtrip():
    from valvetrain_twin.monitor import cam_orders_from_derived

    amps, src = cam_orders_from_derived({"valve": "exhaust"})
    assert amps is not None and "exhaust" in src
    rel = amps / amps.max()
    assert int(np.argmax(amps)) + 1 in (3, 4)          # the cam's main orders
    assert rel[13] > 0.1 and rel[16] < 0.06             # order 14 strong, 17 weak (config/twin.yaml's comment)
    assert cam_orders_from_derived({"valve": "nope"})[0] is None
    mon = StreamMonitor(MonitorConfig.from_params({"harmonic_max": 30}), derived={"surge_hz": 252.0})
    mon.set_cam_orders(amps, src)
    eff = json.loads(json.dumps(mon.effective()))
    assert eff["params"]["harmonic_max"] == 30 and eff["surge_hz"] == pytest.approx(252.0)
    assert MonitorConfig.from_params(eff["params"]) == mon.config
    np.testing.assert_array_equal(eff["cam_orders"]["amplitude_m_rad2"], amps)
    with pytest.raises(InputError):
        mon.set_cam_orders([0.0, 0.0])


def test_level_is_the_status_level_after_every_block():
    """monitor_node asks ``level()`` after each block (cheap) and builds ``status()`` only to publish:
    both agree after every block of streams that pass through OK, ERROR (a float and its hold), WARN
    (a resonance band, a low Ω/ω) and STALE."""
    rng = np.random.default_rng(5)
    seen = set()
    now = [0.0]
    rec = syn.recording(30, W_CAM)
    syn.add_float(rec, 2, 150.0, 170.0)
    Om = 2 * math.pi * 600.0
    w0, w1 = Om / 8 * 0.95, Om / 8 * 1.05
    sweep = syn.recording(int((w0 + w1) / 2 * 3.0 / (2 * math.pi)), w0, alpha=(w1 - w0) / 3.0)
    low = syn.recording(4, 2 * math.pi * 300.0 / 7.5)
    cases = [(rec, {}, {"event_hold_s": 0.5, "stale_timeout_s": 0.5}),
             (sweep, {"omega_n_rad_s": Om}, {"omega_ratio_min": 5.0, "delta_d_limit": 0.5}),
             (low, {"omega_n_rad_s": 2 * math.pi * 300.0}, {"omega_ratio_min": 10.0, "harmonic_max": 5})]
    for data, derived, params in cases:
        mon = StreamMonitor(MonitorConfig.from_params(params), derived=derived or None, clock=lambda: now[0])
        assert mon.level() == mon.status().level == "STALE"
        for block in syn.split_random(data, rng):
            now[0] += 0.01
            mon.feed(block)
            assert mon.level() == mon.status().level
            seen.add(mon.level())
        now[0] += 10.0
        assert mon.level() == mon.status().level == "STALE"
    assert seen >= {"OK", "ERROR", "WARN"}, seen


def test_kinematic_acceleration_uniform_spacing_is_the_general_formula():
    """The uniform-spacing shortcut of kinematic_acceleration (issue 17: 12× cheaper gradients) gives what
    numpy's non-uniform central differences give, to 1e-9 of the largest value; angles with jitter take the
    general path unchanged (bit for bit)."""
    from valvetrain_twin.monitor.resonance import kinematic_acceleration

    n = 7200
    th = 3.0 + np.arange(n) * math.radians(0.1)
    w = 110.0 * (1.0 + 0.03 * np.sin(3.0 * th))
    kin = 0.013 * np.maximum(0.0, np.sin(th)) ** 3

    def general(theta):
        x1 = np.gradient(kin, theta)
        return w ** 2 * np.gradient(x1, theta) + w * np.gradient(w, theta) * x1

    a = kinematic_acceleration(th, w, kin)
    ref = general(th)
    assert np.abs(a - ref).max() <= 1e-9 * np.abs(ref).max()
    jit = th + np.random.default_rng(2).uniform(-1e-4, 1e-4, n) * math.radians(0.1)
    assert np.array_equal(kinematic_acceleration(jit, w, kin), general(jit))
