"""Design checks of a valvetrain over a simulated cycle: each a value, its limit and a verdict.

ROS-free and SI inside; the report keys carry their unit (``_mpa``, ``_mm``, ``_m_s``, ``_n``). The
formulas (each function cites its source):

* **Hertz contact pressure** cam–follower, a line contact of length L (roller width, or the cam width a
  flat face covers): p0 = sqrt(F·E*·κ/(π·L)), κ = 1/ρ_cam + 1/R_roller (flat face: κ = 1/ρ_cam),
  1/E* = (1−ν1²)/E1 + (1−ν2²)/E2 (Johnson, *Contact Mechanics*, 1985, §4.3 eq 4.45: p0 = (P'E*/πR)^½;
  Norton, *Cam Design and Manufacturing Handbook*, 2nd ed., §9 "cylindrical contact"). ρ_cam(θ) from the
  cam profile (:mod:`valvetrain_twin.cam.geometry`: Norton eqs 7.14 and 7.29).
* **Spring shear stress** with the Wahl factor: τ = K_W·8FD/(πd³), K_W = (4C−1)/(4C−4) + 0.615/C,
  C = D/d (Wahl, *Mechanical Springs*, 1963, ch. 2; Shigley's *Mechanical Engineering Design*, 10th ed.,
  eqs 10-3 and 10-5), against the torsional yield S_sy = f·S_ut.
* **Goodman fatigue safety** in torsion: S_su = 0.67·S_ut, the endurance S_se from the Zimmerli point
  (S_sa, S_sm) on the Goodman line, S_se = S_sa/(1 − S_sm/S_su), and n_f = 1/(τ_a/S_se + τ_m/S_su)
  (Shigley 10th ed., §10-9, eqs 10-30 and 10-32; Zimmerli 1957), τ_a, τ_m from the cycle's highest and
  lowest Wahl-corrected stress.
* **Coil-bind margin**: the valve lift at which the first spring goes solid minus the highest lift.
* **Seating velocity** against its limit; **min contact force** over the valve-open event against its
  limit (margin = value − limit).
* **Pushrod buckling**: the Euler load π²EI/(K·L)² over the peak cam contact force (the pushrod force
  is the cam force less the tappet's inertia: taking the cam force is conservative on the opening flank).
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from ..cam.geometry import flat_geometry, roller_geometry
from ..contract import CHANNEL_INDEX as C
from ..errors import ConfigError
from . import schema

OK, FAIL, NA = "OK", "FAIL", "n/a"


def wahl_factor(index: float) -> float:
    """Wahl curvature-and-shear factor K_W = (4C − 1)/(4C − 4) + 0.615/C for a spring index C = D/d > 1."""
    c = float(index)
    if not c > 1.0:
        raise ValueError(f"spring index C = {c:g} must be > 1")
    return (4.0 * c - 1.0) / (4.0 * c - 4.0) + 0.615 / c


def spring_shear_stress(force, wire_diameter: float, mean_diameter: float):
    """Wahl-corrected torsional shear stress τ = K_W·8FD/(πd³) [Pa] of a helical spring at ``force`` [N]."""
    kw = wahl_factor(mean_diameter / wire_diameter)
    return kw * 8.0 * np.asarray(force, dtype=float) * mean_diameter / (math.pi * wire_diameter ** 3)


def goodman_torsion_safety(tau_a: float, tau_m: float, s_ut: float, s_sa: float, s_sm: float) -> dict:
    """Goodman fatigue safety factor n_f = 1/(τ_a/S_se + τ_m/S_su) with S_su = 0.67 S_ut and S_se =
    S_sa/(1 − S_sm/S_su) (the Zimmerli point on the Goodman line); stresses [Pa]."""
    s_su = 0.67 * s_ut
    if s_sm >= s_su:
        raise ValueError(f"Zimmerli mean {s_sm / 1e6:g} MPa must be below S_su = 0.67 S_ut = {s_su / 1e6:g} MPa")
    s_se = s_sa / (1.0 - s_sm / s_su)
    denom = tau_a / s_se + tau_m / s_su
    return {"safety": math.inf if denom <= 0 else 1.0 / denom, "s_su": s_su, "s_se": s_se}


def hertz_line_pressure(force, length: float, curvature, e1: float, e2: float, nu1: float, nu2: float):
    """Peak Hertz pressure p0 = sqrt(F·E*·κ/(π·L)) [Pa] of a line contact (Johnson 1985 eq 4.45).

    ``force`` [N] (≥ 0), ``length`` L [m], ``curvature`` κ = 1/R1 + 1/R2 [1/m] (a concave body has a
    negative radius; κ ≤ 0 is a conformal or undercut contact: NaN).
    """
    estar = 1.0 / ((1.0 - nu1 ** 2) / e1 + (1.0 - nu2 ** 2) / e2)
    f = np.maximum(np.asarray(force, dtype=float), 0.0)
    k = np.asarray(curvature, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.where(k > 0.0, np.sqrt(f * estar * np.maximum(k, 0.0) / (math.pi * length)), np.nan)


def euler_buckling_load(youngs_modulus: float, second_moment: float, length: float, fixity: float = 1.0) -> float:
    """Euler critical load π²EI/(K·L)² [N] (Timoshenko & Gere, Theory of Elastic Stability, 1961, §2.1)."""
    return math.pi ** 2 * youngs_modulus * second_moment / (fixity * length) ** 2


def verdict(value: float, limit: float, kind: str) -> str:
    """OK when ``value`` is within ``limit`` (``kind`` "max": value ≤ limit; "min": value ≥ limit)."""
    if value is None or math.isnan(value):
        return NA
    return OK if (value <= limit if kind == "max" else value >= limit) else FAIL


def _entry(value, limit, kind, **extra) -> dict:
    return {"value": None if value is None else float(value), "limit": float(limit), "limit_kind": kind,
            "verdict": verdict(value, limit, kind), **extra}


def _na(reason: str) -> dict:
    return {"value": None, "verdict": NA, "reason": reason}


def limits(vt) -> dict:
    """The check limits of ``vt`` (``valvetrains.<v>.checks``, schema defaults) in SI, plus the geometry keys."""
    sec: Mapping = vt.checks or {}
    path = f"valvetrains.{vt.name}.checks"
    return {k: schema.CHECKS.read(sec, k, path) for k in schema.CHECKS.keys()}


def _hertz(vt, s: np.ndarray, lim: dict) -> dict:
    hz = vt.hertz_geometry or {}
    tp = vt.tappet
    kind = lim["follower"] or (tp.kind if tp is not None else "roller")
    rb = lim["cam_base_radius_mm"] or hz.get("cam_radius")
    rr = lim["follower_radius_mm"] or (tp.roller_radius if tp is not None and tp.roller_radius else None) \
        or hz.get("follower_radius")
    width = lim["contact_width_mm"] or (tp.width if tp is not None else None) or hz.get("width")
    missing = [n for n, v in (("cam_base_radius_mm", rb), ("contact_width_mm", width)) if not v]
    if kind == "roller" and not rr:
        missing.append("follower_radius_mm")
    if missing:
        return _na("no cam-follower geometry: give checks." + ", checks.".join(missing) + " (or contact.hertz / tappet)")
    assert rb is not None and width is not None     # given (checked above)
    rb, width = float(rb), float(width)
    th = s[:, C["cam_angle"]]
    f = s[:, C["contact_force"]]
    kin = vt.event.cam(th)
    extra = {}
    if kind == "roller":
        assert rr is not None                   # given for a roller (checked above)
        rr = float(rr)
        rho = roller_geometry(th, kin, rb, rr).rho_cam
        curv = 1.0 / rho + 1.0 / rr
    else:
        fg = flat_geometry(th, kin, rb)
        rho = fg.rho
        curv = 1.0 / rho
        # the contact point travels s' along the face: it must be 2·max|s'| wide (Norton eq 7.31)
        extra["face_width_min_mm"] = fg.min_face_width * 1e3
    p = hertz_line_pressure(f, width, curv, lim["youngs_modulus_gpa"], lim["youngs_modulus_gpa"],
                            lim["poisson_ratio"], lim["poisson_ratio"])
    loaded = f > 0.0
    if not loaded.any():
        return _na("no cam contact force in the cycle")
    pl = np.where(loaded, p, -np.inf)
    if np.isnan(pl).any():
        j = int(np.flatnonzero(np.isnan(pl))[0])
        return _entry(math.inf, lim["hertz_stress_limit_mpa"] / 1e6, "max", follower=kind,
                      at_cam_deg=float(np.degrees(np.mod(th[j], 2 * math.pi))),
                      reason="undercut or conformal contact (curvature sum <= 0)")
    j = int(np.argmax(pl))
    return _entry(pl[j] / 1e6, lim["hertz_stress_limit_mpa"] / 1e6, "max", follower=kind,
                  at_cam_deg=float(np.degrees(np.mod(th[j], 2 * math.pi))), force_n=float(f[j]),
                  cam_radius_of_curvature_mm=float(rho[j] * 1e3), contact_width_mm=width * 1e3, **extra)


def _springs(vt, s: np.ndarray, lim: dict) -> tuple[dict, dict]:
    nv = vt.n_valves
    k_tot, f0_tot = vt.spring_rate, vt.preload
    f_ret = s[:, C["spring_force_retainer"]] / nv          # one valve's spring set (dynamic: surge included)
    s_ut = lim["spring_tensile_strength_mpa"]
    s_sy = lim["spring_shear_yield_fraction"] * s_ut
    if lim["spring_endurance_mean_mpa"] >= 0.67 * s_ut:
        key = f"valvetrains.{vt.name}.checks.spring_endurance_mean_mpa"
        raise ConfigError(f"{key} = {lim['spring_endurance_mean_mpa'] / 1e6:g} MPa is not below the torsional "
                          f"ultimate S_su = 0.67 x spring_tensile_strength_mpa = {0.67 * s_ut / 1e6:g} MPa",
                          "lower the Zimmerli mean or raise the tensile strength", path=key)
    per, worst, fat = [], None, None
    for j, sp in enumerate(vt.springs):
        if sp.wire_diameter is None or sp.mean_diameter is None:
            per.append({"spring": j, "verdict": NA, "reason": "no wire/mean diameter"})
            continue
        # spring j carries its share of the set: F_j = (k_j/k)·F_set + (F0_j − k_j·F0/k) (same deflection)
        fj = sp.rate / k_tot * f_ret + (sp.preload - sp.rate * f0_tot / k_tot)
        tau = spring_shear_stress(fj, sp.wire_diameter, sp.mean_diameter)
        tmax, tmin = float(tau.max()), float(tau.min())
        ta, tm = 0.5 * (tmax - tmin), 0.5 * (tmax + tmin)
        g = goodman_torsion_safety(ta, tm, s_ut, lim["spring_endurance_amplitude_mpa"], lim["spring_endurance_mean_mpa"])
        row = {"spring": j, "wahl_factor": wahl_factor(sp.mean_diameter / sp.wire_diameter),
               "force_max_n": float(fj.max()), "force_min_n": float(fj.min()), "tau_max_mpa": tmax / 1e6,
               "tau_alternating_mpa": ta / 1e6, "tau_mean_mpa": tm / 1e6, "goodman_safety": g["safety"],
               "s_se_mpa": g["s_se"] / 1e6, "s_su_mpa": g["s_su"] / 1e6}
        per.append(row)
        if worst is None or tmax / 1e6 > worst["tau_max_mpa"]:
            worst = row
        if fat is None or g["safety"] < fat["goodman_safety"]:
            fat = row
    if worst is None or fat is None:
        why = "no spring with wire_diameter_mm and mean_diameter_mm"
        return _na(why), _na(why)
    shear = _entry(worst["tau_max_mpa"], s_sy / 1e6, "max", wahl_factor=worst["wahl_factor"], springs=per)
    fatigue = _entry(fat["goodman_safety"], lim["spring_fatigue_safety_min"], "min",
                     tau_alternating_mpa=fat["tau_alternating_mpa"], tau_mean_mpa=fat["tau_mean_mpa"],
                     s_se_mpa=fat["s_se_mpa"], s_su_mpa=fat["s_su_mpa"], spring=fat["spring"])
    return shear, fatigue


def design_checks(vt, samples: np.ndarray, summary: Mapping) -> dict:
    """Every design check of ``vt`` over the simulated ``samples`` (contract channels) and their
    :func:`~valvetrain_twin.dynamics.batch.summarize` ``summary``: a dict key → {value, limit,
    limit_kind, verdict, ...}; a check that lacks its inputs has verdict "n/a" and a reason."""
    out: dict = {}
    if vt.is_reduced:
        why = "a reduced valvetrain has no geometry for the design checks"
        return {k: _na(why) for k in ("hertz_stress_max_mpa", "spring_shear_wahl_max_mpa", "spring_goodman_safety",
                                      "coil_bind_margin_mm", "seating_velocity_max_m_s", "min_contact_force_margin_n",
                                      "pushrod_buckling_safety")}
    lim = limits(vt)
    s = np.asarray(samples, dtype=float)
    out["hertz_stress_max_mpa"] = _hertz(vt, s, lim)
    out["spring_shear_wahl_max_mpa"], out["spring_goodman_safety"] = _springs(vt, s, lim)
    lift_max = float(s[:, C["valve_lift"]].max())
    out["coil_bind_margin_mm"] = _entry((vt.coil_bind_lift - lift_max) * 1e3, lim["coil_bind_margin_min_mm"] * 1e3,
                                        "min", coil_bind_lift_mm=vt.coil_bind_lift * 1e3, peak_lift_mm=lift_max * 1e3)
    out["seating_velocity_max_m_s"] = _entry(summary["seating_velocity_m_s"], lim["seating_velocity_limit_m_s"], "max")
    fmin = summary["min_contact_force_n"]
    out["min_contact_force_margin_n"] = _entry(fmin - lim["min_contact_force_n"], 0.0, "min",
                                               min_contact_force_n=fmin, required_n=lim["min_contact_force_n"])
    if vt.pushrod is not None:
        pr = vt.pushrod
        pcr = euler_buckling_load(pr.youngs_modulus, pr.second_moment, pr.length, pr.end_fixity)
        peak = float(s[:, C["contact_force"]].max())
        out["pushrod_buckling_safety"] = _entry(pcr / peak if peak > 0 else math.inf, lim["pushrod_buckling_safety_min"],
                                                "min", euler_load_n=pcr, peak_load_n=peak)
    else:
        out["pushrod_buckling_safety"] = _na("no pushrod in this valvetrain")
    return out


def verdicts(checks: Mapping) -> dict:
    """{check: verdict} and the overall verdict (FAIL if any fails, else OK)."""
    v = {k: c["verdict"] for k, c in checks.items()}
    return {"checks": v, "overall": FAIL if FAIL in v.values() else OK}
