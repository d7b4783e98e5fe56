"""The crank-angle tracking filter between the guard and the dynamics (issue 10: no false float
from encoder noise), ROS-free. References: the noise-free signal, closed-form angle and speed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from valvetrain_twin import crank_profile as cp
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNELS
from valvetrain_twin.crank_input import AngleTracker
from valvetrain_twin.dynamics import Stepper, load_valvetrain
from valvetrain_twin.dynamics.derived import derived_quantities
from valvetrain_twin.live_sim import TRACK_TAU_S, LiveSim
from valvetrain_twin.monitor import MonitorConfig, StreamMonitor
from valvetrain_twin.units import DEG, RPM


def _feed(tr, t, th, w, measured=True):
    tr.reset(t[0], th[0], w[0])
    out = [(th[0], w[0])] + [tr.update(t[i], th[i], w[i], measured) for i in range(1, len(t))]
    return np.array(out)


def _ripple(n=3000, rate=1000.0, rpm=2400.0, amp_deg=0.15, order=3.0):
    """Cam angle and speed of a crank at ``rpm`` with a firing-order ripple (closed form)."""
    t = np.arange(n) / rate
    w0 = rpm * RPM / 2
    nu = order * w0 * 2            # ripple frequency [rad/s]: crank order × crank speed
    th = w0 * t + 0.5 * amp_deg * DEG * np.sin(nu * t)
    w = w0 + 0.5 * amp_deg * DEG * nu * np.cos(nu * t)
    return t, th, w


def test_clean_readings_pass_unchanged_ripple_included():
    """Angle and speed that agree (a firing-order ripple of 0.15° crank at 120 Hz, 8 readings a
    period): the tracked angle is the read angle within 2.5 % of the ripple's amplitude (what the
    end-corrected trapezoid misses at 8 readings a period), the speed within 0.05 %."""
    t, th, w = _ripple()
    out = _feed(AngleTracker(0.01), t, th, w)
    amp = 0.5 * 0.15 * DEG                                   # ripple amplitude [rad cam]
    assert np.abs(out[:, 0] - th).max() < 0.035 * amp          # the first step: the plain trapezoid
    assert np.abs(out[10:, 0] - th[10:]).max() < 0.025 * amp
    assert np.abs(out[:, 1] - w).max() < 5e-4 * w.mean()
    # at 1/10 of the frequency the same filter follows within 0.1 %
    t, th, w = _ripple(order=0.3)
    out = _feed(AngleTracker(0.01), t, th, w)
    assert np.abs(out[10:, 0] - th[10:]).max() < 1e-3 * amp


def test_noise_is_not_integrated_as_speed_steps():
    """0.02° crank noise on the angle (speed exact): the speed of each step (Δθ/Δt, what the dynamics
    follow) scatters ≥ 5× less than unfiltered, and the angle error is below the noise."""
    t, th, w = _ripple()
    rng = np.random.default_rng(3)
    noisy = th + rng.normal(0.0, 0.01 * DEG, len(t))          # 0.02° crank = 0.01° cam
    out = _feed(AngleTracker(0.01), t, noisy, w)
    true_step = np.diff(th) / np.diff(t)
    raw_err = np.std(np.diff(noisy) / np.diff(t) - true_step)
    trk_err = np.std(np.diff(out[200:, 0]) / np.diff(t[200:]) - true_step[200:])
    assert trk_err < raw_err / 5.0
    assert np.std(out[200:, 0] - th[200:]) < 0.6 * 0.01 * DEG


def test_speed_bias_leaves_no_lag():
    """The reported speed reads 1 % high: the bias state takes it up; after 20 τ the tracked angle is
    on the measured one within 1e-4 rad (a first-order loop would lag by 1 % · ω · τ = 1.3e-3 rad)."""
    t, th, w = _ripple(n=1000, amp_deg=0.0)
    out = _feed(AngleTracker(0.01), t, th, 1.01 * w)
    assert abs(out[-1, 0] - th[-1]) < 1e-4
    assert abs(out[-1, 1] - w[-1]) < 1e-3 * w[-1]


def test_without_speed_or_off_the_angles_pass():
    t, th, w = _ripple(n=200)
    rng = np.random.default_rng(1)
    noisy = th + rng.normal(0.0, 0.01 * DEG, len(t))
    np.testing.assert_array_equal(_feed(AngleTracker(0.01), t, noisy, w, measured=False)[:, 0], noisy)
    np.testing.assert_array_equal(_feed(AngleTracker(0.0), t, noisy, w)[:, 0], noisy)


def _onset(vt, der, noise_deg, tau, seed=4):
    """Float onset [rpm] of ohc at 0.5° on a 2450 -> 2800 rpm ramp (4 s, 1 kHz, the demo's ripple),
    the angle with Gaussian noise and 0.2 ms timing jitter."""
    prof = cp.build_profile("ramp", low_rpm=2450.0, high_rpm=2800.0, ramp_s=4.0)
    sig = cp.CrankSignal(prof, [3.0, 6.0], [0.15, 0.05], cp.Imperfections(noise_deg=noise_deg, jitter_s=2e-4),
                         seed=seed)
    live = LiveSim(Stepper(vt, "ohc", 0.5), track_tau_s=tau)
    mon = StreamMonitor(MonitorConfig(), derived=der, clock=None)
    ev = []
    for k in range(1, 4001):
        x = sig.sample(k * 1e-3)
        for b in live.feed(x.time, x.angle, x.speed).blocks:
            ev.extend(mon.feed(b, CHANNELS))
    ev.extend(mon.finish())
    return min((e.speed_rpm for e in ev if e.kind == "float"), default=math.nan)


@pytest.mark.parametrize("seed", [4])
def test_noisy_encoder_floats_where_the_clean_one_does(seed):
    """With 0.02° crank noise and 0.2 ms jitter, the default filter keeps the float onset within
    0.5 % of the clean signal's; unfiltered, the same signal (this seed) floats > 1 % earlier."""
    data, _ = load_config(None)
    vt = load_valvetrain(data, valve="exhaust")
    der = derived_quantities(vt)
    clean = _onset(vt, der, 0.0, TRACK_TAU_S, seed)
    filt = _onset(vt, der, 0.02, TRACK_TAU_S, seed)
    raw = _onset(vt, der, 0.02, 0.0, seed)
    assert math.isfinite(clean) and 2500.0 < clean < 2750.0
    assert abs(filt - clean) < 0.005 * clean, (clean, filt, raw)
    assert raw < clean * 0.99, (clean, filt, raw)


def test_after_a_long_gap_the_reading_is_taken_as_it_is():
    """A starved encoder: 344 ms without a reading in a rippled stream (seen live: the valve floated
    9 % early 0.35 s after such a gap, from a ~20 rad/s speed bias the filter took from it). After a
    span longer than τ the tracker takes the reading as it is, and the steps that follow run at the
    true speed (within 0.1 %)."""
    t, th, w = _ripple(n=1500)
    keep = np.ones(len(t), bool)
    keep[600:944] = False                      # 344 readings missing
    t, th, w = t[keep], th[keep], w[keep]
    out = _feed(AngleTracker(0.01), t, th, w)
    k = int(np.flatnonzero(np.diff(t) > 0.1)[0]) + 1   # the first reading after the gap
    assert out[k, 0] == th[k] and out[k, 1] == w[k]
    steps = np.diff(out[k:k + 60, 0]) / np.diff(t[k:k + 60])
    true = np.diff(th[k:k + 60]) / np.diff(t[k:k + 60])
    assert np.abs(steps - true).max() < 1e-3 * w.mean()
