"""Rebuild a whole MCAP file (summary, chunk indexes, statistics) from one cut short by a crash.

The top-level records of the input are walked by hand: a record that runs past the end of the
file, or an opcode 0 (a file system's zeros past the cut), ends the walk; a chunk whose CRC or
compression fails is dropped and the walk goes on after it. What was kept is read back with the
`mcap` package's stream reader and written anew with its writer, so any MCAP reader (Foxglove,
the `mcap` CLI, `make_reader`) opens the result. Exit codes as `mcap recover`'s: 0 lossless,
3 some data lost, 1 failed.
"""

from __future__ import annotations

import io
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import zstandard
from mcap.exceptions import McapError
from mcap.reader import StreamReader
from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from hil.record.mcapfast import MAGIC, OP_CHANNEL, OP_CHUNK, OP_FOOTER, OP_HEADER, OP_SCHEMA

OP_ATTACHMENT, OP_METADATA = 0x09, 0x0C
KEPT_OPS = {OP_HEADER, OP_SCHEMA, OP_CHANNEL, 0x05, OP_CHUNK, OP_ATTACHMENT, OP_METADATA}   # 0x05: a message
_REC = struct.Struct("<BQ")


class RecoverError(RuntimeError):
    """The input is not an MCAP file, or nothing in it can be kept."""


@dataclass
class Recovered:
    messages: dict = field(default_factory=dict)   # topic -> messages kept
    chunks_kept: int = 0
    chunks_dropped: list = field(default_factory=list)   # (offset, why) of each chunk dropped
    cut_at: int | None = None        # byte offset of the first record not read whole (None: none)
    cut_why: str = ""
    bytes_dropped: int = 0           # bytes of the input after the cut (zeros not counted)
    footer: bool = False             # the input ended with its footer: it was whole
    size: int = 0

    @property
    def lossless(self) -> bool:
        return not self.chunks_dropped and not self.bytes_dropped

    def as_dict(self) -> dict:
        return {"messages": sum(self.messages.values()), "topics": dict(self.messages),
                "chunks_kept": self.chunks_kept,
                "chunks_dropped": [{"offset": o, "why": w} for o, w in self.chunks_dropped],
                "cut_at": self.cut_at, "cut_why": self.cut_why, "bytes_dropped": self.bytes_dropped,
                "footer": self.footer, "bytes_in": self.size, "lossless": self.lossless}


def _chunk_problem(body: bytes) -> str | None:
    """Why a chunk record's body cannot be read (None: it can)."""
    try:
        _t0, _t1, size, crc = struct.unpack_from("<QQQI", body, 0)
        (n,) = struct.unpack_from("<I", body, 28)
        compression = body[32:32 + n].decode()
        (packed_len,) = struct.unpack_from("<Q", body, 32 + n)
        packed = body[40 + n:40 + n + packed_len]
        if len(packed) != packed_len:
            return "its records are shorter than it says"
        if compression == "zstd":
            records = zstandard.ZstdDecompressor().decompress(packed, max_output_size=size)
        elif compression == "":
            records = packed
        else:
            return f"compression {compression!r} is not supported here"
    except (struct.error, UnicodeDecodeError, zstandard.ZstdError) as e:
        return f"unreadable ({e})"
    if len(records) != size:
        return f"{len(records)} bytes uncompressed, {size} expected"
    if crc and zlib.crc32(records) != crc:
        return "CRC mismatch"
    return None


def scan(data: bytes, rec: Recovered) -> bytes:
    """The input's readable records, as a stream the `mcap` reader takes (magic + records)."""
    if not data.startswith(MAGIC):
        raise RecoverError("not an MCAP file (no MCAP magic at its start)")
    out = bytearray(MAGIC)
    off = len(MAGIC)
    while off < len(data):
        if off + _REC.size > len(data):
            rec.cut_at, rec.cut_why = off, f"a record header cut after {len(data) - off} bytes"
            break
        op, length = _REC.unpack_from(data, off)
        end = off + _REC.size + length
        if op == 0:
            rec.cut_at, rec.cut_why = off, "opcode 0 (zeros past the last record written)"
            break
        if end > len(data):
            rec.cut_at = off
            rec.cut_why = f"record 0x{op:02X} declares {length} bytes, {len(data) - off - _REC.size} are there"
            break
        if op == OP_CHUNK:
            why = _chunk_problem(data[off + _REC.size:end])
            if why is None:
                rec.chunks_kept += 1
            else:
                rec.chunks_dropped.append((off, why))
                off = end
                continue
        if op in KEPT_OPS:
            out += data[off:end]
        off = end
        if op == OP_FOOTER:
            rec.footer = True
            break
    if rec.cut_at is not None:
        rest = data[rec.cut_at:]
        rec.bytes_dropped = len(rest) - rest.count(0) if rest.strip(b"\0") == b"" else len(rest)
    return bytes(out)


def recover(src: str | Path, dst: str | Path) -> Recovered:
    """Write to dst a whole MCAP file with every message of src that can be read."""
    data = Path(src).read_bytes()
    rec = Recovered(size=len(data))
    stream = scan(data, rec)
    schemas: dict[int, int] = {}     # input schema id -> output schema id
    channels: dict[int, int] = {}
    topics: dict[int, str] = {}
    with open(dst, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        started = False
        try:
            for r in StreamReader(io.BytesIO(stream), skip_magic=False, validate_crcs=True).records:
                if not started:
                    w.start(profile="", library="hil-bench recover")
                    started = True
                if isinstance(r, Schema):
                    schemas[r.id] = w.register_schema(name=r.name, encoding=r.encoding, data=r.data)
                elif isinstance(r, Channel):
                    channels[r.id] = w.register_channel(topic=r.topic, message_encoding=r.message_encoding,
                                                        schema_id=schemas.get(r.schema_id, 0), metadata=r.metadata)
                    topics[r.id] = r.topic
                elif isinstance(r, Message) and r.channel_id in channels:
                    w.add_message(channels[r.channel_id], log_time=r.log_time, data=r.data,
                                  publish_time=r.publish_time, sequence=r.sequence)
                    t = topics[r.channel_id]
                    rec.messages[t] = rec.messages.get(t, 0) + 1
                elif isinstance(r, Metadata):
                    w.add_metadata(r.name, r.metadata)
        except (McapError, EOFError, struct.error, zstandard.ZstdError) as e:
            if rec.footer or rec.cut_at is None:   # the walk found no cut, yet the reader stopped
                rec.cut_why = rec.cut_why or f"the mcap reader stopped: {type(e).__name__}: {e}"
        if not started:
            w.start(profile="", library="hil-bench recover")
        w.finish()
    if not rec.messages:
        raise RecoverError("no complete message in the file")
    return rec
