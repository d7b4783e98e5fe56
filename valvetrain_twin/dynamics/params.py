"""Typed, validated valvetrain parameters (the ``valvetrains:`` section of a config file).

Two forms are accepted for each valve (``valvetrains.<valve>``):

* the **full geometry** (camshaft, follower, rocker, valve, spring(s), contact, seat, damping, gas):
  every model (``1dof``, ``2dof``, ``ohc``) can run from it; the reduced quantities of the paper's
  section 3.1 are derived from it (:mod:`valvetrain_twin.dynamics.derived`);
* a **reduced model** given directly (``reduced:`` with m_rv, k_r, k_rv, preload, damping, lash; the
  paper's Fig 2b): only the ``1dof`` model can run from it.

The cam side (lift law, rocker ratio, lash) comes from the ``events:`` section through
:func:`valvetrain_twin.cam.event.load_event`; the rocker ratio and lash are therefore not repeated
here. YAML keys carry their units (``_kg``, ``_n_per_mm``, ``_n_s_per_m``, ``_mm``, ``_bar``, ...);
everything is stored in SI. The keys, their limits, units and defaults are the tables of
:mod:`valvetrain_twin.dynamics.schema`: a bad value is reported by its YAML path and its allowed range,
and the dataclass defaults below are the schema's (one source).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from ..cam.event import load_event
from ..config import did_you_mean, get_section
from ..errors import ConfigError
from ..units import MM
from . import schema
from .schema import MIN_MASS_KG  # noqa: F401 - re-exported (the lightest moving body)

#: shear modulus of spring steel [Pa] (Wahl, "Mechanical Springs", 2nd ed. 1963: G ≈ 79.3 GPa)
G_SPRING_STEEL = 79.3e9
#: density of spring steel [kg/m^3]
RHO_STEEL = 7850.0


# ----------------------------------------------------------------------------------------------
# dataclasses (SI)
# ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Camshaft:
    """Camshaft section at the lobe: torsion (I1, k_t1) and bending (m1, k_b) compliance."""
    torsional_stiffness: float      # N·m/rad, section between drive and lobe
    inertia: float                  # I1, kg·m², lobe-side section inertia
    torsional_damping: float        # N·m·s/rad
    bending_stiffness: float        # N/m, lobe deflection along the follower line
    bending_mass: float             # m1, kg, modal mass of the shaft section
    bending_damping: float          # N·s/m


@dataclass(frozen=True)
class Rocker:
    """Rocker arm rotating about its shaft (φ2): I2 about the shaft axis, arm lengths, tip stiffness."""
    inertia: float                  # I2, kg·m² about the rocker shaft (roller/adjuster included)
    valve_arm: float                # l_v, m (cam arm l_c = l_v / rocker_ratio)
    stiffness: float                # N/m, bending stiffness of the rocker at the valve tip


@dataclass(frozen=True)
class Tappet:
    """Cam-in-block tappet (lifter): roller or flat-faced."""
    kind: str                       # "roller" | "flat"
    mass: float                     # kg
    width: float                    # m, contact length on the cam (roller width / flat face across the cam)
    roller_radius: float | None = None   # m (roller only)


@dataclass(frozen=True)
class Pushrod:
    """Pushrod between tappet and rocker: a steel tube (or rod) with ball ends.

    Axial stiffness k = E·A/L (a uniform bar); Euler buckling load P_cr = π²·E·I/(K·L)² (pinned-pinned
    column, K = 1 for ball-and-socket ends; Timoshenko & Gere, "Theory of Elastic Stability", 1961, §2.1),
    A = π(D² − d²)/4, I = π(D⁴ − d⁴)/64.
    """
    length: float                   # m
    outer_diameter: float           # m
    inner_diameter: float           # m (0 = solid)
    youngs_modulus: float           # Pa
    density: float                  # kg/m^3
    mass: float                     # kg
    end_fixity: float = 1.0         # Euler effective-length factor K
    damping: float = 0.0            # N·s/m across the pushrod

    @property
    def area(self) -> float:
        return math.pi / 4.0 * (self.outer_diameter ** 2 - self.inner_diameter ** 2)

    @property
    def second_moment(self) -> float:
        return math.pi / 64.0 * (self.outer_diameter ** 4 - self.inner_diameter ** 4)

    @property
    def stiffness(self) -> float:
        """Axial stiffness E·A/L [N/m]."""
        return self.youngs_modulus * self.area / self.length

    @property
    def euler_load(self) -> float:
        """Euler buckling load π²·E·I/(K·L)² [N]."""
        return math.pi ** 2 * self.youngs_modulus * self.second_moment / (self.end_fixity * self.length) ** 2


@dataclass(frozen=True)
class Crosshead:
    """Crosshead (valve bridge) opening ``valves`` (= 2) identical valves, pushed at its centre by the rocker."""
    mass: float                     # kg
    stiffness: float                # N/m, rocker pad against the two stem pads
    damping: float = 0.0            # N·s/m
    valves: int = 2


@dataclass(frozen=True)
class SpringSpec:
    """One helical valve spring (inner or outer of a nested pair)."""
    rate: float                     # N/m
    preload: float                  # N, installed (valve closed)
    free_length: float              # m
    solid_length: float             # m
    mass: float                     # kg, whole spring
    wire_diameter: float | None = None   # m
    mean_diameter: float | None = None   # m
    active_coils: float | None = None

    @property
    def installed_length(self) -> float:
        return self.free_length - self.preload / self.rate

    @property
    def solid_force(self) -> float:
        """Force at solid length [N] (preload + rate·(installed − solid))."""
        return self.rate * (self.free_length - self.solid_length)

    @property
    def surge_hz(self) -> float:
        """First surge frequency of the spring clamped at both ends, f_s = ½·sqrt(k/m) [Hz].

        Wahl, "Mechanical Springs" (1963), ch. 25: the helical spring between two fixed ends is a
        uniform rod with natural frequencies f_n = (n/2)·sqrt(k/m), k rate, m (active) spring mass.
        """
        return 0.5 * math.sqrt(self.rate / self.mass)


@dataclass(frozen=True)
class Gas:
    """Exhaust gas force on the valve head (acts to close the valve): F = (p_cyl − p_back)·A_head.

    ``pressure_at_opening`` is the cylinder pressure at exhaust valve opening (EVO): the angle where
    the kinematic valve lift leaves zero (the lash is taken up and the valve leaves its seat), which is
    ``open_delay`` cam rad after the start of the opening ramp (``ValveEvent.open_angle``); it is set
    by :func:`load_valvetrain` from :meth:`ValveEvent.valve_open_close` (about 22 cam deg = 45 crank
    deg for the DMU exhaust event, whose lash ramp is long). p_cyl(crank) rises smoothly (raised cosine
    over ``rise_crank``) to ``p_open`` at that angle and decays exponentially with crank angle constant
    ``blowdown_crank`` after it (blowdown); see :meth:`force`. # assumed shape (a cylinder-pressure
    trace can replace it later).
    """
    pressure_at_opening: float      # Pa, absolute, at EVO (valve leaves its seat)
    back_pressure: float            # Pa, absolute, exhaust port
    blowdown_crank: float           # rad crank, e-folding angle of the blowdown
    rise_crank: float               # rad crank, smooth rise ahead of the opening (expansion stroke)
    head_area: float                # m²
    open_delay: float = 0.0         # rad cam, from the event start (ramp start) to EVO (valve off its seat)
    model: str = "blowdown"         # the gas model (``valvetrains.<valve>.gas.model``)

    def force(self, theta, event_start: float) -> np.ndarray:
        """Gas force [N] (≥ 0, closing direction) at cam angles ``theta`` [rad].

        ``event_start`` is the cam angle [rad] where the event's opening ramp starts
        (``ValveEvent.open_angle``); the pressure is anchored at EVO = ``event_start + open_delay``,
        where F = (p_open − p_back)·A_head.
        """
        th = np.asarray(theta, dtype=float)
        evo = event_start + self.open_delay
        crank = 2.0 * np.mod(th - evo + math.pi, 2.0 * math.pi) - 2.0 * math.pi  # crank rad rel. to EVO
        dp = self.pressure_at_opening - self.back_pressure
        after = dp * np.exp(-np.clip(crank, 0.0, None) / self.blowdown_crank)
        r = np.clip((crank + self.rise_crank) / self.rise_crank, 0.0, 1.0)
        before = dp * 0.5 * (1.0 - np.cos(math.pi * r))
        return self.head_area * np.where(crank >= 0.0, after, before)


def evo_delay(event) -> float:
    """Cam angle [rad, 0 … 2π) from the start of the opening ramp to where the kinematic valve lift
    leaves zero (EVO: lash taken up, valve off its seat); 0 if the event never lifts the valve."""
    if hasattr(event, "valve_open_close"):
        vo = event.valve_open_close()[0]
    else:  # duck-typed events (tests): first angle after the event start with kinematic lift > 0
        th = event.open_angle + np.linspace(0.0, 2.0 * math.pi, 72001)
        up = np.nonzero(np.asarray(event.valve(th).lift) > 0.0)[0]
        vo = th[up[0]] if up.size else math.nan
    if not math.isfinite(vo):
        return 0.0
    return float(np.mod(vo - event.open_angle, 2.0 * math.pi))


@dataclass(frozen=True)
class Reduced:
    """The paper's reduced 1-DOF model (Fig 2b), valve-side quantities (SI)."""
    mass: float                     # m_rv, kg
    train_stiffness: float          # k_r, N/m
    spring_rate: float              # k_rv, N/m
    preload: float                  # N
    train_damping: float = schema.REDUCED.si_default("train_damping_n_s_per_m")    # N·s/m (b3, across k_r)
    spring_damping: float = schema.REDUCED.si_default("spring_damping_n_s_per_m")  # N·s/m (to ground)
    seat_stiffness: float = schema.REDUCED.si_default("seat_stiffness_n_per_mm")   # N/m
    seat_damping: float = schema.REDUCED.si_default("seat_damping_n_s_per_m")      # N·s/m
    spring_mass: float | None = schema.REDUCED.si_default("spring_mass_kg")        # kg (surge frequency only)


@dataclass(frozen=True)
class Valvetrain:
    """A validated valvetrain (one valve): the cam event plus either full geometry or a reduced model.

    Attributes are SI. ``event`` is the :class:`~valvetrain_twin.cam.event.ValveEvent` of the valve
    (rocker ratio and lash live there). Defaults are the schema's (:mod:`valvetrain_twin.dynamics.schema`);
    the 0.0 of a key the full geometry requires (valve mass, stem, contact and seat stiffness) means
    "not given": a reduced valvetrain (``reduced``) has none of them.
    """
    name: str
    event: Any
    reduced: Reduced | None = None
    camshaft: Camshaft | None = None
    follower_mass: float = schema.FOLLOWER.si_default("mass_kg")        # kg, moving with the cam-side end of the rocker
    rocker: Rocker | None = None
    valve_mass: float = 0.0         # kg
    retainer_mass: float = schema.VALVE.si_default("retainer_mass_kg")  # kg (retainer + keepers)
    stem_stiffness: float = 0.0     # N/m
    springs: tuple[SpringSpec, ...] = ()
    spring_damping_ratio: float = schema.VALVETRAIN.si_default("spring_damping_ratio")
    spring_elements: int = schema.VALVETRAIN.si_default("spring_elements")
    contact_stiffness: float = 0.0  # N/m, cam–follower (cam side)
    contact_damping: float = schema.CONTACT.si_default("damping_n_s_per_m")  # N·s/m
    train_damping: float = schema.TRAIN.si_default("damping_n_s_per_m")  # b3, N·s/m, across the rocker/stem
    seat_stiffness: float = 0.0     # N/m
    seat_damping: float = schema.SEAT.si_default("damping_n_s_per_m")   # N·s/m
    gas: Gas | None = None
    engine: dict = field(default_factory=dict)   # rated/idle/overspeed rpm if known
    source: str = ""
    tappet: Tappet | None = None    # cam-in-block train (the pushrod model)
    pushrod: Pushrod | None = None
    crosshead: Crosshead | None = None
    coil_bind: str = schema.VALVETRAIN.si_default("coil_bind")   # "stop" | "flag"
    coil_bind_stiffness: float = schema.VALVETRAIN.si_default("coil_bind_stiffness_n_per_mm")  # N/m, per valve
    coil_bind_damping: float = schema.VALVETRAIN.si_default("coil_bind_damping_n_s_per_m")     # N·s/m, per valve
    checks: dict = field(default_factory=dict)   # valvetrains.<v>.checks as given (YAML units), see dynamics.checks
    hertz_geometry: dict = field(default_factory=dict)   # contact.hertz in SI (width, cam_radius, follower_radius, E, nu)

    @property
    def rocker_ratio(self) -> float:
        return float(self.event.rocker_ratio)

    @property
    def lash(self) -> float:
        return float(self.event.lash)

    @property
    def is_reduced(self) -> bool:
        return self.reduced is not None

    @property
    def n_valves(self) -> int:
        """Valves the train opens: 2 through a crosshead, else 1 (``valve``/``springs``/``seat`` are per valve)."""
        return self.crosshead.valves if self.crosshead is not None else 1

    @property
    def coil_bind_lift(self) -> float:
        """Valve lift [m] at which the first spring of the set reaches its solid length (inf: not known)."""
        if not self.springs:
            return math.inf
        return min(s.installed_length - s.solid_length for s in self.springs)

    @property
    def spring_rate(self) -> float:
        return sum(s.rate for s in self.springs)

    @property
    def preload(self) -> float:
        return sum(s.preload for s in self.springs)

    @property
    def spring_mass(self) -> float:
        return sum(s.mass for s in self.springs)

    @property
    def gas_open_angle(self) -> float:
        """Cam angle [rad, mod 2π] at which the gas force equals (p_open − p_back)·A_head (EVO)."""
        if self.gas is None:
            return math.nan
        return float(np.mod(self.event.open_angle + self.gas.open_delay, 2.0 * math.pi))

    def replace(self, **kw) -> "Valvetrain":
        """A copy with fields replaced; a new ``event`` re-anchors the gas force at its EVO (and a
        whole-cycle gas force recomputes its cylinder table with the new lift)."""
        gas = kw.get("gas", self.gas)
        if "event" in kw and gas is not None:
            if hasattr(gas, "with_event"):
                gas = gas.with_event(kw["event"])
            kw["gas"] = replace(gas, open_delay=evo_delay(kw["event"]))
        return replace(self, **kw)


# ----------------------------------------------------------------------------------------------
# loading (the tables of valvetrain_twin.dynamics.schema)
# ----------------------------------------------------------------------------------------------
def hertz_line_stiffness(load: float, width: float, r1: float, r2: float, e1: float, e2: float,
                         nu1: float, nu2: float) -> float:
    """Linearised stiffness dF/dδ [N/m] of a Hertz line contact (two parallel cylinders) at ``load`` [N].

    Approach of the two cylinder axes (Johnson, "Contact Mechanics", 1985, §5.6 eq 5.39 form, as in
    Puttock & Thwaite 1969): δ = (2P/(π L))·Σ_i (1−ν_i²)/E_i·(ln(4 R_i / a) − ½) with the half width
    a = sqrt(4 P R/(π L E*)), 1/R = 1/R1 + 1/R2, 1/E* = Σ(1−ν_i²)/E_i. Differentiated numerically.
    A flat follower is r2 = inf (use a large radius).
    """
    estar = 1.0 / ((1 - nu1 ** 2) / e1 + (1 - nu2 ** 2) / e2)
    rr = 1.0 / (1.0 / r1 + 1.0 / r2)

    def delta(p):
        a = math.sqrt(4.0 * p * rr / (math.pi * width * estar))
        s = 0.0
        for ri, ei, ni in ((r1, e1, nu1), (r2, e2, nu2)):
            s += (1 - ni ** 2) / ei * (math.log(4.0 * ri / a) - 0.5)
        return 2.0 * p / (math.pi * width) * s

    dp = 1e-3 * load
    return 2 * dp / (delta(load + dp) - delta(load - dp))


def _spring(sec: Mapping, path: str) -> SpringSpec:
    S = schema.SPRING
    S.check_keys(sec, path)
    rate = S.read(sec, "rate_n_per_mm", path)
    free = S.read(sec, "free_length_mm", path)
    solid = S.read(sec, "solid_length_mm", path)
    fsolid = rate * (free - solid)
    preload = S.read(sec, "preload_n", path)
    if preload >= fsolid:
        raise ConfigError(f"{path}.preload_n = {preload:g} N is at or beyond the spring's solid force {fsolid:g} N "
                          f"(rate {rate / 1e3:g} N/mm x (free {free / MM:g} - solid {solid / MM:g} mm))",
                          "lower the preload or check rate_n_per_mm, free_length_mm, solid_length_mm",
                          path=f"{path}.preload_n")
    d = D = na = None
    if "wire_diameter_mm" in sec or "mean_diameter_mm" in sec or "active_coils" in sec:
        d = S.read(sec, "wire_diameter_mm", path)
        D = S.read(sec, "mean_diameter_mm", path)
        na = S.read(sec, "active_coils", path)
        k_wahl = G_SPRING_STEEL * d ** 4 / (8.0 * D ** 3 * na)
        if abs(k_wahl / rate - 1.0) > 0.15:
            raise ConfigError(f"{path}.rate_n_per_mm = {rate / 1e3:g} N/mm disagrees with the coil geometry: "
                              f"G d^4/(8 D^3 n_a) = {k_wahl / 1e3:.1f} N/mm (wire {d / MM:g} mm, mean diameter "
                              f"{D / MM:g} mm, {na:g} active coils, G = 79.3 GPa; Wahl)",
                              "correct the rate or the geometry (tolerance 15 %)", path=f"{path}.rate_n_per_mm")
    if "mass_kg" in sec:
        mass = S.read(sec, "mass_kg", path)
    elif d is not None and D is not None:
        nt = S.read(sec, "total_coils", path)
        mass = RHO_STEEL * (math.pi * d * d / 4.0) * (math.pi * D * nt)
    else:
        raise ConfigError(f"{path}.mass_kg: required value is missing (or give wire_diameter_mm, "
                          f"mean_diameter_mm and active_coils to compute it)", path=f"{path}.mass_kg")
    return SpringSpec(rate, preload, free, solid, mass, d, D, na)


def load_valvetrain(config: Mapping, valve: str = "exhaust", event=None) -> Valvetrain:
    """Load and check ``valvetrains.<valve>`` of ``config`` plus its cam event (``events.<valve>``).

    ``event`` may be given to use a ValveEvent built elsewhere (tests); otherwise
    :func:`valvetrain_twin.cam.event.load_event` builds it from the same config. Every value is checked
    against :mod:`valvetrain_twin.dynamics.schema`.
    Raises :class:`~valvetrain_twin.errors.ConfigError` naming the YAML path and allowed range.
    """
    vts = get_section(config, "valvetrains", "")
    if valve not in vts:
        raise ConfigError(f"valvetrains.{valve}: no such valvetrain{did_you_mean(valve, vts.keys())}",
                          f"defined: {', '.join(map(str, vts)) or 'none'}", path=f"valvetrains.{valve}")
    path = f"valvetrains.{valve}"
    sec = get_section(vts, valve, "valvetrains")
    if event is None:
        event = load_event(config, valve)
    eng_raw = config.get("engine")
    eng: Mapping = eng_raw if isinstance(eng_raw, Mapping) else {}
    engine = {k: schema.ENGINE.read(eng, k, "engine") for k in schema.ENGINE.keys() if k in eng}

    if "reduced" in sec:
        schema.REDUCED_VALVETRAIN.check_keys(sec, path)
        r = get_section(sec, "reduced", path)
        p = f"{path}.reduced"
        R = schema.REDUCED
        R.check_keys(r, p)
        lash = R.read(r, "lash_mm", p)
        if lash is not None and abs(lash - event.lash) > 1e-9:
            raise ConfigError(f"{p}.lash_mm = {lash / MM:g} mm differs from the cam event's lash "
                              f"{event.lash / MM:g} mm", "give the lash once, in events.<valve>.lash_mm",
                              path=f"{p}.lash_mm")
        red = Reduced(**R.load(r, p, keys=tuple(k for k in R.keys() if k != "lash_mm")))
        return Valvetrain(name=valve, event=event, reduced=red, engine=engine,
                          source=schema.REDUCED_VALVETRAIN.read(sec, "source", path))

    V = schema.VALVETRAIN
    V.check_keys(sec, path)
    cam = Camshaft(**schema.CAMSHAFT.load(get_section(sec, "camshaft", path), f"{path}.camshaft"))
    follower = schema.FOLLOWER.load(get_section(sec, "follower", path, required=False), f"{path}.follower")
    tappet, pushrod, crosshead = _cam_in_block(sec, path)
    if tappet is not None:
        if "follower" in sec:
            raise ConfigError(f"{path}.follower: give the moving mass once: with tappet and pushrod the "
                              f"follower mass is tappet.mass_kg + pushrod mass", "remove the follower section",
                              path=f"{path}.follower")
        follower = {"follower_mass": tappet.mass + (pushrod.mass if pushrod is not None else 0.0)}
    rocker = Rocker(**schema.ROCKER.load(get_section(sec, "rocker", path), f"{path}.rocker"))
    valve_part = schema.VALVE.load(get_section(sec, "valve", path), f"{path}.valve")
    springs_raw = sec["springs"]
    if isinstance(springs_raw, Mapping):
        springs_raw = [springs_raw]
    if not isinstance(springs_raw, list) or not 1 <= len(springs_raw) <= 2:
        raise ConfigError(f"{path}.springs: expected one spring (a mapping) or a nested pair (a list of two)",
                          path=f"{path}.springs")
    springs = tuple(_spring(s, f"{path}.springs.{i}") for i, s in enumerate(springs_raw))
    # coil bind at full valve lift
    lift = event.peak_valve_lift
    for i, s in enumerate(springs):
        if s.installed_length - lift <= s.solid_length:
            raise ConfigError(f"{path}.springs.{i}: spring goes solid at full valve lift "
                              f"(installed {s.installed_length / MM:.2f} mm − lift {lift / MM:.2f} mm ≤ solid "
                              f"{s.solid_length / MM:.2f} mm)", "lower the preload or lift, or lengthen the spring",
                              path=f"{path}.springs.{i}")
    top = {V.field(k).attr: V.read(sec, k, path) for k in ("spring_damping_ratio", "spring_elements", "coil_bind",
                                                           "coil_bind_stiffness_n_per_mm", "coil_bind_damping_n_s_per_m")}
    checks = {}
    if sec.get("checks") is not None:
        ck = get_section(sec, "checks", path)
        schema.CHECKS.check_keys(ck, f"{path}.checks")
        checks = {k: schema.CHECKS.read(ck, k, f"{path}.checks", si=False) for k in ck}
    ct = get_section(sec, "contact", path)
    pct = f"{path}.contact"
    C = schema.CONTACT
    C.check_keys(ct, pct)
    if "hertz" in ct:
        hz = get_section(ct, "hertz", pct)
        ph = f"{pct}.hertz"
        H = schema.HERTZ
        H.check_keys(hz, ph)
        e = H.read(hz, "youngs_modulus_gpa", ph)
        nu = H.read(hz, "poisson_ratio", ph)
        # cam-side load at the preload: the rocker multiplies the valve-side force by its ratio
        # (moment balance F_cam·l_c = F_valve·l_v, l_c = l_v/i; the models' contact_scale = i)
        # (and a crosshead carries the preloads of its valves)
        pre = sum(s.preload for s in springs) * event.rocker_ratio * (crosshead.valves if crosshead else 1)
        hgeo = {"width": H.read(hz, "width_mm", ph), "cam_radius": H.read(hz, "cam_radius_mm", ph),
                "follower_radius": H.read(hz, "follower_radius_mm", ph), "youngs_modulus": e, "poisson_ratio": nu}
        kc = hertz_line_stiffness(max(pre, 1.0), hgeo["width"], hgeo["cam_radius"], hgeo["follower_radius"],
                                  e, e, nu, nu)
    else:
        hgeo = {}
        kc = C.read(ct, "stiffness_n_per_mm", pct)
    contact = {"contact_stiffness": kc, "contact_damping": C.read(ct, "damping_n_s_per_m", pct),
               "hertz_geometry": hgeo}
    train = schema.TRAIN.load(get_section(sec, "train", path, required=False), f"{path}.train")
    seat = schema.SEAT.load(get_section(sec, "seat", path), f"{path}.seat")
    cylinder = load_cylinder(config)        # checked whenever present
    gas = None
    if sec.get("gas") is not None:
        gas = _gas(config, sec, path, valve, event, cylinder)
    return Valvetrain(name=valve, event=event, camshaft=cam, rocker=rocker, springs=springs, gas=gas,
                      engine=engine, source=V.read(sec, "source", path), tappet=tappet, pushrod=pushrod,
                      crosshead=crosshead, checks=checks,
                      **follower, **valve_part, **top, **contact, **train, **seat)


def _gas(config: Mapping, sec: Mapping, path: str, valve: str, event, cylinder):
    """``valvetrains.<valve>.gas``: the blow-down pulse (:class:`Gas`) or the whole-cycle force
    (:class:`~.cylinder.CycleGas`, its cylinder table computed here so that a bad cycle fails at load)."""
    pg = f"{path}.gas"
    g = get_section(sec, "gas", path)
    G = schema.GAS
    G.check_keys(g, pg)
    model = G.read(g, "model", pg)
    head_area = math.pi / 4.0 * G.read(g, "head_diameter_mm", pg) ** 2
    if model == "blowdown":
        return Gas(
            pressure_at_opening=G.read(g, "pressure_at_opening_bar", pg),
            back_pressure=G.read(g, "back_pressure_bar", pg),
            blowdown_crank=G.read(g, "blowdown_crank_deg", pg),
            rise_crank=G.read(g, "rise_crank_deg", pg),
            head_area=head_area,
            open_delay=evo_delay(event),
        )
    from .cylinder import CycleGas

    port = G.read(g, "port", pg)
    if port is None:
        if valve not in ("exhaust", "intake"):
            raise ConfigError(f"{pg}.port: required for the cycle gas model of the valvetrain {valve!r} "
                              f"(its name says no manifold)", "give port: exhaust or port: intake",
                              path=f"{pg}.port")
        port = valve
    if cylinder is None:
        raise ConfigError(f"{pg}.model = cycle needs the cylinder section (bore, rod, compression ratio, "
                          f"boost, peak pressure, valve diameters)", "add a cylinder: section (docs/gas_force.md) "
                          "or use model: blowdown", path="cylinder")
    other = "intake" if port == "exhaust" else "exhaust"
    evs_raw = config.get("events")
    evs: Mapping = evs_raw if isinstance(evs_raw, Mapping) else {}
    if other not in evs:
        raise ConfigError(f"{pg}.model = cycle needs events.{other} (the other valve's lift drives the "
                          f"cylinder's gas exchange)", f"add events.{other} or use model: blowdown",
                          path=f"events.{other}")
    ev_other = load_event(config, other)
    ex, inn = (event, ev_other) if port == "exhaust" else (ev_other, event)
    # the cylinder table is computed (or taken from the cache) here: a cycle that cannot run fails at load
    return CycleGas(cylinder=cylinder, port=port, head_area=head_area, exhaust_event=ex, intake_event=inn,
                    open_delay=evo_delay(event))


def load_cylinder(config: Mapping):
    """The ``cylinder:`` section as a :class:`~.cylinder.Cylinder` (SI), or None when absent; bore,
    stroke and speed default to ``engine.bore_mm``, ``engine.stroke_mm``, ``engine.rated_speed_rpm``."""
    if config.get("cylinder") is None:
        return None
    from ..units import RPM
    from .cylinder import Cylinder

    C = schema.CYLINDER
    c = get_section(config, "cylinder", "")
    C.check_keys(c, "cylinder")
    eng_raw = config.get("engine")
    eng: Mapping = eng_raw if isinstance(eng_raw, Mapping) else {}
    vals = {}
    for key, ekey in (("bore_mm", "bore_mm"), ("stroke_mm", "stroke_mm"), ("speed_rpm", "rated_speed_rpm")):
        if key in c:
            vals[key] = C.read(c, key, "cylinder")
        elif ekey in eng:          # the engine's value, checked against the cylinder key's limits
            vals[key] = C.read({key: eng[ekey]}, key, "cylinder")
        else:
            raise ConfigError(f"cylinder.{key}: required value is missing (and engine.{ekey} is not given)",
                              f"give cylinder.{key} or engine.{ekey}", path=f"cylinder.{key}")
    bore, stroke = vals["bore_mm"], vals["stroke_mm"]
    rod = C.read(c, "connecting_rod_mm", "cylinder")
    if rod <= 0.5 * stroke:
        raise ConfigError(f"cylinder.connecting_rod_mm = {rod / MM:g} mm is not longer than the crank radius "
                          f"{0.5 * stroke / MM:g} mm", "give the rod length centre to centre",
                          path="cylinder.connecting_rod_mm")

    def r(key):
        return C.read(c, key, "cylinder")

    return Cylinder(bore=bore, stroke=stroke, rod=rod, compression_ratio=r("compression_ratio"),
                    polytropic_index=r("polytropic_index"), gamma=r("gamma"),
                    gas_constant=r("gas_constant_j_per_kg_k"), intake_pressure=r("intake_pressure_bar"),
                    intake_temperature=r("intake_temperature_k"), exhaust_pressure=r("exhaust_pressure_bar"),
                    exhaust_temperature=r("exhaust_temperature_k"), peak_pressure=r("peak_pressure_bar"),
                    combustion_start=r("combustion_start_crank_deg"),
                    combustion_duration=r("combustion_duration_crank_deg"), wiebe_a=r("wiebe_a"),
                    wiebe_m=r("wiebe_m"), discharge_coefficient=r("discharge_coefficient"),
                    intake_valves=r("intake_valves"), intake_valve_diameter=r("intake_valve_diameter_mm"),
                    exhaust_valves=r("exhaust_valves"), exhaust_valve_diameter=r("exhaust_valve_diameter_mm"),
                    speed=vals["speed_rpm"] * RPM)


def _cam_in_block(sec: Mapping, path: str) -> tuple[Tappet | None, Pushrod | None, Crosshead | None]:
    """The tappet, pushrod and crosshead sections (all optional; a pushrod needs its tappet)."""
    tappet = pushrod = crosshead = None
    if sec.get("tappet") is not None:
        pt = f"{path}.tappet"
        t = get_section(sec, "tappet", path)
        T = schema.TAPPET
        T.check_keys(t, pt)
        kind = T.read(t, "type", pt)
        rr = None
        if kind == "roller":
            if "roller_radius_mm" not in t:
                raise ConfigError(f"{pt}.roller_radius_mm: required value is missing (a roller tappet)",
                                  path=f"{pt}.roller_radius_mm")
            rr = T.read(t, "roller_radius_mm", pt)
        elif "roller_radius_mm" in t:
            raise ConfigError(f"{pt}.roller_radius_mm: a flat tappet has no roller", "remove the key or set "
                              "type: roller", path=f"{pt}.roller_radius_mm")
        tappet = Tappet(kind, T.read(t, "mass_kg", pt), T.read(t, "width_mm", pt), rr)
    if sec.get("pushrod") is not None:
        pp = f"{path}.pushrod"
        if tappet is None:
            raise ConfigError(f"{pp}: a pushrod needs its tappet (valvetrains.<valve>.tappet)", path=f"{path}.tappet")
        P = schema.PUSHROD
        v = P.load(get_section(sec, "pushrod", path), pp, keys=tuple(k for k in P.keys() if k != "mass_kg"))
        area = math.pi / 4.0 * (v["outer_diameter"] ** 2 - v["inner_diameter"] ** 2)
        mass = P.read(sec["pushrod"], "mass_kg", pp)
        if mass is None:
            mass = v["density"] * area * v["length"]
        pushrod = Pushrod(mass=mass, **v)
    if sec.get("crosshead") is not None:
        pc = f"{path}.crosshead"
        crosshead = Crosshead(**schema.CROSSHEAD.load(get_section(sec, "crosshead", path), pc))
    return tappet, pushrod, crosshead
