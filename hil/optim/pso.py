"""OPSO: fully connected PSO with linearly decreasing inertia and elitist online adaptation."""

import numba as nb
import numpy as np

from hil.optim.common import best_index, clip, evaluate_all, init_population, prefer
from hil.rng import uniform

# hyper-parameter vector: NP, Gmax, w_max, w_min, c1, c2
HYPER = ("NP", "Gmax", "w_max", "w_min", "c1", "c2")


@nb.njit(cache=True)
def particle_swarm(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """Global-best PSO (ref. [75]); inertia from w_max to w_min over Gmax iterations.

    Velocities start at zero and are clamped to the bound range; positions are clipped to the
    bounds. Personal and global bests follow the feasibility rules. NP (Gmax + 1) evaluations.
    """
    n = int(hyper[0])
    gmax = int(hyper[1])
    w_max, w_min, c1, c2 = hyper[2], hyper[3], hyper[4], hyper[5]
    d = lo.shape[0]
    x = np.empty((n, d))
    v = np.zeros((n, d))
    cost = np.empty(n)
    viol = np.empty(n)
    init_population(x, lo, hi, elite, False, rng, lozi)
    evaluate_all(kind, x, ctx, cost, viol)
    evals = n
    pb = x.copy()
    pbc = cost.copy()
    pbv = viol.copy()
    g = best_index(pbc, pbv)
    gb = pb[g].copy()
    gbc, gbv = pbc[g], pbv[g]
    fc = np.empty(n)
    fv = np.empty(n)
    for it in range(gmax):
        w = w_max - (w_max - w_min) * it / max(gmax - 1, 1)
        for i in range(n):
            for j in range(d):
                span = hi[j] - lo[j]
                vij = (w * v[i, j] + c1 * uniform(rng) * (pb[i, j] - x[i, j])
                       + c2 * uniform(rng) * (gb[j] - x[i, j]))
                v[i, j] = clip(vij, -span, span)
                x[i, j] = clip(x[i, j] + v[i, j], lo[j], hi[j])
        evaluate_all(kind, x, ctx, fc, fv)  # synchronous update: the swarm moves, then is scored
        evals += n
        for i in range(n):
            if prefer(fc[i], fv[i], pbc[i], pbv[i], rng):
                pb[i, :] = x[i]
                pbc[i] = fc[i]
                pbv[i] = fv[i]
                if prefer(fc[i], fv[i], gbc, gbv, rng):
                    gb[:] = x[i]
                    gbc, gbv = fc[i], fv[i]
    return gb, gbc, gbv, evals
