# Drive (firmware-sim) and host (hil) as two processes over udp_multicast in a network namespace.
run: {motor: bldc, scenario: noc, tuner: catscg, seed: 1}
bus: netns-udp
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 8.0e-4}
