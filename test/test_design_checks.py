"""Design checks (valvetrain_twin.dynamics.checks) against values worked out by hand, and their report in
`valvetrain-twin simulate --json` (issue 16 §1)."""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dyn_helpers import HarmonicEvent
from valvetrain_twin.cli import main as cli_main
from valvetrain_twin.config import load_config
from valvetrain_twin.contract import CHANNEL_INDEX as C
from valvetrain_twin.contract import N_CHANNELS
from valvetrain_twin.dynamics import load_valvetrain, simulate
from valvetrain_twin.dynamics.checks import (design_checks, euler_buckling_load, goodman_torsion_safety,
                                             hertz_line_pressure, spring_shear_stress, verdict, verdicts,
                                             wahl_factor)
from valvetrain_twin.errors import ConfigError

REPO = Path(__file__).resolve().parent.parent
PUSHROD = REPO / "config" / "qsk19_pushrod.yaml"


def test_wahl_factor_and_shear_stress_by_hand():
    # d = 5 mm, D = 32 mm: C = 6.4; K_W = (4·6.4 − 1)/(4·6.4 − 4) + 0.615/6.4 = 24.6/21.6 + 0.0960938 = 1.2349826
    assert wahl_factor(6.4) == pytest.approx(1.2349826, rel=1e-7)
    # F = 952 N: 8FD/(πd³) = 8·952·0.032/(π·1.25e-7) = 243.712/3.92699e-7 = 620.61 MPa; × K_W = 766.44 MPa
    assert spring_shear_stress(952.0, 5e-3, 32e-3) / 1e6 == pytest.approx(766.44, rel=1e-5)
    # the Wahl factor tends to 1 for a large index (a straight bar in torsion)
    assert wahl_factor(1e6) == pytest.approx(1.0, abs=2e-6)
    with pytest.raises(ValueError):
        wahl_factor(1.0)


def test_goodman_safety_by_hand():
    # S_ut 1700 MPa: S_su = 0.67·1700 = 1139 MPa; Zimmerli peened (398, 534): S_se = 398/(1 − 534/1139)
    # = 398/0.531168 = 749.29 MPa; τ_a 190, τ_m 577 MPa: n_f = 1/(190/749.29 + 577/1139) = 1/(0.253574 + 0.506585)
    g = goodman_torsion_safety(190e6, 577e6, 1700e6, 398e6, 534e6)
    assert g["s_su"] / 1e6 == pytest.approx(1139.0)
    assert g["s_se"] / 1e6 == pytest.approx(749.29, rel=1e-5)
    assert g["safety"] == pytest.approx(1.31552, rel=1e-5)
    # on the Goodman line itself the safety is exactly 1: τ_a = S_se·(1 − τ_m/S_su)
    tm = 400e6
    ta = g["s_se"] * (1 - tm / g["s_su"])
    assert goodman_torsion_safety(ta, tm, 1700e6, 398e6, 534e6)["safety"] == pytest.approx(1.0, rel=1e-12)


def test_hertz_line_pressure_by_hand():
    # F 5000 N on L 16 mm, R1 10 mm (cam), R2 15 mm (roller), steel E 206 GPa, ν 0.3:
    # E* = 206e9/(2·0.91) = 113.19 GPa; κ = 1/0.010 + 1/0.015 = 166.67 1/m;
    # p0 = sqrt(5000·113.19e9·166.67/(π·0.016)) = sqrt(1.8765e18) = 1369.8 MPa (Johnson eq 4.45)
    p = hertz_line_pressure(5000.0, 0.016, 1 / 0.010 + 1 / 0.015, 206e9, 206e9, 0.3, 0.3)
    assert float(p) / 1e6 == pytest.approx(1369.85, rel=1e-5)
    # p0 ∝ sqrt(F): four times the load, twice the pressure; a conformal (κ <= 0) contact is NaN
    p4 = hertz_line_pressure(20000.0, 0.016, 1 / 0.010 + 1 / 0.015, 206e9, 206e9, 0.3, 0.3)
    assert float(p4) == pytest.approx(2 * float(p), rel=1e-12)
    assert np.isnan(hertz_line_pressure(100.0, 0.016, -1.0, 206e9, 206e9, 0.3, 0.3))


def test_euler_buckling_by_hand():
    # tube 12.7 x 8.7 mm: I = π/64·(12.7⁴ − 8.7⁴) = 995.76 mm⁴; L 380 mm, pinned-pinned:
    # P_cr = π²·206000 N/mm²·995.76 mm⁴/380² mm² = 14020 N
    I = math.pi / 64 * (12.7e-3 ** 4 - 8.7e-3 ** 4)
    assert I * 1e12 == pytest.approx(995.76, rel=1e-5)
    assert euler_buckling_load(206e9, I, 0.38) == pytest.approx(14020.2, rel=1e-5)
    assert euler_buckling_load(206e9, I, 0.38, fixity=2.0) == pytest.approx(14020.2 / 4, rel=1e-5)   # free end


def test_verdicts():
    assert verdict(5.0, 10.0, "max") == "OK" and verdict(11.0, 10.0, "max") == "FAIL"
    assert verdict(5.0, 10.0, "min") == "FAIL" and verdict(math.inf, 3.0, "min") == "OK"
    assert verdict(math.nan, 1.0, "max") == "n/a"
    assert verdicts({"a": {"verdict": "OK"}, "b": {"verdict": "FAIL"}})["overall"] == "FAIL"


@pytest.fixture(scope="module")
def pushrod():
    cfg, _ = load_config(PUSHROD)
    return cfg, load_valvetrain(cfg, "exhaust")


def test_flat_follower_on_an_eccentric_cam_by_hand(pushrod):
    """A flat-faced tappet on a harmonic lift x_off + a/2(1 − cos θ): the cam is a circle of radius
    R = R_b + x_off + a/2 (ρ = R_b + s + s'' is constant, Norton eq 7.29), so under 3000 N on a 20 mm
    face p0 = sqrt(F·E*/(π·L·R)) = sqrt(3000·113.19e9/(π·0.020·0.036)) = 387.45 MPa everywhere."""
    cfg, _ = pushrod
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["checks"].update(follower="flat", cam_base_radius_mm=30.0, contact_width_mm=20.0)
    vt = load_valvetrain(c, "exhaust").replace(event=HarmonicEvent(8e-3, 2e-3), gas=None)
    th = np.linspace(0, 2 * math.pi, 721)
    s = np.zeros((th.size, N_CHANNELS))
    s[:, C["cam_angle"]] = th
    s[:, C["contact_force"]] = 3000.0
    s[:, C["spring_force_retainer"]] = 2 * vt.preload
    summ = {"seating_velocity_m_s": 0.1, "min_contact_force_n": 3000.0}
    h = design_checks(vt, s, summ)["hertz_stress_max_mpa"]
    assert h["follower"] == "flat" and h["cam_radius_of_curvature_mm"] == pytest.approx(36.0, rel=1e-9)
    assert h["value"] == pytest.approx(387.45, rel=1e-5) and h["verdict"] == "OK"
    # the contact point travels s' = (a/2)·sin θ along the face: 2·max|s'| = a = 8 mm (Norton eq 7.31)
    assert h["face_width_min_mm"] == pytest.approx(8.0, rel=1e-4)
    c["valvetrains"]["exhaust"]["checks"]["hertz_stress_limit_mpa"] = 380.0
    vt2 = load_valvetrain(c, "exhaust").replace(event=HarmonicEvent(8e-3, 2e-3), gas=None)
    assert design_checks(vt2, s, summ)["hertz_stress_max_mpa"]["verdict"] == "FAIL"


def test_bad_limits_are_config_errors(pushrod):
    cfg, _ = pushrod
    c = copy.deepcopy(cfg)
    c["valvetrains"]["exhaust"]["checks"]["spring_endurance_mean_mpa"] = 1200.0     # above 0.67·1700
    vt = load_valvetrain(c, "exhaust")
    s = np.zeros((4, N_CHANNELS))
    with pytest.raises(ConfigError, match="spring_endurance_mean_mpa"):
        design_checks(vt, s, {"seating_velocity_m_s": 0.1, "min_contact_force_n": 100.0})
    c["valvetrains"]["exhaust"]["checks"]["hertz_stress_limit_mpa"] = -5.0
    with pytest.raises(ConfigError, match="hertz_stress_limit_mpa"):
        load_valvetrain(c, "exhaust")


def test_checks_of_a_simulated_cycle_follow_from_its_channels(pushrod):
    """Each check recomputed here from the samples of a pushrod run at 2100 rpm."""
    _, vt = pushrod
    r = simulate(vt, "pushrod", 2100.0, spacing_deg=0.5)
    summ = r.summary()
    ch = design_checks(vt, r.samples, summ)
    # coil-bind margin = (installed − solid) − peak lift
    sp = vt.springs[0]
    assert ch["coil_bind_margin_mm"]["value"] == pytest.approx(
        (sp.free_length - sp.preload / sp.rate - sp.solid_length - r.column("valve_lift").max()) * 1e3)
    # spring: one valve's force is half the crosshead's channel; Wahl shear at its max
    f1 = r.column("spring_force_retainer").max() / 2
    assert ch["spring_shear_wahl_max_mpa"]["value"] == pytest.approx(
        wahl_factor(6.4) * 8 * f1 * 0.032 / (math.pi * 0.005 ** 3) / 1e6, rel=1e-9)
    assert ch["spring_shear_wahl_max_mpa"]["limit"] == pytest.approx(0.5 * 1700.0)
    # pushrod: Euler load over the peak cam force
    assert ch["pushrod_buckling_safety"]["value"] == pytest.approx(
        vt.pushrod.euler_load / r.column("contact_force").max(), rel=1e-12)
    assert ch["seating_velocity_max_m_s"]["value"] == summ["seating_velocity_m_s"]
    assert ch["min_contact_force_margin_n"]["value"] == pytest.approx(summ["min_contact_force_n"] - 50.0)
    # Hertz: the largest p0 over the samples with the roller on the cam's local curvature
    h = ch["hertz_stress_max_mpa"]
    assert h["follower"] == "roller" and 300.0 < h["value"] < h["limit"]
    j = int(np.argmin(np.abs(np.degrees(np.mod(r.column("cam_angle"), 2 * math.pi)) - h["at_cam_deg"])))
    p = hertz_line_pressure(r.column("contact_force")[j], 0.016, 1 / (h["cam_radius_of_curvature_mm"] / 1e3) + 1 / 0.015,
                            206e9, 206e9, 0.3, 0.3)
    assert float(p) / 1e6 == pytest.approx(h["value"], rel=1e-9)
    assert all(c["verdict"] == "OK" for c in ch.values())


def test_simulate_json_reports_each_check_with_limit_and_verdict(capsys):
    r = subprocess.run([sys.executable, "-m", "valvetrain_twin.cli", "simulate", "--config", str(PUSHROD),
                        "--model", "pushrod", "--rpm", "2100", "--json"], capture_output=True, text=True,
                       cwd=REPO, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    ch = out["checks"]
    for key in ("hertz_stress_max_mpa", "spring_shear_wahl_max_mpa", "spring_goodman_safety", "coil_bind_margin_mm",
                "seating_velocity_max_m_s", "min_contact_force_margin_n", "pushrod_buckling_safety"):
        assert {"value", "limit", "limit_kind", "verdict"} <= set(ch[key]), key
        assert ch[key]["verdict"] in ("OK", "FAIL")
    assert out["check_verdicts"]["overall"] == "OK"
    assert out["derived"]["pushrod_euler_load_n"] == pytest.approx(14020.2, rel=1e-4)
    # the text report lists them too (in process: the same entry point)
    assert cli_main(["simulate", "--config", str(PUSHROD), "--model", "pushrod", "--rpm", "2100"]) == 0
    text = capsys.readouterr().out
    assert "design checks" in text and "pushrod_buckling_safety" in text and "FAIL" not in text
