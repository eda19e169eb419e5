# field: scenario.ramps.R.to_s
# reason: must be after from_s
motor: bldc
scenario:
  name: bad
  duration_s: 3.0
  reference: {times_s: [0.0, 1.0, 2.0], speeds_rad_s: [150.0, 100.0, 125.0]}
  ramps: {R: {from_s: 2.0, to_s: 1.0, factor: 1.4}}
tuner: catscg
