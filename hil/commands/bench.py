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
Exit 0 when the scenario completed; 1 when the drive is lost; 2 on a bad config.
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
    p.add_argument("--seed", type=int, help="seed of the run (overrides run.seed)")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a field: link.*, bus.*, node_id, time_mode, or motor./scenario./tuner.*")
    p.add_argument("--drive-log", metavar="FILE",
                   help="where a spawned firmware-sim process logs (default: a temp file, kept only if the run fails)")
    p.add_argument("--record", metavar="LOG.mcap", help="write the run's MCAP record (frames, cycles, config, summary)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    from hil import rtsched
    from hil.bench import Host, open_bus, spawn_drive
    from hil.config import load_bench
    from hil.link import DriveLost

    sets = list(args.sets) + ([f"run.seed={args.seed}"] if args.seed is not None else [])
    bench = load_bench(args.config, sets)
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
        recorder = Recorder(args.record, node_id=bench["node_id"], bus_channel=str(bench["bus"].get("channel", "")),
                            background=in_process_drive)
        recorder.config(bench)
    bus = open_bus(bench, host=True)
    try:
        host = Host(bench, bus, recorder=recorder)
        if args.spawn_drive:
            drive, drive_out = spawn_drive(bench, args.config, sets, log_path)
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
            out["ise_after_startup"] = _ise_after_startup(drive_summary, drive_out)
        if recorder is not None and not recorder.closed:
            if "out" in locals():
                out["log"] = args.record
                recorder.summary(out)
            recorder.finish()
    if drive_summary:
        out["drive"] = drive_figures(drive_summary)
        if not drive_process:   # the drive was a thread of this process: its CPU is not the host's
            out["host"]["cpu_s"] = round(out["host"]["cpu_s"] - drive_summary.get("cpu_s", 0.0), 4)
            out["host"]["cpu_pct"] = round(100.0 * out["host"]["cpu_s"] / out["wall_s"], 1) if out["wall_s"] else None
    out["config"] = args.config
    if args.drive_log:
        out["drive_log"] = args.drive_log
    elif log_path is not None:
        log_path.unlink(missing_ok=True)   # the run went well: no temp file left behind
    emit(out, args.json, [
        f"bench {out['time_mode']} ({out['quantization']}): ISE {out['ise']:.4f} over {out['sim_s']} s "
        f"in {out['wall_s']:.2f} s" + (f" (after start-up: {out['ise_after_startup']:.4f})"
                                        if out["ise_after_startup"] is not None else ""),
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
    return 0


def _injected(faults: dict) -> dict:
    """The faults injected, by direction and kind (without the layer's frame counts)."""
    return {d: {k: v for k, v in c.items() if k not in ("offered", "delivered", "held", "handshake")}
            for d, c in faults.items()}


def drive_figures(summary: dict) -> dict:
    """The spawned drive's own figures: CPU (% of one core over its scenario) and, in real time,
    how far the wall clock ran ahead of its simulated time (lag_ms p50 / p99 / max over its events,
    overruns, behind_ms: the schedule shifts in all); null lag in lockstep."""
    rt = summary.get("realtime") or {}
    return {"cpu_pct": summary.get("cpu_pct"), "lag_ms": rt.get("lag_ms"), "overruns": rt.get("overruns"),
            "behind_ms": rt.get("behind_ms"), "ise": summary.get("ise"), "fallback": summary.get("fallback"),
            "fallback_step": summary.get("fallback_step"),
            **{k: summary.get(k) for k in ("rejected", "unpaired_gains", "stale_gains", "repeated_answers",
                                           "lockstep_syncs", "deadline_misses")}}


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
        return json.loads(lines[-1]) if lines else None
    except json.JSONDecodeError:
        return None


def _ise_after_startup(drive_summary: dict | None, drive_out: dict | None) -> float | None:
    """The drive's true ISE from the end of the first tuning period on (rad^2/s), from its summary;
    for a drive in this process, from its runner if its summary does not carry it."""
    value = (drive_summary or {}).get("ise_after_startup")
    if value is None and drive_out and "drive" in drive_out and drive_summary is not None:
        value = drive_out["drive"].runner.ise_after_startup
    return value
