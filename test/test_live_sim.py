"""Continuity and settled restarts of the live simulation (issue 10 items 1-3), ROS-free.

References: a continuous run of the same Stepper from rest over 60 revolutions (the settled cycle as
``simulate`` defines it), an uninterrupted 1 kHz crank stream, and the monitor over both. The rest
start of the behaviour before is run beside, to show that the checks would fail on it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as CI
from valvetrain_twin.contract import CHANNELS
from valvetrain_twin.crank_input import CrankInputGuard
from valvetrain_twin.dynamics import Stepper, load_valvetrain
from valvetrain_twin.live_sim import LiveSim
from valvetrain_twin.monitor import MonitorConfig, StreamMonitor
from valvetrain_twin.units import DEG, RPM

TWO_PI = 2 * math.pi


@pytest.fixture(scope="module")
def vt():
    data, _ = load_config(None)
    return load_valvetrain(data, valve="exhaust")


def _continuous(vt, model, spacing, w, target, revs=60):
    st = Stepper(vt, model, spacing, speed_quantum=0.0)
    st.reset(0.0, w, 0.0)
    for r in range(1, revs + 1):
        st.advance(r * TWO_PI, w)
    st.advance(target, w)
    return st


@pytest.mark.parametrize("model", ["1dof", "2dof", "ohc"])
@pytest.mark.parametrize("rpm, spacing", [(900.0, 0.25), (2400.0, 0.1), (2400.0, 0.7)])
def test_settled_restart_is_the_running_engine(vt, model, rpm, spacing):
    """reset_settled mid-event gives the next revolution of a 60-revolution continuous run within
    0.05 µm of lift and 1 N of contact force; a start at rest (the old restart) does not."""
    w = rpm * RPM / 2
    target = 60 * TWO_PI + 123.4 * DEG          # on the opening flank of the exhaust event
    ref = _continuous(vt, model, spacing, w, target)
    st = Stepper(vt, model, spacing, speed_quantum=0.0)
    info = st.reset_settled(target, w, 0.0)
    assert info["settled"] and 2 <= info["revs"] <= 40
    assert st.cam_angle == pytest.approx(ref.cam_angle, abs=1e-12)
    b_ref = ref.advance(target + TWO_PI, w)
    b = st.advance(target + TWO_PI, w)
    assert b.shape == b_ref.shape
    np.testing.assert_allclose(b[:, CI["cam_angle"]], b_ref[:, CI["cam_angle"]], atol=1e-12)
    assert np.abs(b[:, CI["valve_lift"]] - b_ref[:, CI["valve_lift"]]).max() < 5e-8
    assert np.abs(b[:, CI["contact_force"]] - b_ref[:, CI["contact_force"]]).max() < 1.0
    rest = Stepper(vt, model, spacing, speed_quantum=0.0)
    rest.reset(target, w, 0.0)
    b_rest = rest.advance(target + TWO_PI, w)
    assert np.abs(b_rest[:, CI["contact_force"]] - b_ref[:, CI["contact_force"]]).max() > 10.0


def _stream(rpm0, rpm1, t0, t1, rate=1000.0):
    """Crank readings (t, φ, φ̇) on a linear speed ramp rpm0 -> rpm1 [engine rpm] over [t0, t1]."""
    n = int(round((t1 - t0) * rate))
    t = t0 + np.arange(n + 1) / rate
    w0, w1 = rpm0 * RPM, rpm1 * RPM
    a = (w1 - w0) / (t1 - t0)
    phi = w0 * (t - t0) + 0.5 * a * (t - t0) ** 2
    return t, phi, w0 + a * (t - t0)


def _run(vt, readings, model="1dof", spacing=0.25, settle=True, keep=None, **guard):
    st = Stepper(vt, model, spacing)
    live = LiveSim(st, CrankInputGuard(**guard), settle=settle)
    blocks, restarts = [], []
    for i, (t, p, w) in enumerate(zip(*readings)):
        if keep is not None and not keep[i]:
            continue
        r = live.feed(float(t), float(p), float(w))
        assert not r.error, r.error
        if r.restart:
            restarts.append(r.restart)
        blocks.extend(r.blocks)
    return (np.vstack(blocks) if blocks else np.zeros((0, len(CHANNELS)))), restarts, live


def test_late_reading_is_integrated_through_without_a_hole(vt):
    """0.7 s without a reading at 2000 rpm (below gap_s): one late span, no restart, every sample
    there at uniform spacing, the same samples as the uninterrupted stream."""
    readings = _stream(2000.0, 2000.0, 0.0, 3.0)
    keep = np.ones(len(readings[0]), bool)
    keep[(readings[0] > 1.0) & (readings[0] < 1.7)] = False
    s_ref, r_ref, _ = _run(vt, readings)
    s, restarts, live = _run(vt, readings, keep=keep)
    assert [r.reason for r in restarts] == ["first_reading"] == [r.reason for r in r_ref]
    assert live.counts["late"] == 1 and live.late_max_s == pytest.approx(0.701, abs=2e-3)
    steps = np.diff(s[:, CI["cam_angle"]])
    assert np.allclose(steps, 0.25 * DEG, rtol=1e-9)
    assert s.shape == s_ref.shape
    assert np.abs(s[:, CI["valve_lift"]] - s_ref[:, CI["valve_lift"]]).max() < 1e-9
    assert np.abs(s[:, CI["time"]] - s_ref[:, CI["time"]]).max() < 1e-9


def test_late_span_on_a_speed_ramp_follows_the_ramp(vt):
    """A 0.5 s hole while the engine accelerates 1500 -> 2300 rpm (+53 %): the span's samples follow the
    ramp (speed channel within 0.6 % of the uninterrupted stream: pieces of ≤ 1 % speed change, each at
    its mean speed; lift within 5 µm, 4e-4 of the 13 mm peak)."""
    readings = _stream(1500.0, 2300.0, 0.0, 2.0)
    keep = np.ones(len(readings[0]), bool)
    keep[(readings[0] > 0.8) & (readings[0] < 1.3)] = False
    s_ref, _, _ = _run(vt, readings)
    s, restarts, live = _run(vt, readings, keep=keep)
    assert len(restarts) == 1 and live.counts["late"] == 1
    assert s.shape == s_ref.shape
    rel = np.abs(s[:, CI["cam_speed"]] / s_ref[:, CI["cam_speed"]] - 1.0)
    assert rel.max() < 6e-3
    assert np.abs(s[:, CI["valve_lift"]] - s_ref[:, CI["valve_lift"]]).max() < 5e-6


def test_span_of_hundreds_of_revolutions_does_not_fail(vt):
    """A 20 s silence at 2000 rpm with gap_s 30 s (an accelerated soak's engine time): 333 cam
    revolutions in one span were refused before (> 200 per call); now integrated in pieces."""
    t = np.array([0.0, 0.001, 0.002, 20.002, 20.003])
    w = 2000 * RPM
    s, restarts, live = _run(vt, (t, w * t, np.full(5, w)), gap_s=30.0)
    assert len(restarts) == 1 and live.counts["late"] == 1
    assert np.allclose(np.diff(s[:, CI["cam_angle"]]), 0.25 * DEG, rtol=1e-9)
    assert s[-1, CI["cam_angle"]] == pytest.approx(w * 20.003 / 2, abs=0.25 * DEG)


def _floats_and_bounces(vt, samples):
    from valvetrain_twin.dynamics.derived import derived_quantities

    mon = StreamMonitor(MonitorConfig(), derived=derived_quantities(vt), clock=None)
    ev = mon.feed(samples, CHANNELS) + mon.finish()
    return [e for e in ev if e.kind in ("float", "bounce")], mon


@pytest.mark.parametrize("model", ["1dof", "ohc"])
def test_restarts_below_the_separation_speed_raise_no_alarm(vt, model):
    """Jumps back and skips at 2000 rpm (separation speed ~2530-2610 rpm): each restarts on the
    settled cycle, the monitor reports no float or bounce. The old rest restart does on the same input."""
    t, phi, w = _stream(2000.0, 2000.0, 0.0, 2.0)
    for k, t_j in enumerate((0.3, 0.7, 1.1, 1.5)):     # mid-event jumps: back 90° crank, or on by 200°
        i = np.searchsorted(t, t_j)
        phi[i:] += (-90.0 if k % 2 == 0 else 200.0) * DEG
    s, restarts, live = _run(vt, (t, phi, w), model=model)
    assert [r.reason for r in restarts] == ["first_reading", "jump_back", "skip", "jump_back", "skip"]
    assert all(r.settled for r in restarts)
    ev, mon = _floats_and_bounces(vt, s)
    assert ev == [], [e.to_dict() for e in ev]
    assert mon.n_discontinuities >= 4
    s_old, restarts_old, _ = _run(vt, (t, phi, w), model=model, settle=False)
    ev_old, _ = _floats_and_bounces(vt, s_old)
    assert ev_old, "the rest restart should show its transient (else this test proves nothing)"


def test_model_change_restarts_on_the_new_models_settled_cycle(vt):
    t, phi, w = _stream(2000.0, 2000.0, 0.0, 0.5)
    st = Stepper(vt, "1dof", 0.25)
    live = LiveSim(st)
    events = []
    for i in range(len(t)):
        if i == 250:
            live.reconfigure(model="ohc")
        r = live.feed(float(t[i]), float(phi[i]), float(w[i]))
        if r.restart:
            events.append(r.restart.to_event())
    assert [e["reason"] for e in events] == ["first_reading", "model_change"]
    assert events[1]["kind"] == "restart" and events[1]["start_state"] == "settled cycle"
    assert st.model_name == "ohc"
    assert events[1]["engine_rpm"] == pytest.approx(2000.0, rel=1e-6)


def test_guard_default_gap_is_seconds_not_half_a_second():
    g = CrankInputGuard()
    w = 1500 * RPM
    assert g.check(0.0, 0.0, w).action == "resync"
    assert g.check(1.0, w * 1.0, w).action == "advance"        # 1 s late, the angle agrees
    assert g.check(3.5, w * 3.5, w).action == "resync"         # 2.5 s silence: a stop
    assert g.counts["gap"] == 1


def test_irregular_crank_timing_does_not_move_the_float_onset(vt):
    """A busy publisher: readings 0.7-5 ms apart (with the firing-order ripple) over the top of the
    demo's sweep. Each span runs at the speeds its readings give (mean speed, or the cubic Hermite of
    angle and speed over a long span): the float onset stays within 2 % of the regular 1 kHz stream
    and above 0.98 x the model's separation speed (2605 rpm; a 5 ms span holds 60 % of a ripple
    period that no reading saw, so some difference remains: 1.3 % with this seed).
    (Holding each span at its end speed, as before, floated at 2536 rpm on a demo bag whose regular
    replay floats from 2618 rpm: docs/reliability.md.)"""
    from valvetrain_twin import crank_profile as cp

    rng = np.random.default_rng(1)
    onset = {}
    for irregular in (False, True):
        sig = cp.CrankSignal(cp.sweep(700.0, 2925.0, 40.0), [3.0, 6.0], [0.15, 0.05])
        live = LiveSim(Stepper(vt, "ohc", 0.5))
        samples = []
        t = 16.0
        while t < 26.0:
            s = sig.sample(t)
            samples.extend(live.feed(s.time, s.angle, s.speed).blocks)
            t += rng.choice([0.0007, 0.001, 0.0015, 0.0035, 0.005]) if irregular else 0.001
        floats = [e for e in _floats_and_bounces(vt, np.vstack(samples))[0] if e.kind == "float"]
        assert floats
        onset[irregular] = min(e.speed_rpm for e in floats)
    assert onset[True] == pytest.approx(onset[False], rel=0.02)
    assert min(onset.values()) > 0.98 * 2605.0       # the ohc model's separation speed (float-speed)


def test_restart_events_are_reported_apart_from_the_verdicts():
    from valvetrain_twin.analysis.findings import findings_lines

    ev = [{"kind": "restart", "reason": "first_reading", "start_state": "settled cycle"},
          {"kind": "restart", "reason": "jump_back", "start_state": "settled cycle"}]
    lines = findings_lines(ev)
    assert lines[0].startswith("events     none")
    assert any(x.startswith("restarts   2 of the dynamics by sim_node (first_reading 1, jump_back 1), from the "
                            "settled cycle") for x in lines), lines


def test_a_first_reading_without_speed_starts_settled_at_the_next(vt):
    """An encoder that sends no velocity: the first reading has no speed for the settled cycle, so the
    dynamics start at the second one (speed from the angle step), on the settled cycle, not at rest."""
    live = LiveSim(Stepper(vt, "1dof", 0.25))
    w = 2000 * RPM
    r0 = live.feed(0.0, 0.0, None)
    assert r0.restart is None and not r0.blocks and not live.started
    r1 = live.feed(0.001, w * 0.001, None)
    assert r1.restart is not None and r1.restart.settled and r1.restart.reason == "first_reading"
    assert r1.restart.cam_speed_rad_s == pytest.approx(w / 2)
    r2 = live.feed(0.002, w * 0.002, None)
    assert r2.blocks and not r2.error


def test_deferred_readings_give_the_same_samples_and_restarts(vt):
    """feed(defer=True) + flush() per message of 20 readings (sim_node's crank batches, issue 17) against
    feed() one reading at a time, over a stream with the firing-order ripple, a late span, a jump back,
    a NaN angle, a gap and a model change: the same samples bit for bit, in the same order, and the same
    restarts (the deferred pieces before a restart come out in ``before``)."""
    from valvetrain_twin import crank_profile as cp

    sig = cp.CrankSignal(cp.sweep(1800.0, 2400.0, 4.0), [3.0, 6.0], [0.15, 0.05])
    readings = []
    t = 0.0
    while t < 3.0:
        s = sig.sample(t)
        readings.append([s.time, s.angle, s.speed])
        t += 0.03 if 1.0 < t < 1.1 else 0.001            # late spans (30 ms readings)
    readings = np.array(readings)
    readings[900, 1] -= 0.3                              # a jump back
    readings[1400, 1] = np.nan                           # a NaN angle
    readings = np.delete(readings, np.s_[1800:2500], axis=0)   # a gap (0.7 s): restarts
    out = {}
    for defer in (False, True):
        live = LiveSim(Stepper(vt, "ohc", 0.25), CrankInputGuard(gap_s=0.5))
        samples, restarts = [], []
        for i, (tt, phi, w) in enumerate(readings.tolist()):
            if i == 2000:
                live.reconfigure(model="2dof")            # between messages
            r = live.feed(tt, phi, w, defer=defer)
            samples.extend(r.before)
            if r.restart is not None:
                restarts.append((r.restart.reason, r.restart.time_s))
            samples.extend(r.blocks)
            assert not r.error
            if defer and (i % 20 == 19 or i == 1999):
                blocks, err = live.flush()
                assert not err
                samples.extend(blocks)
        if defer:
            samples.extend(live.flush()[0])
        out[defer] = (np.vstack(samples), restarts, dict(live.counts))
    a, b = out[False], out[True]
    assert a[0].shape == b[0].shape and len(a[0]) > 50_000
    assert np.array_equal(a[0], b[0])
    assert a[1] == b[1]
    reasons = [r for r, _ in a[1]]
    assert {"first_reading", "jump_back", "gap", "model_change"} <= set(reasons), reasons
    assert a[2] == b[2] and a[2]["late"] >= 1


def test_a_deferred_step_that_fails_restarts_at_the_next_reading(vt):
    """A failing step at flush (here: a NaN target slipped past the guard) is reported once, its pieces are
    dropped, and the next reading restarts on the settled cycle, as a failed step in feed() does."""
    live = LiveSim(Stepper(vt, "1dof", 0.25))
    w = 2000 * RPM
    for k in range(5):
        assert not live.feed(k * 1e-3, w * k * 1e-3, w).error
    live.feed(5e-3, w * 5e-3, w, defer=True)
    live._pend[0][-1] = float("nan")
    blocks, err = live.flush()
    assert blocks == [] and "not finite" in err
    r = live.feed(6e-3, w * 6e-3, w)
    assert r.restart is not None and r.restart.reason == "sim_error" and r.restart.settled
    assert live.feed(7e-3, w * 7e-3, w).blocks


def _faulty_stream():
    """3 s of 1 kHz readings of the ripple's sweep with every kind of fault the guard knows."""
    from valvetrain_twin import crank_profile as cp

    sig = cp.CrankSignal(cp.sweep(1800.0, 2400.0, 4.0), [3.0, 6.0], [0.15, 0.05])
    rows, t = [], 0.0
    while t < 3.0:
        s = sig.sample(t)
        rows.append([s.time, s.angle, s.speed])
        t += 0.03 if 1.0 < t < 1.1 else 0.001                # late spans (30 ms readings)
    r = np.array(rows)
    r[300, 2] = np.nan                                       # no speed (from the angle steps)
    r[500] = r[499]                                          # a duplicate
    r[700, 0] = r[699, 0] - 1e-4                             # out of order
    r[900, 1] -= 0.3                                         # a jump back
    r[1100, 2] *= 3.0                                        # a speed spike
    r[1300:1360, 1:] = [r[1299, 1], 0.0]                     # a stall (angle frozen, no speed), then on
    r[1500, 1] += 1.0                                        # a skip
    r[1700, 1] = 2e9                                         # an implausible angle
    r[1900, 2] = 0.0                                         # reported standstill while moving
    r[2100, 2] = -5.0                                        # a negative speed
    r[2700, 1] = np.nan                                      # a NaN angle
    return np.delete(r, np.s_[2300:2500], axis=0)            # a gap (0.2 s): restarts


def test_feed_run_leaves_the_guard_tracker_and_pieces_as_feed_does(vt):
    """LiveSim.feed_run (sim_node's loop over a crank message's readings, issue 17) against feed(defer=True)
    of each reading, over a stream with every fault the guard knows: the same samples bit for bit, the
    same restarts, and the guard's and the tracker's state equal after every message."""
    readings = _faulty_stream()
    msgs = [readings[k:k + 20].tolist() for k in range(0, len(readings), 20)]

    def state(live):
        g, tr = live.guard, live.tracker
        return (dict(g.counts), g.readings, g._t, g._phi, g._w, g._stall_since, g._stalled, g.last_fault,
                g.last_fault_detail, g.last_input_wall, g.last_fault_wall, tr._state, tr._wm, tr.updates,
                tr.innovation_max, dict(live.counts), live.started, live._prev, live._why)

    out = {}
    for fast in (False, True):
        live = LiveSim(Stepper(vt, "1dof", 0.25), CrankInputGuard(gap_s=0.1, max_speed_rad_s=600.0))
        samples, restarts, states, consumed = [], [], [], 0
        for m, msg in enumerate(msgs):
            wall = 100.0 + m * 0.02
            i = 0
            while i < len(msg):
                if fast:
                    j = live.feed_run(msg, i, wall)
                    consumed += j - i
                    i = j
                    if i == len(msg):
                        break
                tt, phi, w = msg[i]
                r = live.feed(tt, phi, None if w != w else w, wall=wall, defer=True)
                samples.extend(r.before)
                samples.extend(r.blocks)
                if r.restart is not None:
                    restarts.append((r.restart.reason, r.restart.time_s))
                assert not r.error
                i += 1
            blocks, err = live.flush()
            assert not err
            samples.extend(blocks)
            states.append(state(live))
        out[fast] = (np.vstack(samples), restarts, states, consumed)
    a, b = out[False], out[True]
    assert b[3] > 0.95 * len(readings)            # the fast loop took nearly every reading
    assert np.array_equal(a[0], b[0]) and len(a[0]) > 20_000
    assert a[1] == b[1]
    assert a[2] == b[2]
    counts = a[2][-1][0]
    for fault in ("nonfinite", "duplicate", "out_of_order", "jump_back", "skip", "stall", "gap", "speed_spike",
                  "implausible"):
        assert counts[fault] >= 1, (fault, counts)
    assert a[2][-1][15]["late"] >= 1
    assert counts["sim_error"] == 0
