"""Authenticated gains on the wire (security.mode cmac), in one process: the host's signer
(hil.host.secure.GainsSigner) tags, a real firmware_sim.drive.Drive verifies, and every attack of
issue 25 is played at it frame by frame, with the counts it must produce worked out here from the
protocol's rules (docs/protocol.md), not read from the drive:

- each frame refused counts once (a forged pair: twice), whatever came between its two halves;
- a lone Set_Vel_Gains (a stock client, a host without the key) is unpaired;
- a pair whose tag is wrong (random, another node's key, a bit flipped, one cycle's authenticator
  with another's gains) fails the MAC, or the freshness check first when its 24 bits rebuild to a
  jump beyond the window;
- a replayed pair rebuilds 2^24 ahead (a jump), a replayed sync or CAN FD answer is at or below
  the last accepted value (a replay): freshness failures, after a drive restart too;
- wrong lengths, remote frames, FD flags and 29-bit ids where the DBC has none are malformed;
- no refused frame ever changes the gains, more than security.alarm_per_s refusals in a second of
  the drive's clock latch the alarm, which holds the gains and survives Clear_Errors.

The drive runs in real-time mode and is not stepped: verified gains apply on arrival, so any slip
would show in its gains at once.
"""

from __future__ import annotations

import logging
import struct
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.drive import Drive
from hil.config import load_bench
from hil.host.secure import GainsSigner
from hil.protocol import codec as P
from hil.protocol import secure as S
from hil.security.freshness import CounterExhausted, EpochExhausted
from hil.security.keys import load_key_file, new_ring, write_key_file
from hil.security.mac import Authenticator, mac_input

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/bench/lockstep-virtual.yaml"
WINDOW = 1 << 16
MASK = (1 << 24) - 1


@pytest.fixture(autouse=True)
def _quiet():
    log = logging.getLogger("firmware_sim")
    level = log.level
    log.setLevel(logging.ERROR)     # refusals are logged by design: noise here
    yield
    log.setLevel(level)


@pytest.fixture
def keys(tmp_path) -> Path:
    path = tmp_path / "keys.json"
    write_key_file(path, new_ring([0, 1]))
    return path


class Wire:
    """What a DriveLink offers the signer (send by name), keeping the frames to hand over."""

    def __init__(self, node: int = 0):
        self.codec = P.Codec(node)
        self.frames: list[can.Message] = []

    def send(self, name: str, signals: dict | None = None) -> can.Message:
        m = self.codec.encode(name, signals)
        self.frames.append(m)
        return m

    def take(self) -> list[can.Message]:
        out, self.frames = self.frames, []
        return out


class Rig:
    """A real Drive (security.mode cmac) and a host's signer with the same key file."""

    def __init__(self, keys: Path, *sets: str, fd: bool = False, time_mode: str = "realtime"):
        self.keys = keys
        self.sets = [f"bus.channel=sec-{uuid.uuid4().hex[:8]}", f"time_mode={time_mode}", "security.mode=cmac",
                     f"security.key_file={keys}", *(["link.frames=fd", "link.data_bitrate=5000000"] if fd else []),
                     *sets]
        self.bench = load_bench(CONFIG, self.sets)
        self.bus = can.Bus(**self.bench["bus"])
        self.obs = can.Bus(**self.bench["bus"])
        self.wire = Wire()
        self.signer = GainsSigner(self.bench)
        self.signer.start()
        self.seq = 0
        self.drive = self.new_drive()

    def new_drive(self) -> Drive:
        d = Drive(self.bench, self.bus)
        d.handle(P.Codec(0).encode("Bench_Host", {"Host_Mux": P.HOST_HEARTBEAT, "Host_Counter": 0, "Host_State": 1}))
        return d

    def restart_drive(self) -> None:
        self.drive.security.close()
        self.drive = self.new_drive()

    def pair(self, kp: float = 10.0, ki: float = 100.0) -> list[can.Message]:
        """The host's next gains pair [Gains_Auth, Set_Vel_Gains], not yet sent."""
        self.signer.send_pair(self.wire, self.seq, "Set_Vel_Gains", {"Vel_Gain": kp, "Vel_Integrator_Gain": ki})
        self.seq = (self.seq + 1) & 0xFFFF
        return self.wire.take()

    def answer(self, kp: float = 10.0, ki: float = 100.0, window: int = 0) -> can.Message:
        self.signer.send_fd_answer(self.wire, window, self.seq, kp, ki)
        self.seq = (self.seq + 1) & 0xFFFF
        (m,) = self.wire.take()
        return m

    def sync(self) -> list[can.Message]:
        assert self.signer.sync(self.wire)
        return self.wire.take()

    def send(self, *frames: can.Message) -> None:
        for m in frames:
            self.drive.handle(m)

    @property
    def counts(self) -> dict:
        return self.drive.security.summary()

    def failures(self) -> int:
        return sum(self.counts[r] for r in S.REASONS)

    def applied(self) -> list[tuple[int, float, float]]:
        return [(seq, kp, ki) for seq, _k, kp, ki in self.drive.applied]

    def replies(self) -> list[P.Frame]:
        out = []
        while (m := self.obs.recv(0.0)) is not None:
            f = P.Codec(0).decode(m, sender="Drive")
            if f is not None:
                out.append(f)
        return out

    def close(self) -> None:
        self.drive.security.close()
        self.bus.shutdown()
        self.obs.shutdown()


@pytest.fixture
def rig(keys):
    r = Rig(keys, "security.alarm_per_s=1e9")
    r.send(*r.sync())                  # the host's start
    yield r
    r.close()


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _expected_check(last: int, bits: int) -> str | None:
    """Hand-written rebuild: 'jump' when the 24 bits rebuild to a value beyond the window."""
    d = (bits - last) & MASK or 1 << 24
    return "jump" if d > WINDOW else None


# ------------------------------------------------------------------------------------------ the good path

def test_verified_pairs_apply_in_order_numbered_by_their_value(rig):
    for i in range(5):
        rig.send(*rig.pair(kp=10.0 + i, ki=100.0 + i))
    assert rig.applied() == [(i, 10.0 + i, 100.0 + i) for i in range(5)]
    c = rig.counts
    assert c["verified"] == 5 and c["syncs"] == 1 and rig.failures() == 0 and not c["alarm"]
    acks = [(f.signals["Ack_Seq"], f.signals["Ack_Result"]) for f in rig.replies()
            if f.name == "Bench_Drive" and f.signals["Drive_Mux"] == P.MUX_ACK]
    assert acks == [(i, P.ACK_APPLIED) for i in range(5)]
    # gains g take counter 2 g + 1 (the sync before them 2 g): the drive keeps the last one
    assert c["last_accepted"] == {"epoch": rig.signer.sender.epoch, "counter": 9}


def test_the_gains_number_survives_syncs_and_16_bit_wraps(rig):
    rig.signer.g = rig.seq = 0xFFFE
    out = []
    for _ in range(4):
        rig.send(*rig.sync())
        rig.send(*rig.pair())
        out.append(rig.applied()[-1][0])
    assert out == [0xFFFE, 0xFFFF, 0, 1]
    assert rig.failures() == 0


def test_a_pair_survives_frames_slipped_between_its_two_halves(rig):
    a, g = rig.pair(kp=1.0, ki=2.0)
    forged = P.Codec(0).encode("Set_Vel_Gains", {"Vel_Gain": 150.0, "Vel_Integrator_Gain": 1.0})
    rig.send(a, forged, g)                        # an attacker's gains between the host's two frames
    assert rig.applied() == [(0, 1.0, 2.0)]
    assert rig.counts["mac_fail"] == 1 and rig.counts["verified"] == 1
    a2, g2 = rig.pair(kp=3.0, ki=4.0)
    lone = P.Codec(0).encode("Gains_Auth", {"Auth_Freshness": 123, "Auth_Mac": 456})
    last = rig.drive.security.receiver.last
    rig.send(a2, lone, g2)                        # an attacker's authenticator between them
    assert rig.applied()[-1] == (1, 3.0, 4.0)
    # (the host's gains tried it first and it failed: it counts by what it failed, still armed)
    assert rig.counts["freshness_fail" if _expected_check(last, 123) else "mac_fail"] >= 1
    assert rig.failures() == 2


# ------------------------------------------------------------------------------------------ attacks 1-3

def test_unauthenticated_gains_are_unpaired_and_never_applied(rig):
    c = P.Codec(0)
    stock = [c.encode("Set_Vel_Gains", {"Vel_Gain": 150.0 + i, "Vel_Integrator_Gain": 1.0}) for i in range(20)]
    data = c.encode("Set_Vel_Gains", {"Vel_Gain": 190.0, "Vel_Integrator_Gain": 190.0})
    with_crc = [c.encode("Bench_Host", {"Host_Mux": P.HOST_GAINS_SEQ, "Gains_Seq": 5,
                                        "Gains_Crc": P.gains_crc(5, bytes(data.data)), "Gains_Crc_Mode": 3}), data]
    rig.send(*stock, *with_crc)
    # (the Gains_Seq too: under authentication it pairs with nothing)
    assert rig.applied() == [] and rig.counts["unpaired"] == 22 and rig.failures() == 22
    rig.send(*rig.pair())
    assert rig.applied() == [(0, 10.0, 100.0)]


def test_random_tags_fail_the_mac_or_the_freshness_window(rig):
    rng = np.random.default_rng(3)
    c = P.Codec(0)
    want = {"mac_fail": 0, "freshness_fail": 0}
    for i in range(200):
        last = rig.drive.security.receiver.last
        # half with the freshness bits the host would use next (the MAC alone decides), half at random
        bits = (last + 2) & MASK if i % 2 else int(rng.integers(0, 1 << 24))
        tag = int(rng.integers(0, 1 << 40))
        rig.send(c.encode("Gains_Auth", {"Auth_Freshness": bits, "Auth_Mac": tag}),
                 c.encode("Set_Vel_Gains", {"Vel_Gain": 100.0, "Vel_Integrator_Gain": 100.0}))
        want["freshness_fail" if _expected_check(last, bits) else "mac_fail"] += 2    # both frames
    assert rig.applied() == []
    assert {k: rig.counts[k] for k in want} == want and rig.failures() == 400
    assert want["mac_fail"] >= 200
    rig.send(*rig.pair())                          # and the host's next pair still goes through
    assert rig.applied() == [(0, 10.0, 100.0)]


def test_another_nodes_key_fails_the_mac(rig, keys):
    other = Authenticator(load_key_file(keys).get(1, "host_to_drive"), 40)
    c = P.Codec(0)
    for i in range(50):
        value = rig.drive.security.receiver.last + 2         # the value the drive would take next
        data = c.encode("Set_Vel_Gains", {"Vel_Gain": 150.0, "Vel_Integrator_Gain": float(i)})
        for node in (0, 1):       # node 1's key, with node 0's data id or its own
            t = other.cmac(mac_input(0x01B, node, bytes(data.data), value))[:5]
            rig.send(c.encode("Gains_Auth", S.auth_signals(value, t)), data)
    assert rig.applied() == [] and rig.counts["mac_fail"] == 200 and rig.failures() == 200


# ------------------------------------------------------------------------------------------ attack 4

def test_every_bit_of_a_valid_pair_flipped_is_refused(rig):
    flipped = 0
    want = {"mac_fail": 0, "freshness_fail": 0}
    for frame in (0, 1):
        for bit in range(64):
            a, g = rig.pair(kp=20.0, ki=30.0)
            last = rig.drive.security.receiver.last
            m = (a, g)[frame]
            data = bytearray(m.data)
            data[bit // 8] ^= 1 << (bit % 8)
            bad = can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=m.is_extended_id,
                              is_fd=m.is_fd)
            rig.send(*((bad, g) if frame == 0 else (a, bad)))
            flipped += 1
            bits = int.from_bytes(bytes(data[:3]), "little") if frame == 0 else S.auth_of(
                P.Codec(0).decode(a).signals)[0]
            want["freshness_fail" if _expected_check(last, bits) else "mac_fail"] += 2   # both frames
            assert rig.applied() == [] or rig.applied()[-1][1:] == (20.0, 30.0)   # never the flipped gains
            rig.send(a, g)     # the genuine pair, after its flipped twin: still verifies
    assert flipped == 128
    assert {k: rig.counts[k] for k in want} == want and rig.failures() == 256
    assert rig.counts["verified"] == 128 and len(rig.applied()) == 128


def test_every_bit_of_a_valid_fd_answer_flipped_is_refused(keys):
    r = Rig(keys, "security.alarm_per_s=1e9", fd=True)
    try:
        for bit in range(48 * 8):
            m = r.answer(kp=20.0, ki=30.0)
            data = bytearray(m.data)
            data[bit // 8] ^= 1 << (bit % 8)
            r.send(can.Message(arbitration_id=m.arbitration_id, data=bytes(data), is_extended_id=True, is_fd=True))
            r.send(m)
        c = r.counts
        # the flips of the value's high bits land at or below the last accepted: replays; the rest fail the MAC
        assert c["mac_fail"] + c["freshness_fail"] == 48 * 8 and c["verified"] == 48 * 8
        assert r.applied() == [(seq, 20.0, 30.0) for seq in range(48 * 8)]
        assert c["freshness_fail"] > 0 and c["mac_fail"] > 300
    finally:
        r.close()


# ------------------------------------------------------------------------------------------ attacks 5-6

def test_replays_and_reordering_fail_the_freshness_check(rig):
    recorded = []
    for i in range(10):
        p = rig.pair(kp=float(i), ki=float(i))
        rig.send(*p)
        recorded.append(p)
    s = rig.sync()
    rig.send(*s)
    before = rig.applied()
    for p in recorded:                 # the same frames later
        rig.send(*p)
    for p in reversed(recorded):       # out of order
        rig.send(*p)
    rig.send(*s)                       # a replayed sync: its full value is not above the last
    assert rig.applied() == before
    assert rig.counts["freshness_fail"] == 42 and rig.failures() == 42     # 21 pairs
    g, a = recorded[0][1], recorded[0][0]
    rig.send(g, a)                     # a pair's frames swapped: the gains lone, the authenticator left unused
    assert rig.counts["unpaired"] == 2 and rig.failures() == 44


def test_replays_after_a_drive_restart_are_still_refused(rig):
    recorded = [rig.pair(kp=float(i), ki=1.0) for i in range(5)]
    for p in recorded:
        rig.send(*p)
    last = rig.drive.security.receiver.last
    rig.restart_drive()                                   # its last accepted value back from the slot file
    assert rig.drive.security.receiver.last == last and rig.applied() == []
    for p in recorded:
        rig.send(*p)
    assert rig.applied() == [] and rig.counts["freshness_fail"] == 10
    rig.send(*rig.pair(kp=7.0, ki=8.0))                 # the host goes on: its next value is above
    assert rig.applied() == [(5, 7.0, 8.0)]


def test_splicing_one_cycles_authenticator_with_anothers_gains(rig):
    for i in range(20):
        a1, g1 = rig.pair(kp=11.0, ki=12.0)
        a2, g2 = rig.pair(kp=150.0, ki=150.0)
        rig.send(a1, g2)              # a fresh authenticator, the other cycle's gains: refused
        assert rig.counts["mac_fail"] == 2 * i + 2      # (a1 counts too: still armed, by what it failed)
        rig.send(a2, g2)              # the host's own pair of the second cycle
        rig.send(g1)                  # the first cycle's gains, their authenticator spent on the splice
    assert rig.counts["mac_fail"] == 40 and rig.counts["unpaired"] == 20 and rig.failures() == 60
    assert rig.applied() == [(2 * i + 1, 150.0, 150.0) for i in range(20)]
    # (a spliced pair never verifies; what it spends is only an authenticator, whose own frame
    # still pairs with it while it is armed: that is the host's pair, not the splice)
    a1, g1 = rig.pair(kp=11.0, ki=12.0)
    a2, g2 = rig.pair(kp=150.0, ki=150.0)
    rig.send(a1, g2, a2, g1)
    assert rig.applied()[-1] == (40, 11.0, 12.0) and rig.counts["mac_fail"] == 42   # g2, and a2 (g1 tried it)


# ------------------------------------------------------------------------------------------ attack 7

def test_ten_thousand_random_forgeries_never_change_the_gains(rig):
    rng = np.random.default_rng(7)
    c = P.Codec(0)
    rig.send(*rig.pair(kp=42.0, ki=43.0))
    gains = rig.drive.runner.gains.copy()
    sent = 0
    for i in range(10_000):
        kind = i % 4
        if kind == 0:        # a pair of random bytes
            frames = [can.Message(arbitration_id=0x1FA00007, data=rng.bytes(8), is_extended_id=True),
                      can.Message(arbitration_id=0x01B, data=rng.bytes(8), is_extended_id=False)]
        elif kind == 1:      # plausible gains, random tag, the next freshness bits
            last = rig.drive.security.receiver.last
            frames = [c.encode("Gains_Auth", {"Auth_Freshness": (last + 2) & MASK,
                                              "Auth_Mac": int(rng.integers(0, 1 << 40))}),
                      c.encode("Set_Vel_Gains", {"Vel_Gain": float(rng.uniform(0, 200)),
                                                 "Vel_Integrator_Gain": float(rng.uniform(0, 200))})]
        elif kind == 2:      # a random sync pair
            frames = [can.Message(arbitration_id=0x1FA00007, data=rng.bytes(8), is_extended_id=True),
                      can.Message(arbitration_id=0x1FA00008, data=rng.bytes(8), is_extended_id=True)]
        else:                # a random CAN FD answer
            frames = [can.Message(arbitration_id=0x1FA0000A, data=rng.bytes(48), is_extended_id=True, is_fd=True)]
        rig.send(*frames)
        sent += len(frames)
    assert np.array_equal(rig.drive.runner.gains, gains) and rig.applied() == [(0, 42.0, 43.0)]
    assert sent == 17_500 and rig.failures() == sent          # one count per frame
    assert rig.counts["verified"] == 1


def test_malformed_frames_are_counted_not_reported(rig):
    c = P.Codec(0)
    good = c.encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0})
    frames = [
        can.Message(arbitration_id=0x01B, data=b"\1\2\3", is_extended_id=False),                     # short
        can.Message(arbitration_id=0x01B, data=bytes(good.data), is_extended_id=False, is_fd=True),  # FD flag
        can.Message(arbitration_id=0x01B, is_remote_frame=True, dlc=8, is_extended_id=False),        # remote
        can.Message(arbitration_id=0x1FA0001B, data=bytes(good.data), is_extended_id=True),  # 29-bit id
        can.Message(arbitration_id=0x1FA00007, data=b"\0" * 7, is_extended_id=True),        # a short authenticator
        can.Message(arbitration_id=0x1FA00007, data=b"\0" * 8, is_extended_id=True, is_fd=True),
        can.Message(arbitration_id=0x1FA00008, data=b"\0" * 9, is_extended_id=True, is_fd=True),
        can.Message(arbitration_id=0x1FA0000A, data=b"\0" * 24, is_extended_id=True, is_fd=True),
        can.Message(arbitration_id=0x3FA0000A, data=b"\0" * 48, is_extended_id=True, is_fd=True),  # wrong block
    ]
    rig.replies()
    rig.send(*frames)
    assert rig.counts["malformed"] == len(frames) and rig.failures() == len(frames)
    assert rig.drive.counters["rejected"] == 0                     # no Error_Report for them
    assert not [f for f in rig.replies() if f.name == "Bench_Drive" and f.signals["Drive_Mux"] == P.MUX_ERROR]


# ------------------------------------------------------------------------------------------ sync, alarm

def test_a_refusal_asks_for_a_sync_at_most_every_tenth_of_a_second(rig):
    rig.replies()
    lone = P.Codec(0).encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 1.0})
    rig.send(lone, lone, lone)
    reqs = [f for f in rig.replies() if f.name == "Sync_Request"]
    assert len(reqs) == 1 and reqs[0].signals["Req_Reason"] == S.REQ_REASON["unpaired"]
    d = rig.drive
    d.runner.advance_to(round(0.1 / d.dt))
    rig.send(lone)
    reqs = [f for f in rig.replies() if f.name == "Sync_Request"]
    assert len(reqs) == 1 and reqs[0].signals["Req_Failures"] == 4 and rig.counts["sync_requests"] == 2


def test_a_sync_recovers_a_loss_beyond_the_window_and_a_new_host_epoch(rig):
    rig.send(*rig.pair())
    rig.signer.g += WINDOW                   # the drive misses 2^16 values' worth of gains
    rig.seq = rig.signer.g & 0xFFFF
    for _ in range(3):
        rig.send(*rig.pair())
    assert rig.counts["freshness_fail"] == 6 and len(rig.applied()) == 1
    rig.send(*rig.sync())
    rig.send(*rig.pair(kp=5.0, ki=6.0))
    assert rig.applied()[-1][1:] == (5.0, 6.0)
    # a host that restarts raises its epoch: its pairs need its start sync
    rig.signer = GainsSigner(rig.bench)
    rig.signer.start()
    rig.seq = 0
    rig.send(*rig.pair(kp=7.0, ki=8.0))
    assert rig.applied()[-1][1:] == (5.0, 6.0)
    rig.send(*rig.sync())
    rig.send(*rig.pair(kp=9.0, ki=10.0))
    assert rig.applied()[-1] == (1, 9.0, 10.0)
    assert rig.counts["last_accepted"]["epoch"] == rig.signer.sender.epoch == 2


def test_the_alarm_latches_past_the_threshold_and_holds_the_gains(keys):
    r = Rig(keys, "security.alarm_per_s=20")
    try:
        r.send(*r.sync(), *r.pair(kp=33.0, ki=44.0))
        lone = P.Codec(0).encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 1.0})
        d = r.drive
        r.send(*[lone] * 20)                   # 20 in a second: not more than the threshold
        assert not r.counts["alarm"]
        d.runner.advance_to(round(1.0 / d.dt) + 1)
        r.send(*[lone] * 20)                   # 20 more, a second later: still not
        assert not r.counts["alarm"]
        r.send(lone)                           # the 21st within one second
        c = r.counts
        assert c["alarm"] and c["alarm_sample"] == d.runner.k and d.axis_error & S.ERROR_INTRUSION_ALARM
        r.replies()
        r.send(*r.pair(kp=55.0, ki=66.0))      # verified, and held
        assert r.applied()[-1][1:] == (33.0, 44.0) and r.counts["held"] == 1 and r.counts["verified"] == 2
        acks = [f.signals["Ack_Result"] for f in r.replies() if f.name == "Bench_Drive"
                and f.signals["Drive_Mux"] == P.MUX_ACK]
        assert acks == [S.ACK_HELD]
        d.handle(P.Codec(0).encode("Clear_Errors"))
        d.send_heartbeat(encoder=False)
        (hb,) = [f for f in r.replies() if f.name == "Heartbeat"]
        assert hb.signals["Axis_Error"] & S.ERROR_INTRUSION_ALARM      # latched: Clear_Errors is not authenticated
    finally:
        r.close()


# ------------------------------------------------------------------------------------------ CAN FD

def test_fd_answers_verify_on_their_own_and_unauthenticated_gains_are_refused(keys):
    r = Rig(keys, "security.alarm_per_s=1e9", fd=True)
    try:
        r.send(r.answer(kp=1.5, ki=2.5))
        assert r.applied() == [(0, 1.5, 2.5)]
        plain = P.Codec(0).encode("Answer_FD", {"Ans_Window_Seq": 1, "Ans_Keep_Gains": 0, "Ans_Gains_Seq": 9,
                                                "Ans_Kp": 150.0, "Ans_Ki": 150.0})
        m = r.answer(kp=3.0, ki=4.0)
        r.send(plain, m, m)            # unauthenticated gains, then an answer and its replay
        assert r.applied() == [(0, 1.5, 2.5), (1, 3.0, 4.0)]
        assert r.counts["unpaired"] == 1 and r.counts["freshness_fail"] == 1 and r.failures() == 2
        assert r.drive.security.sync_requests == 0       # (no syncs on CAN FD)
    finally:
        r.close()


def test_fd_answers_gate_the_lockstep_wait_only_when_verified(keys):
    r = Rig(keys, fd=True, time_mode="lockstep")
    try:
        d = r.drive
        d.awaited = 0
        forged = bytearray(r.answer(kp=1.0, ki=1.0, window=0).data)
        forged[40] ^= 1
        r.send(can.Message(arbitration_id=0x1FA0000A, data=bytes(forged), is_extended_id=True, is_fd=True))
        assert 0 not in d.answered and d.pending is None
        r2 = r.answer(kp=2.0, ki=3.0, window=0)
        r.send(r2)
        assert 0 in d.answered and d.pending == (1, 2.0, 3.0)
    finally:
        r.close()


# ------------------------------------------------------------------------------------------ the host's values

def test_the_signer_stops_before_a_counter_or_an_epoch_is_used_twice(rig, keys):
    rig.signer.g = rig.seq = (1 << 31) - 1          # gains number 2^31 - 1 takes counter 2^32 - 1, the last
    rig.send(*rig.sync(), *rig.pair())
    assert rig.applied()[-1][0] == ((1 << 31) - 1) & 0xFFFF
    with pytest.raises(CounterExhausted, match="restart to raise the epoch"):
        rig.pair()
    path = Path(f"{keys}.host_to_drive.0.epoch")
    path.write_text('{"epoch": 4294967295}\n')
    with pytest.raises(EpochExhausted, match="make new keys"):
        GainsSigner(rig.bench).start()


def test_each_start_raises_the_epoch_and_no_key_shows(rig, keys):
    ring = load_key_file(keys)
    secrets = [ring.get(n, d).reveal() for n in (0, 1) for d in ("host_to_drive", "drive_to_host")]
    s2 = GainsSigner(rig.bench)
    s2.start()
    assert s2.sender.epoch == rig.signer.sender.epoch + 1
    text = repr(s2.summary()) + repr(rig.counts) + repr(s2.classic) + repr(rig.drive.security.state)
    for k in secrets:
        assert k.hex() not in text and k.hex().upper() not in text


def test_a_drive_with_security_off_ignores_authenticated_frames(keys):
    bench = load_bench(CONFIG, [f"bus.channel=sec-{uuid.uuid4().hex[:8]}", "time_mode=realtime"])
    bus = can.Bus(**bench["bus"])
    try:
        d = Drive(bench, bus)
        r = Rig.__new__(Rig)
        r.bench = load_bench(CONFIG, ["security.mode=cmac", f"security.key_file={keys}"])
        signer = GainsSigner(r.bench)
        signer.start()
        w = Wire()
        signer.sync(w)
        signer.send_pair(w, 0, "Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0})
        signer.send_fd_answer(w, 0, 1, 3.0, 4.0)
        for m in w.take():
            d.handle(m)
        assert d.counters["security_ignored"] == 4           # two authenticators, the sync, the FD answer
        assert [g[2:] for g in d.applied] == [(_f32(1.0), _f32(2.0))]   # a Set_Vel_Gains, unnumbered, as always
        assert d.security is None and d.summary(0.0, False)["security"]["mode"] == "none"
    finally:
        bus.shutdown()


def test_refusals_are_logged_rate_limited(rig, caplog):
    caplog.set_level(logging.WARNING, logger="firmware_sim")
    lone = P.Codec(0).encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 1.0})
    t0 = time.monotonic()
    rig.send(*[lone] * 1000)
    took = time.monotonic() - t0
    lines = [r.getMessage() for r in caplog.records if r.getMessage().startswith("security:")]
    assert rig.counts["unpaired"] == 1000
    # the first five one by one, then at most a line a second (however long the thousand took)
    assert 5 <= len(lines) <= 5 + int(took) + 1 and all("unpaired" in line for line in lines[:5])
