"""A record that rotates to numbered files, each whole on its own (`hil tune --record-split-s`).

LOG.mcap, then LOG-001.mcap, LOG-002.mcap, ...: every file has its own schemas, the run's config,
a summary of its own part (its frames and cycles, and `split`: its index, the previous and the
next file) and, from the second on, a Metadata record "hil-bench split" naming the previous file.
The last file's summary also carries the whole run's (`run`). A file is closed at a received
frame or after a tuner cycle once it is split_s old, so a cycle and its gains frames are always
in one file; the gains in flight at a split are acknowledged in the next file, and `hil audit`
lists them as cut off at the split.
"""

from __future__ import annotations

import time
from pathlib import Path

import can

from hil.record.writer import Recorder


class SplitRecorder:
    """Recorder's calls, over a new file every split_s (s of wall clock)."""

    def __init__(self, path: str | Path, split_s: float, **recorder_kwargs):
        if not split_s > 0:
            raise ValueError(f"--record-split-s must be > 0, got {split_s}")
        self.base = Path(path)
        self.split_s = split_s
        self.kw = recorder_kwargs
        self.files: list[str] = []
        self._cfg: dict | None = None
        self.closed = False
        self.bytes_written = 0
        self._open()

    def _name(self, i: int) -> Path:
        return self.base if i == 0 else self.base.with_name(f"{self.base.stem}-{i:03d}{self.base.suffix}")

    def _open(self) -> None:
        path = self._name(len(self.files))
        self.rec = Recorder(path, **self.kw)
        if self.files:
            self.rec.metadata("hil-bench split", {"index": str(len(self.files)), "previous": Path(self.files[-1]).name})
        self.files.append(str(path))
        self.t_open = time.monotonic()
        self.counts = {"tx": 0, "rx": 0}
        self.cycles = 0
        if self._cfg is not None:
            self.rec.config(self._cfg)

    def _part(self, nxt: str | None) -> dict:
        """This file's own summary: what audit checks against the file alone."""
        i = len(self.files) - 1
        return {"cycles": self.cycles, "frames": dict(self.counts),
                "split": {"index": i, "previous": Path(self.files[i - 1]).name if i else None,
                          "next": nxt}}

    def _due(self) -> bool:
        return time.monotonic() - self.t_open >= self.split_s

    def _rotate(self) -> None:
        old = self.rec
        old.summary(self._part(self._name(len(self.files)).name))
        old.finish()
        self.bytes_written += old.bytes_written
        self._open()

    @property
    def path(self) -> Path:
        return self.rec.path

    def frame(self, direction: str, m: can.Message, name: str | None = None, signals: dict | None = None) -> None:
        if direction == "rx" and self._due():   # (before a window's answer: its gains go to the new file)
            self._rotate()
        self.counts[direction] = self.counts.get(direction, 0) + 1
        self.rec.frame(direction, m, name, signals)

    def cycle(self, *args, **kwargs) -> None:
        self.cycles += 1
        self.rec.cycle(*args, **kwargs)

    def flush(self, force: bool = False) -> None:
        self.rec.flush(force)
        if self._due():   # (after a cycle: its frames and it are in this file)
            self._rotate()

    def metadata(self, name: str, data: dict[str, str]) -> None:
        self.rec.metadata(name, data)

    def config(self, cfg: dict) -> None:
        self._cfg = cfg
        self.rec.config(cfg)

    def fault(self, event: dict) -> None:
        self.rec.fault(event)

    def trace(self, t0: float, columns: list[str], rows) -> None:
        self.rec.trace(t0, columns, rows)

    def summary(self, s: dict) -> None:
        self.rec.summary({**self._part(None), "run": s, "files": list(self.files)})

    def finish(self, timeout_s: float = 60.0) -> None:
        if self.closed:
            return
        self.rec.finish(timeout_s)
        self.bytes_written += self.rec.bytes_written
        self.closed = True
