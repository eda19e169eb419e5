# lockstep-virtual.yaml with the tuner that lands near the paper's Table 4 (catscg-period-horizon)
# and the host allowance it really needs: a cycle (its 5 ms prediction) takes 0.46 ms p50 and
# 0.59-0.73 ms p99 on a 2-core x86 machine (`python benchmarks/bench_simulate.py --tuner
# catscg-period-horizon --condition doc`), so its answer takes 2.96 ms, not 2.66 ms.
run: {motor: bldc, scenario: noc, tuner: catscg-period-horizon, seed: 1}
bus: virtual
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 8.0e-4,
       latency_compensation: transients, gains_take_effect: at_instant}
