# Real SocketCAN (vcan0): only the bus differs from lockstep-netns.yaml, and the timeouts after
# which either side gives the other up: long enough for Python in the vcan VM (~15x slower, and
# slower still when the host machine is busy; one 20 s stall seen there).
run: {motor: bldc, scenario: noc, tuner: catscg, seed: 1}
bus: vcan0
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 8.0e-4, answer_timeout_s: 60.0,
       drive_timeout_s: 60.0}
