# ROS 2 params file of sim_node.
#   sim_node --ros-args --params-file config/sim_node.yaml
# Doubles are written 1.0 (not 1). config_file/valve/model/spacing_deg/set may change at runtime
# (ros2 param set /sim_node model 2dof): validated, refused with a reason, applied from the next block.
sim_node:
  ros__parameters:
    config_file: ""                 # dynamics YAML; "" = shipped config/dmu_engine.yaml
    valve: "exhaust"                # valvetrains.<valve> of that YAML
    model: "1dof"                   # 1dof | 2dof | ohc (the demo, config/twin.yaml, runs ohc)
    spacing_deg: 0.5                # sample spacing [cam deg]
    camshaft_config: ""             # camshaft mode: a camshaft layout (config/camshaft/dmu_qsk19.yaml): every lobe from
                                    #   the crank on camshaft/samples ('' = the single valve above; docs/camshaft.md)
    coupling_samples: 0             # camshaft mode: samples per coupling interval (0 = auto, <= 1 cam deg)
    # set: ["valvetrains.exhaust.valve.mass_kg=0.3"]   # yaml.path=value overrides (empty lists cannot be
    #                                                  # written in a params file: leave the key out)
    # Typed valvetrain parameters (one per numeric leaf of valvetrains.<valve>, YAML path as the name,
    # YAML units; `ros2 param describe /sim_node valvetrains.exhaust.valve.mass_kg` shows unit and range).
    # Given here they win over the dynamics YAML and `set`; checked by the same loader as the CLI:
    # valvetrains:
    #   exhaust:
    #     springs:
    #       "0":
    #         preload_n: 550.0
    block_min_samples: 1024         # send a block at this many samples ...
    block_max_delay_s: 0.005        # ... or when its first sample waited this long [s]
    block_max_samples: 16384        # largest block; at 9 M samples/s (1 kHz crank) fewer, larger blocks cost less per sample (benchmarks/bench_e2e.py)
    publish_every_messages: 1       # send the blocks of every N-th crank message (twin_node: 2; its monitor gets every message at once)
    jump_tol_deg: 10.0              # crank-angle step tolerance before skip / jump back [deg crank]
    stall_s: 0.05                   # angle frozen this long = stall [s]
    gap_s: 2.0                      # silence that restarts the dynamics (an engine stop) [s]; a shorter one is integrated through
    late_s: 0.02                    # a reading later than this is counted late (integrated through on its Hermite curve) [s]
    angle_filter_s: 0.01            # crank-angle tracking filter: the angle's disagreement with the reported speed is smoothed over this [s]; 0 = angles as read
    max_engine_rpm: 0.0             # readings faster than this are dropped as implausible [rpm]; 0 = 2 x engine.overspeed_rpm
    stale_s: 1.0                    # silence that makes the input STALE [s]
    lag_warn_s: 0.5                 # sim_node running more than this behind its input (now - the newest reading's stamp) is a WARN on its dynamics status [s]
    warn_hold_s: 10.0               # the input's WARN lasts this long after its last fault, then OK with the counts [s]
    # allowed_config_roots: ["/srv/bench/configs"]   # folders a runtime config_file may be in (besides config/, cwd)
    publish_joint_states: true
    joint_states_rate_hz: 20.0      # valvetrain/joint_states at most this often [Hz] (display; every sample is in the blocks;
                                    # each DDS message costs ~0.2-0.3 ms of CPU here, 4x that on a slow bench PC)
    diagnostics_rate_hz: 1.0
