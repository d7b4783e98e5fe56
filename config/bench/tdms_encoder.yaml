# Channel mapping of an NI LabVIEW TDMS file with a crank encoder recorded as pulses: a time base
# (the waveform timing of group Fast), the tooth pulse train and a once-per-revolution index (TDC)
# pulse. Channels are "Group/Channel". Names: the synthetic recordings of
# valvetrain_twin.bench.synthetic; rename them to yours. Format: docs/bench_data.md.
format: tdms
valve: exhaust
spacing_cam_deg: 0.5
angle:
  encoder:
    teeth_channel: Fast/EncA   # rising edges = teeth (a missing pulse is bridged)
    index_channel: Fast/EncZ   # once per crank revolution
    teeth: 60                  # pitches per crank revolution
    missing_teeth: 0           # e.g. 2 for a 60-2 wheel (then the index channel may be left out)
    threshold: 2.5             # V: the rising edge's level
    reference_crank_deg: 3.0   # crank angle (0..720) of the FIRST index pulse in the file: it fixes
                               # the engine-cycle phase, which a once-per-rev pulse cannot tell
channels:
  valve_lift: {channel: Fast/Lift, unit: mm}
  valve_acceleration: {channel: Fast/Acc, unit: g}
  spring_force_seat: {channel: Fast/F_Spring, unit: kN}
  crank_speed: {channel: Slow/n_Mot, unit: rpm}
