# The default tuner: CATSCG with the prediction horizon equal to the tuning period. The gains
# chosen at t_l hold for the whole next period, so the predictive stage looks at that whole period
# (5 ms) instead of the paper's 50 us; integrated at 25 us; u_hat saturated like the drive saturates
# u. Everything else is the paper's (catscg-paper.yaml). It lands near the paper's Table 4 (NOC
# seed 1: ISE 25.93, paper mean 25.07; docs/interpretation.md). Its cycle takes 0.46 ms p50 and
# 0.59-0.73 ms p99 on a 2-core x86 machine, so the bench configs give the host 0.8 ms.
#
# Gain changes that earn their keep (issue 13; docs/adaptation.md, seeds 1-30 on noc, doc, payload,
# thermal, strong-drift): in steady state the prediction holds the load the drive holds (the
# window's zero-acceleration load) and that load becomes the identification's elite, so the model
# still carries it through a reference step (tau_L bound raised to 2 N m for it); the gains in
# force are kept unless the new ones predict a cost lower by keep_margin (rad^2 s) over the same
# 5 ms horizon with the same model. The paper's loop: load identified, keep_margin 0.
extends: catscg-paper
horizon_s: 5.0e-3
identification:
  tau_L_max_Nm: 2.0
prediction:
  constraint: saturate
  dt_s: 2.5e-5
  load: steady-elite
  keep_margin: 1.0e-4
