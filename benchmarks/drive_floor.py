"""The least CPU a drive emulator of this kind can use on this machine, whatever its Python does.

    python benchmarks/drive_floor.py [--config configs/bench/realtime-netns.yaml] [--seconds 2]

A real-time drive (firmware_sim) integrates its plant at dt_s, and per tuning period sends a
capture window (13 classic frames) and a Gains_Ack, sleeping between its events. Three parts of
that cost no Python could remove, and this measures each on this machine:

- plant_ns_per_step: the plant's numba kernel (firmware_sim.plant, the config's motor and
  scenario, seed 1), in chunks of 500 steps; times 1/dt_s steps a second, the plant's share of a
  core.
- sleep_wake_us: a thread's CPU for one sleep and wake-up (time.thread_time around a loop that
  sleeps to the next period boundary: the scheduler's and the hypervisor's cost of idling), for
  periods of 0.5, 2 and 5 ms.
- datagram_us: a sender's thread CPU per datagram on the netns bus (python-can's udp_multicast
  group, a receiver process joined), sent as bursts of 13 every 5 ms and as one every 5 ms (an
  ack, alone), less the loop's sleep and wake-up measured without sends. Needs root and
  `ip netns` (scripts/netns-bus.sh, through hil.sysinfo.netns_up); skipped otherwise, the reason on stderr.

floor_pct_of_a_core adds them up for the config's period: the plant, one burst of 13 and one lone
datagram per window, and the sleep and wake-up of the three events a period (capture, effect,
and a tick every second period). Prints one JSON object with the machine. It bounds the drive
from below: the drive's own figure (bench_realtime.py's drive cpu_pct) cannot go under it.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BURST = 13          # a classic capture window's frames
DATAGRAM = bytes(40)   # about the size of python-can's datagram of an 8-byte frame


def plant_ns_per_step(run: dict, steps: int = 600_000) -> float:
    from firmware_sim.runner import PlantRunner

    r = PlantRunner(run["motor"], run["scenario"], run["tuner"], run["seed"], window_steps=10)
    r.advance_to(500)   # (the kernel loaded)
    t = time.perf_counter()
    while not r.done and r.k < steps:
        r.advance_to(r.k + 500)
    return 1e9 * (time.perf_counter() - t) / r.k


def sleep_wake_us(period_s: float, seconds: float) -> float:
    n = max(10, round(seconds / period_s))
    t, wake = time.thread_time(), time.monotonic()
    for _ in range(n):
        wake += period_s
        time.sleep(max(0.0, wake - time.monotonic()))
    return 1e6 * (time.thread_time() - t) / n


RECEIVER = r"""
import select, socket, struct, sys
group, port = sys.argv[1], int(sys.argv[2])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("", port))
s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton("0.0.0.0"))
s.setblocking(False)
print("ready", flush=True)
p = select.poll(); p.register(s, select.POLLIN)
while True:
    p.poll()
    while True:
        try:
            if s.recv(100) == b"end":
                sys.exit(0)
        except BlockingIOError:
            break
"""

SENDER = r"""
import json, socket, struct, sys, time
group, port, seconds, burst = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 1))
data, dest, period = bytes(40), (group, port), 5e-3
out = {}
for n in (0, 1, burst, 0):   # (the loop alone first and last: its sleep and wake-up)
    k = round(seconds / period)
    t, wake = time.thread_time(), time.monotonic()
    for _ in range(k):
        for _ in range(n):
            s.sendto(data, dest)
        wake += period
        time.sleep(max(0.0, wake - time.monotonic()))
    out.setdefault(n, []).append(1e6 * (time.thread_time() - t) / k)
s.sendto(b"end", dest)
print(json.dumps({str(n): min(v) for n, v in out.items()}))
"""


def datagram_us(seconds: float) -> dict:
    """Thread CPU per datagram (us) in a burst of BURST and alone, on a netns bus of our own."""
    from hil.sysinfo import NETNS_SCRIPT, netns_down, netns_up

    name = netns_up("floor", "drive_floor.py")
    if name is None:
        return {"skipped": "no network namespace here (the reason is on stderr)"}
    group, port = "239.74.163.77", 43977
    rx = None
    try:
        rx = subprocess.Popen([str(NETNS_SCRIPT), "exec", name, sys.executable, "-c", RECEIVER, group, str(port)],
                              stdout=subprocess.PIPE, text=True)
        rx.stdout.readline()   # ("ready": joined the group)
        tx = subprocess.run([str(NETNS_SCRIPT), "exec", name, sys.executable, "-c", SENDER, group, str(port),
                             str(seconds), str(BURST)], capture_output=True, text=True, timeout=60 + 8 * seconds)
        if tx.returncode != 0:
            return {"skipped": f"sender failed: {tx.stderr.strip()[-300:]}"}
        per = {int(k): v for k, v in json.loads(tx.stdout).items()}
    finally:
        if rx is not None and rx.poll() is None:
            rx.kill()
            rx.wait()
        netns_down(name)
    return {"loop_us": round(per[0], 2), "in_burst_us": round((per[BURST] - per[0]) / BURST, 2),
            "alone_us": round(per[1] - per[0], 2), "burst": BURST, "every_s": 5e-3}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=str(ROOT / "configs/bench/realtime-netns.yaml"))
    ap.add_argument("--seconds", type=float, default=2.0, help="how long each timed loop runs (s)")
    a = ap.parse_args()
    from hil.config import load_bench
    from hil.sysinfo import machine

    bench = load_bench(a.config)
    dt, period = bench["run"]["tuner"]["dt_s"], bench["run"]["tuner"]["period_s"]
    plant = plant_ns_per_step(bench["run"])
    sleeps = {f"{p * 1e3:g}ms": round(sleep_wake_us(p, a.seconds), 2) for p in (5e-4, 2e-3, 5e-3)}
    dg = datagram_us(a.seconds)
    plant_pct = 100.0 * plant * 1e-9 / dt
    out = {"benchmark": "drive_floor", "machine": machine(), "config": a.config, "dt_s": dt, "period_s": period,
           "plant_ns_per_step": round(plant, 1), "plant_pct_of_a_core": round(plant_pct, 2),
           "sleep_wake_us": sleeps, "datagram_us": dg}
    if "skipped" not in dg:
        wakes = 2.5 / period   # capture, effect, a tick every other period (10 ms)
        per_s = (BURST * dg["in_burst_us"] + dg["alone_us"]) / period + wakes * sleeps["2ms"]
        out["floor_pct_of_a_core"] = round(plant_pct + 100.0 * per_s * 1e-6, 2)
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
