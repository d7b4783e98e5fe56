# Channel mapping of a CSV export (a header row "name [unit]", then numbers; "," or ";" or tab).
# A CSV has no master time: name the time column. Names: the synthetic recordings of
# valvetrain_twin.bench.synthetic (write_csv); rename them to yours. Format: docs/bench_data.md.
format: csv
valve: exhaust
spacing_cam_deg: 0.5
start_time_s: 0                # epoch seconds of the first row (a CSV does not say)
time: {channel: t, unit: s}
angle: {channel: CrankAngle, unit: deg, shaft: crank, wrap_deg: 720}
channels:
  valve_lift: {channel: Lift, unit: mm}
  valve_acceleration: {channel: Acc, unit: g}
