"""Where a real-time drive's CPU goes: its loop's parts, each as a share of a core.

    python benchmarks/drive_split.py [--config configs/bench/realtime-netns.yaml] [--seconds 10] [--runs 2]

Each run is a drive emulator (firmware_sim, as `firmware-sim` runs it) against `hil bench` over
the netns bus (scripts/netns-bus.sh: needs root and `ip netns`; exit 2 otherwise). The drive runs
with its parts wrapped in time.thread_time() counters: the plant (PlantRunner.advance_to), a
window (Drive.send_window: take it, make its frames, send them), reading the host's frames
(Drive.poll), the gains applied with their Gains_Ack (Drive._apply_pending), the encoder
estimates, heartbeats, the watchdog, and the loop's sleeps (the thread's CPU across each: the
scheduler's cost of a sleep and wake-up). rest_of_loop is run_realtime's CPU less the parts.
The wrappers' own time (two time.thread_time calls each) is counted in the parts. With
benchmarks/drive_floor.py, it tells the drive's Python from what no Python could remove.

Prints one JSON object: the machine, then per run each part's CPU (s), its % of a core over the
run's wall time, its calls, and the drive's own cpu_pct.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
PARTS = (("firmware_sim.runner", "PlantRunner", "advance_to", "plant"),
         ("firmware_sim.drive", "Drive", "send_window", "window"),
         ("firmware_sim.drive", "Drive", "poll", "poll"),
         ("firmware_sim.drive", "Drive", "_apply_pending", "gains_applied"),
         ("firmware_sim.drive", "Drive", "send_encoder_estimates", "encoder"),
         ("firmware_sim.drive", "Drive", "send_heartbeat", "heartbeat"),
         ("firmware_sim.drive", "Drive", "check_watchdog", "watchdog"))


def as_drive(argv: list[str]) -> int:
    """firmware-sim with argv, its parts counted; the split as the last stderr line (JSON)."""
    import importlib

    import firmware_sim.axes as axes
    from firmware_sim.__main__ import main

    cpu, calls, inside = defaultdict(float), defaultdict(int), [False]

    def counted(inner, label):
        def wrapper(*a, **k):
            if inside[0]:      # (a part inside another: counted in the outer one)
                return inner(*a, **k)
            inside[0] = True
            t = time.thread_time()
            try:
                return inner(*a, **k)
            finally:
                cpu[label] += time.thread_time() - t
                calls[label] += 1
                inside[0] = False
        return wrapper

    for module, cls, name, label in PARTS:
        owner = getattr(importlib.import_module(module), cls)
        setattr(owner, name, counted(getattr(owner, name), label))

    class Clock:   # axes' time module, its sleep counted
        def __getattr__(self, name):
            return getattr(time, name)

        @staticmethod
        def sleep(s):
            t = time.thread_time()
            time.sleep(s)
            cpu["sleep"] += time.thread_time() - t
            calls["sleep"] += 1

    axes.time = Clock()
    run_realtime = axes.run_realtime

    def timed(drives):
        t, w = time.thread_time(), time.monotonic()
        out = run_realtime(drives)
        cpu["run_realtime"] += time.thread_time() - t
        cpu["wall"] += time.monotonic() - w
        return out

    axes.run_realtime = timed
    try:
        return main(argv)
    finally:
        wall = cpu.pop("wall", 0.0)
        loop = cpu.pop("run_realtime", 0.0)
        cpu["rest_of_loop"] = loop - sum(cpu.values())
        split = {"loop_s": round(loop, 4), "wall_s": round(wall, 3),
                 "parts": {k: {"s": round(v, 4), "pct_of_a_core": round(100 * v / wall, 2) if wall else None,
                               "calls": calls.get(k)} for k, v in sorted(cpu.items(), key=lambda kv: -kv[1])}}
        print(json.dumps(split), file=sys.stderr, flush=True)


def one_run(netns: str, config: str, seconds: float) -> dict:
    from hil.sysinfo import NETNS_SCRIPT

    sets = ["--set", f"scenario.duration_s={seconds}"]
    run = [str(NETNS_SCRIPT), "exec", netns]
    drive = subprocess.Popen(run + [sys.executable, __file__, "--as-drive", "--config", config, *sets],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        host = subprocess.run(run + [str(BIN / "hil"), "bench", "--config", config, "--json", *sets],
                              capture_output=True, text=True, timeout=600, cwd=ROOT)
        out, err = drive.communicate(timeout=600)
    finally:
        if drive.poll() is None:
            drive.kill()
            drive.communicate()
    if host.returncode != 0 or drive.returncode != 0:
        return {"error": (host.stderr or err).strip().splitlines()[-1:] or ["no output"]}
    split = json.loads(err.strip().splitlines()[-1])
    summary = json.loads(out.strip().splitlines()[-1])
    return {**split, "drive_cpu_pct": summary.get("cpu_pct")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default="configs/bench/realtime-netns.yaml", help="a single-axis real-time config")
    ap.add_argument("--seconds", type=float, default=10.0, help="each run's scenario (s)")
    ap.add_argument("--runs", type=int, default=2)
    args = ap.parse_args()
    from hil.sysinfo import machine, netns_down, netns_up

    ns = netns_up("hilsplit", "drive_split.py")
    if ns is None:
        return 2
    try:
        runs = []
        for i in range(args.runs):
            runs.append(one_run(ns, args.config, args.seconds))
            print(f"run {i + 1}/{args.runs}: drive {runs[-1].get('drive_cpu_pct')} % of a core", file=sys.stderr)
    finally:
        netns_down(ns)
    print(json.dumps({"benchmark": "drive_split", "machine": machine(), "config": args.config,
                      "seconds": args.seconds, "runs": runs}))
    return 0 if all("error" not in r for r in runs) else 1


if __name__ == "__main__":
    if sys.argv[1:2] == ["--as-drive"]:
        sys.exit(as_drive(sys.argv[2:]))
    sys.exit(main())
