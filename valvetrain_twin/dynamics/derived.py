"""The paper's reduced quantities (section 3.1) and the quasi-static separation speed.

* m_rv, reduced mass by kinetic energy (eqs 3–4): E_k = ½ m_rv ẋ_v² with the valve, retainer, a third
  of the spring (Rayleigh), the rocker (J/l_v², ω_v = ẋ_v/l_v) and the follower (m_f/i², ẋ = ẋ_v/i).
* k_r, train stiffness reduced to the valve (eqs 5–7): the cam-side compliances (contact, shaft
  bending) reduced by the rocker ratio squared, in series with the rocker and the valve stem;
  k_rv the valve spring(s) (a nested pair in parallel).
* Ω = sqrt((k_r + k_rv)/m_rv), f = Ω/2π (eqs 1–2).
* δ_d = (ω/Ω)² (eq 9 is printed (Ω/ω)²; with ω the cam speed the factor must grow with speed and is
  < 1e-4 "for low speeds", so the printed form is swapped — docs/deviations_dynamics.md).
* spring surge f_s = ½ sqrt(k/m_s) (helical spring fixed at both ends; Wahl, "Mechanical Springs").
* a pushrod's Euler buckling load π²EI/(K·L)² over its static load at full lift (the derived check).
* quasi-static separation speed: the lowest cam speed at which preload + spring force can no longer
  hold the rigid train on the cam, F0 + k_rv·x(θ) + m_rv·ω²·x''(θ) < 0 for some θ with x > 0
  (x the kinematic valve lift, x'' = d²x/dθ²), i.e. ω² = min over x'' < 0 of (F0 + k_rv x)/(m_rv·(−x'')).
"""

from __future__ import annotations

import math

import numpy as np

from ..units import cam_rad_s_to_engine_rpm, engine_rpm_to_cam_rad_s
from .models import chain_surge_omega, reduced_1dof_numbers
from .params import Valvetrain


def omega_n(m_rv: float, k_r: float, k_rv: float) -> float:
    """Eq (1): Ω = sqrt((k_r + k_rv)/m_rv) [rad/s]; m_rv [kg], k [N/m]."""
    return math.sqrt((k_r + k_rv) / m_rv)


def dynamic_factor(omega_cam: float, Omega: float) -> float:
    """Eq (9) as used here: δ_d = (ω/Ω)², ω cam speed [rad/s], Ω eigenfrequency [rad/s] (see module doc)."""
    return (omega_cam / Omega) ** 2


def helical_surge_hz(rate: float, mass: float) -> float:
    """First surge frequency [Hz] of a helical spring clamped at both ends: ½·sqrt(k/m) (Wahl)."""
    return 0.5 * math.sqrt(rate / mass)


def cycle_samples(event, gas=None, n: int = 14400) -> tuple:
    """(θ, the kinematic valve lift and derivatives, the gas force [N] or None) at θ = 2π k/n, k < n:
    what :func:`qs_separation_omega` and :func:`gas_quantities` evaluate, computed once for both."""
    th = np.arange(n) * (2.0 * math.pi / n)
    g = None if gas is None else np.asarray(gas.force(th, event.open_angle), dtype=float)
    return th, event.valve(th), g


def qs_separation_omega(event, m_rv: float, k_rv: float, preload: float, n: int = 14400, gas=None,
                        n_valves: int = 1, samples: tuple | None = None) -> float:
    """Lowest cam speed [rad/s] at which the rigid train leaves the cam (inf if it never does).

    ``gas`` (a :class:`.params.Gas` or :class:`.cylinder.CycleGas`, per valve, positive closing) adds
    ``n_valves`` × its force to the holding force; None leaves it out (the figure without gas, unchanged).
    ``samples``: :func:`cycle_samples` of ``event`` and ``gas`` at ``n`` (else computed here).
    """
    th, k, gf = samples if samples is not None else cycle_samples(event, gas, n)
    x, xdd = k.lift, k.acceleration
    if gas is None:
        m = (x > 0.0) & (xdd < 0.0)
        if not m.any():
            return math.inf
        w2 = (preload + k_rv * x[m]) / (m_rv * (-xdd[m]))
        return float(math.sqrt(w2.min()))
    hold = preload + k_rv * x + n_valves * (gf if gf is not None else np.asarray(gas.force(th, event.open_angle),
                                                                                dtype=float))
    if (hold[x > 0.0] <= 0.0).any():
        return 0.0
    m = (x > 0.0) & (xdd < 0.0)
    if not m.any():
        return math.inf
    w2 = hold[m] / (m_rv * (-xdd[m]))
    return float(math.sqrt(w2.min()))


def gas_quantities(vt: Valvetrain, n: int = 14400, samples: tuple | None = None) -> dict:
    """Figures of the valvetrain's gas force (empty without one): per-valve force range [N] over the
    cycle and while the valve is open, at EVO, and for the whole-cycle model the cylinder at EVO,
    its peak and IMEP [bar]. ``samples``: :func:`cycle_samples` of the event and gas at ``n``."""
    gas = vt.gas
    if gas is None:
        return {}
    _, k, f = samples if samples is not None else cycle_samples(vt.event, gas, n)
    lift = np.asarray(k.lift)
    evo = vt.gas_open_angle
    d = {"gas_model": getattr(gas, "model", "blowdown"),
         "gas_force_max_n": float(f.max()), "gas_force_min_n": float(f.min()),
         "gas_force_open_max_n": float(f[lift > 0].max()) if (lift > 0).any() else math.nan,
         "gas_force_open_min_n": float(f[lift > 0].min()) if (lift > 0).any() else math.nan,
         "gas_force_at_opening_n": float(gas.force(evo, vt.event.open_angle))}
    if hasattr(gas, "table"):
        tab = gas.table
        d["cylinder_pressure_at_opening_bar"] = float(tab.at(2.0 * evo)) / 1e5
        d["cylinder_pressure_at_evo_bar"] = tab.evo_pressure / 1e5
        d["cylinder_peak_pressure_bar"] = float(tab.pressure.max()) / 1e5
        d["cylinder_imep_bar"] = tab.imep / 1e5
        d["cylinder_heat_release_j"] = tab.heat_release
    return d


_CACHE: dict = {}


def derived_quantities(vt: Valvetrain) -> dict:
    """Reduced quantities of ``vt`` (SI, plus engine rpm where named): see module docstring.

    Cached per valvetrain object (a Valvetrain is immutable); a copy is returned.
    """
    hit = _CACHE.get(id(vt))
    if hit is not None and hit[0] is vt:
        return dict(hit[1])
    d = _derived(vt)
    if len(_CACHE) > 32:
        _CACHE.clear()
    _CACHE[id(vt)] = (vt, d)
    return dict(d)


def _derived(vt: Valvetrain) -> dict:
    r = reduced_1dof_numbers(vt)
    Om = omega_n(r["m_rv"], r["k_r"], r["k_rv"])
    cyc = cycle_samples(vt.event, vt.gas)   # the valve lift and gas force once for the three uses below
    w_sep = qs_separation_omega(vt.event, r["m_rv"], r["k_rv"], r["preload"], samples=cyc)
    # the same with the gas force (equal to w_sep without a gas section)
    w_gas = w_sep if vt.gas is None else qs_separation_omega(vt.event, r["m_rv"], r["k_rv"], r["preload"],
                                                            gas=vt.gas, n_valves=r["n_valves"], samples=cyc)
    d = {
        "m_rv_kg": r["m_rv"],
        "k_r_n_m": r["k_r"],
        "k_rv_n_m": r["k_rv"],
        "preload_n": r["preload"],
        "omega_n_rad_s": Om,
        "c_r_n_s_m": r["c_r"],                            # 1dof train damping (series Kelvin–Voigt of the chain)
        "zeta_r": r["c_r"] / (2.0 * r["m_rv"] * Om),       # its damping ratio at Ω
        "f_n_hz": Om / (2 * math.pi),
        "rocker_ratio": vt.rocker_ratio,
        "lash_m": vt.lash,
        "qs_separation_cam_rad_s": w_sep,
        "qs_separation_speed_rpm": cam_rad_s_to_engine_rpm(w_sep) if math.isfinite(w_sep) else math.inf,
        "qs_separation_gas_cam_rad_s": w_gas,
        "qs_separation_gas_speed_rpm": cam_rad_s_to_engine_rpm(w_gas) if math.isfinite(w_gas) else math.inf,
        "reduced_input": vt.is_reduced,
    }
    if vt.is_reduced:
        ms = vt.reduced.spring_mass
        d["surge_hz"] = helical_surge_hz(r["k_rv"], ms) if ms else math.nan
    else:
        d["surge_hz"] = min(s.surge_hz for s in vt.springs)
        d["surge_hz_each"] = [s.surge_hz for s in vt.springs]
        d["surge_chain_hz"] = chain_surge_omega(vt.spring_rate, vt.spring_mass, vt.spring_elements) / (2 * math.pi)
        d["spring_mass_kg"] = vt.spring_mass
        th = np.linspace(0, 2 * math.pi, 7200, endpoint=False)
        xp = np.abs(vt.event.cam(th).velocity).max()
        d["torsion_equiv_stiffness_n_m"] = vt.camshaft.torsional_stiffness / xp ** 2 if xp > 0 else math.inf
        # the same reduced to the valve (÷ i², energy ½k(x_v/i)²: comparable with k_r) and the drop of Ω
        # it would cause in series with k_r at the steepest flank (the one-way torsion cascade omits it)
        kt_v = d["torsion_equiv_stiffness_n_m"] / vt.rocker_ratio ** 2
        d["torsion_equiv_stiffness_valve_n_m"] = kt_v
        d["torsion_omega_drop"] = 1.0 - omega_n(r["m_rv"], 1.0 / (1.0 / r["k_r"] + 1.0 / kt_v), r["k_rv"]) / Om
        d["torsion_hz"] = math.sqrt(vt.camshaft.torsional_stiffness / vt.camshaft.inertia) / (2 * math.pi)
        d["solid_force_n"] = [s.solid_force for s in vt.springs]
        # valve lift at which the first spring of the set goes solid (the coil-bind stop of the models)
        d["coil_bind_lift_m"] = vt.coil_bind_lift
        d["n_valves"] = vt.n_valves
        if vt.pushrod is not None:
            # the pushrod's derived check: Euler load over the static load at full lift (spring sets of
            # every valve at peak kinematic lift, times the rocker ratio); simulate's checks use the
            # simulated peak cam force instead (inertia included)
            pr = vt.pushrod
            static = vt.rocker_ratio * r["n_valves"] * (vt.preload + vt.spring_rate * vt.event.peak_valve_lift)
            d["pushrod_axial_stiffness_n_m"] = pr.stiffness
            d["pushrod_mass_kg"] = pr.mass
            d["pushrod_euler_load_n"] = pr.euler_load
            d["pushrod_static_load_n"] = static
            d["pushrod_buckling_margin_static"] = pr.euler_load / static
    d.update(gas_quantities(vt, samples=cyc))
    for key in ("rated_speed_rpm", "idle_speed_rpm", "overspeed_rpm"):
        if key in vt.engine:
            w = engine_rpm_to_cam_rad_s(vt.engine[key])
            d[f"delta_d_at_{key[:-4]}"] = dynamic_factor(w, Om)
    return d
