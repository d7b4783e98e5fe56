# ROS 2 params file of monitor_node (valvetrain_twin.monitor.MonitorConfig in edge units).
# Doubles are written 1.0 (not 1). Ranges are enforced; a runtime change is validated as a whole.
# The values are MonitorConfig's defaults, and the monitor_node section of config/twin.yaml (the demo)
# gives the same (test/test_alarm_consistency.py keeps the three equal). What each level means and
# what to do about it: docs/alarms.md.
monitor_node:
  ros__parameters:
    float_force_threshold_n: 1.0            # contact force at or below which cam-follower contact counts as lost [N]
    float_min_span_deg: 1.0                 # shortest float reported, in cam degrees
    float_source: "auto"                    # float criterion: force | lift (bench: measured vs kinematic lift) | auto
    lift_deviation_threshold_mm: 0.05       # bench float: valve lift ahead of kinematic lift by more than this [mm]
    kinematic_lift_eps_mm: 0.01             # kinematic lift above which the cam holds the valve open [mm]
    seat_lift_eps_mm: 0.005                 # valve lift at or below which the valve counts as seated (no seated channel) [mm]
    bounce_min_height_mm: 0.005             # lowest bounce reported [mm]
    resonance_band_pct: 3.0                 # half width of the resonance band around Ω or the surge frequency [%]
    resonance_hysteresis_pct: 25.0          # extra band (in % of the band) before a resonance counts as left
    harmonic_max: 40                        # highest cam harmonic order checked (12 at most while the cam spectrum is unknown)
    harmonic_min_pct: 6.0                   # flag an order only if its cam acceleration amplitude is >= this share of the strongest order's (0: every order) [%]
                                            # 6 % = 2ζ for the shipped springs' surge damping ζ = 0.03 (see config/twin.yaml)
    omega_ratio_min: 10.0                   # WARN when Ω/ω falls below this
    delta_d_limit: 0.0001                   # note (level stays OK) when δ_d = (ω/Ω)² exceeds this: cam law adequacy (paper eq. 9: 1e-4)
    omega_source: "auto"                    # where Ω comes from: auto | param | derived | estimate
    omega_n_rad_s: 0.0                      # valvetrain eigenfrequency Ω (0: from derived quantities or estimate) [rad/s]
    surge_hz: 0.0                           # spring surge frequency (0: from derived quantities) [Hz]
    estimate_window_cycles: 8               # cam revolutions per spectral estimate of Ω
    estimate_min_order: 3.0                 # lowest cam order searched for the Ω peak
    event_hold_s: 2.0                       # status stays ERROR this long after a float or bounce [s]
    stale_timeout_s: 0.5                    # STALE when no sample block arrived for this long (<= 1 s) [s]
    max_gap_deg: 5.0                        # larger cam-angle step between samples is a discontinuity [deg]
    diagnostics_period_s: 1.0               # diagnostics period [s] (and at once on a level change)
    hardware_id: "valvetrain_twin"          # hardware_id of the diagnostics status
    max_event_logs_per_s: 20                # events logged one by one per second at most (0: all; all are published)
    crank_status: false                     # subscribe crank_angle for the crank speed / input age in the status (a callback per crank message)
    camshaft_mode: false                    # monitor every lobe of camshaft/samples (sim_node camshaft_config): a status per lobe
