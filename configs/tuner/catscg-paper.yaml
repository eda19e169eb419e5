# CATSCG as the paper reads literally (paper 000, sections 3-4.1): a 50 us prediction horizon and
# the violation count of eq. 24. It does not regulate: NOC seed 1 gives ISE 99.06 (paper 25.07) with
# kp and ki jumping between 0 and 200 every 5 ms (docs/interpretation.md). The default tuner
# (catscg.yaml) extends this file; use `--tuner catscg-paper` for the literal reading.
strategy: catscg       # catscg (CODE) | ode | oga | opso | fixed
dt_s: 5.0e-6           # sampling and integration step
period_s: 5.0e-3       # tuning period (Delta t bar)
window_s: 5.0e-5       # backward identification window (Delta w)
horizon_s: 5.0e-5      # forward prediction window (Delta w in the paper; separate here)
first_tuning_s: 5.0e-5 # first tuning instant: as soon as the window is full (see docs/interpretation.md)
initial_gains: {kp: 50.0, ki: 50.0}
identification:
  integration: backward          # backward (paper) | forward
  bound_scale: [0.5, 2.0]        # Theta bounds: [low, high] times the nominal Theta
  tau_L_max_Nm: 0.05             # bound of Theta_7 (tau_L), lower bound 0
  initial: nominal               # first elite: the nominal Theta
prediction:
  u_min_V: -250.0                # eq. 24
  u_max_V: 250.0
  kp: [0.0, 200.0]               # eq. 25
  ki: [0.0, 200.0]
  constraint: count              # count | amount | saturate (see docs/interpretation.md)
  dt_s: null                     # prediction integration step; null = dt_s
optimizer:
  NP: 25
  Gmax: 10
  CR: 0.5
  F: 0.5
  ga: {pc: 1.0, eta_c: 20.0, eta_m: 20.0}     # pm defaults to 1/d
  pso: {w_max: 0.9, w_min: 0.4, c1: 2.0, c2: 2.0}
