# Issue 13: where adapting the PI gains pays. The default tuner (configs/tuner/catscg.yaml), the
# paper-literal tuner (catscg-paper.yaml), ATCB/ODE (ode with the default tuner's settings), and two
# fixed-gain baselines from a 9 x 9 grid over the tuner's bounds on seed 1: the best gains on
# nominal NOC (fixed-commissioned: what an engineer would commission) and the best gains on each
# scenario (fixed-oracle: known in advance), both by the ISE after start-up and run on every seed.
# Five scenarios (configs/scenarios/), 30 seeds: 450 adaptive runs, 405 grid runs, 300 fixed runs.
# Tables: ISE after start-up per strategy, each against each baseline (Wilcoxon, paired by seed);
# box plots; one speed plot per scenario (default tuner and fixed-commissioned, seed 1).
# Results: docs/adaptation.md.
name: adaptation
description: Default tuner, paper-literal tuner, ATCB/ODE and fixed baselines under noc, doc, payload, thermal, strong-drift.
motor: bldc
tuner: catscg
strategies:
  - catscg
  - {name: catscg-paper, strategy: catscg, tuner: catscg-paper}
  - ode
conditions: [noc, doc, payload, thermal, strong-drift]
seeds: {first: 1, last: 30}
alpha: 0.05
workers: 2
baseline:
  grid: [0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0]
  seed: 1
  commissioned: noc
  criterion: ise_after_startup
report: {boxplot: true, best_worst: false, speed: true}
