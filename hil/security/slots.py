"""A receiver's last accepted freshness value kept in two slots of a small file, written in place.

What a drive does with its EEPROM or flash: no file is created or renamed per value. The file
holds two 32-byte slots, 512 bytes apart (different disk sectors, so that a write torn by a
power cut spoils one slot at most):

    offset  size  field
    0       4     magic b"hfs1"
    4       8     key fingerprint (its first 8 bytes): the key this value belongs to
    12      8     generation, uint64 little-endian, +1 at each write
    20      8     last accepted freshness value, uint64 little-endian
    28      4     CRC-32 (zlib) of bytes 0-27

Write n goes to slot n % 2 with one `os.pwrite` on a descriptor kept open; the other slot keeps
the previous value whole. A reader takes the valid slot (magic, CRC) with the higher generation.
A slot of zero bytes has never been written. A file with no valid slot and a damaged one is an
error (never a silent "nothing accepted yet"). A value written under another key (its
fingerprint differs: the keys were made again) is not this key's: it reads as 0, as new keys
have accepted nothing, and the next write makes the file this key's.

`pwrite` puts the bytes in the kernel's page cache: they survive the process's death (SIGKILL)
at once, and a power cut only once written back, or at each write with fsync=True
(`os.fdatasync`). benchmarks/bench_cmac.py measures a write against tmp + os.replace.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path

from hil.security.files import SecurityFileError, too_open

MAGIC = b"hfs1"
SLOT_BYTES = 32
SLOT_OFFSETS = (0, 512)
FILE_BYTES = SLOT_OFFSETS[1] + SLOT_BYTES
_SLOT = struct.Struct("<4s8sQQ")     # magic, fingerprint, generation, value (+ CRC-32)
_CRC = struct.Struct("<I")


class SlotStateError(SecurityFileError):
    """A slot file that cannot be read back or written."""


def _parse(raw: bytes) -> tuple[bytes, int, int] | None | bool:
    """(fingerprint, generation, value) of a valid slot, None for an empty one, False for a bad one."""
    if raw == bytes(SLOT_BYTES) or len(raw) < SLOT_BYTES:
        return None if not raw.strip(b"\0") else False
    head, crc = raw[:_SLOT.size], _CRC.unpack(raw[_SLOT.size:SLOT_BYTES])[0]
    magic, fingerprint, generation, value = _SLOT.unpack(head)
    if magic != MAGIC or zlib.crc32(head) != crc:
        return False
    return fingerprint, generation, value


class SlotState:
    """The last accepted value of one key, in a two-slot file (module docstring). `last` is the
    value read back at opening (0: none for this key); `write(v)` persists a new one."""

    def __init__(self, path: str | os.PathLike, fingerprint: str, fsync: bool = False):
        self.path = Path(path)
        self.fingerprint = bytes.fromhex(fingerprint)[:8]
        self.fsync = fsync
        try:
            self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o600)
        except OSError as e:
            raise SlotStateError(f"freshness state {self.path}: cannot open it ({e.strerror})") from None
        try:
            st = os.fstat(self._fd)
            problem = too_open(st.st_mode)
            if problem:
                raise SlotStateError(f"freshness state {self.path} is {problem}; chmod 600 {self.path}")
            self.generation, self.last = self._read()
        except BaseException:
            os.close(self._fd)
            raise

    def _read(self) -> tuple[int, int]:
        slots = [_parse(os.pread(self._fd, SLOT_BYTES, off)) for off in SLOT_OFFSETS]
        if any(s is False for s in slots) and not any(s for s in slots):
            raise SlotStateError(f"freshness state {self.path}: no valid slot (damaged?); it is never reset on "
                                 f"its own: delete it only with new keys")
        valid = [s for s in slots if s]
        if not valid:
            return 0, 0
        fingerprint, generation, value = max(valid, key=lambda s: s[1])
        return generation, (value if fingerprint == self.fingerprint else 0)

    def write(self, value: int) -> None:
        """Persist `value` as the last accepted one (into the older slot)."""
        generation = self.generation + 1
        head = _SLOT.pack(MAGIC, self.fingerprint, generation, value)
        slot = head + _CRC.pack(zlib.crc32(head))
        try:
            if os.pwrite(self._fd, slot, SLOT_OFFSETS[generation % 2]) != SLOT_BYTES:
                raise OSError(0, "short write")
            if self.fsync:
                os.fdatasync(self._fd)
        except OSError as e:
            raise SlotStateError(f"freshness state {self.path}: cannot write it ({e.strerror})") from None
        self.generation, self.last = generation, value

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __repr__(self) -> str:
        return f"SlotState(path={str(self.path)!r}, generation={self.generation}, last={self.last:#x})"
