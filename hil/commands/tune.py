"""The host tuner on its own, for a drive already on the bus (the emulator, or a real drive on can0).

    hil tune --config configs/bench/socketcan-vcan0.yaml

Attaches to the configured node (every axis of a multi-axis config, one tuner each; `--nodes
0,1,2` picks some), starts it in closed loop, answers every capture window with new gains until
stopped with SIGINT (Ctrl-C) or until the drive ends its run, then prints its summary and exits
0. A node that does not answer is reported by id while the others carry on (exit 1 at the end).
A drive that falls silent (link.drive_timeout_s) is waited for up to --drive-timeout S: when it
comes back (a restart, a reboot: heartbeats from the same node) the host attaches again and
tunes on; the summary's `drive_restarts` names each gap. After S s it is lost (exit 1).
It leaves the drive as it is: the last gains stay applied, nothing is reset. A drive that sends
heartbeats but no capture windows (a stock ODrive has none) gets a clear message and exit 3: no
tuning on missing data. Exit 1: the drive was lost.

--record LOG.mcap records the tune as `hil bench --record` does (frames, signals, tuner cycles
with their reasons, faults, config, summary); --record-split-s S rotates to LOG-001.mcap, ...
every S seconds, each file whole on its own with a link to the previous one. SIGINT and SIGTERM
end the tune and close the open file cleanly.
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
    p.add_argument("--drive-timeout", type=float, default=10.0, metavar="S",
                   help="how long to wait for a silent drive to come back before it is lost (default 10 s)")
    p.add_argument("--record", metavar="LOG.mcap", help="write the MCAP record (frames, cycles, config, summary)")
    p.add_argument("--record-split-s", type=float, metavar="S",
                   help="with --record: a new file every S seconds (LOG-001.mcap, ...), each whole on its own")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="[HOST:]PORT",
                   help="serve the record's channels live over the Foxglove WebSocket protocol (default "
                        "127.0.0.1:8765), with --record or without (not with --record-split-s)")
    p.add_argument("--live-wait", type=float, default=0.0, metavar="S",
                   help="with --live: wait up to S s for a client to subscribe before tuning starts")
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
    if args.drive_timeout < 0:
        raise ValueError(f"--drive-timeout must be >= 0, got {args.drive_timeout}")
    if args.record_split_s is not None and not args.record:
        raise ValueError("--record-split-s needs --record")
    if args.live is not None:
        from hil.record.live import parse_address

        parse_address(args.live)
        if args.record_split_s is not None:
            raise ValueError("--live serves one run's channels: use it with --record (one file) or alone, "
                             "not with --record-split-s")
    recorder = _recorder(args, bench)   # (its writer process starts before the host's SCHED_FIFO, not under it)
    rtsched.apply(bench.get("realtime", {}).get("host"), "host", "hil tune")   # affinity, SCHED_FIFO, mlockall
    stop = threading.Event()
    stopped_by: list[str] = []

    def on_signal(signum, _frame):
        stopped_by.append(signal.Signals(signum).name)
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    bus = open_bus(bench, host=True)
    out = None
    try:
        host = Hosts(bench, bus, recorder=recorder)
        try:
            host.attach()
            host.start()
            wait = args.extension_timeout or 3 * bench["run"]["tuner"]["period_s"] + 0.5
            host.run(stop=stop, require_windows_s=wait, come_back_s=args.drive_timeout)
        except NotABenchDrive as e:
            print(f"hil tune: {e}", file=sys.stderr)
            return 3
        except DriveLost as e:
            print(f"hil tune: {e}", file=sys.stderr)
            return 1
        out = host.summary()
        out["stopped_by"] = stopped_by[0] if stopped_by else "drive finished"
        if recorder is not None:
            if args.record:
                out["log"] = getattr(recorder, "files", [args.record])
            if getattr(recorder, "live_address", None):
                out["live"] = "ws://{}:{}".format(*recorder.live_address)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        bus.shutdown()
        if recorder is not None:
            if out is not None:
                recorder.summary(out)
            recorder.finish()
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


def _recorder(args: argparse.Namespace, bench: dict):
    """The tune's record (None without --record or --live): one file, or a new one every
    --record-split-s; with --live, served live too (or only)."""
    if not args.record and args.live is None:
        return None
    from hil.record.live import announce
    from hil.record.split import SplitRecorder
    from hil.record.writer import Recorder

    kw = {"node_id": bench["node_id"] if len(bench["axes"]) == 1 else None,
          "bus_channel": str(bench["bus"].get("channel", ""))}
    if args.record_split_s:
        rec = SplitRecorder(args.record, args.record_split_s, **kw)
    else:
        rec = Recorder(args.record, live=args.live, **kw)
        if rec.live_address:
            announce(*rec.live_address)
            if args.live_wait > 0 and not rec.wait_for_client(args.live_wait):
                print(f"hil tune: no live client subscribed within {args.live_wait} s: tuning starts all the same",
                      file=sys.stderr)
    rec.config(bench)
    return rec
