"""Pieces shared by the population optimisers: feasibility rules, bounds, initialisation."""

import numba as nb
import numpy as np

from hil.objectives.dispatch import evaluate_batch
from hil.optim.chaos import lozi01
from hil.rng import uniform, uniform_at

NO_ELITE = np.full(1, np.nan)   # no elite to seed a population with


@nb.njit(cache=True, inline="always")
def prefer_at(fa, va, fb, vb, s):
    """(next state, whether (fa, va) is kept over (fb, vb)) by the feasibility rules of section
    3.3.1, on a local generator state s (hil.rng.uniform_at): both feasible, the lower cost (ties
    keep a); one feasible, that one; both infeasible, fewer violated constraints; equal counts, a
    random choice (the only case that draws)."""
    if va == 0 and vb == 0:
        return s, fa <= fb
    if va == 0:
        return s, True
    if vb == 0:
        return s, False
    if va != vb:
        return s, va < vb
    s, u = uniform_at(s)
    return s, u < 0.5


@nb.njit(cache=True, inline="always")
def prefer(fa, va, fb, vb, rng):
    """prefer_at on the generator state rng (uint64[1]): True when (fa, va) is kept over (fb, vb)."""
    rng[0], keep = prefer_at(fa, va, fb, vb, rng[0])
    return keep


@nb.njit(cache=True, inline="always")
def ranks_before(fa, va, fb, vb):
    """Deterministic total order used to report the best: fewer violations, then lower cost."""
    if va != vb:
        return va < vb
    return fa < fb


@nb.njit(cache=True, inline="always")
def clip(v, lo, hi):
    if v < lo:
        return lo
    if v > hi:
        return hi
    return v


@nb.njit(cache=True)
def init_population(pop, lo, hi, elite, chaotic, rng, lozi):
    """Fill pop (NP, d) in bounds; row 0 is the elite when elite[0] is not NaN (section 3.3.2).

    chaotic: draws from the Lozi map (eq. 30), advancing `lozi`; else uniform from `rng`.
    """
    n, d = pop.shape
    start = 0
    if not np.isnan(elite[0]):
        for j in range(d):
            pop[0, j] = clip(elite[j], lo[j], hi[j])
        start = 1
    for i in range(start, n):
        for j in range(d):
            r = lozi01(lozi) if chaotic else uniform(rng)
            pop[i, j] = lo[j] + r * (hi[j] - lo[j])


@nb.njit(cache=True)
def evaluate_all(kind, pop, ctx, cost, viol):
    """Evaluate every row of pop (NP, d) into cost and viol."""
    evaluate_batch(kind, pop, ctx, cost, viol)


@nb.njit(cache=True)
def best_index(cost, viol):
    b = 0
    for i in range(1, cost.shape[0]):
        if ranks_before(cost[i], viol[i], cost[b], viol[b]):
            b = i
    return b
