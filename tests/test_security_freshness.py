"""hil/security/freshness.py at its edges (issue 25): the low 24 bits wrapping, a loss of 2^24 - 1
frames, a loss beyond the window until the next full-value sync, an epoch raised across a
sender's restart, replays, the receiver's state across a restart (a process SIGKILLed), and a
sender that stops before its counter wraps. Every frame goes through a real MAC."""

from __future__ import annotations

import json
import os
import signal
import stat
import struct
import subprocess
import sys
import threading

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hil.security.freshness import (
    COUNTER_MAX,
    DEFAULT_WINDOW,
    EPOCH_MAX,
    JUMP,
    MAC,
    REPLAY,
    VALUE_MAX,
    CounterExhausted,
    EpochExhausted,
    FreshnessStateError,
    Receiver,
    Sender,
    accepted_file,
    compose,
    epoch_file,
    low_bits,
    split,
)
from hil.security.keys import Key
from hil.security.mac import TAG_BITS_CLASSIC, Authenticator

K = 24
GAINS = 0x01B
AUTH = Authenticator(Key(bytes(range(16)), 0, "host_to_drive"), TAG_BITS_CLASSIC)
HANG_S = 120.0       # a guard against a hung child, never a speed check


def frame(value: int, kp: float = 50.0, ki: float = 200.0, full: bool = False) -> tuple[bytes, int, bytes]:
    """What a classic pair carries: the gains, the low 24 bits (or the full value: a sync), the tag."""
    payload = struct.pack("<ff", kp, ki)
    return payload, value if full else low_bits(value, K), AUTH.tag(GAINS, payload, value)


def deliver(rx: Receiver, f: tuple[bytes, int, bytes], full: bool = False) -> str | None:
    payload, fresh, tag = f
    return rx.receive(fresh, lambda v: AUTH.verify(GAINS, payload, v, tag), full=full)


def synced(tx: Sender, rx: Receiver) -> None:
    """The sync a sender sends at its start: its first value, in full."""
    assert deliver(rx, frame(tx.next(), full=True), full=True) is None


def test_compose_split_low_bits():
    v = compose(0xDEADBEEF, 0x01234567)
    assert v == 0xDEADBEEF_01234567
    assert split(v) == (0xDEADBEEF, 0x01234567)
    assert low_bits(v, 24) == 0x234567
    assert compose(EPOCH_MAX, COUNTER_MAX) == VALUE_MAX
    with pytest.raises(ValueError):
        compose(1 << 32, 0)
    with pytest.raises(ValueError):
        compose(0, 1 << 32)


def test_in_order_frames_are_accepted_after_a_sync():
    """A new receiver (L = 0) is 2^32 below epoch 1: the frames' low bits are a jump until the
    sender's first sync; from it on, every frame in order is accepted."""
    tx, rx = Sender(1), Receiver()
    early = frame(tx.next())
    assert deliver(rx, early) == JUMP and rx.last == 0
    synced(tx, rx)
    for _ in range(100):
        v = tx.next()
        assert deliver(rx, frame(v)) is None
        assert rx.last == v
    assert rx.last == compose(1, 101)


def test_the_low_24_bits_wrap():
    """Counter 0xFFFFFF -> 0x1000000: the frame carries 0xFFFFFF then 0; the receiver rebuilds
    the carry into bit 24. Several wraps in a row, each one frame."""
    tx, rx = Sender(3, counter=0xFFFFFE), Receiver()
    assert deliver(rx, frame(tx.next(), full=True), full=True) is None           # sync at 0xFFFFFE
    for expected in (0xFFFFFF, 0x1000000, 0x1000001):
        v = tx.next()
        assert split(v) == (3, expected)
        assert deliver(rx, frame(v)) is None
        assert rx.last == v
    rx2 = Receiver(window=1 << K, last=compose(3, 0x2FFFFFF))
    assert rx2.check(0)[0] == compose(3, 0x3000000)
    assert rx2.check(0xFFFFFF)[0] == compose(3, 0x3FFFFFF)                       # a whole turn ahead


def test_the_counter_carries_into_the_epoch_bits_on_rebuild():
    """The rebuild is over all 64 bits: a receiver at the top of an epoch's counter rebuilds into
    the next epoch's values (which only a sync would bring in practice)."""
    rx = Receiver(last=compose(4, COUNTER_MAX))
    assert rx.check(0) == (compose(5, 0), None)


def test_a_loss_of_2_24_minus_1_frames_verifies_when_the_window_allows_it():
    tx, rx = Sender(1), Receiver(window=1 << K)
    synced(tx, rx)
    last = rx.last
    tx.counter += (1 << K) - 1                                         # 2^24 - 1 frames lost on the bus
    v = tx.next()
    assert v - last == 1 << K and low_bits(v, K) == low_bits(last, K)  # the same low bits as the last one
    assert deliver(rx, frame(v)) is None
    assert rx.last == v
    assert deliver(rx, frame(tx.next())) is None


def test_the_same_loss_is_a_jump_under_the_default_window():
    tx, rx = Sender(1), Receiver()
    assert rx.window == DEFAULT_WINDOW == 1 << 16
    synced(tx, rx)
    tx.counter += DEFAULT_WINDOW - 1                                   # jump of exactly the window: taken
    assert deliver(rx, frame(tx.next())) is None
    tx.counter += DEFAULT_WINDOW                                       # one more than the window: refused
    assert deliver(rx, frame(tx.next())) == JUMP


@pytest.mark.parametrize("lost", [DEFAULT_WINDOW, 1 << 20, (1 << K) - 1, 1 << K, (1 << K) + 5, 1 << 30])
def test_a_loss_beyond_the_window_is_refused_until_the_next_sync(lost):
    """Past the window (default 2^16) the rebuilt values are refused: as JUMP within 2^24, and
    by the MAC when the loss is 2^24 or more (the rebuild lands a turn short and its low bits
    may then look close). Nothing moves L until a sync brings the full value; after it, the
    sender's frames verify again."""
    tx, rx = Sender(1), Receiver()
    synced(tx, rx)
    before = rx.last
    tx.counter += lost
    for _ in range(5):
        assert deliver(rx, frame(tx.next())) in (JUMP, MAC)
        assert rx.last == before
    sync = tx.next()
    assert deliver(rx, frame(sync, full=True), full=True) is None
    assert rx.last == sync
    for _ in range(3):
        assert deliver(rx, frame(tx.next())) is None


def test_replays_are_refused():
    tx, rx = Sender(1), Receiver()
    synced(tx, rx)
    sent = [frame(tx.next()) for _ in range(10)]
    syncs = []
    for f in sent:
        assert deliver(rx, f) is None
    syncs.append(frame(tx.next(), full=True))
    assert deliver(rx, syncs[0], full=True) is None
    last = rx.last
    for f in sent + sent[::-1]:                                        # again, and out of order
        assert deliver(rx, f) in (JUMP, MAC)
    assert deliver(rx, syncs[0], full=True) == REPLAY                  # a full value at L
    for v in (0, 1, last - 1, last):
        assert rx.check(v, full=True) == (v, REPLAY)
    assert rx.last == last
    # with a window of 2^24 every rebuilt value passes freshness: the MAC alone refuses the replays
    wide = Receiver(window=1 << K, last=last)
    for f in sent:
        assert deliver(wide, f) == MAC
    assert wide.last == last


def test_an_epoch_raised_across_a_sender_restart(tmp_path):
    state = epoch_file(tmp_path / "keys.json", "host_to_drive", 0)
    rx = Receiver()
    host = Sender.start(state)
    assert host.epoch == 1 and json.loads(state.read_text()) == {"epoch": 1}
    assert deliver(rx, frame(host.next(), full=True), full=True) is None
    old = [frame(host.next()) for _ in range(50)]
    for f in old:
        assert deliver(rx, f) is None
    host = Sender.start(state)                                         # the host restarts
    assert host.epoch == 2 and host.counter == 0
    first = [frame(host.next()) for _ in range(3)]
    for f in first:                                                    # epoch 2's values: 2^32 away
        assert deliver(rx, f) == JUMP
    sync = host.next()
    assert split(sync) == (2, 3)
    assert deliver(rx, frame(sync, full=True), full=True) is None      # the sync at its start
    for _ in range(5):
        assert deliver(rx, frame(host.next())) is None
    for f in old:                                                      # epoch 1's frames, replayed
        assert deliver(rx, f) in (JUMP, MAC)
    assert Sender.start(state).epoch == 3
    assert stat.S_IMODE(state.stat().st_mode) == 0o600


def test_concurrent_starts_get_distinct_epochs(tmp_path):
    state = tmp_path / "k.epoch"
    epochs, barrier = [], threading.Barrier(8)

    def start():
        barrier.wait()
        epochs.append(Sender.start(state).epoch)

    threads = [threading.Thread(target=start) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(HANG_S)
    assert sorted(epochs) == list(range(1, 9))


def test_the_sender_stops_before_its_counter_wraps():
    tx = Sender(7, counter=COUNTER_MAX - 1)
    assert tx.remaining == 2
    assert tx.next() == compose(7, COUNTER_MAX - 1)
    assert tx.next() == compose(7, COUNTER_MAX)
    assert tx.remaining == 0
    with pytest.raises(CounterExhausted, match="epoch 7 used up.*restart to raise the epoch to 8"):
        tx.next()
    with pytest.raises(CounterExhausted):                              # and stays stopped
        tx.next()


def test_the_last_epoch_is_the_key_s_end(tmp_path):
    state = tmp_path / "k.epoch"
    state.write_text(json.dumps({"epoch": EPOCH_MAX - 1}))
    assert Sender.start(state).epoch == EPOCH_MAX
    with pytest.raises(EpochExhausted, match="make new keys"):
        Sender.start(state)
    assert json.loads(state.read_text())["epoch"] == EPOCH_MAX


def test_a_bad_epoch_file_is_an_error_not_a_fresh_start(tmp_path):
    state = tmp_path / "k.epoch"
    for text in ("", "{", '{"epoch": "3"}', '{"epoch": -1}', '{"other": 1}', "[1]"):
        state.write_text(text)
        with pytest.raises(FreshnessStateError, match="never reset on its own|not a 64-bit"):
            Sender.start(state)


def test_the_receiver_s_state_survives_a_restart(tmp_path):
    path = accepted_file(tmp_path / "keys.json", "host_to_drive", 0)
    assert path.name == "keys.json.host_to_drive.0.accepted"
    tx = Sender(1)
    rx = Receiver.restore(path)                                        # a new drive: nothing accepted
    assert rx.last == 0 and not path.exists()
    synced(tx, rx)
    sent = [frame(tx.next()) for _ in range(19)]
    for f in sent:
        assert deliver(rx, f) is None
    assert json.loads(path.read_text()) == {"last_accepted": rx.last, "epoch": 1, "counter": 19}
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert sorted(os.listdir(tmp_path)) == [path.name]                 # no temporary file left
    rx = Receiver.restore(path)                                        # the drive restarts
    assert rx.last == compose(1, 19)
    for f in sent:                                                     # replayed after the restart
        assert deliver(rx, f) in (JUMP, MAC)
    assert rx.last == compose(1, 19)
    assert deliver(rx, frame(tx.next())) is None                       # the host's next frame
    path.write_text("garbage")
    with pytest.raises(FreshnessStateError, match="never reset on its own"):
        Receiver.restore(path)


CHILD = """
import sys
from hil.security.freshness import Receiver, compose, low_bits
rx = Receiver.restore(sys.argv[1])
v = rx.last
while True:
    full = not v                                                       # a new drive: a sync first
    v = v + 1 if v else compose(1, 0)
    value, why = rx.check(v if full else low_bits(v, 24), full=full)
    assert why is None and value == v, (why, value, v)
    rx.accept(value)
    print(value, flush=True)
"""


def test_the_receiver_s_state_survives_sigkill(tmp_path):
    """A drive process accepting values as fast as it can, SIGKILLed: every value it reported
    accepted is at or below the L a new process restores, and the file is whole."""
    path = tmp_path / "drive.accepted"
    for _round in range(2):
        before = Receiver.restore(path).last
        child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True)
        try:
            reported = [int(child.stdout.readline()) for _ in range(300)]
        finally:
            child.send_signal(signal.SIGKILL)
            child.wait(HANG_S)
        restored = Receiver.restore(path).last
        assert restored >= reported[-1] > before
        assert reported == list(range(reported[0], reported[0] + 300))


def test_check_changes_nothing_and_accept_only_moves_up():
    rx = Receiver(last=compose(1, 10))
    for _ in range(3):
        assert rx.check(low_bits(compose(1, 11), K)) == (compose(1, 11), None)
    assert rx.last == compose(1, 10)
    assert rx.receive(low_bits(compose(1, 11), K), lambda v: False) == MAC
    assert rx.last == compose(1, 10)                                   # a failed MAC never moves L
    for bad in (compose(1, 10), compose(1, 9), VALUE_MAX + 1):
        with pytest.raises(ValueError):
            rx.accept(bad)
    with pytest.raises(ValueError):
        rx.check(1 << K)                                               # more than the frame's 24 bits


def test_the_top_of_the_value_space_is_a_jump():
    rx = Receiver(window=1 << K, last=VALUE_MAX - 2)
    assert rx.check(low_bits(VALUE_MAX, K)) == (VALUE_MAX, None)
    assert rx.check(low_bits(VALUE_MAX - 2, K))[1] == JUMP             # would be above 2^64 - 1


def test_full_values_on_fd():
    """CAN FD: every frame carries the full 64-bit value; no window, only 'above L'."""
    rx = Receiver(low_bits=64)
    assert rx.check(compose(1, 0)) == (compose(1, 0), None)
    rx.accept(compose(1, 0))
    assert rx.check(compose(9, 12345)) == (compose(9, 12345), None)    # any distance ahead
    assert rx.check(compose(1, 0)) == (compose(1, 0), REPLAY)
    assert rx.check(compose(0, 5)) == (compose(0, 5), REPLAY)


@settings(max_examples=500, deadline=None)
@given(last=st.integers(0, VALUE_MAX - 1), jump=st.integers(1, 1 << K), window=st.integers(1, 1 << 25))
def test_rebuild_is_the_smallest_value_above_last_with_those_bits(last, jump, window):
    value = last + jump
    got, why = Receiver(window=window, last=last).check(low_bits(value, K))
    if value > VALUE_MAX:
        assert why == JUMP
        return
    assert got == value                                                # jump <= 2^24: the true value
    assert low_bits(got, K) == low_bits(value, K) and last < got <= last + (1 << K)
    assert why == (JUMP if jump > window else None)


@settings(max_examples=300, deadline=None)
@given(last=st.integers(0, VALUE_MAX), received=st.integers(0, VALUE_MAX))
def test_a_full_value_is_taken_only_above_last(last, received):
    assert Receiver(last=last).check(received, full=True) == (received, None if received > last else REPLAY)
