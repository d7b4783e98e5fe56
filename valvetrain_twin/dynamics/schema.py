"""Schema of the ``valvetrains:`` and ``engine:`` sections (dynamics layer).

One :class:`~valvetrain_twin.schema.Field` per YAML key, with its unit (the key's suffix), limits,
default and description. :func:`valvetrain_twin.dynamics.params.load_valvetrain` validates with these
tables, the dataclass defaults of :mod:`valvetrain_twin.dynamics.params` come from them, sim_node's
typed parameters take their ranges from them (``vt_params.py``) and ``docs/config_schema.md`` is
generated from them (:func:`reference`).
``scale`` converts the YAML value to SI. Source of the quantities: the paper's Figs 2a/2b and §3.1
(reduced model), Wahl, "Mechanical Springs" (1963) for the springs, Johnson, "Contact Mechanics"
(1985) §5.6 for the Hertz line contact.
"""

from __future__ import annotations

from ..cam import schema as cam_schema
from ..schema import Derived, Field, Section, markdown
from ..units import BAR, DEG, MM

#: the lightest moving body a valvetrain may have [kg] (0.1 g: a valve keeper weighs ~1 g); a mass
#: of 1e-30 kg was accepted and is a typo or a unit mix-up (issue 11 §8)
MIN_MASS_KG = 1e-4
#: physical bound of any engine speed in a config [rpm] (as config.MAX_ENGINE_RPM)
MAX_RPM = 20000.0

N_PER_MM = 1e3          # N/m per N/mm
GPA = 1e9               # Pa per GPa


def _stiff(key="stiffness_n_per_mm", hi=1e8, attr="", what="", **kw) -> Field:
    return Field(key, "N/mm", lo=0.0, lo_open=True, hi=hi, scale=N_PER_MM, attr=attr, description=what, **kw)


def _damp(key="damping_n_s_per_m", attr="", what="", default=0.0) -> Field:
    return Field(key, "N*s/m", lo=0.0, hi=1e6, default=default, attr=attr, description=what)


DESCRIPTION = Field("description", kind="text", default="", description="free text (shown in reports)")
SOURCE = Field("source", kind="text", default="", description="where the numbers come from")

ENGINE = Section("engine", "engine", tuple(
    Field(k, "rpm", lo=0.0, lo_open=True, hi=MAX_RPM, default=None, description=d) for k, d in (
        ("rated_speed_rpm", "rated engine speed (reports, derived δ_d)"),
        ("idle_speed_rpm", "low idle speed (reports, derived δ_d)"),
        ("overspeed_rpm", "overspeed trip (reports; twice it bounds a commanded speed)"))),
    description="Engine speeds read by the valvetrain loader; the section's other keys (name, bore_mm, "
                "firing_order, ...) are descriptive and not checked.", open=True)

CAMSHAFT = Section("camshaft", "valvetrains.<valve>.camshaft", (
    Field("torsional_stiffness_n_m_per_rad", "N*m/rad", lo=0.0, lo_open=True, hi=1e9, attr="torsional_stiffness",
          description="torsion of the shaft between drive and lobe"),
    Field("inertia_kg_m2", "kg*m^2", lo=0.0, lo_open=True, hi=10.0, attr="inertia",
          description="I1, lobe-side section inertia"),
    Field("torsional_damping_n_m_s_per_rad", "N*m*s/rad", lo=0.0, hi=1e6, default=0.0, attr="torsional_damping",
          description="torsional damping"),
    _stiff("bending_stiffness_n_per_mm", attr="bending_stiffness", what="lobe deflection along the follower line"),
    Field("bending_mass_kg", "kg", lo=MIN_MASS_KG, hi=100.0, attr="bending_mass",
          description="m1, modal mass of the shaft span"),
    _damp("bending_damping_n_s_per_m", attr="bending_damping", what="bending damping"),
), description="Camshaft section at the lobe (paper Fig 2a: I1, k_t1, m1).")

FOLLOWER = Section("follower", "valvetrains.<valve>.follower", (
    Field("mass_kg", "kg", lo=0.0, hi=10.0, default=0.0, attr="follower_mass",
          description="mass moving with the cam-side end of the rocker (tappet, pushrod)"),
), description="Cam follower (optional).", optional=True)

ROCKER = Section("rocker", "valvetrains.<valve>.rocker", (
    Field("inertia_kg_m2", "kg*m^2", lo=0.0, lo_open=True, hi=1.0, attr="inertia",
          description="I2 about the rocker shaft (roller/adjuster included)"),
    Field("valve_arm_mm", "mm", lo=0.0, lo_open=True, hi=500.0, scale=MM, attr="valve_arm",
          description="l_v (cam arm = l_v / rocker_ratio of the event)"),
    _stiff(attr="stiffness", what="bending stiffness of the rocker at the valve tip"),
), description="Rocker arm (φ2); its ratio and the lash are the event's (`events.<valve>`).")

VALVE = Section("valve", "valvetrains.<valve>.valve", (
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=20.0, attr="valve_mass", description="valve"),
    Field("retainer_mass_kg", "kg", lo=0.0, hi=5.0, default=0.0, attr="retainer_mass",
          description="spring retainer + keepers"),
    _stiff("stem_stiffness_n_per_mm", attr="stem_stiffness", what="axial stiffness of the stem (E·A/L)"),
    Field("head_diameter_mm", "mm", default=None, read=False,
          description="valve head diameter (the gas force uses gas.head_diameter_mm)"),
), description="Valve.")

_GEOMETRY = "any of wire_diameter_mm, mean_diameter_mm, active_coils is given"
SPRING = Section("springs", "valvetrains.<valve>.springs", (
    Field("rate_n_per_mm", "N/mm", lo=0.0, lo_open=True, hi=1000.0, scale=N_PER_MM, attr="rate",
          description="spring rate (Wahl)", extra="within 15 % of G d^4/(8 D^3 n_a) when the coil geometry is given"),
    Field("preload_n", "N", lo=0.0, attr="preload", description="installed force (valve closed)",
          extra="below the spring's solid force rate_n_per_mm x (free_length_mm - solid_length_mm), "
                "and no coil bind at full valve lift"),
    Field("free_length_mm", "mm", lo=0.0, lo_open=True, hi=500.0, scale=MM, attr="free_length",
          description="free length"),
    Field("solid_length_mm", "mm", lo=0.0, lo_open=True, hi_key="free_length_mm", hi_open=True, scale=MM,
          attr="solid_length", description="solid length"),
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=5.0, attr="mass", when="the coil geometry is not given",
          description="spring mass (surge, m_rv); computed from the coil geometry when not given"),
    Field("wire_diameter_mm", "mm", lo=0.0, lo_open=True, hi=30.0, scale=MM, attr="wire_diameter", when=_GEOMETRY,
          description="wire diameter d"),
    Field("mean_diameter_mm", "mm", lo_key="wire_diameter_mm", lo_open=True, hi=200.0, scale=MM,
          attr="mean_diameter", when=_GEOMETRY, description="mean coil diameter D"),
    Field("active_coils", "", lo=0.5, hi=100.0, attr="active_coils", when=_GEOMETRY,
          description="active coils n_a"),
    Field("total_coils", "", lo_key="active_coils", hi=110.0,
          default=Derived("active_coils + 2", lambda v: v["active_coils"] + 2.0),
          description="total coils (spring mass from the geometry)"),
), description="One helical spring, or a list of two (a nested pair in parallel).", many=True)

HERTZ = Section("hertz", "valvetrains.<valve>.contact.hertz", (
    Field("width_mm", "mm", lo=0.0, lo_open=True, hi=200.0, scale=MM, description="contact (roller) width"),
    Field("cam_radius_mm", "mm", lo=0.0, lo_open=True, hi=1e4, scale=MM, description="cam radius (base circle)"),
    Field("follower_radius_mm", "mm", lo=0.0, lo_open=True, hi=1e6, scale=MM,
          description="roller radius (a flat follower: a large radius)"),
    Field("youngs_modulus_gpa", "GPa", lo=1.0, hi=1000.0, default=206.0, scale=GPA,
          description="Young's modulus of both bodies (steel 206 GPa)"),
    Field("poisson_ratio", "", lo=0.0, hi=0.5, hi_open=True, default=0.3, description="Poisson's ratio of both bodies"),
), description="Hertz line contact (Johnson 1985 §5.6), linearised at the cam-side preload; replaces "
               "contact.stiffness_n_per_mm.", optional=True)

CONTACT = Section("contact", "valvetrains.<valve>.contact", (
    _stiff(attr="contact_stiffness", what="cam-follower contact stiffness", when="contact.hertz is not given"),
    _damp(attr="contact_damping", what="contact damping (oil film)"),
    HERTZ,
), description="Cam-follower contact (cam side).")

TRAIN = Section("train", "valvetrains.<valve>.train", (
    _damp(attr="train_damping", what="b3, across the rocker tip and stem (valve side)"),
), description="Train damping (optional).", optional=True)

SEAT = Section("seat", "valvetrains.<valve>.seat", (
    _stiff(attr="seat_stiffness", what="valve seat stiffness"),
    _damp(attr="seat_damping", what="seat damping"),
), description="Valve seat.")

#: gas-force models of ``valvetrains.<valve>.gas.model``
GAS_MODELS = ("blowdown", "cycle")
_BLOWDOWN = "model is blowdown"

GAS = Section("gas", "valvetrains.<valve>.gas", (
    Field("model", kind="choice", choices=GAS_MODELS, default="blowdown",
          description="blowdown: the assumed pulse around EVO below (raised-cosine rise, exponential decay; "
                      "the exhaust valve only); cycle: the whole-cycle cylinder pressure of the `cylinder` "
                      "section (docs/gas_force.md), exhaust or intake valve"),
    Field("port", kind="choice", choices=("exhaust", "intake"), default=None,
          description="cycle model: the manifold the valve opens into (not given: the valvetrain's name when "
                      "it is exhaust or intake)"),
    Field("pressure_at_opening_bar", "bar", lo_key="back_pressure_bar", hi=300.0, scale=BAR,
          attr="pressure_at_opening", when=_BLOWDOWN,
          description="blowdown: cylinder pressure (absolute) at EVO, the valve leaving its seat (the cycle "
                      "model does not read it)"),
    Field("back_pressure_bar", "bar", lo=0.0, hi=50.0, default=1.0, scale=BAR, attr="back_pressure",
          description="blowdown: exhaust port pressure (absolute); the cycle model uses "
                      "cylinder.exhaust_pressure_bar / intake_pressure_bar"),
    Field("blowdown_crank_deg", "deg", lo=0.0, lo_open=True, hi=360.0, default=25.0, scale=DEG, attr="blowdown_crank",
          description="blowdown: crank angle e-folding of the blowdown after EVO"),
    Field("rise_crank_deg", "deg", lo=0.0, lo_open=True, hi=360.0, default=90.0, scale=DEG, attr="rise_crank",
          description="blowdown: crank angle of the smooth pressure rise ahead of EVO"),
    Field("head_diameter_mm", "mm", lo=0.0, lo_open=True, hi=300.0, scale=MM,
          description="valve head diameter (the gas acts on its area)"),
), description="Gas force on the valve head (optional): F = (p_cyl − p_port)·A_head, positive closing "
               "(toward the seat).", optional=True)

CYLINDER = Section("cylinder", "cylinder", (
    Field("bore_mm", "mm", lo=1.0, hi=2000.0, scale=MM, default=Derived("engine.bore_mm"),
          description="cylinder bore B"),
    Field("stroke_mm", "mm", lo=1.0, hi=4000.0, scale=MM, default=Derived("engine.stroke_mm"),
          description="piston stroke S (crank radius S/2)"),
    Field("connecting_rod_mm", "mm", lo=1.0, hi=10000.0, scale=MM,
          description="connecting rod length l, centre to centre (must exceed S/2; l/(S/2) is 3-4 for "
                      "heavy-duty diesels, Heywood §2.2)"),
    Field("compression_ratio", "", lo=1.0, lo_open=True, hi=40.0, description="compression ratio r_c"),
    Field("polytropic_index", "", lo=1.0, lo_open=True, hi=1.7, default=1.35,
          description="n of the closed phase, p·V^n = const motored (1.3-1.35 with heat loss, Heywood §9.2)"),
    Field("gamma", "", lo=1.0, lo_open=True, hi=1.7, default=1.35,
          description="ratio of specific heats of the gas exchange (the isentropic discharge)"),
    Field("gas_constant_j_per_kg_k", "J/(kg*K)", lo=100.0, hi=1000.0, default=287.0,
          description="specific gas constant R (air and burned gas ~287)"),
    Field("intake_pressure_bar", "bar", lo=0.0, lo_open=True, hi=20.0, scale=BAR,
          description="intake manifold pressure (absolute, boost) at the load point"),
    Field("intake_temperature_k", "K", lo=150.0, hi=1000.0, default=320.0,
          description="intake manifold temperature (after the charge-air cooler)"),
    Field("exhaust_pressure_bar", "bar", lo=0.0, lo_open=True, hi=20.0, scale=BAR,
          description="exhaust manifold pressure (absolute, before the turbine)"),
    Field("exhaust_temperature_k", "K", lo=150.0, hi=2000.0, default=800.0,
          description="exhaust manifold temperature (gas flowing back into the cylinder)"),
    Field("peak_pressure_bar", "bar", lo=0.0, lo_open=True, hi=400.0, scale=BAR,
          description="peak cylinder pressure of the cycle; the Wiebe heat release is scaled to reach it "
                      "(must exceed the motored peak)"),
    Field("combustion_start_crank_deg", "deg", lo=-90.0, hi=90.0, scale=DEG,
          description="start of the heat release, crank deg from firing TDC (negative: before TDC)"),
    Field("combustion_duration_crank_deg", "deg", lo=0.0, lo_open=True, hi=180.0, scale=DEG,
          description="Wiebe burn duration (the closed phase must contain start + duration)"),
    Field("wiebe_a", "", lo=0.0, lo_open=True, hi=20.0, default=5.0,
          description="Wiebe efficiency parameter a (x_b = 1 - e^-a at the end; Heywood eq 9.23)"),
    Field("wiebe_m", "", lo=0.0, hi=10.0, default=1.0, description="Wiebe form factor m"),
    Field("discharge_coefficient", "", lo=0.0, lo_open=True, hi=1.0, default=0.6,
          description="C_D of the valve curtain area π·d·L (Heywood §6.3.2: 0.6-0.7 at low lift)"),
    Field("exhaust_valves", "", lo=1, hi=4, default=2, kind="int", description="exhaust valves of the cylinder"),
    Field("exhaust_valve_diameter_mm", "mm", lo=0.0, lo_open=True, hi=300.0, scale=MM,
          description="exhaust valve (inner seat) diameter d of the curtain area"),
    Field("intake_valves", "", lo=1, hi=4, default=2, kind="int", description="intake valves of the cylinder"),
    Field("intake_valve_diameter_mm", "mm", lo=0.0, lo_open=True, hi=300.0, scale=MM,
          description="intake valve (inner seat) diameter d of the curtain area"),
    Field("speed_rpm", "rpm", lo=0.0, lo_open=True, hi=MAX_RPM, default=Derived("engine.rated_speed_rpm"),
          description="engine speed of the load point (the blow-down's time scale); the table is used at "
                      "every speed"),
), description="Cylinder of the whole-cycle gas force (`gas.model: cycle`, docs/gas_force.md): one load point, "
               "read by every valvetrain whose gas model is cycle; checked whenever present. The lifts are "
               "those of `events.exhaust` and `events.intake`.", optional=True)

#: follower types of a cam-in-block tappet (and of the Hertz design check)
FOLLOWER_TYPES = ("roller", "flat")

TAPPET = Section("tappet", "valvetrains.<valve>.tappet", (
    Field("type", kind="choice", choices=FOLLOWER_TYPES, default="roller", attr="kind",
          description="roller tappet (line contact on the roller) or flat-faced tappet (line contact across the face)"),
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=10.0, attr="mass", description="tappet (with its roller and pin)"),
    Field("roller_radius_mm", "mm", lo=0.0, lo_open=True, hi=200.0, scale=MM, attr="roller_radius",
          when="type is roller", description="roller outer radius"),
    Field("width_mm", "mm", lo=0.0, lo_open=True, hi=200.0, scale=MM, attr="width",
          description="contact length on the cam: roller width, or the cam width a flat face covers"),
), description="Cam-in-block tappet (the `pushrod` model; also the follower of the Hertz design check). "
               "Its mass replaces `follower.mass_kg` for the other models (tappet + pushrod).", optional=True)

PUSHROD = Section("pushrod", "valvetrains.<valve>.pushrod", (
    Field("length_mm", "mm", lo=0.0, lo_open=True, hi=2000.0, scale=MM, attr="length",
          description="length between the ball ends (the Euler column length)"),
    Field("outer_diameter_mm", "mm", lo=0.0, lo_open=True, hi=100.0, scale=MM, attr="outer_diameter",
          description="tube outer diameter"),
    Field("inner_diameter_mm", "mm", lo=0.0, hi_key="outer_diameter_mm", hi_open=True, default=0.0, scale=MM,
          attr="inner_diameter", description="tube bore (0: a solid rod)"),
    Field("youngs_modulus_gpa", "GPa", lo=1.0, hi=1000.0, default=206.0, scale=GPA, attr="youngs_modulus",
          description="Young's modulus (steel 206 GPa)"),
    Field("density_kg_m3", "kg/m^3", lo=100.0, hi=25000.0, default=7850.0, attr="density",
          description="density (the mass when mass_kg is not given)"),
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=10.0, default=None, attr="mass",
          description="pushrod mass (ball ends included); not given: density x area x length"),
    Field("end_fixity", "", lo=0.5, hi=2.0, default=1.0, attr="end_fixity",
          description="Euler effective-length factor K (ball-and-socket ends: pinned-pinned, K = 1)"),
    _damp(attr="damping", what="axial damping across the pushrod (Kelvin-Voigt)"),
), description="Pushrod (the `pushrod` model): axial stiffness E·A/L, mass lumped half at each end, Euler "
               "buckling load π²EI/(K·L)² as a derived check.", optional=True)

CROSSHEAD = Section("crosshead", "valvetrains.<valve>.crosshead", (
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=10.0, attr="mass", description="crosshead (valve bridge)"),
    _stiff(attr="stiffness", what="bending of the bridge: rocker pad against the two stem pads"),
    _damp(attr="damping", what="damping across the bridge and the two stems (Kelvin-Voigt)"),
    Field("valves", "", lo=2, hi=2, default=2, kind="int", attr="valves",
          description="valves the bridge opens (two identical valves, symmetric: they move as one)"),
), description="Crosshead (valve bridge) opening two identical valves (the `pushrod` model); `valve`, "
               "`springs`, `seat` and `gas` then describe ONE of the two valves.", optional=True)

_COIL_BIND = (
    Field("coil_bind", kind="choice", choices=("stop", "flag"), default="stop", attr="coil_bind",
          description="stop: a unilateral contact at the spring's solid length in every full-geometry model; "
                      "flag: no stop, a lift beyond the solid length is only reported (the 1dof model then "
                      "keeps its 2-contact kernel, ~2x faster)"),
    _stiff("coil_bind_stiffness_n_per_mm", hi=1e8, attr="coil_bind_stiffness", default=2.0e5,
           what="stop at the spring's solid length (coils closed): stiffness of the solid stack, per valve"),
    _damp("coil_bind_damping_n_s_per_m", attr="coil_bind_damping", default=2000.0,
          what="damping of the coil-bind stop"),
)

CHECKS = Section("checks", "valvetrains.<valve>.checks", (
    Field("follower", kind="choice", choices=FOLLOWER_TYPES, default=None,
          description="follower of the Hertz check (not given: tappet.type, else roller)"),
    Field("cam_base_radius_mm", "mm", lo=0.0, lo_open=True, hi=1e4, scale=MM, default=None,
          description="cam base-circle radius (not given: contact.hertz.cam_radius_mm)"),
    Field("follower_radius_mm", "mm", lo=0.0, lo_open=True, hi=1e4, scale=MM, default=None,
          description="roller radius (not given: tappet.roller_radius_mm, else contact.hertz.follower_radius_mm)"),
    Field("contact_width_mm", "mm", lo=0.0, lo_open=True, hi=200.0, scale=MM, default=None,
          description="contact length (not given: tappet.width_mm, else contact.hertz.width_mm)"),
    Field("youngs_modulus_gpa", "GPa", lo=1.0, hi=1000.0, default=206.0, scale=GPA,
          description="Young's modulus of cam and follower"),
    Field("poisson_ratio", "", lo=0.0, hi=0.5, hi_open=True, default=0.3, description="Poisson's ratio of both"),
    Field("hertz_stress_limit_mpa", "MPa", lo=0.0, lo_open=True, hi=1e4, default=1800.0, scale=1e6,
          description="allowed peak Hertz contact pressure"),
    Field("spring_tensile_strength_mpa", "MPa", lo=0.0, lo_open=True, hi=5000.0, default=1700.0, scale=1e6,
          description="wire ultimate tensile strength S_ut (Cr-Si valve spring wire ~1700 MPa at 5 mm)"),
    Field("spring_shear_yield_fraction", "", lo=0.1, hi=1.0, default=0.5,
          description="torsional yield S_sy / S_ut (the limit of the Wahl-corrected shear stress)"),
    Field("spring_endurance_amplitude_mpa", "MPa", lo=0.0, lo_open=True, hi=2000.0, default=398.0, scale=1e6,
          description="Zimmerli endurance point, amplitude S_sa (shot-peened: 398 MPa)"),
    Field("spring_endurance_mean_mpa", "MPa", lo=0.0, lo_open=True, hi=3000.0, default=534.0, scale=1e6,
          description="Zimmerli endurance point, mean S_sm (shot-peened: 534 MPa)"),
    Field("spring_fatigue_safety_min", "", lo=0.5, hi=10.0, default=1.2,
          description="least Goodman fatigue safety factor"),
    Field("coil_bind_margin_min_mm", "mm", lo=0.0, hi=50.0, default=1.0, scale=MM,
          description="least clearance to the solid length at the highest lift"),
    Field("seating_velocity_limit_m_s", "m/s", lo=0.0, lo_open=True, hi=10.0, default=0.5,
          description="highest valve seating velocity"),
    Field("min_contact_force_n", "N", lo=0.0, hi=1e5, default=50.0,
          description="least cam contact force while the valve is open"),
    Field("pushrod_buckling_safety_min", "", lo=1.0, hi=100.0, default=3.0,
          description="least Euler buckling load / peak pushrod load"),
), description="Limits of the design checks (`valvetrain_twin.dynamics.checks`, `simulate --json` key "
               "`checks`) and the cam-follower geometry of the Hertz check (optional; every default is assumed).",
   optional=True)

VALVETRAIN = Section("<valve>", "valvetrains.<valve>", (
    DESCRIPTION, SOURCE, CAMSHAFT, FOLLOWER, TAPPET, PUSHROD, ROCKER, CROSSHEAD, VALVE, SPRING,
    Field("spring_damping_ratio", "", lo=0.0, hi=1.0, default=0.03, attr="spring_damping_ratio",
          description="damping ratio of the spring's surge mode (steel springs: a few %)"),
    Field("spring_elements", "", lo=1, hi=64, default=8, kind="int", attr="spring_elements",
          description="masses of the spring chain in the ohc and pushrod models"),
    *_COIL_BIND,
    CONTACT, TRAIN, SEAT, GAS, CHECKS,
), description="Full geometry (every model runs from it); the reduced form is `valvetrains.<valve>.reduced` below.",
   title="full geometry")

REDUCED = Section("reduced", "valvetrains.<valve>.reduced", (
    Field("mass_kg", "kg", lo=MIN_MASS_KG, hi=50.0, attr="mass", description="m_rv (paper eqs 3-4)"),
    _stiff("train_stiffness_n_per_mm", hi=1e7, attr="train_stiffness", what="k_r (eqs 5-7)"),
    _stiff("spring_rate_n_per_mm", hi=1e4, attr="spring_rate", what="k_rv, the spring rate (eq 7)"),
    Field("preload_n", "N", lo=0.0, hi=1e5, attr="preload", description="spring preload"),
    _damp("train_damping_n_s_per_m", attr="train_damping", what="b3, across k_r"),
    _damp("spring_damping_n_s_per_m", attr="spring_damping", what="spring damping (to ground)"),
    Field("seat_stiffness_n_per_mm", "N/mm", lo=0.0, lo_open=True, hi=1e7, default=2.0e5, scale=N_PER_MM,
          attr="seat_stiffness", description="valve seat stiffness"),
    _damp("seat_damping_n_s_per_m", attr="seat_damping", what="seat damping"),
    Field("spring_mass_kg", "kg", lo=MIN_MASS_KG, hi=5.0, default=None, attr="spring_mass",
          description="spring mass (for the surge frequency only)"),
    Field("lash_mm", "mm", lo=0.0, hi=5.0, default=None, scale=MM,
          description="must equal events.<valve>.lash_mm when given (the lash is the event's)"),
), description="The paper's reduced 1-DOF model (Fig 2b), valve-side quantities; only the 1dof model runs from it.")

REDUCED_VALVETRAIN = Section("<valve>", "valvetrains.<valve>", (REDUCED, DESCRIPTION, SOURCE),
                             description="Reduced form (`reduced:` given).")

#: every valvetrain section form, for docs and ROS descriptors
SECTIONS = (VALVETRAIN, REDUCED_VALVETRAIN)

INTRO = """\
Generated from the schema tables (`valvetrain_twin/cam/schema.py`, `valvetrain_twin/dynamics/schema.py`)
by `python -c "from valvetrain_twin.dynamics.schema import reference; print(reference(), end='')" > docs/config_schema.md`;
`test/test_schema.py` keeps it equal. Keys carry their unit; values are converted to SI on load. A value outside its limits is refused
with one line naming the YAML path, the value and the limit. sim_node's typed parameters
(`ros2 param describe`) show the same limits."""


def reference() -> str:
    """docs/config_schema.md: every section of a config's ``engine:``, ``events:`` and ``valvetrains:``."""
    return markdown((ENGINE, cam_schema.EVENT, cam_schema.TABLE_EVENT, VALVETRAIN, REDUCED, CYLINDER),
                    title="Config schema reference", intro=INTRO)
