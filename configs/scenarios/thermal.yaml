# A warming winding over the 3 s run: R and L rise linearly by 40 %, km and ke fall by 5 %, on
# DOC's reference, 1 N m load torque and measurement noise (paper 000, section 4.1), without eq. 33's
# oscillation. The numbers are issue 13's. Physics: copper's resistance rises 0.393 %/K, so +40 % is
# a winding about 100 K warmer (e.g. 25 -> 125 C, within a class-F winding's rating); NdFeB magnets
# lose about 0.12 %/K of flux, so km = ke falling 5 % is a magnet about 40 K warmer (the rotor warms
# less than the winding). Inductance depends little on temperature in practice: L's +40 % (the
# issue's) keeps the electrical time constant L/R as it is and is a harder case for the tuner's
# model than a real motor gives. Compressed into 3 s (a real warm-up takes minutes) to stay a
# paper-000-length run.
name: thermal
duration_s: 3.0
reference:
  times_s: [0.0, 1.0, 2.0]
  speeds_rad_s: [150.0, 100.0, 125.0]
load: {torque_Nm: 1.0, start_s: 0.5, end_s: 2.5}
noise: {theta_rad: 0.01, speed_rad_s: 0.1, current_A: 0.001}
drift: {}
ramps:               # p(t) = p * (1 up to from_s, linear to factor at to_s, factor after)
  R: {from_s: 0.0, to_s: 3.0, factor: 1.4}
  L: {from_s: 0.0, to_s: 3.0, factor: 1.4}
  km: {from_s: 0.0, to_s: 3.0, factor: 0.95}
  ke: {from_s: 0.0, to_s: 3.0, factor: 0.95}
