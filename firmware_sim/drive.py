"""One emulated drive (an axis): sample -> control -> telemetry -> handle frames. The loops that
advance it, alone or with other axes on one clock, are firmware_sim.axes's.

Each tuning instant has a capture sample, where the drive sends its capture window, and an
effect sample, the modelled arrival of the answer (window and answer frames at the configured
bitrate, the host allowance, and the other axes' frames ahead of its own); with
link.gains_take_effect = at_instant the window is taken that latency before the instant, so the
gains take effect at the instant itself (hil.protocol.schedule.cycle_schedule). Lockstep:
simulated time advances only as the protocol allows; the drive simulates on to the effect
sample, waits there for the host's Cycle_Done and applies the new gains at exactly that sample.
Real time: the drive paces simulated time to the wall clock and never waits; gains that arrive
before their effect sample are held until it, later ones apply on arrival.

Everything received is checked: unknown ids are counted, wrong lengths and NaN, infinite or
out-of-bounds gains are rejected with an Error_Report and never applied. When the host falls
silent for longer than the watchdog timeout, the drive (link.watchdog_action hold, 0.5's
default) holds its last good gains, flags the fault (Axis_Error WATCHDOG_TIMER_EXPIRED: 0x800 in
0.5, 0x1000000 in 0.6; Controller_Error_Flag in 0.5) and keeps regulating until Clear_Errors; with
disarm (0.6's default, as 0.6 firmware) it also goes idle until Clear_Errors and a Set_Axis_State 8.

link.protocol picks the CAN Simple it speaks (odrive-0.5: ODrive firmware 0.5.6's, odrive-0.6:
0.6.10's; hil/protocol/drive-0.5.dbc, drive-0.6.dbc); every standard message of its protocol is
answered as the firmware does (firmware_sim.standard, axis_state, sdo).

The bench's extensions (capture windows, metrics, acknowledgements, error reports: Bench_Drive
and every 29-bit message) go out only once a host has spoken them (any Bench_Host, Exact_Gains,
Lockstep_Sync or Answer_FD frame; a tuning host sends its heartbeat before its start): a stock
CAN Simple client sees an ODrive's own traffic, the heartbeat and encoder estimates at their rates.

The drive owns its parts: the receive side (firmware_sim.frames.FrameHandler), the gains gate
(firmware_sim.gains.GainsGate) and the watchdog (firmware_sim.watchdog.Watchdog); its summary is
firmware_sim.summary's.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque
from operator import attrgetter

import can
import numpy as np

from firmware_sim.axis_state import AxisControl
from firmware_sim.frames import FrameHandler
from firmware_sim.gains import GainsGate
from firmware_sim.runner import PlantRunner
from firmware_sim.sdo import SdoServer
from firmware_sim.security import DriveSecurity
from firmware_sim.summary import drive_summary
from firmware_sim.watchdog import Watchdog
from hil.bus.faults import active as fault_layer_active
from hil.bus.faults import fault_latency_steps
from hil.bus.open import datagram_sender
from hil.protocol import codec as P
from hil.protocol import odrive as O
from hil.protocol.budget import answer_latency_steps
from hil.protocol.schedule import cycle_schedule, tuning_steps

log = logging.getLogger("firmware_sim")
TWO_PI = 2.0 * math.pi


def _kept_on(part: str, name: str) -> property:
    """Drive.<name> (read and write): the attribute `name` of the drive's part `part`."""
    return property(attrgetter(f"{part}.{name}"), lambda d, v: setattr(getattr(d, part), name, v))


class Drive:
    """One emulated drive on a bus: its configuration, timing and run state, what it sends, and
    the run; receiving, gains and watchdog are its parts' (their state also reads as its attributes)."""

    def __init__(self, bench: dict, bus: can.BusABC, node_id: int | None = None):
        run = bench["run"]
        self.bench = bench
        self.tuner = run["tuner"]
        self.link = bench["link"]
        self.limits = bench["drive"]
        self.bus = bus
        # udp_multicast (an axis's share of it too): frames sent without a can.Message each (Drive.put)
        self.datagrams = datagram_sender(getattr(bus, "raw", bus))
        self.protocol = self.link.get("protocol", P.DEFAULT_PROTOCOL)
        self.codec = P.Codec(bench["node_id"] if node_id is None else node_id, self.protocol)
        self.watchdog_bit = O.watchdog_bit(self.protocol)   # Axis_Error WATCHDOG_TIMER_EXPIRED of the protocol
        self.lockstep = bench["time_mode"] == "lockstep"
        self.exact = self.link["quantization"] == "exact"
        # a CAN FD link: the window in two Capture_FD frames carrying the last acknowledgement
        # (wire quantisation; exact windows are Exact_Sample frames), the answer in one Answer_FD
        self.fd_window = self.link["frames"] == "fd" and not self.exact
        dt = self.tuner["dt_s"]
        self.dt = dt
        self.n_w = round(self.tuner["window_s"] / dt)
        self.runner = PlantRunner(run["motor"], run["scenario"], self.tuner, run["seed"], window_steps=self.n_w)
        self.instants = [int(k) for k in tuning_steps(self.tuner, self.runner.n_steps)]
        self.period_steps = round(self.tuner["period_s"] / dt)
        self.hb_steps = max(1, round(self.link["heartbeat_period_s"] / dt))
        self.enc_steps = max(1, round(self.link["encoder_period_s"] / dt))
        # periodic duties (frames in, watchdog, encoder estimates) every tick_steps samples, at
        # the axis's window offset (axes on one bus do not all send at once; real time: place_ticks)
        self.tick_steps = math.gcd(self.hb_steps, self.enc_steps)
        self.tick_phase_steps = round(bench.get("window_offset_s", 0.0) / dt)
        self.latency_steps = self._latency_steps() if self.link["model_latency"] else 0
        self.latency_changed = False   # real time: a host's allowance changed latency_steps (firmware_sim.axes)
        faults = bench.get("faults")
        # lockstep with injected faults: the drive announces each wait (Lockstep_Await), and the
        # faults' delay and jitter lengthen each window's answer latency on the simulated clock
        self.announce_waits = self.lockstep and fault_layer_active(faults)
        self.fault_extra_steps = fault_latency_steps(faults, len(self.instants), dt) if self.announce_waits else None
        self.schedule = cycle_schedule(self.instants, self.latency_steps,
                                       self.link["gains_take_effect"] == "at_instant", self.fault_extra_steps)
        self.host_gone = False   # lockstep: the last wait for an answer timed out
        # real time: (window seq, effect sample) of the windows sent and not yet answered
        # (Cycle_Done); gains answer the oldest, and wait for its effect sample (with on_arrival,
        # the capture sample itself: they act on arrival)
        self.unanswered: deque[tuple[int, int]] = deque(maxlen=8)
        self.state = P.IDLE
        self.axis_error = 0
        self.done = False
        self.last_answered: int | None = None   # lockstep: the last window answered
        self.answered: set[int] = set()      # answered windows among those awaited (at most one)
        self.awaited: int | None = None        # the window whose answer the lockstep loop waits for
        self.window_seq = 0
        self.counters = {"rx": 0, "tx": 0, "rejected": 0, "unknown": 0, "ignored": 0, "acks": 0,
                         "deadline_misses": 0, "windows": 0, "unpaired_gains": 0, "stale_gains": 0,
                         "repeated_answers": 0, "lockstep_syncs": 0, "tx_errors": 0, "withheld": 0,
                         "security_ignored": 0, "sdo_unknown": 0, "sdo_read_only": 0, "sdo_writes": 0,
                         "allowance_updates": 0}
        self.extensions = False   # a host has spoken the bench's extensions: windows, acks, metrics go out
        self.recorder = None   # firmware_sim.record.DriveRecord (firmware-sim --record)
        self.lag_s = 0.0     # real time: how far simulated time has fallen behind the wall clock (s)
        self.realtime: dict | None = None   # real time: lag_ms {p50, p99, max}, overruns, behind_ms
        self.cpu_s = 0.0                     # CPU time of the drive's thread over the scenario (s)
        self.run_wall_s = 0.0                # wall time of the scenario (s)
        # its parts: the receive side, the gains gate (numbering, checks, acks), the watchdog and fallback
        self.frames = FrameHandler(self)
        self.gate = GainsGate(self)
        self.watchdog = Watchdog(self)
        self.axis = AxisControl(self)     # the state machine, limits and what the getters report
        self.sdo = SdoServer(self)        # 0.6's RxSdo / TxSdo
        # security.mode cmac: gains only through their AES-CMAC (firmware_sim.security)
        security = bench.get("security") or {}
        self.security = DriveSecurity(self, security) if security.get("mode") == "cmac" else None

    # the parts' state, under the drive's names (firmware_sim.axes, tests and benchmarks use them)
    armed = _kept_on("gate", "armed")
    numbered = _kept_on("gate", "numbered")
    crc_in_use = _kept_on("gate", "crc_in_use")
    next_seq = _kept_on("gate", "next_seq")
    last_seq = _kept_on("gate", "last_seq")
    pending = _kept_on("gate", "pending")
    hold_until = _kept_on("gate", "hold_until")
    applied = _kept_on("gate", "applied")
    ack_outbox = _kept_on("gate", "ack_outbox")
    last_host_step = _kept_on("watchdog", "last_host_step")
    last_host_wall = _kept_on("watchdog", "last_host_wall")
    fallback = _kept_on("watchdog", "fallback")
    fallback_step = _kept_on("watchdog", "fallback_step")
    fallback_lag_s = _kept_on("watchdog", "fallback_lag_s")
    ise_at_fallback = _kept_on("watchdog", "ise_at_fallback")

    # ------------------------------------------------------------------ timing model
    def _latency_steps(self, link: dict | None = None) -> int:
        """Samples from the tuning instant to the modelled arrival of the host's answer (with the
        other axes' frames that win the bus ahead of this one's: the bench's contention_s), on
        `link` (default: the drive's)."""
        return answer_latency_steps(link or self.link, self.n_w + 1, self.dt, self.bench.get("contention_s", 0.0))

    def set_host_allowance(self, allowance_s: float, raw: can.Message) -> None:
        """A host's measured cycle time (Bench_Host Host_Allowance, s): in real time with the
        latency modelled, the later windows are taken that much earlier than their frames' bus
        time alone; one that would take them a period early or more is rejected. Lockstep keeps
        the configured allowance (deterministic): the frame is ignored, and counted."""
        if self.lockstep or not self.link["model_latency"]:
            self.counters["ignored"] += 1
            return
        link = {**self.link, "host_allowance_s": allowance_s}
        steps = self._latency_steps(link)
        if steps >= self.period_steps:
            self.frames.reject(P.OUT_OF_BOUNDS, raw, f"host allowance {allowance_s * 1e3:.3f} ms: the answer "
                               f"latency ({steps} samples) must stay under the period ({self.period_steps})")
            return
        if steps != self.latency_steps:
            log.info("host allowance %.3f ms: answer latency %d samples (was %d)", allowance_s * 1e3, steps,
                     self.latency_steps)
        self.link, self.latency_steps, self.latency_changed = link, steps, True
        self.counters["allowance_updates"] += 1

    # ------------------------------------------------------------------ sending
    def send(self, name: str, signals: dict | None = None) -> None:
        lay = self.codec.layout(name)
        self.put(lay, lay.packer.encode(signals or {}) if lay.length else b"")

    def put(self, lay: P.Layout, data: bytes) -> None:
        """transmit the frame of layout `lay` with payload `data` (put_all of one frame)."""
        self.put_all(((lay, data),))

    def put_all(self, frames) -> None:
        """transmit each of frames (layout, payload) in order: on udp_multicast while nothing
        records the drive's frames, as python-can's datagrams without a can.Message each
        (hil.bus.open.DatagramSender), the checks and lookups made once for each run of frames of
        one layout and length (a capture window's 13 frames); each is checked and counted as
        transmit does."""
        if self.datagrams is None or self.recorder is not None:
            for lay, data in frames:
                self.transmit(self.codec.message(lay, data))
            return
        shape, send, arbitration_id = None, None, 0
        for lay, data in frames:
            if (lay, len(data)) != shape:
                shape = (lay, len(data))
                arbitration_id = self.codec.id_of(lay)
                send = None if self._extension_unspoken(arbitration_id, lay.extended) else \
                    self.datagrams.sender(arbitration_id, len(data), lay.extended, lay.fd)
            if send is None:
                self.counters["withheld"] += 1
                continue
            try:
                send(data)
            except can.CanError as e:
                self._not_sent(arbitration_id, e)
                continue
            self.counters["tx"] += 1

    def transmit(self, m: can.Message) -> None:
        """Put a frame on the bus. A frame the bus refuses (a full transmit queue, a dropped
        datagram) is lost and counted, as on a real controller: the firmware loop goes on. An
        extension frame before any host has spoken the extensions is withheld (counted)."""
        if self._withholds(m.arbitration_id, m.is_extended_id):
            return
        try:
            self.bus.send(m)
            if self.recorder is not None:
                self.recorder.frame("tx", m)
        except can.CanError as e:
            self._not_sent(m.arbitration_id, e)
            return
        self.counters["tx"] += 1

    def _withholds(self, arbitration_id: int, extended: bool) -> bool:
        """Whether this frame is an extension (an extended id, or Bench_Drive's command) before any
        host has spoken the extensions: then it is withheld and counted."""
        if self._extension_unspoken(arbitration_id, extended):
            self.counters["withheld"] += 1
            return True
        return False

    def _extension_unspoken(self, arbitration_id: int, extended: bool) -> bool:
        return not self.extensions and (extended or P.split_id(arbitration_id)[1] == self.codec.bench_drive_cmd)

    def _not_sent(self, arbitration_id: int, e: can.CanError) -> None:
        self.counters["tx_errors"] += 1
        if self.counters["tx_errors"] <= 10 or self.counters["tx_errors"] % 1000 == 0:
            log.warning("frame 0x%X not sent (%d so far): %s", arbitration_id, self.counters["tx_errors"], e)

    def send_heartbeat(self, encoder: bool = True) -> None:
        """ODrive's Heartbeat (with `encoder`: then its Encoder Estimates): 0.5's error flags, or
        0.6's Procedure_Result."""
        if self.protocol == "odrive-0.6":
            self.send("Heartbeat", {"Axis_Error": self.axis_error, "Axis_State": self.state,
                                    "Procedure_Result": self.axis.procedure_result,
                                    "Trajectory_Done_Flag": int(self.done)})
        else:
            self.send("Heartbeat", {"Axis_Error": self.axis_error, "Axis_State": self.state, "Motor_Error_Flag": 0,
                                    "Encoder_Error_Flag": 0, "Controller_Error_Flag": int(self.fallback),
                                    "Trajectory_Done_Flag": int(self.done)})
        if encoder:
            self.send_encoder_estimates()

    def send_encoder_estimates(self) -> None:
        x = self.runner.x
        pp = self.runner.plant.pole_pairs
        pos = float(x[0] / pp / TWO_PI) + self.axis.pos_offset
        self.send("Get_Encoder_Estimates", {"Pos_Estimate": max(-3.4e38, min(3.4e38, pos)),
                                            "Vel_Estimate": float(x[1] / TWO_PI)})

    def send_metrics(self) -> None:
        r = self.runner
        self.send("Bench_Drive", {"Drive_Mux": P.MUX_METRICS, "ISE": float(r.ise), "Metrics_Sample": r.k & 0xFFFFFF})
        if self.exact:
            self.send("Exact_Metrics", {"X_ISE": float(r.ise), "X_Metrics_Sample": r.k & 0xFFFFFFFF})

    def _metrics_due(self) -> None:
        """Metrics (ground-truth ISE so far) with every metrics_every-th window."""
        if self.counters["windows"] % self.link["metrics_every"] == 0:
            self.send_metrics()

    def send_window(self) -> int:
        states, u = self.runner.window()
        seq = self.window_seq
        ack = self.gate.window_ack() if self.fd_window else None
        self.put_all(P.window_payloads(self.codec, seq, self.runner.k, states, u, self.exact, self.fd_window, ack))
        self.window_seq = (self.window_seq + 1) & 0xFFFF
        self.counters["windows"] += 1
        return seq

    # ------------------------------------------------------------------ receiving, gains, watchdog: the parts'
    def poll(self, timeout: float = 0.0) -> None:
        """Handle every frame already received; wait up to `timeout` (s) for the first one."""
        self.frames.poll(timeout)

    def handle(self, frame: can.Message) -> None:
        """Validate and act on one received frame. Never raises."""
        self.frames.handle(frame)

    def reject(self, code: int, frame: can.Message, why: str) -> None:
        self.frames.reject(code, frame, why)

    def _apply_pending(self) -> None:
        self.gate.apply_pending()

    def flush_acks(self) -> None:
        """Acknowledgements no window will carry (the run is over) as Gains_Ack frames."""
        self.gate.flush_acks()

    def enter_fallback(self, why: str) -> None:
        self.watchdog.enter_fallback(why)

    def check_watchdog(self) -> None:
        self.watchdog.check()

    def _on_clear_errors(self, f: P.Frame) -> None:
        """Clear_Errors (FrameHandler hands it here); 0.6's Identify byte is counted."""
        if f.signals.get("Identify"):
            self.axis.identify_requests += 1
        self.watchdog.clear_errors()

    # ------------------------------------------------------------------ the run
    def run(self, start_timeout_s: float = 30.0) -> dict:
        """Wait for the start command, run the scenario, report the end; returns the drive summary
        (this axis alone: firmware_sim.axes.run_axes runs several on one clock)."""
        from firmware_sim.axes import run_axes

        out = run_axes([self], start_timeout_s)
        return out["axes"][0]

    def _run_open_loop_capture(self) -> None:
        """Open-loop voltage step (identification): stream the measured (ia, w) every
        link.capture_every_s from sample 0, eleven samples to a capture window (DC plant only)."""
        r = self.runner
        every = max(1, round(self.link["capture_every_s"] / self.dt))
        rows: list[tuple] = []
        meas = np.empty(5)
        v = float(r.open_loop_v)
        from firmware_sim.plant import measure_dc

        for k in range(0, r.n_steps + 1, every):
            self._advance_with_periodic(k)
            measure_dc(r.x, r.k, r.plant.scen, r.plant.noise_seed, meas)
            rows.append((0.0, meas[1], meas[0], 0.0, 0.0))   # theta, w, ia, ib, integral (window layout)
            if len(rows) == P.MAX_CLASSIC_SAMPLES or k + every > r.n_steps:
                states = np.array(rows)
                for m in P.window_frames(self.codec, self.window_seq, r.k, states, np.full(len(rows) - 1, v),
                                         self.exact):
                    self.transmit(m)
                self.window_seq = (self.window_seq + 1) & 0xFFFF
                self.counters["windows"] += 1
                rows = []
                self.poll(0.0)

    def _advance_with_periodic(self, k_target: int) -> None:
        """Integrate to k_target in chunks between the periodic duties (lockstep, open loop)."""
        r = self.runner
        k_target = min(k_target, r.n_steps)   # the runner stops at n_steps: a later target never comes
        while r.k < k_target:
            r.advance_to(min(k_target, self.next_tick()))
            self._periodic_duties()

    def next_tick(self) -> int:
        """The sample of the next periodic tick after the current one."""
        k = self.runner.k - self.tick_phase_steps
        return (k // self.tick_steps + 1) * self.tick_steps + self.tick_phase_steps

    def place_ticks(self) -> None:
        """Real time: the periodic ticks in the longer of the two gaps between a tuning instant
        (where held gains take effect) and a capture (latency_steps before an instant), so that a
        tick's duties neither delay the gains' effect or the window nor wait for them: half-way
        from an instant to the next capture, or two thirds of the way from a capture to its
        instant (sending the window is the drive's costliest work: on a slow machine, a tick
        half-way waited for it; HIL_SLOWER=3.9, drive lag at ticks up to 3 ms). Called at the
        start and when the latency changes (one tick interval stretches or shrinks then)."""
        if not self.instants:
            return
        latency = self.latency_steps % self.period_steps   # from a capture to its instant
        to_capture = self.period_steps - latency           # from an instant to the next capture
        offset = to_capture // 2 if to_capture >= latency else -(latency // 3)
        self.tick_phase_steps = (self.instants[0] + offset) % self.tick_steps

    def _periodic_duties(self) -> None:
        """On a tick: heartbeats every heartbeat_period_s, encoder estimates every encoder_period_s,
        then frames in and the watchdog."""
        k = self.runner.k - self.tick_phase_steps
        if k % self.tick_steps:
            return
        if k % self.hb_steps == 0:
            self.send_heartbeat(encoder=False)
        if k % self.enc_steps == 0:
            self.send_encoder_estimates()
        self.poll(0.0)
        self.check_watchdog()

    def _await_answer(self, seq: int) -> None:
        if self.announce_waits:
            self.send("Lockstep_Await", {"X_Await_Window_Seq": seq, "X_Await_Sample": self.runner.k & 0xFFFFFFFF})
        t_end = time.monotonic() + self.link["answer_timeout_s"]
        try:
            while seq not in self.answered:
                left = t_end - time.monotonic()
                if left <= 0:
                    self.counters["deadline_misses"] += 1
                    self.host_gone = True
                    self.enter_fallback(f"no answer to window {seq} within {self.link['answer_timeout_s']} s")
                    return
                self.poll(min(left, 0.05))
            self.host_gone = False
        finally:
            self.answered.clear()
            self.awaited = None

    def _warm_window(self) -> None:
        """Encode one window unsent, so the first real one is not slowed by first-call costs
        (a BLDC drive's: the DC motor is identified open loop, with no capture windows), and load
        the kernels that decode the host's FD answers and that give a Get_Iq request its current
        (compiled at its first request on a cold cache, that stopped a stock client's run 373 ms)."""
        self.codec.warm()
        self.axis.current()
        if self.runner.plant.kind != "bldc":
            return
        states, u = self.runner.window()
        P.window_frames(self.codec, 0, self.runner.k, states, u, self.exact)

    def summary(self, wall_s: float, started: bool) -> dict:
        """The drive's end-of-run summary (firmware_sim.summary)."""
        return drive_summary(self, wall_s, started)
