"""Whole-cycle gas force (issue 16 §1): the cylinder model of valvetrain_twin.dynamics.cylinder against
independent references (slider-crank closed form, the motored polytrope, solve_ivp of the heat-release
and blow-down equations written out here, mass conservation), the zero-force limit, and the
quasi-static separation speed with the gas force against a direct root find."""

from __future__ import annotations

import copy
import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from valvetrain_twin.cam.event import load_event
from valvetrain_twin.config import default_config_path, load_yaml
from valvetrain_twin.dynamics import derived_quantities, load_valvetrain
from valvetrain_twin.dynamics.batch import simulate
from valvetrain_twin.dynamics.cylinder import CYCLE, CycleGas, cylinder_cycle, orifice_flow, wiebe
from valvetrain_twin.dynamics.derived import qs_separation_omega
from valvetrain_twin.dynamics.models import reduced_1dof_numbers
from valvetrain_twin.dynamics.params import Gas, load_cylinder
from valvetrain_twin.errors import ConfigError


@pytest.fixture(scope="module")
def cfg():
    return load_yaml(default_config_path())


@pytest.fixture(scope="module")
def cyl(cfg):
    return load_cylinder(cfg)


@pytest.fixture(scope="module")
def lifts(cfg):
    ex, inn = load_event(cfg, "exhaust"), load_event(cfg, "intake")
    return (lambda c: ex.valve(np.asarray(c) / 2.0).lift), (lambda c: inn.valve(np.asarray(c) / 2.0).lift)


@pytest.fixture(scope="module")
def fired(cyl, lifts):
    return cylinder_cycle(cyl, *lifts)


@pytest.fixture(scope="module")
def cycle_cfg(cfg):
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["gas"]["model"] = "cycle"
    c["valvetrains"]["intake"]["gas"] = {"model": "cycle", "head_diameter_mm": 54.0}
    return c


def _closed_nodes(tab):
    """Indices of the closed phase in cycle order (IVC … wrap … EVO)."""
    n = tab.crank.size
    k_ivc = int(round(tab.ivc / (CYCLE / n)))
    k_evo = int(round(tab.evo / (CYCLE / n)))
    return np.mod(np.arange(k_ivc, k_evo + n + 1), n), k_ivc, k_evo


def test_slider_crank_volume(cyl):
    """Heywood eqs 2.5-2.6: V(TDC) = V_c, V(BDC) = V_c + V_d, r_c = V(BDC)/V(TDC); dV/dφ its derivative."""
    v, dv = cyl.volume(np.array([0.0, math.pi, 2 * math.pi]))
    assert v[0] == pytest.approx(cyl.clearance_volume, rel=1e-12)
    assert v[1] == pytest.approx(cyl.clearance_volume + cyl.displacement, rel=1e-12)
    assert v[1] / v[0] == pytest.approx(cyl.compression_ratio, rel=1e-12)
    assert abs(dv[0]) < 1e-15 and abs(dv[1]) < 1e-15
    phi = np.linspace(0.1, 6.2, 50)
    e = 1e-6
    num = (cyl.volume(phi + e)[0] - cyl.volume(phi - e)[0]) / (2 * e)
    assert np.allclose(cyl.volume(phi)[1], num, rtol=1e-7, atol=1e-12)
    # the swept volume of a QSK19-class cylinder (19 L / 6)
    assert cyl.displacement * 6 == pytest.approx(0.0189, rel=0.01)


def test_motored_closed_phase_is_the_polytrope(cyl, lifts):
    """No heat release: p·V^n is constant over IVC … EVO to 1e-9 (the closed form of the polytrope)."""
    tab = cylinder_cycle(replace(cyl, peak_pressure=None), *lifts)
    idx, _, _ = _closed_nodes(tab)
    pvn = tab.pressure[idx] * tab.volume[idx] ** cyl.polytropic_index
    assert idx.size > 2000                            # IVC 582 -> EVO 133 crank deg: 271 deg of 0.1 deg
    assert np.ptp(pvn) / pvn.mean() < 1e-9
    assert tab.heat_release == 0.0
    # and p = p_ivc (V_ivc / V)^n at the motored TDC
    k0 = 0
    assert tab.pressure[k0] == pytest.approx(tab.pressure[idx[0]] * (tab.volume[idx[0]] / tab.volume[k0])
                                             ** cyl.polytropic_index, rel=1e-12)


def test_fired_closed_phase_against_solve_ivp(cyl, fired):
    """With the Wiebe heat release: the table's quadrature of d(pV^n) = (n-1)V^(n-1) dQ against a
    tight solve_ivp of the differential form dp/dφ = ((n-1) dQ/dφ - n p dV/dφ)/V (Heywood eq 9.27)."""
    tab = fired
    n = cyl.polytropic_index
    idx, k_ivc, k_evo = _closed_nodes(tab)
    h = CYCLE / tab.crank.size
    phi = (np.arange(idx.size) + k_ivc - tab.crank.size) * h        # unwrapped: firing TDC at 0

    def rhs(ph, y):
        v, dv = cyl.volume(ph)
        _, dx = wiebe(ph, cyl.combustion_start, cyl.combustion_duration, cyl.wiebe_a, cyl.wiebe_m)
        return [((n - 1.0) * tab.heat_release * float(dx) - n * y[0] * float(dv)) / float(v)]

    sol = solve_ivp(rhs, (phi[0], phi[-1]), [tab.pressure[idx[0]]], method="DOP853", rtol=1e-11, atol=1e-6,
                    t_eval=phi, max_step=math.radians(0.5))
    assert sol.status == 0
    assert np.max(np.abs(sol.y[0] / tab.pressure[idx] - 1.0)) < 2e-7
    assert tab.pressure.max() == pytest.approx(cyl.peak_pressure, rel=1e-9)    # the fitted peak
    # plausibility of the load point: IMEP near 567 kW's 17 bar BMEP + friction, heat release of ~0.27 g fuel
    assert 17e5 < tab.imep < 23e5
    assert 8e3 < tab.heat_release < 15e3


def _heywood_flow(a, p0, rho0, pt, g):
    """Heywood App. C eqs C.8/C.9 written out independently (no linear band)."""
    r = pt / p0
    base = a * p0 / math.sqrt(p0 / rho0)              # C_D A p0 / sqrt(R T0)
    if r <= (2 / (g + 1)) ** (g / (g - 1)):
        return base * math.sqrt(g) * (2 / (g + 1)) ** ((g + 1) / (2 * (g - 1)))
    return base * r ** (1 / g) * math.sqrt(2 * g / (g - 1) * (1 - r ** ((g - 1) / g)))


def test_blowdown_against_solve_ivp_mass_and_isentrope(cfg, cyl, fired):
    """The blow-down (EVO until 100 crank deg later, outflow only): the table's RK4 against solve_ivp
    (rtol 1e-11) of m and p with the exact orifice law; the gas left in the cylinder follows p/ρ^γ =
    const; the mass discharged (the table's flow integrated in time) is the mass the cylinder lost."""
    tab = fired
    ex = load_event(cfg, "exhaust")
    g, w = cyl.gamma, cyl.speed
    n = tab.crank.size
    h = CYCLE / n
    k0 = int(round(tab.evo / h))
    k1 = k0 + 1000                                     # 100 crank deg: intake still shut, p > p_exhaust
    assert tab.flow_intake[k0:k1 + 1].max() == 0.0 and tab.pressure[k0:k1 + 1].min() > 1.05 * cyl.exhaust_pressure

    fine = np.linspace(tab.evo - 0.01, tab.evo + math.radians(101), 240001)     # the lift, sampled finely
    fine_lift = np.clip(ex.valve(fine / 2.0).lift, 0.0, None)

    def area(ph):
        lift = float(np.interp(ph, fine, fine_lift))
        d = cyl.exhaust_valve_diameter
        return cyl.discharge_coefficient * cyl.exhaust_valves * min(math.pi * d * lift, math.pi * d * d / 4)

    def rhs(ph, y):
        m, p = y
        v, dv = (float(x) for x in cyl.volume(ph))
        rho = m / v
        q = _heywood_flow(area(ph), p, rho, cyl.exhaust_pressure, g)      # out of the cylinder
        cp_t = g / (g - 1) * p / rho
        return [-q / w, ((g - 1) * (-q) * cp_t / w - g * p * dv) / v]

    phi = tab.crank[k0:k1 + 1]
    sol = solve_ivp(rhs, (phi[0], phi[-1]), [tab.mass[k0], tab.pressure[k0]], method="DOP853", rtol=1e-11,
                    atol=[1e-15, 1e-6], t_eval=phi, max_step=math.radians(0.5))
    assert sol.status == 0
    assert np.max(np.abs(sol.y[0] / tab.mass[k0:k1 + 1] - 1)) < 1e-6
    assert np.max(np.abs(sol.y[1] / tab.pressure[k0:k1 + 1] - 1)) < 1e-6
    assert tab.mass[k1] < 0.6 * tab.mass[k0]           # a real blow-down: over 40 % of the charge left
    # isentropic discharge: p/ρ^γ of the gas left
    rho = tab.mass[k0:k1 + 1] / tab.volume[k0:k1 + 1]
    s = tab.pressure[k0:k1 + 1] / rho ** g
    assert np.ptp(s) / s.mean() < 1e-7
    # mass conservation: ∫ ṁ dt (trapezoid of the table's flow, dt = dφ/ω) = m(EVO) - m(φ)
    out = np.concatenate([[0.0], np.cumsum(0.5 * (tab.flow_exhaust[k0:k1] + tab.flow_exhaust[k0 + 1:k1 + 1]))
                          * h / w])
    lost = tab.mass[k0:k1 + 1] - tab.mass[k0]
    assert np.max(np.abs(out - lost)) < 1e-4 * tab.mass[k0]
    # the exact law and the model's at a choked and a subsonic ratio
    for pt in (2.0e5, 9.0e5):
        assert orifice_flow(1e-3, 1e6, 4.0, pt, g) == pytest.approx(_heywood_flow(1e-3, 1e6, 4.0, pt, g), rel=1e-14)


def test_the_cycle_closes_and_conserves_mass(fired):
    """What enters in one cycle leaves it (the periodic cycle), and the pressure joins at IVC and EVO."""
    tab = fired
    h = CYCLE / tab.crank.size
    net = np.sum(tab.flow_exhaust + tab.flow_intake) * h / 2.0 / math.pi / (2100 / 60.0)   # kg per cycle
    trapped = tab.mass.max()
    inflow = np.sum(np.clip(tab.flow_intake, 0, None)) * h / (2100 / 60.0 * 2 * math.pi)
    assert abs(net) < 1e-3 * inflow and inflow > 0.8 * trapped
    # continuity: no jump between neighbouring nodes larger than the neighbourhood's slope allows
    dp = np.abs(np.diff(np.append(tab.pressure, tab.pressure[0])))
    assert dp.max() < 2.5e5                            # < 2.5 bar per 0.1 deg (combustion near 160 bar)
    assert 1 <= tab.passes < 40


def test_orifice_flow_is_continuous():
    g = 1.35
    rc = (2 / (g + 1)) ** (g / (g - 1))
    a = orifice_flow(1e-3, 1e6, 4.0, rc * 1e6 * (1 - 1e-12), g)
    b = orifice_flow(1e-3, 1e6, 4.0, rc * 1e6 * (1 + 1e-12), g)
    assert a == pytest.approx(b, rel=1e-9)
    lo = orifice_flow(1e-3, 1e6, 4.0, 1e6 * (1 - 1e-3) * (1 - 1e-12), g)
    hi = orifice_flow(1e-3, 1e6, 4.0, 1e6 * (1 - 1e-3) * (1 + 1e-12), g)
    assert lo == pytest.approx(hi, rel=1e-8)
    assert orifice_flow(1e-3, 1e6, 4.0, 1e6, g) == 0.0 and orifice_flow(0.0, 1e6, 4.0, 5e5, g) == 0.0


def test_cycle_gas_force_sign_and_value(cycle_cfg, fired, cyl):
    """F = (p_cyl − p_port)·A_head, positive closing: large at firing TDC, the EVO pressure at EVO."""
    vt = load_valvetrain(cycle_cfg, "exhaust")
    assert isinstance(vt.gas, CycleGas) and vt.gas.port == "exhaust"
    area = math.pi / 4 * 0.050 ** 2
    k = 1234
    th = fired.crank[k] / 2.0
    assert float(vt.gas.force(th)) == pytest.approx(area * (fired.pressure[k] - cyl.exhaust_pressure), rel=1e-12)
    assert float(vt.gas.force(0.0)) > 20e3             # firing TDC: > 100 bar on the seated valve
    vi = load_valvetrain(cycle_cfg, "intake")
    assert vi.gas.port == "intake"
    assert float(vi.gas.force(th)) == pytest.approx(math.pi / 4 * 0.054 ** 2 * (fired.pressure[k] - cyl.intake_pressure),
                                                    rel=1e-12)
    d = derived_quantities(vt)
    assert d["gas_model"] == "cycle"
    assert d["cylinder_pressure_at_evo_bar"] == pytest.approx(fired.evo_pressure / 1e5, rel=1e-12)
    assert d["gas_force_max_n"] == pytest.approx(area * (cyl.peak_pressure - cyl.exhaust_pressure), rel=1e-3)
    # a new event re-anchors: the table follows the new lift
    ev2 = load_event({**cycle_cfg, "events": {**cycle_cfg["events"], "exhaust": {
        **cycle_cfg["events"]["exhaust"], "open_crank_deg": 80.0}}}, "exhaust")
    vt2 = vt.replace(event=ev2)
    assert vt2.gas.table.evo < vt.gas.table.evo and vt2.gas.table.evo_pressure > vt.gas.table.evo_pressure


def test_default_unchanged_and_zero_gas_limit(cfg):
    """The shipped config (blowdown) loads as before the cylinder section existed; a gas force of zero
    reproduces the run without gas bit for bit (the gas path of the tables and kernels adds nothing)."""
    base = copy.deepcopy(cfg)
    del base["cylinder"]
    a, b = load_valvetrain(cfg, "exhaust"), load_valvetrain(base, "exhaust")
    assert a.gas == b.gas and isinstance(a.gas, Gas) and a.gas.model == "blowdown"
    da, db = derived_quantities(a), derived_quantities(b)
    assert da["qs_separation_speed_rpm"] == db["qs_separation_speed_rpm"]
    zero = replace(a.gas, pressure_at_opening=a.gas.back_pressure)
    vz, vn = a.replace(gas=zero), a.replace(gas=None)
    th = np.linspace(0, 2 * math.pi, 1000)
    assert not np.any(zero.force(th, a.event.open_angle))
    r = reduced_1dof_numbers(a)
    w0 = qs_separation_omega(a.event, r["m_rv"], r["k_rv"], r["preload"])
    assert qs_separation_omega(a.event, r["m_rv"], r["k_rv"], r["preload"], gas=zero) == w0
    assert derived_quantities(vz)["qs_separation_gas_cam_rad_s"] == w0 == derived_quantities(vn)["qs_separation_gas_cam_rad_s"]
    sz = simulate(vz, "1dof", rpm=2100.0, settle=False, spacing_deg=0.5).samples
    sn = simulate(vn, "1dof", rpm=2100.0, settle=False, spacing_deg=0.5).samples
    assert np.array_equal(sz, sn)


def _root_find_omega(vt):
    """Lowest cam speed with F0 + k_rv x + z F_gas + m ω² x'' < 0 somewhere with x > 0: brentq on the
    least holding force over the same grid (direct, not the closed form's ratio)."""
    r = reduced_1dof_numbers(vt)
    th = np.arange(14400) * (2 * math.pi / 14400)
    k = vt.event.valve(th)
    hold = r["preload"] + r["k_rv"] * k.lift + r["n_valves"] * vt.gas.force(th, vt.event.open_angle)
    on = k.lift > 0

    def least(w):
        return float(np.min((hold + r["m_rv"] * w * w * k.acceleration)[on]))

    assert least(0.0) > 0
    return brentq(least, 0.0, 1000.0, xtol=1e-13, rtol=1e-15, maxiter=500)


@pytest.mark.parametrize("valve", ["exhaust", "intake"])
def test_qs_separation_with_gas_against_a_root_find(cycle_cfg, cfg, valve):
    vt = load_valvetrain(cycle_cfg, valve)
    d = derived_quantities(vt)
    w = d["qs_separation_gas_cam_rad_s"]
    assert w == pytest.approx(_root_find_omega(vt), rel=1e-9)
    assert d["qs_separation_cam_rad_s"] == derived_quantities(load_valvetrain(cfg, valve))["qs_separation_cam_rad_s"]
    if valve == "exhaust":
        # the cylinder still above the port while the exhaust valve is open helps it shut; more than the
        # blow-down pulse does
        blow = derived_quantities(load_valvetrain(cfg, "exhaust"))["qs_separation_gas_speed_rpm"]
        assert d["qs_separation_gas_speed_rpm"] > blow > d["qs_separation_speed_rpm"]
    else:
        # the intake stroke's depression below the manifold pulls the intake valve open: lower
        assert d["qs_separation_gas_speed_rpm"] < d["qs_separation_speed_rpm"]
        assert d["gas_force_open_min_n"] < 0


def test_cycle_config_errors(cfg, cycle_cfg):
    c = copy.deepcopy(cycle_cfg)
    del c["cylinder"]
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert ei.value.path == "cylinder" and "cycle" in str(ei.value)
    c = copy.deepcopy(cycle_cfg)
    c["cylinder"]["combustion_duration_crank_deg"] = 170.0
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert "closed phase" in str(ei.value)
    c = copy.deepcopy(cycle_cfg)
    c["cylinder"]["peak_pressure_bar"] = 50.0
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert ei.value.path == "cylinder.peak_pressure_bar" and "motored peak" in str(ei.value)
    c = copy.deepcopy(cycle_cfg)
    c["cylinder"]["connecting_rod_mm"] = 70.0
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert ei.value.path == "cylinder.connecting_rod_mm"
    c = copy.deepcopy(cfg)
    c["cylinder"]["compression_ratio"] = 0.5         # checked whenever present, also for blowdown
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert ei.value.path == "cylinder.compression_ratio"
    c = copy.deepcopy(cfg)
    del c["valvetrains"]["exhaust"]["gas"]["pressure_at_opening_bar"]      # required for blowdown
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(c, "exhaust")
    assert ei.value.path == "valvetrains.exhaust.gas.pressure_at_opening_bar"


def test_cylinder_schema_limits_and_defaults(cfg):
    """Every cylinder key: described, with a lower limit, its default within its limits; a shipped value
    just outside a limit is refused by load_cylinder with its YAML path; engine keys fill the defaults."""
    from valvetrain_twin.dynamics import schema as dyn_schema
    from valvetrain_twin.schema import REQUIRED, Derived

    sec = dyn_schema.CYLINDER
    for f in sec.fields():
        assert f.description and (f.lo is not None), f.key
        if f.default is not REQUIRED and f.default is not None and not isinstance(f.default, Derived):
            f.check(f.default, f.key)
    n = 0
    for key, value in cfg["cylinder"].items():
        f = sec.field(key)
        for bad in ((f.lo if f.lo_open else f.lo - 1e-3 * max(abs(f.lo), 1.0)),
                    (f.hi if f.hi_open else f.hi + 1e-3 * max(abs(f.hi), 1.0))):
            c = copy.deepcopy(cfg)
            c["cylinder"][key] = int(math.floor(bad) if bad < value else math.ceil(bad)) if f.kind == "int" else bad
            with pytest.raises(ConfigError) as ei:
                load_cylinder(c)
            assert ei.value.path == f"cylinder.{key}", key
            n += 1
    assert n >= 30
    for key in cfg["cylinder"]:                      # not a finite number: refused, naming the key
        for bad in (math.nan, math.inf, "12 mm"):
            c = copy.deepcopy(cfg)
            c["cylinder"][key] = bad
            with pytest.raises(ConfigError) as ei:
                load_cylinder(c)
            assert ei.value.path == f"cylinder.{key}" and f"cylinder.{key}" in str(ei.value)
    cy = load_cylinder(cfg)
    assert cy.bore == pytest.approx(cfg["engine"]["bore_mm"] * 1e-3, rel=1e-15)
    assert cy.speed == pytest.approx(cfg["engine"]["rated_speed_rpm"] * math.pi / 30, rel=1e-15)
    assert cy.exhaust_valve_diameter == pytest.approx(cfg["cylinder"]["exhaust_valve_diameter_mm"] * 1e-3, rel=1e-15)
    c = copy.deepcopy(cfg)
    del c["engine"]["bore_mm"]
    with pytest.raises(ConfigError) as ei:
        load_cylinder(c)
    assert ei.value.path == "cylinder.bore_mm"
    assert load_cylinder({"engine": {}}) is None


@pytest.mark.slow   # ~4 min on the loaded 2-core machine (the reference reads the cam and the table per RHS call)
def test_1dof_with_the_cycle_gas_against_tight_solve_ivp(cycle_cfg):
    """The whole-cycle force through the stepper's tables and kernels (linear between the 0.25 cam deg
    nodes) against solve_ivp of the same model reading the 0.1 crank deg table directly (DOP853, rtol
    1e-10), over one cam revolution: firing TDC (the seated valve pressed into its seat), EVO against
    1315 N, the blow-down."""
    from valvetrain_twin.contract import CHANNEL_INDEX as C
    from valvetrain_twin.dynamics import Stepper
    from valvetrain_twin.dynamics.reference import reference_solution
    from valvetrain_twin.units import engine_rpm_to_cam_rad_s

    vt = load_valvetrain(cycle_cfg, "exhaust")
    w = engine_rpm_to_cam_rad_s(2100.0)
    st = Stepper(vt, "1dof", 0.25, speed_quantum=0)
    st.reset(0.0, w, 0.0)
    z0, m0 = st.state, st._mode
    b = st.advance(2 * math.pi, w)
    lift, vel, modes, _, nsw = reference_solution(vt, st.model, w, z0, m0, 0.0, b[:, C["cam_angle"]])
    peak = lift.max()
    err = np.abs(b[:, C["valve_lift"]] - lift).max()
    assert peak > 10e-3 and lift.min() < -100e-6         # pressed > 0.1 mm into the linear seat at firing
    assert err < 5e-5 * peak, err


@pytest.mark.parametrize("gas_model", ["blowdown", "cycle", None])
def test_derived_quantities_with_shared_cycle_samples_are_unchanged(cfg, gas_model):
    """derived_quantities evaluates the valve lift and the gas force once (cycle_samples) for the two
    quasi-static separation speeds and the gas figures; each equals, bit for bit, the function computing
    its own samples (as before), for the blow-down pulse, the whole-cycle gas and no gas."""
    from valvetrain_twin.dynamics.derived import _derived, gas_quantities

    c = copy.deepcopy(cfg)
    if gas_model == "cycle":
        c["valvetrains"]["exhaust"]["gas"]["model"] = "cycle"
    elif gas_model is None:
        del c["valvetrains"]["exhaust"]["gas"]
    vt = load_valvetrain(c, "exhaust")
    assert (vt.gas is None) == (gas_model is None)
    d = _derived(vt)
    r = reduced_1dof_numbers(vt)
    w0 = qs_separation_omega(vt.event, r["m_rv"], r["k_rv"], r["preload"])
    assert d["qs_separation_cam_rad_s"] == w0
    if vt.gas is not None:
        wg = qs_separation_omega(vt.event, r["m_rv"], r["k_rv"], r["preload"], gas=vt.gas, n_valves=r["n_valves"])
        assert d["qs_separation_gas_cam_rad_s"] == wg != w0
        g = gas_quantities(vt)
        assert g and all(d[k] == v for k, v in g.items())
    else:
        assert d["qs_separation_gas_cam_rad_s"] == w0 and "gas_model" not in d
