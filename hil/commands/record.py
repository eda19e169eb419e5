"""A passive recorder of any bus, beside a real drive (like `candump -l`, into MCAP).

    hil record --bus configs/bus/can0.yaml --out LOG.mcap [--node-id 0] [--duration S]

Records every frame with its bus timestamp (and the bench protocol's decoded signals for
`--node-id`) until SIGINT (Ctrl-C) or --duration, then closes the file cleanly and prints a summary.
"""

from __future__ import annotations

import argparse
import signal
import threading
import time

from hil.commands.common import emit

HELP = "record a bus passively into MCAP until SIGINT"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", required=True, metavar="FILE", help="bus config: can.Bus arguments (configs/bus/*.yaml)")
    p.add_argument("--out", required=True, metavar="LOG.mcap")
    p.add_argument("--node-id", type=int, default=0, help="decode this node's bench protocol (default 0)")
    p.add_argument("--duration", type=float, metavar="S", help="stop after S seconds")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.config import bus_section
    from hil.host.drive_process import open_bus
    from hil.record.writer import Recorder

    bus_cfg, _ = bus_section(args.bus, None, args.bus)
    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    bus = open_bus({"bus": bus_cfg})
    rec = Recorder(args.out, node_id=args.node_id, bus_channel=str(bus_cfg.get("channel", "")))
    rec.config({"bus": bus_cfg, "node_id": args.node_id, "passive": True})
    n = 0
    t0 = time.monotonic()
    try:
        while not stop.is_set() and (args.duration is None or time.monotonic() - t0 < args.duration):
            m = bus.recv(0.1)
            if m is not None:
                rec.frame("rx", m)
                n += 1
                if n % 64 == 0:
                    rec.flush()
    finally:
        signal.signal(signal.SIGINT, previous)
        rec.summary({"frames": {"tx": 0, "rx": n}, "wall_s": time.monotonic() - t0})
        rec.finish()
        bus.shutdown()
    out = {"frames": n, "out": args.out, "bytes": rec.bytes_written, "stopped_by": "SIGINT" if stop.is_set() else
           "duration"}
    emit(out, args.json, [f"recorded {n} frames -> {args.out} ({rec.bytes_written} bytes)"])
    return 0
