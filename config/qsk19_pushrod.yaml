# valvetrain_twin: the cam-in-block (pushrod) exhaust valvetrain of a QSK19-class DMU railcar engine.
#
# The engine of config/dmu_engine.yaml (Cummins QSK19-R class, 6 cylinders in line, 4 valves per
# cylinder, camshaft in the block): the exhaust cam drives a roller tappet, a tubular pushrod and a
# rocker lever whose adjusting screw pushes a crosshead (valve bridge) that opens the cylinder's two
# exhaust valves; the intake train is the same with the intake valve and event (config/camshaft/
# qsk19_pushrod.yaml runs all 12 on one camshaft). Run it with `valvetrain-twin simulate --config config/qsk19_pushrod.yaml --model pushrod
# --rpm 2100`. No published data of this engine's valvetrain exist: EVERY value below the event is
# marked `# assumed` (typical of a 15-19 L heavy-duty pushrod diesel; the reasoning is in the comment).
# The cam event is the exhaust event of config/dmu_engine.yaml, unchanged. The model and its
# assumptions (two identical valves that move as one, lash lumped at the cam contact): docs/pushrod.md.
#
# Conventions as config/dmu_engine.yaml: cam angle = crank angle / 2; crank 0 deg = firing TDC; cam
# lift at the tappet; valve lift = rocker_ratio * cam lift - lash.

engine:
  name: "QSK19-R class DMU railcar engine (representative)"
  cylinders: 6                    # Cummins 2014 (6-cylinder, 19 L)
  strokes: 4                      # four-stroke diesel
  bore_mm: 159.0                  # assumed: 6 x pi/4 * 159^2 * 159 mm^3 = 18.9 L, consistent with "19-liter"
  stroke_mm: 159.0                # assumed (see bore_mm)
  rated_power_kw: 567.0           # Cummins 2014 (760 hp / 567 kW rating)
  rated_speed_rpm: 2100.0         # assumed: high-speed railcar diesels of this class are rated 1800-2100 rpm
  idle_speed_rpm: 700.0           # assumed: typical low idle 600-800 rpm
  overspeed_rpm: 2300.0           # assumed: overspeed trip about 10 % above rated speed
  firing_order: [1, 5, 3, 6, 2, 4]  # assumed: the usual firing order of an in-line six

events:
  # the intake and exhaust events of config/dmu_engine.yaml, unchanged
  intake:
    description: "intake valve, modified-trapezoidal rise, cycloidal return"
    open_crank_deg: 310.0         # assumed: start of the opening ramp (cam leaves the base circle)
    rocker_ratio: 1.5             # assumed: typical rocker ratio of a pushrod heavy-duty diesel (1.4-1.7)
    lash_mm: 0.36                 # assumed: typical heavy-duty diesel intake valve lash (0.3-0.4 mm)
    opening_ramp:
      law: constant-velocity
      end: carry                  # ramp velocity carried into the rise (no deceleration at low lift)
      height_mm: 0.33             # assumed: > lash / rocker_ratio = 0.24 mm; the valve opens 12 cam deg into the ramp
      angle_cam_deg: 16.0         # assumed: velocity 0.33 / (16 (1 - 0.2/2)) = 0.0229 mm/deg at the cam
      blend_fraction: 0.2         # assumed: the velocity blend 0 -> V takes 1/5 of the ramp
    rise:
      law: modified-trapezoidal
      lift_mm: 10.62              # assumed: gives 1.5 * (0.33 + 10.62) - 0.36 = 16.07 mm valve lift
      angle_cam_deg: 56.0         # assumed
    dwell_cam_deg: 4.0            # assumed: short dwell at full lift
    return:
      law: cycloidal
      angle_cam_deg: 56.0         # assumed (return lift follows from closure)
    closing_ramp:
      law: constant-velocity
      end: carry                  # the return ends at the closing-ramp velocity
      height_mm: 0.33             # assumed (as the opening ramp): seating at 0.22 m/s at 2100 rpm
      angle_cam_deg: 16.0         # assumed
      blend_fraction: 0.2         # assumed
  exhaust:
    description: "exhaust valve, cycloidal rise, modified-sine return"
    open_crank_deg: 88.0          # assumed: start of the opening ramp
    rocker_ratio: 1.5             # assumed
    lash_mm: 0.69                 # assumed: typical heavy-duty diesel exhaust valve lash (0.6-0.8 mm)
    opening_ramp:
      law: constant-velocity
      end: carry                  # ramp velocity carried into the rise (no deceleration at low lift)
      height_mm: 0.52             # assumed: > lash / rocker_ratio = 0.46 mm; the valve opens 22 cam deg into the ramp
      angle_cam_deg: 25.0         # assumed: velocity 0.52 / (25 (1 - 0.2/2)) = 0.0231 mm/deg at the cam (large lash: long ramp)
      blend_fraction: 0.2         # assumed
    rise:
      law: cycloidal
      lift_mm: 9.94               # assumed: gives 1.5 * (0.52 + 9.94) - 0.69 = 15.0 mm valve lift
      angle_cam_deg: 58.0         # assumed
    dwell_cam_deg: 6.0            # assumed
    return:
      law: modified-sine
      angle_cam_deg: 58.0         # assumed
    closing_ramp:
      law: constant-velocity
      end: carry                  # the return ends at the closing-ramp velocity
      height_mm: 0.52             # assumed (as the opening ramp): seating at 0.22 m/s at 2100 rpm
      angle_cam_deg: 25.0         # assumed
      blend_fraction: 0.2         # assumed

valvetrains:
  intake:
    description: "intake valvetrain, cam in block: roller tappet, pushrod, rocker, crosshead, two valves"
    source: "representative of a QSK19-class pushrod diesel; every number assumed (comments)"
    camshaft:                                  # cam in the block: a bearing at every cylinder, short spans
      torsional_stiffness_n_m_per_rad: 2.0e+5   # assumed: as config/dmu_engine.yaml (G·J/L of a 60 mm shaft, 0.5 m)
      inertia_kg_m2: 5.0e-3                    # assumed: as config/dmu_engine.yaml
      torsional_damping_n_m_s_per_rad: 3.0     # assumed: as config/dmu_engine.yaml
      bending_stiffness_n_per_mm: 1.5e+5        # assumed: lobe next to a block bearing (stiffer than the OHC span)
      bending_mass_kg: 1.2                     # assumed: modal mass of the span
      bending_damping_n_s_per_m: 1300.0        # assumed: ζ = c/(2 sqrt(k_b m1)) = 0.05 (oil-film journal bearings)
    tappet:
      type: roller                             # assumed: roller tappet (K19 family: roller cam followers)
      mass_kg: 0.30                            # assumed: steel tappet body, roller and pin
      roller_radius_mm: 15.0                   # assumed: roller of 30 mm diameter
      width_mm: 16.0                           # assumed: roller width (line contact length)
    pushrod:
      length_mm: 380.0                         # assumed: cam in the block, rocker on the head of a 19 L engine
      outer_diameter_mm: 12.7                  # assumed: 1/2 in steel tube
      inner_diameter_mm: 8.7                   # assumed: 2 mm wall; E·A/L = 206 GPa · 67.2 mm^2 / 380 mm = 36.4 kN/mm,
                                               #   mass 7850 · A · L = 0.20 kg, Euler π²EI/L² = 14.0 kN (I = 996 mm^4)
      youngs_modulus_gpa: 206.0                # assumed: steel
      end_fixity: 1.0                          # assumed: ball ends in sockets (pinned-pinned column)
      damping_n_s_per_m: 1500.0                # assumed: Kelvin-Voigt loss of the tube and its ball-end contacts
    rocker:
      inertia_kg_m2: 1.2e-3                    # assumed: forged rocker lever with adjusting screw (≈ 0.9 kg, gyration radius 36 mm)
      valve_arm_mm: 65.0                       # assumed: l_v (pushrod arm = l_v / rocker_ratio = 43 mm)
      stiffness_n_per_mm: 5.0e+4                # assumed: valve arm and adjusting screw at the crosshead pad
    crosshead:
      mass_kg: 0.12                            # assumed: forged crosshead
      stiffness_n_per_mm: 1.5e+5                # assumed: bending of the bridge, centre pad against the stem pads
      damping_n_s_per_m: 1000.0                # assumed: Kelvin-Voigt loss of the bridge and its pads
      valves: 2                                # 4 valves per cylinder: two intake valves per crosshead
    valve:                                     # ONE of the two (identical) intake valves
      mass_kg: 0.17                            # assumed: intake valve, 54 mm head, 10 mm stem
      retainer_mass_kg: 0.025                  # assumed: retainer + keepers
      stem_stiffness_n_per_mm: 9.0e+4           # assumed: E·A/L = 206 GPa · 78.5 mm^2 / 180 mm
    springs:                                   # the spring of ONE valve (each valve has its own)
      - rate_n_per_mm: 31.5                    # assumed: Wahl G d^4/(8 D^3 n_a) = 31.5 N/mm for d 5.0, D 32 mm, n_a 6
        preload_n: 560.0                       # assumed: 1120 N on the crosshead (the heavier intake valve): quasi-static
                                               #   separation 2617 rpm, dynamic 2462 rpm (pushrod model), above overspeed
        free_length_mm: 75.0                   # assumed (installed 59.8 mm, 44.8 mm at full lift)
        solid_length_mm: 40.0                  # assumed: (n_a + 2) d = 40 mm; coil-bind lift 19.8 mm
        wire_diameter_mm: 5.0                  # assumed (shear stress check, Wahl factor: C = 6.4)
        mean_diameter_mm: 32.0                 # assumed
        active_coils: 6.0                      # assumed
        mass_kg: 0.093                         # assumed: active coils 7850·π²·d²·D·n_a/4 -> surge 291 Hz
    spring_damping_ratio: 0.03                 # assumed: surge-mode damping ratio of a steel spring
    spring_elements: 8                         # masses of the spring chain
    coil_bind: stop                            # a unilateral stop at the solid length (contact 2 of the model)
    coil_bind_stiffness_n_per_mm: 2.0e+5        # assumed: the solid stack (coils in line contact), per valve
    coil_bind_damping_n_s_per_m: 2000.0        # assumed
    contact:
      hertz:                                   # linearised at the cam-side preload (Johnson, Contact Mechanics, 1985)
        width_mm: 16.0                         # assumed: the roller's width
        cam_radius_mm: 30.0                    # assumed: base-circle radius of a cam-in-block lobe
        follower_radius_mm: 15.0               # assumed: the roller's radius
      damping_n_s_per_m: 4000.0                # assumed: oil-film damping of the lash take-up impact, ζ ≈ 0.2 (as dmu_engine)
    train:
      damping_n_s_per_m: 1500.0                # assumed: b3 across the rocker tip (as config/dmu_engine.yaml)
    seat:                                      # ONE valve's seat
      stiffness_n_per_mm: 2.0e+5                # assumed: valve seat insert
      damping_n_s_per_m: 3500.0                # assumed: restitution ≈ 0.5 (see config/dmu_engine.yaml)
    checks:                                    # design-check limits (valvetrain_twin.dynamics.checks)
      hertz_stress_limit_mpa: 1800.0           # assumed: through-hardened steel roller on a hardened cam
      spring_tensile_strength_mpa: 1700.0      # assumed: Cr-Si valve spring wire, d 5 mm
      spring_shear_yield_fraction: 0.5         # assumed: S_sy / S_ut of Cr-Si wire
      spring_endurance_amplitude_mpa: 398.0    # assumed: Zimmerli, shot-peened (S_sa)
      spring_endurance_mean_mpa: 534.0         # assumed: Zimmerli, shot-peened (S_sm)
      spring_fatigue_safety_min: 1.2           # assumed
      coil_bind_margin_min_mm: 1.0             # assumed
      seating_velocity_limit_m_s: 0.5          # assumed: heavy-duty intake valve
      min_contact_force_n: 50.0                # assumed
      pushrod_buckling_safety_min: 3.0         # assumed: Euler load over the peak pushrod load
  exhaust:
    description: "exhaust valvetrain, cam in block: roller tappet, pushrod, rocker, crosshead, two valves"
    source: "representative of a QSK19-class pushrod diesel; every number assumed (comments)"
    camshaft:                                  # cam in the block: a bearing at every cylinder, short spans
      torsional_stiffness_n_m_per_rad: 2.0e+5   # assumed: as config/dmu_engine.yaml (G·J/L of a 60 mm shaft, 0.5 m)
      inertia_kg_m2: 5.0e-3                    # assumed: as config/dmu_engine.yaml
      torsional_damping_n_m_s_per_rad: 3.0     # assumed: as config/dmu_engine.yaml
      bending_stiffness_n_per_mm: 1.5e+5        # assumed: lobe next to a block bearing (stiffer than the OHC span)
      bending_mass_kg: 1.2                     # assumed: modal mass of the span
      bending_damping_n_s_per_m: 1300.0        # assumed: ζ = c/(2 sqrt(k_b m1)) = 0.05 (oil-film journal bearings)
    tappet:
      type: roller                             # assumed: roller tappet (K19 family: roller cam followers)
      mass_kg: 0.30                            # assumed: steel tappet body, roller and pin
      roller_radius_mm: 15.0                   # assumed: roller of 30 mm diameter
      width_mm: 16.0                           # assumed: roller width (line contact length)
    pushrod:
      length_mm: 380.0                         # assumed: cam in the block, rocker on the head of a 19 L engine
      outer_diameter_mm: 12.7                  # assumed: 1/2 in steel tube
      inner_diameter_mm: 8.7                   # assumed: 2 mm wall; E·A/L = 206 GPa · 67.2 mm^2 / 380 mm = 36.4 kN/mm,
                                               #   mass 7850 · A · L = 0.20 kg, Euler π²EI/L² = 14.0 kN (I = 996 mm^4)
      youngs_modulus_gpa: 206.0                # assumed: steel
      end_fixity: 1.0                          # assumed: ball ends in sockets (pinned-pinned column)
      damping_n_s_per_m: 1500.0                # assumed: Kelvin-Voigt loss of the tube and its ball-end contacts
    rocker:
      inertia_kg_m2: 1.2e-3                    # assumed: forged rocker lever with adjusting screw (≈ 0.9 kg, gyration radius 36 mm)
      valve_arm_mm: 65.0                       # assumed: l_v (pushrod arm = l_v / rocker_ratio = 43 mm)
      stiffness_n_per_mm: 5.0e+4                # assumed: valve arm and adjusting screw at the crosshead pad
    crosshead:
      mass_kg: 0.12                            # assumed: forged crosshead
      stiffness_n_per_mm: 1.5e+5                # assumed: bending of the bridge, centre pad against the stem pads
      damping_n_s_per_m: 1000.0                # assumed: Kelvin-Voigt loss of the bridge and its pads
      valves: 2                                # 4 valves per cylinder: two exhaust valves per crosshead
    valve:                                     # ONE of the two (identical) exhaust valves
      mass_kg: 0.15                            # assumed: exhaust valve, 48 mm head, 10 mm stem
      retainer_mass_kg: 0.025                  # assumed: retainer + keepers
      stem_stiffness_n_per_mm: 9.0e+4           # assumed: E·A/L = 206 GPa · 78.5 mm^2 / 180 mm
    springs:                                   # the spring of ONE valve (each valve has its own)
      - rate_n_per_mm: 31.5                    # assumed: Wahl G d^4/(8 D^3 n_a) = 31.5 N/mm for d 5.0, D 32 mm, n_a 6
        preload_n: 480.0                       # assumed: 960 N on the crosshead; quasi-static separation above overspeed
        free_length_mm: 75.0                   # assumed (installed 59.8 mm, 44.8 mm at full lift)
        solid_length_mm: 40.0                  # assumed: (n_a + 2) d = 40 mm; coil-bind lift 19.8 mm
        wire_diameter_mm: 5.0                  # assumed (shear stress check, Wahl factor: C = 6.4)
        mean_diameter_mm: 32.0                 # assumed
        active_coils: 6.0                      # assumed
        mass_kg: 0.093                         # assumed: active coils 7850·π²·d²·D·n_a/4 -> surge 291 Hz
    spring_damping_ratio: 0.03                 # assumed: surge-mode damping ratio of a steel spring
    spring_elements: 8                         # masses of the spring chain
    coil_bind: stop                            # a unilateral stop at the solid length (contact 2 of the model)
    coil_bind_stiffness_n_per_mm: 2.0e+5        # assumed: the solid stack (coils in line contact), per valve
    coil_bind_damping_n_s_per_m: 2000.0        # assumed
    contact:
      hertz:                                   # linearised at the cam-side preload (Johnson, Contact Mechanics, 1985)
        width_mm: 16.0                         # assumed: the roller's width
        cam_radius_mm: 30.0                    # assumed: base-circle radius of a cam-in-block lobe
        follower_radius_mm: 15.0               # assumed: the roller's radius
      damping_n_s_per_m: 4000.0                # assumed: oil-film damping of the lash take-up impact, ζ ≈ 0.2 (as dmu_engine)
    train:
      damping_n_s_per_m: 1500.0                # assumed: b3 across the rocker tip (as config/dmu_engine.yaml)
    seat:                                      # ONE valve's seat
      stiffness_n_per_mm: 2.0e+5                # assumed: valve seat insert
      damping_n_s_per_m: 3500.0                # assumed: restitution ≈ 0.5 (see config/dmu_engine.yaml)
    gas:                                       # on EACH valve head
      pressure_at_opening_bar: 6.0             # assumed: as config/dmu_engine.yaml
      back_pressure_bar: 2.5                   # assumed
      blowdown_crank_deg: 25.0                 # assumed
      rise_crank_deg: 90.0                     # assumed
      head_diameter_mm: 48.0                   # assumed
    checks:                                    # design-check limits (valvetrain_twin.dynamics.checks)
      hertz_stress_limit_mpa: 1800.0           # assumed: through-hardened steel roller on a hardened cam
      spring_tensile_strength_mpa: 1700.0      # assumed: Cr-Si valve spring wire, d 5 mm
      spring_shear_yield_fraction: 0.5         # assumed: S_sy / S_ut of Cr-Si wire
      spring_endurance_amplitude_mpa: 398.0    # assumed: Zimmerli, shot-peened (S_sa)
      spring_endurance_mean_mpa: 534.0         # assumed: Zimmerli, shot-peened (S_sm)
      spring_fatigue_safety_min: 1.2           # assumed
      coil_bind_margin_min_mm: 1.0             # assumed
      seating_velocity_limit_m_s: 0.5          # assumed: heavy-duty exhaust valve
      min_contact_force_n: 50.0                # assumed
      pushrod_buckling_safety_min: 3.0         # assumed: Euler load over the peak pushrod load
