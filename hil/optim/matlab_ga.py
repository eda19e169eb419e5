"""GA baseline with the defaults of MATLAB's `ga` (Global Optimization Toolbox), as used in paper 001.

Population 50 for <= 5 variables, else 200; uniform creation in the bounds; rank fitness scaling
(expectation ~ 1/sqrt(rank)); stochastic uniform selection; elite count ceil(0.05 N); crossover
fraction 0.8 with scattered crossover; the other children by a mutation in the spirit of
`mutationadaptfeasible`: a random direction scaled by the range, a step that grows x4 after a
generation that improved the best and shrinks /4 otherwise, halved until the child is in the
bounds. Stops after 100 n generations, or when the best cost changed on average by <= ftol
(relative, per generation) over the last 50 generations (MaxStallGenerations), or at max_evals.

Hyper vector (HYPER): stall_gens, pop (0: 50/200 rule), elite_frac, crossover_fraction, max_gens
(0: 100 n), ftol, max_evals (0: no cap). (stall_gens comes first: hil.optim.minimize checks
hyper[0] >= 1 for every method.)
"""

import math

import numba as nb
import numpy as np

from hil.objectives.dispatch import evaluate
from hil.optim.common import evaluate_all, init_population, ranks_before
from hil.rng import randint, uniform

HYPER = ("stall_gens", "pop", "elite_frac", "crossover_fraction", "max_gens", "ftol", "max_evals")


@nb.njit(cache=True)
def _order(cost, viol, order):
    """Stable insertion sort of indices by (violations, cost)."""
    n = cost.shape[0]
    for i in range(n):
        order[i] = i
    for i in range(1, n):
        k = order[i]
        j = i - 1
        while j >= 0 and ranks_before(cost[k], viol[k], cost[order[j]], viol[order[j]]):
            order[j + 1] = order[j]
            j -= 1
        order[j + 1] = k


@nb.njit(cache=True)
def _gauss(rng):
    u1 = uniform(rng)
    u2 = uniform(rng)
    return math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)


@nb.njit(cache=True)
def _select(order, nparents, rng, parents):
    """Stochastic uniform sampling over rank-scaled expectations 1/sqrt(rank), then a shuffle."""
    n = order.shape[0]
    total = 0.0
    for r in range(n):
        total += 1.0 / math.sqrt(r + 1.0)
    stepv = total / nparents
    pos = uniform(rng) * stepv
    acc = 0.0
    r = 0
    for c in range(nparents):
        while r < n - 1 and acc + 1.0 / math.sqrt(r + 1.0) <= pos:
            acc += 1.0 / math.sqrt(r + 1.0)
            r += 1
        parents[c] = order[r]
        pos += stepv
    for c in range(nparents - 1, 0, -1):
        j = randint(rng, c + 1)
        t = parents[c]
        parents[c] = parents[j]
        parents[j] = t


@nb.njit(cache=True)
def matlab_ga(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """Returns (best x, best cost, best violations, evaluations)."""
    d = lo.shape[0]
    stall = int(hyper[0])
    n = int(hyper[1]) if hyper[1] > 0 else (50 if d <= 5 else 200)
    ne = min(int(math.ceil(hyper[2] * n)), n - 1)
    nx = int(round(hyper[3] * (n - ne)))
    nm = n - ne - nx
    maxg = int(hyper[4]) if hyper[4] > 0 else 100 * d
    ftol = hyper[5]
    cap = int(hyper[6])
    pop = np.empty((n, d))
    cost = np.empty(n)
    viol = np.empty(n)
    init_population(pop, lo, hi, elite, False, rng, lozi)
    evaluate_all(kind, pop, ctx, cost, viol)
    evals = n
    new = np.empty((n, d))
    ncost = np.empty(n)
    nviol = np.empty(n)
    order = np.empty(n, dtype=np.int64)
    nparents = 2 * nx + nm
    parents = np.empty(max(nparents, 1), dtype=np.int64)
    hist = np.empty(maxg + 1)
    direction = np.empty(d)
    scale = 1.0
    for g in range(maxg):
        _order(cost, viol, order)
        hist[g] = cost[order[0]]
        if g >= 1:
            if hist[g] < hist[g - 1]:
                scale = min(1.0, 4.0 * scale)
            else:
                scale = max(1e-12, 0.25 * scale)
        if g >= stall and (hist[g - stall] - hist[g]) <= ftol * stall * max(1.0, abs(hist[g])):
            break
        if cap > 0 and evals + (n - ne) > cap:
            break
        for e in range(ne):
            new[e, :] = pop[order[e]]
            ncost[e] = cost[order[e]]
            nviol[e] = viol[order[e]]
        if nparents > 0:
            _select(order, nparents, rng, parents)
        for c in range(nx):
            a = parents[2 * c]
            b = parents[2 * c + 1]
            for j in range(d):
                new[ne + c, j] = pop[a, j] if uniform(rng) < 0.5 else pop[b, j]
        for c in range(nm):
            p = parents[2 * nx + c]
            norm = 0.0
            for j in range(d):
                direction[j] = _gauss(rng)
                norm += direction[j] * direction[j]
            norm = math.sqrt(norm) if norm > 0.0 else 1.0
            stepv = scale * uniform(rng)
            row = ne + nx + c
            for _ in range(30):
                ok = True
                for j in range(d):
                    new[row, j] = pop[p, j] + stepv * (hi[j] - lo[j]) * direction[j] / norm
                    if new[row, j] < lo[j] or new[row, j] > hi[j]:
                        ok = False
                if ok:
                    break
                stepv *= 0.5
            for j in range(d):
                new[row, j] = min(max(new[row, j], lo[j]), hi[j])
        for i in range(ne, n):
            ncost[i], nviol[i] = evaluate(kind, new[i], ctx)
        evals += n - ne
        pop, new = new, pop
        cost, ncost = ncost, cost
        viol, nviol = nviol, viol
    _order(cost, viol, order)
    b = order[0]
    return pop[b].copy(), cost[b], viol[b], evals


def ga_hyper(pop: int = 0, elite_frac: float = 0.05, crossover_fraction: float = 0.8, max_gens: int = 0,
             stall_gens: int = 50, ftol: float = 1e-6, max_evals: int = 0) -> np.ndarray:
    """Hyper vector of `matlab_ga` (MATLAB defaults); ValueError on values out of range."""
    if pop != 0 and pop < 4:
        raise ValueError(f"pop must be 0 (MATLAB rule) or >= 4, got {pop}")
    if not 0.0 <= elite_frac < 1.0 or not 0.0 <= crossover_fraction <= 1.0:
        raise ValueError("elite_frac must be in [0, 1) and crossover_fraction in [0, 1]")
    if max_gens < 0 or stall_gens < 1 or ftol < 0 or max_evals < 0:
        raise ValueError("max_gens, max_evals must be >= 0, stall_gens >= 1, ftol >= 0")
    return np.array([stall_gens, pop, elite_frac, crossover_fraction, max_gens, ftol, max_evals], dtype=np.float64)
