"""Per-message packers built from the loaded DBC: the hot path's encoder and decoder.

cantools stays the loader, the tooling and the test oracle (tests/test_packers.py checks these
packers against `Message.encode` / `Message.decode` for random values of every signal of every
message); what it costs per call (about 40 us to encode an 8-byte frame) is paid here once, when
the DBC loads: each signal becomes a (shift, mask, scale, offset) record, and a frame is one
little-endian integer assembled from them. `RowsPacker` packs many frames of one message (the
capture window) in one numba call, and a CAN FD message's tens of signals are decoded and
encoded by one numba call a frame (`_FieldTable`).

Same semantics as cantools' strict encode and its decode with decode_choices=False: raw =
round((value - offset) / scale) (half to even), a value outside [minimum, maximum] (beyond a
millionth of a step) or a multiplexer value the DBC does not define raises PackError, integer
signals decode to int, scaled ones to float.
"""

from __future__ import annotations

import math
import operator
import struct
from dataclasses import dataclass

import numba as nb
import numpy as np


class PackError(ValueError):
    """A value or a payload the DBC does not admit."""


@dataclass(frozen=True)
class Field:
    """One signal of a message, as the packers need it."""

    name: str
    start: int            # least significant bit, in the payload read as a little-endian integer
    length: int           # bits
    signed: bool
    kind: str             # "int" | "f32" | "f64"
    scale: float
    offset: float
    integral: bool        # decodes to int (integer scale and offset), else float
    minimum: float | None
    maximum: float | None
    choices: frozenset    # raw values a value table names (exempt from the range check)

    @classmethod
    def of(cls, signal) -> Field:
        if signal.byte_order != "little_endian":
            raise NotImplementedError(f"{signal.name}: big-endian signals are not supported by the fast packers")
        kind = "int"
        if signal.is_float:
            kind = {32: "f32", 64: "f64"}.get(signal.length)
            if kind is None:
                raise NotImplementedError(f"{signal.name}: a {signal.length}-bit float")
        conv = signal.conversion
        integral = not signal.is_float and isinstance(conv.scale, int) and isinstance(conv.offset, int)
        choices = frozenset(conv.choices) if getattr(conv, "choices", None) else frozenset()
        return cls(signal.name, signal.start, signal.length, signal.is_signed, kind, conv.scale, conv.offset,
                   integral, signal.minimum, signal.maximum, choices)

    @property
    def mask(self) -> int:
        return (1 << self.length) - 1

    @property
    def raw_limits(self) -> tuple[int, int]:
        """Smallest and largest raw value the field's bits hold."""
        if self.signed:
            return -(1 << (self.length - 1)), (1 << (self.length - 1)) - 1
        return 0, self.mask

    def limits(self) -> tuple[float, float]:
        """Physical values admitted: [minimum, maximum] widened by a millionth of a step (as
        cantools' strict check), -inf / inf where the DBC sets none."""
        tol = abs(self.scale) * 1e-6
        return (-math.inf if self.minimum is None else self.minimum - tol,
                math.inf if self.maximum is None else self.maximum + tol)

    def encoder(self):
        """fn(value) -> the field's bits in place (shifted to `start`); raises PackError."""
        name, start, mask, scale, offset, choices = self.name, self.start, self.mask, self.scale, self.offset, \
            self.choices
        lo, hi = self.limits()
        rlo, rhi = self.raw_limits
        if self.kind == "f32":
            pack, unpack = struct.Struct("<f").pack, struct.Struct("<I").unpack

            def enc(v):
                if v < lo or v > hi:    # (NaN passes, as in cantools: the drive checks finiteness)
                    raise PackError(f"{name}: {v!r} outside [{self.minimum}, {self.maximum}]")
                try:
                    return unpack(pack(v))[0] << start
                except (OverflowError, struct.error):
                    raise PackError(f"{name}: {v!r} is not a float32") from None
            return enc
        if self.kind == "f64":
            pack, unpack = struct.Struct("<d").pack, struct.Struct("<Q").unpack

            def enc(v):
                if v < lo or v > hi:
                    raise PackError(f"{name}: {v!r} outside [{self.minimum}, {self.maximum}]")
                try:
                    return unpack(pack(v))[0] << start
                except struct.error:
                    raise PackError(f"{name}: {v!r} is not a number") from None
            return enc
        unit = scale == 1 and offset == 0

        def enc(v):
            try:
                r = round(v) if unit else round((v - offset) / scale)
            except (TypeError, ValueError, OverflowError):
                raise PackError(f"{name}: {v!r} is not a finite number") from None
            if (v < lo or v > hi) and r not in choices:
                raise PackError(f"{name}: {v!r} outside [{self.minimum}, {self.maximum}]")
            if not rlo <= r <= rhi:
                raise PackError(f"{name}: raw {r} does not fit {self.length} bits")
            return (r & mask) << start
        return enc

    def decoder(self):
        """fn(word) -> the physical value of this field in a payload read as a little-endian integer."""
        start, mask, length, scale, offset = self.start, self.mask, self.length, self.scale, self.offset
        if self.kind in ("f32", "f64"):
            pack, unpack = (struct.Struct("<I").pack, struct.Struct("<f").unpack) if self.kind == "f32" else \
                (struct.Struct("<Q").pack, struct.Struct("<d").unpack)
            return lambda word: unpack(pack((word >> start) & mask))[0]
        sign = 1 << (length - 1) if self.signed else 0
        full = 1 << length
        unit = self.integral and scale == 1 and offset == 0

        def dec(word):
            r = (word >> start) & mask
            if r & sign:
                r -= full
            return r if unit else r * scale + offset
        return dec


class MessagePacker:
    """Encoder and decoder of one DBC message (one level of multiplexing at most)."""

    def __init__(self, message):
        self.name = message.name
        self.length = message.length
        fields = [Field.of(s) for s in message.signals]
        muxes = [s for s in message.signals if s.is_multiplexer]
        if len(muxes) > 1 or any(s.multiplexer_signal not in (None, *(m.name for m in muxes))
                                 for s in message.signals):
            raise NotImplementedError(f"{message.name}: nested multiplexing")
        self.fields = {f.name: f for f in fields}
        self.mux: Field | None = self.fields[muxes[0].name] if muxes else None
        common = [f for f, s in zip(fields, message.signals, strict=True) if s.multiplexer_ids is None]
        by_mux: dict[int, list[Field]] = {}
        for f, s in zip(fields, message.signals, strict=True):
            for k in s.multiplexer_ids or ():
                by_mux.setdefault(k, []).append(f)
        # (name, encoder, decoder) of the signals a frame carries: all of them, or per mux value
        # the common ones and those the value selects
        codecs = {f.name: (f.name, f.encoder(), f.decoder()) for f in fields}
        self._common = tuple(codecs[f.name] for f in common)
        self._by_mux = {k: tuple(codecs[f.name] for f in common + v) for k, v in by_mux.items()}
        self._mux_decode = self.fields[self.mux.name].decoder() if self.mux else None
        # a CAN FD message (tens of signals a frame) decodes and encodes in one numba call: per
        # selection, the signals' names, table and which of them decode to int
        self._fast = None
        if self.length > 8 and all(f.kind != "int" or f.length <= 53 for f in fields):
            self._fast = {k: _FieldTable(tuple(self.fields[c[0]] for c in sel))
                          for k, sel in ([(None, self._common)] if self.mux is None else self._by_mux.items())}

    def warm(self) -> None:
        """Run the FD field tables' numba kernels once (a zero payload, decoded and packed again):
        their first call loads them from numba's cache (about 7 ms each here), which a real-time
        side pays before its first frame, not in it."""
        for table in (self._fast or {}).values():
            table.encode(table.decode(bytes(self.length)), self.length)

    def _selected(self, mux_value) -> tuple:
        try:
            return self._by_mux[mux_value]
        except (KeyError, TypeError):
            raise PackError(f"{self.name}: multiplexer {self.mux.name} = {mux_value!r} is not defined "
                            f"(defined: {sorted(self._by_mux)})") from None

    def signals(self, mux_value=None) -> list[str]:
        """Names of the signals a frame carries (for a multiplexed message: with mux_value)."""
        return [c[0] for c in (self._common if self.mux is None else self._selected(mux_value))]

    def encode(self, values: dict) -> bytes:
        """Payload of the message for `values` (exactly the signals the multiplexer selects)."""
        if self._fast is not None:
            table = self._fast.get(None if self.mux is None else values.get(self.mux.name))
            data = None if table is None else table.encode(values, self.length)
            if data is not None:
                return data
            # (else the signals one by one: they name what is wrong, or pack a value the table leaves to them)
        if self.mux is None:
            sel = self._common
        else:
            if self.mux.name not in values:
                raise PackError(f"{self.name}: the multiplexer {self.mux.name} is missing")
            sel = self._selected(values[self.mux.name])
        word = 0
        try:
            for name, enc, _dec in sel:
                word |= enc(values[name])
        except KeyError as e:
            raise PackError(f"{self.name}: signal {e.args[0]} missing") from None
        if len(values) != len(sel):
            extra = sorted(set(values) - {c[0] for c in sel})
            raise PackError(f"{self.name}: signals {extra} not in this frame")
        return word.to_bytes(self.length, "little")

    def decode(self, data: bytes) -> dict:
        """Signals of a payload of exactly `length` bytes (the caller checks the length)."""
        word = int.from_bytes(data, "little")
        if self._fast is not None:
            table = self._fast.get(None if self.mux is None else self._mux_decode(word))
            if table is None:
                self._selected(self._mux_decode(word))   # (raises: a multiplexer value not defined)
            return table.decode(data)
        sel = self._common if self.mux is None else self._selected(self._mux_decode(word))
        return {name: dec(word) for name, _enc, dec in sel}

    def rows_packer(self, names: tuple[str, ...]) -> RowsPacker:
        """A packer of many frames of this message carrying the signals `names` (and the mux)."""
        return RowsPacker(self, names)


class _FieldTable:
    """The signals of one selection of an FD message, decoded and encoded in one numba call each
    (_unpack_fields, _pack_fields) to the values and bytes of the per-signal code, bit for bit
    (tests/test_packers.py)."""

    _KIND = {"int": 0, "f32": 1, "f64": 2}

    def __init__(self, fields: tuple[Field, ...]):
        self.names = tuple(f.name for f in fields)
        self._bits = np.array([(f.start, f.length, f.signed, self._KIND[f.kind]) for f in fields],
                              dtype=np.int64).reshape(len(fields), 4)
        self._linear = np.array([(f.scale, f.offset) for f in fields], dtype=np.float64).reshape(len(fields), 2)
        self._integral = tuple(i for i, f in enumerate(fields) if f.integral)
        self._out = np.empty(len(fields))
        self._get = operator.itemgetter(*self.names) if len(fields) > 1 else lambda v: (v[self.names[0]],)
        # what a value may be: [minimum, maximum] widened by a millionth of a step, and the raw
        # values its bits hold; a field with a value table (values outside the range allowed) is
        # left to its own encoder
        self._limits = np.array([(*f.limits(), *f.raw_limits) if not f.choices else (np.nan,) * 4
                                 for f in fields], dtype=np.float64).reshape(len(fields), 4)

    def encode(self, values: dict, length: int) -> bytes | None:
        """The payload of exactly these signals' values, or None when one is missing, extra, out of
        range or no number (the per-signal encoders then say which)."""
        if len(values) != len(self.names):
            return None
        try:
            v = np.array(self._get(values))
        except (KeyError, TypeError, ValueError):
            return None
        if v.dtype.kind not in "fiub":   # (a string, None, an object: no number)
            return None
        v = v.astype(np.float64, copy=False)
        buf = np.zeros(length, dtype=np.uint8)
        return buf.tobytes() if _pack_fields(v, self._bits, self._linear, self._limits, buf) else None

    def decode(self, data: bytes) -> dict:
        _unpack_fields(np.frombuffer(data, dtype=np.uint8), self._bits, self._linear, self._out)
        values = self._out.tolist()
        for i in self._integral:
            values[i] = int(values[i])
        return dict(zip(self.names, values, strict=True))


@nb.njit(cache=True)
def _unpack_fields(buf, bits, linear, out):
    """out[i]: the physical value of field i (bits[i] = start bit, length, signed, kind 0 int /
    1 f32 / 2 f64; linear[i] = scale, offset) of a little-endian payload."""
    word = np.zeros(1, dtype=np.uint64)
    f64 = word.view(np.float64)
    f32 = word.view(np.float32)   # (little-endian: f32[0] is the word's low 32 bits)
    for i in range(bits.shape[0]):
        start, n, signed, kind = bits[i, 0], bits[i, 1], bits[i, 2], bits[i, 3]
        first, shift = start >> 3, start & 7
        raw = np.uint64(0)
        for j in range((shift + n + 7) >> 3):
            at = j * 8 - shift
            b = np.uint64(buf[first + j])
            if at < 0:
                raw |= b >> np.uint64(-at)
            elif at < 64:
                raw |= b << np.uint64(at)
        if n < 64:
            raw &= (np.uint64(1) << np.uint64(n)) - np.uint64(1)
        if kind == 0:
            if signed and n < 64 and (raw >> np.uint64(n - 1)) & np.uint64(1):
                v = float(np.int64(raw) - (np.int64(1) << np.int64(n)))
            elif signed:
                v = float(np.int64(raw))
            else:
                v = float(raw)
            out[i] = v * linear[i, 0] + linear[i, 1]
        else:
            word[0] = raw
            out[i] = f32[0] if kind == 1 else f64[0]


@nb.njit(cache=True)
def _pack_fields(values, bits, linear, limits, buf):
    """Each field's bits of values[i] into the little-endian payload buf (zeros); False at the
    first value out of limits[i] (lo, hi, raw lo, raw hi; NaN: not for the table), no number, or
    no float32 (as the per-signal encoders refuse it)."""
    word = np.zeros(1, dtype=np.uint64)
    f64 = word.view(np.float64)
    f32 = word.view(np.float32)
    for i in range(bits.shape[0]):
        start, n, kind = bits[i, 0], bits[i, 1], bits[i, 3]
        v = values[i]
        lo, hi = limits[i, 0], limits[i, 1]
        if np.isnan(lo) or v < lo or v > hi:
            return False
        if kind == 0:
            scale, offset = linear[i, 0], linear[i, 1]
            r = np.rint(v) if scale == 1.0 and offset == 0.0 else np.rint((v - offset) / scale)
            if not np.isfinite(r) or not (limits[i, 2] <= r <= limits[i, 3]):
                return False
            raw = np.uint64(np.int64(r))
        elif kind == 1:
            word[0] = np.uint64(0)
            f32[0] = v
            if np.isinf(f32[0]) and not np.isinf(v):
                return False   # (beyond float32: struct refuses it)
            raw = word[0]
        else:
            f64[0] = v
            raw = word[0]
        if n < 64:
            raw &= (np.uint64(1) << np.uint64(n)) - np.uint64(1)
        first, shift = start >> 3, start & 7
        for j in range((shift + n + 7) >> 3):
            at = j * 8 - shift
            b = raw >> np.uint64(at) if at >= 0 else raw << np.uint64(-at)
            buf[first + j] |= np.uint8(b & np.uint64(0xFF))
    return True


class RowsPacker:
    """Many 8-byte frames of one message in one numba call: the capture window's samples."""

    def __init__(self, packer: MessagePacker, names: tuple[str, ...]):
        if packer.length > 8:
            raise NotImplementedError(f"{packer.name}: rows of at most 8 bytes")
        fields = [packer.fields[n] for n in names]
        for f in fields:
            if f.kind != "int":
                raise NotImplementedError(f"{f.name}: rows of scaled integer signals only")
        self.packer, self.names = packer, names
        self.length = packer.length
        mux = packer.mux
        self._mux_start = mux.start if mux else 0
        # the multiplexer values whose frames carry every signal of `names`
        carry = [k for k, sel in packer._by_mux.items() if set(names) <= {c[0] for c in sel}] if mux else [0]
        if not carry:
            raise ValueError(f"{packer.name}: no multiplexer value carries all of {names}")
        self._mux_ok = np.array(sorted(carry), dtype=np.int64)
        self._start = np.array([f.start for f in fields], dtype=np.uint64)
        self._mask = np.array([f.mask for f in fields], dtype=np.uint64)
        self._scale = np.array([f.scale for f in fields], dtype=np.float64)
        self._offset = np.array([f.offset for f in fields], dtype=np.float64)
        lims = np.array([f.limits() for f in fields], dtype=np.float64).reshape(len(fields), 2)
        self._lo, self._hi = lims[:, 0].copy(), lims[:, 1].copy()
        rl = np.array([f.raw_limits for f in fields], dtype=np.float64).reshape(len(fields), 2)
        self._rlo, self._rhi = rl[:, 0].copy(), rl[:, 1].copy()

    @property
    def params(self) -> tuple:
        """pack_rows' arguments after (mux, values): for a numba caller that packs rows itself."""
        return (self._mux_start, self._mux_ok, self._start, self._mask, self._scale, self._offset,
                self._lo, self._hi, self._rlo, self._rhi)

    def pack(self, mux: np.ndarray, values: np.ndarray) -> list[bytes]:
        """Payloads of rows i: multiplexer mux[i] (int64) and values[i, j] of signal names[j] (float64,
        in range: clip first). A value out of range or a mux value not defined raises PackError."""
        words = np.empty(values.shape[0], dtype=np.uint64)
        bad = pack_rows(np.ascontiguousarray(mux, dtype=np.int64), np.ascontiguousarray(values, dtype=np.float64),
                         *self.params, words)
        if bad >= 0:
            i, j = divmod(int(bad), values.shape[1] + 1)
            if j == values.shape[1]:
                raise PackError(f"{self.packer.name}: multiplexer value {int(mux[i])} does not carry {self.names}")
            f = self.packer.fields[self.names[j]]
            raise PackError(f"{f.name}: {values[i, j]!r} outside [{f.minimum}, {f.maximum}] (row {i})")
        b = words.tobytes()
        n = self.length
        return [b[8 * i:8 * i + n] for i in range(words.shape[0])]


@nb.njit(cache=True)
def pack_rows(mux, values, mux_start, mux_ok, start, mask, scale, offset, lo, hi, rlo, rhi, out):
    """Little-endian frame words of rows of scaled integer signals; -1, or the index
    i * (n_fields + 1) + j of the first bad value (j = n_fields: a bad mux value)."""
    nf = values.shape[1]
    for i in range(values.shape[0]):
        ok = False
        for m in mux_ok:
            if m == mux[i]:
                ok = True
        if not ok:
            return i * (nf + 1) + nf
        w = np.uint64(mux[i]) << np.uint64(mux_start)
        for j in range(nf):
            v = values[i, j]
            if not (lo[j] <= v <= hi[j]):
                return i * (nf + 1) + j
            if scale[j] == 1.0 and offset[j] == 0.0:
                r = np.rint(v)
            else:
                r = np.rint((v - offset[j]) / scale[j])
            if not (rlo[j] <= r <= rhi[j]):
                return i * (nf + 1) + j
            w |= (np.uint64(np.int64(r)) & mask[j]) << start[j]
        out[i] = w
    return -1
