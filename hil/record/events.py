"""The record's /log channel (foxglove.Log): what happened, in words, where Foxglove's Log panel
shows it.

Three sources: every record of the project's loggers ("hil", "firmware_sim") while a Recorder is
open (LogBridge: deadline misses, late effects, drives lost and found, watchdog fallbacks, windows
kept out), one line per tuner decision (cycle_line: gains changed or kept, and why) and one per
fault injected (fault_line).
"""

from __future__ import annotations

import logging
import time

from hil.record.schemas import LOG_LEVELS

LOGGERS = ("hil", "firmware_sim")   # the project's loggers, bridged to /log while a record is open


def log_message(level: str, message: str, name: str, t_ns: int | None = None, file: str | None = None,
                line: int | None = None) -> tuple[dict, int]:
    """(the foxglove.Log object, its time ns) of one line; level one of schemas.LOG_LEVELS."""
    t_ns = time.time_ns() if t_ns is None else t_ns
    obj = {"timestamp": {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000},
           "level": LOG_LEVELS[level], "message": message, "name": name}
    if file is not None:
        obj["file"] = file
    if line is not None:
        obj["line"] = line
    return obj, t_ns


def _g(x: float) -> str:
    return f"{x:.4g}"


def cycle_line(c: dict) -> str:
    """Why a tuner decision (a /tuner/cycles record) came out as it did, in one line."""
    who = f"node {c['node']}: " if "node" in c else ""
    extra = c.get("extra", {})
    horizon = " (transient horizon)" if c.get("transient") else ""
    against = ""
    if "current_cost" in extra and "pred_cost" in c:
        against = f": predicted {_g(c['pred_cost'])} rad^2 s against {_g(extra['current_cost'])} for the gains in force"
    if c.get("kept"):
        return f"{who}gains kept at kp {_g(c['kp'])}, ki {_g(c['ki'])}{against}, not better by the margin{horizon}"
    moved = ""
    if "proposed" in extra:
        moved = f"; part-way to the optimiser's kp {_g(extra['proposed'][0])}, ki {_g(extra['proposed'][1])}"
    return (f"{who}gains kp {_g(c['kp_before'])} -> {_g(c['kp'])}, ki {_g(c['ki_before'])} -> {_g(c['ki'])}"
            f"{against}{moved}{horizon}")


def fault_line(e: dict) -> str:
    """A fault the fault layer injected (hil.bus.faults event), in one line."""
    return f"fault injected: {e.get('kind')} {e.get('direction', '').replace('_', ' ')}, frame 0x{e.get('id', 0):X}"


_LEVELS = ((logging.ERROR, "error"), (logging.WARNING, "warning"), (logging.INFO, "info"))


class LogBridge(logging.Handler):
    """A logging handler that writes each record of the project's loggers to a Recorder's /log
    (queued only: safe from a drive thread of the same process). While attached the loggers pass
    INFO on (stderr still shows warnings only: Python's last-resort handler)."""

    def __init__(self, recorder):
        super().__init__(logging.INFO)
        self.recorder = recorder
        self._levels: dict[str, int] = {}

    def attach(self) -> None:
        for name in LOGGERS:
            lg = logging.getLogger(name)
            self._levels[name] = lg.level
            if lg.getEffectiveLevel() > logging.INFO:
                lg.setLevel(logging.INFO)
            lg.addHandler(self)

    def detach(self) -> None:
        for name, level in self._levels.items():
            lg = logging.getLogger(name)
            lg.removeHandler(self)
            lg.setLevel(level)
        self._levels.clear()

    def emit(self, record: logging.LogRecord) -> None:
        try:
            level = next((name for n, name in _LEVELS if record.levelno >= n), "debug")
            if record.levelno >= logging.CRITICAL:
                level = "fatal"
            self.recorder.log(level, record.getMessage(), record.name, t_ns=int(record.created * 1e9),
                              file=record.pathname.rsplit("/", 1)[-1], line=record.lineno)
        except Exception:   # a log line must never stop a run
            self.handleError(record)
