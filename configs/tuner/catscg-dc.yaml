# The default tuner on the DC motor (configs/motors/dc.yaml names it): catscg's 5 ms prediction,
# without the two options tuned on the BLDC (docs/adaptation.md). Measured on the DC plant's
# dc-steps scenario, seed 1: with the steady load and keep_margin 1e-4 the loop sits up to 5.9 rad/s
# off its 80-180 rad/s steps (ISE 190.18); with the load identified (the DC model identifies TL
# within Table 17's 10-20 N m, so it needs no steady load) and every better gain taken, within
# 0.68 rad/s (ISE 146.31, as before the options existed).
extends: catscg
prediction:
  load: identified
  keep_margin: 0.0
