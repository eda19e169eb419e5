# A joint that picks up a load and sets it down: the inertia the motor sees triples at 1.5 s and
# falls back to nominal at 2.5 s (steps of J: x3, then x1), on DOC's reference, 1 N m load torque
# and measurement noise (paper 000, section 4.1), without eq. 33's oscillation. The factor 3 is
# issue 13's (a payload whose reflected inertia is twice the rotor's, 5.06e-4 kg m^2 in Table 3:
# 1.0e-3 kg m^2 more). The step is instantaneous: the speed is continuous, the momentum J w is not
# kept (the model integrates dw/dt = (tau - b0 w - tau_L) / J with the new J).
name: payload
duration_s: 3.0
reference:
  times_s: [0.0, 1.0, 2.0]
  speeds_rad_s: [150.0, 100.0, 125.0]
load: {torque_Nm: 1.0, start_s: 0.5, end_s: 2.5}
noise: {theta_rad: 0.01, speed_rad_s: 0.1, current_A: 0.001}
drift: {}
steps:               # p(t) = p * factor from at_s on (the last step reached holds)
  J: [{at_s: 1.5, factor: 3.0}, {at_s: 2.5, factor: 1.0}]
