"""Export the frames of a record through python-can's writers (candump .log, Vector ASC, BLF)."""

from __future__ import annotations

from pathlib import Path

import can

from hil.record.audit import _msg
from hil.record.reader import Log

WRITERS = {"candump": can.CanutilsLogWriter, "asc": can.ASCWriter, "blf": can.BLFWriter}


def frames_of(log: Log) -> list[can.Message]:
    """The recorded frames as python-can messages (rx direction marked is_rx), in timestamp
    order (the record holds them in the order they were written: a host may write what it sent
    before frames the drive sent earlier)."""
    out = []
    for rec in log.topic("/can/frames"):
        m = _msg(rec)
        m.is_rx = rec["direction"] == "rx"
        m.channel = rec.get("channel") or "can0"
        out.append(m)
    return sorted(out, key=lambda m: m.timestamp)   # (stable: equal stamps keep the record's order)


def export(log: Log, fmt: str, out: str | Path) -> int:
    if fmt not in WRITERS:
        raise ValueError(f"unknown export format {fmt!r}; known: {', '.join(WRITERS)}")
    msgs = frames_of(log)
    writer = WRITERS[fmt](str(out)) if fmt != "candump" else can.CanutilsLogWriter(str(out), channel="can0")
    try:
        for m in msgs:
            writer.on_message_received(m)
    finally:
        writer.stop()
    return len(msgs)
