# The default tuner: CATSCG with the prediction horizon equal to the tuning period. The gains
# chosen at t_l hold for the whole next period, so the predictive stage looks at that whole period
# (5 ms) instead of the paper's 50 us; integrated at 25 us; u_hat saturated like the drive saturates
# u. Everything else is the paper's (catscg-paper.yaml). It lands near the paper's Table 4 (NOC
# seed 1: ISE 25.93, paper mean 25.07; docs/interpretation.md). Its cycle takes 0.46 ms p50 and
# 0.59-0.73 ms p99 on a 2-core x86 machine, so the bench configs give the host 0.8 ms.
extends: catscg-paper
horizon_s: 5.0e-3
prediction:
  constraint: saturate
  dt_s: 2.5e-5
