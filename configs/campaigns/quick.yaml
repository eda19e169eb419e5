# A quick campaign for CI and tests: the table4 campaign cut to 3 seeds and 0.5 s of the scenario
# (the start-up, where most of the ISE is). 24 runs, a few seconds on two cores.
name: quick
description: Quick check of the campaign machinery (3 seeds, 0.5 s scenarios).
tuner: catscg
strategies: [catscg, ode, oga, opso]
conditions: [noc, doc]
seeds: [1, 2, 3]
sets: ["scenario.duration_s=0.5"]
report: {boxplot: true, best_worst: false}
