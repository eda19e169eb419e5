# Two axes on one classic CAN bus (1 Mbit/s), drive and host in one process over python-can's
# virtual bus, lockstep. Each axis has its own node id, run and seed.
# Classic CAN is full with two axes: each takes 48 % of the bus (`hil budget --config
# configs/bench/axes2-lockstep-virtual.yaml`), and node 2's frames wait out node 1's (a lower id
# wins arbitration). Its tuning instants sit 3.125 ms after node 1's, where its window and answer
# meet the fewest of node 1's frames (modelled answer latency 4.2 ms, node 1's 3.1 ms), and the
# gains act on arrival: taken at the instant, each axis's gains would need a window older than
# the period. For more axes, or gains at the instant, use CAN FD (arm6-lockstep-fd.yaml).
run: {motor: bldc, scenario: noc, tuner: catscg}
axes:
  - {node_id: 1, seed: 1}
  - {node_id: 2, seed: 2, run: {scenario: doc}, window_offset_s: 3.125e-3}
bus: virtual
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 8.0e-4,
       gains_take_effect: on_arrival}
