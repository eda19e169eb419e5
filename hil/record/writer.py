"""Recorder: writes the MCAP record of a run as it goes (small zstd chunks, indexed, summary at finish).

The run's process only queues what happened, as plain values with their times, and hands each
batch over a pipe to a writer process (hil.record.sink), which makes the JSON records, the zstd
chunks and the index on the other core. The host flushes right after it has answered a window,
so even the hand-over overlaps the drive's simulation. With background=False (the python-can
plug-in, or where a child process is not allowed) the same sink runs in process.

If the run's process dies (SIGKILL), the writer sees its input close and closes the file whole
(summary section and footer, but no /summary message): the record holds every batch handed over
before the kill, any MCAP reader opens it, and `hil audit` names the cut. Items wait at most
HANDOVER_S in the run's process and a chunk at most sink.CHUNK_MAX_AGE_S in the writer, so a crash
loses at most half a second of the run. A killed writer loses its open chunk and the footer:
reader.read_log reads everything before that, and `hil recover` rebuilds a whole file from it.
"""

from __future__ import annotations

import fcntl
import json
import logging
import math
import select
import subprocess
import sys
import threading
import time
from pathlib import Path

import can

from hil.record.events import LogBridge, cycle_line, fault_line, log_message
from hil.record.schemas import SUMMARY_SCALARS, THETA_FIELDS, array_bytes
from hil.record.sink import FLAG_ERROR, FLAG_EXTENDED, FLAG_FD, FLAG_REMOTE, Sink, encode_batch

CHUNK_BYTES = 16 * 1024
BATCH_ITEMS = 32            # items per hand-over to the writer process (one pipe write each)
HANDOVER_S = 0.2            # ... or sooner, once the oldest item waiting is this old (s)
PIPE_BYTES = 1 << 20        # the pipe holds this much while the writer starts (Linux F_SETPIPE_SZ)
log = logging.getLogger("hil.record")


class Recorder:
    """The MCAP record of one run. Frames are decoded with the DBC when they belong to `node_id`
    and the caller has not decoded them. background: write in a writer process (default). live:
    "[HOST:]PORT" of a live view (hil.record.live) that the writer process serves too; path None:
    the live view alone, no file."""

    def __init__(self, path: str | Path | None, node_id: int | None = None, chunk_size: int = CHUNK_BYTES,
                 bus_channel: str = "", background: bool = True, live: str | None = None):
        if path is None and live is None:
            raise ValueError("a Recorder needs a path, a live view, or both")
        self.path = None if path is None else Path(path)
        self.node_id = node_id
        self.run_start_ns = time.time_ns()   # the run's start on the wall clock: /plant/truth's t = 0
        f = None
        if self.path is not None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            f = open(self.path, "wb")  # noqa: SIM115 - handed to the sink, which closes it
        self._pending: list[tuple] = []
        self._lock = threading.Lock()
        self._bridge = LogBridge(self)   # the project's log lines to /log while the record is open
        self._oldest = 0.0          # time.monotonic() of the oldest item waiting
        self._failed = False
        self.bytes_written = 0
        self.closed = False
        self.live_address: tuple[str, int] | None = None
        self._client_seen = False
        self._proc = self._sink = None
        if background or live:
            cmd = [sys.executable, "-m", "hil.record.sink", "-" if f is None else str(f.fileno()),
                   "-" if node_id is None else str(node_id), str(chunk_size), bus_channel, *([live] if live else [])]
            # stdout: the live view's address first (with live), then nothing; its end of file
            # tells finish() the writer is done, at once (Popen.wait with a timeout polls)
            self._proc = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                          pass_fds=() if f is None else (f.fileno(),))
            if f is not None:
                f.close()   # the writer holds its own descriptor
            try:
                fcntl.fcntl(self._proc.stdin.fileno(), 1031, PIPE_BYTES)   # F_SETPIPE_SZ
            except OSError:
                pass    # a smaller pipe only means the first hand-overs may wait for the writer
            if live:
                self.live_address = self._live_started(live)
        else:
            self._sink = Sink(f, node_id, chunk_size, bus_channel)
        self._bridge.attach()

    def _live_started(self, live: str, timeout_s: float = 60.0) -> tuple[str, int]:
        """(host, port) the writer process's live view listens on; ValueError naming why it did not
        start. (A client quick enough may subscribe before the address line: noted for wait_for_client.)"""
        t_end = time.monotonic() + timeout_s
        line = ""
        while time.monotonic() < t_end and select.select([self._proc.stdout], [], [], t_end - time.monotonic())[0]:
            line = self._proc.stdout.readline().decode().strip()
            if line.startswith("subscribed "):
                self._client_seen = True
                continue
            break
        if not line.startswith("live "):
            self._proc.kill()
            self._proc.wait()
            why = line.removeprefix("error ") or "no answer"
            raise ValueError(f"--live {live}: the live view did not start: {why}")
        _k, host, port = line.split()
        return host, int(port)

    def wait_for_client(self, timeout_s: float, settle_s: float = 0.5) -> bool:
        """Wait until a live client subscribes (at most timeout_s s), then until settle_s s pass
        without a further subscription (a client subscribes to its channels one by one): whether
        one did."""
        if self._proc is None or self.live_address is None:
            return False
        wait = settle_s if self._client_seen else timeout_s
        while select.select([self._proc.stdout], [], [], wait)[0]:
            line = self._proc.stdout.readline()
            if not line.startswith(b"subscribed "):
                break   # (the writer ended)
            self._client_seen, wait = True, settle_s
        return self._client_seen

    def frame(self, direction: str, m: can.Message, name: str | None = None, signals: dict | None = None) -> None:
        """Queue a frame exactly as on the bus (direction "tx" or "rx"), with its decoded signals
        when the caller has them, for the next flush()."""
        flags = (FLAG_EXTENDED * m.is_extended_id | FLAG_REMOTE * m.is_remote_frame
                 | FLAG_ERROR * m.is_error_frame | FLAG_FD * m.is_fd)
        self._queue(("frame", direction, m.arbitration_id, bytes(m.data), flags, m.dlc, m.channel,
                     name, signals, float(m.timestamp or time.time())))
        if time.monotonic() - self._oldest >= HANDOVER_S:   # a quiet run: nothing else would flush
            self.flush()

    def _queue(self, item: tuple) -> None:
        with self._lock:   # (a drive thread of this process may queue its truth: firmware_sim.record.HostTruth)
            if not self._pending:
                self._oldest = time.monotonic()
            self._pending.append(item)

    def _take(self) -> list[tuple]:
        with self._lock:
            pending, self._pending = self._pending, []
        return pending

    def flush(self, force: bool = False) -> None:
        """Hand the queued items over: in process at once; to the writer process once
        BATCH_ITEMS have gathered, or when forced (summary, finish)."""
        if not self._pending or self._failed:
            return
        if self._sink is not None:
            for item in self._take():
                self._sink.handle(item)
            return
        if not force and len(self._pending) < BATCH_ITEMS and time.monotonic() - self._oldest < HANDOVER_S:
            return
        try:
            self._proc.stdin.write(encode_batch(self._take()))
            self._proc.stdin.flush()
        except (BrokenPipeError, OSError) as e:
            self._lost(e)

    def _lost(self, e: Exception) -> None:
        if not self._failed:
            log.error("recorder: the writer process is gone (%s); %s keeps what it wrote", e, self.path)
            self._failed = True

    def cycle(self, window, cycle, gains_seq: int | None = None, dt: float | None = None,
              node: int | None = None, allowance_s: float | None = None, answer_s: float | None = None) -> None:
        """One tuner decision with everything needed to re-run it (hil replay); node: the axis
        (node id) whose tuner decided, for a record of several axes (None: the config's node_id);
        allowance_s: the host's allowance for the cycle in force (link.host_allowance_s), for a plot
        of the cycle time against it; answer_s: how long the host took from the window's last frame
        to its gains on the bus (s; bench runs).

        The reference ahead is not stored: replay derives it from the recorded scenario, as the
        host did.
        """
        obj = cycle_record(cycle, window_seq=getattr(window, "seq", None), gains_seq=gains_seq, dt=dt,
                           node=self.node_id if node is None else node)
        if allowance_s is not None:
            obj["allowance_us"] = allowance_s * 1e6
        if answer_s is not None:
            obj["answer_us"] = answer_s * 1e6
        self.log("debug", cycle_line(obj), "hil.tuner")
        states, shape = array_bytes(window.states)
        self._queue(("cycle", time.time_ns(), obj, states, shape, array_bytes(window.u)[0]))
        self.flush()

    def _json(self, topic: str, obj: dict) -> None:
        self._queue(("json", topic, obj, time.time_ns()))

    def message(self, topic: str, obj: dict) -> None:
        """A JSON message on one of hil.record.schemas.CHANNELS (the drive's /drive/gains, ...)."""
        self._json(topic, obj)

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP Metadata record (name and a string map), such as the link to a split's previous file."""
        self._queue(("metadata", name, dict(data)))

    def config(self, cfg: dict) -> None:
        """The resolved config, as JSON text (reader.read_log gives the dict back)."""
        self._json("/config", {"json": json.dumps(cfg)})

    def fault(self, event: dict) -> None:
        """A fault the fault layer injected (hil.bus.faults event: t, direction, kind, id, data)."""
        self._json("/faults", event)
        self.log("info", fault_line(event), "hil.bus.faults")

    def log(self, level: str, message: str, name: str, t_ns: int | None = None, file: str | None = None,
            line: int | None = None) -> None:
        """One /log line (foxglove.Log); level debug, info, warning, error or fatal."""
        obj, t = log_message(level, message, name, t_ns, file, line)
        self._queue(("json", "/log", obj, t))

    def trace(self, t0: float, columns: list[str], rows) -> None:
        """Rows (n, len(columns)) of the emulator's truth from t0 (s); t0 = -1: the overview."""
        raw, shape = array_bytes(rows)
        self._queue(("trace", time.time_ns(), t0, list(columns), raw, shape))

    def truth(self, rows, node: int | None = None) -> None:
        """Rows (n, 9) of the plant's truth, columns schemas.TRUTH_FIELDS (t s, w rad/s, ref rad/s,
        err rad/s, ia A, ib A, u V, kp, ki): one /plant/truth message each, at log time run_start_ns + t."""
        raw, shape = array_bytes(rows)
        self._queue(("truth", self.run_start_ns, node, raw, shape))

    def summary(self, s: dict) -> None:
        """The run's summary as JSON text, its plottable figures beside it (schemas.SUMMARY_SCALARS)."""
        obj = {"json": json.dumps(s)}
        for k, kind in SUMMARY_SCALARS.items():
            v = s.get(k)
            if isinstance(v, bool) if kind == "boolean" else (isinstance(v, (int, float)) and not isinstance(v, bool)
                                                               and math.isfinite(v)):
                obj[k] = int(v) if kind == "integer" else v
        self._json("/summary", obj)
        self.flush(force=True)

    def finish(self, timeout_s: float = 60.0) -> None:
        """Write everything queued, the summary section and the footer; wait for the writer."""
        if self.closed:
            return
        self._bridge.detach()
        if self._sink is not None:
            self.flush()
            self._sink.finish()
        else:
            self.flush(force=True)
            try:
                self._proc.stdin.write(encode_batch([]))   # the empty batch: finish
                self._proc.stdin.close()
            except (BrokenPipeError, OSError) as e:
                self._lost(e)
            if not select.select([self._proc.stdout], [], [], timeout_s)[0]:
                log.error("recorder: the writer process did not finish in %s s; killed", timeout_s)
                self._proc.kill()
            rc = self._proc.wait()
            self._proc.stdout.close()
            if rc != 0:
                log.error("recorder: the writer process exited with %s; %s may lack its footer", rc, self.path)
        self.closed = True
        self.bytes_written = self.path.stat().st_size if self.path is not None else 0


def cycle_record(cycle, window_seq: int | None = None, gains_seq: int | None = None, dt: float | None = None,
                 node: int | None = None) -> dict:
    """The /tuner/cycles record of a tuner decision (hil.tuner.catscg.Cycle), window arrays aside:
    the exact values replay needs, and beside them the scalars a plot wants (schemas.TUNER_CYCLE).
    Fields without a value (no window number in process, a cost that is not finite) are left out."""
    extra = {k: v for k, v in cycle.extra.items() if not isinstance(v, float) or math.isfinite(v)}
    obj = {
        "step": cycle.step,
        "kp": cycle.gains[0], "ki": cycle.gains[1], "kp_before": cycle.gains_before[0],
        "ki_before": cycle.gains_before[1], "cycle_us": cycle.id_us + cycle.pred_us,
        "kept": bool(extra.get("kept", False)), "transient": bool(extra.get("transient", False)),
        "state_before": {k: str(v) if k == "rng" else v for k, v in cycle.state_before.items()},
        "theta_before": cycle.theta_before, "gains_before": cycle.gains_before, "theta": cycle.theta,
        "gains": cycle.gains, "pred_violations": cycle.pred_violations, "evaluations": cycle.evaluations,
        "id_us": cycle.id_us, "pred_us": cycle.pred_us,
        "extra": extra,   # the tuner's reasons: proposed gains, kept, transient horizon
    }
    names = THETA_FIELDS.get(len(cycle.theta))
    if names:
        obj["theta_by_name"] = dict(zip(names, cycle.theta, strict=True))
    for k, v in (("t", cycle.step * dt if dt else None), ("window_seq", window_seq), ("gains_seq", gains_seq),
                 ("node", node), ("id_cost", cycle.id_cost), ("pred_cost", cycle.pred_cost)):
        if v is not None and math.isfinite(v):
            obj[k] = v
    return obj
