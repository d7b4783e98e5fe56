"""Whole-cycle cylinder pressure of a four-stroke engine and the gas force on a valve head (issue 16).

A single-zone model over the 720 crank degrees of the cycle at one load point (speed, boost, peak
pressure), computed once as a table against crank angle (cam angle = crank / 2) and read by the
dynamics through :class:`CycleGas` ``.force`` like the blow-down pulse of :class:`.params.Gas`:

* **Volume** (Heywood, *Internal Combustion Engine Fundamentals*, 1988, §2.2 eqs 2.5–2.6):
  V(φ) = V_c + (πB²/4)·(l + a − s), s = a·cos φ + sqrt(l² − a²·sin² φ), a = S/2 the crank radius,
  l the connecting rod, V_c = V_d/(r_c − 1); dV/dφ = (πB²/4)·a·sin φ·(1 + cos φ / sqrt(R² − sin² φ)),
  R = l/a. φ crank angle [rad] from firing TDC; V [m³].
* **Closed phase** (IVC → EVO, both valves shut): the single-zone heat-release equation with a
  polytropic index n in place of γ (Heywood §9.2.2 eq 9.27 with the heat loss lumped into n),
  dp/dφ = ((n − 1)·dQ/dφ − n·p·dV/dφ)/V, i.e. d(p·V^n)/dφ = (n − 1)·V^(n−1)·dQ/dφ, integrated
  exactly as p·V^n = p_ivc·V_ivc^n + (n − 1)·∫ V^(n−1) dQ (Simpson's rule on the grid). Motored
  (no heat release) this is the polytrope p·V^n = const. Heat release: a Wiebe function
  x_b = 1 − exp(−a·y^(m+1)), y = (φ − φ_soc)/Δφ_b (Heywood §9.2.4 eq 9.23), Q = Q_tot·x_b [J] with
  Q_tot fitted so that the cycle's peak pressure is the configured ``peak_pressure`` (a root find:
  the peak grows monotonically with Q_tot).
* **Gas exchange** (EVO → IVC, either valve open): an open system of mass m and pressure p with
  the energy equation of an ideal gas of constant γ and no wall heat transfer,
  dm/dt = Σ ṁ_j, dp/dt = ((γ − 1)·Σ ṁ_j·h_j − γ·p·dV/dt)/V (Heywood §14.3, eqs 14.8–14.10 for a
  constant-property gas), ṁ_j > 0 into the cylinder, h_j = c_p·T of the upstream side (cylinder
  gas when it leaves, the manifold's when it enters). Outflow alone is therefore isentropic for the
  gas left in the cylinder (p/ρ^γ = const): the blow-down. The flow through each valve is the
  quasi-steady compressible flow through a restriction (Heywood App. C eqs C.8–C.9):
  ṁ = C_D·A·p0/sqrt(R·T0)·(pT/p0)^(1/γ)·sqrt(2γ/(γ − 1)·(1 − (pT/p0)^((γ−1)/γ))) subsonic, and
  ṁ = C_D·A·p0/sqrt(R·T0)·sqrt(γ)·(2/(γ + 1))^((γ+1)/(2(γ−1))) choked (pT/p0 ≤ (2/(γ+1))^(γ/(γ−1))),
  with the curtain area A = z·π·d·L of z valves of diameter d at lift L, at most z·π·d²/4 (L/d ≥ ¼;
  Heywood §6.3.2). Within 0.1 % of equal pressures the flow is taken linear in the pressure
  difference (the exact law has an infinite slope there, which a fixed-step integrator turns into
  chatter). The gas exchange is integrated with fixed-step RK4 on the table's grid (0.1 crank deg;
  compiled with numba, cached like the integrator's kernels; validated against ``solve_ivp`` in the
  tests).
* **Cycle closure**: the state at IVC left by the gas exchange starts the closed phase; the cycle is
  repeated until p and m at IVC repeat to 1e-10 (a few passes).
* **Gas force** on a valve head (positive: closing, toward the seat): F = (p_cyl − p_port)·A_head,
  p_port the exhaust or intake manifold pressure (constant). The stem's own area (it sees the
  crankcase on its other end) is left out: (p_port − p_atm)·A_stem ≈ 14 N for an 11 mm stem at
  2.5 bar, about 1 % of the spring force.

The table is computed at the load point's engine speed (``speed``) and read at every speed like
the blow-down pulse (angle-based): its blow-down lasts the same crank angle at any speed. SI inside:
angles in rad (crank unless named cam), pressures in Pa, volumes in m³, masses in kg.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import ConfigError, SimulationError

TWO_PI = 2.0 * math.pi
CYCLE = 4.0 * math.pi               # crank rad of one four-stroke cycle
#: table grid step [crank rad] (0.1 crank deg)
STEP = math.radians(0.1)
#: pressure ratio band |1 − pT/p0| below which the orifice flow is taken linear in Δp
LINEAR_BAND = 1e-3
#: cycle passes before the closure must have converged
MAX_PASSES = 40


@dataclass(frozen=True)
class Cylinder:
    """One cylinder at one load point (SI). Angles of the combustion are crank rad from firing TDC."""
    bore: float                     # B, m
    stroke: float                   # S, m
    rod: float                      # l, connecting rod (centre to centre), m
    compression_ratio: float        # r_c
    polytropic_index: float         # n of the closed phase
    gamma: float                    # γ of the gas exchange
    gas_constant: float             # R, J/(kg K)
    intake_pressure: float          # Pa abs, intake manifold (boost)
    intake_temperature: float       # K, intake manifold
    exhaust_pressure: float         # Pa abs, exhaust manifold (before the turbine)
    exhaust_temperature: float      # K, exhaust manifold (gas flowing back into the cylinder)
    peak_pressure: float | None     # Pa abs, peak of the cycle; None: motored (no heat release)
    combustion_start: float         # rad crank from firing TDC (negative: before TDC)
    combustion_duration: float      # rad crank
    wiebe_a: float                  # Wiebe efficiency parameter a
    wiebe_m: float                  # Wiebe form factor m
    discharge_coefficient: float    # C_D of the curtain area
    intake_valves: int
    intake_valve_diameter: float    # m
    exhaust_valves: int
    exhaust_valve_diameter: float   # m
    speed: float                    # crank rad/s of the load point

    @property
    def crank_radius(self) -> float:
        return 0.5 * self.stroke

    @property
    def displacement(self) -> float:
        """Swept volume V_d = πB²/4·S [m³]."""
        return math.pi / 4.0 * self.bore ** 2 * self.stroke

    @property
    def clearance_volume(self) -> float:
        """V_c = V_d/(r_c − 1) [m³]."""
        return self.displacement / (self.compression_ratio - 1.0)

    def volume(self, phi):
        """(V [m³], dV/dφ [m³/rad]) at crank angles ``phi`` [rad] (Heywood eqs 2.5–2.6)."""
        phi = np.asarray(phi, dtype=float)
        a, l = self.crank_radius, self.rod
        ap = math.pi / 4.0 * self.bore ** 2
        s, c = np.sin(phi), np.cos(phi)
        root = np.sqrt(l * l - (a * s) ** 2)
        x = a * c + root
        v = self.clearance_volume + ap * (l + a - x)
        dv = ap * a * s * (1.0 + a * c / root)
        return v, dv


def wiebe(phi, start: float, duration: float, a: float, m: float):
    """(x_b, dx_b/dφ [1/rad]) of the Wiebe function at crank angles ``phi`` (Heywood eq 9.23)."""
    y = np.clip((np.asarray(phi, dtype=float) - start) / duration, 0.0, None)
    inside = y <= 1.0
    yy = np.where(inside, y, 1.0)
    xb = 1.0 - np.exp(-a * yy ** (m + 1.0))
    dxb = np.where(inside & (y > 0.0), a * (m + 1.0) / duration * yy ** m * np.exp(-a * yy ** (m + 1.0)), 0.0)
    return xb, dxb


def orifice_flow(area: float, p0: float, rho0: float, pt: float, gamma: float, band: float = LINEAR_BAND) -> float:
    """Mass flow [kg/s] from upstream stagnation (p0 [Pa], ρ0 [kg/m³]) to the throat pressure pt [Pa]
    through the effective area ``area`` [m²] (C_D included): Heywood App. C eqs C.8 (subsonic) and C.9
    (choked), with p0/sqrt(R·T0) = sqrt(p0·ρ0). For 1 − pt/p0 < ``band`` linear in 1 − pt/p0 (0 at 0)."""
    if area <= 0.0 or pt >= p0:
        return 0.0
    g = gamma
    r = pt / p0
    rc = (2.0 / (g + 1.0)) ** (g / (g - 1.0))
    base = area * math.sqrt(p0 * rho0)
    if r <= rc:
        return base * math.sqrt(g) * (2.0 / (g + 1.0)) ** ((g + 1.0) / (2.0 * (g - 1.0)))
    if 1.0 - r < band:
        rb = 1.0 - band
        fb = rb ** (1.0 / g) * math.sqrt(2.0 * g / (g - 1.0) * (1.0 - rb ** ((g - 1.0) / g)))
        return base * fb * (1.0 - r) / band
    return base * r ** (1.0 / g) * math.sqrt(2.0 * g / (g - 1.0) * (1.0 - r ** ((g - 1.0) / g)))


def curtain_area(lift, valves: int, diameter: float, cd: float):
    """Effective flow area C_D·z·min(π·d·L, π·d²/4) [m²] at valve lifts ``lift`` [m] (Heywood §6.3.2)."""
    L = np.clip(np.asarray(lift, dtype=float), 0.0, None)
    return cd * valves * np.minimum(math.pi * diameter * L, math.pi / 4.0 * diameter ** 2)


@dataclass(frozen=True)
class CycleTable:
    """The cylinder over one cycle on the grid ``crank`` = k·STEP, k = 0 … N−1 (crank rad from firing TDC)."""
    crank: np.ndarray               # rad
    pressure: np.ndarray            # Pa
    mass: np.ndarray                # kg
    temperature: np.ndarray         # K
    volume: np.ndarray              # m³
    flow_exhaust: np.ndarray        # kg/s into the cylinder through the exhaust valves (negative: out)
    flow_intake: np.ndarray         # kg/s into the cylinder through the intake valves
    closed: np.ndarray              # bool, node of the closed phase (IVC … EVO)
    evo: float                      # crank rad of the last closed node before the exhaust opens
    ivc: float                      # crank rad of the first closed node after the intake closes
    heat_release: float             # Q_tot, J
    imep: float                     # indicated mean effective pressure ∮p dV / V_d, Pa (gross + pumping)
    passes: int

    _xp: np.ndarray = field(init=False, repr=False, compare=False)
    _fp: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        object.__setattr__(self, "_xp", np.append(self.crank, CYCLE))      # the periodic table, closed
        object.__setattr__(self, "_fp", np.append(self.pressure, self.pressure[0]))

    def at(self, crank):
        """Cylinder pressure [Pa] at crank angles ``crank`` [rad] (periodic, linear between nodes)."""
        return np.interp(np.mod(np.asarray(crank, dtype=float), CYCLE), self._xp, self._fp)

    @property
    def evo_pressure(self) -> float:
        """Cylinder pressure [Pa] at EVO (the last node with both valves shut before the exhaust opens)."""
        return float(self.at(self.evo))


def _closed_run(open_mask: np.ndarray) -> tuple[int, int]:
    """(first, last) node of the run of closed nodes containing node 0 (circular): last < first + N."""
    n = open_mask.size
    if open_mask[0]:
        raise ConfigError("cylinder: a valve is open at firing TDC (crank 0): the events leave no closed "
                          "compression/expansion phase", "check events.<valve>.open_crank_deg of both valves")
    idx = np.nonzero(open_mask)[0]
    if idx.size == 0:
        raise ConfigError("cylinder: neither valve ever opens (no gas exchange)", "check the events' lifts")
    last = int(idx[0]) - 1                 # last closed node after TDC (EVO side)
    first = int(idx[-1]) + 1 - n           # first closed node before TDC (IVC side), negative index
    return first, last


def cylinder_cycle(cyl: Cylinder, exhaust_lift, intake_lift) -> CycleTable:
    """The cycle of ``cyl`` with the valve lifts given as callables of crank angle [rad] -> lift [m]
    (kinematic valve lift). See the module docstring for the equations. Raises ConfigError for a
    configuration that cannot run (no closed phase, combustion outside it, peak below the motored
    peak), SimulationError if the cycle does not close."""
    n = int(round(CYCLE / STEP))
    h = CYCLE / n
    k = np.arange(n)
    half = (np.arange(2 * n) * 0.5) * h               # nodes and midpoints, 0 … 4π
    ex_l = np.asarray(exhaust_lift(half), dtype=float)
    in_l = np.asarray(intake_lift(half), dtype=float)
    a_ex = curtain_area(ex_l, cyl.exhaust_valves, cyl.exhaust_valve_diameter, cyl.discharge_coefficient)
    a_in = curtain_area(in_l, cyl.intake_valves, cyl.intake_valve_diameter, cyl.discharge_coefficient)
    open_node = (a_ex[::2] > 0.0) | (a_in[::2] > 0.0)
    # a node is "closed" only when the midpoints on both sides are closed as well
    open_half = (a_ex > 0.0) | (a_in > 0.0)
    open_node = open_node | open_half[1::2] | np.roll(open_half[1::2], 1)
    first, last = _closed_run(open_node)             # closed: first … last (first < 0)
    # unwrapped crank of the closed phase: first·h … last·h, firing TDC at 0
    soc, eoc = cyl.combustion_start, cyl.combustion_start + cyl.combustion_duration
    if cyl.peak_pressure is not None and not (first * h < soc and eoc < last * h):
        raise ConfigError(f"cylinder: combustion from {math.degrees(soc):.1f} to {math.degrees(eoc):.1f} crank deg "
                          f"is not inside the closed phase (IVC {math.degrees(first * h) % 720:.1f}, EVO "
                          f"{math.degrees(last * h):.1f} crank deg)",
                          "move combustion_start_crank_deg / shorten combustion_duration_crank_deg",
                          path="cylinder.combustion_start_crank_deg")
    jc = np.arange(first, last + 1)                   # closed nodes (unwrapped)
    phc = jc * h
    vc, _ = cyl.volume(phc)
    nn = cyl.polytropic_index
    if cyl.peak_pressure is not None:
        integ = _heat_integral(cyl, phc)
    else:
        integ = np.zeros_like(phc)
    vcn = vc ** nn

    def closed(p_ivc, q):
        return (p_ivc * vcn[0] + (nn - 1.0) * q * integ) / vcn

    # gas-exchange nodes (unwrapped): last … first + n, midpoints between
    jg = np.arange(last, first + n + 1)
    ph_g = np.concatenate([np.stack([jg[:-1] * h, jg[:-1] * h + 0.5 * h], axis=1).ravel(), [jg[-1] * h]])
    vg, dvg = cyl.volume(ph_g)
    ig = np.mod(np.round(ph_g / (0.5 * h)).astype(np.int64), 2 * n)
    aeg, aig = a_ex[ig], a_in[ig]

    p_ivc = cyl.intake_pressure
    t_ivc = cyl.intake_temperature
    q_tot = 0.0
    for npass in range(1, MAX_PASSES + 1):
        if cyl.peak_pressure is not None:
            q_tot = _fit_heat(closed, p_ivc, cyl.peak_pressure)
        pc = closed(p_ivc, q_tot)
        m0 = p_ivc * vc[0] / (cyl.gas_constant * t_ivc)
        pg, mg, fe, fi = _exchange(m0, pc[-1], vg, dvg, aeg, aig, h, cyl)
        p_new, m_new = pg[-1], mg[-1]
        t_new = p_new * vg[-1] / (m_new * cyl.gas_constant)
        done = abs(p_new - p_ivc) <= 1e-10 * p_ivc and abs(m_new - m0) <= 1e-10 * m0
        p_ivc, t_ivc = p_new, t_new
        if done:
            break
    else:
        raise SimulationError(f"cylinder: the cycle did not close in {MAX_PASSES} passes (IVC pressure "
                              f"{p_ivc / 1e5:.6f} bar still changing)")
    pc = closed(p_ivc, q_tot)
    mc = np.full(pc.size, p_ivc * vc[0] / (cyl.gas_constant * t_ivc))
    pres = np.empty(n)
    mass = np.empty(n)
    fex = np.zeros(n)
    fin = np.zeros(n)
    clo = np.zeros(n, dtype=bool)
    kc = np.mod(jc, n)
    kg = np.mod(jg, n)
    pres[kg], mass[kg], fex[kg], fin[kg] = pg, mg, fe, fi
    pres[kc], mass[kc] = pc, mc                       # the closed values at the two shared nodes (equal)
    fex[kc], fin[kc] = 0.0, 0.0
    clo[kc] = True
    vol, dvol = cyl.volume(k * h)
    temp = pres * vol / (mass * cyl.gas_constant)
    imep = float(np.sum(pres * dvol) * h / cyl.displacement)      # periodic trapezoid of ∮p dV
    return CycleTable(crank=k * h, pressure=pres, mass=mass, temperature=temp, volume=vol, flow_exhaust=fex,
                      flow_intake=fin, closed=clo, evo=last * h, ivc=float(np.mod(first * h, CYCLE)),
                      heat_release=q_tot, imep=imep, passes=npass)


def _heat_integral(cyl: Cylinder, phi: np.ndarray) -> np.ndarray:
    """I(φ_k) = ∫ from φ_0 to φ_k of V^(n−1)·dx_b/dφ dφ on the grid ``phi`` [rad]: Simpson's rule on the
    burning part [max(a, φ_soc), min(b, φ_eoc)] of each interval [a, b] (the Wiebe rate jumps to zero
    at the end of combustion; splitting there keeps the rule's fourth order)."""
    nn = cyl.polytropic_index
    soc, dur = cyl.combustion_start, cyl.combustion_duration
    lo = np.clip(soc, phi[:-1], phi[1:])
    hi = np.clip(soc + dur, phi[:-1], phi[1:])
    mid = 0.5 * (lo + hi)

    def f(x):
        y = np.clip((x - soc) / dur, 0.0, None)          # the un-truncated Wiebe rate inside the interval
        rate = cyl.wiebe_a * (cyl.wiebe_m + 1.0) / dur * y ** cyl.wiebe_m * np.exp(-cyl.wiebe_a * y ** (cyl.wiebe_m + 1.0))
        return cyl.volume(x)[0] ** (nn - 1.0) * rate

    part = np.where(hi > lo, (hi - lo) / 6.0 * (f(lo) + 4.0 * f(mid) + f(hi)), 0.0)
    return np.concatenate([[0.0], np.cumsum(part)])


def _fit_heat(closed, p_ivc: float, peak: float) -> float:
    """Q_tot [J] with max over the closed phase of p = ``peak`` (monotone in Q_tot: bisection/brentq)."""
    from scipy.optimize import brentq

    p0 = float(closed(p_ivc, 0.0).max())
    if peak <= p0:
        raise ConfigError(f"cylinder.peak_pressure_bar = {peak / 1e5:g} bar is not above the motored peak "
                          f"{p0 / 1e5:.1f} bar of this compression (boost, compression ratio, polytropic index)",
                          "raise peak_pressure_bar, or lower the boost or compression ratio",
                          path="cylinder.peak_pressure_bar")
    hi = 1.0e3
    while float(closed(p_ivc, hi).max()) < peak:
        hi *= 2.0
        if hi > 1e9:
            raise ConfigError("cylinder: no heat release reaches the peak pressure", path="cylinder.peak_pressure_bar")
    return brentq(lambda q: float(closed(p_ivc, q).max()) - peak, 0.0, hi, xtol=1e-12, rtol=1e-14, maxiter=200)


def _exchange(m0, p0, v, dv, a_ex, a_in, h, cyl):
    """RK4 of the open cylinder over the gas-exchange nodes (arrays at nodes and midpoints, 2K+1).
    Returns (p, m, ṁ_ex, ṁ_in) at the nodes (K+1; flows at the node's state)."""
    from .cylinder_kernels import exchange_kernel     # numba, imported when a cycle is computed

    p, m, fe, fi, bad = exchange_kernel(float(m0), float(p0), v, dv, a_ex, a_in, float(h), cyl.gamma,
                                         cyl.gas_constant, cyl.speed, cyl.exhaust_pressure, cyl.exhaust_temperature,
                                         cyl.intake_pressure, cyl.intake_temperature, LINEAR_BAND)
    if bad >= 0:
        raise SimulationError(f"cylinder: the gas exchange left the physical range at crank "
                              f"{math.degrees(bad * h):.1f} deg after EVO (m {m[bad]:g} kg, p {p[bad]:g} Pa)")
    return p, m, fe, fi


# ----------------------------------------------------------------------------------------------
# the gas force read by the dynamics
# ----------------------------------------------------------------------------------------------
_CYCLES: dict = {}


def _lift_of(event):
    """Kinematic valve lift [m] of ``event`` as a function of crank angle [rad]."""
    return lambda crank: np.asarray(event.valve(np.asarray(crank) / 2.0).lift, dtype=float)


def cached_cycle(cyl: Cylinder, exhaust_event, intake_event) -> CycleTable:
    """:func:`cylinder_cycle` of ``cyl`` and the two events, cached by the cylinder and the events'
    lifts on the grid (both valvetrains of one config share one computation)."""
    n = int(round(CYCLE / STEP))
    half = np.arange(2 * n) * (0.5 * CYCLE / n)
    le, li = _lift_of(exhaust_event)(half), _lift_of(intake_event)(half)
    key = (cyl, hashlib.sha1(le.tobytes() + li.tobytes()).hexdigest())
    hit = _CYCLES.get(key)
    if hit is not None:
        return hit
    tab = cylinder_cycle(cyl, lambda c: np.interp(np.mod(c, CYCLE), np.append(half, CYCLE), np.append(le, le[0])),
                         lambda c: np.interp(np.mod(c, CYCLE), np.append(half, CYCLE), np.append(li, li[0])))
    if len(_CYCLES) > 16:
        _CYCLES.clear()
    _CYCLES[key] = tab
    return tab


@dataclass(frozen=True, eq=False)
class CycleGas:
    """Whole-cycle gas force on one valve head: F = (p_cyl − p_port)·A_head [N], positive closing.

    ``port`` is ``"exhaust"`` or ``"intake"`` (the manifold the valve opens into); the cylinder
    pressure is the :class:`CycleTable` of ``cylinder`` with the two events' lifts. ``force`` has the
    signature of :meth:`.params.Gas.force`; ``open_delay`` (cam rad from the event start to the valve
    leaving its seat) is kept for :attr:`.params.Valvetrain.gas_open_angle`.
    """
    cylinder: Cylinder
    port: str
    head_area: float                # m²
    exhaust_event: object
    intake_event: object
    open_delay: float = 0.0         # rad cam
    model: str = "cycle"
    table: CycleTable = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        # computed (or taken from the cache) once per object: force() is called per solver step by the
        # tight references
        object.__setattr__(self, "table", cached_cycle(self.cylinder, self.exhaust_event, self.intake_event))

    @property
    def port_pressure(self) -> float:
        return self.cylinder.exhaust_pressure if self.port == "exhaust" else self.cylinder.intake_pressure

    def force(self, theta, event_start: float = 0.0) -> np.ndarray:
        """Gas force [N] (positive: closing) at cam angles ``theta`` [rad]; ``event_start`` is not used
        (the table is anchored at firing TDC, cam 0)."""
        th = np.asarray(theta, dtype=float)
        return self.head_area * (self.table.at(2.0 * th) - self.port_pressure)

    def with_event(self, event) -> "CycleGas":
        """The same gas with this valve's event replaced (the cylinder table follows its lift)."""
        key = "exhaust_event" if self.port == "exhaust" else "intake_event"
        return replace(self, **{key: event})


__all__ = ["Cylinder", "CycleTable", "CycleGas", "cylinder_cycle", "cached_cycle", "orifice_flow",
           "curtain_area", "wiebe"]
