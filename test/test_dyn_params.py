"""Parameter loading and checks, reduced quantities of the paper's §3.1 (eqs 1–9)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from valvetrain_twin.config import load_config
from valvetrain_twin.dynamics import build_model, derived_quantities, load_valvetrain
from valvetrain_twin.dynamics.params import hertz_line_stiffness
from valvetrain_twin.errors import ConfigError, SimulationError
from valvetrain_twin.units import cam_rad_s_to_engine_rpm


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)[0]


def _with(cfg, path, value):
    c = copy.deepcopy(cfg)
    node = c
    parts = path.split(".")
    for p in parts[:-1]:
        node = node[int(p)] if isinstance(node, list) else node[p]
    if isinstance(node, list):
        node[int(parts[-1])] = value
    else:
        node[parts[-1]] = value
    return c


@pytest.mark.parametrize("path,value,needle", [
    ("valvetrains.exhaust.valve.mass_kg", -0.1, "must be >= 0.0001 kg"),
    ("valvetrains.exhaust.valve.mass_kg", float("nan"), "finite"),
    ("valvetrains.exhaust.springs.0.preload_n", 5000.0, "spring's solid force"),
    ("valvetrains.exhaust.springs.0.rate_n_per_mm", "stiff", "expected a number"),
    ("valvetrains.exhaust.seat.stiffness_n_per_mm", 0.0, "must be > 0 N/mm"),
    ("valvetrains.exhaust.spring_elements", 2.5, "whole number"),
    ("valvetrains.exhaust.gas.back_pressure_bar", -1.0, "must be >= 0 bar"),
])
def test_bad_value_names_yaml_path_and_range(cfg, path, value, needle):
    with pytest.raises(ConfigError) as ei:
        load_valvetrain(_with(cfg, path, value), "exhaust")
    assert ei.value.path == path
    assert path in str(ei.value) and needle in str(ei.value)


def test_unknown_key_and_missing_section(cfg):
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["valve"]["mas_kg"] = 0.2
    with pytest.raises(ConfigError, match=r"valve\.mas_kg: unknown key \(did you mean 'mass_kg'\?\)"):
        load_valvetrain(c, "exhaust")
    c = copy.deepcopy(cfg)
    del c["valvetrains"]["exhaust"]["seat"]
    with pytest.raises(ConfigError, match="exhaust.seat"):
        load_valvetrain(c, "exhaust")
    with pytest.raises(ConfigError, match="no such valvetrain.*did you mean 'exhaust'"):
        load_valvetrain(cfg, "exhuast")


def test_rate_must_match_coil_geometry(cfg):
    """Helical spring rate k = G d⁴/(8 D³ n_a) (Wahl, Mechanical Springs): a rate 2x off is rejected."""
    c = _with(cfg, "valvetrains.intake.springs.0.rate_n_per_mm", 60.0)
    sp = cfg["valvetrains"]["intake"]["springs"][0]
    wahl = 79.3e9 * (sp["wire_diameter_mm"] * 1e-3) ** 4 / (8 * (sp["mean_diameter_mm"] * 1e-3) ** 3 * sp["active_coils"])
    with pytest.raises(ConfigError, match=rf"disagrees with the coil geometry: G d\^4/\(8 D\^3 n_a\) = {wahl / 1e3:.1f} N/mm"):
        load_valvetrain(c, "intake")


def test_coil_bind_at_full_lift_rejected(cfg):
    c = _with(cfg, "valvetrains.exhaust.springs.0.solid_length_mm", 55.0)
    with pytest.raises(ConfigError, match="goes solid at full valve lift"):
        load_valvetrain(c, "exhaust")


def test_reduced_quantities_by_hand(cfg):
    """m_rv (eqs 3–4), k_r (series, reduced by i², eqs 5–7), Ω and f (eqs 1–2) recomputed from the YAML."""
    y = cfg["valvetrains"]["exhaust"]
    i = cfg["events"]["exhaust"]["rocker_ratio"]
    lv = y["rocker"]["valve_arm_mm"] * 1e-3
    ms = sum(s["mass_kg"] for s in y["springs"])
    m_rv = (y["valve"]["mass_kg"] + y["valve"]["retainer_mass_kg"] + ms / 3 + y["rocker"]["inertia_kg_m2"] / lv ** 2
            + y["follower"]["mass_kg"] / i ** 2)
    k_r = 1 / (i ** 2 / (y["contact"]["stiffness_n_per_mm"] * 1e3) + i ** 2 / (y["camshaft"]["bending_stiffness_n_per_mm"] * 1e3)
               + 1 / (y["rocker"]["stiffness_n_per_mm"] * 1e3) + 1 / (y["valve"]["stem_stiffness_n_per_mm"] * 1e3))
    k_rv = sum(s["rate_n_per_mm"] for s in y["springs"]) * 1e3
    d = derived_quantities(load_valvetrain(cfg, "exhaust"))
    assert d["m_rv_kg"] == pytest.approx(m_rv, rel=1e-12)
    assert d["k_r_n_m"] == pytest.approx(k_r, rel=1e-12)
    assert d["k_rv_n_m"] == pytest.approx(k_rv, rel=1e-12)
    assert d["omega_n_rad_s"] == pytest.approx(math.sqrt((k_r + k_rv) / m_rv), rel=1e-12)
    assert d["f_n_hz"] == pytest.approx(d["omega_n_rad_s"] / (2 * math.pi), rel=1e-12)
    # δ_d = (ω/Ω)² grows with speed (eq 9 printed the other way round)
    assert d["delta_d_at_overspeed"] > d["delta_d_at_rated_speed"] > d["delta_d_at_idle_speed"]
    # surge: helical spring fixed at both ends, ½ sqrt(k/m) (Wahl)
    s = y["springs"][0]
    assert d["surge_hz"] == pytest.approx(0.5 * math.sqrt(s["rate_n_per_mm"] * 1e3 / s["mass_kg"]), rel=1e-12)


def test_qs_separation_speed_is_the_threshold(cfg):
    """At 0.999 × the quasi-static speed F0 + k x + m ω² x'' stays > 0 on the open event, at 1.001 × it goes < 0."""
    vt = load_valvetrain(cfg, "exhaust")
    d = derived_quantities(vt)
    w = d["qs_separation_cam_rad_s"]
    assert cam_rad_s_to_engine_rpm(w) == pytest.approx(d["qs_separation_speed_rpm"])
    th = np.linspace(0, 2 * math.pi, 400001)
    k = vt.event.valve(th)
    open_ = k.lift > 0
    f = lambda ww: (d["preload_n"] + d["k_rv_n_m"] * k.lift + d["m_rv_kg"] * ww ** 2 * k.acceleration)[open_].min()  # noqa: E731
    assert f(0.999 * w) > 0 > f(1.001 * w)


def test_nested_pair_and_hertz_contact(cfg):
    vt = load_valvetrain(cfg, "intake")
    assert len(vt.springs) == 2
    springs = cfg["valvetrains"]["intake"]["springs"]
    assert vt.spring_rate == pytest.approx(sum(s["rate_n_per_mm"] for s in springs) * 1e3)
    assert vt.preload == pytest.approx(sum(s["preload_n"] for s in springs))
    d = derived_quantities(vt)
    assert len(d["surge_hz_each"]) == 2 and d["surge_hz"] == min(d["surge_hz_each"])
    # Hertz line contact: stiffness rises with load (δ ~ P·ln(1/P)), ~1e8..1e9 N/m for a 15 mm roller
    k1 = hertz_line_stiffness(300.0, 15e-3, 25e-3, 15e-3, 206e9, 206e9, 0.3, 0.3)
    k2 = hertz_line_stiffness(3000.0, 15e-3, 25e-3, 15e-3, 206e9, 206e9, 0.3, 0.3)
    assert 1e8 < k1 < k2 < 3e9
    # linearised at the cam-side preload: the rocker multiplies the valve-side force by its ratio i
    hz = cfg["valvetrains"]["intake"]["contact"]["hertz"]
    i = cfg["events"]["intake"]["rocker_ratio"]
    assert i != 1.0 and vt.rocker_ratio == pytest.approx(i)
    assert vt.contact_stiffness == pytest.approx(hertz_line_stiffness(
        vt.preload * i, hz["width_mm"] * 1e-3, hz["cam_radius_mm"] * 1e-3, hz["follower_radius_mm"] * 1e-3,
        206e9, 206e9, 0.3, 0.3))


def test_reduced_model_config_runs_only_1dof():
    cfg = load_config("config/paper_fig2b.yaml")[0] if False else None
    from valvetrain_twin.config import default_config_path, load_yaml

    cfg = load_yaml(default_config_path("paper_fig2b.yaml"))
    vt = load_valvetrain(cfg, "paper")
    assert vt.is_reduced
    d = derived_quantities(vt)
    assert d["m_rv_kg"] == 0.5 and d["k_r_n_m"] == 1.5e7
    build_model(vt, "1dof")
    with pytest.raises(SimulationError, match="needs the full valvetrain geometry"):
        build_model(vt, "ohc")
    with pytest.raises(SimulationError, match="unknown model '3dof'"):
        build_model(vt, "3dof")


def test_gas_force_anchored_at_valve_opening(cfg):
    """``pressure_at_opening_bar`` is the cylinder pressure at EVO, where the valve leaves its seat
    (kinematic lift leaves zero, ValveEvent.valve_open_close), not at the start of the lash ramp: there
    F_gas = (p_open − p_back)·A_head, its maximum over the cycle; the Stepper's gas table agrees."""
    from valvetrain_twin.dynamics import Stepper

    vt = load_valvetrain(cfg, "exhaust")
    ev, g = vt.event, cfg["valvetrains"]["exhaust"]["gas"]
    vo = ev.valve_open_close()[0]
    dpa = (g["pressure_at_opening_bar"] - g["back_pressure_bar"]) * 1e5 * math.pi / 4 * (g["head_diameter_mm"] * 1e-3) ** 2
    assert (vo - ev.open_angle) % (2 * math.pi) > math.radians(10)       # the lash ramp delays EVO (22 cam deg)
    assert vt.gas_open_angle == pytest.approx(vo, abs=1e-12)
    assert float(vt.gas.force(vo, ev.open_angle)) == pytest.approx(dpa, rel=1e-12)
    assert ev.valve(vo - 1e-4).lift == 0.0 < ev.valve(vo + 1e-4).lift
    th = np.linspace(0.0, 2 * math.pi, 72000, endpoint=False)
    f = vt.gas.force(th, ev.open_angle)
    assert f.max() <= dpa * (1 + 1e-12) and f.min() >= 0.0
    assert float(vt.gas.force(ev.open_angle, ev.open_angle)) < 0.9 * dpa   # still rising at the ramp start
    # one blowdown constant after EVO: e^-1 of the opening value (crank angle = 2 x cam angle)
    tau = math.radians(g["blowdown_crank_deg"]) / 2
    assert float(vt.gas.force(vo + tau, ev.open_angle)) == pytest.approx(dpa / math.e, rel=1e-9)
    # the Stepper's periodic gas table (what the models integrate) has the same anchor
    st = Stepper(vt, "1dof", 0.05, speed_quantum=0)
    k = int(round(vo / st.dtheta))
    gt = st.tables.g[k]
    slope = dpa / (2 * tau) * st.dtheta          # at most one node of rise or decay away from EVO
    assert abs(gt - dpa) <= slope
    # a new event through Valvetrain.replace re-anchors the gas force at that event's EVO
    from valvetrain_twin.cam.event import load_event
    ev2 = load_event(_with(cfg, "events.exhaust.open_crank_deg", cfg["events"]["exhaust"]["open_crank_deg"] + 20.0),
                     "exhaust")
    vt2 = vt.replace(event=ev2)
    assert vt2.gas_open_angle == pytest.approx(ev2.valve_open_close()[0], abs=1e-12)
    assert float(vt2.gas.force(vt2.gas_open_angle, ev2.open_angle)) == pytest.approx(dpa, rel=1e-12)


@pytest.mark.parametrize("model", ["1dof", "2dof", "ohc"])
def test_cam_side_contact_force_is_rocker_ratio_times_valve_side(cfg, model):
    """Rocker moment balance F_cam·l_c = F_valve·l_v with l_c = l_v/i: in static equilibrium with the
    valve off its seat the cam–follower force is i·(F0 + k_rv·x_v). This is the load at which the Hertz
    contact must be linearised (i·preload at the valve opening), as params does."""
    vt = load_valvetrain(cfg, "intake")
    i = vt.rocker_ratio
    lm = build_model(vt, model)
    x_c = 0.5 * vt.event.peak_lift
    z, mode = lm.static_state(np.array([x_c, 0.0, 0.0, 1.0]))
    assert mode == 1                                       # cam contact closed, seat open
    d, f = lm.contact_values(z, np.array([x_c, 0.0, 0.0, 1.0]))
    x_v = z[lm.valve_dof]
    assert x_v > 1e-3
    f_valve = vt.preload + vt.spring_rate * x_v
    assert lm.contact_scale * f[0] == pytest.approx(i * f_valve, rel=1e-9)
    # the Hertz stiffness in use is the one at the cam-side preload, not at preload / i
    hz = cfg["valvetrains"]["intake"]["contact"]["hertz"]
    geo = (hz["width_mm"] * 1e-3, hz["cam_radius_mm"] * 1e-3, hz["follower_radius_mm"] * 1e-3, 206e9, 206e9, 0.3, 0.3)
    assert vt.contact_stiffness == pytest.approx(hertz_line_stiffness(i * vt.preload, *geo), rel=1e-12)
    assert vt.contact_stiffness > hertz_line_stiffness(vt.preload / i, *geo) * 1.03


def test_torsion_equivalent_stiffness_reduced_to_the_valve(cfg):
    """The torsion compliance seen at the follower at the steepest flank is x'²/k_t (virtual work,
    T = F·x'); reduced to the valve by i² like every cam-side compliance of k_r (eqs 5–7), it is
    k_t/(i² max x'²), and in series with k_r it lowers Ω (eq 1) by a few per cent (docs/deviations_dynamics.md)."""
    vt = load_valvetrain(cfg, "exhaust")
    y = cfg["valvetrains"]["exhaust"]
    kt = y["camshaft"]["torsional_stiffness_n_m_per_rad"]
    i = cfg["events"]["exhaust"]["rocker_ratio"]
    xp = np.abs(vt.event.cam(np.linspace(0, 2 * math.pi, 360001)).velocity).max()
    d = derived_quantities(vt)
    assert d["torsion_equiv_stiffness_n_m"] == pytest.approx(kt / xp ** 2, rel=1e-4)
    kv = kt / (i ** 2 * xp ** 2)
    assert d["torsion_equiv_stiffness_valve_n_m"] == pytest.approx(kv, rel=1e-4)
    kr, krv, m = d["k_r_n_m"], d["k_rv_n_m"], d["m_rv_kg"]
    drop = 1 - math.sqrt((1 / (1 / kr + 1 / kv) + krv) / m) / math.sqrt((kr + krv) / m)
    assert d["torsion_omega_drop"] == pytest.approx(drop, rel=1e-3)
    assert 10 < kv / kr < 25 and 0.02 < drop < 0.04          # not the "38 ×, < 1.5 %" of the cam-side comparison
