"""AES-128-CMAC (NIST SP 800-38B, RFC 4493) over a gains frame, SecOC style, truncated.

The MAC input of one authenticated frame, byte by byte (multi-byte fields big-endian, as
AUTOSAR SecOC lays out its data id and freshness value):

    offset  size  field
    0       2     message: the command id of the authenticated frame (e.g. 0x01B Set_Vel_Gains),
                  uint16 (room for extension and 29-bit message numbers)
    2       1     node id (0..63), the node whose key it is: the drive addressed
                  (host_to_drive) or the drive that sends (drive_to_host)
    3       L     payload: the frame's data bytes exactly as on the wire (the gains, little-endian
                  float32 as CAN Simple), any length L
    3+L     8     freshness value, uint64: epoch << 32 | counter (freshness.py), all 64 bits,
                  even when the frame carries only its low bits

Bytes 0-2 are the data id. With the data id and the freshness value of fixed sizes at either end,
the input's length gives the payload's: no two (message, node, payload, freshness) make the same
input, and CMAC is sound for inputs of any length. For 8-byte gains the input is 19 bytes, two
AES blocks.

The tag is the CMAC's first N bits (SP 800-38B section 6.2: the most significant bits), N a
multiple of 8 from 40 to 128: 64 on CAN FD, 40 on classic CAN (TAG_BITS_FD, TAG_BITS_CLASSIC).
A tag is checked with `hmac.compare_digest` (constant time).

Speed: cryptography's CMAC object keeps its key schedule; an `Authenticator` keys one CMAC object
once and `copy()`s it for each MAC, instead of building AES and CMAC contexts again
(benchmarks/bench_cmac.py measures both).
"""

from __future__ import annotations

import hmac
import struct

from cryptography.hazmat.primitives import cmac
from cryptography.hazmat.primitives.ciphers import algorithms

from hil.security.keys import Key

TAG_BITS_FD = 64
TAG_BITS_CLASSIC = 40
MIN_TAG_BITS = 40
MAX_TAG_BITS = 128
FRESHNESS_MAX = (1 << 64) - 1

_DATA_ID = struct.Struct(">HB")       # message, node
_FRESHNESS = struct.Struct(">Q")


def mac_input(message: int, node: int, payload: bytes, freshness: int) -> bytes:
    """The bytes the MAC covers (layout in the module's docstring)."""
    if not 0 <= message <= 0xFFFF:
        raise ValueError(f"message id {message}: not in 0..0xFFFF")
    if not 0 <= node <= 0xFF:
        raise ValueError(f"node id {node}: not in 0..255")
    if not 0 <= freshness <= FRESHNESS_MAX:
        raise ValueError(f"freshness value {freshness}: not a 64-bit unsigned integer")
    return _DATA_ID.pack(message, node) + bytes(payload) + _FRESHNESS.pack(freshness)


def check_tag_bits(bits: int) -> int:
    if not isinstance(bits, int) or bits % 8 or not MIN_TAG_BITS <= bits <= MAX_TAG_BITS:
        raise ValueError(f"tag length {bits!r} bits: a multiple of 8 from {MIN_TAG_BITS} to {MAX_TAG_BITS} "
                         f"({TAG_BITS_FD} on CAN FD, {TAG_BITS_CLASSIC} on classic CAN)")
    return bits


def truncate(tag: bytes, bits: int) -> bytes:
    """The first (most significant) `bits` of a full 16-byte CMAC tag."""
    return bytes(tag[:check_tag_bits(bits) // 8])


def aes_cmac(key: Key | bytes, data: bytes) -> bytes:
    """The full 16-byte AES-CMAC of `data` (a new context each call: for tests and one-offs; an
    Authenticator is the fast path)."""
    secret = key.reveal() if isinstance(key, Key) else bytes(key)
    if len(secret) != 16:
        raise ValueError("an AES-128 key is 16 bytes")
    c = cmac.CMAC(algorithms.AES(secret))
    c.update(data)
    return c.finalize()


class Authenticator:
    """Tags and verifies the frames of one key: the key's node goes into the data id.

        auth = Authenticator(ring.get(3, "host_to_drive"), TAG_BITS_CLASSIC)
        tag = auth.tag(0x01B, payload, freshness)              # 5 bytes
        ok = auth.verify(0x01B, payload, freshness, tag)       # bool, never raises on a bad tag
    """

    __slots__ = ("_template", "node", "direction", "tag_bits", "_tag_bytes")

    def __init__(self, key: Key, tag_bits: int = TAG_BITS_FD):
        if not isinstance(key, Key):
            raise TypeError("Authenticator takes a Key (hil.security.keys)")
        self.tag_bits = check_tag_bits(tag_bits)
        self._tag_bytes = tag_bits // 8
        self.node = key.node
        self.direction = key.direction
        self._template = cmac.CMAC(algorithms.AES(key.reveal()))   # keyed once, copied per MAC

    def cmac(self, data: bytes) -> bytes:
        """The full 16-byte AES-CMAC of any `data` under this key."""
        c = self._template.copy()
        c.update(data)
        return c.finalize()

    def tag(self, message: int, payload: bytes, freshness: int) -> bytes:
        """The truncated tag of one frame (tag_bits / 8 bytes). The input is mac_input's, built
        here with struct's own range checks (the hot path: half the cost of mac_input)."""
        try:
            data = _DATA_ID.pack(message, self.node) + payload + _FRESHNESS.pack(freshness)
        except struct.error:
            raise ValueError(f"message id {message!r} or freshness value {freshness!r} out of range") from None
        c = self._template.copy()
        c.update(data)
        return c.finalize()[:self._tag_bytes]

    def verify(self, message: int, payload: bytes, freshness: int, tag: bytes) -> bool:
        """Whether `tag` is this frame's tag, compared in constant time. A tag of the wrong length
        is False, as is an input that cannot be encoded (a message id or freshness value out of
        range, a payload that is not bytes)."""
        try:
            expected = self.tag(message, payload, freshness)
        except (ValueError, TypeError):
            return False
        return hmac.compare_digest(expected, bytes(tag))

    def __repr__(self) -> str:
        return f"Authenticator(node={self.node}, direction={self.direction!r}, tag_bits={self.tag_bits})"
