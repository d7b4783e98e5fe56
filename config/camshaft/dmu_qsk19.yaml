# valvetrain_twin: the whole camshaft of the DMU engine (QSK19-class in-line six), every lobe on one shaft.
#
# Used by `valvetrain-twin simulate --camshaft` (docs/camshaft.md). The engine (cylinders, firing order),
# the cam events and the valvetrains come from `base_config` (the shipped single-valve file): each lobe
# below names the shared definition it uses (valvetrains.<name> and events.<name>) and may override any
# of its keys (`overrides:` over valvetrains.<name>, `event_overrides:` over events.<name>), e.g.
#   c3_exhaust: {cylinder: 3, valvetrain: exhaust, position_mm: 520, overrides: {valve: {mass_kg: 0.22}}}
# Any value can be changed with --set, e.g. --set camshaft.shaft.diameter_mm=55 or
# --set camshaft.lobes.c6_intake.model=ohc.
#
# Phase: cylinder at place p of engine.firing_order [1, 5, 3, 6, 2, 4] fires p x 120 crank deg after
# cylinder 1; its lobes sit p x 60 cam deg behind cylinder 1's (the 2:1 cam). The events are in each
# cylinder's own crank angle (0 = its firing TDC).
#
# No published drawing of this camshaft exists: every number below is `# assumed`, typical of a 19 L
# heavy-duty in-line six (the reasoning is in the comment). The unit-injector lobe a QSK19 camshaft also
# carries is not modelled (its load torque is left out).

base_config: ../dmu_engine.yaml       # engine:, events:, valvetrains: (path relative to this file)

camshaft:
  description: "QSK19-class in-line six camshaft, 12 lobes (intake + exhaust per cylinder), gear drive at the front"
  model: 1dof                         # default model of every lobe (1dof, 2dof, ohc, or any registered model)
  drive:
    position_mm: 0.0                  # assumed: camshaft gear at the front end, ahead of cylinder 1
                                      # (gear-train compliance left out: add stiffness_n_m_per_rad)
  shaft:
    shear_modulus_gpa: 80.0           # steel (G = E / (2 (1 + nu)) = 206 / 2.6)
    density_kg_m3: 7850.0             # steel
    diameter_mm: 60.0                 # assumed: as valvetrains.*.camshaft (60 mm shaft, J_p = 1.27e-6 m^4)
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
