"""The host for several axes on one bus: one tuner per node, each answering its own windows.

`Hosts` keeps one `hil.host.axis.Host` per configured axis on the shared bus and sorts the bus's
frames to them by node id. A node that never answers, or falls silent, is reported by id
while the others carry on; when every node is silent, the run stops naming them.
"""

from __future__ import annotations

import logging
import threading
import time

import can

from hil.config import axis_view
from hil.host import rtsched
from hil.host.axis import Host, HostResult, NotABenchDrive
from hil.host.link import DriveLost, ProtocolMismatch
from hil.host.secure import make_host
from hil.protocol import codec as P

log = logging.getLogger("hil.host")

SPAWNED_START_S = 120.0   # how long attach waits for a drive process it started that is still running (s)
VERSION_WAIT_S = 0.3   # how long attach waits for Get_Version answers (s): a 0.6 drive answers in ms
CHECK_EVERY_S = 0.01   # how often the receive loop looks for silent drives (s; drive_timeout_s is seconds)
EXCUSE_OVER_S = 1e-3   # a frame that kept the host longer than this (s) is not counted in any drive's silence
AXIS_KEYS = ("ise", "cycles", "windows", "deadline_misses", "late_effects", "unacked", "refused", "clipped_windows",
             "incomplete_windows", "frames", "bus_load_pct", "done", "clear_errors_sent", "start_retries",
             "host_allowance", "version_requests")
SUMMED = ("cycles", "windows", "deadline_misses", "late_effects", "unacked", "refused", "clipped_windows",
          "incomplete_windows", "clear_errors_sent", "start_retries", "version_requests")


class Hosts:
    """One Host per axis of a bench config (bench["axes"]), on one bus."""

    def __init__(self, bench: dict, bus: can.BusABC, recorder=None, hosts: dict[int, Host] | None = None):
        """hosts: the Host of each node, made already (default: one per axis of bench)."""
        self.bench = bench
        self.bus = bus
        self.recorder = recorder
        self.hosts: dict[int, Host] = hosts if hosts is not None else {
            a["node_id"]: make_host(axis_view(bench, a["node_id"]), bus, recorder=recorder) for a in bench["axes"]}
        self.earlier: dict[int, list[dict]] = {}   # node -> the summaries of its hosts before a drive restart
        self.restarts: list[dict] = []     # each drive that fell silent and came back (wall times, s)
        self.lost: dict[int, str] = {}     # node -> why it left the run (no heartbeat, silent, no windows)
        self.foreign = 0                   # frames of nodes no axis of ours has
        self.t_start: float | None = None

    def attach(self, starting=None) -> None:
        """Wait for every node's heartbeat (link.attach_timeout_s); nodes that stay silent are
        reported and left out; DriveLost when none answers. starting: for a drive process this
        host spawned, its exit code so far (None while it runs): until any node is heard, the wait
        goes on while it runs, up to SPAWNED_START_S (a fresh numba cache: it compiles its kernels
        first), and ends at once, with its exit code, if it exits."""
        timeout = self.bench["link"]["attach_timeout_s"]
        t0 = time.monotonic()
        t_end = t0 + timeout
        waiting = set(self.hosts)
        told = False
        while waiting:
            now = time.monotonic()
            if now >= t_end:
                if starting is None or waiting != set(self.hosts) or now - t0 >= SPAWNED_START_S:
                    break
                code = starting()
                if code is not None:
                    raise DriveLost(f"the drive process exited (code {code}) before its first heartbeat")
                if not told:
                    log.warning("no heartbeat within %s s: waiting up to %s s for the drive process this host "
                                "started (compiling its kernels?)", timeout, SPAWNED_START_S)
                    told = True
                t_end = now + 0.5
            m = self.bus.recv(max(0.0, min(0.05, t_end - time.monotonic())))
            h = self._host_of(m)
            if h is not None:
                f = h.link.accept(m)
                if f is not None and f.name == "Heartbeat":
                    waiting.discard(f.node)
        if waiting == set(self.hosts):
            raise DriveLost(f"no drive heartbeat from node(s) {_ids(waiting)} on {self.bench['bus']} "
                            f"within {timeout} s")
        for node in sorted(waiting):
            self._drop(node, f"no heartbeat within {timeout} s")
        self._versions(min(timeout, VERSION_WAIT_S))

    def _versions(self, wait_s: float) -> None:
        """Ask every attached drive for Get_Version (a remote frame on command 0x00, which ODrive
        0.5.6 ignores as CANopen NMT): a 0.6 drive answers. A drive that answers when link.protocol
        says odrive-0.5, or none that answers when it says odrive-0.6 (asked three times in wait_s,
        VERSION_WAIT_S): ProtocolMismatch, one line. The answer is read with struct, in either
        protocol (0.5's DBC has no message 0x00)."""
        hosts = {n: h for n, h in self.hosts.items() if n not in self.lost}
        got: dict[int, bytes] = {}
        t0 = time.monotonic()
        asked = 0
        # (three asks whatever the machine's stalls, so that a 0.5 drive's run sends the same frames)
        while len(got) < len(hosts) and (time.monotonic() - t0 < wait_s or asked < 3):
            if time.monotonic() - t0 >= asked * wait_s / 3:
                for n, h in hosts.items():
                    if n not in got:
                        h.link.request_version()
                asked += 1
            m = self.bus.recv(0.01)
            if m is None:
                continue
            node, cmd = P.split_id(m.arbitration_id)
            if cmd == 0 and not m.is_extended_id and not m.is_remote_frame and len(m.data) == 8 and node in hosts:
                got[node] = bytes(m.data)
                continue
            h = self._host_of(m)
            if h is not None:
                h.link.accept(m)
        for n, h in hosts.items():
            data = got.get(n)
            if data is not None:
                h.info.version(data)
            if h.protocol == "odrive-0.5" and data is not None:
                raise ProtocolMismatch(f"link.protocol is odrive-0.5 but node {n} answers Get_Version as ODrive "
                                       f"firmware {h.info.firmware} (CAN Simple protocol version {data[0]}): "
                                       f"set link.protocol odrive-0.6")
            if h.protocol == "odrive-0.6" and data is None:
                raise ProtocolMismatch(f"link.protocol is odrive-0.6 but node {n} does not answer Get_Version "
                                       f"within {wait_s} s (ODrive firmware 0.5 has none): set link.protocol "
                                       f"odrive-0.5")

    def start(self) -> None:
        """Every axis prepared first, then every start command: a drive runs the axes started
        within 0.5 s of its first (firmware_sim.axes.START_GRACE_S), and six preparations (each
        auto allowance times its tuner) could take longer than that on a slow machine."""
        for h in self.hosts.values():
            h.start(command=False)
        rtsched.freeze_heap()   # (thawed at the end of run)
        for h in self.hosts.values():
            h.go()
        self.t_start = time.perf_counter()

    def _host_of(self, m: can.Message | None) -> Host | None:
        if m is None:
            return None
        h = self.hosts.get(P.split_id(m.arbitration_id)[0])
        if h is None:
            self.foreign += 1
        return h

    def _drop(self, node: int, why: str) -> None:
        if len(self.hosts) > len(self.lost) + 1:
            log.error("node %d: %s; the other axes carry on", node, why)
        self.lost[node] = why
        self.hosts[node].link.stop_heartbeat()

    def _reattach(self, node: int, since: float) -> Host:
        """A new Host for a drive that came back (restarted): the old one's figures are kept for
        the summary, the gains numbering goes on (each (node, gains seq) stays one in the record)."""
        old = self.hosts[node]
        self.earlier.setdefault(node, []).append(old.summary())
        new = make_host(old.bench, self.bus, recorder=self.recorder, previous=old)
        new.gains_seq = old.gains_seq
        self.hosts[node] = new
        self.restarts.append({"node": node, "lost_at": since, "back_at": time.time()})
        log.warning("node %d is back after %.2f s: attached again", node, time.time() - since)
        new.start()
        return new

    def run(self, stop: threading.Event | None = None, require_windows_s: float | None = None,
            come_back_s: float = 0.0) -> None:
        """Serve every axis until its scenario ends (or `stop` is set). A node that falls silent
        is reported and, with come_back_s, waited for that long: a heartbeat from it then attaches
        again (a restarted drive); else it is left. DriveLost when all are silent, NotABenchDrive
        when no node sends capture windows (with require_windows_s)."""
        drive_timeout = self.bench["link"]["drive_timeout_s"]
        t_attach = dict.fromkeys(self.hosts, time.monotonic())
        live = {n: h for n, h in self.hosts.items() if n not in self.lost}
        waiting: dict[int, tuple[float, float]] = {}   # node -> (monotonic, wall) when it fell silent
        next_check = 0.0
        try:
            while (live or waiting) and not (stop is not None and stop.is_set()):
                m = self.bus.recv(0.05)
                h = self._host_of(m)
                if h is not None and live.get(h.link.codec.node) is h:
                    t_busy = time.monotonic()
                    f = h.link.accept(m)
                    if f is not None and h._on_frame(f):
                        live.pop(f.node)
                    busy = time.monotonic() - t_busy
                    if busy > EXCUSE_OVER_S:   # (a slow cycle, a cold numba cache: not a silent drive)
                        for other in live.values():
                            other.link.excuse(busy)
                elif h is not None and h.link.codec.node in waiting:
                    f = h.link.accept(m)
                    if f is not None and f.name == "Heartbeat":
                        node = f.node
                        live[node] = self._reattach(node, waiting.pop(node)[1])
                        t_attach[node] = time.monotonic()
                now = time.monotonic()
                if now < next_check:   # (per frame, the checks cost more than the frame's own work)
                    continue
                next_check = now + CHECK_EVERY_S
                for node, (since, _wall) in list(waiting.items()):
                    if now - since > come_back_s:
                        waiting.pop(node)
                        self._drop(node, f"silent for more than {drive_timeout} s and not back within "
                                         f"{come_back_s} s (stopped or crashed?)")
                for node, h in list(live.items()):
                    if now - h.link.last_rx_wall > drive_timeout:
                        live.pop(node)
                        if come_back_s > 0 and not h._scenario_over():
                            log.warning("node %d silent for more than %s s: waiting up to %s s for it to come back",
                                        node, drive_timeout, come_back_s)
                            h.link.stop_heartbeat()
                            waiting[node] = (now, time.time() - (now - h.link.last_rx_wall))
                        elif h._scenario_over():
                            log.warning("node %d fell silent after the last window of its scenario: its end-of-run "
                                        "heartbeats were lost; its run is over", node)
                            h.result.done = True
                        else:
                            self._drop(node, f"silent for more than {drive_timeout} s (stopped or crashed?)")
                    elif require_windows_s and h._windows_seen() == 0 and now - t_attach[node] > require_windows_s:
                        live.pop(node)
                        self._drop(node, f"answers heartbeats but sent no capture window in {require_windows_s:.2f} s: "
                                         "it does not speak the hil-bench extensions (a stock ODrive?)")
        finally:
            for h in self.hosts.values():
                h.link.stop_heartbeat()
            rtsched.thaw_heap()
        if len(self.lost) == len(self.hosts):
            if all("capture window" in why for why in self.lost.values()):
                raise NotABenchDrive(f"node(s) {_ids(self.lost)}: " + next(iter(self.lost.values()))
                                     + "; not tuning on missing data")
            raise DriveLost(f"drive(s) at node(s) {_ids(self.lost)} silent: "
                            + "; ".join(f"node {n}: {why}" for n, why in sorted(self.lost.items())))

    def _restarts(self) -> dict:
        """`drive_restarts` (node, lost_at and back_at: wall clock s) when a drive came back."""
        return {"drive_restarts": list(self.restarts)} if self.restarts else {}

    def _pooled_us(self, name: str) -> dict:
        """p50, p99, max of every axis's cycles or answers (HostResult.cycle_us, answer_us; us), those
        before a drive restart not included."""
        ps = [getattr(h.result, name) for h in self.hosts.values()]
        return ps[0].merged(ps[1:]).stats() if ps else {"p50": 0.0, "p99": 0.0, "max": 0.0}

    def _merged(self, node: int) -> dict:
        return _merge(self.hosts[node].summary(), self.earlier.get(node, []))

    def summary(self) -> dict:
        """One axis: its Host.summary (and `axes`, its entry). Several: the totals, `axes` (one
        entry per node) and `lost_nodes`."""
        per = {node: self._merged(node) for node in self.hosts}
        axes = [{"node_id": node, **{k: s[k] for k in AXIS_KEYS},
                 **({"security": s["security"]} if "security" in s else {}),
                 **({"lost": self.lost[node]} if node in self.lost else {})} for node, s in per.items()]
        if len(self.bench["axes"]) == 1 and per:
            return {**next(iter(per.values())), "axes": axes, **self._restarts()}
        ss = list(per.values())
        wall = time.perf_counter() - self.t_start if self.t_start else 0.0
        cpu = ss[0]["host"]["cpu_s"] if ss else 0.0    # (one process: every Host measures the same CPU)
        sim_s = max((s["sim_s"] for s in ss), default=0.0)
        busy = sum(h.link.busy_s for h in self.hosts.values())   # (each link counts its own node's frames)
        out = {
            "ise": sum(s["ise"] for s in ss if s["ise"] is not None) if ss else None,   # of every axis
            "wall_s": wall, "sim_s": sim_s,
            **{k: sum(s[k] for s in ss) for k in SUMMED},
            "frames": {k: sum(s["frames"][k] for s in ss) for k in ("tx", "rx", "rejected", "lost")},
            "bus_load_pct": 100.0 * busy / sim_s if sim_s else 0.0,
            "cycle_us": self._pooled_us("cycle_us"),
            "answer_us": self._pooled_us("answer_us"),
            "time_mode": self.bench["time_mode"], "quantization": self.bench["link"]["quantization"],
            "frames_kind": self.bench["link"]["frames"],
            "done": bool(ss) and all(s["done"] for s in ss) and not self.lost,
            "cpu_steal_ms": ss[0]["cpu_steal_ms"] if ss else None,
            "host": {"cpu_s": round(cpu, 4), "cpu_pct": round(100.0 * cpu / wall, 1) if wall else None},
            "foreign_frames": self.foreign,
            "axes": axes,
            "lost_nodes": {str(n): why for n, why in sorted(self.lost.items())},
            **self._restarts(),
        }
        faults = [s["faults"] for s in ss if "faults" in s]
        if faults:
            out["faults"] = faults[0]   # (one fault layer for the bus)
        return out


def _merge(now: dict, before: list[dict]) -> dict:
    """One node's summary over its drive's restarts: counts and frames summed, the rest now's."""
    if not before:
        return now
    out = dict(now)
    for k in SUMMED:
        out[k] = now[k] + sum(b[k] for b in before)
    out["frames"] = {k: now["frames"][k] + sum(b["frames"][k] for b in before) for k in now["frames"]}
    return out


def run_one(host: Host, stop: threading.Event | None = None, require_windows_s: float | None = None) -> HostResult:
    """Serve one axis's drive until its scenario ends (or `stop` is set): the loop of Hosts, for
    this one Host. Raises DriveLost, NotABenchDrive."""
    Hosts(host.bench, host.link.bus, hosts={host.bench["node_id"]: host}).run(stop, require_windows_s)
    return host.result


def _ids(nodes) -> str:
    return ", ".join(str(n) for n in sorted(nodes))
