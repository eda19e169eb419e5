# hil identify --bench: paper 001's 240 V step through the bus (virtual, one process); samples
# every 1 ms as in configs/identify/dc-step.yaml. --set link.quantization=exact for float64 samples.
run: {motor: dc, scenario: dc-step, tuner: catscg, seed: 1}
bus: virtual
node_id: 0
time_mode: lockstep
# (gains_take_effect: an open-loop capture answers with no gains; on_arrival lets the exact
# window, 11 CAN FD frames at 1 Mbit/s, take longer than a tuning period)
link: {bitrate: 1000000, quantization: wire, capture_every_s: 1.0e-3, gains_take_effect: on_arrival}
