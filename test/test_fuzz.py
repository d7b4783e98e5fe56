"""Bounded, seeded property tests of the entry points that take outside input (issue 11): the crank
guard with the live simulation behind it, the sample-block and crank-batch decoders with the
monitor behind them, and the config loader with its overrides. Each must either accept the input
or refuse it with the twin's own error (never another exception, never a non-finite sample out),
and finish quickly. ``derandomize``: the same examples on every run (CI stays reproducible)."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from valvetrain_twin.errors import TwinError  # noqa: E402

FUZZ = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# floats an encoder, a network or a file can deliver: ordinary, huge, tiny, NaN, inf
WILD = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64),
                 st.floats(min_value=-1e3, max_value=1e3), st.sampled_from([0.0, -0.0, 1e300, -1e300, 5e-324]))


@pytest.fixture(scope="module")
def live_factory():
    from valvetrain_twin.config import load_config
    from valvetrain_twin.crank_input import CrankInputGuard
    from valvetrain_twin.dynamics import Stepper, load_valvetrain
    from valvetrain_twin.live_sim import LiveSim
    from valvetrain_twin.units import RPM

    data, _ = load_config(None)
    vt = load_valvetrain(data, valve="exhaust")
    return lambda: LiveSim(Stepper(vt, "1dof", 1.0), CrankInputGuard(max_speed_rad_s=4600 * RPM))


# a plausible stream (1 ms readings near 1500 rpm) with faults spliced in: the shape a bad encoder has
READING = st.tuples(st.floats(min_value=0.0, max_value=0.2),          # stamp step [s]
                    st.floats(min_value=-3.0, max_value=40.0),        # angle step [rad]
                    st.one_of(st.none(), st.floats(min_value=-10.0, max_value=1000.0)),   # speed [rad/s]
                    st.sampled_from(["ok"] * 6 + ["nan_t", "nan_phi", "inf_w", "back", "huge"]))


@settings(FUZZ, max_examples=60)
@given(st.lists(READING, min_size=1, max_size=60))
def test_live_sim_never_raises_nor_emits_a_non_finite_sample(live_factory, readings):
    live = live_factory()
    t, phi = 1.7e9, 0.0
    rows = 0
    for dt, dphi, w, kind in readings:
        t, phi = t + dt, phi + dphi
        tt, pp, ww = t, phi, w
        if kind == "nan_t":
            tt = math.nan
        elif kind == "nan_phi":
            pp = math.nan
        elif kind == "inf_w":
            ww = math.inf
        elif kind == "back":
            pp = phi - 50.0
        elif kind == "huge":
            pp = 1e15
        r = live.feed(tt, pp, ww, wall=time.monotonic())
        assert r.decision.action in ("advance", "resync", "hold", "drop")
        for b in r.blocks:
            assert np.isfinite(b).all()
            assert b.shape[1] == 14
            assert np.all(np.diff(b[:, 1]) > 0)          # cam angle increasing within a block
            rows += len(b)
    # work bounded by the input (no runaway): at most the cam angle the readings moved, at 1° spacing
    # (a step is <= 40 rad crank = 20 rad cam = 1146 samples; a 1e15 rad skip is refused, not integrated)
    assert rows <= 1200 * len(readings)


@FUZZ
@given(st.lists(st.tuples(WILD, WILD, st.one_of(st.none(), WILD)), min_size=1, max_size=40))
def test_guard_classifies_any_floats(readings):
    from valvetrain_twin.crank_input import MAX_ANGLE_RAD, CrankInputGuard

    g = CrankInputGuard(max_speed_rad_s=1000.0)
    for t, phi, w in readings:
        d = g.check(t, phi, w, wall=0.0)
        assert d.action in ("advance", "resync", "hold", "drop")
        if d.action in ("advance", "resync"):
            assert math.isfinite(d.cam_angle) and abs(d.cam_angle) <= MAX_ANGLE_RAD
            assert math.isfinite(d.cam_speed) and 0.0 <= d.cam_speed <= 1000.0
    assert g.status(0.0)[0] in ("OK", "WARN", "STALE")


class _Dim:
    def __init__(self, label, size, stride):
        self.label, self.size, self.stride = label, size, stride


class _Msg:
    def __init__(self, dims, data, offset):
        self.layout = type("L", (), {"dim": dims, "data_offset": offset})()
        self.data = data


LABELS = st.one_of(st.just("time[s],cam_angle[rad],cam_speed[rad/s],valve_lift[m],valve_velocity[m/s],"
                           "valve_acceleration[m/s^2],kinematic_lift[m],contact_force[N],seat_force[N],"
                           "spring_force_retainer[N],spring_force_seat[N],drive_torque[N*m],contact_lost[1],"
                           "seated[1]"),
                   st.just("time[s],crank_angle[rad],crank_speed[rad/s]"),
                   st.text(max_size=60))


@FUZZ
@given(st.integers(0, 3), st.integers(-5, 400), st.integers(-3, 20), LABELS, st.integers(-2, 50),
       st.lists(WILD, max_size=300))
def test_block_and_batch_decoders_refuse_or_decode_any_layout(ndims, n, c, label, offset, values):
    """The monitor's path (unpack_block -> StreamMonitor.feed) and the crank batch parser on any layout:
    decoded consistently with it, or refused with the twin's error / ValueError."""
    import array

    from valvetrain_twin.contract import parse_crank_batch, unpack_block
    from valvetrain_twin.monitor import StreamMonitor

    dims = [_Dim("sample", n, n * c), _Dim(label, c, c), _Dim("x", 1, 1)][:ndims]
    msg = _Msg(dims, array.array("d", values), offset)
    try:
        block, channels = unpack_block(msg)
    except TwinError:
        pass
    else:
        assert block.shape == (n, c) and len(channels) == c
        mon = StreamMonitor(clock=None)
        try:
            mon.feed(block, channels)
        except TwinError:
            pass
    try:
        a = parse_crank_batch(msg)
    except ValueError:
        pass
    else:
        assert a.shape == (n, 3)


OVERRIDE = st.one_of(
    st.text(max_size=80),
    st.builds(lambda k, v: f"{k}={v}", st.sampled_from([
        "valvetrains.exhaust.valve.mass_kg", "valvetrains.exhaust.springs.0.rate_n_per_mm", "engine.overspeed_rpm",
        "events.exhaust.lash_mm", "+valvetrains.exhaust.new", "valvetrains", "a.b.c"]),
        st.one_of(st.text(max_size=40), st.floats(allow_nan=True).map(repr), st.sampled_from(
            ["[1, 2]", "{a: 1}", "&a [*a]", "!!python/object:os.system", "1e999", "-0.2", "nan", "''"]))))


@FUZZ
@given(st.lists(OVERRIDE, max_size=8))
def test_config_loader_accepts_or_refuses_any_overrides(overrides):
    from valvetrain_twin.config import load_config
    from valvetrain_twin.dynamics import load_valvetrain

    try:
        data, _ = load_config(None, overrides)
        load_valvetrain(data, valve="exhaust")
    except TwinError as exc:
        assert str(exc) and len(str(exc)) < 2000          # one bounded line, not a dump of the input
