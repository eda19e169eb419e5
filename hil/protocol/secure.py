"""The authenticated frames of security.mode cmac (issue 25), as drive.dbc lays them out, and what
the MAC covers: the host tags with these, the drive verifies with these, the audit re-verifies
with these.

Classic CAN: the authenticator (Gains_Auth: the low 24 bits of the freshness value, a 40-bit tag)
goes just before the frame it authenticates (Set_Vel_Gains, Exact_Gains or Freshness_Sync), in
place of Gains_Seq; Freshness_Sync carries the full value. CAN FD: Answer_FD_Auth is the whole
answer with its 64-bit value and a 64-bit tag over the frame's bytes 0-39.

The MAC's data id (hil.security.mac) is a message number and the node: an 11-bit message's
command (Set_Vel_Gains 0x01B), 0x100 | command for the 29-bit block's (Exact_Gains 0x102,
Freshness_Sync 0x108, Answer_FD_Auth 0x10A).

Freshness values on classic CAN: gains number g (the host's 16-bit gains sequence number,
unwrapped) take counter 2 g + 1 and the sync before them counter 2 g, so the drive reads the
gains number from the value (bits 1-16 of the counter) without a Gains_Seq, whatever syncs were
sent. On CAN FD the answer carries its number (Sec_Gains_Seq) and takes the same values.
"""

from __future__ import annotations

import struct

from hil.protocol.codec import layout

DATA_ID = {"Set_Vel_Gains": 0x01B, "Exact_Gains": 0x102, "Freshness_Sync": 0x108, "Answer_FD_Auth": 0x10A}
AUTHENTICATED = ("Set_Vel_Gains", "Exact_Gains", "Freshness_Sync")   # the data frames a Gains_Auth precedes
SECURITY_FRAMES = ("Gains_Auth", "Freshness_Sync", "Answer_FD_Auth", "Sync_Request")
LOW_BITS = 24
LOW_MASK = (1 << LOW_BITS) - 1
CLASSIC_TAG_BYTES = 5
FD_TAG_BYTES = 8
FD_COVERED_BYTES = 40          # Answer_FD_Auth: the MAC covers bytes 0-39, the tag is bytes 40-47

ERROR_INTRUSION_ALARM = 0x80000000   # Heartbeat Axis_Error: the bench's intrusion alarm bit
ACK_HELD = 4                          # Ack_Result HELD_INTRUSION_ALARM: verified gains held by the alarm
REASONS = ("mac_fail", "freshness_fail", "malformed", "unpaired")
REQ_REASON = {"mac_fail": 1, "freshness_fail": 2, "malformed": 3, "unpaired": 4}   # Sync_Request's Req_Reason

_U32X2 = struct.Struct("<II")


def gains_counter(g: int) -> int:
    """The freshness counter of gains number g (unwrapped)."""
    return 2 * g + 1


def sync_counter(g: int) -> int:
    """The freshness counter of a sync sent after gains g - 1 and before gains g."""
    return 2 * g


def gains_number(value: int) -> int:
    """The 16-bit gains number a classic frame's freshness value carries (bits 1-16 of its counter)."""
    return ((value & 0xFFFFFFFF) >> 1) & 0xFFFF


def auth_signals(value: int, tag: bytes) -> dict:
    """Gains_Auth's signals for a freshness value and a 5-byte tag."""
    return {"Auth_Freshness": value & LOW_MASK, "Auth_Mac": int.from_bytes(tag, "little")}


def auth_of(signals: dict) -> tuple[int, bytes]:
    """(low 24 bits, 5-byte tag) of a decoded Gains_Auth."""
    return int(signals["Auth_Freshness"]), int(signals["Auth_Mac"]).to_bytes(CLASSIC_TAG_BYTES, "little")


def sync_signals(value: int) -> dict:
    """Freshness_Sync's signals for a full value."""
    return {"Sync_Counter": value & 0xFFFFFFFF, "Sync_Epoch": value >> 32}


def sync_value(signals: dict) -> int:
    return int(signals["Sync_Epoch"]) << 32 | int(signals["Sync_Counter"])


def payload(name: str, signals: dict) -> bytes:
    """The data bytes of message `name` with `signals` (what the MAC covers of a data frame)."""
    return layout(name).packer.encode(signals)


def fd_answer_signals(window_seq: int, keep: int, gains_seq: int, kp: float, ki: float, value: int,
                      authenticator) -> dict:
    """Answer_FD_Auth's signals, its tag made by `authenticator` (64-bit tags) over bytes 0-39."""
    signals = {"Sec_Window_Seq": window_seq & 0xFFFF, "Sec_Keep_Gains": keep, "Sec_Gains_Seq": gains_seq & 0xFFFF,
               "Sec_Kp": kp, "Sec_Ki": ki, "Sec_Counter": value & 0xFFFFFFFF, "Sec_Epoch": value >> 32,
               "Sec_Mac_Lo": 0, "Sec_Mac_Hi": 0}
    data = payload("Answer_FD_Auth", signals)
    tag = authenticator.tag(DATA_ID["Answer_FD_Auth"], data[:FD_COVERED_BYTES], value)
    signals["Sec_Mac_Lo"], signals["Sec_Mac_Hi"] = _U32X2.unpack(tag)
    return signals


def fd_answer_parts(data: bytes) -> tuple[int, bytes, bytes]:
    """(freshness value, covered bytes, tag) of an Answer_FD_Auth frame's 48 data bytes."""
    counter, epoch = _U32X2.unpack_from(data, 24)
    return epoch << 32 | counter, bytes(data[:FD_COVERED_BYTES]), bytes(data[FD_COVERED_BYTES:FD_COVERED_BYTES + 8])


def arms(f) -> int | None:
    """The gains number a decoded frame gives the gains frame after it: a Gains_Seq's, or a
    Gains_Auth's (from its freshness bits); None for any other frame."""
    if f.name == "Gains_Auth":
        return gains_number(int(f.signals["Auth_Freshness"]))
    if f.name == "Bench_Host" and f.signals.get("Host_Mux") == 1:   # (codec.HOST_GAINS_SEQ)
        return int(f.signals["Gains_Seq"])
    return None


def answer_gains(f) -> tuple[int, float, float] | None:
    """(gains number, kp, ki) of a decoded Answer_FD or Answer_FD_Auth, None when it keeps the gains."""
    s = f.signals
    p = "Ans_" if f.name == "Answer_FD" else "Sec_"
    if int(s[p + "Keep_Gains"]) == 1:
        return None
    return int(s[p + "Gains_Seq"]), s[p + "Kp"], s[p + "Ki"]
