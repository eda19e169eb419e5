"""Run one scenario against a drive over CAN and report what the bus and the tuner did.

Examples:
  hil bench --config configs/bench/lockstep-virtual.yaml --spawn-drive --json
  hil bench --config configs/bench/lockstep-netns.yaml --spawn-drive --json   # inside the netns
  hil bench --config configs/bench/socketcan-vcan0.yaml --json                # a drive already on vcan0
  hil bench --config ... --set link.quantization=exact --set link.model_latency=false

The JSON has ise (the drive's ground-truth metrics), ise_after_startup (rad^2/s from the end of
the first tuning period on, from the drive's own summary: only with --spawn-drive, else null),
wall_s, sim_s, cycles, deadline_misses, late_effects (gains that took effect after their modelled
arrival: real time only), frames (tx, rx, rejected, lost), bus_load_pct (worst-case stuffing),
cycle_us (p50, p99, max: the tuner's), answer_us (p50, p99, max: the host's answers, from a
window's last frame to its gains on the bus, the tuner's cycle included), cpu_steal_ms (CPU time
the hypervisor took from this machine during the run; null off Linux), host {cpu_pct} (this
process's CPU over the run, % of one core, less a drive thread's) and, with --spawn-drive, drive
{cpu_pct, lag_ms {p50, p99, max}, overruns, behind_ms} (its real-time figures: how far the wall
clock ran ahead of its simulated time at its events; lag null in lockstep).
A config with several axes (`axes:`, e.g. configs/bench/arm6-lockstep-fd.yaml) runs one tuner
per node on the one bus; the JSON then has the totals at the top level (cycles, misses, frames,
bus load of every axis together) and `axes`, one entry per node (node_id, ise,
ise_after_startup, cycles, deadline_misses, late_effects, frames, ...); `--nodes 1,3` picks some.
A node that falls silent is named in `lost_nodes` while the others carry on.
Exit 0 when every scenario completed; 1 when a drive is lost; 2 on a bad config.
"""

from __future__ import annotations

import argparse
import json
import sys

from hil.commands.common import emit

HELP = "run a scenario against a drive over CAN (lockstep or real time)"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, metavar="FILE", help="bench config (configs/bench/*.yaml)")
    p.add_argument("--spawn-drive", action="store_true",
                   help="start the drive emulator too (a thread on the virtual bus, else a firmware-sim process)")
    p.add_argument("--seed", type=int, help="seed of the run (overrides run.seed; axis i of several: seed + i)")
    p.add_argument("--nodes", metavar="N,M", help="the axes to run, by node id (default: every axis of the config)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a field: link.*, bus.*, node_id, time_mode, or motor./scenario./tuner.*")
    p.add_argument("--drive-log", metavar="FILE",
                   help="where a spawned firmware-sim process logs (default: a temp file, kept only if the run fails)")
    p.add_argument("--record", metavar="LOG.mcap", help="write the run's MCAP record (frames, cycles, config, summary)")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="[HOST:]PORT",
                   help="serve the record's channels live over the Foxglove WebSocket protocol (default "
                        "127.0.0.1:8765; Foxglove: Open connection > Foxglove WebSocket > ws://127.0.0.1:8765); "
                        "with --record or without")
    p.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                   help="with --live: wait up to S s for a client to subscribe before the run starts "
                        "(a lockstep run is over in seconds)")
    p.add_argument("--truth-hz", type=float, default=1000.0, metavar="HZ",
                   help="with --record and a drive in this process (--spawn-drive on the virtual bus): "
                        "/plant/truth's rate (default 1000; a spawned process's truth is in --drive-record)")
    p.add_argument("--drive-record", metavar="DRIVE.mcap",
                   help="with --spawn-drive: the drive's own record (firmware-sim --record), for "
                        "hil audit LOG.mcap --against DRIVE.mcap")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.config import load_bench, parse_nodes
    from hil.host.link import DriveLost
    from hil.runs.bench import run_bench

    sets = list(args.sets)
    bench = load_bench(args.config, sets, seed=args.seed, nodes=parse_nodes(args.nodes))
    if args.live is not None:
        from hil.record.live import parse_address

        parse_address(args.live)   # a bad address: its error before anything starts
    if not args.truth_hz > 0:
        raise ValueError(f"--truth-hz must be > 0, got {args.truth_hz}")
    if args.drive_record and not args.spawn_drive:
        raise ValueError("--drive-record needs --spawn-drive (a drive of its own: firmware-sim --record)")
    try:
        out = run_bench(bench, args.config, sets, spawn=args.spawn_drive, drive_log=args.drive_log,
                        record=args.record, seed=args.seed, drive_record=args.drive_record,
                        truth_every_s=1.0 / args.truth_hz, live=args.live, live_wait_s=args.live_wait)
    except DriveLost as e:
        print(f"hil bench: {e}", file=sys.stderr)
        return 1
    several = len(out["axes"]) > 1
    emit(out, args.json, [
        f"bench {out['time_mode']} ({out['quantization']}), {len(out['axes'])} axes: over {out['sim_s']} s in "
        f"{out['wall_s']:.2f} s" if several else
        f"bench {out['time_mode']} ({out['quantization']}): ISE {out['ise']:.4f} over {out['sim_s']} s "
        f"in {out['wall_s']:.2f} s" + (f" (after start-up: {out['ise_after_startup']:.4f})"
                                        if out["ise_after_startup"] is not None else ""),
        *([f"  node {a['node_id']:2d}: ISE {a['ise']:.4f}"
           + (f" (after start-up {a['ise_after_startup']:.4f})" if a.get("ise_after_startup") is not None else "")
           + f"  cycles {a['cycles']}  misses {a['deadline_misses']}  late {a['late_effects']}  "
           f"lost frames {a['frames']['lost']}" + (f"  LOST: {a['lost']}" if "lost" in a else "")
           for a in out["axes"]] if several else []),
        f"  cycles {out['cycles']}  deadline misses {out['deadline_misses']}  bus load {out['bus_load_pct']:.1f} %",
        f"  frames tx {out['frames']['tx']} rx {out['frames']['rx']} rejected {out['frames']['rejected']} "
        f"lost {out['frames']['lost']}",
        f"  cycle us p50 {out['cycle_us']['p50']:.0f}  p99 {out['cycle_us']['p99']:.0f}  "
        f"max {out['cycle_us']['max']:.0f}  host CPU {out['host']['cpu_pct']} %",
        *([f"  drive CPU {out['drive']['cpu_pct']} %" + (
            f"  lag ms {out['drive']['lag_ms']}  overruns {out['drive']['overruns']}"
            if out["drive"]["lag_ms"] is not None else "")] if "drive" in out else []),
        *([f"  faults {json.dumps(_injected(out['faults']))}  incomplete windows {out['incomplete_windows']}  "
           f"unacked {out['unacked']}"] if "faults" in out else []),
    ])
    if out.get("lost_nodes"):
        print(f"hil bench: node(s) {', '.join(out['lost_nodes'])} lost: "
              + "; ".join(f"node {n}: {why}" for n, why in out["lost_nodes"].items()), file=sys.stderr)
        return 1
    return 0


def _injected(faults: dict) -> dict:
    """The faults injected, by direction and kind (without the layer's frame counts)."""
    return {d: {k: v for k, v in c.items() if k not in ("offered", "delivered", "held", "handshake")}
            for d, c in faults.items()}
