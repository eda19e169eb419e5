# Paper 000, section 4.2: the four adaptive strategies under NOC and DOC, thirty independent runs
# each (240 runs of 3 s), and the statistics of Tables 4-9.
# The tuner is the default, catscg (the 5 ms period-horizon reading that lands near the paper's
# Table 4, docs/interpretation.md); table4-paper.yaml runs the same with the paper-literal settings.
name: table4
description: Paper 000 Tables 4-9 (CATSCG, ATCB/ODE, ATCB/OGA, ATCB/OPSO; NOC, DOC; seeds 1-30).
motor: bldc
tuner: catscg          # the default tuner (configs/tuner/catscg.yaml)
strategies: [catscg, ode, oga, opso]
conditions: [noc, doc]
seeds: {first: 1, last: 30}
alpha: 0.05
baseline:            # the best fixed PI gains on the same plant (9 x 9 grid over [0, 200]^2)
  grid: [0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0]
  seed: 1
