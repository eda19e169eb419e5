"""Simulated annealing baseline with the defaults of MATLAB's `simulannealbnd`, as used in paper 001.

Initial temperature T0 = 100 per variable; exponential schedule T_i = T0 0.95^k_i (k_i: the
annealing parameter, +1 per iteration); a trial point x + s_i y_i with y a uniformly random unit
direction and s_i = T_i (`annealingfast`, MATLAB's default) or sqrt(T_i) (`annealingboltz`);
components outside the bounds are redrawn between the bound and the current point
(`sahonorbounds`); acceptance 1 / (1 + exp(delta / max T)) (`acceptancesa`); reannealing every 100
accepted points: k_i = log(T0 / T_i * max_j s_j / s_i) with s_i = |df/dx_i| (hi_i - lo_i) from
forward differences. Stops when the best cost changed on average by < ftol (relative, per
iteration) over 500 n iterations (MaxStallIterations), or after 3000 n evaluations.

The start is the elite when one is given, else a uniform point in the bounds.

Hyper vector (HYPER): T0, max_evals (0: 3000 n), stall_iters (0: 500 n), ftol, reanneal, step
(0: sqrt(T), 1: T).
"""

import math

import numba as nb
import numpy as np

from hil.objectives.dispatch import evaluate
from hil.rng import uniform

HYPER = ("T0", "max_evals", "stall_iters", "ftol", "reanneal", "step")


@nb.njit(cache=True, inline="always")
def _better_or_equal(f, v, fb, vb):
    return v < vb or (v == vb and f <= fb)


@nb.njit(cache=True)
def simulated_annealing(kind, ctx, lo, hi, elite, hyper, rng, lozi):
    """Returns (best x, best cost, best violations, evaluations)."""
    d = lo.shape[0]
    t0 = hyper[0]
    cap = int(hyper[1]) if hyper[1] > 0 else 3000 * d
    stall = int(hyper[2]) if hyper[2] > 0 else 500 * d
    ftol = hyper[3]
    reanneal = int(hyper[4])
    fast = hyper[5] != 0.0
    x = np.empty(d)
    if not np.isnan(elite[0]):
        for i in range(d):
            x[i] = min(max(elite[i], lo[i]), hi[i])
    else:
        for i in range(d):
            x[i] = lo[i] + uniform(rng) * (hi[i] - lo[i])
    fc, vc = evaluate(kind, x, ctx)
    evals = 1
    best = x.copy()
    fb = fc
    vb = vc
    k = np.zeros(d)
    temp = np.empty(d)
    y = np.empty(d)
    trial = np.empty(d)
    probe = np.empty(d)
    sens = np.empty(d)
    ring = np.empty(stall)
    accepted = 0
    it = 0
    while evals < cap:
        tmax = 0.0
        for i in range(d):
            temp[i] = t0 * 0.95 ** k[i]
            tmax = max(tmax, temp[i])
        norm = 0.0
        for i in range(d):
            u1 = uniform(rng)
            u2 = uniform(rng)
            y[i] = math.sqrt(-2.0 * math.log(1.0 - u1)) * math.cos(2.0 * math.pi * u2)
            norm += y[i] * y[i]
        norm = math.sqrt(norm) if norm > 0.0 else 1.0
        for i in range(d):
            s = temp[i] if fast else math.sqrt(temp[i])
            v = x[i] + s * y[i] / norm
            if v < lo[i]:
                v = lo[i] + uniform(rng) * (x[i] - lo[i])
            elif v > hi[i]:
                v = hi[i] - uniform(rng) * (hi[i] - x[i])
            trial[i] = v
        ft, vt = evaluate(kind, trial, ctx)
        evals += 1
        accept = _better_or_equal(ft, vt, fc, vc)
        if not accept and vt == vc and tmax > 0.0:
            z = (ft - fc) / tmax
            accept = z < 700.0 and uniform(rng) < 1.0 / (1.0 + math.exp(z))
        if accept:
            x[:] = trial
            fc = ft
            vc = vt
            accepted += 1
        if _better_or_equal(fc, vc, fb, vb) and (vc < vb or fc < fb):
            best[:] = x
            fb = fc
            vb = vc
        for i in range(d):
            k[i] += 1.0
        if accept and reanneal > 0 and accepted % reanneal == 0 and evals + d <= cap:
            smax = 0.0
            for i in range(d):
                probe[:] = x
                h = 1e-6 * (hi[i] - lo[i])
                probe[i] = x[i] + h if x[i] + h <= hi[i] else x[i] - h
                fp, _vp = evaluate(kind, probe, ctx)
                evals += 1
                step = probe[i] - x[i]   # 0 on a degenerate dimension (lo == hi): no slope to measure
                g = (fp - fc) / step if step != 0.0 and math.isfinite(fp) and math.isfinite(fc) else 0.0
                sens[i] = abs(g) * (hi[i] - lo[i])
                smax = max(smax, sens[i])
            for i in range(d):
                if sens[i] > 0.0 and smax > 0.0:
                    kk = math.log(t0 / temp[i] * smax / sens[i])
                    k[i] = kk if kk > 0.0 else 0.0
        slot = it % stall
        if it >= stall and (ring[slot] - fb) < ftol * stall * max(1.0, abs(fb)):
            it += 1
            break
        ring[slot] = fb
        it += 1
    return best, fb, vb, evals


def sa_hyper(T0: float = 100.0, max_evals: int = 0, stall_iters: int = 0, ftol: float = 1e-6,
             reanneal: int = 100, step: str = "fast") -> np.ndarray:
    """Hyper vector of `simulated_annealing` (MATLAB defaults); step "fast" (default, length T) or "sqrt"."""
    if T0 <= 0 or max_evals < 0 or stall_iters < 0 or ftol < 0 or reanneal < 0:
        raise ValueError("T0 must be > 0; max_evals, stall_iters, ftol, reanneal >= 0")
    if step not in ("sqrt", "fast"):
        raise ValueError(f"step must be sqrt or fast, got {step!r}")
    return np.array([T0, max_evals, stall_iters, ftol, reanneal, 0.0 if step == "sqrt" else 1.0], dtype=np.float64)
