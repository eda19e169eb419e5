"""The real-time protocol, deterministically: the real drive (firmware_sim.drive.Drive, its own
real-time loop) and the real host (hil.host.axis.Host, its CATSCG tuner and its counting) on python-can's
virtual bus, with the host's answers delayed by known numbers of samples.

Nothing here depends on how fast the machine is. The drive runs its real-time loop, which paces
simulated time to the wall clock; but the host runs inside the drive's receive path (DelayLine,
the drive's bus): whenever the drive polls its bus at sample k, the host handles what the drive
has sent so far and answers at once, and its answer to a window is delivered to the drive at the
first poll at or after k + the delay planned for that window. So every outcome is a function of
the samples at which the drive polls, never of the wall clock. The watchdog, which the real-time
drive times on the wall clock, gets a timeout far longer than any run (WATCHDOG_S) and a host
silence is made by setting drive.last_host_wall to a known past value at a known sample.
"""

from __future__ import annotations

import collections
import heapq
import itertools
import time
import uuid
from pathlib import Path

import can
import numpy as np
import pytest

from firmware_sim.drive import Drive
from hil.config import LINK, load_bench
from hil.host.axis import Host
from hil.protocol import codec as P

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs/bench/lockstep-virtual.yaml"
WATCHDOG_S = 600.0    # never reached by a 0.3 s run: the wall clock cannot trip the watchdog here
N_STEPS = 60_000      # 0.3 s of 5 us samples: 60 tuning instants


HOST_HEARTBEAT = {"Host_Mux": P.HOST_HEARTBEAT, "Host_Counter": 0, "Host_State": 1}


def _bench(time_mode: str, *sets: str) -> dict:
    return load_bench(CONFIG, [f"bus.channel=rtp-{uuid.uuid4().hex[:8]}", f"time_mode={time_mode}",
                               "scenario.duration_s=0.3", f"link.watchdog_timeout_s={WATCHDOG_S}", *sets])


class DelayLine(can.BusABC):
    """The drive's bus: a real virtual bus whose frames from the host reach the drive only once the
    drive has simulated up to their due sample. The host is served in the drive's receive path:
    each recv() first lets the host handle every frame the drive has sent, then stamps what the
    host sent in answer to window i with due = now + plan(i) (other host frames: due now).

    plan(i) -> samples (None: the host's answer to window i is lost). silent(k) -> True while the
    host is cut off: every host frame due then is dropped.
    """

    def __init__(self, channel: str, host: Host, plan, silent=lambda k: False, on_tick=None):
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.host, self.plan, self.silent, self.on_tick = host, plan, silent, on_tick
        self.drive: Drive | None = None
        self.queue: list = []     # heap of (due sample, sending order, frame, window index or None)
        self._order = itertools.count()
        self.queued_at: dict[int, int] = {}    # window index -> sample at which the host answered it
        self.released: dict[int, int] = {}     # window index -> sample at which the drive got its answer
        self.dropped: set[int] = set()         # windows whose answer never reached the drive
        super().__init__(channel=channel)

    @property
    def k(self) -> int:
        return 0 if self.drive is None else self.drive.runner.k

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def tick(self) -> None:
        k = self.k
        if self.on_tick is not None:
            self.on_tick(k)
        while (m := self.inner.recv(0.0)) is not None:   # sent by the test itself (start, Clear_Errors)
            self._push(k, m, None)
        res = self.host.result
        while (f := self.host.link.recv(0.0)) is not None:
            n = res.windows
            self.host._on_frame(f)
            window = n if res.windows > n else None
            delay = 0 if window is None else self.plan(window)
            if window is not None:
                self.queued_at[window] = k
            while (m := self.inner.recv(0.0)) is not None:
                if delay is None:
                    self.dropped.add(window)
                else:
                    self._push(k + delay, m, window)

    def _push(self, due: int, m: can.Message, window: int | None) -> None:
        # by due sample, then in sending order: a delayed answer stands for one the host sent late
        heapq.heappush(self.queue, (due, next(self._order), m, window))

    def _recv_internal(self, timeout: float | None):
        self.tick()
        k = self.k
        while self.queue and self.queue[0][0] <= k:
            _due, _n, m, window = heapq.heappop(self.queue)
            if self.silent(k):
                if window is not None:
                    self.dropped.add(window)
                continue
            if window is not None:
                self.released.setdefault(window, k)
            return m, False
        if timeout:
            time.sleep(min(timeout, 1e-3))   # idle before the start: nothing due yet
        return None, False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class Rig:
    """Host, delay line and drive of one run; run() returns the drive's summary."""

    def __init__(self, bench: dict, plan, **line):
        self.bench = bench
        self.host_bus = can.Bus(**bench["bus"])
        self.host = Host(bench, self.host_bus)
        self.line = DelayLine(bench["bus"]["channel"], self.host, plan, **line)
        self.drive = Drive(bench, self.line)
        self.line.drive = self.drive
        self.heartbeats: list[tuple[int, dict]] = []    # (sample, signals) of the drive's heartbeats

        def seen(direction, m, name, signals):
            if direction == "rx" and name == "Heartbeat":
                self.heartbeats.append((self.line.k, dict(signals)))

        self.host.link.on_frame = seen

    def run(self) -> dict:
        try:
            self.host.link.send("Bench_Host", HOST_HEARTBEAT)   # a host speaks the extensions before its start
            self.host.link.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})
            s = self.drive.run(start_timeout_s=60.0)
            self.line.tick()   # the host reads the drive's last frames
        finally:
            self.line.shutdown()
            self.host_bus.shutdown()
        assert s["started"] and s["samples"] == N_STEPS
        return s

    # ---------------------------------------------------------------- views by window index
    def effects(self) -> dict[int, tuple[int, int]]:
        """window index -> (ack result, effect sample) of the gains answering it (gains seq = index)."""
        return dict(self.host.result.acks)

    def ends(self) -> dict[int, int]:
        return {seq: end for seq, (end, *_g) in self.host.result.sent.items()}


def _f32(gains) -> list[float]:
    return [float(np.float32(g)) for g in gains]


# ------------------------------------------------------------------------------------------ on time

def test_early_answers_are_held_for_their_effect_sample_and_real_time_equals_lockstep():
    """Every answer arrives half the modelled latency after its window: the drive holds each set of
    gains and applies it at its window's effect sample exactly, as lockstep does; the runs agree."""
    rt = Rig(_bench("realtime"), plan=lambda i: rt.host.latency_steps // 2)
    s = rt.run()
    d = rt.drive
    schedule = d.schedule
    assert len(schedule) == 60 and rt.host.latency_steps > 0
    eff = rt.effects()
    assert sorted(eff) == list(range(60))
    for i, (capture, effect) in enumerate(schedule):
        assert rt.ends()[i] == capture
        assert rt.line.released[i] <= effect          # the answer came in time ...
        assert eff[i] == (P.ACK_APPLIED, effect)     # ... and was held for its effect sample
    h = rt.host.summary()
    assert h["late_effects"] == 0 and h["deadline_misses"] == 0 and h["unacked"] == 0
    assert h["windows"] == h["cycles"] == 60 and h["frames"]["lost"] == 0
    assert s["final_gains"] == _f32(rt.host.result.sent[59][1:])

    lock = Rig(_bench("lockstep"), plan=lambda i: 0)
    ls = lock.run()
    assert lock.host.result.sent == rt.host.result.sent    # the same windows, so the same decisions
    assert lock.effects() == eff
    # the same trajectory; the ISE sums the same samples over different integration chunks
    assert s["ise"] == pytest.approx(ls["ise"], rel=1e-12, abs=0.0)


# ------------------------------------------------------------------------------------------ late

def test_late_answers_apply_on_arrival_and_the_host_counts_late_effects_and_misses():
    """A cycle of delays: early, late (after the modelled arrival, inside the period), early,
    past the period. Late gains apply on arrival, and the host counts each late one as a late
    effect and each one past the period as a deadline miss too."""
    bench = _bench("realtime")
    rig = Rig(bench, plan=lambda i: delays[i % 4])
    n, period = rig.host.latency_steps, rig.host.period_steps
    chunk = round(bench["link"]["chunk_s"] / bench["run"]["tuner"]["dt_s"])
    assert n + chunk < period
    early, late, miss = n // 2, n + (period - n) // 2, period + (period - n) // 2
    delays = [early, late, early, miss]
    s = rig.run()
    eff, ends = rig.effects(), rig.ends()
    assert sorted(eff) == list(range(60)) and not rig.line.dropped
    kinds = collections.Counter()
    for i, (capture, effect) in enumerate(rig.drive.schedule):
        delay = delays[i % 4]
        got = rig.line.released[i]
        # delivered at the drive's first poll at or after its due sample: an early answer by its
        # effect sample (the drive looks at the bus there), a late one within a chunk of its arrival
        assert rig.line.queued_at[i] == capture == ends[i]
        assert capture + delay <= got <= (effect if delay == early else capture + delay + chunk - 1)
        result, k = eff[i]
        assert result == P.ACK_APPLIED
        if delay == early:
            assert k == effect, i                     # held
        else:
            assert k == got > effect, i               # on arrival, after its effect sample
        kinds["late" if k - capture > n else "on time"] += 1
        kinds["miss"] += k - capture > period
    assert kinds == {"on time": 30, "late": 30, "miss": 15}
    h = rig.host.summary()
    assert h["late_effects"] == kinds["late"] and h["deadline_misses"] == kinds["miss"]
    assert h["unacked"] == 0 and h["cycles"] == 60
    assert s["final_gains"] == _f32(rig.host.result.sent[59][1:])
    assert s["rejected"] == 0 and not s["fallback"]


def test_answers_never_delivered_are_counted_as_deadline_misses():
    """The host's answers to every fifth window are lost on the way: the drive keeps the gains it
    has (it never waits in real time), and the host counts each unacknowledged set of gains as a
    deadline miss."""
    rig = Rig(_bench("realtime"), plan=lambda i: None if i % 5 == 4 else rig.host.latency_steps // 2)
    s = rig.run()
    lost = {i for i in range(60) if i % 5 == 4}
    assert rig.line.dropped == lost
    assert set(rig.effects()) == set(range(60)) - lost
    h = rig.host.summary()
    assert h["unacked"] == len(lost) == h["deadline_misses"] and h["late_effects"] == 0
    assert s["acks"] == 60 - len(lost) and not s["fallback"]


# ------------------------------------------------------------------------------------------ watchdog

K_SILENT, K_RESUME, K_CLEAR = 20_000, 30_000, 40_000


def test_watchdog_falls_back_at_host_silence_holds_the_gains_and_recovers_after_clear_errors():
    """The host falls silent at sample K_SILENT (the drive last heard from it two watchdog timeouts
    ago), speaks again from K_RESUME, and sends Clear_Errors at K_CLEAR. The drive falls back at
    the first watchdog check after the silence began, holds its last good gains and refuses new
    ones until Clear_Errors, then applies gains again."""
    marks: dict[str, int] = {}
    gains_at: list[tuple[int, list[float]]] = []

    def on_tick(k):
        d = rig.drive
        gains_at.append((k, d.runner.gains.tolist()))
        if k >= K_SILENT and "silent" not in marks:
            marks["silent"] = k
            d.last_host_wall = time.monotonic() - 2 * WATCHDOG_S
        if k >= K_CLEAR and "clear" not in marks:
            marks["clear"] = k
            rig.host.link.send("Clear_Errors")

    # the host must not clear the fault itself here (link.clear_errors, where the config has it)
    manual = ["link.clear_errors=never"] if "clear_errors" in LINK.fields else []
    rig = Rig(_bench("realtime", "link.heartbeat_period_s=0.02", *manual), plan=lambda i: rig.host.latency_steps // 2,
              silent=lambda k: K_SILENT <= k < K_RESUME, on_tick=on_tick)
    s = rig.run()
    k_fb = marks["silent"]
    assert s["fallback_step"] == k_fb and s["fallback"] is False       # fell back there; cleared since
    eff = rig.effects()
    before = [i for i in eff if rig.line.released[i] < k_fb]
    during = [i for i in eff if k_fb <= rig.line.released[i] < marks["clear"]]
    after = [i for i in eff if rig.line.released[i] > marks["clear"]]
    assert before and during and after and rig.line.dropped
    assert all(rig.line.released.get(i) is None for i in rig.line.dropped)
    assert all(eff[i][0] == P.ACK_APPLIED for i in before + after)
    assert all(eff[i][0] == P.ACK_NOT_RUNNING for i in during)        # refused while in fallback
    # the gains held from the fallback to Clear_Errors are the last applied before it
    held = _f32(rig.host.result.sent[max(before)][1:])
    assert [g for k, g in gains_at if k_fb <= k <= marks["clear"]] and \
        all(g == held for k, g in gains_at if k_fb <= k <= marks["clear"])
    assert s["final_gains"] == _f32(rig.host.result.sent[max(after)][1:])
    # what the drive told the host: the watchdog fault in every heartbeat after the fallback up to
    # the clear, none after it; still in closed loop throughout (a heartbeat is read at the poll
    # that follows its sending, so the one of sample k_fb itself predates the fallback)
    fault = [(k, hb) for k, hb in rig.heartbeats if k_fb < k < marks["clear"]]
    clear = [(k, hb) for k, hb in rig.heartbeats if k > marks["clear"]]   # to the end-of-run ones
    assert fault and clear
    assert all(hb["Axis_Error"] == P.ERROR_WATCHDOG_TIMER_EXPIRED and hb["Controller_Error_Flag"] == 1
               and hb["Axis_State"] == P.CLOSED_LOOP for _k, hb in fault)
    assert all(hb["Axis_Error"] == 0 and hb["Controller_Error_Flag"] == 0 for _k, hb in clear)
    # gains held for an effect sample past the fallback are dropped with it, never applied nor
    # acknowledged (whether one is held then depends on where the drive's polls fall: at most one);
    # the refused ones were acknowledged. The host counts every unacknowledged set of gains, lost
    # or dropped, as a deadline miss
    dropped_held = {i for i, (_c, e) in enumerate(rig.drive.schedule)
                    if rig.line.released.get(i, N_STEPS) <= k_fb < e and i not in eff}
    assert len(dropped_held) <= 1
    assert set(rig.host.result.sent) - set(eff) == rig.line.dropped | dropped_held
    h = rig.host.summary()
    assert h["unacked"] == len(rig.line.dropped) + len(dropped_held) == h["deadline_misses"]
    assert h["late_effects"] == 0


class Bare:
    """A real Drive on a virtual bus, worked by hand: the test sends frames and polls."""

    def __init__(self, time_mode: str, *sets: str):
        self.bench = _bench(time_mode, *sets)
        self.drive_bus = can.Bus(**self.bench["bus"])
        self.host_bus = can.Bus(**self.bench["bus"])
        self.drive = Drive(self.bench, self.drive_bus)
        self.codec = P.Codec(self.bench["node_id"])
        self.send("Bench_Host", HOST_HEARTBEAT)   # a host: the drive answers with the extensions

    def send(self, name: str, signals: dict | None = None) -> None:
        self.host_bus.send(self.codec.encode(name, signals))
        self.drive.poll(0.0)

    def replies(self) -> list[P.Frame]:
        out = []
        while (m := self.host_bus.recv(0.0)) is not None:
            f = self.codec.decode(m, sender="Drive")
            if f is not None:
                out.append(f)
        return out

    def close(self) -> None:
        self.drive_bus.shutdown()
        self.host_bus.shutdown()


def test_real_time_watchdog_trips_past_its_timeout_of_host_silence_only():
    b = Bare("realtime", "link.watchdog_timeout_s=60")
    try:
        d = b.drive
        b.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})
        d.runner.advance_to(12_345)
        d.last_host_wall = time.monotonic() - 30.0      # silent for half the timeout
        d.check_watchdog()
        assert not d.fallback
        b.replies()
        d.last_host_wall = time.monotonic() - 90.0      # for one and a half
        d.check_watchdog()
        assert d.fallback and d.fallback_step == 12_345
        hb = [f.signals for f in b.replies() if f.name == "Heartbeat"]
        assert hb and hb[-1]["Axis_Error"] == P.ERROR_WATCHDOG_TIMER_EXPIRED and hb[-1]["Controller_Error_Flag"] == 1
        kept = d.runner.gains.tolist()
        b.send("Set_Vel_Gains", {"Vel_Gain": 1.5, "Vel_Integrator_Gain": 2.5})
        acks = [f.signals for f in b.replies() if f.signals.get("Drive_Mux") == P.MUX_ACK]
        assert [a["Ack_Result"] for a in acks] == [P.ACK_NOT_RUNNING] and d.runner.gains.tolist() == kept
        b.send("Clear_Errors")
        assert not d.fallback and d.axis_error == 0
        b.send("Set_Vel_Gains", {"Vel_Gain": 1.5, "Vel_Integrator_Gain": 2.5})   # no window awaits: at once
        acks = [f.signals for f in b.replies() if f.signals.get("Drive_Mux") == P.MUX_ACK]
        assert [(a["Ack_Result"], a["Effect_Sample"]) for a in acks] == [(P.ACK_APPLIED, 12_345)]
        assert d.runner.gains.tolist() == [1.5, 2.5]
    finally:
        b.close()


def test_lockstep_watchdog_counts_simulated_samples_of_host_silence():
    b = Bare("lockstep", "link.watchdog_timeout_s=0.1")
    try:
        d = b.drive
        b.send("Set_Axis_State", {"Axis_Requested_State": P.CLOSED_LOOP})
        last = d.last_host_step
        limit = round(0.1 / d.dt)
        d.last_host_wall = time.monotonic() - 1e6    # the wall clock does not count in lockstep
        d.runner.advance_to(last + limit - 1)
        d.check_watchdog()
        assert not d.fallback
        d.runner.advance_to(last + limit + 1)
        d.check_watchdog()
        assert d.fallback and d.fallback_step == last + limit + 1
    finally:
        b.close()


@pytest.mark.parametrize("allowance_s", [2e-4, 8e-4, 1.5e-3, 2.0e-3, 2.83e-3])
def test_real_time_ticks_keep_clear_of_the_windows_and_the_gains_effects(allowance_s):
    """The periodic ticks (heartbeat, encoder estimates, frames in) go where neither a window's
    sending nor a held gains' effect can delay them or be delayed by them: in the longer gap
    between a capture and a tuning instant, at least a third of it from either end."""
    bench = load_bench(CONFIG, ["time_mode=realtime", f"link.host_allowance_s={allowance_s}"])
    bus = can.Bus(interface="virtual", channel=f"ticks-{uuid.uuid4().hex[:8]}")
    try:
        d = Drive(bench, bus)
        d.place_ticks()
        period, latency = d.period_steps, d.latency_steps % d.period_steps
        instants = d.instants[:20]
        captures = [k - latency for k in instants]
        ticks = list(range(d.tick_phase_steps, instants[-1], d.tick_steps))
        assert len(ticks) >= 4
        long_gap = max(latency, period - latency)
        for t in ticks:
            nearest_instant = min(abs(t - k) for k in instants)
            nearest_capture = min(abs(t - c) for c in captures)
            assert min(nearest_instant, nearest_capture) >= long_gap // 3, (t, latency)
        # ... and the ticks stay a tick period apart, at the period of heartbeats and estimates
        assert all(b - a == d.tick_steps for a, b in itertools.pairwise(ticks))
    finally:
        bus.shutdown()
