"""Crank-encoder signal (ROS-free): profiles integrate exactly, fluctuation is consistent, faults appear."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from valvetrain_twin import crank_profile as cp
from valvetrain_twin.errors import ConfigError, InputError
from valvetrain_twin.units import DEG, RPM


@pytest.mark.parametrize("prof", [
    cp.constant(900.0),
    cp.ramp(600.0, 2100.0, 10.0, hold_s=2.0),
    cp.sweep(600.0, 2400.0, 20.0, cycles=2, hold_s=1.0),
    cp.steps([600.0, 1500.0, 800.0], 4.0, 0.5),
])
def test_angle_is_integral_of_speed(prof):
    # independent reference: adaptive quadrature of the speed
    for t in (0.0, 0.37, 3.9, 4.2, 11.0, 25.0, 50.0):
        ref, _ = quad(lambda s: float(prof.speed(s)), 0.0, t, limit=200, points=[x for x in prof.times if x < t] or None)
        assert float(prof.angle(t)) == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_sweep_goes_up_and_down():
    p = cp.sweep(600.0, 2100.0, 30.0)
    assert float(p.speed(0.0)) == pytest.approx(600 * RPM)
    assert float(p.speed(15.0)) == pytest.approx(2100 * RPM)
    assert float(p.speed(30.0)) == pytest.approx(600 * RPM)
    assert float(p.speed(7.5)) == pytest.approx(float(p.speed(22.5)))
    assert p.end_time == pytest.approx(30.0)


def test_steps_hold_then_change_over_transition():
    p = cp.steps([600.0, 1200.0], 5.0, transition_s=1.0)
    assert float(p.speed(3.9)) == pytest.approx(600 * RPM)
    assert float(p.speed(4.5)) == pytest.approx(900 * RPM)
    assert float(p.speed(6.0)) == pytest.approx(1200 * RPM)


def test_fluctuation_speed_is_derivative_of_angle():
    sig = cp.CrankSignal(cp.constant(1200.0), orders=[3.0, 6.0], amplitudes_deg=[0.5, 0.2])
    t = np.linspace(0.1, 0.3, 2001)
    phi, w = sig.ideal(t)
    dphi = np.gradient(phi, t)
    assert np.max(np.abs(dphi[5:-5] - w[5:-5])) < 1e-3 * 1200 * RPM
    # the angle really oscillates around the mean with the given amplitude
    dev = phi - sig.profile.angle(t)
    x = np.linspace(0, 2 * np.pi, 100001)
    ref = np.max(np.abs(0.5 * np.sin(3 * x) + 0.2 * np.sin(6 * x))) * DEG
    assert np.max(np.abs(dev)) == pytest.approx(ref, rel=0.02)


def test_fluctuation_refuses_backward_rotation():
    with pytest.raises(ConfigError, match="backwards"):
        cp.CrankSignal(cp.constant(600.0), orders=[6.0], amplitudes_deg=[20.0])


def test_csv_trace(tmp_path, repo):
    f = tmp_path / "trace.csv"
    f.write_text("# bench run\ntime_s,engine_rpm\n10.0,600\n12.0,1800\n14.0,1800\n")
    p = cp.from_csv(f)
    assert p.times[0] == 0.0 and float(p.speed(1.0)) == pytest.approx(1200 * RPM)
    # the shipped example parses
    ex = cp.from_csv(repo / "config" / "speed_trace_example.csv")
    assert ex.end_time > 0


@pytest.mark.parametrize("text, match", [
    ("t,rpm\n0,1\n", "header"),
    ("time_s,engine_rpm\n0,abc\n", "not a number"),
    ("time_s,engine_rpm\n0,100\n0,200\n", "increase"),
    ("time_s,engine_rpm\n", "no data"),
])
def test_csv_errors(tmp_path, text, match):
    f = tmp_path / "bad.csv"
    f.write_text(text)
    with pytest.raises(InputError, match=match):
        cp.from_csv(f)


def test_unknown_profile_names_choices():
    with pytest.raises(ConfigError, match="sweep"):
        cp.build_profile("swep")


def _run(sig, rate=1000.0, t_end=2.0):
    out = []
    for k in range(int(t_end * rate)):
        s = sig.sample(k / rate)
        out.append(s)
    return out


def test_clean_signal_is_monotonic_and_finite():
    s = _run(cp.CrankSignal(cp.ramp(600.0, 1200.0, 2.0)))
    ang = np.array([x.angle for x in s])
    assert np.all(np.diff(ang) > 0) and np.all(np.isfinite(ang))


def test_imperfections_appear():
    imp = cp.Imperfections(drop_prob=0.1, stall_at_s=0.5, stall_s=0.2, jump_at_s=1.0, jump_deg=-30.0,
                           nan_at_s=1.5, nan_count=3, noise_deg=0.01, jitter_s=2e-4)
    sig = cp.CrankSignal(cp.constant(1200.0), imperfections=imp, seed=1)
    s = _run(sig)
    dropped = sum(x is None for x in s)
    assert 150 < dropped < 260  # ~10 % of 2000
    got = [x for x in s if x is not None]
    stalled = [x for x in got if 0.5 <= x.time < 0.7]
    assert len(stalled) > 150 and all(x.fault == "stall" for x in stalled)
    assert all(x.speed == 0.0 for x in stalled)
    base = [x.angle for x in stalled]
    assert max(base) - min(base) < 0.1 * DEG  # frozen (up to noise)
    # jump back by 30 deg right after 1.0 s
    before = [x for x in got if x.time < 1.0][-1]
    after = [x for x in got if x.time >= 1.0][0]
    assert after.angle - before.angle == pytest.approx(-30 * DEG + 1200 * RPM * (after.time - before.time), abs=0.05 * DEG)
    nans = [x for x in got if x.fault == "nan"]
    assert len(nans) == 3 and all(math.isnan(x.angle) for x in nans)
    assert all(math.isfinite(x.angle) for x in got if x.fault != "nan")
    times = [x.time for x in got]
    assert all(b > a for a, b in zip(times, times[1:]))  # jitter never reorders


def test_silent_stall_sends_nothing():
    sig = cp.CrankSignal(cp.constant(600.0), imperfections=cp.Imperfections(stall_at_s=0.2, stall_s=0.3,
                                                                             stall_mode="silent"))
    s = _run(sig, t_end=1.0)
    assert all(x is None for x in s[200:500]) and all(x is not None for x in s[500:])


def test_bad_imperfection_values():
    with pytest.raises(ConfigError, match="drop_prob"):
        cp.Imperfections(drop_prob=1.5)
    with pytest.raises(ConfigError, match="stall_mode"):
        cp.Imperfections(stall_mode="sometimes")


def test_per_reading_path_equals_the_array_path():
    """sample() evaluates one instant with plain floats (SpeedProfile.at, CrankSignal._ideal_at): the
    same angle and speed as the array functions, before the start, at every breakpoint, past the end."""
    prof = cp.build_profile("sweep", low_rpm=700.0, high_rpm=2925.0, period_s=40.0, cycles=1)
    for p in (prof, cp.constant(1500.0), cp.build_profile("steps", steps_rpm=[700.0, 1800.0, 900.0], step_s=2.0,
                                                          transition_s=0.3)):
        sig = cp.CrankSignal(p, [3.0, 6.0], [0.15, 0.05], seed=0)
        ts = np.concatenate([np.linspace(-1.0, p.end_time + 5.0, 3001), p.times])
        phi_a, w_a = sig.ideal(ts)
        one = np.array([sig._ideal_at(float(t)) for t in ts])
        np.testing.assert_allclose(one[:, 0], phi_a, rtol=0, atol=1e-9)
        np.testing.assert_allclose(one[:, 1], w_a, rtol=1e-12, atol=1e-9)
