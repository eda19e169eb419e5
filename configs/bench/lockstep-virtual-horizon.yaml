# lockstep-virtual.yaml with the tuner that lands near the paper's Table 4 (catscg-period-horizon)
# and the host allowance it really needs: its 5 ms prediction takes 1.35 ms (p50, p99 1.55 ms) on
# a 2-core x86 machine, so its answer takes 3.76 ms, not 2.66 ms.
run: {motor: bldc, scenario: noc, tuner: catscg-period-horizon, seed: 1}
bus: virtual
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 1.6e-3,
       latency_compensation: transients, gains_take_effect: at_instant}
