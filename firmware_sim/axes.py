"""Several drives on one bus in one emulator process: one clock, one bus, one loop.

Each axis is a `Drive` with its own node id, plant, scenario, watchdog, fallback and counters.
`AxisBus` hands each of them its share of the shared bus (the frames addressed to its node id);
`run_axes` starts the axes the host starts, then advances every plant together on one
simulated clock: in lockstep to each axis's next capture or effect sample in turn, waiting
there for that axis's answer; in real time to the next event of any axis, paced to the wall
clock. One axis is the same loop with a list of one.
"""

from __future__ import annotations

import heapq
import logging
import time
from collections import deque

import can

from hil import slower
from hil.host import rtsched
from hil.protocol import codec as P
from hil.protocol.schedule import capture_sample
from hil.streamstats import Percentiles

log = logging.getLogger("firmware_sim")

START_GRACE_S = 0.5   # after the first axis is started, how long the others have to be started too


class SharedBus:
    """The emulator's one bus, read for every axis: frames go to the inbox of the axis whose
    node id they carry; frames of other nodes are counted and dropped."""

    def __init__(self, bus: can.BusABC, nodes: list[int]):
        self.bus = bus
        self.inbox: dict[int, deque] = {n: deque() for n in nodes}
        self.foreign = 0
        # real time: the loop has just read the bus for every axis, so an axis's poll takes its
        # inbox without reading the bus again (six axes: one select a loop, not six or more)
        self.pumped = False

    def port(self, node: int) -> AxisBus:
        return AxisBus(self, node)

    def pump(self, timeout: float) -> None:
        """Sort what the bus has (waiting up to timeout s for a first frame) into the inboxes."""
        m = self.bus.recv(timeout)
        while m is not None:
            box = self.inbox.get(P.split_id(m.arbitration_id)[0])
            if box is None:
                self.foreign += 1
            else:
                box.append(m)
            m = self.bus.recv(0.0)


class AxisBus:
    """One axis's view of the shared bus: what `Drive` calls a bus (send, recv)."""

    def __init__(self, shared: SharedBus, node: int):
        self.shared = shared
        self.box = shared.inbox[node]
        self.raw = shared.bus   # (what the axis's frames go out on: hil.bus.open.datagram_sender)

    def send(self, m: can.Message, timeout: float | None = None) -> None:
        self.shared.bus.send(m, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self.box and not (self.shared.pumped and not timeout):
            self.shared.pump(timeout or 0.0)
        return self.box.popleft() if self.box else None


def wait_for_starts(drives: list, timeout_s: float) -> list:
    """Heartbeat every idle axis until the host starts them (Set_Axis_State): all of them, or
    those started within START_GRACE_S of the first. Returns the started axes ([] on timeout)."""
    t_end = time.monotonic() + timeout_s
    hb = drives[0].link["heartbeat_period_s"]
    next_hb = time.monotonic()
    first: float | None = None
    while True:
        started = [d for d in drives if d.state != P.IDLE]
        now = time.monotonic()
        if len(started) == len(drives) or (first is not None and now - first > START_GRACE_S):
            break
        if started and first is None:
            first = now
        if now > t_end:
            return []
        if now >= next_hb:
            for d in drives:
                if d.state == P.IDLE:
                    d.send_heartbeat(encoder=False)   # idle: nothing moves, the heartbeat says so
            next_hb = max(next_hb + hb, now)
        wake = min(next_hb, t_end, first + START_GRACE_S if first is not None else t_end)
        _wait(drives, max(0.0, wake - time.monotonic()))
    for d in started:
        d.last_host_step = 0
        d.last_host_wall = time.monotonic()
    idle = [d.codec.node for d in drives if d.state == P.IDLE]
    if idle:
        log.warning("axes %s were not started: running without them", idle)
    return started


def _wait(drives: list, timeout: float) -> None:
    """Handle every axis's frames, waiting up to timeout (s) for the first one on the bus (a
    frame, our own echo on udp_multicast included, ends the wait early)."""
    if isinstance(drives[0].bus, AxisBus):
        drives[0].bus.shared.pump(timeout)
        for d in drives:
            d.poll(0.0)
    else:
        drives[0].poll(timeout)


def run_lockstep(drives: list) -> None:
    """Every plant on one simulated clock, advanced to the next capture or effect sample of any
    axis (ties: captures first, then by node id). At a capture the axis sends its window; at an
    effect sample the clock waits for that axis's answer and applies its gains there."""
    by_node = {d.codec.node: d for d in drives}
    plans = {node: iter(d.schedule) for node, d in by_node.items()}
    events: list[tuple] = []   # heap of (sample, 0 capture | 1 effect, node, (capture, effect[, window seq]))

    def plan_next(node: int) -> None:
        e = next(plans[node], None)
        if e is not None:
            heapq.heappush(events, (e[0], 0, node, e))

    for node in by_node:
        plan_next(node)
    while events:
        k, kind, node, entry = heapq.heappop(events)
        d = by_node[node]
        for other in drives:
            other._advance_with_periodic(k)
        if kind == 0:
            d.poll(0.0)
            d.check_watchdog()
            if d.state == P.CLOSED_LOOP and d.extensions:
                d._metrics_due()
                seq = d.send_window()
                d.awaited = seq   # its answer may come while the clock runs on to the modelled arrival
                heapq.heappush(events, (entry[1], 1, node, (entry[0], entry[1], seq)))
                continue
        else:
            seq = entry[2]
            if not d.fallback or not d.host_gone:   # (a host that is still there answers in fallback)
                d._await_answer(seq)
            if d.pending is not None:
                d._apply_pending()
                if d.runner.k - entry[0] > d.period_steps:
                    d.counters["deadline_misses"] += 1
        plan_next(node)
    end = max(d.runner.n_steps for d in drives)
    for d in drives:
        d._advance_with_periodic(end)


class RealtimePlan:
    """One axis's next window in real time: the capture and effect samples of its next tuning
    instant (hil.protocol.schedule.cycle_schedule's, one at a time), taken again while that
    capture is still ahead when the host's allowance (link.host_allowance_s auto) changes the
    drive's latency. capture -1: no instants left."""

    def __init__(self, drive, at_instant: bool):
        self.drive, self.at_instant = drive, at_instant
        self.i = 0
        self.previous = int(drive.instants[0]) if drive.instants else 0   # the last window's effect sample
        self._take()

    def _take(self, not_before: int = 0) -> None:
        d = self.drive
        if self.i >= len(d.instants):
            self.capture = self.effect = -1
            return
        self.capture = max(capture_sample(d.instants[self.i], self.previous, d.latency_steps, self.at_instant),
                           not_before)
        self.effect = self.capture + d.latency_steps

    def advance(self) -> None:
        self.previous = self.effect
        self.i += 1
        self._take()

    def relatch(self, k: int) -> None:
        """The latency changed at sample k: the next capture, if still ahead, moves (not before k)."""
        if self.capture > k:
            self._take(not_before=k)


def run_realtime(drives: list) -> dict:
    """Pace the one simulated clock to the wall clock, never waiting for the host. The loop runs to
    the next event of any axis (a window to send, the effect sample of an axis's oldest unanswered
    window, a periodic tick, an axis's end); that axis's plant advances there (one numba call)
    and the loop sleeps until the wall clock reaches it and only then acts, so gains that arrive
    before their effect sample's wall time act at that sample. While an answer is overdue it looks
    at the bus every chunk_s, so that late gains act on arrival. The other axes' plants wait: an
    axis is brought to the loop's sample (and reads its frames, checks its watchdog, takes its next
    event) only when it has frames waiting, its watchdog is due or it has just acted, so six axes
    cost six plants' steps, not six plants' calls at every event of every axis. Returns the loop's
    timing figures."""
    link = drives[0].link
    dt = drives[0].dt
    chunk = max(1, round(link["chunk_s"] / dt))
    at_instant = link["gains_take_effect"] == "at_instant"
    plans = {d.codec.node: RealtimePlan(d, at_instant) for d in drives}
    for d in drives:
        d.place_ticks()
    shared = drives[0].bus.shared if isinstance(drives[0].bus, AxisBus) else None
    t0 = time.monotonic()
    overruns = 0
    lag_s = 0.0
    lags = Percentiles()    # per event: how far the wall clock had passed its simulated time (ms)
    k = 0
    live = [d for d in drives if not d.runner.done]
    event = {d.codec.node: 0 for d in drives}   # each axis's next event (sample), taken when it was last brought up
    acted = list(live)                          # the axes to bring up at the top of the loop
    while live:
        if shared is not None:
            shared.pump(0.0)
            shared.pumped = True
        for d in live:
            if not (shared is None or d.bus.box or d in acted or d.watchdog.due()):
                continue
            r = d.runner
            r.advance_to(k)   # (an axis that waited: to the loop's sample, where its frames act)
            d.poll(0.0)
            d.check_watchdog()
            if d.latency_changed:   # the host's allowance moved the next capture (and the ticks)
                d.latency_changed = False
                plans[d.codec.node].relatch(r.k)
                d.place_ticks()
            event[d.codec.node] = _next_event(d, plans[d.codec.node], chunk)
        if shared is not None:
            shared.pumped = False
        target = min(event[d.codec.node] for d in live)
        acted = [d for d in live if event[d.codec.node] == target]
        for d in acted:
            d.runner.advance_to(target)
        k = target
        slower.pay()   # (HIL_SLOWER: this iteration's work, stretched, before the wait)
        delay = t0 + k * dt - time.monotonic()
        lags.add(1e3 * max(0.0, -delay))
        if delay > 0:
            time.sleep(delay)
        elif delay < -link["chunk_s"]:
            # late: shift the schedule instead of sprinting to catch up, so that simulated
            # samples keep standing for wall time (a host answer is never "late" by our lag)
            overruns += 1
            lag_s -= delay
            t0 -= delay
        for d in live:
            d.lag_s = lag_s
        for d in acted:
            d._periodic_duties()
            r = d.runner
            if d.pending is not None and d.hold_until is not None and r.k >= d.hold_until:
                d._apply_pending()      # held for its effect sample
            plan = plans[d.codec.node]
            while 0 <= plan.capture <= r.k:   # (instants passed without windows, before a host spoke the extensions)
                if r.k == plan.capture and d.state == P.CLOSED_LOOP and d.extensions:
                    d._metrics_due()
                    seq = d.send_window()
                    d.unanswered.append((seq, plan.effect if at_instant else r.k))
                plan.advance()
        live = [d for d in live if not d.runner.done]
    figures = {"lag_ms": {k: round(v, 3) for k, v in lags.stats().items()},
               "overruns": overruns, "behind_ms": round(lag_s * 1e3, 3)}
    for d in drives:
        d.realtime = figures
        d.counters["overruns"] = overruns
        d.counters["max_lag_ms"] = figures["lag_ms"]["max"]
    return figures


def _next_event(d, plan: RealtimePlan, chunk: int) -> int:
    """The sample of an axis's next event from where its plant is: its next tick, its next capture
    (while a host speaks the extensions), its held gains' effect sample, its oldest unanswered
    window's effect sample (overdue: chunk samples on, to look at the bus again), its end."""
    r = d.runner
    target = min(d.next_tick(), r.n_steps)
    if d.extensions and plan.capture >= 0:
        target = min(target, plan.capture)
    if d.pending is not None and d.hold_until is not None:
        target = min(target, max(d.hold_until, r.k))
    elif d.unanswered and not d.fallback:
        k_due = d.unanswered[0][1]
        target = min(target, k_due if k_due > r.k else r.k + chunk)
    return target


def run_axes(drives: list, start_timeout_s: float = 30.0) -> dict:
    """Wait for the host to start the axes, run their scenarios together, report each end.
    Returns {"axes": [each Drive.summary], "started", "cpu_s", "cpu_pct", "wall_s", "realtime"}."""
    t0 = time.perf_counter()
    for d in drives:   # before the first heartbeat: a cold numba cache compiles here, not in the run
        d._warm_window()
    rtsched.freeze_heap()
    try:
        return _run_started(drives, wait_for_starts(drives, start_timeout_s), start_timeout_s, t0)
    finally:
        rtsched.thaw_heap()


def _run_started(drives: list, started: list, start_timeout_s: float, t0: float) -> dict:
    """run_axes once the start commands came (or did not: `started` empty)."""
    if not started:
        log.error("no start command within %.1f s", start_timeout_s)
        wall = time.perf_counter() - t0
        return {"started": False, "axes": [d.summary(wall, started=False) for d in drives], "cpu_s": 0.0,
                "cpu_pct": None, "wall_s": wall, "realtime": None}
    cpu0, wall0 = time.thread_time(), time.perf_counter()
    d0 = started[0]
    log.info("start: %s mode, axes %s, %d samples, answer latency %s samples, gains take effect %s",
             "lockstep" if d0.lockstep else "real-time", [d.codec.node for d in started], d0.runner.n_steps,
             [d.latency_steps for d in started], d0.link["gains_take_effect"])
    figures = None
    if d0.state == P.OPEN_LOOP:
        if len(started) > 1:
            log.error("open-loop capture runs one axis at a time: axis %d only", d0.codec.node)
        d0._run_open_loop_capture()
    elif d0.lockstep:
        run_lockstep(started)
    else:
        figures = run_realtime(started)
    cpu = time.thread_time() - cpu0
    wall = time.perf_counter() - wall0
    for d in started:
        d.cpu_s, d.run_wall_s = cpu, wall   # (the loop's, shared by its axes)
        d.state = P.IDLE
        d.done = True
        d.flush_acks()
        d.send_metrics()
    for _ in range(3):
        for d in started:
            d.send_heartbeat()
        for d in started:
            d.poll(0.01 / len(started))
    total = time.perf_counter() - t0
    out = {"started": True, "axes": [d.summary(total, started=d in started) for d in drives],
           "cpu_s": round(cpu, 4), "cpu_pct": round(100.0 * cpu / wall, 1) if wall else None,
           "wall_s": total, "realtime": figures}
    log.info("done: %s", out)
    return out
