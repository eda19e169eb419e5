"""Recorder: writes the MCAP record of a run as it goes (small zstd chunks, indexed, summary at finish).

Frames are queued (a list append) and written at the next flush(), which the host calls right
after it has answered a window, so the writing overlaps the drive's simulation instead of delaying
the answer. No writer thread: on one interpreter it would take the GIL from the host exactly when
frames arrive. A killed process loses the queued frames (one window at most), the open chunk
(chunk_size bytes of records) and the footer; reader.read_log recovers everything before that.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import can

from hil.protocol import codec as P
from hil.record.mcapfast import FastWriter
from hil.record.schemas import CHANNELS, pack_array

CHUNK_BYTES = 16 * 1024


def _b(v) -> str:
    return "true" if v else "false"


def frame_json(direction: str, m: can.Message, counter: int, channel: str, timestamp: float) -> bytes:
    """The /can/frames record of m, formatted directly (json.dumps costs twice as much on the hot path)."""
    return (f'{{"timestamp":{timestamp!r},"id":{m.arbitration_id},"is_rtr":{_b(m.is_remote_frame)},'
            f'"is_extended":{_b(m.is_extended_id)},"is_error":{_b(m.is_error_frame)},"is_fd":{_b(m.is_fd)},'
            f'"dlc":{m.dlc},"data":[{",".join(map(str, m.data))}],"direction":"{direction}",'
            f'"channel":{json.dumps(channel)},"counter":{counter}}}').encode()


class Recorder:
    """The MCAP writer of one run. Frames are decoded with the DBC when they belong to `node`."""

    def __init__(self, path: str | Path, node_id: int | None = None, chunk_size: int = CHUNK_BYTES,
                 bus_channel: str = ""):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")  # noqa: SIM115 - closed in finish()
        self._w = FastWriter(self._f, chunk_size=chunk_size)
        self._w.start(profile="", library="hil-bench")
        self._ch = {}
        for topic, schema in CHANNELS.items():
            sid = self._w.register_schema(name=schema["title"], encoding="jsonschema",
                                          data=json.dumps(schema).encode())
            self._ch[topic] = self._w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        self._codec = P.Codec(node_id) if node_id is not None else None
        self._counters = {"tx": 0, "rx": 0}
        self._seq = 0
        self.bus_channel = bus_channel
        self.bytes_written = 0
        self.closed = False
        self._pending: list[tuple] = []

    def _put(self, topic: str, obj: dict | bytes, log_time_ns: int | None = None) -> None:
        data = obj if isinstance(obj, bytes) else json.dumps(obj, separators=(",", ":")).encode()
        t = log_time_ns if log_time_ns is not None else time.time_ns()
        self._w.add_message(self._ch[topic], log_time=t, data=data, publish_time=t, sequence=self._seq)
        self._seq += 1

    def frame(self, direction: str, m: can.Message, name: str | None = None, signals: dict | None = None) -> None:
        """Queue a frame exactly as on the bus, and its decoded signals, for the next flush().

        name and signals: the frame already decoded by the caller (the host has decoded it);
        else the recorder decodes it with the DBC when it belongs to the recorder's node.
        """
        self._pending.append((direction, m, name, signals, float(m.timestamp or time.time())))

    def flush(self) -> None:
        """Write the queued frames."""
        pending, self._pending = self._pending, []
        for item in pending:
            self._write_frame(*item)

    def _write_frame(self, direction: str, m: can.Message, name, signals, ts: float) -> None:
        t_ns = int(ts * 1e9)
        self._put("/can/frames", frame_json(direction, m, self._counters[direction],
                                            str(self.bus_channel or m.channel or ""), ts), t_ns)
        self._counters[direction] += 1
        if name is None and self._codec is not None:
            try:
                f = self._codec.decode(m)
            except P.ProtocolError:
                return
            if f is not None:
                name, signals = f.name, f.signals
        if name is not None and "remote" not in signals:
            self._put("/can/signals", {"message": name, "node": (m.arbitration_id >> P.NODE_SHIFT) & P.NODE_MASK,
                                       "direction": direction, "signals": signals}, t_ns)

    def cycle(self, window, cycle, gains_seq: int | None = None, dt: float | None = None) -> None:
        self.flush()
        self._cycle(window, cycle, gains_seq, dt)

    def _cycle(self, window, cycle, gains_seq, dt) -> None:
        """One tuner decision with everything needed to re-run it (hil replay).

        The reference ahead is not stored: replay derives it from the recorded scenario, as the
        host did.
        """
        obj = {
            "step": cycle.step, "t": cycle.step * dt if dt else None,
            "window_seq": getattr(window, "seq", None), "gains_seq": gains_seq,
            "states": pack_array(window.states), "u": pack_array(window.u),
            "state_before": cycle.state_before, "theta_before": cycle.theta_before,
            "gains_before": cycle.gains_before, "theta": cycle.theta, "id_cost": cycle.id_cost,
            "gains": cycle.gains, "pred_cost": cycle.pred_cost, "pred_violations": cycle.pred_violations,
            "evaluations": cycle.evaluations, "id_us": cycle.id_us, "pred_us": cycle.pred_us,
        }
        self._put("/tuner/cycles", obj)

    def config(self, cfg: dict) -> None:
        self._put("/config", cfg)

    def trace(self, t0: float, columns: list[str], rows) -> None:
        self._put("/plant/trace", {"t": t0, "columns": columns, "rows": pack_array(rows)})

    def summary(self, s: dict) -> None:
        self.flush()
        self._put("/summary", s)

    def finish(self) -> None:
        if not self.closed:
            self.flush()
            self._w.finish()
            self.bytes_written = self._f.tell()
            self._f.close()
            self.closed = True
