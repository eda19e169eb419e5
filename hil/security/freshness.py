"""Freshness values: 64 bits, epoch (high 32) and counter (low 32), never reused under one key.

**Sender** (`Sender.start(state_file)`, the host for host_to_drive). At each start it raises the
epoch kept in a small state file beside the key (`epoch_file`), under a lock and written with
fsync before the first value goes out, then counts from 0: values are
epoch << 32 | 0, | 1, ... The first start makes epoch 1, so 0 is never sent. `next()` raises
CounterExhausted instead of issuing counter 2^32 (which would be the next epoch's first value);
a restart raises the epoch and goes on. Epoch 2^32 - 1 used up is the key's end (EpochExhausted:
make new keys).

**Receiver** (`Receiver`, the drive for host_to_drive). It keeps L, the last value it accepted
(0 when it has accepted none), and with a state file (`accepted_file`, standing for a drive's
non-volatile memory) writes L atomically (tmp + os.replace) at every acceptance, before
`accept` returns, so that a drive that restarts takes L back from it. A frame carries either:
- the low K bits of the value (K = 24 on classic CAN): the receiver rebuilds V, the smallest
  value above L whose low K bits are the ones received, and refuses it (JUMP) when V - L is over
  the window (default 2^16, configurable; with a window of 2^K or more every V passes and the
  MAC alone decides). V - L is 1 to 2^K by construction: a loss of up to 2^K - 1 frames
  rebuilds right. After a loss of 2^K frames or more the rebuild is wrong and the MAC fails
  until the next sync.
- the full 64-bit value (a sync frame on classic CAN; every frame on CAN FD, where K = 64):
  V is the value itself, refused (REPLAY) at or below L, and never limited by the window.
Only V that passes is MAC-checked, and only V whose MAC verifies is accepted (L = V): a frame
that fails never moves L. A replayed classic frame rebuilds to a value above L that its tag
(made over the old value) does not match: the MAC refuses it, or the window first when its
rebuilt jump is over the window. A replayed full value is refused as REPLAY.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Callable
from pathlib import Path

from hil.security.files import SecurityFileError, atomic_write

EPOCH_BITS = COUNTER_BITS = 32
EPOCH_MAX = COUNTER_MAX = (1 << 32) - 1
VALUE_MAX = (1 << 64) - 1
LOW_BITS_CLASSIC = 24
FULL_BITS = 64
DEFAULT_WINDOW = 1 << 16

REPLAY = "replay"        # a full value at or below the last accepted one
JUMP = "jump"            # a rebuilt value beyond the window (or beyond 2^64 - 1)
MAC = "mac"              # passed freshness, failed the MAC (Receiver.receive)


class FreshnessError(RuntimeError):
    """The sender cannot issue a value without reusing one (RuntimeError: the CLI prints it)."""


class CounterExhausted(FreshnessError):
    pass


class EpochExhausted(FreshnessError):
    pass


class FreshnessStateError(SecurityFileError):
    """A state file that cannot be read back: never taken as 'nothing accepted yet'."""


def compose(epoch: int, counter: int) -> int:
    if not 0 <= epoch <= EPOCH_MAX or not 0 <= counter <= COUNTER_MAX:
        raise ValueError(f"epoch {epoch}, counter {counter}: each is 32 bits")
    return epoch << COUNTER_BITS | counter


def split(value: int) -> tuple[int, int]:
    """(epoch, counter) of a freshness value."""
    return value >> COUNTER_BITS, value & COUNTER_MAX


def low_bits(value: int, k: int) -> int:
    """The low k bits of a value: what a frame carries on classic CAN (k = 24)."""
    return value & ((1 << k) - 1)


def epoch_file(key_file: str | os.PathLike, direction: str, node: int) -> Path:
    """Where a sender keeps the epoch of one key: beside the key file."""
    return Path(f"{key_file}.{direction}.{node}.epoch")


def accepted_file(key_file: str | os.PathLike, direction: str, node: int) -> Path:
    """Where a receiver keeps the last value it accepted under one key: beside the key file."""
    return Path(f"{key_file}.{direction}.{node}.accepted")


def _read_state(path: Path, field: str) -> int | None:
    """The integer `field` of a state file, None when the file does not exist."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise FreshnessStateError(f"freshness state {path}: cannot read it ({e.strerror})") from None
    try:
        value = json.loads(raw)[field]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError):
        raise FreshnessStateError(f"freshness state {path}: not a state file with {field!r}; "
                                  f"it is never reset on its own (delete it only with new keys)") from None
    if not isinstance(value, int) or isinstance(value, bool) or not 0 <= value <= VALUE_MAX:
        raise FreshnessStateError(f"freshness state {path}: {field} is not a 64-bit unsigned integer")
    return value


def _write_state(path: Path, doc: dict, fsync: bool) -> None:
    atomic_write(path, (json.dumps(doc) + "\n").encode(), mode=0o600, fsync=fsync)


class Sender:
    """The freshness values of one sender under one key. Make it with `start`."""

    def __init__(self, epoch: int, counter: int = 0):
        if not 1 <= epoch <= EPOCH_MAX or not 0 <= counter <= COUNTER_MAX + 1:
            raise ValueError(f"epoch {epoch} (1..2^32-1), counter {counter}")
        self.epoch = epoch
        self.counter = counter          # the next one to issue

    @classmethod
    def start(cls, state_file: str | os.PathLike) -> Sender:
        """Raise the epoch in `state_file` (created at epoch 1), durably, and count from 0 in it.
        Two starts at once each get their own epoch (the file is locked while raised)."""
        path = Path(state_file)
        lock = os.open(path.with_name(path.name + ".lock"), os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(lock, fcntl.LOCK_EX)
            epoch = (_read_state(path, "epoch") or 0) + 1
            if epoch > EPOCH_MAX:
                raise EpochExhausted(f"freshness state {path}: all 2^32 epochs of this key are used; "
                                     f"make new keys (hil keys new) and start again")
            _write_state(path, {"epoch": epoch}, fsync=True)
        finally:
            os.close(lock)                  # closing the descriptor releases the lock
        return cls(epoch)

    @property
    def remaining(self) -> int:
        """Values left in this epoch."""
        return COUNTER_MAX + 1 - self.counter

    def next(self) -> int:
        """The next value: never one issued before under this key."""
        if self.counter > COUNTER_MAX:
            raise CounterExhausted(f"freshness counter of epoch {self.epoch} used up (2^32 values): "
                                   f"stopping before it wraps; restart to raise the epoch to {self.epoch + 1}")
        value = self.epoch << COUNTER_BITS | self.counter
        self.counter += 1
        return value

    def __repr__(self) -> str:
        return f"Sender(epoch={self.epoch}, counter={self.counter})"


class Receiver:
    """Rebuilds and checks received freshness values against the last one accepted (module doc)."""

    def __init__(self, low_bits: int = LOW_BITS_CLASSIC, window: int = DEFAULT_WINDOW, last: int = 0,
                 state_file: str | os.PathLike | None = None, fsync: bool = False):
        if not 1 <= low_bits <= FULL_BITS:
            raise ValueError(f"low_bits {low_bits}: 1..64")
        if not isinstance(window, int) or window < 1:
            raise ValueError(f"freshness window {window!r}: a positive integer")
        if not 0 <= last <= VALUE_MAX:
            raise ValueError(f"last accepted value {last}: not 64-bit")
        self.low_bits = low_bits
        self.window = window
        self.last = last
        self.state_file = Path(state_file) if state_file is not None else None
        self.fsync = fsync
        self._mask = (1 << low_bits) - 1

    @classmethod
    def restore(cls, state_file: str | os.PathLike, low_bits: int = LOW_BITS_CLASSIC,
                window: int = DEFAULT_WINDOW, fsync: bool = False) -> Receiver:
        """The receiver of a drive that starts: L from its state file (0 when there is none yet)."""
        last = _read_state(Path(state_file), "last_accepted")
        return cls(low_bits, window, last or 0, state_file, fsync)

    def check(self, received: int, *, full: bool = False) -> tuple[int, str | None]:
        """(V, None) for a value that may be MAC-checked, (V, REPLAY | JUMP) for one refused.
        `received` is the frame's low `low_bits` bits, or the whole value when full=True (a
        sync) or low_bits == 64. Changes nothing: `accept(V)` after the MAC verifies."""
        last = self.last
        if full or self.low_bits == FULL_BITS:
            if not 0 <= received <= VALUE_MAX:
                raise ValueError(f"full freshness value {received}: not 64-bit")
            return received, (REPLAY if received <= last else None)
        if not 0 <= received <= self._mask:
            raise ValueError(f"received freshness bits {received}: more than {self.low_bits} bits")
        value = (last & ~self._mask) | received
        if value <= last:
            value += self._mask + 1
        if value > VALUE_MAX or value - last > self.window:
            return value, JUMP
        return value, None

    def accept(self, value: int) -> None:
        """Take `value` as the last accepted (after its MAC verified), persisted first."""
        if not self.last < value <= VALUE_MAX:
            raise ValueError(f"freshness value {value} is not above the last accepted {self.last}")
        if self.state_file is not None:
            epoch, counter = split(value)
            _write_state(self.state_file, {"last_accepted": value, "epoch": epoch, "counter": counter},
                         self.fsync)
        self.last = value

    def receive(self, received: int, verify: Callable[[int], bool], *, full: bool = False) -> str | None:
        """Check, MAC-verify (`verify(V)`, e.g. a partial of Authenticator.verify) and accept one
        frame's value: None when accepted, else why not (REPLAY, JUMP or MAC)."""
        value, why = self.check(received, full=full)
        if why is not None:
            return why
        if not verify(value):
            return MAC
        self.accept(value)
        return None

    def __repr__(self) -> str:
        return f"Receiver(low_bits={self.low_bits}, window={self.window}, last={self.last:#x})"
