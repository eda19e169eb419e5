"""The host tuner on its own, for a drive already on the bus (the emulator, or a real drive on can0).

    hil tune --config configs/bench/socketcan-vcan0.yaml

Attaches to the configured node (every axis of a multi-axis config, one tuner each; `--nodes
0,1,2` picks some), starts it in closed loop, answers every capture window with new gains until
stopped with SIGINT (Ctrl-C) or until the drive ends its run, then prints its summary and exits
0. A node that does not answer is reported by id while the others carry on (exit 1 at the end).
It leaves the drive as it is: the last gains stay applied, nothing is reset. A drive that sends
heartbeats but no capture windows (a stock ODrive has none) gets a clear message and exit 3: no
tuning on missing data. Exit 1: the drive was lost.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from hil.commands.common import emit

HELP = "tune a drive already on the bus until SIGINT"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", required=True, metavar="FILE", help="bench config: run (tuner), bus, node id, link")
    p.add_argument("--node-id", type=int, help="CAN node id (overrides node_id; a multi-axis config: that axis)")
    p.add_argument("--nodes", metavar="N,M", help="the axes to tune, by node id (default: every axis of the config)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE", help="override a field")
    p.add_argument("--extension-timeout", type=float, metavar="S",
                   help="seconds to wait for the first capture window (default: 3 tuning periods + 0.5 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil.config import load_bench, parse_nodes
    from hil.host import rtsched
    from hil.host.axes import Hosts
    from hil.host.axis import NotABenchDrive
    from hil.host.drive_process import open_bus
    from hil.host.link import DriveLost

    nodes = [args.node_id] if args.node_id is not None else parse_nodes(args.nodes)
    bench = load_bench(args.config, list(args.sets), nodes=nodes)
    rtsched.apply(bench.get("realtime", {}).get("host"), "host", "hil tune")   # affinity, SCHED_FIFO, mlockall
    stop = threading.Event()
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    bus = open_bus(bench, host=True)
    try:
        host = Hosts(bench, bus)
        try:
            host.attach()
            host.start()
            wait = args.extension_timeout or 3 * bench["run"]["tuner"]["period_s"] + 0.5
            host.run(stop=stop, require_windows_s=wait)
        except NotABenchDrive as e:
            print(f"hil tune: {e}", file=sys.stderr)
            return 3
        except DriveLost as e:
            print(f"hil tune: {e}", file=sys.stderr)
            return 1
        out = host.summary()
    finally:
        signal.signal(signal.SIGINT, previous)
        bus.shutdown()
    out["stopped_by"] = "SIGINT" if stop.is_set() else "drive finished"
    nodes = ", ".join(str(a["node_id"]) for a in out["axes"])
    emit(out, args.json, [
        f"tuned node(s) {nodes}: {out['cycles']} cycles, deadline misses {out['deadline_misses']}, "
        f"stopped by {out['stopped_by']}",
        f"  last ISE reported {out['ise']}  cycle us p50 {out['cycle_us']['p50']:.0f} "
        f"p99 {out['cycle_us']['p99']:.0f} max {out['cycle_us']['max']:.0f}",
        f"  late effects {out['late_effects']}  frames lost {out['frames']['lost']}  "
        f"host CPU {out['host']['cpu_pct']} % of a core  hypervisor steal {out['cpu_steal_ms']} ms",
    ])
    if out.get("lost_nodes"):
        print(f"hil tune: node(s) {', '.join(out['lost_nodes'])} lost: "
              + "; ".join(f"node {n}: {why}" for n, why in out["lost_nodes"].items()), file=sys.stderr)
        return 1
    return 0
