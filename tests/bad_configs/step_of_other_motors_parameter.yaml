# field: scenario.steps.Ra
# reason: not a parameter of a bldc motor
motor: bldc
scenario:
  name: bad
  duration_s: 3.0
  reference: {times_s: [0.0, 1.0, 2.0], speeds_rad_s: [150.0, 100.0, 125.0]}
  steps: {Ra: [{at_s: 1.0, factor: 2.0}]}
tuner: catscg
