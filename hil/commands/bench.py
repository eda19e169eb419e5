"""Run one scenario against a drive over CAN and report what the bus and the tuner did.

Examples:
  hil bench --config configs/bench/lockstep-virtual.yaml --spawn-drive --json
  hil bench --config configs/bench/lockstep-netns.yaml --spawn-drive --json   # inside the netns
  hil bench --config configs/bench/socketcan-vcan0.yaml --json                # a drive already on vcan0
  hil bench --config ... --set link.quantization=exact --set link.model_latency=false

The JSON has ise (the drive's ground-truth metrics), ise_after_startup (rad^2/s from the end of
the first tuning period on, from the drive's own summary: only with --spawn-drive, else null),
wall_s, sim_s, cycles, deadline_misses, late_effects (gains that took effect after their
modelled arrival: real time only), frames (tx, rx, rejected, lost), bus_load_pct (worst-case
stuffing), cycle_us (p50, p99, max), cpu_steal_ms (CPU time the hypervisor took from this
machine during the run; null off Linux), host {cpu_pct} (this process's CPU over the run, % of
one core, less a drive thread's) and, with --spawn-drive, drive {cpu_pct, lag_ms {p50, p99,
max}, overruns, behind_ms} (its real-time figures: how far the wall clock ran ahead of its
simulated time at its events; lag null in lockstep).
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
import tempfile
from pathlib import Path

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
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil import rtsched
    from hil.bench import open_bus, spawn_drive
    from hil.config import load_bench, parse_nodes
    from hil.hosts import Hosts
    from hil.link import DriveLost

    sets = list(args.sets)
    bench = load_bench(args.config, sets, seed=args.seed, nodes=parse_nodes(args.nodes))
    drive = drive_out = None
    drive_process = args.spawn_drive and bench["bus"]["interface"] != "virtual"   # else a thread logging here
    log_path = None
    if args.drive_log:
        log_path = Path(args.drive_log)
    elif drive_process:
        log_path = Path(tempfile.mkstemp(prefix="firmware-sim-", suffix=".log")[1])
    recorder = None
    if args.record:
        from hil.record.writer import Recorder

        # where the spare CPU is: with the drive in another process the host idles while the drive
        # simulates, so it writes the record itself; with the drive in this process (virtual bus),
        # a writer process takes the work off the interpreter both share
        in_process_drive = args.spawn_drive and bench["bus"]["interface"] == "virtual"
        one = len(bench["axes"]) == 1   # (several axes: the host hands every frame over decoded)
        recorder = Recorder(args.record, node_id=bench["node_id"] if one else None,
                            bus_channel=str(bench["bus"].get("channel", "")), background=in_process_drive)
        recorder.config(bench)
    bus = open_bus(bench, host=True)
    try:
        host = Hosts(bench, bus, recorder=recorder)
        if args.spawn_drive:
            drive, drive_out = spawn_drive(bench, args.config, sets, log_path, seed=args.seed)
        # the host's affinity, SCHED_FIFO, memory lock (realtime.host), after the spawn: a child
        # process would inherit them (the drive's own are realtime.drive, applied by firmware-sim)
        rtsched.apply(bench.get("realtime", {}).get("host"), "host", "hil bench")
        try:
            host.attach()
            host.start()
            host.run()
        except DriveLost as e:
            print(f"hil bench: {e}; drive log: {log_path or 'n/a'}", file=sys.stderr)
            return 1
        out = host.summary()
    finally:
        bus.shutdown()
        drive_summary = _reap(drive, drive_out)
        if "out" in locals():
            _add_ise_after_startup(out, drive_summary, drive_out)
        if recorder is not None and not recorder.closed:
            if "out" in locals():
                out["log"] = args.record
                recorder.summary(out)
            recorder.finish()
    if drive_summary:
        out["drive"] = drive_figures(drive_summary)
        if len(out["axes"]) > 1:
            by_node = {s.get("node_id"): s for s in drive_summary["axes"]}
            for a in out["axes"]:
                a["drive"] = axis_drive_figures(by_node.get(a["node_id"], {}))
        if not drive_process:   # the drive was a thread of this process: its CPU is not the host's
            out["host"]["cpu_s"] = round(out["host"]["cpu_s"] - drive_summary.get("cpu_s", 0.0), 4)
            out["host"]["cpu_pct"] = round(100.0 * out["host"]["cpu_s"] / out["wall_s"], 1) if out["wall_s"] else None
    out["config"] = args.config
    if args.drive_log:
        out["drive_log"] = args.drive_log
    elif log_path is not None:
        log_path.unlink(missing_ok=True)   # the run went well: no temp file left behind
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


def axis_drive_figures(summary: dict) -> dict:
    """One emulated axis's own counters and outcome (several axes: each entry's `drive`)."""
    return {k: summary.get(k) for k in ("ise", "fallback", "fallback_step", "rejected", "unpaired_gains",
                                        "stale_gains", "repeated_answers", "lockstep_syncs", "deadline_misses")}


def drive_figures(summary: dict) -> dict:
    """The spawned drive's own figures: CPU (% of one core over its scenario) and, in real time,
    how far the wall clock ran ahead of its simulated time (lag_ms p50 / p99 / max over its events,
    overruns, behind_ms: the schedule shifts in all); null lag in lockstep."""
    rt = summary.get("realtime") or {}
    figures = {"cpu_pct": summary.get("cpu_pct"), "lag_ms": rt.get("lag_ms"), "overruns": rt.get("overruns"),
               "behind_ms": rt.get("behind_ms")}
    if len(summary["axes"]) == 1:
        figures.update(axis_drive_figures(summary["axes"][0]))
    return figures


def _reap(drive, drive_out: dict | None) -> dict | None:
    """Wait for a spawned drive; its summary (Drive.summary: a thread's, or the JSON line a
    firmware-sim process prints last), None when there is none."""
    if drive is None:
        return None
    if hasattr(drive, "join"):
        drive.join(10)
        return (drive_out or {}).get("summary")
    try:
        text, _ = drive.communicate(timeout=10)
    except Exception:
        drive.kill()
        drive.communicate()
        return None
    lines = (text or "").strip().splitlines()
    try:
        s = json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        return None
    if s is not None and "axes" not in s:   # one axis: firmware-sim prints its Drive summary
        s = {"axes": [s], "cpu_pct": s.get("cpu_pct"), "realtime": s.get("realtime"), "started": s.get("started")}
    return s


def _add_ise_after_startup(out: dict, drive_summary: dict | None, drive_out: dict | None) -> None:
    """Each axis's true ISE from the end of its first tuning period on (rad^2/s), from the
    drive's summary (for a drive in this process, from its runner); null without a spawned
    drive. One axis: also at the top level."""
    by_node = {s.get("node_id"): s for s in (drive_summary or {}).get("axes", [])}
    drives = (drive_out or {}).get("drives", {})
    for a in out["axes"]:
        value = by_node.get(a["node_id"], {}).get("ise_after_startup")
        if value is None and a["node_id"] in drives and drive_summary is not None:
            value = drives[a["node_id"]].runner.ise_after_startup
        a["ise_after_startup"] = value
    if len(out["axes"]) == 1:
        out["ise_after_startup"] = out["axes"][0]["ise_after_startup"]
