"""One axis's host: attach to its drive, start it, answer its capture windows with CATSCG gains.

`Host` acts on one node's frames; `hil.host.axes` runs the receive loop, for one axis or several
(`run_one` for one). Never imports firmware_sim.

It speaks link.protocol's CAN Simple (odrive-0.5 or odrive-0.6): the heartbeat's errors are read
with that firmware's meanings and named (hil.protocol.odrive) in its log and summary, the firmware
found at attach (Get_Version, 0.6) is reported, and on 0.6 the gains may go by SDO
(link.gains_via sdo: RxSdo writes of vel_gain, then vel_integrator_gain, each numbered).
"""

from __future__ import annotations

import collections
import logging
import time
from dataclasses import dataclass, field

import can
import numpy as np

from hil.bus.faults import FaultBus, fault_latency_steps
from hil.host.allowance import AutoAllowance
from hil.host.drive_info import DriveInfo, send_sdo_gains
from hil.host.link import DriveLink, DriveLost
from hil.host.timing import modelled_latency_steps, reference_profile, tuner_lead  # (their home was here)
from hil.protocol import codec as P
from hil.protocol import odrive as O
from hil.protocol.schedule import tuning_steps
from hil.streamstats import Percentiles
from hil.sysinfo import cpu_steal_s
from hil.tuner.catscg import Catscg

log = logging.getLogger("hil.host")


class NotABenchDrive(RuntimeError):
    """The drive answers heartbeats but not the bench's extensions (no capture windows)."""


KEEP = 4096   # gains kept by number (20 s of 5 ms cycles); older ones live on in the counts only


@dataclass
class HostResult:
    """What a run has done so far, in memory that stops growing (a tune may run all day)."""

    ise: float | None = None
    ise_exact: float | None = None
    last_sample: int = 0
    cycles: int = 0
    cycle_us: Percentiles = field(default_factory=Percentiles)
    answer_us: Percentiles = field(default_factory=Percentiles)   # window's last frame in -> gains out (us)
    windows: int = 0
    clipped_windows: int = 0
    acks: dict = field(default_factory=dict)        # gains seq -> (result, effect sample), the last KEEP
    sent: dict = field(default_factory=dict)        # gains seq -> (window end sample, kp, ki), the last KEEP
    open: set = field(default_factory=set)          # gains seqs sent and not yet acknowledged
    settled: collections.Counter = field(default_factory=collections.Counter)   # fates counted (Host._settle)
    drive_rejected: int = 0
    done: bool = False


class Host:
    """Attach to a drive, start it, answer its capture windows with CATSCG gains."""

    def __init__(self, bench: dict, bus: can.BusABC, recorder=None):
        """recorder: optional object with frame(direction, can.Message) and cycle(Window, Cycle, seq)."""
        run = bench["run"]
        self.bench = bench
        self.tcfg = run["tuner"]
        self.link_cfg = bench["link"]
        self.dt = self.tcfg["dt_s"]
        self.period_steps = round(self.tcfg["period_s"] / self.dt)
        self.latency_steps = modelled_latency_steps(bench)
        lead_s, lead_when = tuner_lead(bench)
        self.tuner = None if self.tcfg["strategy"] == "fixed" else Catscg(run["motor"], self.tcfg, run["seed"],
                                                                             lead_s=lead_s, lead_when=lead_when)
        self.ref = reference_profile(run["scenario"])
        self.protocol = self.link_cfg.get("protocol", P.DEFAULT_PROTOCOL)
        self.watchdog_bit = O.watchdog_bit(self.protocol)
        self.gains_via_sdo = self.link_cfg.get("gains_via") == "sdo"
        self.link = DriveLink(bus, bench["node_id"], self.link_cfg["bitrate"], self.link_cfg["data_bitrate"],
                              self.protocol)
        self.info = DriveInfo(self.link, self.protocol)   # its firmware, state and errors by name
        self.fd_answer = self.link_cfg["frames"] == "fd"   # answers in one Answer_FD frame
        self.asm = P.WindowAssembler()
        self.recorder = recorder
        if recorder is not None:
            self.link.on_frame = recorder.frame
        self.result = HostResult()
        self.gains_seq = 0
        self.answered: collections.deque[int] = collections.deque(maxlen=64)   # windows answered, newest last
        self.clear_due = False      # the drive's watchdog fell back: clear it with the next answer
        self.clears = 0             # Clear_Errors sent after a watchdog fallback
        self.slow_answers = 0       # real time: answers that took longer than the allowance
        self.start_sent: float | None = None   # when the start command was last sent (monotonic s)
        self.start_retries = 0
        self.modelled_extra = None   # lockstep with delays: the extra samples of each window's answer
        self.faults = bus if isinstance(bus, FaultBus) else None
        if self.faults is not None:
            self.faults.armed = False   # until the run starts: attaching to an idle drive is wall-timed
            if bench["time_mode"] == "lockstep":   # faults timed on the simulated clock
                self.faults.clock = lambda: self.result.last_sample * self.dt
            if recorder is not None:
                self.faults.on_fault = recorder.fault
        # link.host_allowance_s auto (real time): the host times itself (hil.host.allowance)
        self.allowance = AutoAllowance(self.link_cfg, self.tcfg, bench.get("contention_s", 0.0)) \
            if self.link_cfg.get("host_allowance_auto") and self.tuner is not None else None
        self.t_start = None
        self.cpu_start = 0.0
        self.steal_start: float | None = None

    def attach(self) -> P.Frame:
        """Wait for the drive's heartbeat (attach_timeout_s)."""
        try:
            return self.link.wait_for("Heartbeat", self.link_cfg["attach_timeout_s"])
        except DriveLost:
            raise DriveLost(f"no drive heartbeat from node {self.bench['node_id']} on {self.bench['bus']} "
                            f"within {self.link_cfg['attach_timeout_s']} s") from None

    def start(self, command: bool = True) -> None:
        """Heartbeat, gains numbering, codec kernels loaded, auto allowance timed; then (command) go."""
        self.link.start_heartbeat(self.link_cfg["host_heartbeat_period_s"])
        self._announce_numbering()
        self.link.codec.warm()
        if self.allowance is not None:
            self._use_allowance(self.allowance.measure(self.tuner))
        if command:
            self.go()

    def go(self) -> None:
        """The start command; the run's clocks (and the fault layer's) start here."""
        self.link.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})
        self.start_sent = time.monotonic()
        if self.faults is not None:
            self.faults.start_clock()
            if self.bench["time_mode"] == "lockstep":   # the delays the drive models, per window
                n_steps = round(self.bench["run"]["scenario"]["duration_s"] / self.dt)
                n = len(tuning_steps(self.tcfg, n_steps))   # tuning instants (the drive's windows)
                self.modelled_extra = fault_latency_steps(self.bench["faults"], n, self.dt)
        self.t_start = time.perf_counter()
        self.cpu_start = time.process_time()
        self.steal_start = cpu_steal_s()

    def _on_frame(self, f: P.Frame) -> bool:
        """Act on one frame; True when the drive reports the end of its scenario."""
        res = self.result
        if f.name == "Capture_FD":
            if f.signals["Fd_Part"] == 0 and f.signals["Fd_Ack_Count"]:   # the last gains' acknowledgement
                self._acked(int(f.signals["Fd_Ack_Seq"]), int(f.signals["Fd_Ack_Result"]),
                            int(f.signals["Fd_Effect_Sample"]))
            w = self.asm.feed(f)
            if w is not None:
                self._answer(w)
            self._answer_incomplete()
        elif f.name in ("Bench_Drive", "Exact_Sample"):
            mux = f.signals.get("Drive_Mux")
            if mux == P.MUX_ACK:
                self._acked(int(f.signals["Ack_Seq"]), int(f.signals["Ack_Result"]), int(f.signals["Effect_Sample"]))
            elif mux == P.MUX_METRICS:
                res.ise = float(f.signals["ISE"])
                res.last_sample = _unwrap24(int(f.signals["Metrics_Sample"]), res.last_sample)
            elif mux == P.MUX_ERROR:
                res.drive_rejected = max(res.drive_rejected, int(f.signals["Rejected_Count"]))
            else:
                w = self.asm.feed(f)
                if w is not None:
                    self._answer(w)
                self._answer_incomplete()
        elif f.name == "Lockstep_Await":
            seq = int(f.signals["X_Await_Window_Seq"])
            res.last_sample = max(res.last_sample, int(f.signals["X_Await_Sample"]))   # (the faults' clock)
            if seq not in self.answered and seq not in self.asm.inferred:   # lost, or part of it: the drive waits
                self.asm.abandon_open()
                self._answer_incomplete()
                if seq not in self.answered:   # nothing of it arrived at all
                    self.asm.incomplete_windows += 1
                    self._keep(seq)
        elif f.name == "Exact_Metrics":
            res.ise_exact = float(f.signals["X_ISE"])
            res.last_sample = int(f.signals["X_Metrics_Sample"])
        elif f.name == "Get_Error":
            self.info.get_error(f)
        elif f.name == "Heartbeat":
            self.info.heartbeat(f)
            if f.signals["Trajectory_Done_Flag"] and f.signals["Axis_State"] == P.IDLE and self._windows_seen():
                res.done = True
                return True
            if f.signals["Axis_State"] == P.IDLE and not res.windows and self.start_sent is not None \
                    and time.monotonic() - self.start_sent > 0.25:
                log.warning("the drive is still idle: start command sent again (the first lost?)")
                self.start_retries += 1
                self._announce_numbering()
                self.link.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})
                self.start_sent = time.monotonic()
            if f.signals["Axis_Error"] & self.watchdog_bit and self.link_cfg["clear_errors"] == "auto":
                # the drive fell back (it did not hear us for a while): resume tuning. In lockstep
                # with the next answer (at a simulated instant), in real time at once
                self.clear_due = True
                disarmed = self.protocol == "odrive-0.6" and self.info.state == P.IDLE   # (it sends no window)
                if self.bench["time_mode"] != "lockstep" or disarmed:
                    self._clear()
        return False

    def _scenario_over(self) -> bool:
        """Whether the drive has passed its scenario's last tuning instant (the bench config's)."""
        n_steps = round(self.bench["run"]["scenario"]["duration_s"] / self.dt)
        return self._windows_seen() > 0 and self.result.last_sample + self.period_steps >= n_steps

    def _windows_seen(self) -> int:
        """Windows that arrived, complete or not (a drive that sent some has run)."""
        return self.result.windows + self.asm.incomplete_windows

    def _announce_numbering(self) -> None:
        """Tell the drive that this host numbers its gains and checks them with a CRC (a Gains_Seq
        that pairs with no gains frame), so that from the first answer on, a gains frame whose
        Gains_Seq the bus lost or altered is dropped rather than taken unnumbered."""
        self.link.send("Bench_Host", {"Host_Mux": P.HOST_GAINS_SEQ, "Gains_Seq": 0xFFFF,
                                      "Gains_Crc": P.gains_crc(0xFFFF, bytes(8)), "Gains_Crc_Mode": 3})

    def _use_allowance(self, allowance_s: float) -> None:
        """Tell the drive the allowance (s) and count with it: the modelled latency (late effects)
        and the tuner's lead."""
        self.link_cfg = {**self.link_cfg, "host_allowance_s": allowance_s}
        view = {**self.bench, "link": self.link_cfg}
        self.latency_steps = modelled_latency_steps(view)
        self.tuner.set_lead(tuner_lead(view)[0])
        self.link.send("Bench_Host", {"Host_Mux": P.HOST_ALLOWANCE, "Host_Allowance": allowance_s})

    def _clear(self) -> None:
        if self.clear_due:
            self.clear_due = False
            self.clears += 1
            log.info("drive in watchdog fallback: Clear_Errors")
            self.link.send("Clear_Errors", {"Identify": 0} if self.protocol == "odrive-0.6" else None)
            if self.info.state == P.IDLE and self.protocol == "odrive-0.6" and self.link_cfg.get(
                    "watchdog_action") == "disarm":   # 0.6 disarmed it: arm it again
                log.info("the drive disarmed on its watchdog: Set_Axis_State CLOSED_LOOP_CONTROL")
                self.link.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})

    def _keep(self, seq: int, inferred: bool = False) -> None:
        """Answer window seq with no new gains."""
        if not inferred:
            self.answered.append(seq)
        self._done(seq, keep=True)

    def _done(self, seq: int, keep: bool) -> None:
        """Cycle_Done for window seq (on a CAN FD link, an Answer_FD that keeps the gains, or None
        when the gains went in an Answer_FD already)."""
        if self.fd_answer:
            if keep:
                self.link.send("Answer_FD", {"Ans_Window_Seq": seq, "Ans_Keep_Gains": 1, "Ans_Gains_Seq": 0,
                                             "Ans_Kp": 0.0, "Ans_Ki": 0.0})
            return
        self.link.send("Bench_Host", {"Host_Mux": P.HOST_CYCLE_DONE, "Done_Window_Seq": seq, "Keep_Gains": int(keep)})

    def _answer_incomplete(self) -> None:
        """Windows that arrived incomplete are never tuned on: keep the gains (and say so, so that
        a lockstep drive does not wait)."""
        for seq in self.asm.take_incomplete():
            if seq not in self.answered:
                log.warning("window %d incomplete (frames lost): keeping the gains", seq)
                # (a window inferred from its end frame is not marked answered: its number is a guess,
                # and should the window itself come, it is answered again; a drive ignores the repeat)
                self._keep(seq, inferred=seq in self.asm.inferred)

    def _answer(self, w: P.Window) -> None:
        t0 = time.perf_counter()
        res = self.result
        res.windows += 1
        res.last_sample = max(res.last_sample, w.end_sample)
        if w.seq in self.answered:   # (repeated on the bus: answered already)
            return
        if self.tuner is not None and w.states.shape[0] != self.tuner.n_w + 1:
            log.warning("window %d has %d samples, %d expected (its header altered?): keeping the gains",
                        w.seq, w.states.shape[0], self.tuner.n_w + 1)
            self.asm.incomplete_windows += 1
            self._keep(w.seq)
            return
        if self.modelled_extra is not None and w.seq < len(self.modelled_extra) and self.modelled_extra[w.seq]:
            self.faults.modelled_delay(w.end_sample * self.dt, self.modelled_extra[w.seq] * self.dt)
        self._clear()
        keep = self.tuner is None or w.clip_flags != 0
        if w.clip_flags:
            res.clipped_windows += 1
            log.warning("window %d clipped (flags 0x%X): keeping the gains", w.seq, w.clip_flags)
        if not keep:
            ref = self.ref.ahead(w.end_sample * self.dt, self.tuner.pred_dt, self.tuner.n_ref)
            c = self.tuner.cycle(w.end_sample, w.states, w.u, ref)
            res.cycles += 1
            res.cycle_us.add(c.total_us)
            if self.gains_via_sdo:   # two numbered RxSdo writes: vel_gain takes the number before
                self.gains_seq = (self.gains_seq + 1) & 0xFFFF
            seq = self.gains_seq
            self.gains_seq = (self.gains_seq + 1) & 0xFFFF
            t_send = time.perf_counter()
            self._send_gains(seq, w.seq, c.gains)
            t_sent = time.perf_counter()
            answer_s = t_sent - t0   # (what the drive waits for: the record's writing comes after)
            res.answer_us.add(answer_s * 1e6)
            if answer_s > self.link_cfg["host_allowance_s"] and self.bench["time_mode"] == "realtime":
                self.slow_answers += 1   # (the first ten logged, then every hundredth: a slow machine's are many)
                if self.slow_answers <= 10 or self.slow_answers % 100 == 0:
                    log.warning("window %d: the answer took %.2f ms, over the %.2f ms allowance (tuner %.2f ms, "
                                "the gains out %.2f ms, the rest %.2f ms; %d such answers so far)", w.seq,
                                answer_s * 1e3, self.link_cfg["host_allowance_s"] * 1e3, c.total_us * 1e-3,
                                (t_sent - t_send) * 1e3, (t_send - t0) * 1e3 - c.total_us * 1e-3, self.slow_answers)
            self._sent(seq, w.end_sample, *c.gains)
        self.answered.append(w.seq)
        self._done(w.seq, keep)
        if self.recorder is not None:   # after the answer: the drive simulates on while we write
            if not keep:
                self.recorder.cycle(w, c, seq, dt=self.dt, node=self.link.codec.node,
                                    allowance_s=self.link_cfg["host_allowance_s"], answer_s=answer_s)
            self.recorder.flush()
        if self.allowance is not None and not keep:   # (after the record: the cycle's allowance is the one it ran on)
            raised = self.allowance.observe(answer_s)
            if raised is not None:
                self._use_allowance(raised)

    def _send_gains(self, seq: int, window_seq: int, gains) -> None:
        """Gains number seq: Gains_Seq (with the CRC that pairs it with its gains frame) and
        Set_Vel_Gains (float32), or Exact_Gains (float64) with quantisation off; on a CAN FD link
        one Answer_FD (float64 fields; float32 values unless quantisation is off)."""
        exact = self.link_cfg["quantization"] == "exact"
        if self.gains_via_sdo and not exact and not self.fd_answer:
            send_sdo_gains(self.link, seq, gains)
            return
        if self.fd_answer:
            kp, ki = (float(g) if exact else float(np.float32(g)) for g in gains)
            self.link.send("Answer_FD", {"Ans_Window_Seq": window_seq, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": seq,
                                         "Ans_Kp": kp, "Ans_Ki": ki})
            return
        if exact:   # float64 gains: no wire quantisation either way
            name, signals = "Exact_Gains", {"X_Kp": float(gains[0]), "X_Ki": float(gains[1])}
        else:
            name, signals = "Set_Vel_Gains", {"Vel_Gain": gains[0], "Vel_Integrator_Gain": gains[1]}
        crc = P.gains_crc(seq, P.layout(name).packer.encode(signals))   # pairs it with its number
        self.link.send("Bench_Host", {"Host_Mux": P.HOST_GAINS_SEQ, "Gains_Seq": seq, "Gains_Crc": crc,
                                      "Gains_Crc_Mode": 3})
        self.link.send(name, signals)

    def _sent(self, seq: int, end: int, kp: float, ki: float) -> None:
        """Gains number seq went out for the window ending at sample end."""
        res = self.result
        if seq in res.sent:   # its number came round again (16 bits): the old gains' fate first
            self._forget(seq)
        res.sent[seq] = (end, kp, ki)
        res.open.add(seq)
        while len(res.sent) > KEEP:
            self._forget(next(iter(res.sent)))

    def _forget(self, seq: int) -> None:
        res = self.result
        if seq in res.open:
            res.open.discard(seq)
            self._settle(seq)
        res.sent.pop(seq)
        res.acks.pop(seq, None)

    def _acked(self, seq: int, result: int, effect: int) -> None:
        """The drive's acknowledgement of gains seq (result 0: applied at sample effect)."""
        res = self.result
        if seq not in res.sent:   # not ours, or long gone
            return
        res.acks[seq] = (result, effect)
        if seq in res.open:
            res.open.discard(seq)
            self._settle(seq)

    def _settle(self, seq: int, counts: collections.Counter | None = None) -> None:
        """Count the fate of gains seq once (into counts, default the result's): unacknowledged,
        refused (fallback, bounds: no effect, early or late), late, a deadline miss."""
        c = self.result.settled if counts is None else counts
        end = self.result.sent[seq][0]
        ack = self.result.acks.get(seq)
        if ack is None:
            c["unacked"] += 1
            c["misses"] += 1
            return
        if ack[0] != P.ACK_APPLIED:
            c["refused"] += 1
            return
        late = ack[1] - end > self.latency_steps
        c["late"] += late
        if late and ack[1] - end <= self.period_steps:
            log.info("late effect: gains %d for the window at sample %d took effect at %d (%d samples after it, "
                     "%d modelled)", seq, end, ack[1], ack[1] - end, self.latency_steps)
        if ack[1] - end > self.period_steps:
            c["misses"] += 1
            log.info("deadline miss: gains %d for the window at sample %d took effect at %d", seq, end, ack[1])

    def summary(self) -> dict:
        res = self.result
        wall = time.perf_counter() - self.t_start if self.t_start else 0.0
        cpu = time.process_time() - self.cpu_start if self.t_start else 0.0
        counts = collections.Counter(res.settled)
        for seq in res.open:   # in flight now: unacknowledged so far
            self._settle(seq, counts)
        misses, unacked, late, refused = (counts[k] for k in ("misses", "unacked", "late", "refused"))
        sim_s = round(res.last_sample * self.dt, 9)
        lost = self.asm.frames_lost()
        return {
            "ise": res.ise_exact if res.ise_exact is not None else res.ise,
            "ise_wire_f32": res.ise,
            "wall_s": wall,
            "sim_s": sim_s,
            "cycles": res.cycles,
            "windows": res.windows,
            "deadline_misses": misses,
            "late_effects": late,     # gains that took effect after their modelled arrival (the lead)
            "unacked": unacked,
            "refused": refused,       # gains the drive acknowledged without applying them (fallback)
            "clipped_windows": res.clipped_windows,
            "frames": {"tx": self.link.counters["tx"], "rx": self.link.counters["rx"],
                       "rejected": self.link.counters["rejected"] + res.drive_rejected, "lost": lost},
            "bus_load_pct": 100.0 * self.link.busy_s / sim_s if sim_s else 0.0,
            "cycle_us": res.cycle_us.stats(),
            "answer_us": res.answer_us.stats(),   # the tuner's cycle and the rest of the answer
            "time_mode": self.bench["time_mode"],
            "quantization": self.link_cfg["quantization"],
            **self.info.summary(),   # protocol, firmware (and where it came from), the drive's state and errors
            "done": res.done,
            "cpu_steal_ms": self._steal_ms(),
            "incomplete_windows": self.asm.incomplete_windows,   # never tuned on (frames lost)
            "clear_errors_sent": self.clears,
            "host_allowance": self.allowance.summary() if self.allowance is not None else
            {"mode": "fixed", "start_s": self.link_cfg["host_allowance_s"], "end_s": self.link_cfg["host_allowance_s"]},
            "start_retries": self.start_retries,
            "version_requests": self.link.version_requests,   # attach's Get_Version requests (in frames.tx)
            **({"faults": self.faults.summary()} if self.faults is not None else {}),
            # CPU time of this process over the run (s), and as % of one core
            "host": {"cpu_s": round(cpu, 4), "cpu_pct": round(100.0 * cpu / wall, 1) if wall else None},
        }

    def _steal_ms(self) -> float | None:
        """CPU time (ms) stolen from this machine by its hypervisor during the run (cpu_steal_s)."""
        now = cpu_steal_s()
        if now is None or self.steal_start is None:
            return None
        return round(1e3 * (now - self.steal_start), 1)


def _unwrap24(value: int, near: int) -> int:
    """The sample index whose low 24 bits are `value`, closest to `near` from above."""
    k = (near & ~0xFFFFFF) | value
    return k + (1 << 24) if k < near - (1 << 23) else k


