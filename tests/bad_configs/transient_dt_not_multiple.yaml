# field: tuner.prediction.transient_dt_s
# reason: must be a whole number >= 1 of the prediction's step
motor: bldc
scenario: noc
tuner:
  strategy: catscg
  dt_s: 5.0e-6
  period_s: 5.0e-3
  window_s: 5.0e-5
  horizon_s: 5.0e-3
  initial_gains: {kp: 50.0, ki: 50.0}
  prediction: {u_min_V: -250.0, u_max_V: 250.0, kp: [0.0, 200.0], ki: [0.0, 200.0], dt_s: 2.5e-5, transient_horizon_s: 2.0e-2, transient_dt_s: 1.1e-4}
  identification: {integration: backward}
  optimizer: {NP: 25, Gmax: 10, CR: 0.5, F: 0.5}
