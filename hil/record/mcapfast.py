"""A lean MCAP writer for the record's hot path (the MCAP spec, v1: chunked, zstd, indexed).

The `mcap` package's Writer costs about 6 us per message in Python; the recorder writes two
messages per CAN frame while the host serves the bus, so this writer packs each message with one
struct call into the open chunk and leaves indexing to the chunk's end. Files are read back with
the `mcap` package (its CRC-checking stream reader and its seeking reader, which uses the summary
written here) and open in Foxglove. Each finished chunk is flushed to the OS, so a killed writer
loses only its open chunk and the summary; a chunk is closed when it is full or `max_age_s` old
(wall clock), so that loss is bounded in time as well as in size. `hil recover` rebuilds the
summary of a file cut short.
"""

from __future__ import annotations

import struct
import time
import zlib
from typing import IO

import zstandard

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06
OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS, OP_SUMMARY_OFFSET, OP_DATA_END = 0x07, 0x08, 0x0B, 0x0E, 0x0F
OP_METADATA, OP_METADATA_INDEX = 0x0C, 0x0D
_MSG = struct.Struct("<BQHIQQ")   # opcode, length, channel id, sequence, log time, publish time


def _s(text: str) -> bytes:
    b = text.encode()
    return struct.pack("<I", len(b)) + b


def _rec(op: int, body: bytes) -> bytes:
    return struct.pack("<BQ", op, len(body)) + body


class FastWriter:
    """Same calls as mcap.writer.Writer for what the recorder uses."""

    def __init__(self, f: IO[bytes], chunk_size: int = 16 * 1024, level: int = 1, max_age_s: float = 0.25):
        """chunk_size (bytes) and max_age_s (s of wall clock since its first message): when a chunk closes."""
        self._f = f
        self._chunk_size = chunk_size
        self._max_age_s = max_age_s
        self._opened = 0.0          # time.monotonic() of the open chunk's first message
        self._zstd = zstandard.ZstdCompressor(level=level)
        self._schemas: list[bytes] = []
        self._channels: list[bytes] = []
        self._buf = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = {}
        self._t0 = self._t1 = None
        self._chunk_indexes: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._metadata_indexes: list[bytes] = []
        self._n = 0
        self._t_first = self._t_last = None

    def start(self, profile: str = "", library: str = "hil-bench") -> None:
        self._f.write(MAGIC + _rec(OP_HEADER, _s(profile) + _s(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        sid = len(self._schemas) + 1
        rec = _rec(OP_SCHEMA, struct.pack("<H", sid) + _s(name) + _s(encoding) + struct.pack("<I", len(data)) + data)
        self._schemas.append(rec)
        self._f.write(rec)
        return sid

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        cid = len(self._channels) + 1
        rec = _rec(OP_CHANNEL, struct.pack("<HH", cid, schema_id) + _s(topic) + _s(message_encoding)
                   + struct.pack("<I", 0))
        self._channels.append(rec)
        self._f.write(rec)
        self._counts[cid] = 0
        return cid

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """A Metadata record (name, string map) in the data section, indexed in the summary."""
        pairs = b"".join(_s(k) + _s(v) for k, v in data.items())
        rec = _rec(OP_METADATA, _s(name) + struct.pack("<I", len(pairs)) + pairs)
        start = self._f.tell()
        self._f.write(rec)
        self._metadata_indexes.append(_rec(OP_METADATA_INDEX, struct.pack("<QQ", start, len(rec)) + _s(name)))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        buf = self._buf
        if not buf:
            self._opened = time.monotonic()
        self._index.setdefault(channel_id, []).append((log_time, len(buf)))
        buf += _MSG.pack(OP_MESSAGE, 22 + len(data), channel_id, sequence & 0xFFFFFFFF, log_time, publish_time)
        buf += data
        self._counts[channel_id] += 1
        self._n += 1
        if self._t0 is None or log_time < self._t0:
            self._t0 = log_time
        if self._t1 is None or log_time > self._t1:
            self._t1 = log_time
        if len(buf) >= self._chunk_size or self.chunk_age_s() >= self._max_age_s:
            self.flush_chunk()

    def chunk_age_s(self) -> float:
        """Wall-clock age (s) of the open chunk's first message; 0 when no chunk is open."""
        return time.monotonic() - self._opened if self._buf else 0.0

    def flush_chunk(self) -> None:
        if not self._buf:
            return
        records = bytes(self._buf)
        packed = self._zstd.compress(records)
        t0, t1 = self._t0, self._t1
        start = self._f.tell()
        body = struct.pack("<QQQI", t0, t1, len(records), zlib.crc32(records)) + _s("zstd")
        self._f.write(_rec(OP_CHUNK, body + struct.pack("<Q", len(packed)) + packed))
        chunk_len = self._f.tell() - start
        offsets = []
        mi_start = self._f.tell()
        for cid in sorted(self._index):
            entries = sorted(self._index[cid])
            arr = b"".join(struct.pack("<QQ", t, o) for t, o in entries)
            offsets.append((cid, self._f.tell()))
            self._f.write(_rec(OP_MESSAGE_INDEX, struct.pack("<HI", cid, len(arr)) + arr))
        mi_len = self._f.tell() - mi_start
        offs = b"".join(struct.pack("<HQ", c, o) for c, o in offsets)
        self._chunk_indexes.append(_rec(OP_CHUNK_INDEX, struct.pack("<QQQQ", t0, t1, start, chunk_len)
                                        + struct.pack("<I", len(offs)) + offs + struct.pack("<Q", mi_len)
                                        + _s("zstd") + struct.pack("<QQ", len(packed), len(records))))
        self._t_first = t0 if self._t_first is None else min(self._t_first, t0)
        self._t_last = t1 if self._t_last is None else max(self._t_last, t1)
        self._buf = bytearray()
        self._index = {}
        self._t0 = self._t1 = None
        self._f.flush()

    def finish(self) -> None:
        self.flush_chunk()
        self._f.write(_rec(OP_DATA_END, struct.pack("<I", 0)))   # 0: data section CRC not computed
        summary_start = self._f.tell()
        groups = []
        for op, recs in ((OP_SCHEMA, self._schemas), (OP_CHANNEL, self._channels)):
            g = self._f.tell()
            self._f.write(b"".join(recs))
            groups.append((op, g, self._f.tell() - g))
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in sorted(self._counts.items()))
        g = self._f.tell()
        self._f.write(_rec(OP_STATISTICS, struct.pack("<QHIIII", self._n, len(self._schemas), len(self._channels), 0,
                                                      len(self._metadata_indexes), len(self._chunk_indexes))
                           + struct.pack("<QQ", self._t_first or 0, self._t_last or 0)
                           + struct.pack("<I", len(counts)) + counts))
        groups.append((OP_STATISTICS, g, self._f.tell() - g))
        g = self._f.tell()
        self._f.write(b"".join(self._chunk_indexes))
        groups.append((OP_CHUNK_INDEX, g, self._f.tell() - g))
        if self._metadata_indexes:
            g = self._f.tell()
            self._f.write(b"".join(self._metadata_indexes))
            groups.append((OP_METADATA_INDEX, g, self._f.tell() - g))
        offset_start = self._f.tell()
        for op, start, length in groups:
            self._f.write(_rec(OP_SUMMARY_OFFSET, struct.pack("<BQQ", op, start, length)))
        self._f.write(_rec(OP_FOOTER, struct.pack("<QQI", summary_start, offset_start, 0)) + MAGIC)
        self._f.flush()
