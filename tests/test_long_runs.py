"""A run of any length in bounded memory: percentiles folded into bins past EXACT values, the
host's gains ledger over 16-bit number wraps, the drive's list of applied gains capped."""

from __future__ import annotations

import collections
import uuid

import can
import numpy as np
import pytest

from hil.config import load_bench
from hil.host.axis import KEEP, Host
from hil.protocol import codec as P
from hil.streamstats import EXACT, N_BINS, Percentiles

CONFIG = "configs/bench/lockstep-virtual.yaml"


def test_percentiles_are_numpys_while_exact_then_within_a_tenth_of_a_percent():
    x = np.random.default_rng(7).lognormal(6.0, 0.5, EXACT + 50_000)
    p = Percentiles()
    for v in x[:1000]:
        p.add(float(v))
    assert p.stats() == {"p50": float(np.percentile(x[:1000], 50)), "p99": float(np.percentile(x[:1000], 99)),
                         "max": float(x[:1000].max())}
    for v in x[1000:]:
        p.add(float(v))
    assert p._values.size == 0 and p._bins.size == N_BINS     # folded: memory stops growing
    for q in (50, 99):
        assert p.percentile(q) == pytest.approx(np.percentile(x, q), rel=1e-3)
    assert p.stats()["max"] == x.max() and p.n == x.size


def test_percentiles_merge_and_hold_zeros():
    zeros = Percentiles()
    for _ in range(EXACT + 10):
        zeros.add(0.0)
    assert zeros.stats() == {"p50": 0.0, "p99": 0.0, "max": 0.0}
    a, b = Percentiles(), Percentiles()
    for v in range(100):
        (a if v % 2 else b).add(float(v))
    assert a.merged([b]).stats() == {"p50": 49.5, "p99": float(np.percentile(np.arange(100.0), 99)), "max": 99.0}
    assert Percentiles().stats() == {"p50": 0.0, "p99": 0.0, "max": 0.0}


@pytest.fixture
def host():
    bench = load_bench(CONFIG, [f"bus.channel=ledger-{uuid.uuid4().hex}"])
    with can.Bus(interface="virtual", channel=bench["bus"]["channel"]) as bus:
        yield Host(bench, bus)


def test_the_gains_ledger_counts_every_fate_over_number_wraps_in_bounded_memory(host):
    n = 3 * 65536 + 123          # three wraps of the 16-bit gains numbering
    period, lat = host.period_steps, host.latency_steps
    want = collections.Counter()
    for i in range(n):
        seq, end = i & 0xFFFF, i * period
        host._sent(seq, end, 1.0, 2.0)
        fate = i % 7
        if fate == 0:
            continue                                              # never acknowledged
        if fate == 1:
            host._acked(seq, P.ACK_NOT_RUNNING, end + lat)       # refused
            want["refused"] += 1
            continue
        late = lat + (1 if fate == 2 else 0) + (period + 1 if fate == 3 else 0)
        host._acked(seq, 0, end + late)
        host._acked(seq, 0, end + late)                           # a repeat counts once
        want["late"] += fate in (2, 3)
        want["misses"] += late > period
        assert fate != 3 or late > period
    unacked = sum(1 for i in range(n) if i % 7 == 0)
    s = host.summary()
    assert s["unacked"] == unacked and s["refused"] == want["refused"] and s["late_effects"] == want["late"]
    assert s["deadline_misses"] == want["misses"] + unacked
    assert len(host.result.sent) <= KEEP and len(host.result.acks) <= KEEP and len(host.result.open) <= KEEP
    host._acked(30000, 0, 0)                                     # an ack for gains long forgotten: ignored
    assert host.summary()["deadline_misses"] == s["deadline_misses"]
