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
silent for longer than the watchdog timeout, the drive holds its last good gains, flags the
fault (Axis_Error 0x800, Controller_Error_Flag) and keeps regulating until Clear_Errors.
"""

from __future__ import annotations

import logging
import math
import time
from collections import deque

import can
import numpy as np

from firmware_sim.runner import PlantRunner
from hil.bus.faults import active as fault_layer_active
from hil.bus.faults import fault_latency_steps
from hil.protocol import codec as P
from hil.protocol.budget import answer_latency_steps
from hil.protocol.schedule import cycle_schedule, tuning_steps

log = logging.getLogger("firmware_sim")
TWO_PI = 2.0 * math.pi


class Drive:
    """One emulated drive on a bus."""

    def __init__(self, bench: dict, bus: can.BusABC, node_id: int | None = None):
        run = bench["run"]
        self.bench = bench
        self.tuner = run["tuner"]
        self.link = bench["link"]
        self.limits = bench["drive"]
        self.bus = bus
        self.codec = P.Codec(bench["node_id"] if node_id is None else node_id)
        self.lockstep = bench["time_mode"] == "lockstep"
        self.exact = self.link["quantization"] == "exact"
        # a CAN FD link: the window in two Capture_FD frames carrying the last acknowledgement
        # (wire quantisation; exact windows are Exact_Sample frames), the answer in one Answer_FD
        self.fd_window = self.link["frames"] == "fd" and not self.exact
        self.ack_outbox: deque[tuple[int, int, int]] = deque()   # (seq, result, effect sample) for the next window
        dt = self.tuner["dt_s"]
        self.dt = dt
        self.n_w = round(self.tuner["window_s"] / dt)
        self.runner = PlantRunner(run["motor"], run["scenario"], self.tuner, run["seed"], window_steps=self.n_w)
        self.instants = [int(k) for k in tuning_steps(self.tuner, self.runner.n_steps)]
        self.period_steps = round(self.tuner["period_s"] / dt)
        self.hb_steps = max(1, round(self.link["heartbeat_period_s"] / dt))
        self.enc_steps = max(1, round(self.link["encoder_period_s"] / dt))
        # periodic duties (frames in, watchdog, encoder estimates) every tick_steps samples, at
        # the phase of the axis's tuning instants (axes on one bus do not all send at once)
        self.tick_steps = math.gcd(self.hb_steps, self.enc_steps)
        self.phase_steps = round(bench.get("window_offset_s", 0.0) / dt)
        self.latency_steps = self._latency_steps() if self.link["model_latency"] else 0
        faults = bench.get("faults")
        # lockstep with injected faults: the drive announces each wait (Lockstep_Await), and the
        # faults' delay and jitter lengthen each window's answer latency on the simulated clock
        self.announce_waits = self.lockstep and fault_layer_active(faults)
        self.fault_extra_steps = fault_latency_steps(faults, len(self.instants), dt) if self.announce_waits else None
        self.schedule = cycle_schedule(self.instants, self.latency_steps,
                                       self.link["gains_take_effect"] == "at_instant", self.fault_extra_steps)
        self.host_gone = False   # lockstep: the last wait for an answer timed out
        self.hold_until: int | None = None   # real time: held gains take effect at this sample
        # real time: (window seq, effect sample) of the windows sent and not yet answered
        # (Cycle_Done); gains answer the oldest, and wait for its effect sample (with on_arrival,
        # the capture sample itself: they act on arrival)
        self.unanswered: deque[tuple[int, int]] = deque(maxlen=8)
        self.state = P.IDLE
        self.axis_error = 0
        self.fallback = False
        self.done = False
        self.armed: tuple[int, int | None] | None = None   # (Gains_Seq, CRC) for the next gains frame
        self.numbered = False   # the host numbers its gains (has sent a Gains_Seq)
        self.crc_in_use = False   # ... and checks them (has sent a Gains_Crc): every pair needs one
        self.next_seq = 0
        self.last_seq: int | None = None        # number of the last gains accepted
        self.last_answered: int | None = None   # lockstep: the last window answered
        self.pending: tuple[int, float, float] | None = None   # (seq, kp, ki) awaiting its effect step
        self.answered: set[int] = set()      # answered windows among those awaited (at most one)
        self.awaited: int | None = None        # the window whose answer the lockstep loop waits for
        self.window_seq = 0
        self.last_host_step = 0
        self.last_host_wall = time.monotonic()
        self.counters = {"rx": 0, "tx": 0, "rejected": 0, "unknown": 0, "ignored": 0, "acks": 0,
                         "deadline_misses": 0, "windows": 0, "unpaired_gains": 0, "stale_gains": 0,
                         "repeated_answers": 0, "lockstep_syncs": 0, "tx_errors": 0}
        self.fallback_step: int | None = None
        self.lag_s = 0.0     # real time: how far simulated time has fallen behind the wall clock (s)
        self.fallback_lag_s: float | None = None   # lag_s when the drive entered fallback
        self.ise_at_fallback = 0.0
        self.applied: list[tuple[int, int, float, float]] = []   # (seq, sample, kp, ki) of every gains applied
        self.realtime: dict | None = None   # real time: lag_ms {p50, p99, max}, overruns, behind_ms
        self.cpu_s = 0.0                     # CPU time of the drive's thread over the scenario (s)
        self.run_wall_s = 0.0                # wall time of the scenario (s)

    # ------------------------------------------------------------------ timing model
    def _latency_steps(self) -> int:
        """Samples from the tuning instant to the modelled arrival of the host's answer (with the
        other axes' frames that win the bus ahead of this one's: the bench's contention_s)."""
        return answer_latency_steps(self.link, self.n_w + 1, self.dt, self.bench.get("contention_s", 0.0))

    # ------------------------------------------------------------------ sending
    def send(self, name: str, signals: dict | None = None) -> None:
        self.transmit(self.codec.encode(name, signals))

    def transmit(self, m: can.Message) -> None:
        """Put a frame on the bus. A frame the bus refuses (a full transmit queue, a dropped
        datagram) is lost and counted, as on a real controller: the firmware loop goes on."""
        try:
            self.bus.send(m)
        except can.CanError as e:
            self.counters["tx_errors"] += 1
            if self.counters["tx_errors"] <= 10 or self.counters["tx_errors"] % 1000 == 0:
                log.warning("frame 0x%X not sent (%d so far): %s", m.arbitration_id, self.counters["tx_errors"], e)
            return
        self.counters["tx"] += 1

    def send_heartbeat(self, encoder: bool = True) -> None:
        """ODrive's Heartbeat (with `encoder`: then its Encoder Estimates)."""
        self.send("Heartbeat", {"Axis_Error": self.axis_error, "Axis_State": self.state, "Motor_Error_Flag": 0,
                                "Encoder_Error_Flag": 0, "Controller_Error_Flag": int(self.fallback),
                                "Trajectory_Done_Flag": int(self.done)})
        if encoder:
            self.send_encoder_estimates()

    def send_encoder_estimates(self) -> None:
        x = self.runner.x
        pp = self.runner.plant.pole_pairs
        self.send("Get_Encoder_Estimates", {"Pos_Estimate": float(x[0] / pp / TWO_PI),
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
        ack = None
        if self.fd_window:
            while len(self.ack_outbox) > 1:   # (more than one since the last window: the older ones on their own)
                self._send_ack(*self.ack_outbox.popleft())
            ack = self.ack_outbox.popleft() if self.ack_outbox else None
        for m in P.window_frames(self.codec, seq, self.runner.k, states, u, self.exact, self.fd_window, ack):
            self.transmit(m)
        self.window_seq = (self.window_seq + 1) & 0xFFFF
        self.counters["windows"] += 1
        return seq

    def reject(self, code: int, frame: can.Message, why: str) -> None:
        self.counters["rejected"] += 1
        if code == P.UNKNOWN_ID:
            self.counters["unknown"] += 1
        log.warning("rejected frame 0x%X [%s]: %s", frame.arbitration_id, bytes(frame.data).hex(), why)
        self.send("Bench_Drive", {"Drive_Mux": P.MUX_ERROR, "Error_Code": code,
                                  "Rejected_Id": frame.arbitration_id & 0xFFFF,
                                  "Rejected_Count": self.counters["rejected"] & 0xFFFF,
                                  "Unknown_Count": self.counters["unknown"] & 0xFFFF})

    # ------------------------------------------------------------------ receiving
    def poll(self, timeout: float = 0.0) -> None:
        """Handle every frame already received; wait up to `timeout` (s) for the first one."""
        frame = self.bus.recv(timeout)
        while frame is not None:
            self.handle(frame)
            frame = self.bus.recv(0.0)

    def handle(self, frame: can.Message) -> None:
        """Validate and act on one received frame. Never raises."""
        try:
            # a remote request names a drive-sent message (Get_Iq, Get_Encoder_Estimates)
            f = self.codec.decode(frame, sender=None if frame.is_remote_frame else "Host")
        except P.ProtocolError as e:
            self.reject(e.code, frame, str(e))
            return
        except Exception as e:  # a drive must survive anything on the wire
            self.reject(P.BAD_VALUE, frame, f"undecodable: {e}")
            return
        if f is None or (frame.is_remote_frame and f.sender != "Host" and f.name not in self._REQUESTS):
            self.counters["ignored"] += 1      # another node's, or our own echo (udp_multicast)
            return
        self.counters["rx"] += 1
        # the watchdog is fed by the host's frames; in lockstep not by its heartbeat (sent on the
        # wall clock, it means nothing in simulated time) nor by a Lockstep_Sync (sent by the bench)
        if not (f.name == "Lockstep_Sync" or (self.lockstep and f.name == "Bench_Host"
                                              and f.signals.get("Host_Mux") == P.HOST_HEARTBEAT)):
            self.last_host_step = self.runner.k
            self.last_host_wall = time.monotonic()
        if self.armed is not None and f.name not in ("Set_Vel_Gains", "Exact_Gains") and not (
                f.name == "Bench_Host" and f.signals.get("Host_Mux") in (P.HOST_HEARTBEAT, P.HOST_GAINS_SEQ)):
            self.armed = None    # a Gains_Seq numbers only the gains frame right after it
        if frame.is_remote_frame and f.name not in self._REQUESTS:
            self.reject(P.BAD_VALUE, frame, f"remote frame for {f.name}: a command carries data")
            return
        try:
            getattr(self, "_on_" + f.name.lower(), self._on_unhandled)(f)
        except Exception as e:  # a handler's slip must not stop the firmware loop
            log.exception("handling %s", f.name)
            self.reject(P.BAD_VALUE, frame, f"{f.name}: {e}")

    _REQUESTS = ("Get_Encoder_Estimates", "Get_Iq")

    def _on_unhandled(self, f: P.Frame) -> None:
        self.reject(P.UNKNOWN_ID, f.raw, f"{f.name} is not a command")

    def _on_set_vel_gains(self, f: P.Frame) -> None:
        self._gains_frame(f, f.signals["Vel_Gain"], f.signals["Vel_Integrator_Gain"])

    def _on_exact_gains(self, f: P.Frame) -> None:
        self._gains_frame(f, f.signals["X_Kp"], f.signals["X_Ki"])

    def _gains_frame(self, f: P.Frame, kp: float, ki: float) -> None:
        """Check a gains frame, then number it: with the Gains_Seq armed just before it; for a host
        that never numbers its gains (ODrive's layout alone), the previous number plus one. Once
        the host numbers them, an unnumbered frame, one whose bytes fail the armed CRC, or one not
        newer than the last applied (a repeat, or an older answer behind a newer one) is dropped
        unacknowledged: gains apply at most once and never after newer ones."""
        armed, self.armed = self.armed, None
        result = self._gains_result(kp, ki)
        if result:
            if armed is not None:
                seq = armed[0]
            else:   # (a host that numbers nothing: every gains frame takes the next number, refused or not)
                seq, self.next_seq = self.next_seq, (self.next_seq + 1) & 0xFFFF
            self._refuse_gains(f, seq, kp, ki, result)
            return
        if armed is None and self.numbered:
            self.counters["unpaired_gains"] += 1
            log.warning("gains frame [%s] without its Gains_Seq: dropped", bytes(f.raw.data).hex())
            return
        if armed is None:
            seq = self.next_seq
        else:
            seq, crc = armed
            if crc is None and self.crc_in_use:
                self.counters["unpaired_gains"] += 1
                log.warning("gains frame [%s] numbered %d without the CRC this host sends: dropped",
                            bytes(f.raw.data).hex(), seq)
                return
            if crc is not None and P.gains_crc(seq, bytes(f.raw.data)) != crc:
                self.counters["unpaired_gains"] += 1
                log.warning("gains frame [%s] fails Gains_Seq %d's CRC: dropped", bytes(f.raw.data).hex(), seq)
                return
            if self._stale(seq):
                return
        self.last_seq = seq
        self.next_seq = (seq + 1) & 0xFFFF
        self._set_gains(seq, kp, ki)

    def _gains_result(self, kp: float, ki: float) -> int:
        """0 for finite gains within the drive's limits, else the Error_Code."""
        if not P.finite(kp, ki):
            return P.NOT_FINITE
        (klo, khi), (ilo, ihi) = self.limits["kp"], self.limits["ki"]
        return 0 if klo <= kp <= khi and ilo <= ki <= ihi else P.OUT_OF_BOUNDS

    def _refuse_gains(self, f: P.Frame, seq: int, kp: float, ki: float, result: int) -> None:
        self.reject(result, f.raw, f"gains kp={kp!r} ki={ki!r} not finite or outside {self.limits}")
        self._ack(seq, P.ACK_NOT_FINITE if result == P.NOT_FINITE else P.ACK_OUT_OF_BOUNDS)

    def _stale(self, seq: int) -> bool:
        """Whether gains number seq is not newer than the last applied (counted, dropped)."""
        if self.last_seq is not None and not 0 < (seq - self.last_seq) & 0xFFFF < 0x8000:
            self.counters["stale_gains"] += 1
            log.warning("gains %d not newer than %d (a repeat or a reordered answer): dropped", seq, self.last_seq)
            return True
        return False

    def _on_answer_fd(self, f: P.Frame) -> None:
        """The whole answer to a window in one CAN FD frame: gains (numbered, checked) unless
        Ans_Keep_Gains, then what Cycle_Done does."""
        s = f.signals
        if not s["Ans_Keep_Gains"]:
            seq, kp, ki = int(s["Ans_Gains_Seq"]), s["Ans_Kp"], s["Ans_Ki"]
            result = self._gains_result(kp, ki)
            if result:
                self._refuse_gains(f, seq, kp, ki, result)
            elif not self._stale(seq):
                self.numbered = True
                self.last_seq = seq
                self.next_seq = (seq + 1) & 0xFFFF
                self._set_gains(seq, kp, ki)
        self._window_answered(f, int(s["Ans_Window_Seq"]))

    def _set_gains(self, seq: int, kp: float, ki: float) -> None:
        """Valid, numbered gains: refused in fallback; in lockstep pending for the effect sample;
        in real time held for it, or applied on arrival."""
        if self.fallback:
            self._ack(seq, P.ACK_NOT_RUNNING)   # held gains until Clear_Errors
            return
        if self.lockstep:
            self.pending = (seq, float(kp), float(ki))
            return
        if self.pending is not None:
            self._apply_pending()   # newer gains came before the held ones' effect sample: those act now
        self.pending = (seq, float(kp), float(ki))
        self.hold_until = self.unanswered[0][1] if self.unanswered else None
        if self.hold_until is None or self.runner.k >= self.hold_until:
            self._apply_pending()   # on arrival, or late

    def _on_bench_host(self, f: P.Frame) -> None:
        s = f.signals
        mux = s["Host_Mux"]
        if mux == P.HOST_GAINS_SEQ:
            mode = int(s["Gains_Crc_Mode"])
            if mode in (1, 2):   # one bit of the mode flipped on the way: nothing in this frame is sure
                self.reject(P.BAD_VALUE, f.raw, f"Gains_Seq with Gains_Crc_Mode {mode}: an altered frame")
                return
            self.numbered = True
            self.crc_in_use |= mode == 3
            self.armed = (int(s["Gains_Seq"]), int(s["Gains_Crc"]) if mode == 3 else None)
        elif mux == P.HOST_OPEN_LOOP:
            v = s["Open_Loop_Voltage"]
            u_limit = self.runner.plant.u_limit   # inf for an unsaturated source
            if not P.finite(v):
                self.reject(P.NOT_FINITE, f.raw, "open-loop voltage not finite")
            elif abs(v) > u_limit:
                self.reject(P.OUT_OF_BOUNDS, f.raw, f"open-loop voltage {v!r} V beyond the drive's +-{u_limit} V")
            else:
                self.runner.open_loop_v = float(v)
        elif mux == P.HOST_CYCLE_DONE:
            self._window_answered(f, int(s["Done_Window_Seq"]))

    def _on_lockstep_sync(self, f: P.Frame) -> None:
        """The fault layer ate this window's Cycle_Done: go on without an answer (lockstep)."""
        self.counters["lockstep_syncs"] += 1
        self._window_answered(f, int(f.signals["X_Sync_Window_Seq"]))

    def _window_answered(self, f: P.Frame, seq: int) -> None:
        if not self.lockstep:   # real time waits for nobody; that window is answered
            if any(w == seq for w, _k in self.unanswered):
                while self.unanswered.popleft()[0] != seq:
                    pass
            return
        if seq == self.last_answered:
            self.counters["repeated_answers"] += 1   # a repeat on the bus: answered already
            return
        if seq != self.awaited:
            # an answer to a window not sent yet (or long gone) would let a later window pass unanswered
            self.reject(P.BAD_VALUE, f.raw, f"Cycle_Done for window {seq}, awaiting {self.awaited}")
            return
        self.answered.add(seq)
        self.last_answered = seq

    def _on_set_axis_state(self, f: P.Frame) -> None:
        req = int(f.signals["Axis_Requested_State"])
        if req not in (P.IDLE, P.CLOSED_LOOP, P.OPEN_LOOP):
            self.reject(P.BAD_VALUE, f.raw, f"axis state {req} not supported")
            return
        if req == P.OPEN_LOOP and self.runner.plant.kind != "dc":
            self.reject(P.BAD_VALUE, f.raw, "open-loop voltage mode needs the dc plant")
            return
        self.state = req

    def _on_set_input_vel(self, f: P.Frame) -> None:
        v = f.signals["Input_Vel"]
        if not P.finite(v):
            self.reject(P.NOT_FINITE, f.raw, "speed reference not finite")
            return
        lo, hi = P.signal_range("Bench_Drive", "Speed")   # a speed the drive could not report back
        if not lo <= v * TWO_PI <= hi:
            self.reject(P.OUT_OF_BOUNDS, f.raw, f"speed reference {v!r} rev/s outside [{lo}, {hi}] rad/s")
            return
        self.runner.set_reference_from_now(float(v) * TWO_PI)

    def _on_estop(self, f: P.Frame) -> None:
        self.axis_error |= P.ERROR_ESTOP_REQUESTED
        self.state = P.IDLE

    def _on_clear_errors(self, f: P.Frame) -> None:
        self.axis_error = 0
        if self.fallback:
            log.info("fallback cleared at sample %d", self.runner.k)
        self.fallback = False

    def _on_get_encoder_estimates(self, f: P.Frame) -> None:
        if f.signals.get("remote"):
            self.send_heartbeat()
        else:
            self.reject(P.BAD_VALUE, f.raw, "Get_Encoder_Estimates is sent by the drive")

    _on_heartbeat = _on_unhandled
    _on_capture_fd = _on_unhandled
    _on_lockstep_await = _on_unhandled
    _on_bench_drive = _on_unhandled
    _on_exact_sample = _on_unhandled
    _on_exact_metrics = _on_unhandled

    def _on_get_iq(self, f: P.Frame) -> None:
        if not f.signals.get("remote"):
            self.reject(P.BAD_VALUE, f.raw, "Get_Iq is sent by the drive")
            return
        x = self.runner.x
        i = float(np.hypot(x[2], x[3])) if self.runner.plant.kind == "bldc" else float(x[0])
        self.send("Get_Iq", {"Iq_Setpoint": 0.0, "Iq_Measured": i})

    # ------------------------------------------------------------------ gains and watchdog
    def _apply_pending(self) -> None:
        if self.pending is None:
            return
        seq, kp, ki = self.pending
        self.pending = None
        self.runner.gains = np.array([kp, ki])
        self.applied.append((seq, self.runner.k, kp, ki))
        self._ack(seq, 0)

    def _ack(self, seq: int, result: int) -> None:
        """Gains_Ack for gains seq (result 0: applied at this sample); on a CAN FD link it rides in
        the next window's first frame."""
        self.counters["acks"] += 1
        if self.fd_window:
            self.ack_outbox.append((seq, result, self.runner.k))
        else:
            self._send_ack(seq, result, self.runner.k)

    def _send_ack(self, seq: int, result: int, sample: int) -> None:
        self.send("Bench_Drive", {"Drive_Mux": P.MUX_ACK, "Ack_Seq": seq, "Ack_Result": result,
                                  "Effect_Sample": sample & 0xFFFFFFFF})

    def flush_acks(self) -> None:
        """Acknowledgements no window will carry (the run is over) as Gains_Ack frames."""
        while self.ack_outbox:
            self._send_ack(*self.ack_outbox.popleft())

    def enter_fallback(self, why: str) -> None:
        if not self.fallback:
            self.fallback = True
            self.fallback_step = self.runner.k
            self.fallback_lag_s = self.lag_s
            self.ise_at_fallback = self.runner.ise
            self.axis_error |= P.ERROR_WATCHDOG_TIMER_EXPIRED
            self.pending = None
            log.warning("watchdog: %s; holding kp=%.4g ki=%.4g from sample %d", why, *self.runner.gains,
                        self.runner.k)
            self.send_heartbeat()

    def check_watchdog(self) -> None:
        timeout = self.link["watchdog_timeout_s"]
        if self.lockstep:
            silent = (self.runner.k - self.last_host_step) * self.dt > timeout
        else:
            silent = time.monotonic() - self.last_host_wall > timeout
        if silent and not self.fallback and self.state == P.CLOSED_LOOP:
            self.enter_fallback(f"no host frame for more than {timeout} s")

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
        k = self.runner.k - self.phase_steps
        return (k // self.tick_steps + 1) * self.tick_steps + self.phase_steps

    def _periodic_duties(self) -> None:
        """On a tick: heartbeats every heartbeat_period_s, encoder estimates every encoder_period_s,
        then frames in and the watchdog."""
        k = self.runner.k - self.phase_steps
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
        """Encode one window unsent, so the first real one is not slowed by first-call costs."""
        states, u = self.runner.window()
        P.window_frames(self.codec, 0, self.runner.k, states, u, self.exact)

    def summary(self, wall_s: float, started: bool) -> dict:
        r = self.runner
        after = None
        if self.fallback_step is not None and r.k > self.fallback_step:
            # RMS speed error (rad/s) while regulating on the held gains
            after = math.sqrt((r.ise - self.ise_at_fallback) / ((r.k - self.fallback_step) * self.dt))
        return {"node_id": self.codec.node, "started": started, "ise": r.ise, "ise_after_startup": r.ise_after_startup,
                "samples": r.k,
                "sim_s": round(r.k * self.dt, 9),
                "wall_s": wall_s, "fallback": self.fallback, "fallback_step": self.fallback_step,
                "rms_error_after_fallback": after, "lag_ms": round(self.lag_s * 1e3, 3),
                "fallback_lag_ms": None if self.fallback_lag_s is None else round(self.fallback_lag_s * 1e3, 3),
                "latency_steps": self.latency_steps, "final_gains": r.gains.tolist(),
                "cpu_s": round(self.cpu_s, 4),
                "cpu_pct": round(100.0 * self.cpu_s / self.run_wall_s, 1) if self.run_wall_s else None,
                "realtime": self.realtime, **self.counters}
