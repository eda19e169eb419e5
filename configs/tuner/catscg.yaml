# The default tuner: catscg-euler.yaml (CATSCG with a 5 ms prediction horizon, the held load,
# keep_margin, half-way gain moves and a 20 ms transient horizon: issue 13, docs/adaptation.md) with
# its prediction integrated in long exponential steps (issue 21, hil.objectives.bldc_exponential).
# Measured (docs/adaptation.md "A cheaper prediction", docs/protocol.md):
# - quality, seeds 1-30 (hil campaign configs/campaigns/adaptation.yaml): ratios to the commissioned
#   gains 0.918, 0.950, 0.950, 0.904, 0.260 (noc, doc, payload, thermal, strong-drift; catscg-euler
#   0.923, 0.942, 0.951, 0.918, 0.239); over seeds 1-60 every mean within its noise of catscg-euler's
#   (-0.5, +0.6, -1.2, -0.1, +2.5 +- 4.0 %, Wilcoxon p >= 0.22); Table 4 (hil simulate --runs 30):
#   NOC 26.02, DOC 27.45 (paper 25.07, 28.28; catscg-euler 26.04, 27.43); NOC seed 1: ISE 25.91;
# - speed, in one process beside catscg-euler (benchmarks/bench_simulate.py --tuner catscg --against
#   catscg-euler, AMD EPYC, 2 vCPUs, 10 runs of noc and doc): cycle p50 0.23-0.27x (160-280 us), p99
#   0.27-0.35x; the prediction 0.15-0.19x; a cycle through a step (80 steps) 0.31-0.45x of its own;
#   on a faster machine (2026-12-24, five sittings) p50 0.21-0.29x (74-79 us), p99 0.30-0.42x.
# Each 200 us step freezes the commutation at its mid-angle and propagates the PI loop (speed,
# torque current, integral) as 8 Euler steps of 25 us would: the exact exponential of the loop
# chose high kp and lost (docs/adaptation.md), the Euler loop's damping is what the ratios rest on.
extends: catscg-euler
prediction:
  integrator: exponential          # the 5 ms horizon: 25 steps of 200 us (catscg-euler: 200 Euler steps of 25 us)
  step_s: 2.0e-4
  transient_integrator: exponential  # the 20 ms horizon: 80 steps of 250 us (catscg-euler: 160 Euler steps of 125 us)
  transient_step_s: 2.5e-4
  exponential_loop: euler          # a step propagates the PI loop as 8 Euler steps of dt_s would (through a step: 2 of transient_dt_s)
