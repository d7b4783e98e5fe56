# Channel mapping of an ASAM MDF4 file (ETAS INCA / Vector CANape / AVL PUMA layout) for
# `valvetrain-twin import FILE.mf4 --map config/bench/mdf4_angle_channel.yaml --out BAG`.
# The channel names are those of the synthetic recordings of valvetrain_twin.bench.synthetic
# (test/test_bench_import.py): rename them to your measurement's. Format: docs/bench_data.md.
format: mdf4
valve: exhaust                 # valvetrains.exhaust of the twin config these channels belong to
spacing_cam_deg: 0.5           # cam-angle grid of the bag's samples
angle:
  channel: CrankAngle          # crank angle from the encoder counter, 0..720 deg
  unit: deg                    # the file says "°": either is accepted
  shaft: crank
  wrap_deg: 720                # the channel restarts at 0 after 720 crank deg
  offset_deg: 0.0              # added so that 0 = firing TDC of this valve's cylinder
channels:
  crank_speed: {channel: n_Mot, unit: rpm}          # engine speed, another raster (group) of the file
  valve_lift: {channel: Lift, unit: mm}             # laser / eddy-current lift sensor
  valve_acceleration: {channel: Acc, unit: g}       # accelerometer on the retainer
  spring_force: {channel: F_Spring, unit: kN, at: seat}  # load cell under the spring
  cylinder_pressure: {channel: p_Cyl, unit: bar}    # extra column of the sample blocks
