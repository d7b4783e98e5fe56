# Design study of the shipped exhaust valvetrain (config/dmu_engine.yaml): spring, ramps and cam law.
# Run:  valvetrain-twin explore config/studies/exhaust_doe.yaml --out exhaust_doe.zarr --plots doe_plots
# Format: docs/studies.md. 64 Latin-hypercube designs + the base design, 1dof model, 25 rpm steps.
study: exhaust_doe
description: "exhaust train: spring rate and preload, lash, rise angle and the return law"
config: ../dmu_engine.yaml        # relative to this file
valve: exhaust
model: 1dof                       # the fast model keeps the example short; ohc for the full train
speeds: {from_rpm: 1800, to_rpm: 3000, step_rpm: 25}
separation_resolution_rpm: 5      # bisection of the separation speed between two study speeds
batch_size: 8                     # designs per Dask task
design:
  type: latin-hypercube
  samples: 64
  seed: 14
  include_base: true              # design 0 = the config's own values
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
