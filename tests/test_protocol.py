"""The bench's CAN protocol: the DBC (through cantools), ODrive's ids and layouts, the capture
window in wire and exact mode, the window assembler's loss counting, and the bus budget."""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
from pathlib import Path

import can
import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.protocol import codec as P
from hil.protocol.budget import frame_time_s

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DBC = ROOT / "hil" / "protocol" / "drive.dbc"
N1 = 11   # samples of a 50 us window at 5 us (10 steps + the tuning instant)


# ------------------------------------------------------------------------------------------ the DBC

def test_dbc_loads_with_cantools_and_passes_cantools_dump():
    db = cantools.database.load_file(str(DBC), strict=True)
    assert {m.name for m in db.messages} >= {
        "Heartbeat", "Estop", "Set_Axis_State", "Get_Encoder_Estimates", "Set_Input_Vel", "Get_Iq",
        "Clear_Errors", "Set_Vel_Gains", "Bench_Host", "Bench_Drive", "Exact_Sample", "Exact_Metrics"}
    cli = BIN / "cantools"
    r = subprocess.run([str(cli), "dump", str(DBC)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    for name in ("Set_Vel_Gains", "Bench_Drive", "Heartbeat"):
        assert f"Name:           {name}" in r.stdout


ODRIVE = {  # ODrive CAN Simple (firmware 0.5.6): command id -> (name, data bytes)
    0x001: ("Heartbeat", 8), 0x002: ("Estop", 0), 0x007: ("Set_Axis_State", 8),
    0x009: ("Get_Encoder_Estimates", 8), 0x00D: ("Set_Input_Vel", 8), 0x014: ("Get_Iq", 8),
    0x018: ("Clear_Errors", 0), 0x01B: ("Set_Vel_Gains", 8),
}


@pytest.mark.parametrize("cmd", sorted(ODRIVE))
def test_odrive_ids_and_lengths(cmd):
    name, length = ODRIVE[cmd]
    m = P.database().get_message_by_name(name)
    assert m.frame_id == cmd and not m.is_extended_frame and not m.is_fd
    assert m.length == length


def test_set_vel_gains_is_two_little_endian_float32():
    c = P.Codec(0)
    for kp, ki in [(0.0, 0.0), (1.5, 250.0), (12.345678, 0.001), (-3.0, 1e30), (199.99, 7.25)]:
        m = c.encode("Set_Vel_Gains", {"Vel_Gain": kp, "Vel_Integrator_Gain": ki})
        assert m.arbitration_id == 0x01B and not m.is_extended_id and m.dlc == 8
        assert bytes(m.data) == struct.pack("<ff", kp, ki)
        f = c.decode(m)
        assert (f.signals["Vel_Gain"], f.signals["Vel_Integrator_Gain"]) == struct.unpack("<ff", struct.pack("<ff",
                                                                                                             kp, ki))


def test_other_odrive_layouts_against_struct():
    c = P.Codec(0)
    hb = c.encode("Heartbeat", {"Axis_Error": 0x800, "Axis_State": 8, "Motor_Error_Flag": 1,
                                "Encoder_Error_Flag": 0, "Controller_Error_Flag": 1, "Trajectory_Done_Flag": 1})
    # u32 axis error, u8 state, then one byte each for the motor, encoder and controller flags,
    # the trajectory-done flag in the top bit of the last byte
    assert bytes(hb.data) == struct.pack("<IBBBB", 0x800, 8, 1, 0, 1 | 0x80)
    # Set_Axis_State: u32 requested state in an 8-byte frame, as in ODrive's DBC
    assert bytes(c.encode("Set_Axis_State", {"Axis_Requested_State": 8}).data) == struct.pack("<I4x", 8)
    assert bytes(c.encode("Set_Input_Vel", {"Input_Vel": 2.5, "Input_Torque_FF": -0.5}).data) == \
        struct.pack("<ff", 2.5, -0.5)
    assert bytes(c.encode("Get_Encoder_Estimates", {"Pos_Estimate": 1.25, "Vel_Estimate": -7.5}).data) == \
        struct.pack("<ff", 1.25, -7.5)
    assert bytes(c.encode("Get_Iq", {"Iq_Setpoint": 3.0, "Iq_Measured": 2.75}).data) == struct.pack("<ff", 3.0, 2.75)
    for name in ("Estop", "Clear_Errors"):
        assert c.encode(name).data == bytearray()


@pytest.mark.parametrize("node", [0, 1, 5, 31, 63])
def test_ids_are_node_shifted_commands(node):
    c = P.Codec(node)
    for cmd, (name, _) in ODRIVE.items():
        assert c.arbitration_id(name) == node << 5 | cmd
        assert P.split_id(node << 5 | cmd) == (node, cmd)
    m = c.encode("Set_Vel_Gains", {"Vel_Gain": 1.0, "Vel_Integrator_Gain": 2.0})
    assert m.arbitration_id == node << 5 | 0x1B
    assert c.decode(m).node == node
    other = P.Codec((node + 1) % 64)
    assert other.decode(m) is None          # another node's frame is not ours
    ext = c.encode("Exact_Sample", {"X_Index": 0, "X_Theta": 0.0, "X_Speed": 0.0, "X_Ia": 0.0, "X_Ib": 0.0,
                                    "X_Integral": 0.0, "X_Voltage": 0.0})
    assert ext.is_extended_id and ext.is_fd and ext.arbitration_id == 0x1FA00000 | node << 5


def test_node_id_out_of_range():
    with pytest.raises(ValueError):
        P.Codec(64)


def test_decode_checks():
    c = P.Codec(0)
    with pytest.raises(P.ProtocolError) as e:
        c.decode(can.Message(arbitration_id=0x01B, data=b"\0" * 7, is_extended_id=False))
    assert e.value.code == P.WRONG_LENGTH
    with pytest.raises(P.ProtocolError) as e:
        c.decode(can.Message(arbitration_id=0x008, data=b"", is_extended_id=False))
    assert e.value.code == P.UNKNOWN_ID
    with pytest.raises(P.ProtocolError) as e:
        c.decode(can.Message(arbitration_id=0x01E, data=bytes([9, 0, 0, 0, 0, 0, 0, 0]), is_extended_id=False))
    assert e.value.code == P.BAD_VALUE  # Bench_Host multiplexer 9 does not exist
    # a 29-bit id outside the bench's Exact_* block is no bench message, whatever its low bits
    with pytest.raises(P.ProtocolError) as e:
        c.decode(can.Message(arbitration_id=0x00000001, data=b"\0" * 12, is_extended_id=True, is_fd=True))
    assert e.value.code == P.UNKNOWN_ID


# ------------------------------------------------------------------------------------------ windows

RES = {"Theta_Rel": 5e-5, "Speed": 0.05, "Ia": 0.08, "Ib": 0.08, "Voltage": 0.5, "Theta_End": 1e-4,
       "Current_Fine": 1.25e-3}


def _random_window(rng: np.random.Generator, n1: int = N1):
    """A window inside every wire range: theta advancing at up to 350 rad/s electrical."""
    theta_end = rng.uniform(-50.0, 50.0)
    w_el = rng.uniform(-350.0, 350.0)
    theta = theta_end - w_el * 5e-6 * np.arange(n1 - 1, -1, -1)
    states = np.column_stack([theta, rng.uniform(-200, 200, n1), rng.uniform(-160, 160, n1),
                              rng.uniform(-160, 160, n1), np.full(n1, rng.uniform(-5, 5))])
    return states, rng.uniform(-250, 250, n1 - 1)


def _decode_all(frames, codec=None):
    codec = codec or P.Codec(0)
    asm = P.WindowAssembler()
    out = []
    for m in frames:
        w = asm.feed(codec.decode(m, sender="Drive"))
        if w is not None:
            out.append(w)
    return out, asm


def _wrap_diff(a, b):
    return (np.asarray(a) - np.asarray(b) + math.pi) % (2 * math.pi) - math.pi


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), seq=st.integers(0, 0xFFFF), end=st.integers(0, 2**32 - 1))
def test_wire_window_round_trip_within_half_a_resolution(seed, seq, end):
    states, u = _random_window(np.random.default_rng(seed))
    frames = P.window_frames(P.Codec(0), seq, end, states, u, exact=False)
    assert len(frames) == N1 + 2 and all(len(m.data) == 8 and not m.is_fd for m in frames)
    (w,), asm = _decode_all(frames)
    assert (w.seq, w.end_sample, w.clip_flags) == (seq, end, 0)
    assert asm.frames_lost() == 0
    tol = 1e-9  # float rounding on top of half a resolution
    # theta: the end angle (wrapped, 1e-4) plus the relative angle (5e-5), each within half a step
    assert np.all(np.abs(_wrap_diff(w.states[:, 0], states[:, 0])) <= RES["Theta_End"] / 2 + RES["Theta_Rel"] / 2
                  + tol)
    rel_true = states[:, 0] - states[-1, 0]
    rel_got = w.states[:, 0] - w.states[-1, 0]
    assert np.all(np.abs(rel_got - rel_true) <= RES["Theta_Rel"] + tol)  # two relative values, each half a step
    for j, name in ((1, "Speed"), (2, "Ia"), (3, "Ib")):
        assert np.all(np.abs(w.states[:, j] - states[:, j]) <= RES[name] / 2 + tol), name
    # the last sample's currents (the prediction's initial state) get Capture_End's fine residual
    assert np.all(np.abs(w.states[-1, 2:4] - states[-1, 2:4]) <= RES["Current_Fine"] / 2 + tol)
    assert np.all(np.abs(w.u - u) <= RES["Voltage"] / 2 + tol)
    # the PI integral travels as one float32
    assert np.all(w.states[:, 4] == np.float32(states[-1, 4]))


def test_a_clipped_end_current_gets_no_fine_residual():
    states, u = _random_window(np.random.default_rng(2))
    states[-1, 2], states[-1, 3] = 170.0, 12.3456
    (w,), _ = _decode_all(P.window_frames(P.Codec(0), 1, 10, states, u, exact=False))
    assert w.clip_flags == 4 and w.states[-1, 2] == pytest.approx(163.76, abs=1e-3)   # clipped and flagged
    assert w.states[-1, 3] == pytest.approx(12.3456, abs=RES["Current_Fine"] / 2 + 1e-9)


@settings(max_examples=100, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), seq=st.integers(0, 0xFFFF))
def test_exact_window_round_trip_is_bit_exact(seed, seq):
    rng = np.random.default_rng(seed)
    states = rng.normal(0, 1e3, (N1, 5)) * rng.choice([1e-9, 1.0, 1e9], (N1, 5))
    u = rng.normal(0, 300, N1 - 1)
    frames = P.window_frames(P.Codec(7), seq, 123456, states, u, exact=True)
    assert frames[0].dlc == 8 and all(m.is_fd and m.is_extended_id and len(m.data) == 64 for m in frames[1:])
    (w,), _ = _decode_all(frames, P.Codec(7))
    assert np.array_equal(w.states, states) and np.array_equal(w.u, u)
    assert w.states.tobytes() == states.tobytes()


@pytest.mark.parametrize("field,col,value,bit", [
    ("Speed", 1, 300.0, 2), ("Speed", 1, -205.0, 2), ("Ia", 2, 170.0, 4), ("Ib", 3, -170.0, 4),
    ("Voltage", None, 300.0, 8), ("Theta_Rel", 0, None, 1)])
def test_clip_flags(field, col, value, bit):
    states, u = _random_window(np.random.default_rng(1))
    states[:, 1:4] = 0.0
    u[:] = 0.0
    k = 3
    if field == "Voltage":
        u[k] = value
    elif field == "Theta_Rel":
        states[k, 0] = states[-1, 0] + 0.3        # beyond +-0.2048 rad from the end angle
    else:
        states[k, col] = value
    (w,), _ = _decode_all(P.window_frames(P.Codec(0), 1, 100, states, u, exact=False))
    assert w.clip_flags == bit
    lo, hi = P.signal_range("Bench_Drive", field)
    got = w.u[k] if field == "Voltage" else (w.states[k, 0] - w.states[-1, 0] if field == "Theta_Rel"
                                             else w.states[k, col])
    assert got == pytest.approx(hi if (value is None or value > 0) else lo, abs=RES[field])


@pytest.mark.parametrize("col,name", [(0, "Theta_Rel"), (1, "Speed"), (2, "Ia"), (3, "Ib"), (None, "Voltage")])
def test_a_nan_sample_is_refused_by_name_and_never_sent(col, name):
    """A NaN in a wire window's samples is out of every range: flagged like a clipped value, it
    cannot be packed, and the window is refused with the signal named (no frame made)."""
    states, u = _random_window(np.random.default_rng(2))
    if col is None:
        u[2] = np.nan
    else:
        states[3, col] = np.nan
    with pytest.raises(P.PackError, match=f"^{name}: .*nan"):
        P.window_frames(P.Codec(0), 1, 100, states, u, exact=False)


def test_window_too_long_for_classic_can():
    states, u = _random_window(np.random.default_rng(2), n1=12)
    with pytest.raises(ValueError, match="at most 11 samples"):
        P.window_frames(P.Codec(0), 0, 0, states, u, exact=False)


def _stream(n_windows: int, exact: bool = False):
    """Frames of consecutive windows (seq 0..n-1), each as a list."""
    rng = np.random.default_rng(5)
    out = []
    for seq in range(n_windows):
        states, u = _random_window(rng)
        out.append(P.window_frames(P.Codec(0), seq, 10 + 1000 * seq, states, u, exact=exact))
    return out


@pytest.mark.parametrize("exact", [False, True])
def test_assembler_counts_nothing_lost_on_a_clean_stream(exact):
    ws, asm = _decode_all([m for w in _stream(5, exact) for m in w])
    assert [w.seq for w in ws] == [0, 1, 2, 3, 4]
    assert (asm.lost_frames, asm.lost_windows, asm.orphan_frames, asm.frames_lost()) == (0, 0, 0, 0)


@pytest.mark.parametrize("drop,lost_frames,lost_windows,delivered", [
    ([(1, 5)], 1, 0, [0, 2, 3]),                      # one sample of window 1
    ([(1, 12)], 1, 0, [0, 2, 3]),                     # the Capture_End of window 1
    ([(1, 3), (1, 4), (2, 7)], 3, 0, [0, 3]),         # samples of windows 1 and 2
    ([(1, k) for k in range(13)], 13, 1, [0, 2, 3]),  # all of window 1
    ([(1, 0)], 1, 1, [0, 2, 3]),                      # the header of window 1: its other 12 frames are orphans
    ([(1, k) for k in range(13)] + [(2, k) for k in range(13)], 26, 2, [0, 3]),
])
def test_assembler_counts_dropped_frames(drop, lost_frames, lost_windows, delivered):
    stream = _stream(4)
    frames = [m for i, w in enumerate(stream) for k, m in enumerate(w) if (i, k) not in drop]
    ws, asm = _decode_all(frames)
    assert [w.seq for w in ws] == delivered
    assert asm.lost_windows == lost_windows
    assert asm.frames_lost() == lost_frames == len(drop)


def test_assembler_exact_window_lost_counts_its_frames():
    stream = _stream(3, exact=True)
    frames = [m for i, w in enumerate(stream) if i != 1 for m in w]
    ws, asm = _decode_all(frames)
    assert [w.seq for w in ws] == [0, 2]
    assert asm.lost_windows == 1 and asm.frames_lost() == N1 + 1   # header + 11 FD samples


def test_assembler_sequence_wraps():
    rng = np.random.default_rng(9)
    frames = []
    for seq in (0xFFFE, 0xFFFF, 0x0000, 0x0001):
        states, u = _random_window(rng)
        frames += P.window_frames(P.Codec(0), seq, 0, states, u, exact=False)
    ws, asm = _decode_all(frames)
    assert [w.seq for w in ws] == [0xFFFE, 0xFFFF, 0, 1] and asm.lost_windows == 0


# ------------------------------------------------------------------------------------------ budget

def test_classic_frame_worst_case_bits():
    # Base format, 8 data bytes: SOF 1 + id 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 64 + CRC 15
    # = 98 bits are subject to stuffing; at worst a stuff bit after every 4 bits once the first 5
    # equal bits have gone by: floor((98 - 1) / 4) = 24. Then CRC delimiter 1 + ACK slot 1 + ACK
    # delimiter 1 + EOF 7 + interframe space 3 = 13 unstuffed bits: 98 + 24 + 13 = 135 bits.
    assert frame_time_s(8, 1e6) * 1e6 == pytest.approx(135.0)
    assert frame_time_s(8, 500e3) * 1e6 == pytest.approx(270.0)
    # no data: 34 stuffed bits + floor(33 / 4) = 8 + 13 = 55 bits
    assert frame_time_s(0, 1e6) * 1e6 == pytest.approx(55.0)
    # extended, 8 bytes: 118 stuffed (id 29, SRR, IDE, RTR, r1, r0) + floor(117 / 4) = 29 + 13 = 160
    assert frame_time_s(8, 1e6, extended=True) * 1e6 == pytest.approx(160.0)
    with pytest.raises(ValueError):
        frame_time_s(9, 1e6)


def test_fd_frame_is_shorter_per_byte_with_bit_rate_switch():
    slow = frame_time_s(64, 1e6, fd=True)
    fast = frame_time_s(64, 1e6, fd=True, data_bitrate=5e6)
    assert fast < slow
    # one 64-byte FD frame at 5 Mbit/s carries 8 classic frames' data in less than their bus time
    assert fast < 8 * frame_time_s(8, 1e6)


def test_default_bench_traffic_under_half_a_1mbit_bus():
    r = subprocess.run([str(BIN / "hil"), "budget", "--config", str(ROOT / "configs/bench/lockstep-virtual.yaml"),
                        "--json"], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["bitrate"] == 1e6 and out["period_s"] == 0.005
    # every message of the default traffic is a classic 8-byte frame of 135 bits: recompute the total
    frames_per_s = sum(m["frames_per_s"] for m in out["messages"].values())
    assert all(m["frame_us"] == pytest.approx(135.0) for m in out["messages"].values())
    assert out["total_load_pct"] == pytest.approx(100.0 * frames_per_s * 135e-6)
    # 11 samples + header + end, 3 answer frames and an ack per 5 ms period at least
    assert out["messages"]["Capture window (classic 8 B)"]["frames_per_s"] == (11 + 2) / 0.005
    assert out["messages"]["Answer (classic 8 B)"]["frames_per_s"] == 3 / 0.005
    assert out["messages"]["Gains_Ack"]["frames_per_s"] == 1 / 0.005
    assert out["total_load_pct"] <= 50.0
