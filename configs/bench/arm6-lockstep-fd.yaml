# A six-joint arm: six BLDC axes (maxon EC 90 flat, Table 3) on one CAN FD bus, 1 Mbit/s
# arbitration and 5 Mbit/s data, drive and host in one process over python-can's virtual bus,
# lockstep. Each joint has its node id, its scenario and its seed; its inertia is the rotor's
# plus the link's reflected through its gearbox (motor.J, kg m^2: the base and shoulder carry
# the arm, the wrist little), and the wrist's last joint picks up and sets down a payload.
# On CAN FD the window is two 64-byte Capture_FD frames (the last acknowledgement in the
# first), the answer one Answer_FD: `hil budget --config configs/bench/arm6-lockstep-fd.yaml`
# prices it per axis and in total. The tuning instants are staggered where the others delay each
# axis least (hil.protocol.budget.stagger_offsets); each axis's modelled answer latency counts
# the frames of lower node ids that win the bus ahead of its own.
run: {motor: bldc, scenario: noc, tuner: catscg}
axes:
  - {node_id: 1, seed: 1, run: {scenario: doc}, set: [motor.J=1.012e-3]}       # base: 2.0 x the rotor
  - {node_id: 2, seed: 2, run: {scenario: doc}, set: [motor.J=1.265e-3]}       # shoulder: 2.5 x
  - {node_id: 3, seed: 3, run: {scenario: thermal}, set: [motor.J=9.108e-4]}   # elbow: 1.8 x, a warming winding
  - {node_id: 4, seed: 4, set: [motor.J=6.578e-4]}                             # wrist 1: 1.3 x
  - {node_id: 5, seed: 5, set: [motor.J=5.566e-4]}                             # wrist 2: 1.1 x
  - {node_id: 6, seed: 6, run: {scenario: payload}}                            # wrist 3: the rotor, and a payload
bus: virtual
time_mode: lockstep
link: {bitrate: 1000000, data_bitrate: 5000000, frames: fd, quantization: wire, model_latency: true,
       host_allowance_s: 8.0e-4}
