# ROS 2 params file of the whole twin (launch/twin.launch.py, `valvetrain-twin demo`).
# One section per node; nodes ignore the sections of others. Doubles are written 1.0 (not 1).
# The full list of each node's parameters: config/crank_publisher.yaml, config/sim_node.yaml,
# config/monitor_node.yaml.
crank_publisher:
  ros__parameters:
    # The twin's choices only; every other parameter keeps its default (valvetrain_twin/crank_params.py,
    # listed in config/crank_publisher.yaml). test/test_defaults.py keeps the speeds equal to what
    # `valvetrain-twin demo` computes from config/dmu_engine.yaml.
    readings_per_message: 5        # on crank_readings, 200 messages/s: 1/5 of the DDS cost of one a message
    profile: "sweep"               # idle (idle_speed_rpm of config/dmu_engine.yaml) -> past overspeed -> idle
    low_rpm: 700.0                 # idle_speed_rpm of config/dmu_engine.yaml
    high_rpm: 2925.0               # past overspeed_rpm (2300) so that float and a resonance show up: as the demo's
                                   # max(1.12 x overspeed, 1.1 x quasi-static separation 2659 rpm); float from ~2470 rpm
    period_s: 40.0                 # one sweep in the 40 s run
    duration: 40.0                 # the run ends by itself
    wait_for_subscribers: 1        # sim_node (the demo waits for the monitor itself)
    wait_timeout_s: 15.0
sim_node:
  ros__parameters:
    valve: "exhaust"
    model: "ohc"                   # spring chain: the surge is simulated, not only predicted (1dof has no surge);
                                   # sim_node at ~17 % of one core in the 40 s demo (1dof ~11 %), 0 samples lost
    spacing_deg: 0.5
    block_min_samples: 1024
    block_max_delay_s: 0.005
monitor_node:
  ros__parameters:
    # The same values as config/monitor_node.yaml and MonitorConfig's defaults (a test keeps them equal),
    # written here so that the demo's choice is visible in its own file.
    # Resonances are weighed by the cam's acceleration spectrum (valvetrain_twin/monitor/harmonics.py):
    # an order counts when its amplitude is >= harmonic_min_pct of the strongest order's. 6 % = 2ζ for the
    # exhaust spring's surge damping ratio ζ = 0.03 (config/dmu_engine.yaml spring_damping_ratio): a weaker
    # order, amplified Q = 1/(2ζ) ≈ 17x at resonance, stays below the strongest order's forced response.
    # Exhaust train: surge 252 Hz, f_n 819 Hz. In the demo's sweep (700 -> 2925 -> 700 rpm) the surge meets
    # orders 11-43 (k·ω = 2π·252 Hz at 120·252/k rpm: k=11 2751, 14 2162, 20 1513 rpm); of these 11-16
    # and 19-21 carry >= 6 % (order 14: 22 %, the strongest that is met; order 9, 51 %, would need 3360 rpm,
    # the strongest, 3-4 and 7-8, far more); f_n 819 Hz meets only orders >= 34 (<= 3 %, not flagged).
    harmonic_max: 40
    harmonic_min_pct: 6.0
