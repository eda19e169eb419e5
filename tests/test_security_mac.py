"""hil/security/mac.py: AES-128-CMAC against RFC 4493's vectors, the MAC input's layout, truncation,
and verification that refuses every changed bit (issue 25)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.security.keys import Key
from hil.security.mac import (
    MIN_TAG_BITS,
    TAG_BITS_CLASSIC,
    TAG_BITS_FD,
    Authenticator,
    aes_cmac,
    check_tag_bits,
    mac_input,
    truncate,
)

# RFC 4493 section 4 (the same as NIST SP 800-38B's AES-128 examples)
RFC_KEY = bytes.fromhex("2b7e151628aed2a6abf7158809cf4f3c")
RFC_MESSAGE = bytes.fromhex(
    "6bc1bee22e409f96e93d7e117393172a"
    "ae2d8a571e03ac9c9eb76fac45af8e51"
    "30c81c46a35ce411e5fbc1191a0a52ef"
    "f69f2445df4f9b17ad2b417be66c3710")
RFC_TAGS = {
    0: "bb1d6929e95937287fa37d129b756746",
    16: "070a16b46b4d4144f79bdd9dd04a287c",
    40: "dfa66747de9ae63030ca32611497c827",
    64: "51f0bebf7e3b9d92fc49741779363cfe",
}
SET_VEL_GAINS = 0x01B
GAINS = struct.pack("<ff", 50.0, 200.0)


def rfc_authenticator(tag_bits: int = TAG_BITS_FD, node: int = 0) -> Authenticator:
    return Authenticator(Key(RFC_KEY, node, "host_to_drive"), tag_bits)


@pytest.mark.parametrize("length", sorted(RFC_TAGS))
def test_rfc4493_vectors(length):
    message = RFC_MESSAGE[:length]
    assert aes_cmac(RFC_KEY, message).hex() == RFC_TAGS[length]
    assert aes_cmac(Key(RFC_KEY, 0, "host_to_drive"), message).hex() == RFC_TAGS[length]
    auth = rfc_authenticator()
    assert auth.cmac(message).hex() == RFC_TAGS[length]
    assert auth.cmac(message).hex() == RFC_TAGS[length]       # the keyed template is copied, not spent


def test_rfc4493_vectors_truncated():
    """SP 800-38B 6.2: the tag is the CMAC's most significant bits."""
    for length, tag in RFC_TAGS.items():
        full = bytes.fromhex(tag)
        assert truncate(full, 64) == full[:8]
        assert truncate(full, 40) == full[:5]
        assert truncate(full, 128) == full
        assert truncate(aes_cmac(RFC_KEY, RFC_MESSAGE[:length]), 40).hex() == tag[:10]


def test_the_vectors_interleaved_give_the_same_tags():
    """One authenticator, calls interleaved in any order: no state carries from one MAC to the next."""
    auth = rfc_authenticator()
    for length in (64, 0, 40, 16, 0, 64):
        assert auth.cmac(RFC_MESSAGE[:length]).hex() == RFC_TAGS[length]


def test_mac_input_layout():
    data = mac_input(SET_VEL_GAINS, 3, GAINS, 0x0000_0007_0000_0102)
    assert data == bytes([0x00, 0x1B, 0x03]) + GAINS + bytes([0, 0, 0, 7, 0, 0, 1, 2])
    assert len(data) == 19
    assert mac_input(0xFFFF, 255, b"", (1 << 64) - 1) == b"\xff" * 11
    assert len(mac_input(1, 2, bytes(300), 3)) == 311                          # any payload length
    for bad in (dict(message=0x10000), dict(message=-1), dict(node=256), dict(freshness=1 << 64),
                dict(freshness=-1)):
        args = dict(message=SET_VEL_GAINS, node=0, payload=GAINS, freshness=1) | bad
        with pytest.raises(ValueError):
            mac_input(**args)


@settings(max_examples=300, deadline=None)
@given(a=st.tuples(st.integers(0, 0xFFFF), st.integers(0, 63), st.binary(max_size=16), st.integers(0, (1 << 64) - 1)),
       b=st.tuples(st.integers(0, 0xFFFF), st.integers(0, 63), st.binary(max_size=16), st.integers(0, (1 << 64) - 1)))
def test_no_two_frames_make_the_same_input(a, b):
    """Fixed-size data id and freshness at either end: the input gives back its fields."""
    assert (mac_input(*a) == mac_input(*b)) == (a == b)
    data = mac_input(*a)
    assert (struct.unpack(">HB", data[:3]), data[3:-8], int.from_bytes(data[-8:], "big")) == ((a[0], a[1]), a[2], a[3])


def test_tag_is_the_truncated_cmac_of_the_input():
    auth = rfc_authenticator(TAG_BITS_CLASSIC, node=5)
    fv = 0x0000_0001_0000_002A
    tag = auth.tag(SET_VEL_GAINS, GAINS, fv)
    assert len(tag) == 5
    assert tag == aes_cmac(RFC_KEY, mac_input(SET_VEL_GAINS, 5, GAINS, fv))[:5]
    assert len(rfc_authenticator(TAG_BITS_FD).tag(SET_VEL_GAINS, GAINS, fv)) == 8


@pytest.mark.parametrize("bits", [0, 8, 32, 39, 41, 63, 136, 40.0, "64"])
def test_tags_shorter_than_40_bits_or_odd_are_refused(bits):
    with pytest.raises(ValueError, match="multiple of 8 from 40 to 128"):
        check_tag_bits(bits)
    with pytest.raises(ValueError):
        truncate(bytes(16), bits)
    with pytest.raises(ValueError):
        Authenticator(Key(RFC_KEY, 0, "host_to_drive"), bits)
    assert MIN_TAG_BITS == 40


def test_verify():
    auth = rfc_authenticator(TAG_BITS_CLASSIC)
    fv = 0x0000_0002_0000_0000
    tag = auth.tag(SET_VEL_GAINS, GAINS, fv)
    assert auth.verify(SET_VEL_GAINS, GAINS, fv, tag)
    assert auth.verify(SET_VEL_GAINS, bytearray(GAINS), fv, bytearray(tag))
    assert not auth.verify(SET_VEL_GAINS, GAINS, fv + 1, tag)
    assert not auth.verify(SET_VEL_GAINS + 1, GAINS, fv, tag)
    assert not auth.verify(SET_VEL_GAINS, GAINS, fv, tag[:4])                 # a short tag
    assert not auth.verify(SET_VEL_GAINS, GAINS, fv, tag + b"\x00")           # a long one
    assert not auth.verify(SET_VEL_GAINS, GAINS, fv, b"")
    assert not auth.verify(SET_VEL_GAINS, GAINS, 1 << 64, tag)                # cannot be encoded: False
    assert not auth.verify(SET_VEL_GAINS, GAINS, -1, tag)
    assert not auth.verify(0x10000, GAINS, fv, tag)
    assert not auth.verify(SET_VEL_GAINS, "not bytes", fv, tag)
    with pytest.raises(ValueError):
        auth.tag(SET_VEL_GAINS, GAINS, 1 << 64)
    other_node = rfc_authenticator(TAG_BITS_CLASSIC, node=1)                  # same bytes, another node
    assert not other_node.verify(SET_VEL_GAINS, GAINS, fv, tag)
    other_key = Authenticator(Key(bytes(16), 0, "host_to_drive"), TAG_BITS_CLASSIC)
    assert not other_key.verify(SET_VEL_GAINS, GAINS, fv, tag)


def flip(data: bytes, bit: int) -> bytes:
    out = bytearray(data)
    out[bit // 8] ^= 1 << (bit % 8)
    return bytes(out)


def test_every_single_bit_flip_of_a_classic_pair_fails():
    """The 8-byte gains, the 24 freshness bits and the 40-bit tag a classic pair carries: each of its
    136 bits flipped alone fails."""
    auth = rfc_authenticator(TAG_BITS_CLASSIC)
    fv = 0x0000_0003_00AB_CDEF
    tag = auth.tag(SET_VEL_GAINS, GAINS, fv)
    for bit in range(64):
        assert not auth.verify(SET_VEL_GAINS, flip(GAINS, bit), fv, tag)
    for bit in range(24):
        assert not auth.verify(SET_VEL_GAINS, GAINS, fv ^ (1 << bit), tag)
    for bit in range(40):
        assert not auth.verify(SET_VEL_GAINS, GAINS, fv, flip(tag, bit))


@settings(max_examples=200, deadline=None)
@given(payload=st.binary(max_size=64), fv=st.integers(0, (1 << 64) - 1), message=st.integers(0, 0xFFFF),
       bits=st.sampled_from([40, 48, 64, 128]), data=st.data())
def test_a_tag_verifies_and_any_flipped_bit_does_not(payload, fv, message, bits, data):
    auth = rfc_authenticator(bits, node=7)
    tag = auth.tag(message, payload, fv)
    assert len(tag) == bits // 8
    assert auth.verify(message, payload, fv, tag)
    assert tag == aes_cmac(RFC_KEY, mac_input(message, 7, payload, fv))[:bits // 8]
    where = data.draw(st.sampled_from(["tag", "freshness"] + (["payload"] if payload else [])))
    if where == "tag":
        assert not auth.verify(message, payload, fv, flip(tag, data.draw(st.integers(0, bits - 1))))
    elif where == "freshness":
        assert not auth.verify(message, payload, fv ^ (1 << data.draw(st.integers(0, 63))), tag)
    else:
        assert not auth.verify(message, flip(payload, data.draw(st.integers(0, 8 * len(payload) - 1))), fv, tag)


def test_authenticator_repr_shows_no_key():
    auth = rfc_authenticator()
    for text in (repr(auth), str(auth), f"{auth}"):
        assert RFC_KEY.hex() not in text.lower()
        assert "node=0" in text
    with pytest.raises(TypeError):
        Authenticator(RFC_KEY)                                                 # bare bytes: no
