"""link.host_allowance_s auto: a host that measures itself (real time).

The allowance is the host's share of a window's answer latency: the drive takes each window the
bus time of the window and the answer plus the allowance before its tuning instant
(hil.protocol.budget). With auto, the host times its own cycle on synthetic windows before the
start, tells the drive (Bench_Host Host_Allowance), then times each answer it sends (the
reference ahead, the tuner, the gains out) and raises the allowance when the p99 of the recent
answers needs more (checked every 10 answers over the first 50, then every 50), up to the
period's slack after the window's and the answer's bus time. It never lowers it: a machine that
was slow once may be slow again. On a slow machine the windows are then older, but the gains are
on time (docs/protocol.md).
"""

from __future__ import annotations

import collections
import logging
import math

import numpy as np

from hil.protocol.budget import answer_latency_s

log = logging.getLogger("hil")

MARGIN = 1.25          # allowance = MARGIN * p99 + OVERHEAD_S, rounded up to STEP_S
OVERHEAD_S = 2.0e-4    # the receive and wake-up latency the host's own timer does not see (s)
STEP_S = 5.0e-5
SYNTHETIC_CYCLES = 40  # before the start, half of them through a reference step (the costlier kind)
# the start value counts the synthetic cycles' p99 this many times: a running host's answers (the
# window's decoding, the frames out, the other axes) took 1.5-2x the tuner's synthetic p99 in
# bench_realtime.py (AMD EPYC, 2 vCPUs; arm6-realtime-netns-fd.yaml started at 0.55-0.75 ms and
# ended at 0.7-0.95 ms with 1x, with 20-56 late effects before the first raises in 2 runs of 10)
START_FACTOR = 2.0
RECENT = 200           # answers the running p99 is taken over
CHECK_EVERY = 50       # answers between two checks
# over the first CHECK_EVERY answers, a check every EARLY_CHECK_EVERY: a running host's first
# answers are its slowest (cold caches, the interpreter's first passes), and in 2 of 6 first runs of
# bench_realtime.py (AMD EPYC, 2 vCPUs, 2026-12-24) they took 10 deadline misses before the check at
# the 50th raised the allowance from 0.65-0.7 to 1.2 ms
EARLY_CHECK_EVERY = 10
RESEND_EVERY = 200     # answers between two repeats of the allowance in force (a lost frame)


def needed_s(p99_s: float) -> float:
    """The allowance (s) a host whose answers take p99_s (s) at the 99th percentile needs."""
    return math.ceil((MARGIN * p99_s + OVERHEAD_S) / STEP_S - 1e-9) * STEP_S


class AutoAllowance:
    """The allowance in force (s) and its history; raise() says when to tell the drive."""

    def __init__(self, link: dict, tuner_cfg: dict, contention_s: float = 0.0):
        window = round(tuner_cfg["window_s"] / tuner_cfg["dt_s"]) + 1
        bus_s = answer_latency_s({**link, "host_allowance_s": 0.0}, window, contention_s)
        slack = tuner_cfg["period_s"] - bus_s - 2 * tuner_cfg["dt_s"]   # (latency rounds up to a sample)
        self.max_s = min(link["host_allowance_max_s"] or slack, slack)
        self.allowance_s = link["host_allowance_s"]
        self.start_s: float | None = None
        self.synthetic_p99_us: float | None = None
        self.raises = 0
        self.capped = False   # the p99 once needed more than max_s
        self._recent: collections.deque[float] = collections.deque(maxlen=RECENT)
        self._since_check = self._since_send = 0

    def measure(self, tuner) -> float:
        """The start value (s), from SYNTHETIC_CYCLES cycles of the tuner on synthetic windows."""
        us = [tuner.synthetic_cycle_us(transient=i % 2 == 1) for i in range(SYNTHETIC_CYCLES)]
        self.synthetic_p99_us = float(np.percentile(us, 99))
        self.allowance_s = self.start_s = self._capped(needed_s(START_FACTOR * self.synthetic_p99_us * 1e-6))
        log.info("host allowance %.3f ms (synthetic cycles p99 %.0f us, at most %.3f ms)",
                 self.allowance_s * 1e3, self.synthetic_p99_us, self.max_s * 1e3)
        return self.allowance_s

    def _capped(self, s: float) -> float:
        if s > self.max_s:
            if not self.capped:
                log.warning("host allowance: %.3f ms needed, the period's slack allows %.3f ms: deadlines "
                            "may be missed", s * 1e3, self.max_s * 1e3)
            self.capped = True
            return self.max_s
        return s

    def observe(self, answer_s: float) -> float | None:
        """One answer took answer_s (s). The allowance to send now (raised, or repeated), or None."""
        self._recent.append(answer_s)
        self._since_check += 1
        self._since_send += 1
        every = CHECK_EVERY if len(self._recent) >= CHECK_EVERY else EARLY_CHECK_EVERY
        if self._since_check >= every:
            self._since_check = 0
            p99 = float(np.percentile(np.fromiter(self._recent, float), 99))
            need = self._capped(needed_s(p99))
            if need > self.allowance_s + 1e-9:
                log.info("host allowance raised to %.3f ms (answers p99 %.0f us over the last %d)",
                         need * 1e3, p99 * 1e6, len(self._recent))
                self.allowance_s = need
                self.raises += 1
                self._since_send = 0
                return need
        if self._since_send >= RESEND_EVERY:
            self._since_send = 0
            return self.allowance_s
        return None

    def summary(self) -> dict:
        return {"mode": "auto", "start_s": self.start_s, "end_s": self.allowance_s, "max_s": self.max_s,
                "raises": self.raises, "capped": self.capped, "synthetic_p99_us": self.synthetic_p99_us}
