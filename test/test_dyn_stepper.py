"""Stepper API (docs/interfaces.md), batch simulate / sweep, and the CLI commands of the dynamics."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from valvetrain_twin.cli import main
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.contract import N_CHANNELS
from valvetrain_twin.dynamics import Stepper, load_valvetrain, simulate, sweep
from valvetrain_twin.errors import SimulationError
from valvetrain_twin.units import engine_rpm_to_cam_rad_s


@pytest.fixture(scope="module")
def vt():
    return load_valvetrain(load_config(None)[0], "exhaust")


W = engine_rpm_to_cam_rad_s(2100.0)


@pytest.mark.parametrize("model", ["1dof", "2dof", "ohc"])
def test_block_rows_at_sample_angles_and_chunking_invariance(vt, model):
    sp = 0.5
    one = Stepper(vt, model, sp)
    one.reset(0.0, W, 0.0)
    a = one.advance(2 * math.pi, W, time=2 * math.pi / W)
    assert a.shape == (720, N_CHANNELS) and a.dtype == np.float64
    k = np.round(np.degrees(a[:, C["cam_angle"]]) / sp)
    assert np.array_equal(k, np.arange(1, 721))                         # k·spacing in (θ_prev, θ1]
    assert np.allclose(a[:, C["time"]], a[:, C["cam_angle"]] / W)
    assert np.all(np.isfinite(a))
    ch = Stepper(vt, model, sp)
    ch.reset(0.0, W, 0.0)
    cuts = np.sort(np.random.default_rng(3).uniform(0, 2 * math.pi, 40))
    blocks = [ch.advance(c, W) for c in cuts] + [ch.advance(2 * math.pi, W)]
    assert any(len(b) == 0 for b in [ch.advance(2 * math.pi, W)])      # nothing new: n = 0
    b = np.concatenate(blocks)
    assert b.shape == a.shape
    cols = [C[n] for n in ("valve_lift", "valve_velocity", "contact_force", "seat_force", "seated")]
    assert np.allclose(b[:, cols], a[:, cols], rtol=1e-9, atol=1e-9)


def test_speed_change_time_interpolation_and_reconfigure_keeps_state(vt):
    st = Stepper(vt, "1dof", 0.5)
    st.reset(0.0, W, 10.0)
    st.advance(math.radians(100), W, time=10.0 + math.radians(100) / W)
    b = st.advance(math.radians(110), 1.1 * W, time=20.0)
    # time interpolated linearly by angle between the two calls
    th = b[:, C["cam_angle"]]
    t_prev = 10.0 + math.radians(100) / W
    assert np.allclose(b[:, C["time"]], t_prev + (th - math.radians(100)) / math.radians(10) * (20.0 - t_prev))
    assert np.all(b[:, C["cam_speed"]] == 1.1 * W)
    z_before = st.state
    import copy
    cfg = copy.deepcopy(load_config(None)[0])
    cfg["valvetrains"]["exhaust"]["springs"][0]["preload_n"] = 700.0
    vt2 = load_valvetrain(cfg, "exhaust")
    st.reconfigure(valvetrain=vt2)
    assert np.array_equal(st.state, z_before)           # pending until the next advance
    ref = Stepper(vt, "1dof", 0.5)
    ref.reset(0.0, W, 0.0)
    ref.advance(math.radians(100), W)
    ref.advance(math.radians(110), 1.1 * W)
    c1 = st.advance(math.radians(200), W)
    c0 = ref.advance(math.radians(200), W)
    # continuous (same state) at the first sample, then the stiffer preload shows
    assert abs(c1[0, C["valve_lift"]] - c0[0, C["valve_lift"]]) < 1e-6
    assert c1[:, C["spring_force_retainer"]].max() > c0[:, C["spring_force_retainer"]].max() + 100
    assert st.derived["preload_n"] == 700.0
    # model change: starts from the quasi-static state of the new model, continues
    st.reconfigure(model="ohc", spacing_deg=0.25)
    c2 = st.advance(math.radians(230), W)
    assert len(c2) == 120 and np.all(np.isfinite(c2))


def test_errors(vt):
    st = Stepper(vt, "1dof", 0.5)
    with pytest.raises(SimulationError, match="before reset"):
        st.advance(1.0, W)
    st.reset(0.0, W)
    with pytest.raises(SimulationError, match="must be > 0"):
        st.advance(1.0, 0.0)
    with pytest.raises(SimulationError, match="not finite"):
        st.advance(float("nan"), W)
    with pytest.raises(SimulationError, match="revolutions"):
        st.advance(1e6, W)
    with pytest.raises(SimulationError, match="spacing_deg"):
        Stepper(vt, "1dof", 0.0)
    with pytest.raises(SimulationError, match="unknown model"):
        st.reconfigure(model="4dof")
    assert len(st.advance(-1.0, W)) == 0      # angle went back (jitter): nothing crossed


def test_simulate_settles_and_summarises(vt):
    r = simulate(vt, "ohc", 1000.0, cycles=2)
    assert r.settled and r.samples.shape == (1440, N_CHANNELS)
    s = r.summary()
    assert s["peak_lift_mm"] == pytest.approx(vt.event.peak_valve_lift * 1e3, rel=0.02)
    assert s["min_contact_force_n"] > 0 and not s["float"]
    assert s["peak_spring_force_n"] > vt.preload + vt.spring_rate * 0.9 * vt.event.peak_valve_lift
    assert s["seatings_per_cycle"] >= 1
    many = simulate(vt, "1dof", [1000.0, 2000.0], processes=1)
    assert [m.rpm for m in many] == [1000.0, 2000.0]
    # the inertia force m·ω²·x'' eats into the contact force as the speed rises
    assert many[1].summary()["min_contact_force_n"] < many[0].summary()["min_contact_force_n"]


def test_sweep_parallel_equals_serial(vt):
    a = sweep(vt, "1dof", 1000, 3000, 500, processes=2)
    b = sweep(vt, "1dof", 1000, 3000, 500, processes=1)
    assert a["rpm"] == [1000.0, 1500.0, 2000.0, 2500.0, 3000.0]
    for x, y in zip(a["results"], b["results"]):
        assert x["min_contact_force_n"] == y["min_contact_force_n"]
    assert a["dynamic_separation_speed_rpm"] in (None, *a["rpm"])
    orders = a["harmonics"]
    assert orders[0]["order"] == 1
    assert orders[1]["resonance_rpm_train"] == pytest.approx(120 * a["derived"]["f_n_hz"] / 2)


def test_cli_simulate_sweep_float_speed(tmp_path, capsys):
    csv = tmp_path / "s.csv"
    png = tmp_path / "s.png"
    assert main(["simulate", "--rpm", "1800", "--model", "2dof", "--json", "--csv", str(csv), "--plot", str(png)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["summary"]["rpm"] == 1800.0 and out["derived"]["f_n_hz"] > 100
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (720, N_CHANNELS) and png.stat().st_size > 10000
    assert main(["sweep", "--rpm-from", "1000", "--rpm-to", "2000", "--rpm-step", "500", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["rpm"] == [1000.0, 1500.0, 2000.0] and len(out["results"]) == 3
    assert main(["float-speed", "--config", "config/paper_fig2b.yaml", "--valve", "paper", "--json",
                 "--rpm-from", "2000", "--rpm-to", "4500", "--rpm-step", "500"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["qs_separation_speed_rpm"] > 0
    assert out["dynamic_separation_speed_rpm"] is None or 2000 <= out["dynamic_separation_speed_rpm"] <= 4500
    # user errors: one line, no traceback, non-zero exit
    assert main(["simulate", "--rpm", "-5"]) == 2
    assert main(["simulate", "--rpm", "2000", "--set", "valvetrains.exhaust.valve.mass_kg=-1"]) == 2
    assert main(["sweep", "--rpm-from", "2000", "--rpm-to", "1000", "--rpm-step", "10"]) == 2
    err = capsys.readouterr().err
    assert "valvetrains.exhaust.valve.mass_kg = -1 kg is out of range" in err and "Traceback" not in err
    assert "--rpm-to 1000 is below --rpm-from 2000" in err


def test_dynamic_figures(tmp_path):
    from valvetrain_twin.analysis.dyn_figures import draw_dynamic_figures, dynamic_acceleration
    from valvetrain_twin.config import default_config_path, load_yaml

    paths = draw_dynamic_figures(tmp_path)
    assert [p.name for p in paths] == ["fig08_cycloidal_dynamic_acceleration.png",
                                       "fig12_modified_trapezoidal_dynamic_acceleration.png"]
    assert all(p.stat().st_size > 20000 for p in paths)
    cfg = load_yaml(default_config_path("paper_fig2b.yaml"))
    th, a, kin, d, s = dynamic_acceleration(cfg, "cycloidal", 20.0, 2100.0)
    # the dynamic acceleration follows the kinematic one, with vibration at Ω on top
    assert np.corrcoef(a, kin)[0, 1] > 0.9
    assert np.abs(a - kin).max() > 0.05 * np.abs(kin).max()


def test_speed_trace_follows_piecewise_speed(vt):
    from valvetrain_twin.dynamics.batch import simulate_trace

    crank = [0.0, 720.0, 1440.0, 2160.0]
    rpm = [1000.0, 1500.0, 2000.0, 2000.0]
    b = simulate_trace(vt, "2dof", crank, rpm, spacing_deg=0.5)
    assert b.shape == (3 * 720, N_CHANNELS)
    w = b[:, C["cam_speed"]]
    assert np.allclose(w[:720], engine_rpm_to_cam_rad_s(1000.0)) and np.allclose(w[-720:], engine_rpm_to_cam_rad_s(2000.0))
    # time advances by Δθ/ω in each segment
    t = b[:, C["time"]]
    assert t[719] == pytest.approx(2 * math.pi / engine_rpm_to_cam_rad_s(1000.0))
    assert t[1439] - t[719] == pytest.approx(2 * math.pi / engine_rpm_to_cam_rad_s(1500.0))
    with pytest.raises(Exception, match="increasing crank angles"):
        simulate_trace(vt, "1dof", [0.0, 0.0], [1000.0, 1000.0])


def test_coil_bind_flagged_at_extreme_overspeed(vt):
    """Far beyond float the valve flies past the solid length: the summary says so (no stop modelled)."""
    s = simulate(vt, "1dof", 8000.0, max_settle_cycles=3).summary()
    assert s["float"] and s["coil_bind"]
    assert not simulate(vt, "1dof", 1500.0).summary()["coil_bind"]


def test_float_flag_separates_float_from_seat_bounce():
    """Float = contact open on the lobe with the valve in the air before it has landed; a lift-off after
    landing on the closing ramp is a seat bounce (seated 1 -> 0 -> 1), not float."""
    from valvetrain_twin.dynamics.integrator import float_flags

    kin = np.array([0, 1, 2, 3, 2, 1, 0.5, 0.2, 0.1, 0.0, 0.0]) * 1e-3
    kvel = np.array([0, 1, 1, 1, -1, -1, -1, -1, -1, 0, 0.0])
    seated = np.array([1, 0, 0, 0, 0, 0, 0, 1, 0, 1, 1.0])
    cam_open = np.array([1, 0, 1, 0, 0, 1, 0, 1, 1, 1, 1.0])
    f, landed = float_flags(kin, kvel, seated, cam_open, False)
    #                    lift-off after opening impact (2) and on the return flank (5) are float;
    #                    the rebound at 8 after landing at 7 is a bounce
    assert f.tolist() == [0, 0, 1, 0, 0, 1, 0, 0, 0, 0, 0]
    assert landed
    f2, landed2 = float_flags(kin[1:4], kvel[1:4], seated[1:4], cam_open[1:4], True)
    assert f2.tolist() == [0, 1, 0] and not landed2          # the next opening clears 'landed'


@pytest.mark.parametrize("model", ["1dof", "ohc"])
def test_finest_spacing_agrees_with_a_coarser_one(vt, model):
    """0.001° (the lower end of the range, 360 000 samples per revolution) reproduces the 0.01° run at
    every shared cam angle: same grid points, lift within 1 nm, contact force within 0.1 N; 0.0009°
    is refused by name."""
    fine, coarse = Stepper(vt, model, 0.001), Stepper(vt, model, 0.01)
    for st in (fine, coarse):
        st.reset(0.0, W, 0.0)
    a = coarse.advance(2 * math.pi, W, time=2 * math.pi / W)
    b = fine.advance(2 * math.pi, W, time=2 * math.pi / W)
    assert len(b) == 360000 and len(a) == 36000
    shared = b[9::10]
    assert np.array_equal(np.round(np.degrees(shared[:, C["cam_angle"]]) / 0.01), np.arange(1, 36001))
    assert np.abs(shared[:, C["valve_lift"]] - a[:, C["valve_lift"]]).max() < 1e-9
    assert np.abs(shared[:, C["contact_force"]] - a[:, C["contact_force"]]).max() < 0.1
    with pytest.raises(SimulationError, match=r"spacing_deg = 0.0009 .*>= 0.001"):
        Stepper(vt, model, 0.0009)


@pytest.mark.parametrize("sp, revs", [(0.7, 7), (0.33, 11), (0.25, 1)])
def test_spacing_that_does_not_divide_360_reads_a_multi_revolution_table(vt, monkeypatch, sp, revs):
    """0.7° (nodes of 0.7/3°) repeats after 7 revolutions, 0.33° after 11: the Stepper tables that
    many (instead of evaluating the cam on every call) and gives the same rows as the per-call
    evaluation, over more than one table period."""
    import valvetrain_twin.dynamics.stepper as stepper_mod

    st = Stepper(vt, "1dof", sp)
    assert st.tables.periodic and st.tables.revs == revs
    assert st.tables.n * st.dtheta == pytest.approx(revs * 2 * math.pi, rel=1e-12)
    monkeypatch.setattr(stepper_mod, "MAX_TABLE_REVS", 0)       # force the per-call evaluation
    stepper_mod._TABLES.clear()
    ref = Stepper(vt, "1dof", sp)
    assert not ref.tables.periodic
    monkeypatch.undo()
    stepper_mod._TABLES.clear()
    end = 2 * math.pi * (revs + 1.5)
    rows = []
    for s in (st, ref):
        s.reset(0.0, W, 0.0)
        rows.append(np.concatenate([s.advance(th, W, time=th / W) for th in np.linspace(0.01, end, 40)]))
    assert rows[0].shape == rows[1].shape and len(rows[0]) > 360 / sp * revs
    # the same up to float rounding of the angle (k·Δθ against (k mod N)·Δθ): 1e-10 of each channel's range
    scale = np.maximum(np.abs(rows[1]).max(axis=0), 1e-30)
    assert np.all(np.abs(rows[0] - rows[1]).max(axis=0) <= 1e-10 * scale)


def test_torsion_step_kept_per_speed_gives_the_rebuilt_result(vt, monkeypatch):
    """The torsion step coefficients kept per quantised speed (a crank ripple revisits a few bins
    every revolution) give bit for bit what a rebuild at every speed change gives; the cache is bounded."""
    from valvetrain_twin.dynamics import stepper as mod

    def run():
        st = Stepper(vt, "ohc", 0.5)
        st.reset(0.0, W, 0.0)
        th, out = 0.0, []
        for i in range(400):                      # ±1.5 % ripple: several speed bins, revisited
            th += 3.0 * math.pi / 180.0
            out.append(st.advance(th, W * (1.0 + 0.015 * math.sin(0.9 * i))))
        return np.vstack(out), st

    kept, st = run()
    assert 5 < len(st._tor_cache) <= mod.TOR_CACHE
    monkeypatch.setattr(mod, "TOR_CACHE", 0)      # every entry evicted at once: a rebuild at every change
    rebuilt, st0 = run()
    assert len(st0._tor_cache) == 0
    assert np.array_equal(kept, rebuilt)
    assert np.ptp(kept[:, C["drive_torque"]]) > 1.0   # the torsion channel moves (the test can see it)


def _targets(rng, th, t, w, n):
    """n advance targets from (θ, t): steps of 0.5 µrad … 0.06 rad, some zero or backwards (no-ops), the
    speed rippled by 3 % (several propagator bins) with a little noise."""
    ths, oms, ts = [], [], []
    for _ in range(n):
        r = rng.random()
        d = (0.0 if r < 0.05 else -1e-3 if r < 0.1 else 5e-7 if r < 0.15 else rng.uniform(0.002, 0.06))
        om = w * (1.0 + 0.03 * math.sin(3.0 * th)) * (1.0 + 1e-3 * rng.standard_normal())
        th += d
        t += abs(d) / om + 1e-7
        ths.append(th)
        oms.append(om)
        ts.append(t)
    return ths, oms, ts, th, t


@pytest.mark.parametrize("model, special", [("1dof", True), ("1dof", False), ("2dof", True), ("ohc", True)])
@pytest.mark.parametrize("sp", [0.1, 0.7])
def test_advance_many_is_advance_one_by_one_bit_for_bit(vt, model, special, sp):
    """advance_many (one numba loop per speed bin, issue 17) against the same targets given to advance one
    at a time: every sample, the state, the mode, the switch count and the propagator cache identical."""
    rng = np.random.default_rng(11)
    a, b = Stepper(vt, model, sp), Stepper(vt, model, sp)
    for st in (a, b):
        st._special = special
        st.reset(cam_angle=0.3, cam_speed=W, time=0.0)
    th, t, rows = 0.3, 0.0, 0
    for _ in range(25):
        ths, oms, ts, th, t = _targets(rng, th, t, W, int(rng.integers(1, 45)))
        one = [a.advance(x, w, tt) for x, w, tt in zip(ths, oms, ts)]
        one = np.concatenate(one) if one else np.zeros((0, N_CHANNELS))
        many = b.advance_many(ths, oms, ts)
        assert many.shape == one.shape
        assert np.array_equal(many, one)
        rows += len(many)
        assert np.array_equal(a.state, b.state)
        assert (a.cam_angle, a._theta_prev, a._t_prev, a._mode, a._landed, a._t_last, a.switches) == \
               (b.cam_angle, b._theta_prev, b._t_prev, b._mode, b._landed, b._t_last, b.switches)
        assert list(a._cache) == list(b._cache) and a.builds == b.builds
    assert rows > 1000 and a.switches > 0 and a.builds > 3      # the case exercised contacts and speed bins


def test_advance_many_faults_are_advances(vt):
    """advance_many raises as advance does: a non-finite target, a stopped cam, unequal lengths; nothing
    before reset. A batch with a fault is stepped one target at a time, so the targets before it count."""
    st = Stepper(vt, "1dof", 0.5)
    with pytest.raises(SimulationError, match="before reset"):
        st.advance_many([0.1], [W], [0.001])
    st.reset(cam_angle=0.0, cam_speed=W, time=0.0)
    with pytest.raises(SimulationError, match="one of each"):
        st.advance_many([0.1, 0.2], [W], [0.001, 0.002])
    with pytest.raises(SimulationError, match="not finite"):
        st.advance_many([0.1, float("nan")], [W, W], [0.001, 0.002])
    assert st.cam_angle == pytest.approx(0.1, abs=st.dtheta)   # the target before the fault was stepped
    with pytest.raises(SimulationError, match="must be > 0"):
        st.advance_many([0.2], [0.0], [0.003])
    with pytest.raises(SimulationError, match="revolutions"):
        st.advance_many([0.3, 0.3 + 500 * 2 * math.pi], [W, W], [0.004, 10.0])
    assert st.advance_many([], [], []).shape == (0, N_CHANNELS)


def test_advance_many_with_a_cache_of_one_bin_keeps_the_batch_tables(vt):
    """A propagator cache of one entry (every new speed bin evicts the last, its pool slot freed): the slots of
    a batch's earlier pieces are not reused before the batch's kernel call, so advance_many still equals
    advance one by one; a table evicted while a caller holds it keeps its own copy of the numbers."""
    rng = np.random.default_rng(5)
    a, b = Stepper(vt, "ohc", 0.25, cache_bytes=1), Stepper(vt, "ohc", 0.25, cache_bytes=1)
    for st in (a, b):
        st.reset(cam_angle=0.0, cam_speed=W, time=0.0)
    held, _ = b._tables_for(W * 1.2)
    before = held.PE.copy()
    for k in (1, 2):                      # two new bins: held evicted, then its slot reused
        b.advance(0.01 * k, W * (1.0 + 0.01 * k), 0.01 * k / W)
    assert held.slot in [tab.slot for tab in b._cache.values()]
    b.reset(cam_angle=0.0, cam_speed=W, time=0.0)
    th, t = 0.0, 0.0
    for _ in range(10):
        ths, oms, ts, th, t = _targets(rng, th, t, W, 30)
        one = [a.advance(x, w, tt) for x, w, tt in zip(ths, oms, ts)]
        assert np.array_equal(b.advance_many(ths, oms, ts), np.concatenate(one))
    assert len(b._cache) == 1 and b.builds == a.builds + 3 > 20
    assert np.array_equal(held.PE, before)
