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
  ack, alone), less the loop's sleep and wake-up measured without sends. The receiver sleeps in
  poll() between bursts, as a host does. Then the burst again with a receiver that never sleeps
  (in_burst_busy_receiver_us: what waking the other side costs inside the sender's sendto), and
  as one sendmmsg(2) call (in_burst_sendmmsg_us: what the system calls themselves cost). Needs
  root and `ip netns` (scripts/netns-bus.sh, through hil.sysinfo.netns_up); skipped otherwise,
  the reason on stderr.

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
group, port, busy = sys.argv[1], int(sys.argv[2]), sys.argv[3] == "busy"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
s.bind(("", port))
s.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, socket.inet_aton(group) + socket.inet_aton("0.0.0.0"))
s.setblocking(False)
print("ready", flush=True)
p = select.poll(); p.register(s, select.POLLIN)
while True:
    if not busy:   # (busy: never sleeps, so no datagram has to wake it)
        p.poll()
    while True:
        try:
            if s.recv(100) == b"end":
                sys.exit(0)
        except BlockingIOError:
            break
"""

SENDER = r"""
import ctypes, json, socket, struct, sys, time
group, port, seconds, burst = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, struct.pack("@I", 1))
data, dest, period = bytes(40), (group, port), 5e-3


class iovec(ctypes.Structure):
    _fields_ = [("base", ctypes.c_void_p), ("len", ctypes.c_size_t)]


class msghdr(ctypes.Structure):
    _fields_ = [("name", ctypes.c_void_p), ("namelen", ctypes.c_uint32), ("iov", ctypes.POINTER(iovec)),
                ("iovlen", ctypes.c_size_t), ("control", ctypes.c_void_p), ("controllen", ctypes.c_size_t),
                ("flags", ctypes.c_int)]


class mmsghdr(ctypes.Structure):
    _fields_ = [("hdr", msghdr), ("len", ctypes.c_uint)]


# one sendmmsg(2) for a whole burst: the same datagrams in one system call
libc = ctypes.CDLL(None, use_errno=True)
sockaddr = struct.pack("=HH4s8x", socket.AF_INET, socket.htons(port), socket.inet_aton(group))   # (sockaddr_in)
addr = ctypes.create_string_buffer(sockaddr, 16)
payload = ctypes.create_string_buffer(data, len(data))
iovs, msgs = (iovec * burst)(), (mmsghdr * burst)()
for i in range(burst):
    iovs[i].base, iovs[i].len = ctypes.addressof(payload), len(data)
    msgs[i].hdr.name, msgs[i].hdr.namelen = ctypes.addressof(addr), 16
    msgs[i].hdr.iov, msgs[i].hdr.iovlen = ctypes.pointer(iovs[i]), 1


def sendmmsg(n):
    if libc.sendmmsg(s.fileno(), msgs, n, 0) != n:
        raise OSError(ctypes.get_errno(), "sendmmsg")


out = {}
for n, how in ((0, "sendto"), (1, "sendto"), (burst, "sendto"), (burst, "sendmmsg"), (0, "sendto")):
    k = round(seconds / period)   # (the loop alone first and last: its sleep and wake-up)
    t, wake = time.thread_time(), time.monotonic()
    for _ in range(k):
        if how == "sendmmsg":
            sendmmsg(n)
        else:
            for _ in range(n):
                s.sendto(data, dest)
        wake += period
        time.sleep(max(0.0, wake - time.monotonic()))
    out.setdefault(f"{n}-{how}", []).append(1e6 * (time.thread_time() - t) / k)
s.sendto(b"end", dest)
print(json.dumps({key: min(v) for key, v in out.items()}))
"""


def datagram_us(seconds: float) -> dict:
    """Thread CPU per datagram (us) in a burst of BURST and alone, on a netns bus of our own, with a
    receiver that sleeps in poll() between bursts as a host does; then the burst again with a
    receiver that never sleeps (what waking the receiver costs the sender) and as one sendmmsg."""
    from hil.sysinfo import netns_down, netns_up

    name = netns_up("floor", "drive_floor.py")
    if name is None:
        return {"skipped": "no network namespace here (the reason is on stderr)"}
    try:
        per = _sends(name, seconds, busy=False)
        if "skipped" in per:
            return per
        busy = _sends(name, seconds, busy=True)
        if "skipped" in busy:
            return busy
    finally:
        netns_down(name)
    def in_burst(fig: dict, how: str) -> float:   # (less the loop's own sleep and wake-up)
        return round((fig[f"{BURST}-{how}"] - fig["0-sendto"]) / BURST, 2)

    return {"loop_us": round(per["0-sendto"], 2), "in_burst_us": in_burst(per, "sendto"),
            "alone_us": round(per["1-sendto"] - per["0-sendto"], 2),
            "in_burst_busy_receiver_us": in_burst(busy, "sendto"),
            "in_burst_sendmmsg_us": in_burst(per, "sendmmsg"),
            "in_burst_sendmmsg_busy_receiver_us": in_burst(busy, "sendmmsg"),
            "burst": BURST, "every_s": 5e-3}


def _sends(name: str, seconds: float, busy: bool) -> dict:
    """The SENDER's figures (us a period, by datagrams-how) against one RECEIVER in netns `name`."""
    from hil.sysinfo import NETNS_SCRIPT

    group, port = "239.74.163.77", 43977
    rx = subprocess.Popen([str(NETNS_SCRIPT), "exec", name, sys.executable, "-c", RECEIVER, group, str(port),
                           "busy" if busy else "poll"], stdout=subprocess.PIPE, text=True)
    try:
        rx.stdout.readline()   # ("ready": joined the group)
        tx = subprocess.run([str(NETNS_SCRIPT), "exec", name, sys.executable, "-c", SENDER, group, str(port),
                             str(seconds), str(BURST)], capture_output=True, text=True, timeout=60 + 8 * seconds)
        if tx.returncode != 0:
            return {"skipped": f"sender failed: {tx.stderr.strip()[-300:]}"}
        return json.loads(tx.stdout)
    finally:
        if rx.poll() is None:
            rx.kill()
        rx.wait()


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
