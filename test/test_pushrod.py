"""The cam-in-block (pushrod) model: tappet, pushrod, rocker, crosshead and two valves (issue 16 §1).

References it does not compute the same way: the stiffness matrix as the Hessian of the potential
energy written here element by element (scipy.linalg.eigh on it), the fixed-fixed spring chain's
closed form, the paper's 1-DOF model (eqs 1–7) as the limit of a stiff chain, a tight solve_ivp of the
same equations through a float, and self-convergence with the step."""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from dyn_helpers import ZeroEvent
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.crank_input import CrankInputGuard
from valvetrain_twin.dynamics import Stepper, build_model, derived_quantities, load_valvetrain, simulate
from valvetrain_twin.dynamics.integrator import float_flags
from valvetrain_twin.dynamics.models import chain_surge_omega, reduced_1dof_numbers
from valvetrain_twin.dynamics.reference import reference_solution
from valvetrain_twin.errors import ConfigError, SimulationError
from valvetrain_twin.live_sim import LiveSim
from valvetrain_twin.units import RPM, engine_rpm_to_cam_rad_s

REPO = Path(__file__).resolve().parent.parent
CFG = "config/qsk19_pushrod.yaml"


@pytest.fixture(scope="module")
def cfg():
    data, _ = load_config(REPO / CFG)
    return data


@pytest.fixture(scope="module")
def vt(cfg):
    return load_valvetrain(cfg, "exhaust")


def _potential_hessian(vt):
    """K from V(q) = Σ ½ k_e·ε_e(q)², the strains written out here (a central difference of V is exact
    for a quadratic), coordinates [y_b, x_t, y_r, x_x, x_v, s_1..s_N] as docs/pushrod.md."""
    i, nv, N = vt.rocker_ratio, vt.n_valves, vt.spring_elements
    k_b = vt.camshaft.bending_stiffness
    k_p = vt.pushrod.youngs_modulus * math.pi / 4 * (vt.pushrod.outer_diameter ** 2 - vt.pushrod.inner_diameter ** 2) \
        / vt.pushrod.length
    k_rt = vt.rocker.stiffness
    k_x = 1.0 / (1.0 / vt.crosshead.stiffness + 1.0 / (nv * vt.stem_stiffness))
    k_seg = nv * (N + 1) * vt.spring_rate
    n = 5 + N

    def V(q):
        yb, xt, yr, xx, xv = q[:5]
        s = np.concatenate([[xv], q[5:], [0.0]])
        e = 0.5 * k_b * yb ** 2 + 0.5 * k_p * (xt - yr / i) ** 2 + 0.5 * k_rt * (yr - xx) ** 2 \
            + 0.5 * k_x * (xx - xv) ** 2
        return e + 0.5 * k_seg * float(np.sum(np.diff(s) ** 2))

    h = 1e-4
    K = np.zeros((n, n))
    E = np.eye(n) * h
    for a in range(n):
        for b in range(n):
            K[a, b] = (V(E[a] + E[b]) - V(E[a] - E[b]) - V(-E[a] + E[b]) + V(-E[a] - E[b])) / (4 * h * h)
    m_node = vt.spring_mass / (N + 1)
    M = np.diag([vt.camshaft.bending_mass, vt.tappet.mass + vt.pushrod.mass / 2,
                 vt.rocker.inertia / vt.rocker.valve_arm ** 2 + vt.pushrod.mass / 2 / i ** 2, vt.crosshead.mass,
                 nv * (vt.valve_mass + vt.retainer_mass + m_node / 2)] + [nv * m_node] * N)
    return K, M


def test_config_loads_with_every_assumed_value_marked(vt):
    text = (REPO / CFG).read_text()
    body = text[text.index("valvetrains:"):]
    for line in body.splitlines():
        code = line.split("#")[0]
        if ":" in code and code.split(":", 1)[1].strip() and not code.strip().startswith(("description", "source")):
            value = code.split(":", 1)[1].strip()
            if value[0].isdigit() or value[0] in "-.":
                assert "# assumed" in line or "spring_elements" in line or "valves:" in line, line
    assert vt.n_valves == 2 and vt.tappet.kind == "roller"
    assert vt.pushrod.stiffness == pytest.approx(206e9 * math.pi / 4 * (12.7e-3 ** 2 - 8.7e-3 ** 2) / 0.38)
    assert vt.pushrod.mass == pytest.approx(7850 * math.pi / 4 * (12.7e-3 ** 2 - 8.7e-3 ** 2) * 0.38)
    assert vt.follower_mass == pytest.approx(vt.tappet.mass + vt.pushrod.mass)


def test_eigenfrequencies_against_eigh_of_the_energy_hessian(vt):
    """Every contact mode's undamped eigenfrequencies (M⁻¹K of the assembled mode) against
    scipy.linalg.eigh(K, M) of the potential written above plus the closed contacts' k·a·aᵀ."""
    lm = build_model(vt, "pushrod")
    K0, M = _potential_hessian(vt)
    np.testing.assert_allclose(lm.M, M, rtol=1e-12)
    np.testing.assert_allclose(lm.K, K0, rtol=1e-6, atol=1e-6 * np.abs(K0).max())
    n = lm.n
    kc, ks = vt.contact_stiffness, vt.n_valves * vt.seat_stiffness
    for mode in range(4):                                  # cam / seat closed, the coil-bind stop open
        K = K0.copy()
        if mode & 1:       # δ = x_c − y_b − x_t − lash/i
            K[np.ix_([0, 1], [0, 1])] += kc
        if mode & 2:       # δ = −x_v
            K[4, 4] += ks
        lam_ref = scipy.linalg.eigh(K, M, eigvals_only=True)
        A, _ = lm.mode_system(mode)
        lam = np.sort(np.linalg.eigvals(-A[n:, :n]).real)
        np.testing.assert_allclose(lam, lam_ref, rtol=1e-6)
    # spring chain of the two valve springs, fixed at the valve and the seat: the chain's closed form
    Kc, Mc = lm.K[5:, 5:], lm.M[5:, 5:]
    w1 = math.sqrt(scipy.linalg.eigh(Kc, Mc, eigvals_only=True)[0])
    assert w1 == pytest.approx(chain_surge_omega(vt.spring_rate, vt.spring_mass, vt.spring_elements), rel=1e-9)
    assert w1 / (2 * math.pi) == pytest.approx(derived_quantities(vt)["surge_hz"], rel=0.01)   # Wahl ½√(k/m)


def test_reduces_to_the_1dof_model_when_the_chain_is_stiff(vt):
    """Paper eqs 1–7: with the pushrod, rocker, crosshead, stems and shaft made 10⁵ times stiffer and a
    light spring, the lowest train mode of the pushrod model (cam closed, valves off their seats) is the
    1-DOF Ω = sqrt((k_r + k_rv)/m_rv) with m_rv by kinetic energy (two valves, bridge, rocker I2/l_v²,
    tappet + pushrod /i²) and k_r ≈ k_c/i² (what is left in series)."""
    s = 1e5
    light = tuple(replace(sp, mass=2e-4) for sp in vt.springs)
    stiff = vt.replace(pushrod=replace(vt.pushrod, youngs_modulus=vt.pushrod.youngs_modulus * s),
                       rocker=replace(vt.rocker, stiffness=vt.rocker.stiffness * s),
                       crosshead=replace(vt.crosshead, stiffness=vt.crosshead.stiffness * s),
                       stem_stiffness=vt.stem_stiffness * s, springs=light,
                       camshaft=replace(vt.camshaft, bending_stiffness=vt.camshaft.bending_stiffness * s))
    r = reduced_1dof_numbers(stiff)
    i, nv = vt.rocker_ratio, 2
    m_rv = nv * (vt.valve_mass + vt.retainer_mass + 2e-4 / 3) + vt.crosshead.mass \
        + vt.rocker.inertia / vt.rocker.valve_arm ** 2 + (vt.tappet.mass + vt.pushrod.mass) / i ** 2
    assert r["m_rv"] == pytest.approx(m_rv, rel=1e-12)
    assert r["k_r"] == pytest.approx(vt.contact_stiffness / i ** 2, rel=5e-4)
    assert r["k_rv"] == nv * vt.spring_rate and r["preload"] == nv * vt.preload
    Om = math.sqrt((r["k_r"] + r["k_rv"]) / r["m_rv"])
    assert derived_quantities(stiff)["omega_n_rad_s"] == pytest.approx(Om, rel=1e-12)
    lm = build_model(stiff, "pushrod")
    K = lm.K.copy()
    K += lm.ck[0] * np.outer(lm.ca[0], lm.ca[0])              # cam contact closed, seats open
    w = np.sqrt(scipy.linalg.eigh(K, lm.M, eigvals_only=True))
    assert w[0] == pytest.approx(Om, rel=1e-3)


def test_separation_and_float_against_tight_solve_ivp(vt):
    """Through a float at 3000 rpm (above the 2702 rpm quasi-static separation): from the Stepper's
    state 55 cam deg into the event (past the lash take-up, before the nose; the whole lift event
    against independent equations is test_stepper_against_free_body_equations) over the nose, where
    the train leaves the cam and lands back, 45 cam deg: valve lift and the contact modes against
    solve_ivp (DOP853, rtol 1e-10, terminal events at every contact switch) of the same model
    equations."""
    rpm = 3000.0
    w = engine_rpm_to_cam_rad_s(rpm)
    th0 = vt.event.open_angle - math.radians(2.0)
    st = Stepper(vt, "pushrod", 0.25, speed_quantum=0)
    st.reset(th0, w, 0.0)
    tha = th0 + math.radians(55.0)
    st.advance(tha, w)
    z0, m0 = st.state.copy(), st._mode
    sw0 = st.switches
    b = st.advance(tha + math.radians(45.0), w)
    lift, vel, modes, _, nsw = reference_solution(vt, st.model, w, z0, m0, tha, b[:, C["cam_angle"]])
    kin = b[:, C["kinematic_lift"]]
    xp = vt.event.cam(b[:, C["cam_angle"]]).velocity
    # the Stepper's float rule (contact open on the lobe, valve off its seat, not yet landed) on the reference
    float_ref, _ = float_flags(kin, xp, (modes >> 1 & 1).astype(float), (modes & 1 == 0).astype(float), False)
    float_ref = float_ref > 0.5
    assert b[:, C["contact_lost"]].sum() > 5 and float_ref.sum() > 5          # the train leaves the cam
    assert np.count_nonzero((b[:, C["contact_lost"]] > 0.5) != float_ref) <= 4
    assert np.abs(b[:, C["valve_lift"]] - lift).max() < 2e-5 * lift.max()
    assert np.abs(b[:, C["valve_velocity"]] - vel).max() < 3e-3 * np.abs(vel).max()
    assert nsw > 2 and abs(st.switches - sw0 - nsw) <= max(2, nsw // 10)


def test_nose_separation_speed_of_a_stiff_chain_is_the_quasi_static_one(vt):
    """A stiff chain (pushrod, rocker, crosshead, stems, shaft 1000x) leaves the cam at the nose between
    0.97 and 1.02 x the quasi-static separation speed (rigid train: F0 + k_rv x + m_rv ω² x'' = 0, the
    paper's §3), on the settled cycle. (The stiff chain also chatters on the cam right after the lash
    take-up impact, far below that speed: only the nose, kinematic lift > half the peak, is compared.)"""
    s = 1000.0
    stiff = vt.replace(pushrod=replace(vt.pushrod, youngs_modulus=vt.pushrod.youngs_modulus * s),
                       rocker=replace(vt.rocker, stiffness=vt.rocker.stiffness * s),
                       crosshead=replace(vt.crosshead, stiffness=vt.crosshead.stiffness * s),
                       stem_stiffness=vt.stem_stiffness * s, gas=None,
                       camshaft=replace(vt.camshaft, bending_stiffness=vt.camshaft.bending_stiffness * s))
    n_qs = derived_quantities(stiff)["qs_separation_speed_rpm"]
    assert n_qs == pytest.approx(derived_quantities(vt)["qs_separation_speed_rpm"])   # stiffness-free criterion

    def nose_float(rpm):
        r = simulate(stiff, "pushrod", rpm, spacing_deg=0.5)
        kin = r.column("kinematic_lift")
        return bool((r.column("contact_lost")[kin > 0.5 * kin.max()] > 0.5).any())

    assert not nose_float(0.97 * n_qs)
    assert nose_float(1.02 * n_qs)


def test_convergence_as_step_shrinks(vt):
    """Self-convergence over the lift event at 2100 rpm: error against the finest step falls >= 6x
    for a 4x smaller step."""
    w = engine_rpm_to_cam_rad_s(2100.0)
    th0 = vt.event.open_angle - math.radians(2.0)
    res = {}
    for sp in (0.5, 0.25, 0.125, 0.03125):
        st = Stepper(vt, "pushrod", sp, max_step_deg=sp, speed_quantum=0)
        st.reset(th0, w, 0.0)
        bb = st.advance(th0 + math.radians(150), w)
        res[sp] = bb[int(round(0.5 / sp)) - 1::int(round(0.5 / sp)), C["valve_lift"]]
    e = [np.abs(res[sp] - res[0.03125]).max() for sp in (0.5, 0.25, 0.125)]
    assert e[0] > e[1] > e[2]
    assert e[0] / e[2] > 6.0 and e[2] < 1e-7


def test_crosshead_trains_refuse_the_one_valve_models_and_bad_sections(cfg, vt):
    for model in ("2dof", "ohc"):
        with pytest.raises(SimulationError, match="crosshead"):
            build_model(vt, model)
    assert build_model(vt, "1dof").F[0, 2] == -2.0              # gas on both valve heads
    c = copy.deepcopy(cfg)
    del c["valvetrains"]["exhaust"]["tappet"]["roller_radius_mm"]
    with pytest.raises(ConfigError, match="tappet.roller_radius_mm"):
        load_valvetrain(c, "exhaust")
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["follower"] = {"mass_kg": 0.5}
    with pytest.raises(ConfigError, match="once"):
        load_valvetrain(c, "exhaust")
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["pushrod"]["inner_diameter_mm"] = 12.7
    with pytest.raises(ConfigError, match="inner_diameter_mm"):
        load_valvetrain(c, "exhaust")
    dmu, _ = load_config(None)
    with pytest.raises(SimulationError, match="tappet"):
        build_model(load_valvetrain(dmu, "exhaust"), "pushrod")


def test_pushrod_runs_settled_with_its_derived_buckling_check(vt):
    r = simulate(vt, "pushrod", 2100.0, spacing_deg=0.5)
    s = r.summary()
    assert s["settled"] and not s["float"] and s["peak_lift_mm"] == pytest.approx(15.0, abs=0.3)
    d = r.derived
    i = vt.rocker_ratio
    static = i * 2 * (vt.preload + vt.spring_rate * vt.event.peak_valve_lift)
    assert d["pushrod_static_load_n"] == pytest.approx(static)
    I = math.pi / 64 * (12.7e-3 ** 4 - 8.7e-3 ** 4)
    assert d["pushrod_euler_load_n"] == pytest.approx(math.pi ** 2 * 206e9 * I / 0.38 ** 2)
    assert d["pushrod_buckling_margin_static"] == pytest.approx(d["pushrod_euler_load_n"] / static)
    # on the base circle the seats carry both preloads; the spring channels are the crosshead's two valves
    closed = r.column("kinematic_lift") == 0
    assert np.median(r.column("seat_force")[closed]) == pytest.approx(2 * vt.preload, rel=0.02)
    assert np.median(r.column("spring_force_retainer")[closed]) == pytest.approx(2 * vt.preload, rel=0.02)


def test_stepper_against_free_body_equations(vt):
    """The assembled pushrod model (M, C, K, the inputs: preload, gas on both valve heads; contacts and
    outputs) against Newton's second law per mass written here from free-body diagrams, without
    LinearModel, integrated by solve_ivp (DOP853, rtol 1e-8; 1e-10 gives the same 4.6 nm): one lobe at 2100 rpm from rest on
    the base circle (lash take-up impact, gas force, seating). Rao, Mechanical Vibrations, ch. 5-6."""
    ev, gas = vt.event, vt.gas
    i, lash, nv, N = ev.rocker_ratio, ev.lash, vt.n_valves, vt.spring_elements
    pr, x = vt.pushrod, vt.crosshead
    F0, ks, ms = vt.preload, vt.spring_rate, vt.spring_mass
    kp = pr.youngs_modulus * pr.area / pr.length
    kx = 1.0 / (1.0 / x.stiffness + 1.0 / (nv * vt.stem_stiffness))
    mn = ms / (N + 1)
    kseg = nv * (N + 1) * ks
    cseg = 2.0 * vt.spring_damping_ratio / (math.pi * math.sqrt(ks / ms)) * kseg
    mb, kb, cb = vt.camshaft.bending_mass, vt.camshaft.bending_stiffness, vt.camshaft.bending_damping
    mt = vt.tappet.mass + pr.mass / 2
    mr = vt.rocker.inertia / vt.rocker.valve_arm ** 2 + pr.mass / 2 / i ** 2
    mv = nv * (vt.valve_mass + vt.retainer_mass + mn / 2)
    L = vt.coil_bind_lift
    w = engine_rpm_to_cam_rad_s(2100.0)
    th0 = ev.open_angle - math.radians(2.0)
    nq = 5 + N

    def unilateral(d, dd, k, c):
        f = k * d + c * dd
        return f if (d > 0.0 and f > 0.0) else 0.0

    # the cam and gas over the window, tabulated at 0.002 cam deg (one ev.cam call costs ~0.4 ms):
    # cubic Hermite in lift (from x, x') and in velocity (from x', x''), C¹ as the cam itself (a linear
    # table's kinks make DOP853 take 17x more steps), error < 1e-12 m; the gas force linear
    dth = math.radians(0.002)
    grid = th0 + dth * np.arange(int(math.radians(151.0) / dth) + 1)
    kg = ev.cam(grid)
    X, X1, X2 = kg.lift.tolist(), kg.velocity.tolist(), kg.acceleration.tolist()
    G = (nv * gas.force(grid, ev.open_angle)).tolist()

    def cam_at(th):
        r = (th - th0) / dth
        j = min(int(r), len(X) - 2)
        s_ = r - j
        h00, h10, h01, h11 = (2 * s_ - 3) * s_ * s_ + 1, ((s_ - 2) * s_ + 1) * s_, (3 - 2 * s_) * s_ * s_, (s_ - 1) * s_ * s_
        x_ = h00 * X[j] + dth * h10 * X1[j] + h01 * X[j + 1] + dth * h11 * X1[j + 1]
        v_ = h00 * X1[j] + dth * h10 * X2[j] + h01 * X1[j + 1] + dth * h11 * X2[j + 1]
        return x_, w * v_, G[j] + s_ * (G[j + 1] - G[j])

    kc, cc = vt.contact_stiffness, vt.contact_damping
    krt, b3 = vt.rocker.stiffness, vt.train_damping
    kse, cse = nv * vt.seat_stiffness, nv * vt.seat_damping
    kcb, ccb = nv * vt.coil_bind_stiffness, nv * vt.coil_bind_damping
    pos = np.zeros(N + 2)
    vel = np.zeros(N + 2)

    def forces(t, y, full=False):
        th = th0 + w * t
        xc, vc, g = cam_at(th)
        yb, xt, yr, xx, xv = y[:5]
        vb, vt_, vr, vx, vv = y[nq:nq + 5]
        fcam = unilateral(xc - yb - xt - lash / i, vc - vb - vt_, kc, cc)
        fp = kp * (xt - yr / i) + pr.damping * (vt_ - vr / i)                  # pushrod compression
        frx = krt * (yr - xx) + b3 * (vr - vx)                                 # rocker tip on the crosshead
        fxv = kx * (xx - xv) + x.damping * (vx - vv)                           # crosshead on the two stems
        fseat = unilateral(-xv, -vv, kse, cse)
        fcb = unilateral(xv - L, vv, kcb, ccb)
        pos[0], pos[1:N + 1] = xv, y[5:nq]
        vel[0], vel[1:N + 1] = vv, y[nq + 5:]
        fseg = kseg * (pos[:-1] - pos[1:]) + cseg * (vel[:-1] - vel[1:])
        acc = np.empty(nq)
        acc[0] = (fcam - kb * yb - cb * vb) / mb
        acc[1] = (fcam - fp) / mt
        acc[2] = (fp / i - frx) / mr                 # moment about the shaft: fp·l_v/i on y_r = l_v·φ
        acc[3] = (frx - fxv) / x.mass
        acc[4] = (fxv - nv * F0 - fseg[0] - g + fseat - fcb) / mv
        acc[5:] = (fseg[:-1] - fseg[1:]) / (nv * mn)
        if not full:
            return acc
        return dict(x=xv, v=vv, fc=fcam, fs=fseat, sr=nv * F0 + fseg[0], ss=nv * F0 + fseg[-1])

    g0 = float(gas.force(th0, ev.open_angle))       # per valve; the gas already presses before EVO
    x0 = -(F0 + g0) / (ks + vt.seat_stiffness)
    q0 = np.zeros(nq)
    q0[2] = q0[3] = q0[4] = x0                    # no cam force: pushrod, rocker, bridge unstrained
    q0[1] = x0 / i
    q0[5:] = x0 * (N + 1 - np.arange(1, N + 1)) / (N + 1)
    y0 = np.concatenate([q0, np.zeros(nq)])
    st = Stepper(vt, "pushrod", 0.25, speed_quantum=0)
    st.reset(th0, w, 0.0)
    np.testing.assert_allclose(st.state, y0, rtol=0, atol=1e-12)
    b = st.advance(th0 + math.radians(150.0), w)
    t = (b[:, C["cam_angle"]] - th0) / w
    sol = solve_ivp(lambda tt, yy: np.concatenate([yy[nq:], forces(tt, yy)]), (0.0, t[-1]), y0,
                    method="DOP853", rtol=1e-8, atol=1e-12, t_eval=t)
    assert sol.success
    ref = [forces(tt, yy, full=True) for tt, yy in zip(sol.t, sol.y.T)]
    get = lambda key: np.array([r[key] for r in ref])  # noqa: E731
    lift = get("x")
    assert lift.max() > 14e-3 and (get("fc") == 0).any() and (get("fs") == 0).any()
    assert np.abs(b[:, C["valve_lift"]] - lift).max() < 5e-6 * lift.max()
    assert np.abs(b[:, C["valve_velocity"]] - get("v")).max() < 2e-3 * np.abs(get("v")).max()
    for ch, key in (("contact_force", "fc"), ("seat_force", "fs"), ("spring_force_retainer", "sr"),
                    ("spring_force_seat", "ss")):
        ref_k = get(key)
        err = np.abs(b[:, C[ch]] - ref_k)
        assert np.count_nonzero(err > 2e-3 * np.abs(ref_k).max()) <= 3, (ch, err.max() / np.abs(ref_k).max())


def test_the_1dof_reduction_and_the_pushrod_model_agree_at_low_speed(vt):
    """At 700 rpm (δ_d = 1.6e-4) dynamics hardly matter: the 1dof reduction of the crosshead train
    (both valves, k_rv = 2k, preload 2F0) and the multibody pushrod model give the same cam and spring
    forces, which checks the force bookkeeping of the two valves in both."""
    a = simulate(vt, "1dof", 700.0, spacing_deg=0.5)
    b = simulate(vt, "pushrod", 700.0, spacing_deg=0.5)
    sa, sb = a.summary(), b.summary()
    assert sa["min_contact_force_n"] == pytest.approx(sb["min_contact_force_n"], rel=0.01)
    assert sa["peak_spring_force_n"] == pytest.approx(sb["peak_spring_force_n"], rel=0.01)
    # the spring channel is both valves' springs: 2·(F0 + k·x) at the peak (surge aside at this speed)
    top = int(np.argmax(b.column("kinematic_lift")))
    assert b.column("spring_force_retainer")[top] == pytest.approx(
        2 * (vt.preload + vt.spring_rate * b.column("valve_lift")[top]), rel=0.01)


def test_the_live_simulation_of_sim_node_runs_the_pushrod_model(vt):
    """sim_node's ROS-free core (LiveSim: crank readings in, sample blocks out) on a 1 kHz speed ramp
    1800 -> 2100 rpm with the pushrod model: every sample in cam-angle order with no hole, one
    restart (the first reading, on the settled cycle), no float; and reset_settled gives the next
    revolution of a continuous 40-revolution run within 0.05 µm."""
    st = Stepper(vt, "pushrod", 0.25)
    live = LiveSim(st, CrankInputGuard(), settle=True)
    n = 300
    t = np.arange(n + 1) / 1000.0
    w0, w1 = 1800 * RPM, 2100 * RPM
    a = (w1 - w0) / t[-1]
    blocks, restarts = [], []
    for tt in t:
        r = live.feed(float(tt), float(w0 * tt + 0.5 * a * tt * tt), float(w0 + a * tt))
        assert not r.error, r.error
        restarts += [r.restart] if r.restart else []
        blocks.extend(r.blocks)
    b = np.vstack(blocks)
    th = b[:, C["cam_angle"]]
    assert np.allclose(np.diff(th), math.radians(0.25), rtol=1e-9) and np.isfinite(b).all()
    assert len(restarts) == 1 and b[:, C["contact_lost"]].max() == 0
    w = 2100 * RPM / 2
    target = 40 * 2 * math.pi + math.radians(123.4)
    ref = Stepper(vt, "pushrod", 0.25, speed_quantum=0.0)
    ref.reset(0.0, w, 0.0)
    for k in range(1, 41):
        ref.advance(k * 2 * math.pi, w)
    ref.advance(target, w)
    s2 = Stepper(vt, "pushrod", 0.25, speed_quantum=0.0)
    assert s2.reset_settled(target, w, 0.0)["settled"]
    b_ref, b2 = ref.advance(target + 2 * math.pi, w), s2.advance(target + 2 * math.pi, w)
    assert np.abs(b2[:, C["valve_lift"]] - b_ref[:, C["valve_lift"]]).max() < 5e-8


def test_energy_is_conserved_without_damping(vt):
    """Undamped pushrod train, cam clear (40 mm lash), both valves thrown off their seats at 1 m/s:
    ½ q̇ᵀMq̇ + ½ qᵀKq + n_v·F0·x_v + ½ n_v·k_seat·min(x_v, 0)² is constant through the flight and the
    seat impacts (a conservative system: the assembled K and M of every mode consistent)."""
    und = vt.replace(event=ZeroEvent(lash=40e-3), gas=None, spring_damping_ratio=0.0, coil_bind_damping=0.0,
                     seat_damping=0.0, contact_damping=0.0, train_damping=0.0,
                     pushrod=replace(vt.pushrod, damping=0.0), crosshead=replace(vt.crosshead, damping=0.0),
                     camshaft=replace(vt.camshaft, bending_damping=0.0))
    st = Stepper(und, "pushrod", 0.01, speed_quantum=0)
    w = 50.0
    st.reset(0.0, w, 0.0)
    lm = st.model
    n = lm.n
    assert np.abs(lm.C).max() == 0.0
    z = st.state.copy()
    z[n:] = 1.0 * (np.abs(z[:n]) > 0)               # every mass of the valve side moves up at 1 m/s
    z[n] = 0.0                                       # (the cam bending node stays at rest)
    st.set_state(z)
    F0 = und.n_valves * und.preload
    ks = und.n_valves * und.seat_stiffness

    def energy(zz):
        q, v = zz[:n], zz[n:]
        xv = q[lm.valve_dof]
        return 0.5 * v @ lm.M @ v + 0.5 * q @ lm.K @ q + F0 * xv + 0.5 * ks * min(xv, 0.0) ** 2

    E0 = energy(st.state)
    E = []
    lifts = []
    for k in range(1, 121):
        b = st.advance(k * math.radians(0.25), w)
        E.append(energy(st.state))
        lifts.extend(b[:, C["valve_lift"]])
    lifts = np.array(lifts)
    assert lifts.max() > 0.5e-3 and lifts.min() < 0.0      # flew and came back onto the seats
    assert np.abs(np.array(E) - E0).max() < 1e-6 * E0
