# Drive and host in one process over python-can's virtual bus, lockstep (deterministic).
# The default tuner (catscg) with the host allowance it really needs: a cycle (its 5 ms prediction)
# takes 0.46 ms p50 and 0.59-0.73 ms p99 on a 2-core x86 machine (`python benchmarks/bench_simulate.py
# --tuner catscg --condition doc`), so its answer takes 2.96 ms. (The paper-literal tuner,
# `--set run.tuner=catscg-paper`, needs 0.5 ms: `--set link.host_allowance_s=5e-4`.)
run: {motor: bldc, scenario: noc, tuner: catscg, seed: 1}
bus: virtual
node_id: 0
time_mode: lockstep
link: {bitrate: 1000000, quantization: wire, model_latency: true, host_allowance_s: 8.0e-4}
