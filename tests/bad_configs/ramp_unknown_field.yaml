# field: scenario.ramps.R.slope
# reason: unknown field
motor: bldc
scenario:
  name: bad
  duration_s: 3.0
  reference: {times_s: [0.0, 1.0, 2.0], speeds_rad_s: [150.0, 100.0, 125.0]}
  ramps: {R: {from_s: 0.0, to_s: 3.0, factor: 1.4, slope: 0.1}}
tuner: catscg
