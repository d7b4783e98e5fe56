# valvetrain_twin: a representative DMU (diesel multiple unit) railcar engine and its valve events.
#
# Engine class: Cummins QSK19-R underfloor railcar engine, 19 litre, 6 cylinders in line, 567 kW,
# used in DMUs (Cummins press release "Cummins QSK19-R to power Nippon Sharyo DMU", 25 Apr 2014,
# https://cumminsengines.com/cummins-qsk19r-to-power-nippon-sharyo-dmu). Numbers not given there are
# marked `# assumed`: they are typical of this class of engine, not data of a particular engine.
#
# Conventions (docs/interfaces.md): cam angle = crank angle / 2 (4-stroke); crank 0 deg = firing TDC
# of the cylinder; gas-exchange TDC at crank 360 deg. Cam lift is at the cam follower; valve lift =
# rocker_ratio * cam lift - lash. `_cam_deg` keys are camshaft degrees, `_crank_deg` crankshaft degrees.
#
# Sections: `engine:` and `events:` (cam layer); `valvetrains:` (dynamics layer) follows below;
# `cylinder:` (the whole-cycle gas force, read by a valvetrain whose `gas.model` is `cycle`) at the end.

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
  # Both events: a constant-velocity opening ramp takes up the lash (ramp height > lash / rocker_ratio),
  # then the rise, a short dwell, the return and a closing ramp. The ramps carry their velocity into
  # the flanks (`end: carry`, the default; `end: rest` = ramps that stop before the flank, see
  # docs/deviations_cam.md). Ramp velocity 0.023 mm per cam deg at the cam = 0.0347 mm/deg at the
  # valve: lash take-up and seating at 0.22 m/s at rated speed (2100 rpm), 0.24 m/s at overspeed.
  # Resulting timings (computed by `valvetrain-twin profile --config config/dmu_engine.yaml --event intake`):
  #   intake : ramps 310-606 crank deg; valve opens 334.1 (25.9 deg BTDC), closes 581.9 (41.9 deg ABDC),
  #            248 crank deg open, 16.06 mm peak valve lift
  #   exhaust: ramps 88-432 crank deg; valve opens 132.8 (47.2 deg BBDC), closes 387.2 (27.2 deg ATDC),
  #            254 crank deg open, 15.00 mm peak valve lift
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
  # Dynamics layer (valvetrain_twin/dynamics). Keys carry units; values are SI-converted on load and
  # range-checked (valvetrain_twin.dynamics.params). Rocker ratio and lash come from `events:` above.
  # No published data of this engine's valvetrain exist; every value below is `# assumed`, chosen as
  # typical of a 15-19 L heavy-duty diesel with a roller follower and one valve per train (the
  # reasoning is in the comment). Derived (`valvetrain-twin float-speed`): m_rv, k_r, Ω, surge.
  exhaust:
    description: "exhaust valvetrain, roller follower, single spring, gas force at opening"
    camshaft:
      torsional_stiffness_n_m_per_rad: 2.0e+5   # assumed: G·J/L, 60 mm shaft (J = 1.27e-6 m^4), L ≈ 0.5 m
      inertia_kg_m2: 5.0e-3                    # assumed: I1 of the lobe-side section (≈ 11 kg, r = 30 mm)
      torsional_damping_n_m_s_per_rad: 3.0     # assumed: ζ ≈ 0.1 of the torsion mode
      bending_stiffness_n_per_mm: 1.0e+5        # assumed: shaft between two bearings, load at the lobe
      bending_mass_kg: 1.0                     # assumed: m1, modal mass of the span
      bending_damping_n_s_per_m: 1000.0        # assumed: ζ = c/(2 sqrt(k_b m1)) = 0.05 of the bending mode (1.6 kHz),
                                               #   shaft in oil-film journal bearings; 300 (ζ 0.015) was almost undamped
    follower:
      mass_kg: 0.37                            # assumed: roller tappet ≈ 0.25 kg + pushrod ≈ 0.12 kg (steel tube 9.5 x 1.5 mm, 350 mm)
    rocker:
      inertia_kg_m2: 4.5e-4                    # assumed: I2 about the shaft (≈ 0.40 kg, gyration radius 34 mm)
      valve_arm_mm: 60.0                       # assumed: l_v (cam arm = l_v / rocker_ratio)
      stiffness_n_per_mm: 4.0e+4                # assumed: bending of the valve arm at the tip
    valve:
      mass_kg: 0.20                            # assumed: exhaust valve, 50 mm head, 11 mm stem
      retainer_mass_kg: 0.03                   # assumed: retainer + keepers
      stem_stiffness_n_per_mm: 1.1e+5           # assumed: E·A/L = 206 GPa · 95 mm^2 / 180 mm
    springs:                                   # single spring (a list of two = nested pair)
      - rate_n_per_mm: 29.0                    # assumed: Wahl G d^4/(8 D^3 n_a) = 28.9 N/mm for d 5.3, D 36 mm, n_a 5.8
        preload_n: 550.0                       # assumed: holds the valve shut against manifold pulses; quasi-static
                                               #   separation 2659 rpm = 1.16 x overspeed (float-speed)
        free_length_mm: 85.0                   # assumed
        solid_length_mm: 41.0                  # assumed: (n_a + 2) d = 41.3 mm (installed 66 mm, 51 mm at full lift)
        mass_kg: 0.114                         # assumed: active coils 7850·π²·d²·D·n_a/4 = 0.114 kg -> surge 252 Hz
    spring_damping_ratio: 0.03                 # assumed: surge-mode damping ratio of a steel spring
    spring_elements: 8                         # masses of the spring chain in the ohc model
    coil_bind: flag                            # no coil-bind stop: the 10 mm margin is not reached here (float-speed),
                                               #   and the stop's third contact costs the 1dof kernel ~2x (docs/pushrod.md)
    contact:
      stiffness_n_per_mm: 2.0e+5                # assumed: roller/cam line contact, 15 mm wide, linearised
      damping_n_s_per_m: 3500.0                # assumed: oil-film (EHL squeeze) damping of the lubricated lash take-up
                                               #   impact: ζ = c/(2 sqrt(k m)) = 0.20 with the two-body mass of the impact
                                               #   (cam bending mass 1 kg against the follower side m_f + I2/l_c² = 0.65 kg:
                                               #   0.39 kg), restitution e ≈ 0.58 (Kelvin-Voigt, let go at zero force), like
                                               #   the seat's (same ζ as the intake's). 300 let the follower chatter on the cam
                                               #   after the lash take-up in the ohc model; 1000 (ζ 0.056, e 0.84) held it there
                                               #   at 2300 rpm with 140 N to spare (532 N now), the intake's 1000 did not
    train:
      damping_n_s_per_m: 1500.0                # assumed: b3 (paper Fig 2a) across rocker tip + stem; gives the train mode
                                               #   ζ = 0.082 (1dof, 819 Hz), 0.072 (2dof, 1030 Hz), 0.057 (ohc, 954 Hz),
                                               #   within the ζ ≈ 0.05-0.1 of measured valvetrains (400 gave 0.020-0.024)
    seat:
      stiffness_n_per_mm: 2.0e+5                # assumed: valve seat insert
      damping_n_s_per_m: 3500.0                # assumed: ζ = c/(2 sqrt(k m)) = 0.25 with the valve-side mass 0.24 kg;
                                               #   a Kelvin-Voigt contact that lets go at zero force then rebounds with
                                               #   e = 0.51 (0.62 with the 1dof's whole m_rv on the seat). Steel on steel
                                               #   rebounds with e ≈ 0.6-0.9; a valve seating loses more (conical seat
                                               #   face friction, head flexure, oil/carbon film): e ≈ 0.5 assumed
                                               #   (3000 gave e = 0.54 / 0.66: 1dof bounces up to 4.7 µm at overspeed)
    gas:
      model: blowdown                          # the assumed pulse below; `cycle`: the whole-cycle pressure of the
                                               #   `cylinder:` section (docs/gas_force.md; about 1 % on the quasi-static
                                               #   separation speed, float-speed's qs_separation_gas_speed_rpm)
      pressure_at_opening_bar: 6.0             # assumed: cylinder pressure at EVO, full load, turbocharged
      back_pressure_bar: 2.5                   # assumed: exhaust manifold before the turbine
      blowdown_crank_deg: 25.0                 # assumed: e-folding crank angle of the blowdown
      rise_crank_deg: 90.0                     # assumed: pressure felt by the closed valve before opening
      head_diameter_mm: 50.0                   # assumed
  intake:
    description: "intake valvetrain, roller follower (Hertz line contact), nested spring pair"
    camshaft:
      torsional_stiffness_n_m_per_rad: 2.0e+5   # assumed (as exhaust)
      inertia_kg_m2: 5.0e-3                    # assumed
      torsional_damping_n_m_s_per_rad: 3.0     # assumed
      bending_stiffness_n_per_mm: 1.0e+5        # assumed
      bending_mass_kg: 1.0                     # assumed
      bending_damping_n_s_per_m: 1000.0        # assumed: ζ 0.05 of the bending mode (as exhaust)
    follower:
      mass_kg: 0.37                            # assumed (as exhaust: roller tappet + pushrod)
    rocker:
      inertia_kg_m2: 4.5e-4                    # assumed
      valve_arm_mm: 60.0                       # assumed
      stiffness_n_per_mm: 4.0e+4                # assumed
    valve:
      mass_kg: 0.18                            # assumed: intake valve, 54 mm head
      retainer_mass_kg: 0.03                   # assumed
      stem_stiffness_n_per_mm: 1.1e+5           # assumed
    springs:                                   # nested pair (outer, inner) in parallel
      - rate_n_per_mm: 20.0                    # assumed: outer (Wahl: G d^4/(8 D^3 n_a) = 20.5 N/mm)
        preload_n: 420.0                       # assumed: pair preload 590 N; quasi-static separation 2604 rpm
        free_length_mm: 86.0                   # assumed (installed 65 mm, 49 mm at full lift)
        solid_length_mm: 42.0                  # assumed: (n_a + 2) d = 37.5 mm + clearance
        wire_diameter_mm: 5.0                  # assumed
        mean_diameter_mm: 38.0                 # assumed
        active_coils: 5.5                      # assumed
        mass_kg: 0.101                         # assumed: active coils 7850·π²·d²·D·n_a/4 -> surge 222 Hz
      - rate_n_per_mm: 10.0                    # assumed: inner, wound the other hand (Wahl 9.97 N/mm for d 3.4, D 25 mm, n_a 8.5)
        preload_n: 170.0                       # assumed
        free_length_mm: 82.0                   # assumed (installed 65 mm, as the outer)
        solid_length_mm: 40.0                  # assumed: (n_a + 2) d = 35.7 mm + clearance
        mass_kg: 0.048                         # assumed: active coils 7850·π²·d²·D·n_a/4 -> surge 228 Hz
    spring_damping_ratio: 0.03                 # assumed
    spring_elements: 8
    coil_bind: flag                            # as the exhaust (margin 7 mm)
    contact:
      hertz:                                   # linearised at the preload (Johnson, Contact Mechanics, 1985)
        width_mm: 15.0                         # assumed: roller width
        cam_radius_mm: 25.0                    # assumed: base-circle radius
        follower_radius_mm: 15.0               # assumed: roller radius
      damping_n_s_per_m: 5300.0                # assumed: oil-film damping, ζ = 0.20 (e ≈ 0.57) as the exhaust's with the
                                               #   stiffer Hertz contact (k_c 4.53e5 N/mm); 1000 (ζ 0.037, e 0.89) let the
                                               #   follower rebound off the cam after the lash take-up and lift the valve
                                               #   off its seat ahead of the cam from 1777 rpm in the ohc model
    train:
      damping_n_s_per_m: 1500.0                # assumed: b3 (as exhaust): train mode ζ = 0.090 (1dof, 866 Hz), 0.079 (2dof),
                                               #   0.052 (ohc, 1012 Hz)
    seat:
      stiffness_n_per_mm: 2.0e+5                # assumed
      damping_n_s_per_m: 3500.0                # assumed: restitution ≈ 0.5 (see exhaust)

cylinder:
  # The whole-cycle cylinder pressure (docs/gas_force.md) at the rated full-load point, read by a valvetrain
  # whose gas.model is cycle (the shipped ones use blowdown). Bore, stroke and speed come from `engine:`.
  # Checks (`valvetrain-twin float-speed --set valvetrains.exhaust.gas.model=cycle --json`): IMEP 20.0 bar
  # (567 kW at 2100 rpm is 17.1 bar BMEP, + ~2-3 bar friction), heat release 11.3 kJ per cycle,
  # 9.2 bar at EVO.
  connecting_rod_mm: 300.0        # assumed: l/(S/2) = 3.8 (heavy-duty diesels 3.5-4, Heywood §2.2)
  compression_ratio: 15.5         # assumed: typical of a turbocharged heavy-duty diesel (15-17)
  polytropic_index: 1.35          # assumed: closed-phase polytrope with heat loss (Heywood: 1.3-1.35)
  gamma: 1.35                     # assumed: gas exchange (burned gas ~1.3, air 1.4)
  intake_pressure_bar: 2.8        # assumed: boost at rated full load (absolute)
  intake_temperature_k: 330.0     # assumed: after the charge-air cooler
  exhaust_pressure_bar: 2.5       # assumed: before the turbine (as the blowdown model's back_pressure_bar)
  exhaust_temperature_k: 800.0    # assumed: exhaust manifold
  peak_pressure_bar: 160.0        # assumed: peak firing pressure of this class at rated load (150-190 bar)
  combustion_start_crank_deg: -10.0   # assumed: start of heat release 10 deg before firing TDC
  combustion_duration_crank_deg: 60.0 # assumed: diesel burn duration (with a = 5: 99.3 % burned)
  wiebe_a: 5.0                    # assumed (Heywood §9.2.4)
  wiebe_m: 1.0                    # assumed
  discharge_coefficient: 0.6      # assumed: C_D of the curtain area (Heywood §6.3.2)
  exhaust_valves: 2               # assumed: four valves per cylinder (the valvetrain models one of them)
  exhaust_valve_diameter_mm: 46.0 # assumed: inner seat of the 50 mm exhaust head
  intake_valves: 2                # assumed
  intake_valve_diameter_mm: 50.0  # assumed: inner seat of the 54 mm intake head
