# Separately excited DC motor: paper 001, Table 16, with the search ranges of Table 17.
kind: dc
Ra: 0.6              # armature resistance, ohm
La: 0.03             # armature inductance, H
Bm: 0.1              # viscous friction, N m s/rad
J: 0.6               # rotor inertia, kg m^2
K: 1.85              # torque / back-EMF coefficient, V s/rad
TL: 15.0             # load torque, N m
u_limit_V: 250.0     # drive output saturation, V
default_scenario: dc-steps   # the scenario a run of this motor uses unless it names one
default_tuner: catscg-dc     # the tuner it uses unless one is named (configs/tuner/catscg-dc.yaml)
initial_state: {ia_A: 22.8284, w_rad_s: 122.3259}   # section 3.2
ranges:              # Table 17
  Ra: [0.1, 0.8]
  La: [0.01, 0.05]
  Bm: [0.05, 0.5]
  J: [0.1, 0.8]
  K: [1.0, 2.0]
  TL: [10.0, 20.0]
