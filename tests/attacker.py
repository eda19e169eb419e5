"""An attacker on the bench's bus (issue 25's attack tests run it as a process of its own beside a
drive and its host): python-can, the public DBC (loaded with cantools) and, for one attack,
another node's stolen key (AES-CMAC with `cryptography`). None of the bench's code.

    python tests/attacker.py PLAN BUS_JSON OUT_JSON [--capture FILE] [--other-key HEX] [--window N]

PLAN
  lockstep  record the host's first RECORD gains pairs to FILE (can.Logger, candump format), then
            one attack unit right after each capture window's end frame (the host is tuning then:
            its next frames come a tuner cycle later), in order: unauthenticated Set_Vel_Gains
            (alone, and behind a Gains_Seq with a valid CRC), authenticators with random tags,
            pairs MACed with another node's key, every bit of the latest sniffed pair flipped,
            the recorded log replayed (as recorded, then backwards), splices of one recorded
            cycle's authenticator with another's gains and of the latest authenticator with a
            recorded gains frame.
  replay    the recorded log of an earlier run, pair by pair (can.LogReader, as can.player reads
            it), then backwards: old frames at a drive that has restarted since.
  flood     10,000 random forgeries, paced at RATE frames/s: each a frame of its own that pairs
            with nothing the attacker sends (lone gains, syncs, CAN FD answers, random bytes).

Writes OUT_JSON: the units sent, every frame sent (in order) and every gains value the attacker
chose. What the drive must count is worked out by `Model` (the protocol's rules, docs/protocol.md)
over the frames as the drive received them, its own record's: tests/test_security_attacks.py.
"""

from __future__ import annotations

import argparse
import binascii
import json
import random
import socket
import struct
import sys
import time
from collections import Counter
from pathlib import Path

import can
import cantools
from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

DBC = Path(__file__).resolve().parents[1] / "hil" / "protocol" / "drive.dbc"
NODE = 0
RECORD = 30
MASK = (1 << 24) - 1
HANG_S = 300.0
FLOOD = 10_000
RATE = 2000.0

db = cantools.database.load_file(str(DBC))
MSG = {m.name: m for m in db.messages}


def ident(name: str) -> int:
    return MSG[name].frame_id | NODE << 5


def frame(name: str, signals: dict) -> can.Message:
    m = MSG[name]
    return can.Message(arbitration_id=ident(name), data=m.encode(signals), is_extended_id=m.is_extended_frame,
                       is_fd=m.is_fd)


class Model:
    """The drive's rules for authenticated frames (docs/protocol.md), applied to frames in the
    order the drive received them: what each frame it refuses must count, by reason. Whether a
    fresh pair's tag is right is `verify(message, payload, value, tag)`'s to say (the test's, with
    the drive's key); without it (the attacker's live model, on what it sees of the bus, for the
    freshness values its units aim at) the host's frames verify with their own authenticator and
    no other frame does. Starts at the host's first sync."""

    MAX_ARMED = 4

    def __init__(self, window: int, verify=None):
        self.window = window
        self.verify = verify
        self.last: int | None = None        # the drive's last accepted value
        self.armed: list[dict] = []         # {bits, ours, key, reason}
        self.counts: Counter = Counter()    # every frame refused, host's or ours, by reason
        self.ours = 0                       # our frames among them
        self.log: list[tuple] = []          # (id, data hex, reason, ours) of each, in order
        self.verified = 0
        self.ours_verified = 0              # our copies of the host's frames that verified in its place
        self._host_auth = 0                 # key of the host's last authenticator
        self._start: int | None = None

    def _rebuild(self, bits: int) -> tuple[int, bool]:
        d = (bits - self.last) & MASK or 1 << 24
        return self.last + d, d <= self.window

    def _count(self, reason: str, ours: bool, key: tuple) -> None:
        self.counts[reason] += 1
        self.ours += ours
        self.log.append((*key, reason, ours))

    def run(self, trace: list) -> Model:
        """A whole trace [(id, extended, data hex, ours)]."""
        for aid, ext, hexdata, ours in trace:
            self.see(can.Message(arbitration_id=aid, is_extended_id=ext, data=bytes.fromhex(hexdata),
                                 is_fd=len(hexdata) > 16), ours)
        return self

    def see(self, m: can.Message, ours: bool) -> None:
        """One frame (ours: the attacker's)."""
        aid, ext, data = m.arbitration_id, m.is_extended_id, bytes(m.data)
        key = (aid, data.hex())
        auth = ext and aid == ident("Gains_Auth")
        sync = ext and aid == ident("Freshness_Sync")
        if self.last is None:      # the host's start: its first sync pair
            if not ours and auth:
                self._start = int.from_bytes(data[:3], "little")
            elif not ours and sync and self._start is not None:
                self.last = int.from_bytes(data, "little")
                self._host_auth += 1
            return
        if auth:
            if not ours:
                self._host_auth += 1
            self.armed.append({"bits": int.from_bytes(data[:3], "little"), "tag": data[3:8], "ours": ours,
                               "key": None if ours else self._host_auth, "reason": None, "frame": key})
            if len(self.armed) > self.MAX_ARMED:
                e = self.armed.pop(0)
                self._count(e["reason"] or "unpaired", e["ours"], e["frame"])
        elif sync or (not ext and aid == ident("Set_Vel_Gains")):
            full = int.from_bytes(data, "little") if sync else None
            first = None
            for i in range(len(self.armed) - 1, -1, -1):
                e = self.armed[i]
                value, fresh = (full, full > self.last) if sync else self._rebuild(e["bits"])
                if self.verify is not None:
                    mine = fresh and (not sync or value & MASK == e["bits"]) and \
                        self.verify(0x108 if sync else 0x01B, data, value, e["tag"])
                else:
                    mine = not ours and not e["ours"] and e["key"] == self._host_auth
                if mine and fresh:
                    self.last = value
                    self.verified += 1
                    self.ours_verified += ours
                    for old in self.armed[:i]:
                        self._count(old["reason"] or "unpaired", old["ours"], old["frame"])
                    del self.armed[:i + 1]
                    return
                reason = "mac_fail" if fresh else "freshness_fail"
                if first is None and e["reason"] is None:
                    first = reason
                e["reason"] = e["reason"] or reason
            self._count(first or "unpaired", ours, key)
        elif ext and aid == ident("Answer_FD_Auth"):
            value = int.from_bytes(data[24:32], "little")
            self._count("mac_fail" if value > self.last else "freshness_fail", ours, key)
        elif not ext and aid == ident("Bench_Host") and data[0] == 1:    # a Gains_Seq
            self._count("unpaired", ours, key)

    def totals(self) -> tuple[dict, int]:
        """(counts by reason, ours among them), the authenticators still armed counted as the drive
        counts them in its summary."""
        counts, ours = Counter(self.counts), self.ours
        for e in self.armed:
            counts[e["reason"] or "unpaired"] += 1
            ours += e["ours"]
        return dict(counts), ours


class Attacker:
    def __init__(self, bus: can.BusABC, window: int):
        self.bus = bus
        self.own: Counter = Counter()         # (id, data) of frames we sent: their echo is ours
        self.model = Model(window)
        self.last_pair: list[can.Message] | None = None
        self._auth: can.Message | None = None
        self.units: Counter = Counter()
        self.gains: list[tuple[float, float]] = []
        self.host_gains: set[bytes] = set()
        self.frames = 0
        self.done = False
        self.sent: list[tuple] = []         # (id, extended, data hex) of every frame we sent, in order

    @property
    def last_bits(self) -> int:
        return self.model.last & MASK

    # ------------------------------------------------------------------ the bus
    def send(self, *frames: can.Message) -> None:
        for m in frames:
            self.own[(m.arbitration_id, bytes(m.data))] += 1
            self.sent.append((m.arbitration_id, bool(m.is_extended_id), bytes(m.data).hex()))
            self.bus.send(m)

    def _see(self, m: can.Message) -> bool:
        """Feed a received frame to the model; True when it is someone else's."""
        key = (m.arbitration_id, bytes(m.data))
        ours = self.own[key] > 0
        if ours:
            self.own[key] -= 1
        self.model.see(m, ours)
        if not ours:
            self._track(m)
        return not ours

    def next_host_frame(self, timeout: float) -> can.Message | None:
        """The next frame from anyone but us (every frame, ours too, goes through the model)."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            m = self.bus.recv(0.05)
            if m is not None and self._see(m):
                return m
        return None

    def drain(self) -> None:
        while (m := self.bus.recv(0.0)) is not None:
            self._see(m)

    def _track(self, m: can.Message) -> None:
        if m.arbitration_id == ident("Gains_Auth") and m.is_extended_id:
            self._auth = m
        elif m.arbitration_id == ident("Set_Vel_Gains") and not m.is_extended_id and self._auth is not None:
            self.last_pair = [self._auth, m]
            self.host_gains.add(bytes(m.data))
            self._auth = None
        elif m.arbitration_id == ident("Heartbeat") and not m.is_extended_id:
            s = MSG["Heartbeat"].decode(bytes(m.data), decode_choices=False)
            if s["Trajectory_Done_Flag"] and s["Axis_State"] == 1:
                self.done = True

    def wait_start(self) -> None:
        """Until the host's first authenticated pair (its start sync) and its first gains pair."""
        t_end = time.monotonic() + HANG_S
        while self.model.last is None or self.last_pair is None:
            if time.monotonic() > t_end:
                sys.exit("no host on the bus")
            self.next_host_frame(1.0)

    def wait_window_end(self) -> bool:
        """Until a capture window's end frame from the drive (the host is busy with it) with
        none of the host's answer behind it in our queue: a backlog's end frames are old news (the
        host is answering them already), so a unit does not go out in the middle of the host's."""
        answer = {(False, ident("Set_Vel_Gains")), (True, ident("Gains_Auth")), (False, ident("Bench_Host"))}
        t_end = time.monotonic() + HANG_S
        while not self.done and time.monotonic() < t_end:
            m = self.next_host_frame(1.0)
            if m is None or m.arbitration_id != ident("Bench_Drive") or m.is_extended_id or m.data[0] & 0x0F != 12:
                continue
            late = False
            while (later := self.bus.recv(0.0)) is not None:   # the backlog behind it: the host answering?
                late |= self._see(later) and (bool(later.is_extended_id), later.arbitration_id) in answer
            if not late:
                return True
        return False

    def unit(self, kind: str, frames: list[can.Message]) -> None:
        """Send one unit, noting the gains it carries that the attacker chose (not the host's)."""
        self.send(*frames)
        self.units[kind] += 1
        self.frames += len(frames)
        for m in frames:
            if m.arbitration_id == ident("Set_Vel_Gains") and not m.is_extended_id and len(m.data) == 8 \
                    and bytes(m.data) not in self.host_gains:
                self.gains.append(struct.unpack("<ff", bytes(m.data)))

    def report(self, path: str, **extra) -> None:
        Path(path).write_text(json.dumps({"units": dict(self.units), "sent": sum(self.units.values()),
                                          "frames": self.frames, "sent_frames": self.sent, "gains": self.gains,
                                          **extra}))


def attacker_gains(i: int) -> dict:
    return {"Vel_Gain": 199.0 + (i % 100) / 128, "Vel_Integrator_Gain": 0.25 + (i % 7) / 64}


def cmac_tag(key: bytes, message: int, node: int, payload: bytes, value: int, n: int = 5) -> bytes:
    c = cmac.CMAC(algorithms.AES(key))
    c.update(struct.pack(">HB", message, node) + payload + struct.pack(">Q", value))
    return c.finalize()[:n]


def flipped(m: can.Message, bit: int) -> can.Message:
    data = bytearray(m.data)
    data[bit // 8] ^= 1 << (bit % 8)
    return can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=m.is_extended_id,
                       is_fd=m.is_fd)


def recorded_units(path: str) -> list[list[can.Message]]:
    """The pairs of a recorded log (an authenticator and the data frame after it), as can.player reads it."""
    pairs, auth = [], None
    for m in can.LogReader(path):
        if m.is_extended_id and m.arbitration_id == ident("Gains_Auth"):
            auth = m
        elif auth is not None:
            pairs.append([auth, can.Message(arbitration_id=m.arbitration_id, data=bytes(m.data),
                                            is_extended_id=m.is_extended_id, is_fd=m.is_fd)])
            auth = None
    return [[can.Message(arbitration_id=a.arbitration_id, data=bytes(a.data), is_extended_id=True), d]
            for a, d in pairs]


def plan_lockstep(att: Attacker, args) -> None:
    att.wait_start()
    logger = can.Logger(args.capture)
    pairs = 0
    while pairs < RECORD:              # the host's first pairs (and syncs), recorded as they go by
        m = att.next_host_frame(HANG_S)
        if m is None:
            sys.exit("the host went silent while recording")
        if (m.is_extended_id and m.arbitration_id in (ident("Gains_Auth"), ident("Freshness_Sync"))) or \
                (not m.is_extended_id and m.arbitration_id == ident("Set_Vel_Gains")):
            logger(m)
            pairs += m.arbitration_id == ident("Set_Vel_Gains")
    logger.stop()
    other = bytes.fromhex(args.other_key)
    recorded = recorded_units(args.capture)
    rng = random.Random(25)

    def units():
        for i in range(20):                                            # 1. unauthenticated gains
            yield "unauthenticated", lambda i=i: [frame("Set_Vel_Gains", attacker_gains(i))]
        for i in range(10):                                            # ... behind a Gains_Seq with its CRC
            def with_crc(i=i):
                g = frame("Set_Vel_Gains", attacker_gains(i))
                crc = binascii.crc_hqx((60000 + i).to_bytes(2, "little") + bytes(g.data), 0xFFFF)
                seq = frame("Bench_Host", {"Host_Mux": 1, "Gains_Seq": 60000 + i, "Gains_Crc": crc,
                                           "Gains_Crc_Mode": 3})
                return [seq, g]
            yield "unauthenticated_crc", with_crc
        for i in range(20):                                            # 2. random tags, plausible freshness
            def random_tag(i=i):
                bits = (att.last_bits + 2) & MASK
                a = frame("Gains_Auth", {"Auth_Freshness": bits, "Auth_Mac": rng.getrandbits(40)})
                return [a, frame("Set_Vel_Gains", attacker_gains(i))]
            yield "random_tag", random_tag
        for i in range(20):                                            # 3. another node's key
            def other_key(i=i):
                g = frame("Set_Vel_Gains", attacker_gains(i))
                bits = (att.last_bits + 2) & MASK
                value = att.model.last + 2            # (the value the host will send next)
                tag = cmac_tag(other, 0x01B, NODE if i % 2 else 1, bytes(g.data), value)
                a = frame("Gains_Auth", {"Auth_Freshness": bits, "Auth_Mac": int.from_bytes(tag, "little")})
                return [a, g]
            yield "other_key", other_key
        for bit in range(128):                                         # 4. every bit of the last pair flipped
            def flip(bit=bit):
                a, g = att.last_pair
                return [flipped(a, bit), g] if bit < 64 else [a, flipped(g, bit - 64)]
            yield "bit_flip", flip
        for order, kind in ((recorded, "replay"), (recorded[::-1], "replay_reversed")):   # 5. replays
            for pair in order:
                yield kind, lambda pair=pair: pair
        gains_only = [p for p in recorded if p[1].arbitration_id == ident("Set_Vel_Gains")]
        for i in range(20):                                            # 6. splices
            a, g = gains_only[i % len(gains_only)][0], gains_only[(i + 7) % len(gains_only)][1]
            yield "splice", lambda a=a, g=g: [a, g]
        for i in range(10):                                            # ... the latest authenticator, old gains
            def splice_latest(i=i):
                return [att.last_pair[0], gains_only[i][1]]
            yield "splice_latest", splice_latest

    for kind, make in units():
        if not att.wait_window_end():
            sys.exit(f"the run ended before the attack was through ({sum(att.units.values())} units sent)")
        att.unit(kind, make())
    att.report(args.out, recorded=len(recorded))


def plan_replay(att: Attacker, args) -> None:
    att.wait_start()
    recorded = recorded_units(args.capture)
    for kind, order in (("replay_after_restart", recorded), ("replay_after_restart_reversed", recorded[::-1])):
        for pair in order:
            if not att.wait_window_end():
                sys.exit("the run ended before the replay was through")
            att.unit(kind, pair)
    att.report(args.out, recorded=len(recorded))


def plan_flood(att: Attacker, args) -> None:
    att.wait_start()
    rng = random.Random(7)
    t0 = time.monotonic()
    for i in range(FLOOD):
        kind = i % 4
        if kind == 0:      # plausible gains, alone
            m = frame("Set_Vel_Gains", {"Vel_Gain": rng.uniform(0, 200), "Vel_Integrator_Gain": rng.uniform(0, 200)})
        elif kind == 1:    # random bytes as gains
            m = can.Message(arbitration_id=ident("Set_Vel_Gains"), data=rng.randbytes(8), is_extended_id=False)
        elif kind == 2:    # a random sync, alone
            m = can.Message(arbitration_id=ident("Freshness_Sync"), data=rng.randbytes(8), is_extended_id=True)
        else:              # a random CAN FD answer
            m = can.Message(arbitration_id=ident("Answer_FD_Auth"), data=rng.randbytes(48), is_extended_id=True,
                            is_fd=True)
        att.unit("flood", [m])
        delay = t0 + (i + 1) / RATE - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        att.drain()
    att.report(args.out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("plan", choices=["lockstep", "replay", "flood"])
    ap.add_argument("bus")
    ap.add_argument("out")
    ap.add_argument("--capture")
    ap.add_argument("--other-key")
    ap.add_argument("--window", type=int, default=1 << 16)
    args = ap.parse_args()
    bus = can.Bus(**json.loads(args.bus))
    try:
        try:   # a deep receive queue: a pause of ours must not lose the bus's order (the model needs it)
            bus._multicast._socket.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        except (AttributeError, OSError):
            pass
        att = Attacker(bus, args.window)
        {"lockstep": plan_lockstep, "replay": plan_replay, "flood": plan_flood}[args.plan](att, args)
    finally:
        bus.shutdown()


if __name__ == "__main__":
    main()
