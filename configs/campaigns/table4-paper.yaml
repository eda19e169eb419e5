# Paper 000, section 4.2: the four adaptive strategies under NOC and DOC, thirty independent runs
# each (240 runs of 3 s), and the statistics of Tables 4-9.
# table4.yaml with the paper-literal tuner (catscg-paper: 50 us horizon, violation counting): what
# the paper's settings read literally give (ISE ~99 on NOC seed 1, docs/interpretation.md).
name: table4-paper
description: Paper 000 Tables 4-9, paper-literal tuner (CATSCG, ATCB/ODE, ATCB/OGA, ATCB/OPSO; NOC, DOC; seeds 1-30).
motor: bldc
tuner: catscg-paper    # the paper-literal tuner (configs/tuner/catscg-paper.yaml)
strategies: [catscg, ode, oga, opso]
conditions: [noc, doc]
seeds: {first: 1, last: 30}
alpha: 0.05
baseline:            # the best fixed PI gains on the same plant (9 x 9 grid over [0, 200]^2)
  grid: [0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0]
  seed: 1
