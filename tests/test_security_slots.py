"""The drive's last accepted freshness value in two slots written in place (hil.security.slots):
read back as written, a torn or damaged slot leaves the other, both damaged is an error, another
key's value is not this key's, a file others may read is refused, and a process SIGKILLed while
it writes as fast as it can leaves a value at or above every one it reported."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.security.slots import FILE_BYTES, SLOT_BYTES, SLOT_OFFSETS, SlotState, SlotStateError

FP = "00112233445566778899aabbccddeeff"
OTHER = "ffeeddccbbaa99887766554433221100"
ROOT = Path(__file__).resolve().parents[1]


def test_a_new_file_holds_nothing_and_values_read_back(tmp_path):
    path = tmp_path / "s.slots"
    s = SlotState(path, FP)
    assert s.last == 0 and s.generation == 0
    assert oct(path.stat().st_mode & 0o777) == "0o600"
    for v in (5, 6, 1 << 40, (1 << 64) - 1):
        s.write(v)
        s.close()
        s = SlotState(path, FP)
        assert s.last == v
    assert path.stat().st_size == FILE_BYTES
    s.close()


def test_each_write_goes_to_the_older_slot(tmp_path):
    path = tmp_path / "s.slots"
    s = SlotState(path, FP)
    s.write(10)          # generation 1: slot 1
    s.write(11)          # generation 2: slot 0
    s.close()
    raw = path.read_bytes()
    assert int.from_bytes(raw[SLOT_OFFSETS[0] + 20:SLOT_OFFSETS[0] + 28], "little") == 11
    assert int.from_bytes(raw[SLOT_OFFSETS[1] + 20:SLOT_OFFSETS[1] + 28], "little") == 10


@pytest.mark.parametrize("slot", [0, 1])
def test_a_damaged_slot_leaves_the_other(tmp_path, slot):
    path = tmp_path / "s.slots"
    s = SlotState(path, FP)
    s.write(100)         # slot 1
    s.write(101)         # slot 0
    s.close()
    raw = bytearray(path.read_bytes())
    raw[SLOT_OFFSETS[slot] + 21] ^= 0x01     # a torn write: the CRC no longer matches
    path.write_bytes(bytes(raw))
    s = SlotState(path, FP)
    assert s.last == (100 if slot == 0 else 101)   # the newest valid slot
    s.write(102)
    s.close()
    assert SlotState(path, FP).last == 102


def test_both_slots_damaged_is_an_error_never_zero(tmp_path):
    path = tmp_path / "s.slots"
    s = SlotState(path, FP)
    s.write(7)
    s.write(8)
    s.close()
    raw = bytearray(path.read_bytes())
    for off in SLOT_OFFSETS:
        raw[off] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(SlotStateError, match="no valid slot"):
        SlotState(path, FP)


def test_another_keys_value_reads_as_nothing(tmp_path):
    path = tmp_path / "s.slots"
    s = SlotState(path, OTHER)
    s.write(1 << 33)
    s.close()
    s = SlotState(path, FP)        # new keys: nothing accepted under them yet
    assert s.last == 0
    s.write(3)
    s.close()
    assert SlotState(path, FP).last == 3 and SlotState(path, OTHER).last == 0


def test_a_file_others_may_read_is_refused(tmp_path):
    path = tmp_path / "s.slots"
    SlotState(path, FP).close()
    os.chmod(path, 0o644)
    with pytest.raises(SlotStateError, match="readable by others"):
        SlotState(path, FP)


def test_short_garbage_is_damage(tmp_path):
    path = tmp_path / "s.slots"
    path.write_bytes(b"x" * SLOT_BYTES)
    os.chmod(path, 0o600)
    with pytest.raises(SlotStateError):
        SlotState(path, FP)


WRITER = r'''
import sys
from hil.security.slots import SlotState
s = SlotState(sys.argv[1], sys.argv[2])
v = s.last
while True:
    v += 1
    s.write(v)
    if v % 1000 == 0:
        print(v, flush=True)
'''


def test_sigkill_while_writing_leaves_every_reported_value(tmp_path):
    path = tmp_path / "s.slots"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path), FP], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    reported = 0
    try:
        t_end = time.monotonic() + 300
        while reported < 20_000 and time.monotonic() < t_end:
            line = p.stdout.readline()
            if not line:
                break
            reported = int(line)
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
        p.stdout.close()
    assert reported >= 20_000
    assert SlotState(path, FP).last >= reported    # written before it was reported: never lost
