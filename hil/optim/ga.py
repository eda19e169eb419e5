"""OGA: single-objective NSGA-II-style GA with elitist online adaptation (paper 000, ref. [74]).

Binary tournament, SBX crossover (eta_c, p_c), polynomial mutation (eta_m, p_m = 1/d), and
(mu + lambda) elitist survival ordered by the feasibility rules (violations, then cost).
"""

import numba as nb
import numpy as np

from hil.optim.common import clip, evaluate_all, init_population, ranks_before
from hil.rng import randint, uniform

# hyper-parameter vector: NP, Gmax, p_c, eta_c, eta_m, p_m (<= 0 means 1/d)
HYPER = ("NP", "Gmax", "pc", "eta_c", "eta_m", "pm")


@nb.njit(cache=True)
def _tournament(cost, viol, rng):
    a = randint(rng, cost.shape[0])
    b = randint(rng, cost.shape[0])
    return a if ranks_before(cost[a], viol[a], cost[b], viol[b]) else b


@nb.njit(cache=True)
def _sbx_beta(u, eta):
    if u <= 0.5:
        return (2.0 * u) ** (1.0 / (eta + 1.0))
    return (1.0 / (2.0 * (1.0 - u))) ** (1.0 / (eta + 1.0))


@nb.njit(cache=True)
def _mutate(x, lo, hi, pm, eta, rng):
    for j in range(x.shape[0]):
        if uniform(rng) < pm:
            u = uniform(rng)
            if u < 0.5:
                delta = (2.0 * u) ** (1.0 / (eta + 1.0)) - 1.0
            else:
                delta = 1.0 - (2.0 * (1.0 - u)) ** (1.0 / (eta + 1.0))
            x[j] = clip(x[j] + delta * (hi[j] - lo[j]), lo[j], hi[j])


@nb.njit(cache=True)
def genetic_algorithm(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """Returns (best x, best cost, best violations, evaluations); NP (Gmax + 1) evaluations."""
    n = int(hyper[0])
    gmax = int(hyper[1])
    pc = hyper[2]
    eta_c = hyper[3]
    eta_m = hyper[4]
    d = lo.shape[0]
    pm = hyper[5] if hyper[5] > 0.0 else 1.0 / d
    both = np.empty((2 * n, d))
    cost = np.empty(2 * n)
    viol = np.empty(2 * n)
    init_population(both[:n], lo, hi, elite, False, rng, lozi)
    evaluate_all(kind, both[:n], ctx, cost[:n], viol[:n])
    evals = n
    order = np.empty(2 * n, dtype=np.int64)
    for _g in range(gmax):
        for i in range(0, n, 2):
            p1 = _tournament(cost[:n], viol[:n], rng)
            p2 = _tournament(cost[:n], viol[:n], rng)
            c1 = both[n + i]
            last = i + 1 >= n
            c2 = np.empty(d) if last else both[n + i + 1]
            for j in range(d):
                a, b = both[p1, j], both[p2, j]
                if uniform(rng) < pc and uniform(rng) < 0.5 and abs(a - b) > 1e-14:
                    beta = _sbx_beta(uniform(rng), eta_c)
                    c1[j] = clip(0.5 * ((1.0 + beta) * a + (1.0 - beta) * b), lo[j], hi[j])
                    c2[j] = clip(0.5 * ((1.0 - beta) * a + (1.0 + beta) * b), lo[j], hi[j])
                else:
                    c1[j] = a
                    c2[j] = b
            _mutate(c1, lo, hi, pm, eta_m, rng)
            if not last:
                _mutate(c2, lo, hi, pm, eta_m, rng)
        evaluate_all(kind, both[n:], ctx, cost[n:], viol[n:])
        evals += n
        # (mu + lambda) survival: stable sort of parents + offspring by (violations, cost)
        for i in range(2 * n):
            order[i] = i
        for i in range(1, 2 * n):
            k = order[i]
            j = i - 1
            while j >= 0 and ranks_before(cost[k], viol[k], cost[order[j]], viol[order[j]]):
                order[j + 1] = order[j]
                j -= 1
            order[j + 1] = k
        keep = both[order[:n]].copy()
        kc = cost[order[:n]].copy()
        kv = viol[order[:n]].copy()
        both[:n] = keep
        cost[:n] = kc
        viol[:n] = kv
    return both[0].copy(), cost[0], viol[0], evals
