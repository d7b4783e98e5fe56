"""The whole camshaft (valvetrain_twin.camshaft): torsional chain, two-way coupling, layout, CLI.

References: closed forms of lumped torsional chains (Rao, Mechanical Vibrations, §6.3), scipy.linalg.eigh
of an independently assembled chain, solve_ivp of the chain under a torque ramp, a monolithic
tight-tolerance solve_ivp of lobes + chain (camshaft.reference), and the single-lobe Stepper
(dynamics.simulate) when the shaft is made rigid.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from valvetrain_twin.camshaft import (Camshaft, Lobe, build_camshaft, build_chain, firing_offsets_crank_deg,
                                      load_camshaft_config, simulate_camshaft)
from valvetrain_twin.camshaft.chain import TorsionChain
from valvetrain_twin.camshaft.reference import _FineCam, coupled_reference
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.dynamics import load_valvetrain, simulate
from valvetrain_twin.errors import ConfigError

W2100 = 2100 * math.pi / 60          # cam speed at 2100 engine rpm [rad/s]
G_STEEL, RHO, D = 80e9, 7850.0, 0.06
JP = math.pi * D ** 4 / 32


@pytest.fixture(scope="module")
def vts():
    cfg, _ = load_config(None)
    return load_valvetrain(cfg, "exhaust"), load_valvetrain(cfg, "intake")


# ------------------------------------------------------------------ chain
def test_two_inertia_chain_closed_form():
    """drive – k1 – J1 – k2 – J2: ω² = ½[(k1+k2)/J1 + k2/J2 ∓ sqrt(((k1+k2)/J1 + k2/J2)² − 4 k1 k2/(J1 J2))]."""
    J1, J2, k1, k2 = 2.0e-3, 1.3e-3, 9.0e5, 4.0e5
    ch = TorsionChain([J1, J2], [k1, k2], [0.0, 0.0], [(-1, 0), (0, 1)])
    a = (k1 + k2) / J1 + k2 / J2
    disc = math.sqrt(a * a - 4 * k1 * k2 / (J1 * J2))
    ref = np.sqrt([(a - disc) / 2, (a + disc) / 2]) / (2 * math.pi)
    assert np.allclose(ch.eigenfrequencies_hz(), ref, rtol=1e-12)
    # a wrong stiffness would show
    assert not np.allclose(TorsionChain([J1, J2], [k1, 1.01 * k2], [0, 0], [(-1, 0), (0, 1)]).eigenfrequencies_hz(),
                           ref, rtol=1e-4)


def test_uniform_chain_against_the_discrete_closed_form_and_the_continuous_shaft():
    """N equal sections of a bare shaft, drive at one end (fixed-free; end node half a section):
    ω_r = 2 sqrt(k/m) sin((2r−1)π/(4N)) exactly, → (2r−1)(π/2)·sqrt(G/ρ)/L as N grows."""
    L = 1.2
    for N in (4, 12, 48):
        dx = L / N
        pos = dx * np.arange(1, N + 1)
        ch = build_chain(pos, 0.0, np.zeros(N), G_STEEL, RHO, D)
        k, m = G_STEEL * JP / dx, RHO * JP * dx
        r = np.arange(1, N + 1)
        exact = 2 * math.sqrt(k / m) * np.sin((2 * r - 1) * math.pi / (4 * N)) / (2 * math.pi)
        assert np.allclose(ch.eigenfrequencies_hz(), exact, rtol=1e-10)
    cont = 0.5 * math.sqrt(G_STEEL / RHO) / L / 2          # first mode [Hz] of the continuous fixed-free shaft
    assert abs(ch.eigenfrequencies_hz()[0] / cont - 1) < 2e-4


def test_chain_of_the_shipped_layout_against_eigh_of_a_hand_assembly():
    doc, _ = load_camshaft_config(None)
    cam = build_camshaft(doc, 0.5)
    ch = cam.chain
    pos = np.array([lb.position for lb in cam.lobes])
    assert np.all(np.diff(pos) > 0)          # shipped lobes in axial order, drive at 0 ahead of them
    gaps = np.diff(np.concatenate([[0.0], pos]))
    k = G_STEEL * JP / gaps
    J = np.array([lb.inertia for lb in cam.lobes]) + 0.5 * RHO * JP * (gaps + np.concatenate([gaps[1:], [0.0]]))
    K = np.diag(k + np.concatenate([k[1:], [0.0]])) - np.diag(k[1:], 1) - np.diag(k[1:], -1)
    ref = np.sqrt(scipy.linalg.eigh(K, np.diag(J), eigvals_only=True)) / (2 * math.pi)
    assert np.allclose(ch.eigenfrequencies_hz(), ref, rtol=1e-10)
    # damping ratio of the first mode as configured (stiffness-proportional C = βK)
    w1 = 2 * math.pi * ref[0]
    beta = ch.c[0] / ch.k[0]
    assert beta * w1 / 2 == pytest.approx(0.02, rel=1e-9)
    # static twist under a torque at the far lobe: every section carries it, φ_j = T Σ_{i<=j} 1/k_i
    T = np.zeros(ch.n)
    T[-1] = 30.0
    assert np.allclose(ch.static_twist(T), 30.0 * np.cumsum(1 / k), rtol=1e-10)


def test_chain_step_is_exact_for_a_torque_ramp():
    ch = build_chain(np.array([0.1, 0.25, 0.4]), 0.0, np.full(3, 3e-4), G_STEEL, RHO, D, damping_ratio=0.05)
    h = 4e-5
    Phi, G0, G1 = ch.step_matrices(h)
    y0 = np.array([1e-4, -2e-4, 3e-4, 0.1, -0.3, 0.2])
    Ta, Tb = np.array([10.0, -5.0, 20.0]), np.array([30.0, 5.0, -10.0])
    y1 = Phi @ y0 + G0 @ Ta + G1 @ Tb
    ref = solve_ivp(lambda t, y: ch.A @ y + ch.B @ (Ta + (Tb - Ta) * t / h), (0, h), y0, method="DOP853",
                    rtol=1e-13, atol=1e-16).y[:, -1]
    assert np.allclose(y1, ref, rtol=1e-9, atol=1e-14)
    # drive torque = what the section at the drive transmits
    assert ch.drive_torque(y1) == pytest.approx(ch.k[0] * y1[0] + ch.c[0] * y1[3], rel=1e-12)


def test_fine_cam_of_the_reference_matches_the_event(vts):
    for vt in vts:
        fc = _FineCam(vt.event)
        th = np.random.default_rng(3).uniform(0, 2 * math.pi, 500)
        k = vt.event.cam(th)
        got = np.array([fc(t) for t in th])
        assert np.abs(got[:, 0] - k.lift).max() < 1e-10
        assert np.abs(got[:, 1] - k.velocity).max() < 1e-8


# ------------------------------------------------------------------ coupling
def _two_lobes(vts, G, model="1dof", **kw):
    ex, inn = vts
    lobes = [Lobe("ex", ex, model, 0.0, position=0.3, inertia=4e-4),
             Lobe("in", inn, model, math.radians(60), position=0.4, inertia=4e-4)]
    ch = build_chain(np.array([0.3, 0.4]), 0.0, np.full(2, 4e-4), G, RHO, D, damping_ratio=0.05)
    return lobes, ch


def test_rigid_shaft_reduces_to_the_single_lobe_model(vts):
    """A shaft 10⁶ x stiffer: each lobe equals dynamics.simulate of its valvetrain (rigid shaft, F·x')."""
    ex, inn = vts
    lobes = [Lobe("ex", ex, "1dof", 0.0, position=0.1, inertia=4e-4),
             Lobe("in", inn, "1dof", 0.0, position=0.15, inertia=4e-4)]
    ch = build_chain(np.array([0.1, 0.15]), 0.0, np.full(2, 4e-4), G_STEEL * 1e6, RHO, D, damping_ratio=0.05)
    r = simulate_camshaft(Camshaft(lobes, ch, 0.5), 2100)
    for j, vt in enumerate((ex, inn)):
        ref = simulate(vt, "1dof", 2100, spacing_deg=0.5).samples
        got = r.block.lobes[j]
        assert got.shape == ref.shape
        assert np.abs(got[:, C["valve_lift"]] - ref[:, C["valve_lift"]]).max() < 1e-9
        assert np.abs(got[:, C["contact_force"]] - ref[:, C["contact_force"]]).max() < 1e-3
        assert np.abs(got[:, C["drive_torque"]] - ref[:, C["drive_torque"]]).max() < 1e-4 * ref[:, C["drive_torque"]].max()
    # the stiff shaft still twists, by T/k: ~1e-11 rad
    assert 0 < np.abs(r.block.twist).max() < 1e-9


def test_ohc_lobes_replace_their_one_way_cascade_by_the_chain(vts):
    """ohc lobes on a rigid shaft: lift as the single-lobe ohc (its cascade never fed back); lobe torque
    = F_c·x' (not the cascade's shaft torque)."""
    ex, _ = vts
    lobes = [Lobe("ex", ex, "ohc", 0.0, position=0.1, inertia=4e-4)]
    ch = build_chain(np.array([0.1]), 0.0, np.full(1, 4e-4), G_STEEL * 1e6, RHO, D, damping_ratio=0.05)
    r = simulate_camshaft(Camshaft(lobes, ch, 0.5), 2100)
    ref = simulate(ex, "ohc", 2100, spacing_deg=0.5).samples
    got = r.block.lobes[0]
    assert np.abs(got[:, C["valve_lift"]] - ref[:, C["valve_lift"]]).max() < 1e-9
    th = got[:, C["cam_angle"]]
    lever = ex.event.cam(th).velocity
    assert np.allclose(got[:, C["drive_torque"]], got[:, C["contact_force"]] * lever, rtol=1e-6, atol=1e-6)


@pytest.fixture(scope="module")
def coupled_case(vts):
    """Two 1dof lobes on a shaft of a tenth of steel's G (twist up to 0.05°: the feedback moves the lift by
    26 µm), from rest, over the first 200 cam degrees; the monolithic reference on the 0.5° grid."""
    lobes, ch = _two_lobes(vts, 0.1 * G_STEEL)
    end = math.radians(200.0)
    runs = {}
    for sp, cs in ((0.5, 1), (0.25, 1), (0.125, 1), (0.25, 4)):
        cam = Camshaft(lobes, ch, sp, coupling_samples=cs)
        cam.reset(0.0, W2100)
        if sp == 0.5:
            z0, y0 = [st.state for st in cam.steppers], cam._y.copy()
        b = cam.advance(end, W2100)
        step = int(round(0.5 / sp))
        runs[(sp, cs)] = (b.lobes[:, step - 1::step, C["valve_lift"]], b.twist[:, step - 1::step])
    oneway = Camshaft(lobes, ch, 0.5, feedback=False)
    oneway.reset(0.0, W2100)
    b1 = oneway.advance(end, W2100)
    theta = np.radians(0.5) * np.arange(1, runs[(0.5, 1)][0].shape[1] + 1)
    lift, twist, _ = coupled_reference(cam, W2100, z0, y0, 0.0, theta)
    return runs, (lift, twist), b1.lobes[:, :, C["valve_lift"]]


def test_coupled_lobes_match_the_monolithic_reference(coupled_case):
    runs, (lift, twist), oneway = coupled_case
    effect = np.abs(oneway - lift).max()          # what the feedback changes in the lift
    assert effect > 2e-5
    l25, t25 = runs[(0.25, 1)]
    assert np.abs(l25 - lift).max() < 0.1e-6                  # measured 17 nm
    assert np.abs(l25 - lift).max() < 0.005 * effect
    assert np.abs(t25 - twist).max() < 2e-3 * np.abs(twist).max()   # measured 4.4e-4
    # coupling every 4 samples (1°) stays close (measured 55 nm)
    l4, _ = runs[(0.25, 4)]
    assert np.abs(l4 - lift).max() < 0.3e-6


def test_coupled_error_converges_with_the_step(coupled_case):
    runs, (lift, twist), _ = coupled_case
    e = [np.abs(runs[(sp, 1)][1] - twist).max() for sp in (0.5, 0.25, 0.125)]
    el = [np.abs(runs[(sp, 1)][0] - lift).max() for sp in (0.5, 0.25, 0.125)]
    assert e[0] > e[1] > e[2] and el[0] > el[1] > el[2]
    # measured: twist 1.07e-6, 4.0e-7, 1.37e-7 rad (order 1.4-1.5 here, 2 at finer steps); lift 67, 17, 4.8 nm
    assert e[0] / e[2] > 5.0
    assert el[0] / el[2] > 8.0


# ------------------------------------------------------------------ layout
def test_firing_order_offsets():
    off = firing_offsets_crank_deg([1, 5, 3, 6, 2, 4], 6, "engine.firing_order")
    assert off == {1: 0.0, 5: 120.0, 3: 240.0, 6: 360.0, 2: 480.0, 4: 600.0}
    for bad in ([1, 5, 3, 6, 2, 2], [1, 2, 3], [1, 5, 3, 6, 2, 4, 7], "153624", [1.5, 2, 3, 4, 5, 6]):
        with pytest.raises(ConfigError):
            firing_offsets_crank_deg(bad, 6, "engine.firing_order")


def test_shipped_layout_lobes_phases_and_overrides():
    doc, _ = load_camshaft_config(None)
    cam = build_camshaft(doc, 0.5)
    assert len(cam.lobes) == 12
    ph = {lb.name: math.degrees(lb.offset) for lb in cam.lobes}
    assert ph["c1_exhaust"] == 0.0 and ph["c5_intake"] == pytest.approx(60.0) and ph["c4_exhaust"] == pytest.approx(300.0)
    ex = [lb.vt for lb in cam.lobes if lb.valve == "exhaust"]
    assert all(v is ex[0] for v in ex)                    # the shared definition, one object
    doc2, _ = load_camshaft_config(None, ["+camshaft.lobes.c3_exhaust.overrides={valve: {mass_kg: 0.25}}",
                                          "+camshaft.lobes.c6_intake.model=2dof"])
    cam2 = build_camshaft(doc2, 0.5)
    by = {lb.name: lb for lb in cam2.lobes}
    assert by["c3_exhaust"].vt.valve_mass == pytest.approx(0.25)
    assert by["c1_exhaust"].vt.valve_mass == pytest.approx(0.20)
    assert by["c6_intake"].model == "2dof" and by["c1_intake"].model == "1dof"


# ------------------------------------------------------------------ CLI
def _cli(args, capsys):
    from valvetrain_twin.cli import main

    rc = main(args)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("setting, words", [
    ("camshaft.lobes.c1_exhaust.valvetrain=exhuast", "no such valvetrain"),
    ("engine.firing_order=[1,5,3,6,2,2]", "not a permutation"),
    ("camshaft.shaft.shear_modulus_gpa=-80", "out of range"),
    ("+camshaft.drive.stiffness_n_m_per_rad=-5", "out of range"),
    ("valvetrains.intake.seat.stiffness_n_per_mm=-2", "out of range"),
])
def test_bad_camshaft_input_is_one_line(setting, words, capsys):
    rc, out, err = _cli(["simulate", "--camshaft", "--rpm", "2100", "--set", setting], capsys)
    assert rc == 2
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_simulate_camshaft_json(capsys):
    rc, out, err = _cli(["simulate", "--camshaft", "--rpm", "2100", "--spacing-deg", "0.5", "--json"], capsys)
    assert rc == 0, err
    d = json.loads(out)
    assert d["run"]["lobes"] == 12 and d["run"]["settled"]
    lobes = {r["lobe"]: r for r in d["lobes"]}
    for r in lobes.values():
        for k in ("peak_lift_mm", "float", "min_contact_force_n", "peak_lobe_torque_n_m", "max_twist_deg",
                  "min_twist_deg", "phase_cam_deg", "cylinder", "valvetrain"):
            assert k in r
        assert not r["float"] and r["min_contact_force_n"] > 300.0
        assert 14.5 < r["peak_lift_mm"] < 16.5
    # the twist grows away from the drive (cylinder 1 next to the gear)
    assert lobes["c6_intake"]["max_twist_deg"] > 5 * lobes["c1_exhaust"]["max_twist_deg"] > 0
    assert d["shaft"]["eigenfrequencies_hz"][0] > 100.0 and not d["shaft"]["rigid"]
    assert d["shaft"]["peak_drive_torque_n_m"] > max(r["peak_lobe_torque_n_m"] for r in d["lobes"]) * 0.5


def test_fused_kernel_equals_the_python_loop():
    """Camshaft(fast=True) runs the coupled loop in one numba kernel; the Python loop (fast=False) is the
    readable form of the same steps. Mixed models (1dof, 2dof, ohc), 2-sample coupling."""
    doc, _ = load_camshaft_config(None, ["+camshaft.lobes.c2_exhaust.model=ohc", "+camshaft.lobes.c5_intake.model=2dof"])
    out = []
    for fast in (False, True):
        cam = build_camshaft(doc, 0.25, coupling_samples=2)
        cam.fast = fast
        cam.reset(0.0, W2100)
        b = cam.advance(math.radians(90.0), W2100)
        b2 = cam.advance(math.radians(181.0), W2100)       # an odd number of samples: a 1-sample interval
        out.append((b, b2, [st.switches for st in cam.steppers], cam._y.copy()))
    (a1, a2, sa, ya), (f1, f2, sf, yf) = out
    for a, f in ((a1, f1), (a2, f2)):
        assert a.lobes.shape == f.lobes.shape and a.lobes.shape[1] > 0
        assert np.allclose(a.lobes, f.lobes, rtol=1e-12, atol=1e-12)
        assert np.allclose(a.twist, f.twist, rtol=1e-12, atol=1e-18)
        assert np.allclose(a.drive_torque, f.drive_torque, rtol=1e-12, atol=1e-12)
        assert np.array_equal(a.theta, f.theta)
    assert sa == sf and np.allclose(ya, yf, rtol=1e-12, atol=1e-18)


def test_coupled_ohc_lobes_match_the_monolithic_reference(vts):
    """The same check with the ohc train (cam bending, rocker, valve, 8 spring masses) on both lobes, over
    the exhaust opening flank (0-130 cam deg from rest), 0.25° (measured over 200°: 27 nm, 0.1 %)."""
    lobes, ch = _two_lobes(vts, 0.1 * G_STEEL, model="ohc")
    end = math.radians(130.0)
    cam = Camshaft(lobes, ch, 0.25)
    cam.reset(0.0, W2100)
    z0, y0 = [st.state for st in cam.steppers], cam._y.copy()
    b = cam.advance(end, W2100)
    lift, twist, _ = coupled_reference(cam, W2100, z0, y0, 0.0, b.theta[1::2])
    ow = Camshaft(lobes, ch, 0.25, feedback=False)
    ow.reset(0.0, W2100)
    effect = np.abs(ow.advance(end, W2100).lobes[:, 1::2, C["valve_lift"]] - lift).max()
    err = np.abs(b.lobes[:, 1::2, C["valve_lift"]] - lift).max()
    assert effect > 5e-6
    assert err < 0.1e-6 and err < 0.02 * effect
    assert np.abs(b.twist[:, 1::2] - twist).max() < 3e-3 * np.abs(twist).max()


def test_energy_balance_of_the_shaft_over_a_settled_revolution():
    """Shipped 12-lobe layout, 2100 rpm, settled: the drive's power T_drive·ω equals the power the lobes
    take, Σ T_j·ψ̇_j = Σ T_j (ω − φ̇_j), plus the chain's damping φ̇ᵀCφ̇ (means over the revolution;
    measured residual 5e-6 of the power at 0.5°, 0.8 % of the damping term)."""
    doc, _ = load_camshaft_config(None)
    cam = build_camshaft(doc, 0.5)
    r = simulate_camshaft(cam, 2100, max_settle_cycles=60, settle_tol=1e-7)
    assert r.settled
    b = r.block
    T = b.lobes[:, :, C["drive_torque"]]
    p_in = b.drive_torque.mean() * W2100
    p_lobes = (T * (W2100 - b.twist_rate)).sum(axis=0).mean()
    p_diss = np.einsum("in,ij,jn->n", b.twist_rate, cam.chain.C, b.twist_rate).mean()
    assert p_in > 100.0 and p_diss > 0.0
    assert abs(p_in - p_lobes - p_diss) < 0.05 * p_diss
    # over a period the chain's inertia and damping terms average out: K·mean(φ) = mean(T) > 0 (each lobe
    # takes the power its valvetrain dissipates), so every lobe lags the drive on average
    mean_T = T.mean(axis=1)
    assert np.all(mean_T > 0)
    assert np.allclose(b.twist.mean(axis=1), cam.chain.static_twist(mean_T), rtol=1e-6)   # measured 1e-10
    assert np.all(b.twist.mean(axis=1) > 0)


@pytest.mark.parametrize("fast", [True, False])
def test_drive_acceleration_loads_the_chain_by_its_inertia(vts, fast):
    """advance(..., alpha): J·θ̈_d on the chain. From 0 to 30 cam deg both lobes of the 2-lobe case sit on
    their base circles (no lobe torque: x' = 0), so the twist is the chain's own answer to J·α from its
    rest state: solve_ivp of J φ̈ + C φ̇ + K φ = J·α."""
    lobes, ch = _two_lobes(vts, G_STEEL)
    alpha = 900.0            # rad/s²: the order of the crank ripple's cam acceleration at 2100 rpm
    cam = Camshaft(lobes, ch, 0.25)
    cam.fast = fast
    cam.reset(0.0, W2100)
    y0 = cam._y.copy()
    assert np.abs(y0).max() == 0.0 and np.all(cam._T == 0.0)
    b = cam.advance(math.radians(30.0), W2100, alpha=alpha)
    assert np.all(b.lobes[:, :, C["drive_torque"]] == 0.0)
    t = (b.theta - 0.0) / W2100
    ref = solve_ivp(lambda tt, y: ch.A @ y + ch.B @ (ch.J * alpha), (0, t[-1]), y0, t_eval=t, method="DOP853",
                    rtol=1e-12, atol=1e-16).y[:2]
    assert np.abs(ref).max() > 1e-5       # J·α twists the shaft measurably (1.8e-5 rad)
    assert np.abs(b.twist - ref).max() < 1e-9 * np.abs(ref).max()     # measured 3e-17 rad
    # and the drive delivers the torque that accelerates the shaft: mean over the run ≈ ΣJ·α (measured 0.5 %)
    assert b.drive_torque.mean() == pytest.approx(ch.J.sum() * alpha, rel=0.03)


def test_live_ripple_reuses_tables_lists_and_chain_steps(monkeypatch):
    """Live, the firing-order ripple moves the drive speed across a few dozen speed bins every revolution:
    once every bin was visited, a second pass over the same ripple builds no typed table lists and no
    chain step (expm) again, and gives the same samples as a fresh camshaft (the caches change no result)."""
    from valvetrain_twin import crank_profile as cp
    from valvetrain_twin.live_camshaft import CamshaftConfig, CamshaftStepper
    from valvetrain_twin.live_sim import LiveSim

    path = str(Path(__file__).resolve().parents[1] / "config" / "camshaft" / "dmu_qsk19.yaml")
    sig = cp.CrankSignal(cp.constant(2100.0), [3.0, 6.0], [0.15, 0.05], cp.Imperfections(), seed=0)
    period = 60.0 / 2100.0 * 2.0               # one cam revolution [s]: the ripple's whole pattern

    def run(live, i0, n):
        out = []
        for i in range(i0, i0 + n):
            s = sig.sample(i * 1e-3)
            r = live.feed(1.7e9 + s.time, s.angle, s.speed)
            assert not r.error, r.error
            out.extend(r.blocks)
        return np.concatenate(out)

    st = CamshaftStepper(CamshaftConfig(path, [], 1.0, 0).camshaft)
    live = LiveSim(st)
    n_rev = int(round(period * 1000))
    run(live, 0, 3 * n_rev)                     # restart + every bin of the ripple visited
    cam = st.cam
    lists_before = len(cam._fl_cache)
    calls = []
    real = scipy.linalg.expm
    monkeypatch.setattr(scipy.linalg, "expm", lambda M: calls.append(1) or real(M))
    second = run(live, 3 * n_rev, 2 * n_rev)
    assert lists_before > 3                     # the ripple visits several bins (else this tests nothing)
    assert len(cam._fl_cache) == lists_before   # no list built again
    assert calls == []                          # no chain step built again
    # the same samples as a camshaft that never had a cache: the cached lists and steps are the right ones
    monkeypatch.setattr(scipy.linalg, "expm", real)
    st2 = CamshaftStepper(CamshaftConfig(path, [], 1.0, 0).camshaft)
    live2 = LiveSim(st2)
    run(live2, 0, 3 * n_rev)
    st2.cam._fl_cache.clear()
    st2.cam.chain._steps.clear()
    np.testing.assert_array_equal(run(live2, 3 * n_rev, 2 * n_rev), second)


def test_pushrod_camshaft_every_lobe_a_crosshead_train():
    """config/camshaft/qsk19_pushrod.yaml: 12 pushrod lobes (tappet, pushrod, rocker, crosshead, two valves);
    on a rigid shaft every lobe is the single-valve pushrod simulate of its train, the intake's lift the
    intake event's (16.07 mm design), and the coupled shaft moves the lift by micrometres, not millimetres."""
    path = Path(__file__).resolve().parents[1] / "config" / "camshaft" / "qsk19_pushrod.yaml"
    doc, _ = load_camshaft_config(str(path))
    cam = build_camshaft(doc, 1.0, rigid=True)
    assert len(cam.lobes) == 12 and {lb.model for lb in cam.lobes} == {"pushrod"}
    assert all(lb.vt.crosshead is not None and lb.vt.crosshead.valves == 2 for lb in cam.lobes)
    r = simulate_camshaft(cam, 2100)
    data, _ = load_config(str(Path(__file__).resolve().parents[1] / "config" / "qsk19_pushrod.yaml"))
    for j in (0, 1):                                     # c1_exhaust, c1_intake
        lb = cam.lobes[j]
        vt = load_valvetrain(data, valve=lb.name.split("_")[1])
        ref = simulate(vt, "pushrod", 2100, spacing_deg=1.0).samples
        got = r.block.lobes[j]
        n = min(len(got), len(ref))
        # the same train, the same speed: the settled cycle's lift agrees (the phase shift is a whole revolution)
        assert abs(got[:n, C["valve_lift"]].max() - ref[:n, C["valve_lift"]].max()) < 1e-8
    peak_in = r.block.lobes[1][:, C["valve_lift"]].max()
    assert peak_in == pytest.approx(16.07e-3, abs=0.4e-3)
    coupled = simulate_camshaft(build_camshaft(doc, 1.0), 2100)
    d = np.abs(coupled.block.lobes[:, :, C["valve_lift"]] - r.block.lobes[:, :, C["valve_lift"]]).max()
    assert 1e-9 < d < 1e-4
