# valvetrain_twin: the whole camshaft of the DMU engine as it is built: cam in the block, 12 lobes, each
# driving a roller tappet, a pushrod, a rocker and a crosshead that opens two valves (issue 16 §3).
#
# The layout (positions, phases, shaft, drive) is config/camshaft/dmu_qsk19.yaml's; the trains are the
# pushrod trains of config/qsk19_pushrod.yaml (intake and exhaust; every value there `# assumed`). Run:
#   valvetrain-twin simulate --camshaft --config config/camshaft/qsk19_pushrod.yaml --rpm 2100
#   sim_node --ros-args -p camshaft_config:=config/camshaft/qsk19_pushrod.yaml
# Phase and cam angles as config/camshaft/dmu_qsk19.yaml (its header says how they are defined).

base_config: ../qsk19_pushrod.yaml   # engine:, events:, valvetrains: the cam-in-block trains (path relative to this file)

camshaft:
  description: "QSK19-class in-line six camshaft in the block, 12 lobes, each a pushrod train opening two valves through a crosshead"
  model: pushrod                      # every lobe: tappet, pushrod, rocker, crosshead, two valves (docs/pushrod.md)
  drive:
    position_mm: 0.0                  # assumed: camshaft gear at the front end, ahead of cylinder 1
                                      # (gear-train compliance left out: add stiffness_n_m_per_rad)
  shaft:
    shear_modulus_gpa: 80.0           # steel (G = E / (2 (1 + nu)) = 206 / 2.6)
    density_kg_m3: 7850.0             # steel
    diameter_mm: 60.0                 # assumed: as config/camshaft/dmu_qsk19.yaml (60 mm shaft, J_p = 1.27e-6 m^4)
    bore_mm: 0.0                      # assumed: solid shaft
    damping_ratio: 0.02               # assumed: first torsion mode; steel hysteresis (~0.005) plus the oil
                                      #   films of the journal bearings (the valvetrains' own damping acts
                                      #   through the coupling on top of it)
  lobe_defaults:
    inertia_kg_m2: 3.5e-4             # assumed: lobe 25 mm wide, r ~ 32 mm (0.63 kg, m r^2 / 2 = 3.2e-4) +
                                      #   the journal next to it; the shaft's own inertia is added per section
  lobes:                              # assumed layout: cylinder pitch 205 mm (1.29 x bore 159 mm), cylinder 1
                                      #   centre 150 mm behind the gear, exhaust 40 mm ahead of and intake
                                      #   40 mm behind the cylinder centre
    c1_exhaust: {cylinder: 1, valvetrain: exhaust, position_mm: 110.0}   # assumed position
    c1_intake:  {cylinder: 1, valvetrain: intake,  position_mm: 190.0}   # assumed position
    c2_exhaust: {cylinder: 2, valvetrain: exhaust, position_mm: 315.0}   # assumed position
    c2_intake:  {cylinder: 2, valvetrain: intake,  position_mm: 395.0}   # assumed position
    c3_exhaust: {cylinder: 3, valvetrain: exhaust, position_mm: 520.0}   # assumed position
    c3_intake:  {cylinder: 3, valvetrain: intake,  position_mm: 600.0}   # assumed position
    c4_exhaust: {cylinder: 4, valvetrain: exhaust, position_mm: 725.0}   # assumed position
    c4_intake:  {cylinder: 4, valvetrain: intake,  position_mm: 805.0}   # assumed position
    c5_exhaust: {cylinder: 5, valvetrain: exhaust, position_mm: 930.0}   # assumed position
    c5_intake:  {cylinder: 5, valvetrain: intake,  position_mm: 1010.0}   # assumed position
    c6_exhaust: {cylinder: 6, valvetrain: exhaust, position_mm: 1135.0}   # assumed position
    c6_intake:  {cylinder: 6, valvetrain: intake,  position_mm: 1215.0}   # assumed position
