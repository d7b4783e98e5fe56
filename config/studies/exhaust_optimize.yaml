# Multi-objective optimisation of the shipped exhaust valvetrain (config/dmu_engine.yaml): the
# highest separation speed with the softest seating, breathing at least as well as the base design.
# Run:  valvetrain-twin optimize config/studies/exhaust_optimize.yaml --out opt/
# Format: docs/studies.md. NSGA-II, 16 x 6 = 96 designs, 1dof model, 25 rpm steps.
study: exhaust_optimize
description: "exhaust train: spring, lash, rise angle and return law; max separation speed, min seating velocity"
config: ../dmu_engine.yaml
valve: exhaust
model: 1dof                       # the fast model keeps the example short; ohc for the full train
speeds: {from_rpm: 1800, to_rpm: 3100, step_rpm: 25}
separation_resolution_rpm: 5
batch_size: 4                     # designs per Dask task (a generation is population / batch_size tasks)
optimize:
  objectives:
    - {response: separation_speed_rpm, goal: max}
    - {response: max_seating_velocity_m_s, goal: min}
  constraints:
    - {response: lift_area_mm_crank_deg, min: base}   # breathes at least as well as the base design
    - {response: max_spring_force_n, max: 1150}       # spring stress limit (assumed)
  population: 16
  generations: 6
  seed: 3
factors:
  spring_rate:
    path: valvetrains.exhaust.springs.0.rate_n_per_mm
    range: [24.0, 34.0]
  preload:
    path: valvetrains.exhaust.springs.0.preload_n
    range: [450.0, 650.0]
  lash:
    path: events.exhaust.lash_mm
    range: [0.55, 0.75]
  rise_angle:
    path: events.exhaust.rise.angle_cam_deg
    range: [54.0, 62.0]
  return_law:
    path: events.exhaust.return.law
    levels: [modified-sine, cycloidal, modified-trapezoidal, poly-345]
