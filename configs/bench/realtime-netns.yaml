# Real time: the drive paces simulated time to the wall clock and never waits for the host.
# The default tuner (catscg: regulates well under DOC, near the paper's Table 4), with
# the host allowance its cycle needs (p99 0.59-0.73 ms): the drive takes each window 2.96 ms
# before its tuning instant and holds the gains that arrive earlier for the instant itself.
run: {motor: bldc, scenario: doc, tuner: catscg, seed: 1}
bus: netns-udp
node_id: 0
time_mode: realtime
link: {bitrate: 1000000, quantization: wire, watchdog_timeout_s: 0.1, host_allowance_s: 8.0e-4}
# The real-time settings of a Linux HIL rig (hil/host/rtsched.py; a refused one is a one-line message
# and the run goes on): each side on a core of its own, SCHED_FIFO above every ordinary process,
# memory locked. On a 2-vCPU VM shared with busy neighbours SCHED_FIFO is what holds the deadlines
# (docs/protocol.md: without it 3-22 misses per 600-cycle run; with it none).
realtime:
  drive: {cpu_affinity: [1], sched_fifo_priority: 50, lock_memory: true}
  host: {cpu_affinity: [0], sched_fifo_priority: 50, lock_memory: true}
