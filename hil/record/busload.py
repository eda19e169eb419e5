"""The bus load as the recorder saw it (/bus/load): each 100 ms of bus time, the share of it that
the recorded frames kept the bus busy (worst-case stuffing, hil.protocol.budget), and the
frames each way. Computed in the writer process, from the frames it writes anyway."""

from __future__ import annotations

import math

from hil.protocol.budget import frame_time_s

WINDOW_S = 0.1


class BusLoad:
    """Accumulates frames into windows of WINDOW_S s of bus time; add() returns each finished
    window's /bus/load record (or None)."""

    def __init__(self, bitrate: float = 1e6, data_bitrate: float | None = None, window_s: float = WINDOW_S):
        self.bitrate, self.data_bitrate, self.window_s = bitrate, data_bitrate, window_s
        self._start: float | None = None
        self._busy = 0.0
        self._count = {"tx": 0, "rx": 0}
        self._times: dict[tuple, float] = {}   # (bytes, extended, fd) -> s, at these bitrates

    def configure(self, cfg: dict) -> None:
        """Take the bitrates of a run's config (its link section), where it has them."""
        link = cfg.get("link") or {}
        self.bitrate = float(link.get("bitrate") or self.bitrate)
        self.data_bitrate = link.get("data_bitrate") or self.data_bitrate
        self._times.clear()

    def add(self, ts: float, n_bytes: int, extended: bool, fd: bool, direction: str) -> dict | None:
        """One frame at bus time ts (s); the window it closes, if any."""
        done = None
        if self._start is None:
            self._start = math.floor(ts / self.window_s) * self.window_s
        elif ts >= self._start + self.window_s:
            done = self.flush()
            self._start = math.floor(ts / self.window_s) * self.window_s
        key = (n_bytes, extended, fd)
        t = self._times.get(key)
        if t is None:
            try:
                t = frame_time_s(min(n_bytes, 64 if fd else 8), self.bitrate, extended=extended, fd=fd,
                                 data_bitrate=self.data_bitrate)
            except ValueError:   # (a frame no bus could carry: counted, not timed)
                t = 0.0
            self._times[key] = t
        self._busy += t
        self._count[direction] = self._count.get(direction, 0) + 1
        return done

    def flush(self) -> dict | None:
        """The open window's record (None when empty), and a fresh window."""
        if self._start is None or not any(self._count.values()):
            return None
        rec = {"t": self._start, "window_s": self.window_s, "load_pct": 100.0 * self._busy / self.window_s,
               "frames_tx": self._count.get("tx", 0), "frames_rx": self._count.get("rx", 0)}
        self._busy, self._count = 0.0, {"tx": 0, "rx": 0}
        self._start = None
        return rec
