"""The fault layer: a python-can bus that wraps any other one and injects seeded faults.

    can.Bus(interface="faults", bus={"interface": "virtual", "channel": "x"}, faults={...}, seed=1)

(registered through python-can's `can.interface` entry point), or a `faults:` section in a bench
config, which wraps the host's bus. Directions are named from the host's side: the frames it
receives are drive_to_host, those it sends host_to_drive (frames the DBC says the host sends
are never faulted on the way in: on udp_multicast a sender hears its own frames).

Per direction, optionally only for some messages (`messages`: DBC names or ids): drop (a rate,
in bursts of drop_burst frames), duplicate, reorder (the frame is held back behind the next
reorder_window frames of its sender's burst, and goes at the latest when the burst ends: the
sender waits for frames, or no more come), corrupt (a flipped bit that CAN's CRC catches: the frame
is lost, an error frame; or, with corrupt_mode deliver, delivered wrong to exercise the
protocol's own checks), delay (delay_s plus a uniform jitter up to jitter_s), and a silence
(every frame lost from at_s for for_s). A babbling node floods frames of one id at rate_hz; it
wins arbitration against higher ids, which are lost with the share of the bus it takes.

Every decision is a draw from a stream of its own per (direction, id, multiplexer value),
seeded from the run's seed, so a lockstep run repeats bit for bit whatever the threads do. Times
are the run's (`clock`: seconds since start_clock(), or, in lockstep, the simulated time the
host gives). In lockstep two rules keep the emulation's handshake alive: delays are modelled by
the drive on its simulated clock (fault_latency_steps), not held here, and
a Cycle_Done that a fault eats is replaced by an emulator-only Lockstep_Sync (the drive goes on
without an answer, as a real drive would, and its watchdog is not fed); the host's heartbeat,
sent on the wall clock, is left alone there.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import random
import threading
import time

import can
import numpy as np

from hil.bus.open import open_can
from hil.protocol import codec as P
from hil.protocol.budget import frame_time_s
from hil.rng import hash_uniform

DIRECTIONS = ("drive_to_host", "host_to_drive")
KINDS = ("dropped", "silenced", "starved", "corrupted_crc", "corrupted_delivered", "duplicated", "reordered",
         "delayed", "babble_frames", "lockstep_syncs")
LOST = ("dropped", "silenced", "starved", "corrupted_crc")


def fault_latency_steps(faults: dict, n: int, dt: float) -> np.ndarray:
    """Lockstep's model of the fault layer's delay and jitter: the samples each of n answers takes
    beyond the modelled latency (delay_s plus a uniform share of jitter_s, each way, drawn from
    the faults' seed per window: the same in every run)."""
    extra = np.zeros(n)
    for j, d in enumerate(("drive_to_host", "host_to_drive")):
        c = faults[d]
        if c["delay_s"] or c["jitter_s"]:
            u = np.array([hash_uniform(np.uint64(faults["seed"]), np.uint64(2 * i + j)) for i in range(n)])
            extra += c["delay_s"] + c["jitter_s"] * u
    return np.round(extra / dt).astype(np.int64)


def active(faults: dict | None) -> bool:
    """Whether a validated faults section injects anything."""
    if not faults:
        return False
    for d in DIRECTIONS:
        c = faults[d]
        if any(c[k] for k in ("drop_rate", "duplicate_rate", "reorder_rate", "corrupt_rate", "delay_s", "jitter_s")):
            return True
        if c["silence"]["at_s"] is not None and c["silence"]["for_s"] > 0:
            return True
    b = faults["babble"]
    return b["rate_hz"] > 0 and b["for_s"] > 0


EVENTS_KEPT = 10_000


class FaultBus(can.BusABC):
    """Any python-can bus (`bus`: its can.Bus arguments) with the faults of a validated or raw
    `faults` section (hil.config.FAULTS). on_fault: optional callback(event dict) per fault."""

    def __init__(self, channel=None, *, bus: dict, faults: dict | None = None, seed: int | None = None,
                 lockstep: bool = False, bitrate: float = 1_000_000, protocol: str = P.DEFAULT_PROTOCOL, **kwargs):
        from hil.config import FAULTS

        self.cfg = FAULTS.check(faults or {}, "faults", "bus config (interface: faults)")
        inner = dict(bus)
        if channel is not None and "channel" not in inner:
            inner["channel"] = channel
        self.inner = open_can(inner)
        self.seed = int(self.cfg["seed"] if seed is None else seed) if (seed is not None or self.cfg["seed"]
                                                                           is not None) else 0
        self.lockstep = lockstep
        self.bitrate = bitrate
        self._commands = P._by_command(protocol)   # link.protocol's DBC names the frames (faults.*.messages)
        self.counts = {d: collections.Counter() for d in DIRECTIONS}
        # the latest faults (a long `hil tune` must not grow without bound); the record keeps
        # every one of them through on_fault, and counts has them all by kind
        self.events: collections.deque[dict] = collections.deque(maxlen=EVENTS_KEPT)
        self.on_fault = None
        self._t0 = time.monotonic()
        self.clock = self._wall_clock
        self.armed = True       # faults apply (a host disarms the layer until its run starts)
        self._streams: dict = {}
        self._held: dict = {}                      # (direction, thread) -> [[frame, frames to wait], ...]
        self._ready: collections.deque = collections.deque()   # received frames to hand out
        self._delayed = {d: [] for d in DIRECTIONS}            # heaps of (due wall time, order, frame)
        self._order = itertools.count()
        self._babble_sent = 0
        self._lock = threading.RLock()
        self._only = {d: self._filter(self.cfg[d]["messages"]) for d in DIRECTIONS}
        super().__init__(channel=channel, **kwargs)
        self.channel_info = f"faults over {getattr(self.inner, 'channel_info', inner.get('interface'))}"

    # ---------------------------------------------------------------- time
    def _wall_clock(self) -> float:
        return time.monotonic() - self._t0

    def start_clock(self) -> None:
        """The run starts now: faults apply from here on (a host disarms them while it attaches to
        an idle drive on the wall clock), and their times count from here (in real time; in
        lockstep `clock` is the simulated time)."""
        self._t0 = time.monotonic()
        self.armed = True

    def modelled_delay(self, t: float, delay_s: float) -> None:
        """Lockstep: record a delay the drive models on its clock (fault_latency_steps) as a fault."""
        self.counts["host_to_drive"]["delayed"] += 1
        e = {"t": round(t, 9), "direction": "host_to_drive", "kind": "delayed", "id": None, "data": "",
             "delay_s": round(delay_s, 9), "modelled": True}
        self.events.append(e)
        if self.on_fault is not None:
            self.on_fault(e)

    # ---------------------------------------------------------------- decisions
    @staticmethod
    def _filter(messages) -> tuple[set, set] | None:
        if not messages:
            return None
        names = {m for m in messages if isinstance(m, str)}
        ids = {m for m in messages if isinstance(m, int)}
        return names, ids

    def _layout(self, m: can.Message):
        return self._commands.get((bool(m.is_extended_id), m.arbitration_id & P.CMD_MASK))

    def _applies(self, direction: str, m: can.Message, lay) -> bool:
        f = self._only[direction]
        if f is None:
            return True
        names, ids = f
        base = m.arbitration_id & ~(P.NODE_MASK << P.NODE_SHIFT) if not m.is_extended_id else m.arbitration_id
        return (lay is not None and lay.name in names) or m.arbitration_id in ids or base in ids

    def _exempt(self, direction: str, m: can.Message, lay) -> bool:
        """Frames no fault applies to: the emulation's own lockstep handshake (not bus traffic), in
        lockstep the wall-timed heartbeats that mean nothing in simulated time (the host's, and an
        idle drive's before its run: one sent while the host started the run, read after, was
        once offered in one run of two), and the frames outside `messages`."""
        if not self.armed or (lay is not None and lay.name in ("Lockstep_Sync", "Lockstep_Await")):
            return True
        if self.lockstep and lay is not None:
            if lay.name == "Bench_Host" and len(m.data) and m.data[0] == P.HOST_HEARTBEAT:
                return True
            if lay.name == "Heartbeat" and len(m.data) == lay.length:
                hb = lay.packer.decode(bytes(m.data))
                if hb["Axis_State"] == P.IDLE and not hb["Trajectory_Done_Flag"]:
                    return True
        return not self._applies(direction, m, lay)

    def _stream(self, direction: str, m: can.Message, lay) -> list:
        mux = None
        if lay is not None and lay.packer.mux is not None and len(m.data) == lay.length:
            f = lay.packer.mux
            mux = (int.from_bytes(bytes(m.data), "little") >> f.start) & f.mask
        key = (direction, m.arbitration_id, bool(m.is_extended_id), mux)
        s = self._streams.get(key)
        if s is None:
            s = self._streams[key] = [random.Random(f"{self.seed}:{key}"), 0]   # [generator, burst left]
        return s

    def _event(self, direction: str, kind: str, m: can.Message, **extra) -> None:
        self.counts[direction][kind] += 1
        e = {"t": round(self.clock(), 9), "direction": direction, "kind": kind, "id": m.arbitration_id,
             "data": bytes(m.data).hex(), **extra}
        self.events.append(e)
        if self.on_fault is not None:
            self.on_fault(e)

    @staticmethod
    def _is_cycle_done(m: can.Message, lay) -> bool:
        """A Cycle_Done, or an Answer_FD (a CAN FD link's whole answer, Cycle_Done included)."""
        return lay is not None and ((lay.name == "Bench_Host" and len(m.data) == 8 and m.data[0] == P.HOST_CYCLE_DONE)
                                    or (lay.name == "Answer_FD" and len(m.data) == lay.length))

    def _babble_share(self, now: float) -> float:
        b = self.cfg["babble"]
        if not (b["rate_hz"] > 0 and b["at_s"] <= now < b["at_s"] + b["for_s"]):
            return 0.0
        return b["rate_hz"] * frame_time_s(8, self.bitrate)

    def _fate(self, direction: str, m: can.Message, lay) -> list[tuple[can.Message, float]]:
        """What becomes of frame m (of DBC layout lay): the frames to deliver, each with its delay
        (s); [] when lost."""
        c = self.cfg[direction]
        s = self._stream(direction, m, lay)
        u = [s[0].random() for _ in range(8)]     # a fixed number of draws: settings never reshuffle a stream
        now = self.clock()
        sil = c["silence"]
        lost = None
        if sil["at_s"] is not None and sil["at_s"] <= now < sil["at_s"] + sil["for_s"]:
            lost = "silenced"
        elif s[1] > 0:
            s[1] -= 1
            lost = "dropped"
        elif u[0] < c["drop_rate"]:
            s[1] = c["drop_burst"] - 1
            lost = "dropped"
        elif u[1] < self._starve_share(m, now):
            lost = "starved"
        elif u[2] < c["corrupt_rate"] and c["corrupt_mode"] == "crc":
            lost = "corrupted_crc"
        sync = self.lockstep and direction == "host_to_drive" and self._is_cycle_done(m, lay)
        if lost is not None:
            self._event(direction, lost, m)
            if sync:     # the lockstep drive must not wait for an answer that will never come
                seq = m.data[0] | m.data[1] << 8 if lay.name == "Answer_FD" else m.data[1] | m.data[2] << 8
                node = (m.arbitration_id >> P.NODE_SHIFT) & P.NODE_MASK
                self.counts[direction]["lockstep_syncs"] += 1
                return [(P.Codec(node).encode("Lockstep_Sync", {"X_Sync_Window_Seq": seq}), 0.0)]
            return []
        if sync:
            return [(m, 0.0)]     # the handshake itself is never delayed, reordered or altered
        if u[2] < c["corrupt_rate"] and len(m.data):   # corrupt_mode deliver
            bit = int(u[3] * 8 * len(m.data))
            data = bytearray(m.data)
            data[bit // 8] ^= 1 << (bit % 8)
            self._event(direction, "corrupted_delivered", m, bit=bit)
            m = can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=m.is_extended_id,
                            is_fd=m.is_fd, bitrate_switch=m.bitrate_switch, timestamp=m.timestamp)
        delay = 0.0
        if not self.lockstep and (c["delay_s"] or c["jitter_s"]):
            delay = c["delay_s"] + c["jitter_s"] * u[4]
            self._event(direction, "delayed", m, delay_s=round(delay, 9))
        out = [(m, delay)]
        if u[5] < c["duplicate_rate"]:
            self._event(direction, "duplicated", m)
            out.append((m, delay))
        if u[6] < c["reorder_rate"]:
            self._event(direction, "reordered", m)
            return [("hold", out, c["reorder_window"])]
        return out

    def _starve_share(self, m: can.Message, now: float) -> float:
        share = self._babble_share(now)
        if not share:
            return 0.0
        base = m.arbitration_id >> 18 if m.is_extended_id else m.arbitration_id
        bid = self.cfg["babble"]["id"]
        return min(1.0, share) if (base > bid or (base == bid and m.is_extended_id)) else 0.0

    def _pass(self, direction: str, m: can.Message) -> list[tuple[can.Message, float]]:
        """The frames to deliver now that m passes the layer: m's fate, then the held frames whose
        wait ends with it (a held frame is delivered behind the next reorder_window frames of its
        sender's thread, whatever becomes of those)."""
        lay = self._layout(m)
        if self._exempt(direction, m, lay):
            if not self.armed:
                self.counts[direction]["before_start"] += 1
            elif lay is not None and lay.name.startswith("Lockstep_"):
                self.counts[direction]["handshake"] += 1   # (heartbeats pass uncounted: wall-timed)
            return [(m, 0.0)]
        self.counts[direction]["offered"] += 1
        fate = self._fate(direction, m, lay)
        key = (direction, threading.get_ident())
        held = self._held.get(key, [])
        for h in held:
            h[1] -= 1
        out = [x for x in fate if not isinstance(x[0], str)]
        for h in [h for h in held if h[1] <= 0]:
            out += h[0]
        held = [h for h in held if h[1] > 0] + [[x[1], x[2]] for x in fate if isinstance(x[0], str)]
        self._held[key] = held
        self.counts[direction]["delivered"] += len(out)
        return out

    # ---------------------------------------------------------------- the bus
    def _babble(self) -> None:
        b = self.cfg["babble"]
        if not b["rate_hz"] or not b["for_s"]:
            return
        now = self.clock()
        if now < b["at_s"]:
            return
        due = int((min(now, b["at_s"] + b["for_s"]) - b["at_s"]) * b["rate_hz"] + 1e-9) + 1   # one at at_s
        for _ in range(min(due - self._babble_sent, 200)):
            m = can.Message(arbitration_id=b["id"], data=bytes(8), is_extended_id=False)
            try:
                self.inner.send(m)
            except can.CanError:
                break
            self._babble_sent += 1
            self.counts["host_to_drive"]["babble_frames"] += 1

    def _flush(self) -> None:
        now = time.monotonic()
        heap = self._delayed["host_to_drive"]
        while heap and heap[0][0] <= now:
            self.inner.send(heapq.heappop(heap)[2])
        heap = self._delayed["drive_to_host"]
        while heap and heap[0][0] <= now:
            self._ready.append(heapq.heappop(heap)[2])
        self._babble()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        with self._lock:
            self._flush()
            for m, delay in self._pass("host_to_drive", msg):
                self._send_later(m, delay, timeout)

    def _send_later(self, m: can.Message, delay: float, timeout: float | None = None) -> None:
        if delay > 0:
            heapq.heappush(self._delayed["host_to_drive"], (time.monotonic() + delay, next(self._order), m))
        else:
            self.inner.send(m, timeout)

    def _receive_later(self, m: can.Message, delay: float) -> None:
        if delay > 0:
            heapq.heappush(self._delayed["drive_to_host"], (time.monotonic() + delay, next(self._order), m))
        else:
            self._ready.append(m)

    def _release(self, direction: str, thread: int) -> list[tuple[can.Message, float]]:
        """Every frame held back in a burst that has ended (the sender waits, or nothing more came)."""
        out = [x for h in self._held.pop((direction, thread), []) for x in h[0]]
        self.counts[direction]["delivered"] += len(out)
        return out

    def _recv_internal(self, timeout: float | None):
        t_end = None if timeout is None else time.monotonic() + timeout
        with self._lock:   # this thread's burst of frames has ended: what it held back goes now
            for m, delay in self._release("host_to_drive", threading.get_ident()):
                self._send_later(m, delay)
        while True:
            with self._lock:
                self._flush()
                if self._ready:
                    return self._ready.popleft(), False
                waits = [h[0][0] for h in self._delayed.values() if h]
            now = time.monotonic()
            wait = None if t_end is None else max(0.0, t_end - now)
            if waits:
                wait = max(0.0, min(waits) - now) if wait is None else min(wait, max(0.0, min(waits) - now))
            if self.cfg["babble"]["rate_hz"]:
                wait = 0.001 if wait is None else min(wait, 0.001)
            m = self.inner.recv(wait)
            if m is None:
                with self._lock:   # nothing more came: the drive's burst has ended
                    for held, delay in self._release("drive_to_host", threading.get_ident()):
                        self._receive_later(held, delay)
                    if self._ready:
                        continue
            if m is not None:
                with self._lock:
                    lay = self._layout(m)
                    if lay is not None and lay.sender == "Host":
                        self._ready.append(m)    # our own frame (udp_multicast echoes): not the drive's
                    else:
                        for m2, delay in self._pass("drive_to_host", m):
                            self._receive_later(m2, delay)
                continue
            if t_end is not None and time.monotonic() >= t_end:
                return None, False

    def summary(self) -> dict:
        """Per direction: frames offered to the layer and delivered by it, the faults by kind, and
        `held`, the frames still held back (reordered or delayed) when asked."""
        out = {}
        for d in DIRECTIONS:
            held = len(self._delayed[d]) + sum(len(h[0]) for (dd, _t), hs in self._held.items() if dd == d
                                               for h in hs)
            # (frames that passed before the start are left out: how many there are is wall-timed)
            out[d] = dict(sorted((k, v) for k, v in self.counts[d].items() if k != "before_start"), held=held)
        return out

    def shutdown(self) -> None:
        with self._lock:
            self._flush()
        self.inner.shutdown()
        super().shutdown()
