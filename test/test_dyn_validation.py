"""Validation of the dynamics against references it does not compute the same way (issue 3 §6)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyn_helpers import CycloidEvent, HarmonicEvent, ZeroEvent, reduced_config
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.dynamics import Stepper, build_model, derived_quantities, load_valvetrain, simulate
from valvetrain_twin.dynamics.integrator import phi_tables
from valvetrain_twin.dynamics.models import chain_surge_omega
from valvetrain_twin.dynamics.reference import reference_solution
from valvetrain_twin.units import engine_rpm_to_cam_rad_s


@pytest.fixture(scope="module")
def dmu():
    cfg, _ = load_config(None)
    return cfg


def test_propagators_match_expm_and_quadrature():
    """φ-function ladder (Taylor + doubling) against scipy.linalg.expm and quadrature of e^{A(h-s)}(s/h)^j B."""
    from scipy.integrate import quad_vec
    from scipy.linalg import expm

    rng = np.random.default_rng(1)
    n = 6
    K = rng.normal(size=(n, n))
    K = K @ K.T * 1e6 + np.eye(n) * 1e5
    A = np.block([[np.zeros((n, n)), np.eye(n)], [-K, -1e-4 * K]])
    B = rng.normal(size=(2 * n, 4))
    h = 2e-4
    P, H = phi_tables(A, B, h)
    for L in (0, 4, 10):
        hl = h / 2 ** L
        assert np.allclose(P[L], expm(A * hl), rtol=0, atol=1e-10 * np.abs(P[L]).max())
        for j in range(4):
            ref = quad_vec(lambda s: expm(A * (hl - s)) @ B * (s / hl) ** j, 0, hl, epsabs=1e-18, epsrel=1e-12)[0]
            assert np.allclose(H[L, j], ref, rtol=0, atol=1e-9 * np.abs(ref).max())


def test_harmonic_steady_state_closed_form():
    """1-DOF in permanent contact under a harmonic cam: steady-state response equals the complex
    frequency response m ẍ + c ẋ + (k_r + k_rv) x = k_r x_c + c ẋ_c − F0 (any vibration textbook,
    e.g. Thomson & Dahleh, Theory of Vibration with Applications, §3.1)."""
    a, x_off = 4e-3, 5e-3
    ev = HarmonicEvent(a, x_off)
    vt = load_valvetrain(reduced_config(), "t", event=ev)
    m, kr, krv, F0, c = 0.5, 1.0e7, 5.0e4, 2000.0, 200.0
    w = 800.0         # cam speed rad/s (Ω = 4480 rad/s; inertia m·ω²·a/2 = 640 N < preload)
    st = Stepper(vt, "1dof", 0.5, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    st.advance(2 * math.pi * 200, w)    # 0.84 s ≈ 130 decay times of the train mode
    b = st.advance(2 * math.pi * 201, w)
    th = b[:, C["cam_angle"]]
    X0 = (kr * (x_off + a / 2) - F0) / (kr + krv)
    X = (kr + 1j * w * c) * (-a / 2) / (kr + krv - m * w ** 2 + 1j * w * c)
    x = X0 + np.real(X * np.exp(1j * th))
    v = np.real(1j * w * X * np.exp(1j * th))
    assert np.abs(b[:, C["valve_lift"]] - x).max() < 1e-9
    assert np.abs(b[:, C["valve_velocity"]] - v).max() < 1e-6
    assert b[:, C["contact_lost"]].max() == 0 and b[:, C["seated"]].max() == 0
    # contact force = k_r (x_c − x) + c (ẋ_c − ẋ)
    k = ev.cam(th)
    f = kr * (k.lift - x) + c * (w * k.velocity - v)
    assert np.abs(b[:, C["contact_force"]] - f).max() < 1e-4 * f.max()


@pytest.mark.parametrize("model,rpm", [("1dof", 2100.0), ("2dof", 2100.0), ("ohc", 1800.0)])
def test_against_tight_solve_ivp(dmu, model, rpm):
    """Full DMU exhaust valvetrain over one cam revolution (lash impact, gas force, float, bounce)
    against solve_ivp (DOP853, rtol 1e-10, terminal events on every contact switch)."""
    vt = load_valvetrain(dmu, "exhaust")
    w = engine_rpm_to_cam_rad_s(rpm)
    st = Stepper(vt, model, 0.25, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    z0, m0 = st.state, st._mode
    b = st.advance(2 * math.pi, w)
    lift, vel, modes, _, nsw = reference_solution(vt, st.model, w, z0, m0, 0.0, b[:, C["cam_angle"]])
    peak = lift.max()
    assert peak > 10e-3
    assert np.abs(b[:, C["valve_lift"]] - lift).max() < 2e-5 * peak          # < 0.3 µm on 15 mm
    assert np.abs(b[:, C["valve_velocity"]] - vel).max() < 2e-3 * np.abs(vel).max()
    seated_ref = (modes >> 1) & 1
    assert np.count_nonzero(b[:, C["seated"]] != seated_ref) <= 2          # switch located within a sample
    assert nsw > 2 and abs(st.switches - nsw) <= max(2, nsw // 10)


def test_convergence_as_step_shrinks(dmu):
    """Self-convergence: the error against the finest step falls at least ~quadratically with the step."""
    vt = load_valvetrain(dmu, "exhaust")
    w = engine_rpm_to_cam_rad_s(2100.0)
    res = {}
    for sp in (0.5, 0.25, 0.125, 0.03125):
        st = Stepper(vt, "1dof", sp, max_step_deg=sp, speed_quantum=0)
        st.reset(0.0, w, 0.0)
        b = st.advance(math.radians(150), w)
        res[sp] = b[int(round(0.5 / sp)) - 1::int(round(0.5 / sp)), C["valve_lift"]]
    e = [np.abs(res[sp] - res[0.03125]).max() for sp in (0.5, 0.25, 0.125)]
    assert e[0] > e[1] > e[2]
    assert e[0] / e[2] > 6.0        # 4x smaller step, >= 6x smaller error (order >= 1.3; ~2 away from events)
    assert e[2] < 1e-8


def test_energy_balance_undamped_bounce():
    """Undamped valve dropped on an elastic seat (cam clear by the lash): mechanical energy
    ½mv² + F0·x + ½k_rv·x² + ½k_s·min(x,0)² is conserved through every bounce (Hamiltonian system)."""
    vt = load_valvetrain(reduced_config(train_damping_n_s_per_m=0.0), "t", event=ZeroEvent(lash=5e-3))
    m, krv, F0, ks = 0.5, 5.0e4, 2000.0, 2.0e8
    w = 100.0
    st = Stepper(vt, "1dof", 0.05, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    x0 = 2e-3
    st.set_state([x0, 0.0])
    b = st.advance(2 * math.pi * 3, w)
    x, v = b[:, C["valve_lift"]], b[:, C["valve_velocity"]]
    E = 0.5 * m * v ** 2 + F0 * x + 0.5 * krv * x ** 2 + 0.5 * ks * np.minimum(x, 0.0) ** 2
    E0 = F0 * x0 + 0.5 * krv * x0 ** 2
    seatings = np.count_nonzero(np.diff(b[:, C["seated"]]) > 0)
    assert seatings >= 20
    assert np.abs(E - E0).max() < 1e-6 * E0


@pytest.mark.parametrize("N", [2, 4, 8, 16, 32])
def test_spring_chain_surge_converges_to_helical_formula(dmu, N):
    """First fixed–fixed eigenfrequency of the ohc spring chain (from the assembled K, M) against the
    helical-spring surge f_s = ½·sqrt(k/m_s) (Wahl, Mechanical Springs, 1963, ch. 25)."""
    cfg = {**dmu, "valvetrains": {**dmu["valvetrains"]}}
    cfg["valvetrains"]["exhaust"] = {**dmu["valvetrains"]["exhaust"], "spring_elements": N}
    vt = load_valvetrain(cfg, "exhaust")
    lm = build_model(vt, "ohc")
    K, M = lm.K[3:, 3:], lm.M[3:, 3:]
    f1 = math.sqrt(np.linalg.eigvals(np.linalg.solve(M, K)).real.min()) / (2 * math.pi)
    fs = 0.5 * math.sqrt(vt.spring_rate / vt.spring_mass)
    err = abs(f1 - fs) / fs
    assert abs(f1 - chain_surge_omega(vt.spring_rate, vt.spring_mass, N) / (2 * math.pi)) < 1e-9 * fs
    assert err < 0.6 * (math.pi ** 2 / 24) / (N + 1) ** 2 * 2     # O(1/N²) bound of the lumped chain
    assert err < {2: 0.05, 4: 0.02, 8: 0.006, 16: 0.002, 32: 0.0005}[N]


def test_dynamic_separation_speed_matches_quasi_static_for_stiff_train():
    """A very stiff, well damped train: float starts within 2 % of the quasi-static separation speed
    (rigid-train criterion F0 + k_rv x + m ω² x'' = 0, the paper's §3 argument)."""
    ev = CycloidEvent(h=10e-3, beta=math.radians(60))
    cfg = reduced_config(mass_kg=0.3, train_stiffness_n_per_mm=1.0e7, preload_n=300.0,
                         train_damping_n_s_per_m=2.0e4, spring_damping_n_s_per_m=0.0,
                         seat_damping_n_s_per_m=2000.0)
    vt = load_valvetrain(cfg, "t", event=ev)
    d = derived_quantities(vt)
    n_qs = d["qs_separation_speed_rpm"]
    first_float = None
    for rpm in np.arange(0.95, 1.06, 0.01) * n_qs:
        w = engine_rpm_to_cam_rad_s(rpm)
        st = Stepper(vt, "1dof", 0.25, speed_quantum=0)
        st.reset(0.0, w, 0.0)
        st.advance(2 * math.pi, w)
        b = st.advance(4 * math.pi, w)
        if b[:, C["contact_lost"]].any():
            first_float = rpm
            break
    assert first_float is not None
    assert abs(first_float / n_qs - 1.0) < 0.02


def test_simulated_surge_ringdown_at_helical_frequency(dmu):
    """After the valve seats, the ohc spring chain rings at its surge frequency: the zero crossings of the
    seat-end spring force on the base circle give ½·sqrt(k/m_s) (Wahl) within 1.5 %."""
    vt = load_valvetrain(dmu, "exhaust")
    r = simulate(vt, "ohc", 1000.0, spacing_deg=0.1)
    s = r.samples
    closed = np.nonzero((s[:, C["kinematic_lift"]] == 0) & (s[:, C["seated"]] > 0.5))[0]
    runs = np.split(closed, np.nonzero(np.diff(closed) > 1)[0] + 1)
    run = max(runs, key=len)
    t = s[run, C["time"]]
    f = s[run, C["spring_force_seat"]]
    f = f - f.mean()
    zc = np.nonzero((f[:-1] < 0) & (f[1:] >= 0))[0]
    assert len(zc) >= 8
    tz = t[zc] - f[zc] * (t[zc + 1] - t[zc]) / (f[zc + 1] - f[zc])
    f_sim = 1.0 / np.median(np.diff(tz))
    f_wahl = 0.5 * math.sqrt(vt.spring_rate / vt.spring_mass)
    assert abs(f_sim / f_wahl - 1.0) < 0.015


# ------------------------------------------------------------------------------------------------
# Equations of motion written independently from free-body diagrams (not from models.LinearModel)
# ------------------------------------------------------------------------------------------------
def _kv_series(*kc):
    """Kelvin–Voigt elements in series: k = 1/Σ1/k_j, c = k²Σc_j/k_j² (energy per cycle, first order)."""
    k = 1.0 / sum(1.0 / kj for kj, _ in kc)
    return k, k * k * sum(c / kj ** 2 for kj, c in kc)


def _unilateral(d, dd, k, c):
    """Contact force k·δ + c·δ̇ while δ > 0 and the force is compressive, else 0 (never pulls)."""
    f = k * d + c * dd
    return f if (d > 0.0 and f > 0.0) else 0.0


def _fbd(vt, model, w):
    """Right-hand side, outputs and static start state of ``model`` from free-body diagrams.

    Coordinates positive in the valve-opening direction, valve-side units except the cam bending
    deflection y_b (cam side, positive away from the follower). Parameters straight from the
    Valvetrain fields: masses by kinetic energy (rocker ½I2φ̇², φ̇ = ẏ/l_v; follower ½m_f(ẏ/i)²; a third of
    the spring in the lumped models, Rayleigh), cam-side compliances reduced by i² (virtual work
    F_cam·δ(x/i)), the valve spring's Kelvin–Voigt damping c = 2ζ_s/ω_s·k with ω_s = π sqrt(k/m_s).
    """
    ev, gas = vt.event, vt.gas
    i, lv, lash = ev.rocker_ratio, vt.rocker.valve_arm, ev.lash
    F0, ks, ms = vt.preload, vt.spring_rate, vt.spring_mass
    cv = 2.0 * vt.spring_damping_ratio / (math.pi * math.sqrt(ks / ms)) * ks
    k_seat, c_seat = vt.seat_stiffness, vt.seat_damping
    k12 = 1.0 / (1.0 / vt.rocker.stiffness + 1.0 / vt.stem_stiffness)      # rocker tip + stem in series
    b3 = vt.train_damping
    kc_i, cc_i = vt.contact_stiffness / i ** 2, vt.contact_damping / i ** 2
    kb_i, cb_i = vt.camshaft.bending_stiffness / i ** 2, vt.camshaft.bending_damping / i ** 2
    m_rocker = vt.rocker.inertia / lv ** 2 + vt.follower_mass / i ** 2
    m_valve = vt.valve_mass + vt.retainer_mass

    def cam(t):
        th = w * t
        k = ev.cam(th)
        g = float(gas.force(th, ev.open_angle)) if gas is not None else 0.0
        return float(k.lift), w * float(k.velocity), g, float(k.velocity)

    if model == "1dof":
        m = m_valve + ms / 3 + m_rocker
        kr, cr = _kv_series((kc_i, cc_i), (kb_i, cb_i), (k12, b3))

        def forces(t, y):
            x, v = y
            xc, vc, g, xp = cam(t)
            fcam = _unilateral(i * xc - lash - x, i * vc - v, kr, cr)
            fseat = _unilateral(-x, -v, k_seat, c_seat)
            fspr = F0 + ks * x + cv * v
            return dict(a=(fcam - fspr - g + fseat) / m, fc=i * fcam, fs=fseat, sr=fspr, ss=fspr,
                        tq=i * fcam * xp, x=x, v=v)

        rhs = lambda t, y: [y[1], forces(t, y)["a"]]  # noqa: E731
        x0 = -F0 / (ks + k_seat)
        return rhs, forces, np.array([x0, 0.0])

    if model == "2dof":
        m1, m2 = m_rocker, m_valve + ms / 3
        kc, cc = _kv_series((kc_i, cc_i), (kb_i, cb_i))

        def forces(t, y):
            x1, x2, v1, v2 = y
            xc, vc, g, xp = cam(t)
            fcam = _unilateral(i * xc - lash - x1, i * vc - v1, kc, cc)      # cam -> follower side
            f12 = k12 * (x1 - x2) + b3 * (v1 - v2)                            # rocker tip + stem
            fseat = _unilateral(-x2, -v2, k_seat, c_seat)
            fspr = F0 + ks * x2 + cv * v2
            a1 = (fcam - f12) / m1
            a2 = (f12 - fspr - g + fseat) / m2
            return dict(a1=a1, a2=a2, fc=i * fcam, fs=fseat, sr=fspr, ss=fspr, tq=i * fcam * xp, x=x2, v=v2)

        def rhs(t, y):
            f = forces(t, y)
            return [y[2], y[3], f["a1"], f["a2"]]

        x0 = -F0 / (ks + k_seat)
        return rhs, forces, np.array([x0, x0, 0.0, 0.0])

    # ohc: y = [y_b, y_r, x_v, s_1..s_N, φ_t | velocities]; φ_t the camshaft torsion (one-way cascade)
    N = vt.spring_elements
    mn = ms / (N + 1)
    kseg, cseg = (N + 1) * ks, (N + 1) * cv
    mb, kb, cb = vt.camshaft.bending_mass, vt.camshaft.bending_stiffness, vt.camshaft.bending_damping
    kc, cc = vt.contact_stiffness, vt.contact_damping                   # physical, cam side
    mv = m_valve + 0.5 * mn
    I1, ct, kt = vt.camshaft.inertia, vt.camshaft.torsional_damping, vt.camshaft.torsional_stiffness
    nq = 3 + N + 1

    def forces(t, y):
        q, u = y[:nq], y[nq:]
        yb, yr, xv, s, ph = q[0], q[1], q[2], q[3:3 + N], q[-1]
        vb, vr, vv, sv, phd = u[0], u[1], u[2], u[3:3 + N], u[-1]
        xc, vc, g, xp = cam(t)
        # cam surface at x_c − y_b, follower (cam side) at y_r/i, lash lash/i on the cam side
        fcam = _unilateral(xc - yb - yr / i - lash / i, vc - vb - vr / i, kc, cc)
        frv = k12 * (yr - xv) + b3 * (vr - vv)
        fseat = _unilateral(-xv, -vv, k_seat, c_seat)
        pos = np.concatenate([[xv], s, [0.0]])
        vel = np.concatenate([[vv], sv, [0.0]])
        fseg = kseg * (pos[:-1] - pos[1:]) + cseg * (vel[:-1] - vel[1:])     # compression of N+1 segments
        acc = np.empty(nq)
        acc[0] = (fcam - kb * yb - cb * vb) / mb
        acc[1] = (fcam / i - frv) / m_rocker
        acc[2] = (frv - F0 - fseg[0] - g + fseat) / mv
        acc[3:3 + N] = (fseg[:-1] - fseg[1:]) / mn
        tload = fcam * xp
        acc[-1] = (-tload - ct * phd - kt * ph) / I1
        return dict(acc=acc, fc=fcam, fs=fseat, sr=F0 + fseg[0], ss=F0 + fseg[-1], tq=-(kt * ph + ct * phd),
                    x=xv, v=vv)

    def rhs(t, y):
        return np.concatenate([y[nq:], forces(t, y)["acc"]])

    x0 = -F0 / (ks + k_seat)                       # on the seat, chain compressed linearly, cam clear
    q0 = np.zeros(nq)
    q0[1] = q0[2] = x0
    q0[3:3 + N] = x0 * (N + 1 - np.arange(1, N + 1)) / (N + 1)
    return rhs, forces, np.concatenate([q0, np.zeros(nq)])


@pytest.mark.parametrize("model,rpm", [("1dof", 2100.0), ("2dof", 2100.0), ("ohc", 1800.0)])
def test_stepper_against_free_body_equations(dmu, model, rpm):
    """The assembled models (M, K, C, contact functionals, inputs, outputs) against equations of motion
    written here from free-body diagrams (Newton's second law per mass, unilateral contacts as
    piecewise forces), integrated by solve_ivp (DOP853, rtol 1e-10) with no use of LinearModel: DMU
    exhaust, one cam revolution from rest on the base circle (lash impact, gas force, bounces).
    Textbook: Rao, Mechanical Vibrations, ch. 5–6 (equations of motion of multi-degree systems)."""
    from scipy.integrate import solve_ivp

    vt = load_valvetrain(dmu, "exhaust")
    w = engine_rpm_to_cam_rad_s(rpm)
    rhs, forces, y0 = _fbd(vt, model, w)
    st = Stepper(vt, model, 0.25, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    n = st.model.n
    # the static start state by hand equals the model's (seat carries preload, cam clear by the lash)
    zq = st.state
    yq = y0 if model != "ohc" else np.concatenate([y0[:n], y0[n + 1:2 * n + 1]])     # (ohc: without φ_t)
    np.testing.assert_allclose(zq, yq, rtol=0, atol=1e-12)
    b = st.advance(2 * math.pi, w)
    t = b[:, C["cam_angle"]] / w
    sol = solve_ivp(rhs, (0.0, t[-1]), y0, method="DOP853", rtol=1e-10, atol=1e-13, t_eval=t, max_step=2e-5)
    assert sol.success
    ref = [forces(tt, yy) for tt, yy in zip(sol.t, sol.y.T)]
    get = lambda key: np.array([r[key] for r in ref])  # noqa: E731
    lift = get("x")
    assert lift.max() > 10e-3 and (get("fs") == 0).any() and (get("fc") == 0).any()
    # measured 6 nm; a 2 % error in the follower mass or dropping the bending damping gives 0.7-2.9 µm
    assert np.abs(b[:, C["valve_lift"]] - lift).max() < 5e-6 * lift.max()          # < 75 nm on 15 mm
    assert np.abs(b[:, C["valve_velocity"]] - get("v")).max() < 2e-3 * np.abs(get("v")).max()
    for ch, key in (("contact_force", "fc"), ("seat_force", "fs"), ("spring_force_retainer", "sr"),
                    ("spring_force_seat", "ss"), ("drive_torque", "tq")):
        ref_k = get(key)
        err = np.abs(b[:, C[ch]] - ref_k)
        scale = np.abs(ref_k).max()
        tol = (2e-2 if (ch == "drive_torque" and model == "ohc") else 2e-3) * scale   # ohc torsion: output-rate hold
        assert np.count_nonzero(err > tol) <= 3, (ch, err.max() / scale)           # at most a switch sample or so


@pytest.mark.parametrize("valve", ["exhaust", "intake"])
def test_2dof_eigenfrequencies_closed_form(dmu, valve):
    """Undamped natural frequencies of the 2dof in each contact mode against the frequency equation
    det(K − ω²M) = 0 written out by hand (Rao, Mechanical Vibrations, ch. 5, two-degree-of-freedom
    systems): m1·m2·λ² − (m1·(k12 + k_s + s·k_seat) + m2·(c·k_c + k12))·λ
    + (c·k_c + k12)(k12 + k_s + s·k_seat) − k12² = 0, λ = ω², c/s = cam/seat contact closed."""
    vt = load_valvetrain(dmu, valve)
    i, lv = vt.rocker_ratio, vt.rocker.valve_arm
    m1 = vt.rocker.inertia / lv ** 2 + vt.follower_mass / i ** 2
    m2 = vt.valve_mass + vt.retainer_mass + vt.spring_mass / 3
    kc = 1 / (i ** 2 / vt.contact_stiffness + i ** 2 / vt.camshaft.bending_stiffness)
    k12 = 1 / (1 / vt.rocker.stiffness + 1 / vt.stem_stiffness)
    lm = build_model(vt, "2dof")
    for mode in range(4):
        cam, seat = mode & 1, mode >> 1 & 1
        k11, k22 = cam * kc + k12, k12 + vt.spring_rate + seat * vt.seat_stiffness
        a, bq, cq = m1 * m2, -(m1 * k22 + m2 * k11), k11 * k22 - k12 ** 2
        lam = np.sort([(-bq - math.sqrt(bq * bq - 4 * a * cq)) / (2 * a), (-bq + math.sqrt(bq * bq - 4 * a * cq)) / (2 * a)])
        A, _ = lm.mode_system(mode)
        lam_model = np.sort(np.linalg.eigvals(-A[2:, :2]).real)     # M⁻¹K of the assembled mode
        np.testing.assert_allclose(lam_model, lam, rtol=1e-10)
    # (last mode: both contacts closed) the coupled frequencies bracket the uncoupled ones (Rayleigh quotient)
    assert lam[0] < min(k11 / m1, k22 / m2) and lam[1] > max(k11 / m1, k22 / m2)


def test_series_damping_of_the_lumped_train(dmu):
    """contact (k_c, c_c), shaft bending (k_b, c_b) and rocker tip + stem (k12, b3) in series, as the ohc
    chain places them: the 1dof's train element c_r must reproduce the damping of the chain.
    References: (a) the exact complex stiffness of Kelvin–Voigt elements in series,
    1/k*(ω) = Σ 1/(k_j + iωc_j), at the 1dof's frequency (Im k*/ω = c_r to first order in damping);
    (b) the 2dof with a massless follower side (two KV elements in series, the node massless): its
    damping ratio equals the 1dof's. The former 1dof took b3 alone as c_r (ζ 0.07 against 0.022)."""
    from valvetrain_twin.dynamics.models import reduced_1dof_numbers

    import dataclasses

    vt = load_valvetrain(dmu, "exhaust")
    # the rule is first order in the damping: check it at light damping (the shipped b3 = 1500 N·s/m has a
    # loss factor ωc/k ≈ 0.26 on the rocker/stem element; there k_r and c_r differ from k* by ≈ 1 %)
    vt = vt.replace(train_damping=vt.train_damping / 10, contact_damping=vt.contact_damping / 10,
                    camshaft=dataclasses.replace(vt.camshaft, bending_damping=vt.camshaft.bending_damping / 10))
    i = vt.rocker_ratio
    r = reduced_1dof_numbers(vt)
    k12 = 1 / (1 / vt.rocker.stiffness + 1 / vt.stem_stiffness)
    els = [(vt.contact_stiffness / i ** 2, vt.contact_damping / i ** 2),
           (vt.camshaft.bending_stiffness / i ** 2, vt.camshaft.bending_damping / i ** 2), (k12, vt.train_damping)]
    w = math.sqrt(r["k_r"] / r["m_rv"])
    kstar = 1 / sum(1 / (k + 1j * w * c) for k, c in els)
    assert r["k_r"] == pytest.approx(kstar.real, rel=1e-3)
    assert r["c_r"] == pytest.approx(kstar.imag / w, rel=1e-3)
    assert r["c_r"] < 0.5 * vt.train_damping                 # series: much less than b3 (not b3 + c_c/i²)

    vt0 = vt.replace(follower_mass=0.0, rocker=dataclasses.replace(vt.rocker, inertia=vt.rocker.inertia * 1e-7))

    def zeta(model):
        A, _ = build_model(vt0, model).mode_system(1)
        e = np.linalg.eigvals(A)
        e = e[e.imag > 0]
        e = e[np.argmin(np.abs(e))]
        return -e.real / abs(e)
    assert zeta("1dof") == pytest.approx(zeta("2dof"), rel=3e-3)
    assert zeta("1dof") < 0.5 * vt.train_damping / (2 * math.sqrt(r["k_r"] * (vt.valve_mass + vt.retainer_mass
                                                                              + vt.spring_mass / 3)))
