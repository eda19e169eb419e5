"""The hot path's packers (hil.protocol.packers) against cantools, the oracle: for random values of
every signal of every message of drive-0.5.dbc and of drive-0.6.dbc's own messages (0.6's standard
ones; its extensions are 0.5's, only Bench_Drive's id differs) (every multiplexer value, the CAN FD messages), the
same payload bytes, the same decoded values and types, the same refusals; and the capture
window's numba row packer against cantools' encode of each row."""

from __future__ import annotations

import math
import subprocess
import sys
import zlib

import cantools
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.protocol import codec as P
from hil.protocol.packers import PackError

FRAMES = 10_000           # random frames per message, each way
DB = P.database()
DB06 = P.database("odrive-0.6")
EXTENSIONS = {"Bench_Host", "Bench_Drive"} | {m.name for m in DB06.messages if m.is_extended_frame}
MESSAGES = [("odrive-0.5", m.name) for m in DB.messages] + [
    ("odrive-0.6", m.name) for m in DB06.messages if m.name not in EXTENSIONS]


def _mux_values(m) -> list:
    mux = next((s for s in m.signals if s.is_multiplexer), None)
    if mux is None:
        return [None]
    return sorted({k for s in m.signals for k in (s.multiplexer_ids or ())})


def _signals(m, mux_value):
    return [s for s in m.signals if s.multiplexer_ids is None or mux_value in s.multiplexer_ids]


def _random_value(s, rng: np.random.Generator, out_of_range: bool):
    """A value of signal s: on its grid, off its grid (rounding), at its ends, or beyond them."""
    if s.is_multiplexer:
        raise AssertionError("the multiplexer is set by the caller")
    if s.is_float:
        if out_of_range and s.maximum is not None:
            return float(s.maximum) * (1.0 + rng.uniform(0.01, 1.0)) * rng.choice([-1.0, 1.0])
        kind = rng.integers(6)
        if kind == 0:
            return float(rng.choice([0.0, -0.0, 1.0, -1.0, 1e-40, -1e-40, 3.0e38, -3.0e38]))
        if kind == 1 and s.length == 64:
            return float(rng.standard_normal() * 10.0 ** rng.integers(-300, 300))
        if kind == 2:
            return float(np.float32(rng.standard_normal() * 10.0 ** rng.integers(-30, 30)))
        return float(rng.standard_normal() * 10.0 ** rng.integers(-6, 6))
    lo_raw = -(1 << (s.length - 1)) if s.is_signed else 0
    hi_raw = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
    lo = s.minimum if s.minimum is not None else lo_raw * s.scale + s.offset
    hi = s.maximum if s.maximum is not None else hi_raw * s.scale + s.offset
    if out_of_range:
        step = abs(s.scale)
        return float(hi + step * rng.uniform(0.01, 100.0)) if rng.random() < 0.5 else \
            float(lo - step * rng.uniform(0.01, 100.0))
    kind = rng.integers(5)
    if kind == 0:
        return float(rng.choice([lo, hi]))
    raw_lo = math.ceil((lo - s.offset) / s.scale - 1e-9) if s.scale > 0 else lo_raw
    raw_hi = math.floor((hi - s.offset) / s.scale + 1e-9) if s.scale > 0 else hi_raw
    raw = int(rng.integers(raw_lo, raw_hi + 1))
    if kind == 1 and isinstance(s.scale, int) and isinstance(s.offset, int):
        return raw * s.scale + s.offset          # an int, as a caller passes a counter
    v = raw * s.scale + s.offset
    if kind == 2:
        v += s.scale * rng.uniform(-0.5, 0.5)    # between grid points: rounding
    return float(min(max(v, lo), hi))


def _same(a: dict, b: dict) -> bool:
    if a.keys() != b.keys():
        return False
    for k in a:
        x, y = a[k], b[k]
        if type(x) is not type(y):
            return False
        if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True


@pytest.mark.parametrize("protocol,name", MESSAGES)
def test_encode_equals_cantools_for_random_values(protocol, name):
    m = P.database(protocol).get_message_by_name(name)
    packer = P.layout(name, protocol).packer
    rng = np.random.default_rng(zlib.crc32((protocol + name).encode()))
    mux_name = next((s.name for s in m.signals if s.is_multiplexer), None)
    refused = 0
    for _ in range(FRAMES):
        mux = rng.choice(_mux_values(m))
        sig = _signals(m, mux)
        wrong = [s for s in sig if not s.is_multiplexer]
        bad = wrong[rng.integers(len(wrong))].name if wrong and rng.random() < 0.05 else None
        values = {} if mux_name is None else {mux_name: int(mux)}
        for s in sig:
            if not s.is_multiplexer:
                values[s.name] = _random_value(s, rng, out_of_range=s.name == bad)
        try:
            want = m.encode(values, strict=True) if m.signals else b""
        except (cantools.database.EncodeError, ValueError, OverflowError):
            want = None
        try:
            got = packer.encode(values) if m.signals else b""
        except PackError:
            got = None
        assert got == want, (name, values, got, want)
        refused += want is None
    if any(s.minimum is not None for s in m.signals if not s.is_multiplexer):
        assert 0 < refused < FRAMES * 0.2, refused      # the refusals were exercised, and rare


@pytest.mark.parametrize("protocol,name", [(p, n) for p, n in MESSAGES if P.database(p).get_message_by_name(n).length])
def test_decode_equals_cantools_for_random_payloads(protocol, name):
    m = P.database(protocol).get_message_by_name(name)
    packer = P.layout(name, protocol).packer
    rng = np.random.default_rng(zlib.crc32((protocol + name).encode()) + 1)
    decoded = 0
    for _ in range(FRAMES):
        data = rng.integers(0, 256, m.length, dtype=np.uint8).tobytes()
        mux = next((s for s in m.signals if s.is_multiplexer), None)
        if mux is not None and rng.random() < 0.8:    # mostly a defined multiplexer value
            word = int.from_bytes(data, "little") & ~(((1 << mux.length) - 1) << mux.start)
            data = (word | int(rng.choice(_mux_values(m))) << mux.start).to_bytes(m.length, "little")
        try:
            want = m.decode(data, decode_choices=False)
        except cantools.database.DecodeError:
            want = None
        try:
            got = packer.decode(data)
        except PackError:
            got = None
        assert (got is None and want is None) or _same(got, want), (name, data.hex(), got, want)
        decoded += want is not None
    assert decoded > FRAMES // 2


FD_MESSAGES = [(p, n) for p, n in MESSAGES if P.database(p).get_message_by_name(n).length > 8]


@pytest.mark.parametrize("protocol,name", FD_MESSAGES)
def test_an_fd_message_decodes_in_one_call_to_the_per_signal_values(protocol, name):
    """A CAN FD message (tens of signals) decodes and encodes through its field table, one numba
    call a frame: the values are those of the per-signal decoders, bit for bit and of the same
    type, and the payload that of the per-signal encoders (cantools' agreement: the tests above)."""
    packer = P.layout(name, protocol).packer
    assert packer._fast is not None
    rng = np.random.default_rng(zlib.crc32((protocol + name).encode()) + 2)
    packed = 0
    for _ in range(2000):
        data = rng.integers(0, 256, packer.length, dtype=np.uint8).tobytes()
        word = int.from_bytes(data, "little")
        mux = None if packer.mux is None else packer._mux_decode(word)
        if mux is not None and mux not in packer._by_mux:
            continue
        sel = packer._common if packer.mux is None else packer._by_mux[mux]
        values = packer.decode(data)
        assert _same(values, {n: dec(word) for n, _enc, dec in sel}), (name, data.hex())
        try:   # and back: the table packs what the per-signal encoders pack (what they refuse, it leaves to them)
            want = sum(enc(values[n]) for n, enc, _dec in sel).to_bytes(packer.length, "little")
        except PackError:
            want = None
        got = packer._fast[mux].encode(values, packer.length)
        assert got == want or (got is None and any(packer.fields[n].choices for n in values)), (name, data.hex())
        packed += got is not None
    assert packed > 100


def test_encode_refuses_missing_extra_and_undefined_mux_like_cantools():
    packer, m = P.layout("Bench_Host").packer, DB.get_message_by_name("Bench_Host")
    for values in ({"Host_Mux": 1}, {"Host_Mux": 1, "Gains_Seq": 3, "Host_Counter": 1}, {"Host_Mux": 7, "Gains_Seq": 3},
                   {"Gains_Seq": 3}):
        with pytest.raises(cantools.database.EncodeError):
            m.encode(values, strict=True)
        with pytest.raises(PackError):
            packer.encode(values)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.3, 0.3), st.floats(-260, 260), st.floats(-170, 170), st.floats(-170, 170),
                          st.floats(-300, 300)), min_size=1, max_size=P.MAX_CLASSIC_SAMPLES))
def test_window_rows_equal_cantools_rows_including_clipping(rows):
    """The numba row packer of the capture window against cantools' encode of each clipped row, and
    the window's clip flags against the values that left their ranges."""
    m = DB.get_message_by_name("Bench_Drive")
    a = np.array(rows, dtype=np.float64)
    n1 = a.shape[0]
    states = np.zeros((n1, 5))
    states[:, 0] = a[:, 0] + 1.0        # theta; Theta_Rel = theta - theta_end
    states[-1, 0] = 1.0
    states[:, 1:4] = a[:, 1:4]
    frames = P.window_frames(P.Codec(0), 7, 1234, states, a[:-1, 4], exact=False)
    names = ("Theta_Rel", "Speed", "Ia", "Ib", "Voltage")
    flags = 0
    volts = np.append(a[:-1, 4], 0.0)
    for k in range(n1):
        row = {"Theta_Rel": states[k, 0] - 1.0, "Speed": states[k, 1], "Ia": states[k, 2], "Ib": states[k, 3],
               "Voltage": volts[k]}
        for j, n in enumerate(names):
            lo, hi = P.signal_range("Bench_Drive", n)
            if not lo <= row[n] <= hi:
                flags |= (1, 2, 4, 4, 8)[j]
                row[n] = min(max(row[n], lo), hi)
        assert bytes(frames[1 + k].data) == m.encode({"Drive_Mux": k, **row}, strict=True)
    header = m.decode(bytes(frames[0].data), decode_choices=False)
    assert header["Clip_Flags"] == flags and header["N_Samples"] == n1


def test_row_packer_refuses_unclipped_values_and_undefined_mux():
    rows = P._sample_rows()
    with pytest.raises(PackError, match="Speed"):
        rows.pack(np.array([0]), np.array([[0.0, 300.0, 0.0, 0.0, 0.0]]))
    with pytest.raises(PackError, match="multiplexer value 11"):
        rows.pack(np.array([11]), np.zeros((1, 5)))


def test_a_codec_warms_its_fd_kernels_before_the_first_frame():
    """Codec.warm (a real-time side calls it before its first window) loads both FD kernels, whose
    first call would otherwise fall in the first answer (tens of ms: hil.host.allowance then
    raised the allowance to its cap, and 17 % of six axes' gains took effect late)."""
    code = ("from hil.protocol import codec as P, packers as K; "
            "before = [bool(f.signatures) for f in (K._unpack_fields, K._pack_fields)]; "
            "P.Codec(1).warm(); print(before, [bool(f.signatures) for f in (K._unpack_fields, K._pack_fields)])")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("] [") == ["[False, False", "True, True]\n"]
