"""A bench run: one scenario against a drive over CAN (`hil bench`), the drive spawned or present.

This is the one layer of the host that may start the emulator in its own process's thread (for
python-can's in-process virtual bus); everything below it (hil.host) never imports firmware_sim.
"""

from __future__ import annotations

import logging
import tempfile
from pathlib import Path

from hil.host import rtsched
from hil.host.axes import Hosts
from hil.host.drive_process import axis_drive_figures, drive_figures, open_bus, reap, spawn_drive_process
from hil.host.link import DriveLost

log = logging.getLogger("hil.host")


def spawn_drive(bench: dict, config_path: str, sets: list[str], log_path: Path | None, seed: int | None = None,
                record: str | None = None):
    """Start the drive emulator with every axis of `bench`: a thread for the in-process virtual
    bus, else a `firmware-sim` process; record: the drive's own record. Returns (thread or
    process, {"drives": {node: Drive}, "summary": firmware_sim.axes.run_axes's, once it ends}
    for a thread, else None)."""
    if bench["bus"]["interface"] == "virtual":
        from firmware_sim.start import start_drive_thread

        return start_drive_thread(bench, open_bus(bench), record=record)
    return spawn_drive_process(bench, config_path, sets, log_path, seed=seed, record=record), None


def run_bench(bench: dict, config_path: str, sets: list[str], *, spawn: bool = False, drive_log: str | None = None,
              record: str | None = None, seed: int | None = None, drive_record: str | None = None,
              truth_every_s: float = 1e-3, live: str | None = None, live_wait_s: float = 0.0) -> dict:
    """Run the scenario of `bench` against its drive(s): Hosts' summary, with the spawned drive's
    figures (`drive`, and `ise_after_startup`), `config`, `log` when recording, `drive_log`;
    drive_record: the spawned drive's own record (firmware_sim.record); truth_every_s: with record
    and the drive in this process, /plant/truth's spacing (s); live: "[HOST:]PORT" of a live view
    of the same channels (hil.record.live), with or without record; live_wait_s: wait that long
    for a live client to subscribe before the run starts.
    Raises DriveLost (its message names the drive's log)."""
    drive = drive_out = None
    drive_process = spawn and bench["bus"]["interface"] != "virtual"   # else a thread logging here
    log_path = None
    if drive_log:
        log_path = Path(drive_log)
    elif drive_process:
        log_path = Path(tempfile.mkstemp(prefix="firmware-sim-", suffix=".log")[1])
    recorder = None
    if record or live:
        from hil.record.live import announce
        from hil.record.writer import Recorder

        # where the spare CPU is: in lockstep with the drive in another process the host idles
        # while the drive simulates, so it writes the record itself; with the drive in this process
        # (virtual bus), a writer process takes the work off the interpreter both share; in real
        # time a writer process keeps the record off the host's deadlines, and closes the file
        # whole should the host die
        in_process_drive = spawn and bench["bus"]["interface"] == "virtual"
        one = len(bench["axes"]) == 1   # (several axes: the host hands every frame over decoded)
        recorder = Recorder(record, node_id=bench["node_id"] if one else None,
                            bus_channel=str(bench["bus"].get("channel", "")),
                            background=in_process_drive or bench["time_mode"] == "realtime", live=live)
        if recorder.live_address:
            announce(*recorder.live_address)
            if live_wait_s > 0 and not recorder.wait_for_client(live_wait_s):
                log.warning("no live client subscribed within %s s: the run starts all the same", live_wait_s)
        recorder.config(bench)
    bus = open_bus(bench, host=True)
    try:
        host = Hosts(bench, bus, recorder=recorder)
        if spawn:
            drive, drive_out = spawn_drive(bench, config_path, sets, log_path, seed=seed, record=drive_record)
            if recorder is not None and drive_out is not None and not drive_record:
                record_truth_here(recorder, drive_out["drives"].values(), truth_every_s)
        # the host's affinity, SCHED_FIFO, memory lock (realtime.host), after the spawn: a child
        # process would inherit them (the drive's own are realtime.drive, applied by firmware-sim)
        rtsched.apply(bench.get("realtime", {}).get("host"), "host", "hil bench")
        try:
            host.attach(starting=drive.poll if drive_process and drive is not None else None)
            host.start()
            host.run()
        except DriveLost as e:
            raise DriveLost(f"{e}; drive log: {log_path or 'n/a'}") from None
        out = host.summary()
    finally:
        bus.shutdown()
        drive_summary = reap(drive, drive_out)
        if "out" in locals():
            add_ise_after_startup(out, drive_summary, drive_out)
        if recorder is not None and not recorder.closed:
            if "out" in locals():
                if record:
                    out["log"] = record
                if recorder.live_address:
                    out["live"] = "ws://{}:{}".format(*recorder.live_address)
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
    out["config"] = config_path
    if drive_log:
        out["drive_log"] = drive_log
    elif log_path is not None:
        log_path.unlink(missing_ok=True)   # the run went well: no temp file left behind
    return out


def record_truth_here(recorder, drives, every_s: float) -> None:
    """The truth of drives in this process (the in-process bus) into the host's record:
    /plant/truth every every_s (s). (A drive started before its host's start stays idle: nothing
    is missed.)"""
    from firmware_sim.record import HostTruth, attach_truth

    for d in drives:
        attach_truth(HostTruth(recorder), d, every_s)


def add_ise_after_startup(out: dict, drive_summary: dict | None, drive_out: dict | None) -> None:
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
