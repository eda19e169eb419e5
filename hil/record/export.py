"""Export the frames of a record through python-can's writers (candump .log, Vector ASC, BLF)."""

from __future__ import annotations

from operator import itemgetter
from pathlib import Path

import can

from hil.record.audit import _msg
from hil.record.reader import Log

WRITERS = {"candump": can.CanutilsLogWriter, "asc": can.ASCWriter, "blf": can.BLFWriter}


def frames_of(log: Log) -> list[can.Message]:
    """The recorded frames as python-can messages (rx direction marked is_rx), in timestamp
    order: the record holds them in the order they were written, and a host writes what it sent
    from its own thread, possibly ahead of frames the drive sent earlier. A stable sort of the
    records on their bus timestamp (equal stamps keep the record's order), before any message
    is made; a record without direction reads as received."""
    out = []
    for rec in sorted(log.topic("/can/frames"), key=itemgetter("timestamp")):
        m = _msg(rec)
        m.is_rx = rec.get("direction") != "tx"
        m.channel = rec.get("channel") or "can0"
        out.append(m)
    return out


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
