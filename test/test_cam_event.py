"""Valve events: ramps, timing, rocker ratio and lash, continuity over a revolution, config checks."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

from valvetrain_twin.cam.event import carry_term, constant_velocity_law, load_event
from valvetrain_twin.config import load_yaml
from valvetrain_twin.errors import CompositionError, ConfigError, LawError

CONFIG = Path(__file__).resolve().parent.parent / "config" / "dmu_engine.yaml"


@pytest.fixture(scope="module")
def cfg():
    return load_yaml(CONFIG)


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_event_is_continuous_and_periodic(cfg, valve):
    ev = load_event(cfg, valve)
    n = 360_000
    theta, lift, d1, d2 = ev.table(n)
    dth = 2 * math.pi / n
    k = ev.cam(theta)
    # continuity (lift, velocity, acceleration) over the whole revolution, including the wrap
    for q, dq in ((lift, d1), (d1, d2), (d2, k.jerk)):
        jumps = np.abs(np.diff(np.append(q, q[0])))
        assert np.max(jumps) <= np.max(np.abs(dq)) * dth * 1.05 + 1e-15
    # each derivative against the numerical derivative of the one above (periodic central difference)
    for q, dq in ((lift, d1), (d1, d2)):
        num = (np.roll(q, -1) - np.roll(q, 1)) / (2 * dth)
        assert np.max(np.abs(num - dq)) < 1e-3 * np.max(np.abs(dq))
    # periodic in 2π, any real angle
    t = np.linspace(-20.0, 20.0, 1001)
    np.testing.assert_allclose(ev.cam(t).lift, ev.cam(t + 2 * math.pi * 3).lift, atol=1e-12)
    # base circle outside the event
    assert np.all(lift >= -1e-15)
    outside = (np.mod(theta - ev.open_angle, 2 * math.pi) > ev.duration)
    assert outside.sum() > 0 and np.all(lift[outside] == 0.0)


def test_intake_numbers_follow_the_config(cfg):
    ev = load_event(cfg, "intake")
    sec = cfg["events"]["intake"]
    h = (sec["opening_ramp"]["height_mm"] + sec["rise"]["lift_mm"]) * 1e-3
    assert ev.peak_lift == pytest.approx(h)
    theta, lift, _, _ = ev.table(72000)
    assert lift.max() == pytest.approx(h, rel=1e-9)
    assert ev.rocker_ratio == sec["rocker_ratio"]
    assert ev.lash == pytest.approx(sec["lash_mm"] * 1e-3)
    assert ev.peak_valve_lift == pytest.approx(sec["rocker_ratio"] * h - sec["lash_mm"] * 1e-3)
    # crank <-> cam 2:1: the ramp starts at crank open_crank_deg = cam open_crank_deg / 2
    assert math.degrees(ev.open_angle) == pytest.approx(sec["open_crank_deg"] / 2)
    a = ev.open_angle
    assert ev.cam(a - 1e-6).lift == 0.0 and ev.cam(a + math.radians(1.0)).lift > 0.0
    total = (sec["opening_ramp"]["angle_cam_deg"] + sec["rise"]["angle_cam_deg"] + sec["dwell_cam_deg"]
             + sec["return"]["angle_cam_deg"] + sec["closing_ramp"]["angle_cam_deg"])
    assert math.degrees(ev.duration) == pytest.approx(total)


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_valve_lift_is_rocker_times_cam_minus_lash(cfg, valve):
    ev = load_event(cfg, valve)
    theta = np.linspace(0, 2 * math.pi, 20001)
    c = ev.cam(theta)
    v = ev.valve(theta)
    expect = np.maximum(ev.rocker_ratio * c.lift - ev.lash, 0.0)
    np.testing.assert_allclose(v.lift, expect, atol=1e-15)
    open_ = expect > 0
    np.testing.assert_allclose(v.velocity[open_], ev.rocker_ratio * c.velocity[open_])
    assert np.all(v.velocity[~open_] == 0.0)
    # the valve opens and closes on the constant-velocity part of the ramps (lash take-up)
    vo, vc = ev.valve_open_close()
    ramp_v = c.velocity[np.argmin(np.abs(np.mod(theta - vo, 2 * math.pi)))]
    assert ramp_v > 0 and ev.cam(vo).lift == pytest.approx(ev.lash_lift, rel=1e-3)
    dur_crank = math.degrees((vc - vo) % (2 * math.pi)) * 2
    assert 240.0 <= dur_crank <= 280.0
    assert 14e-3 <= ev.peak_valve_lift <= 18e-3


def test_constant_velocity_ramp_plateau():
    b = 0.25
    law = constant_velocity_law(b)
    u = np.linspace(b, 1 - b, 11)
    _, f1, f2, _ = law.unit_rise(u)
    np.testing.assert_allclose(f1, 1 / (1 - b))
    np.testing.assert_allclose(f2, 0.0, atol=1e-12)
    assert law.ca == pytest.approx(math.pi / (2 * b * (1 - b)), rel=1e-6)
    with pytest.raises(LawError):
        constant_velocity_law(0.7)


def _bad(cfg, path, value):
    c = copy.deepcopy(cfg)
    node = c
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[k]
    if value is KeyError:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return c


@pytest.mark.parametrize("path,value,needle", [
    ("events.intake.rise.lift_mm", -1.0, "events.intake.rise.lift_mm"),
    ("events.intake.rise.lift_mm", math.nan, "events.intake.rise.lift_mm"),
    ("events.intake.rise.angle_cam_deg", 400.0, "events.intake.rise.angle_cam_deg"),
    ("events.intake.rise.law", "cycloid", "did you mean 'cycloidal'"),
    ("events.intake.rocker_ratio", 0.0, "events.intake.rocker_ratio"),
    ("events.intake.rise", KeyError, "events.intake.rise"),
    ("events.intake.opening_ramp.height_mm", 0.1, "lash"),
    ("events.intake.return.angle_cam_deg", 300.0, "360"),
    ("events.intake.dwell_cm_deg", 1.0, "did you mean 'dwell_cam_deg'"),
])
def test_config_faults_name_the_yaml_path(cfg, path, value, needle):
    with pytest.raises(ConfigError) as ei:
        load_event(_bad(cfg, path, value), "intake")
    assert needle in str(ei.value)


def test_event_that_does_not_close_is_a_composition_error(cfg):
    c = _bad(cfg, "events.intake.return.lift_mm", 10.0)
    with pytest.raises(CompositionError) as ei:
        load_event(c, "intake")
    assert "does not close" in str(ei.value) and ei.value.quantity == "lift"
    sec = cfg["events"]["intake"]
    residual = (sec["opening_ramp"]["height_mm"] + sec["rise"]["lift_mm"] - 10.0
                - sec["closing_ramp"]["height_mm"]) * 1e-3
    assert abs(residual) > 1e-4 and ei.value.jump == pytest.approx(residual)


def test_unknown_valve(cfg):
    with pytest.raises(ConfigError, match="did you mean 'intake'"):
        load_event(cfg, "intak")


# --------------------------------------------------------------------------------------------
# ramp ends: carry-through (default) and at rest (previous behaviour)
# --------------------------------------------------------------------------------------------
def _seg(ev, name):
    return next(s for s in ev.segments if s.name == name)


def _all_ramps(cfg, end):
    c = copy.deepcopy(cfg)
    for valve in ("intake", "exhaust"):
        for r in ("opening_ramp", "closing_ramp"):
            c["events"][valve][r]["end"] = end
    return c


def test_carry_term_closed_form():
    v, w = 2.0e-3, 1.1
    x = np.linspace(0.0, w, 200_001)
    c = carry_term(x, v, w)
    dx = x[1] - x[0]
    # each quantity is the derivative of the one above (central differences) ...
    for q, dq in ((c.lift, c.velocity), (c.velocity, c.acceleration), (c.acceleration, c.jerk)):
        num = np.gradient(q, dx)[1:-1]
        assert np.max(np.abs(num - dq[1:-1])) < 1e-6 * np.max(np.abs(dq))
    # ... the velocity starts at v and ends at 0, with zero acceleration and jerk at both ends
    assert c.velocity[0] == pytest.approx(v) and abs(c.velocity[-1]) < 1e-15
    for q in (c.acceleration, c.jerk):
        assert abs(q[0]) < 1e-15 and abs(q[-1]) < 1e-12
    # lift L_c = v w / 2 (the 3-4-5 step is odd about u = 1/2), trapezoid-integrated velocity agrees
    assert c.lift[-1] == pytest.approx(v * w / 2, rel=1e-12)
    assert np.trapezoid(c.velocity, x) == pytest.approx(v * w / 2, rel=1e-9)
    assert carry_term(np.array([1.5 * w]), v, w).lift[0] == pytest.approx(v * w / 2)
    # the added deceleration peaks at u = 1/2: -v·S'(1/2)/w = -1.875 v / w
    assert np.min(c.acceleration) == pytest.approx(-1.875 * v / w, rel=1e-6)


@pytest.mark.parametrize("valve", ["intake", "exhaust"])
def test_ramp_velocity_is_carried_into_the_flank(cfg, valve):
    ev = load_event(cfg, valve)
    ro, rise, ret, rc = (_seg(ev, n) for n in ("opening_ramp", "rise", "return", "closing_ramp"))
    sec = cfg["events"][valve]
    b = sec["opening_ramp"].get("blend_fraction", 0.25)
    V = ro.dh / (ro.width * (1 - b / 2))         # ramp velocity [m/rad]: blend at the start only
    assert rise.carry == pytest.approx(V) and V > 0
    Vc = rc.law.unit_rise(1.0)[1] * (-rc.dh) / rc.width
    assert ret.carry == pytest.approx(Vc) and Vc > 0
    eps = 1e-9
    for joint, v_expect in ((ev.open_angle + rise.start, V), (ev.open_angle + rc.start, -Vc)):
        before, after = ev.cam(joint - eps), ev.cam(joint + eps)
        assert before.velocity == pytest.approx(v_expect, rel=1e-6)
        assert after.velocity == pytest.approx(v_expect, rel=1e-6)
        assert abs(before.acceleration - after.acceleration) < 1e-6 * np.max(np.abs(ev.table(3600)[3]))
    # no deceleration anywhere on the opening ramp; the closing ramp only decelerates the fall (acc >= 0)
    for seg, sign in ((ro, 1.0), (rc, 1.0)):
        phi = np.linspace(seg.start, seg.start + seg.width, 2001)
        acc = ev.cam(ev.open_angle + phi).acceleration
        assert np.all(sign * acc >= -1e-12)
    # the flank ends its stroke exactly: full lift at the end of the rise, ramp height at the end of the return
    assert ev.cam(ev.open_angle + rise.start + rise.width).lift == pytest.approx(rise.lift0 + rise.dh, abs=1e-12)
    assert ev.cam(ev.open_angle + rc.start).lift == pytest.approx(-rc.dh, abs=1e-12)
    assert ev.cam(ev.open_angle + rise.start + rise.width).velocity == pytest.approx(0.0, abs=1e-12)


def test_closing_ramp_is_the_time_reversed_opening_ramp(cfg):
    c = copy.deepcopy(cfg)
    sec = c["events"]["exhaust"]
    sec["closing_ramp"] = dict(sec["opening_ramp"])
    ev = load_event(c, "exhaust")
    ro, rc = _seg(ev, "opening_ramp"), _seg(ev, "closing_ramp")
    s = np.linspace(0.0, ro.width, 501)
    o = ev.cam(ev.open_angle + ro.start + s)
    k = ev.cam(ev.open_angle + rc.start + rc.width - s)
    np.testing.assert_allclose(k.lift, o.lift, atol=1e-15)
    np.testing.assert_allclose(k.velocity, -o.velocity, atol=1e-12)
    np.testing.assert_allclose(k.acceleration, o.acceleration, atol=1e-9)


def test_end_rest_keeps_the_previous_ramp(cfg):
    """end: rest = a symmetric 0 -> V -> 0 ramp and a flank starting at rest (the decelerating ramp end)."""
    c = _all_ramps(cfg, "rest")
    ev = load_event(c, "exhaust")
    ro, rise, rc = _seg(ev, "opening_ramp"), _seg(ev, "rise"), _seg(ev, "closing_ramp")
    assert rise.carry == 0.0 and _seg(ev, "return").carry == 0.0
    b = c["events"]["exhaust"]["opening_ramp"]["blend_fraction"]
    law = constant_velocity_law(b)
    phi = np.linspace(0.0, ro.width, 1001)
    np.testing.assert_allclose(ev.cam(ev.open_angle + phi).lift, law.evaluate(phi, ro.dh, ro.width).lift,
                               atol=1e-15)
    assert ev.cam(ev.open_angle + rise.start).velocity == pytest.approx(0.0, abs=1e-12)
    # the ramp-end deceleration pi/2·V/(b·beta) at low lift, V = h/(beta (1 - b))
    V = ro.dh / (ro.width * (1 - b))
    acc = ev.cam(ev.open_angle + phi).acceleration
    assert np.min(acc) == pytest.approx(-math.pi / 2 * V / (b * ro.width), rel=1e-4)
    # the closing ramp is the same symmetric law, mirrored
    phc = np.linspace(0.0, rc.width, 1001)
    np.testing.assert_allclose(ev.cam(ev.open_angle + rc.start + phc).lift,
                               law.evaluate_return(phc, -rc.dh, rc.width).lift, atol=1e-15)
    # with carry the low-lift deceleration is gone: min acceleration below the ramp height + 0.5 mm
    carry = load_event(cfg, "exhaust")
    for e, expect_neg in ((ev, True), (carry, False)):
        th = np.linspace(e.open_angle, e.open_angle + e.duration / 2, 20001)
        k = e.cam(th)
        low = k.lift < _seg(e, "opening_ramp").dh + 0.5e-3
        assert (np.min(k.acceleration[low]) < -0.5 * math.pi / 2 * V / (b * ro.width)) == expect_neg


@pytest.mark.parametrize("change,exc,needle", [
    ({"law": "cycloidal", "end": "carry"}, ConfigError, "opening_ramp.end"),
    ({"end": "stop"}, ConfigError, "choose one of: carry, rest"),
    ({"carry_fraction": 0.0}, ConfigError, "carry_fraction"),
    ({"height_mm": 3.0, "angle_cam_deg": 6.0}, CompositionError, "carried into the flank"),
])
def test_ramp_end_config_faults(cfg, change, exc, needle):
    c = copy.deepcopy(cfg)
    c["events"]["intake"]["opening_ramp"].update(change)
    if "height_mm" in change:  # keep the event closed: the return takes the extra ramp height
        c["events"]["intake"]["rise"]["lift_mm"] = 3.0
    with pytest.raises(exc) as ei:
        load_event(c, "intake")
    assert needle in str(ei.value)


def test_carry_fraction_shortens_the_velocity_decay(cfg):
    c = copy.deepcopy(cfg)
    c["events"]["intake"]["opening_ramp"]["carry_fraction"] = 0.5
    ev = load_event(c, "intake")
    rise = _seg(ev, "rise")
    assert rise.carry_width == pytest.approx(0.5 * rise.width)
    a = ev.open_angle + rise.start
    # the carried velocity has decayed at the end of its width; the whole event stays continuous
    assert carry_term(np.array([rise.carry_width]), rise.carry, rise.carry_width).velocity[0] == pytest.approx(0.0)
    theta, lift, d1, d2 = ev.table(360_000)
    for q, dq in ((lift, d1), (d1, d2)):
        assert np.max(np.abs(np.diff(np.append(q, q[0])))) <= np.max(np.abs(dq)) * (2 * math.pi / 360_000) * 1.05
    assert ev.cam(a + rise.width).lift == pytest.approx(rise.lift0 + rise.dh, abs=1e-12)


def _open_close_every_sample(ev):
    """The reference of ValveEvent.valve_open_close: the cam evaluated at every one of its 200 001
    samples, the first and last above the lash lift, linear interpolation (the method before it
    evaluated only the samples that decide the crossings)."""
    phi = np.linspace(0.0, ev.duration, 200_001)
    lift = ev._cam_phi(phi).lift
    up = np.nonzero(lift > ev.lash_lift)[0]
    if up.size == 0:
        return (math.nan, math.nan)

    def cross(i0, i1):
        l0, l1 = lift[i0] - ev.lash_lift, lift[i1] - ev.lash_lift
        return phi[i0] + (phi[i1] - phi[i0]) * (l0 / (l0 - l1) if l0 != l1 else 0.0)

    a = cross(up[0] - 1, up[0]) if up[0] > 0 else 0.0
    b = cross(up[-1], up[-1] + 1) if up[-1] + 1 < phi.size else ev.duration
    return ((ev.open_angle + a) % (2 * math.pi), (ev.open_angle + b) % (2 * math.pi))


def _events_for_open_close():
    """Every shipped config's events, the exhaust event over the study factors' ranges (lash, laws,
    rise angle; seeded), a measured lift table (lash 0 and 0.3 mm), one that never opens."""
    import dataclasses
    import random

    from valvetrain_twin.cam.table import table_event
    from valvetrain_twin.config import apply_overrides
    from valvetrain_twin.errors import TwinError

    repo = CONFIG.parent.parent
    out = []
    for f in sorted((repo / "config").glob("*.yaml")):
        c = load_yaml(f)
        for v in (c.get("events") or {}) if isinstance(c, dict) else ():
            out.append((f"{f.name}:{v}", load_event(c, v)))
    base = load_yaml(CONFIG)
    rng = random.Random(14)
    laws = ["modified-sine", "cycloidal", "modified-trapezoidal", "poly-345", "poly-4567"]
    while sum(1 for name, _ in out if name.startswith("design")) < 40:
        ov = [f"events.exhaust.lash_mm={rng.uniform(0.3, 0.75)}", f"events.exhaust.return.law={rng.choice(laws)}",
              f"events.exhaust.rise.law={rng.choice(laws)}", f"events.exhaust.rise.angle_cam_deg={rng.uniform(52, 64)}"]
        try:
            out.append((f"design {ov}", load_event(apply_overrides(base, ov), "exhaust")))
        except TwinError:
            pass
    m = table_event(repo / "config" / "measured_lift_example.csv")
    out += [("table lash 0", m), ("table lash 0.3 mm", table_event(repo / "config" / "measured_lift_example.csv",
                                                                  lash=0.3e-3))]
    ex = load_event(base, "exhaust")
    out.append(("never opens", dataclasses.replace(ex, lash=2.0 * ex.rocker_ratio * ex.peak_lift)))
    return out


def test_valve_open_close_equals_every_sample_bit_for_bit():
    """valve_open_close evaluates ~1/60 of its samples (the coarse ones and the intervals near the lash
    lift); its result is bit-identical to evaluating all 200 001 (the gas timing EVO of every loaded
    valvetrain, and so the gas force curve, the separation speed and contact forces, unchanged)."""
    evs = _events_for_open_close()
    assert len(evs) >= 45
    calls = []
    for name, ev in evs:
        ref = _open_close_every_sample(ev)
        orig = ev._cam_phi
        ev._cam_phi = lambda phi, _o=orig: (calls.append(phi.size), _o(phi))[1]
        try:
            got = ev.valve_open_close()
        finally:
            del ev._cam_phi
        if name == "never opens":
            assert all(math.isnan(x) for x in ref + got)
            continue
        assert got == ref, (name, np.subtract(got, ref))
        assert sum(calls) < 200_001 / 20, (name, calls)      # the point: far fewer samples evaluated
        calls.clear()
