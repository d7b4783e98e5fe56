# Tolerance Monte Carlo of the shipped exhaust valvetrain (config/dmu_engine.yaml): how far the
# manufacturing and set-up tolerances move the dynamic separation speed; its 1st percentile is the
# speed 99 % of the built engines reach without valve float.
# Run:  valvetrain-twin explore config/studies/exhaust_tolerance_mc.yaml --out mc.zarr --plots mc_plots
# Format: docs/studies.md. 256 draws + the nominal design, 1dof model, 25 rpm steps.
study: exhaust_tolerance_mc
description: "exhaust train: lash, spring rate and preload, valve and follower mass, train damping tolerances"
config: ../dmu_engine.yaml
valve: exhaust
model: 1dof                       # the fast model keeps the example short; ohc for the full train
speeds: {from_rpm: 2100, to_rpm: 2900, step_rpm: 25}
separation_resolution_rpm: 5
batch_size: 16
design:
  type: monte-carlo
  samples: 256
  seed: 7
  include_base: true              # design 0 = the nominal
factors:
  lash:
    path: events.exhaust.lash_mm
    tolerance: {plus_minus: 0.05}   # mm: valve-lash setting tolerance
  spring_rate:
    path: valvetrains.exhaust.springs.0.rate_n_per_mm
    tolerance: {percent: 5}         # spring drawing tolerance
  preload:
    path: valvetrains.exhaust.springs.0.preload_n
    tolerance: {percent: 6}         # installed-height stack-up and spring force class
  valve_mass:
    path: valvetrains.exhaust.valve.mass_kg
    tolerance: {percent: 3}
  follower_mass:
    path: valvetrains.exhaust.follower.mass_kg
    tolerance: {percent: 3}
  train_damping:
    path: valvetrains.exhaust.train.damping_n_s_per_m
    tolerance: {percent: 20}
    distribution: uniform           # poorly known: uniform over the band
