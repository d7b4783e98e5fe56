# ROS 2 params file of crank_publisher (the mock crank encoder): every parameter at its default.
# The defaults, ranges and descriptions live in valvetrain_twin/crank_params.py (the node declares
# them from there); test/test_defaults.py keeps this file equal to it.
#   crank_publisher --ros-args --params-file config/crank_publisher.yaml
# Doubles are written 1.0 (not 1): rclpy types parameters from the YAML literal.
# All parameters are read-only at runtime (a profile change would break angle continuity).
crank_publisher:
  ros__parameters:
    rate_hz: 1000.0                 # encoder readings per wall second
    readings_per_message: 1         # 1: crank_angle (JointState); N > 1: crank_readings, N readings a message
    profile: "sweep"                # constant | ramp | sweep | steps | csv
    rpm: 1500.0                     # constant: engine speed [rpm]
    low_rpm: 700.0                  # ramp/sweep: start / low speed [rpm] (idle of config/dmu_engine.yaml)
    high_rpm: 2600.0                # ramp/sweep: end / high speed [rpm] (past the 2300 rpm overspeed)
    period_s: 40.0                  # sweep: one up/down cycle [s]
    ramp_s: 30.0                    # ramp: ramp time [s]
    hold_s: 0.0                     # ramp: hold before / sweep: hold at the top [s]
    cycles: 1                       # sweep: number of cycles
    steps_rpm: [700.0, 1200.0, 1800.0, 2100.0, 2300.0]
    step_s: 5.0                     # steps: time at each speed [s]
    transition_s: 0.5               # steps: linear change between steps [s]
    csv_path: ""                    # csv: trace with time_s,engine_rpm (e.g. config/speed_trace_example.csv)
    fluctuation_orders: [3.0, 6.0]  # firing orders of a 4-stroke in-line six [per crank rev]
    fluctuation_amplitudes_deg: [0.15, 0.05]  # angle ripple per order [deg crank]
    # imperfections (all off here; see README "testing against a bad encoder")
    noise_deg: 0.0
    jitter_s: 0.0
    drop_prob: 0.0
    stall_at_s: 0.0
    stall_s: 0.0
    stall_mode: "freeze"            # freeze | silent
    jump_at_s: 0.0
    jump_deg: 0.0
    nan_at_s: 0.0
    nan_count: 0
    time_scale: 1.0                 # profile seconds per wall second
    duration: 0.0                   # exit after this much profile time [s]; 0.0 = until stopped
    publish_clock: true             # /clock for nodes started with use_sim_time
    clock_rate_hz: 100.0
    wait_for_subscribers: 0         # hold t = 0 until this many subscribers of its topic
    wait_timeout_s: 10.0
    seed: 0
    catch_up_s: 0.5                 # a late wake-up publishes the readings it missed, up to this far back [s wall]
