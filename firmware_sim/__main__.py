"""`firmware-sim`: the drive emulator as its own process, on the bus of its bench config.

    firmware-sim --config configs/bench/lockstep-netns.yaml [--nodes N,M] [--log FILE]

Emulates every axis of the config (`--nodes` picks some; `--node-id N` is one axis, or the node
id of a single-axis config) in one process on one bus. Waits for the host's start commands
(Set_Axis_State closed loop), runs the scenarios together, prints the summary as one JSON
object (one axis: its Drive summary; several: {"axes": [...], "cpu_pct", "realtime", ...}) and
exits 0; exits 1 when no host starts it, 2 on a bad config. --record DRIVE.mcap writes the
drive's own record (firmware_sim.record), for `hil audit HOST.mcap --against DRIVE.mcap`.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="firmware-sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, metavar="FILE", help="bench config (run, bus, time mode, link)")
    ap.add_argument("--node-id", type=int, help="one axis: its CAN node id (a single-axis config: overrides node_id)")
    ap.add_argument("--nodes", metavar="N,M", help="the axes to emulate, by node id (default: every axis)")
    ap.add_argument("--seed", type=int, help="seed of the run (axis i of a multi-axis config: seed + i)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                    help="override a field, e.g. --set link.watchdog_timeout_s=0.2")
    ap.add_argument("--start-timeout", type=float, default=30.0, metavar="S", help="wait this long for the host")
    ap.add_argument("--log", metavar="FILE", help="log file (default: stderr)")
    ap.add_argument("--record", metavar="DRIVE.mcap",
                    help="the drive's own record: frames as received and sent, gains decisions, watchdog, truth "
                         "(for hil audit HOST.mcap --against DRIVE.mcap)")
    ap.add_argument("--record-every", type=float, default=1e-3, metavar="S",
                    help="with --record: the truth trace's sample spacing (default 1e-3 s: 1 kHz)")
    args = ap.parse_args(argv)
    if args.record_every <= 0:
        ap.error(f"--record-every must be > 0 s, got {args.record_every}")
    logging.basicConfig(filename=args.log, level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from hil.config import ConfigError, load_bench, parse_nodes

    try:
        nodes = [args.node_id] if args.node_id is not None else parse_nodes(args.nodes)
        bench = load_bench(args.config, args.sets, seed=args.seed, nodes=nodes)
    except ConfigError as e:
        print(f"firmware-sim: config error: {e}", file=sys.stderr)
        return 2
    from firmware_sim.axes import run_axes
    from firmware_sim.record import finish_record, record_drives
    from firmware_sim.start import build_drives
    from hil.host import rtsched

    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        from hil.bus.open import open_can

        bus = open_can(bench["bus"])
    except Exception as e:
        print(f"firmware-sim: cannot open bus {bench['bus']}: {e}", file=sys.stderr)
        return 2
    drives = build_drives(bench, bus)
    rec = record_drives(args.record, bench, drives, args.record_every)   # (its writer starts before SCHED_FIFO)
    rtsched.apply(bench.get("realtime", {}).get("drive"), "drive", "firmware-sim")   # affinity, SCHED_FIFO, mlockall
    try:
        out = run_axes(drives, args.start_timeout)
        finish_record(rec, drives, out)
    finally:
        bus.shutdown()
    print(json.dumps(out["axes"][0] if len(out["axes"]) == 1 else out))
    return 0 if out["started"] else 1


if __name__ == "__main__":
    sys.exit(main())
