# The DC motor of paper 001 without load torque: section 3.3.2 (Table 20) assumes T_L = 0 for the
# joint estimation of Ra, La, Bm, J and K (`hil identify --motor dc-no-load --case joint`).
extends: dc
TL: 0.0              # N m
