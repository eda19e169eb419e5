"""Making the drives of a bench config on one bus, and running them in a thread of the host's
process (for python-can's in-process virtual bus); `firmware-sim` runs them in its own."""

from __future__ import annotations

import threading

import can

from firmware_sim.axes import SharedBus, run_axes
from firmware_sim.drive import Drive
from firmware_sim.record import finish_record, record_drives
from hil.config import axis_view


def build_drives(bench: dict, bus: can.BusABC) -> list[Drive]:
    """One Drive per axis of `bench` on `bus` (several axes share it through SharedBus)."""
    nodes = [a["node_id"] for a in bench["axes"]]
    if len(nodes) == 1:
        return [Drive(bench, bus)]
    shared = SharedBus(bus, nodes)
    return [Drive(axis_view(bench, n), shared.port(n)) for n in nodes]


def start_drive_thread(bench: dict, bus: can.BusABC, record: str | None = None) -> tuple[threading.Thread, dict]:
    """Run every axis of `bench` on `bus` (which the thread shuts down when its scenario ends);
    record: the drive's own record (firmware_sim.record). Returns (thread, {"drives": {node:
    Drive}, "summary": run_axes's, once it ends})."""
    drives = build_drives(bench, bus)
    rec = record_drives(record, bench, drives)
    out: dict = {"drives": {d.codec.node: d for d in drives}}

    def target():
        try:
            out["summary"] = run_axes(drives)
            finish_record(rec, drives, out["summary"])
        finally:
            bus.shutdown()

    th = threading.Thread(target=target, name="drive", daemon=True)
    th.start()
    return th, out
