"""Percentiles of a stream in bounded memory, for runs of any length (a day-long tune).

`Percentiles` keeps the first EXACT values and answers as np.percentile does; past that it folds
them into log-spaced bins 0.1 % wide and answers from the bins (within 0.1 % of the value, or 0
below LOW). Its memory stops growing at EXACT values (1 MB), however long the run.
"""

from __future__ import annotations

import math

import numpy as np

EXACT = 1 << 17                    # values kept as they are (float64)
LOW, HIGH = 1e-3, 1e9              # the bins' range, in the stream's unit; below LOW: the zero bin
PER_DECADE = 2303                  # bins per decade: each 0.1 % wide (ln 10 / ln 1.001)
N_BINS = 12 * PER_DECADE + 2       # [zero bin, 12 decades, overflow bin]


class Percentiles:
    """p50, p99 and max of the values added (the unit is the caller's: us, ms)."""

    def __init__(self) -> None:
        self._values = np.empty(256)
        self.n = 0
        self.max = float("-inf")
        self._bins: np.ndarray | None = None   # counts, once past EXACT values

    def add(self, x: float) -> None:
        self.max = max(self.max, x)
        self.n += 1
        if self._bins is not None:
            self._bins[_bin(x)] += 1
            return
        if self.n > self._values.size:
            self._values = np.resize(self._values, 2 * self._values.size)
        self._values[self.n - 1] = x
        if self.n == EXACT:
            self._fold()

    def _fold(self) -> None:
        self._bins = np.zeros(N_BINS, dtype=np.int64)
        np.add.at(self._bins, _bins_of(self._values[:self.n]), 1)
        self._values = np.empty(0)

    def merged(self, others: list[Percentiles]) -> Percentiles:
        """This stream and others as one (the axes of one host)."""
        out = Percentiles()
        for p in [self, *others]:
            if p._bins is None:
                for x in p._values[:p.n]:
                    out.add(float(x))
            else:
                if out._bins is None:
                    out._fold()
                out._bins += p._bins
                out.n += p.n
                out.max = max(out.max, p.max)
        return out

    def percentile(self, q: float) -> float:
        if self.n == 0:
            return 0.0
        if self._bins is None:
            return float(np.percentile(self._values[:self.n], q))
        i = int(np.searchsorted(np.cumsum(self._bins), q / 100.0 * (self.n - 1), side="right"))
        return min(_value_of(i), self.max)

    def stats(self) -> dict:
        """{"p50", "p99", "max"}; zeros when there were none (as hil.tuner.catscg.cycle_stats)."""
        if self.n == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0}
        return {"p50": self.percentile(50), "p99": self.percentile(99), "max": float(self.max)}


def _bins_of(x: np.ndarray) -> np.ndarray:
    safe = np.maximum(x, LOW)
    i = 1 + np.floor(np.log10(safe / LOW) * PER_DECADE).astype(np.int64)
    return np.where(x < LOW, 0, np.minimum(i, N_BINS - 1))


def _bin(x: float) -> int:
    if x < LOW:
        return 0
    return min(1 + math.floor(math.log10(x / LOW) * PER_DECADE), N_BINS - 1)


def _value_of(i: int) -> float:
    """The middle of bin i (0 for the zero bin; HIGH for the overflow bin)."""
    if i <= 0:
        return 0.0
    if i >= N_BINS - 1:
        return HIGH
    return LOW * 10 ** ((i - 0.5) / PER_DECADE)
