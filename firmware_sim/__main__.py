"""`firmware-sim`: the drive emulator as its own process, on the bus of its bench config.

    firmware-sim --config configs/bench/lockstep-netns.yaml [--node-id N] [--log FILE]

Waits for the host's start command (Set_Axis_State closed loop), runs the scenario, prints its
summary as one JSON object and exits 0; exits 1 when no host starts it, 2 on a bad config.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys

import can


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="firmware-sim", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", required=True, metavar="FILE", help="bench config (run, bus, time mode, link)")
    ap.add_argument("--node-id", type=int, help="CAN node id (default: the config's node_id, else 0)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                    help="override a field, e.g. --set link.watchdog_timeout_s=0.2")
    ap.add_argument("--start-timeout", type=float, default=30.0, metavar="S", help="wait this long for the host")
    ap.add_argument("--log", metavar="FILE", help="log file (default: stderr)")
    args = ap.parse_args(argv)
    logging.basicConfig(filename=args.log, level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    from hil.config import ConfigError, load_bench

    try:
        sets = args.sets + ([f"node_id={args.node_id}"] if args.node_id is not None else [])
        bench = load_bench(args.config, sets)
    except ConfigError as e:
        print(f"firmware-sim: config error: {e}", file=sys.stderr)
        return 2
    from firmware_sim.drive import Drive
    from hil import rtsched

    rtsched.apply(bench.get("realtime", {}).get("drive"), "drive", "firmware-sim")   # affinity, SCHED_FIFO, mlockall
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    try:
        bus = can.Bus(**bench["bus"])
    except Exception as e:
        print(f"firmware-sim: cannot open bus {bench['bus']}: {e}", file=sys.stderr)
        return 2
    try:
        drive = Drive(bench, bus)
        summary = drive.run(args.start_timeout)
    finally:
        bus.shutdown()
    print(json.dumps(summary))
    return 0 if summary["started"] else 1


if __name__ == "__main__":
    sys.exit(main())
