# field: scenario.steps.J
# reason: must be a list of at least 1
motor: bldc
scenario:
  name: bad
  duration_s: 3.0
  reference: {times_s: [0.0, 1.0, 2.0], speeds_rad_s: [150.0, 100.0, 125.0]}
  steps: {J: {at_s: 1.5, factor: 3.0}}
tuner: catscg
