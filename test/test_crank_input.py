"""sim_node's crank-input guard (ROS-free): every bad input is classified, counted, resynchronised."""

from __future__ import annotations

import math

import pytest

from valvetrain_twin.crank_input import CrankInputGuard
from valvetrain_twin.units import DEG, RPM

W = 1200 * RPM  # crank rad/s


def feed(g, n, t0=0.0, phi0=0.0, dt=1e-3, w=W):
    out = []
    for k in range(n):
        t = t0 + k * dt
        out.append(g.check(t, phi0 + w * (t - t0), w))
    return out


def test_clean_stream_advances_at_half_crank_angle():
    g = CrankInputGuard()
    d = feed(g, 100)
    assert d[0].action == "resync" and d[0].fault == ""
    assert all(x.action == "advance" for x in d[1:])
    assert d[-1].cam_angle == pytest.approx(W * 0.099 / 2) and d[-1].cam_speed == pytest.approx(W / 2)
    assert g.status()[0] == "OK" and sum(g.counts.values()) == 0


@pytest.mark.parametrize("bad, fault", [
    ((0.1, math.nan, W), "nonfinite"),
    ((0.1, 1.0, math.inf), "nonfinite"),
    ((math.nan, 1.0, W), "nonfinite"),
    ((0.099, W * 0.099, W), "duplicate"),
    ((0.05, W * 0.05, W), "out_of_order"),
])
def test_unusable_readings_are_dropped(bad, fault):
    g = CrankInputGuard()
    feed(g, 100)
    d = g.check(*bad)
    assert d.action == "drop" and d.fault == fault and g.counts[fault] == 1
    # the stream continues as if nothing happened
    assert g.check(0.1, W * 0.1, W).action == "advance"
    lvl, msg, vals = g.status()
    assert lvl == "WARN" and fault in msg and vals[f"{fault}_count"] == "1"


def test_jump_back_and_skip_resync():
    g = CrankInputGuard()
    feed(g, 100)
    d = g.check(0.1, W * 0.1 - 30 * DEG, W)
    assert d.action == "resync" and d.fault == "jump_back"
    assert g.check(0.101, W * 0.101 - 30 * DEG, W).action == "advance"
    d = g.check(0.102, W * 0.102 + 90 * DEG, W)
    assert d.action == "resync" and d.fault == "skip"
    assert g.counts["jump_back"] == 1 and g.counts["skip"] == 1


def test_small_noise_and_dropped_messages_are_not_faults():
    g = CrankInputGuard()
    feed(g, 50)
    # 5 dropped messages (dt = 6 ms), consistent angle: advance
    assert g.check(0.055, W * 0.055 + 0.05 * DEG, W).action == "advance"
    assert sum(g.counts.values()) == 0


def test_stall_then_resume():
    g = CrankInputGuard(stall_s=0.02)
    feed(g, 10)
    phi = W * 0.009
    acts = [g.check(0.01 + k * 1e-3, phi, 0.0) for k in range(50)]
    assert all(a.action == "hold" for a in acts)
    assert g.stalled and g.counts["stall"] == 1 and g.status()[0] == "WARN"
    d = g.check(0.061, phi + W * 0.052, W)   # angle resumes where the shaft really is
    assert d.action == "resync" and not g.stalled


def test_gap_and_stale():
    g = CrankInputGuard(gap_s=0.2, stale_s=1.0)
    assert g.status()[0] == "STALE"
    feed(g, 10)
    d = g.check(1.0, W * 1.0, W)
    assert d.action == "resync" and d.fault == "gap"
    g.check(1.001, W * 1.001, W, wall=100.0)
    assert g.status(wall_now=100.5)[0] != "STALE"
    assert g.status(wall_now=101.5)[0] == "STALE"


def test_jump_back_while_moving_fast_is_a_jump_back_not_a_skip():
    # at 3700 rpm the shaft turns 22 deg per ms: a 45 deg jump back still gives a positive step
    w = 3700 * RPM
    g = CrankInputGuard()
    feed(g, 50, w=w)
    d = g.check(0.051, w * 0.051 - 45 * DEG, w)
    assert d.action == "resync" and d.fault == "jump_back"


def test_noisy_frozen_angle_with_zero_speed_is_a_stall_never_an_advance_at_zero_speed():
    import numpy as np

    rng = np.random.default_rng(0)
    g = CrankInputGuard(stall_s=0.02)
    feed(g, 10)
    phi = W * 0.009
    acts = [g.check(0.01 + k * 1e-3, phi + rng.normal(0, 0.02 * DEG), 0.0) for k in range(100)]
    assert all(a.action in ("hold", "advance") for a in acts)
    assert all(a.cam_speed > 0 for a in acts if a.action == "advance")
    assert g.counts["stall"] == 1 and g.counts["skip"] == 0 and g.counts["jump_back"] == 0


def test_warn_fades_after_warn_hold_s_live_and_latches_offline():
    """A fault makes the live input WARN for warn_hold_s (wall) after the last one, then OK with the
    counts still in the message; without wall times (offline) WARN stays once a fault was handled."""
    from valvetrain_twin.crank_input import CrankInputGuard

    g = CrankInputGuard(warn_hold_s=10.0)
    w = 100.0 * 2 * math.pi / 60 * 20      # 2000 rpm [rad/s]
    t = 0.0
    for k in range(50):
        t = k * 1e-3
        g.check(t, w * t, w, wall=1000.0 + t)
    assert g.level(1000.05) == "OK"
    g.check(t + 3.0, w * (t + 3.0), w, wall=1003.0)           # a 3 s silence: gap (restart)
    assert g.counts["gap"] == 1
    assert g.level(1004.0) == "WARN" and g.status(1004.0)[0] == "WARN"
    for k in range(1, 20):                                     # readings flow again, healthy
        g.check(t + 3.0 + k * 1e-3, w * (t + 3.0 + k * 1e-3), w, wall=1003.0 + k * 1.0)
    lv, msg, values = g.status(1022.0)
    assert lv == "OK" and "faults handled earlier: gap 1" in msg and values["gap_count"] == "1"
    assert g.level(1022.0) == "OK"
    off = CrankInputGuard()
    off.check(0.0, 0.0, w)
    off.check(3.0, 3.0 * w, w)                                 # gap, no wall times
    assert off.status()[0] == "WARN" and off.level() == "WARN"


def test_input_lag_reports_the_age_of_the_newest_reading_only_on_the_stamps_clock():
    from valvetrain_twin.crank_input import InputLag

    lag = InputLag(warn_s=0.5)
    assert math.isnan(lag.take_max()) and lag.level(math.nan) == "OK"
    lag.update(100.0, 100.002)
    lag.update(100.001, 100.9)              # taken 0.9 s late (a stall, a busy machine)
    lag.update(100.002, 100.010)
    m = lag.take_max()
    assert m == pytest.approx(0.899) and lag.level(m) == "WARN"
    assert lag.last_s == pytest.approx(0.008)
    m = lag.take_max()                      # a new period: nothing taken since
    assert math.isnan(m) and lag.level(m) == "OK"
    lag.update(200.0, 200.003)
    assert lag.level(lag.take_max()) == "OK"
    # stamps on another time base: an old recording replayed, a time-scaled encoder -> not a lag
    lag.update(1.0e9, 1.0e9 + 3600.0)
    lag.update(1.0e9 + 100.0, 1.0e9 + 10.0)
    assert math.isnan(lag.take_max()) and math.isnan(lag.last_s)
    assert lag.worst_s == pytest.approx(0.899)
