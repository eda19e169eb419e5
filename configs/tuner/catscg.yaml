# The default tuner: catscg-euler.yaml (CATSCG with a 5 ms prediction horizon, the held load,
# keep_margin, half-way gain moves and a 20 ms transient horizon: issue 13, docs/adaptation.md) with
# its prediction integrated in long exponential steps (issue 21, hil.objectives.bldc_exponential),
# and a cycle that only settles after a step looking 5 ms ahead instead of 20.
# Measured (docs/adaptation.md "A cheaper prediction", docs/protocol.md):
# - quality, seeds 1-30 (hil campaign configs/campaigns/adaptation.yaml): ratios to the commissioned
#   gains 0.909, 0.930, 0.939, 0.898, 0.228 (noc, doc, payload, thermal, strong-drift; catscg-euler
#   0.923, 0.942, 0.951, 0.918, 0.239); seeds 31-60 0.907, 0.933, 0.938, 0.898, 0.223 (catscg-euler
#   0.928, 0.940, 0.966, 0.895, 0.239); Table 4 (hil simulate --runs 30): NOC 25.99, DOC 27.41 (paper
#   25.07, 28.28); NOC seed 1: ISE 26.00;
# - speed, in one process beside catscg-euler (benchmarks/bench_simulate.py --tuner catscg --against
#   catscg-euler, AMD EPYC, 2 vCPUs, 5 runs): cycle p50 0.18-0.25x (0.18-0.19x in 4 runs of 5),
#   p99 0.22-0.26x (docs/protocol.md, twelfth measurement; 0.19-0.25x and 0.23-0.29x before the
#   crossover's branch went, 9b8c3dc).
# Each step freezes the commutation at its mid-angle and propagates the PI loop (speed, torque
# current, integral) as the Euler steps of catscg-euler's prediction would (25 us; through a step
# 125 us): the exact exponential of the loop chose high kp and lost (docs/adaptation.md), the Euler
# loop's damping is what the ratios rest on.
extends: catscg-euler
prediction:
  integrator: exponential          # the 5 ms horizon: 25 steps of 200 us (catscg-euler: 200 Euler steps of 25 us)
  step_s: 2.0e-4
  transient_integrator: exponential  # the 20 ms horizon: 40 steps of 500 us (catscg-euler: 160 Euler steps of 125 us)
  transient_step_s: 5.0e-4
  exponential_loop: euler          # a step propagates the PI loop as 8 Euler steps of dt_s would (through a step: 4 of transient_dt_s)
  settling_horizon_s: 5.0e-3       # a cycle that only settles after a step: 10 steps of 500 us (catscg-euler: the 20 ms)
