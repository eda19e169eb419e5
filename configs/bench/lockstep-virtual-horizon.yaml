# lockstep-virtual.yaml with the tuner that lands near the paper's Table 4 (catscg-period-horizon)
# and the host allowance it really needs: its cycle (identification + the 5 ms prediction, the
# candidates on 2 threads) takes 0.76 ms p50, 1.1 ms p99 in this bench on a 2-core x86 machine, so
# its answer takes 3.26 ms, not 2.66 ms.
run: {motor: bldc, scenario: noc, tuner: catscg-period-horizon, seed: 1}
bus: virtual
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 1.1e-3,
       latency_compensation: transients, gains_take_effect: at_instant}
