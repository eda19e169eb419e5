"""DE/rand/1/bin with elitist online adaptation: ODE, and CODE with Lozi initialisation (paper 000)."""

import math

import numba as nb
import numpy as np

from hil.objectives.dispatch import evaluate_against
from hil.optim.common import best_index, evaluate_all, init_population, prefer_at
from hil.rng import randint_at, uniform_at

# hyper-parameter vector: NP, Gmax, CR, F, chaotic (1 = CODE)
HYPER = ("NP", "Gmax", "CR", "F", "chaotic")


@nb.njit(cache=True)
def differential_evolution(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """Algorithm 1 with DE/rand/1/bin (eqs. 26-27) and the feasibility rules of section 3.3.1.

    Returns (best x, best cost, best violations, evaluations, the elite's cost, its violations).
    Mutants outside the bounds are clipped to them. NP (Gmax + 1) evaluations: the initial
    population, then Gmax generations. The elite's cost and violations are those the initial
    population gave it (row 0, no rival: its full cost), NaN without an elite or where the bounds
    clipped it: the tuner's cost of the gains in force, without evaluating them again.
    """
    n = int(hyper[0])
    gmax = int(hyper[1])
    cr = hyper[2]
    f = hyper[3]
    chaotic = hyper[4] != 0.0
    d = lo.shape[0]
    pop = np.empty((n, d))
    cost = np.empty(n)
    viol = np.empty(n)
    init_population(pop, lo, hi, elite, chaotic, rng, lozi)
    evaluate_all(kind, pop, ctx, cost, viol)
    evals = n
    as_given = not np.isnan(elite[0])
    for j in range(d):
        as_given = as_given and pop[0, j] == elite[j]
    elite_cost = cost[0] if as_given else math.nan
    elite_viol = viol[0] if as_given else math.nan
    trials = np.empty((n, d))
    tcost = np.empty(n)
    tviol = np.empty(n)
    rival = np.empty(n)
    # the generator's state in a local variable through each generation, stored back before the
    # trials are evaluated (the same draws as through rng[0]; ~20 % of a cycle's identification
    # went to the state's round trips through memory and to row copies by slice)
    pick = np.empty(2)   # (the crossover's select through memory: see below)
    s = rng[0]
    for _g in range(gmax):
        for i in range(n):
            s, r1 = randint_at(s, n - 1)
            if r1 >= i:
                r1 += 1
            r2 = r1
            while r2 == r1 or r2 == i:
                s, r2 = randint_at(s, n)
            r3 = r2
            while r3 == r2 or r3 == r1 or r3 == i:
                s, r3 = randint_at(s, n)
            s, jr = randint_at(s, d)
            for j in range(d):
                # the binomial crossover without branches on the draw (the same draws, the same values:
                # min(max(v, lo), hi) is clip(v, lo, hi) for lo <= hi), about 15 % faster at d = 7;
                # `mutant if take else pop[i, j]` compiled to a branch on the draw, mispredicted half
                # the time at CR 0.5: picked from a 2-slot array by index, the same value, the whole
                # kernel 25-30 % faster (NP 25, Gmax 10, d = 7)
                s, r = uniform_at(s)
                take = (r < cr) | (j == jr)
                pick[0] = pop[i, j]
                pick[1] = min(max(pop[r1, j] + f * (pop[r2, j] - pop[r3, j]), lo[j]), hi[j])
                trials[i, j] = pick[np.int64(take)]
        # generational selection (Algorithm 1): all offspring of X^G are built, then each is
        # compared with its target; a trial sure to lose to a feasible target stops early
        for i in range(n):
            rival[i] = cost[i] if viol[i] == 0.0 else math.inf
        rng[0] = s   # (no objective draws; stored so that the state is right whatever it does)
        evaluate_against(kind, trials, ctx, tcost, tviol, rival)
        s = rng[0]
        evals += n
        for i in range(n):
            s, keep = prefer_at(tcost[i], tviol[i], cost[i], viol[i], s)
            if keep:
                for j in range(d):
                    pop[i, j] = trials[i, j]
                cost[i] = tcost[i]
                viol[i] = tviol[i]
    rng[0] = s
    b = best_index(cost, viol)
    return pop[b].copy(), cost[b], viol[b], evals, elite_cost, elite_viol
