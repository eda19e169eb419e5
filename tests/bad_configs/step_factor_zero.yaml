# field: scenario.steps.J[0].factor
# reason: must be a number > 0
motor: bldc
scenario:
  name: bad
  duration_s: 3.0
  reference: {times_s: [0.0, 1.0, 2.0], speeds_rad_s: [150.0, 100.0, 125.0]}
  steps: {J: [{at_s: 1.5, factor: 0.0}]}
tuner: catscg
