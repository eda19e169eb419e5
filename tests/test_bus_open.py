"""Every side opens its bus through hil.bus.open: a udp_multicast bus gets a receive buffer
large enough for a scheduler's hiccup, a virtual bus is left as it is."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import can
import pytest
import yaml

from hil.bus.open import RECEIVE_BUFFER_BYTES, open_can, receive_buffer_bytes

ROOT = Path(__file__).resolve().parents[1]
NETNS_BUS = yaml.safe_load((ROOT / "configs/bus/netns-udp.yaml").read_text())


def test_a_virtual_bus_is_opened_as_python_can_opens_it():
    bus = open_can({"interface": "virtual", "channel": "open-test"})
    try:
        assert isinstance(bus, can.BusABC) and receive_buffer_bytes(bus) is None
    finally:
        bus.shutdown()


def test_a_udp_multicast_bus_gets_the_large_receive_buffer(netns):
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    code = ("import json, sys; from hil.bus.open import open_can, receive_buffer_bytes; "
            "import can; cfg = json.loads(sys.argv[1]); b = open_can(cfg); p = can.Bus(**cfg); "
            "print(receive_buffer_bytes(b), receive_buffer_bytes(p)); b.shutdown(); p.shutdown()")
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", code,
                        json.dumps(NETNS_BUS)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    ours, plain = map(int, r.stdout.split())
    assert ours == 2 * min(RECEIVE_BUFFER_BYTES, rmem_max) > plain   # (Linux reports twice the size asked)


ECHO_CODE = r"""
import json, sys, time
import can
from hil.bus.open import NoEcho, open_can
cfg, way = json.loads(sys.argv[1]), sys.argv[2]
ours, peer = open_can(cfg), can.Bus(**cfg)   # two processes' worth of sockets: ours drops its own datagrams
if way == "after-reading":                   # the fallback where the kernel takes no filter (IPv6)
    ours._multicast = NoEcho(ours._multicast._transport)
    del ours.recv                            # (python-can's recv, through NoEcho: not OwnSender's DatagramReceiver)
same = can.Message(arbitration_id=0x001, data=bytes(8), is_extended_id=False)   # sent 20 times, byte-equal
for i in range(30):
    ours.send(can.Message(arbitration_id=0x009, data=i.to_bytes(8, "little"), is_extended_id=False))
for _ in range(20):
    ours.send(same)
for i in range(40):
    peer.send(can.Message(arbitration_id=0x00D, data=i.to_bytes(8, "little"), is_extended_id=False))
def drain(bus):
    got, end = [], time.monotonic() + 2.0
    while time.monotonic() < end:
        m = bus.recv(0.2)
        if m is not None:
            got.append((m.arbitration_id, int.from_bytes(m.data, "little")))
    return got
mine, theirs = drain(ours), drain(peer)
print(json.dumps({"ours": mine, "peer": theirs, "dropped": ours._multicast.echoes_dropped,
                  "way": type(ours._multicast).__name__}))
ours.shutdown(); peer.shutdown()
"""


@pytest.mark.parametrize("way", ["in-the-kernel", "after-reading"])
def test_a_udp_multicast_bus_opened_here_never_hands_a_process_its_own_frames(netns, way):
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", ECHO_CODE,
                        json.dumps(NETNS_BUS), way], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["ours"] == [[0x00D, i] for i in range(40)]       # the other side's frames, all, in order; none of ours
    if way == "in-the-kernel":                                   # IPv4: the BPF filter on the port ours sends from
        assert out["way"] == "OwnSender" and out["dropped"] is None
    else:
        assert out["way"] == "NoEcho" and out["dropped"] == 50   # each of ours dropped once, the 20 equal ones too
    ours_seen = [tuple(x) for x in out["peer"] if x[0] != 0x00D]
    assert ours_seen == [(0x009, i) for i in range(30)] + [(0x001, 0)] * 20   # python-can's own bus still sees them


DATAGRAM_CODE = r"""
import json, sys, time
import can
from hil.bus.open import datagram_sender, open_can
from hil.protocol.codec import Codec
cfg = json.loads(sys.argv[1])
ours, peer = open_can(cfg), can.Bus(**cfg)
sent = []
inner = ours._multicast.send
ours._multicast.send = lambda data, timeout=None: (sent.append(data), inner(data, timeout))[1]
fast = datagram_sender(ours)
codec = Codec(3)
frames = []   # every kind the drive's windows use, with varied data; and a 0-length frame
for name, data in [("Bench_Drive", bytes(range(8))), ("Bench_Drive", bytes(8)),
                   ("Bench_Drive", b"\xa4data\xc4\x08" + b"\xff"), ("Capture_FD", bytes(range(64))),
                   ("Capture_FD", bytes(64)), ("Exact_Sample", bytes(range(7, 71))),
                   ("Heartbeat", bytes(range(8)))]:
    lay = codec.layout(name)
    frames.append((lay.frame_id | 3 << 5, data[:lay.length], lay.extended, lay.fd))
frames.append((0x123, b"", False, False))
for f in frames:
    fast.send(*f)
    ours.send(can.Message(arbitration_id=f[0], data=f[1], is_extended_id=f[2], is_fd=f[3], bitrate_switch=f[3]))
    fast.sender(f[0], len(f[1]), f[2], f[3])(f[1])   # (a window's frames: Drive.put_all)
got, end = [], time.monotonic() + 2.0
while time.monotonic() < end and len(got) < 3 * len(frames):
    m = peer.recv(0.2)
    if m is not None:
        got.append([m.arbitration_id, m.data.hex(), m.is_extended_id, m.is_fd, m.bitrate_switch])
print(json.dumps({"same_bytes": [sent[3 * i] == sent[3 * i + 1] == sent[3 * i + 2] for i in range(len(frames))],
                  "got": got,
                  "virtual": datagram_sender(can.Bus(interface="virtual", channel="x")) is None}))
ours.shutdown(); peer.shutdown()
"""


def test_a_window_frame_sent_as_a_datagram_is_the_bytes_python_can_sends(netns):
    """The drive's DatagramSender puts on the bus the datagram python-can's own send makes of the
    same frame (byte for byte, every frame kind of a window; through send and through a sender),
    which the other side reads back as that frame; any bus but python-can's udp_multicast gets none."""
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", DATAGRAM_CODE,
                        json.dumps(NETNS_BUS)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["same_bytes"] == [True] * 8 and out["virtual"]
    copies = zip(*(out["got"][i::3] for i in range(3)), strict=True)
    assert len(out["got"]) == 24 and all(a == b == c for a, b, c in copies)
    assert {g[3] for g in out["got"]} == {True, False} and {g[2] for g in out["got"]} == {True, False}


DRIVE_WINDOW_CODE = r"""
import json, sys, time
import can
import numpy as np
from firmware_sim.drive import Drive
from hil.bus.open import open_can
from hil.config import load_bench
from hil.protocol import codec as P
bench = load_bench(sys.argv[1])
drive, peer = Drive(bench, open_can(bench["bus"])), can.Bus(**bench["bus"])
rng = np.random.default_rng(3)
states, u = rng.normal(0.0, 20.0, (11, 5)), rng.normal(0.0, 100.0, 10)
frames = P.window_payloads(drive.codec, 5, 1000, states, u, False)
before = dict(drive.counters)
drive.put_all(frames)   # before a host has spoken the extensions: withheld
withheld = {k: drive.counters[k] - before[k] for k in ("withheld", "tx")}
drive.extensions = True
drive.put_all(frames)
sent = drive.counters["tx"] - before["tx"]
got, end = [], time.monotonic() + 2.0
while time.monotonic() < end and len(got) < len(frames):
    m = peer.recv(0.2)
    if m is not None:
        got.append([m.arbitration_id, m.data.hex()])
want = [[m.arbitration_id, m.data.hex()] for m in P.window_frames(drive.codec, 5, 1000, states, u, False)]
print(json.dumps({"withheld": withheld, "sent": sent, "same": got == want, "n": len(frames)}))
"""


def test_a_drive_puts_a_window_as_the_frames_window_frames_makes(netns):
    """Drive.put_all (a capture window's frames through one DatagramSender.sender) counts each
    frame as put does: all 13 withheld before a host has spoken the extensions, then all sent, and
    the other side reads the very frames window_frames makes."""
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", DRIVE_WINDOW_CODE,
                        str(ROOT / "configs/bench/realtime-netns.yaml")],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["n"] == 13 and out["withheld"] == {"withheld": 13, "tx": 0}
    assert out["sent"] == 13 and out["same"]


RECEIVER_CODE = r"""
import json, socket, sys, time
import can
from hil.bus.open import open_can
cfg = json.loads(sys.argv[1])
ours, plain, peer = open_can(cfg), can.Bus(**cfg), can.Bus(**cfg)
classic = open_can({**cfg, "fd": False})
FIELDS = ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame", "channel", "dlc", "is_fd",
          "bitrate_switch", "error_state_indicator")
sent = [can.Message(arbitration_id=0x069, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x1FA00123, data=bytes(range(64)), is_extended_id=True, is_fd=True,
                    bitrate_switch=True),
        can.Message(arbitration_id=0x07D, data=bytes(12), is_fd=True, error_state_indicator=True,
                    is_extended_id=False),
        can.Message(arbitration_id=0x061, is_remote_frame=True, dlc=8, is_extended_id=False),
        can.Message(arbitration_id=0x123, data=b"", is_extended_id=False)]
for m in sent:
    peer.send(m)
def drain(recv, n):
    got, end = [], time.monotonic() + 2.0
    while time.monotonic() < end and len(got) < n:
        m = recv(0.2)
        if m is not None:
            got.append(m)
    return got
mine, theirs = drain(ours.recv, len(sent)), drain(lambda t: can.BusABC.recv(plain, t), len(sent))
classic_ids = [m.arbitration_id for m in drain(classic.recv, len(sent))]
idle = ours.recv(0.05)
junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
junk.sendto(b"\x93no frame", (cfg["channel"], cfg["port"]))
try:
    ours.recv(1.0)
    junk_error = None
except can.CanOperationError as e:
    junk_error = str(e)
print(json.dumps({
    "reader": type(ours.recv.__self__).__name__,
    "same": [[getattr(a, k) for k in FIELDS] + [a.data.hex()] == [getattr(b, k) for k in FIELDS] + [b.data.hex()]
             for a, b in zip(mine, theirs, strict=True)],
    "n": [len(mine), len(theirs)], "stamps": [m.timestamp for m in mine],
    "idle": idle is None, "junk": junk_error,
    "classic_ids": classic_ids}))
for b in (ours, plain, peer, classic):
    b.shutdown()
"""


def test_a_udp_multicast_bus_opened_here_reads_the_frames_python_can_reads(netns):
    """open_can's udp_multicast bus reads with its DatagramReceiver (one C call a frame): every frame
    another process sends (classic, FD with BRS and ESI, 29-bit, remote, empty) is the can.Message
    python-can's own recv makes of it, the kernel's receive time its timestamp; nothing there gives
    None, a datagram that is no frame raises as python-can's recv does, and a classic bus leaves
    the FD frames out."""
    r = subprocess.run([str(ROOT / "scripts/netns-bus.sh"), "exec", netns, sys.executable, "-c", RECEIVER_CODE,
                        json.dumps(NETNS_BUS)], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["reader"] == "DatagramReceiver"
    assert out["n"] == [5, 5] and out["same"] == [True] * 5
    stamps = out["stamps"]   # the kernel's receive times, in the order received
    assert all(t > 0 for t in stamps) and stamps == sorted(stamps)
    assert out["idle"]
    assert out["junk"] is not None and "could not unpack" in out["junk"]
    assert out["classic_ids"] == [0x069, 0x061, 0x123]
