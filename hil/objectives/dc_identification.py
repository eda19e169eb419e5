"""DC motor identification criterion of paper 001 (eq. 23) as a numba kernel over a packed record.

    C = sum_j ka |i_a,j - i_as,j| + kb |w_j - w_s,j|,   j = 1..D

i_a, w: the record (A, rad/s) sampled every m model steps of dt (s) after the voltage step at
t = 0; i_as, w_s: the forward-Euler response of eq. 22 with the candidate parameters from the
same initial state. The candidate x holds only the free parameters; the others come from the
context. Context layout (float64):

    [0] ka  [1] kb  [2] dt (s)  [3] m  [4] D  [5] v (V)  [6] ia0 (A)  [7] w0 (rad/s)
    [8:14]  p = [Ra, La, Bm, J, K, TL] (values of the fixed parameters)
    [14:20] index in x of each parameter, -1 when fixed
    [20:20+D] i_a record, [20+D:20+2D] w record
"""

import math

import numba as nb
import numpy as np

from hil.models.dc import rates
from hil.rng import uniform

HEADER = 20


@nb.njit(cache=True)
def _params(x, ctx, p):
    for k in range(6):
        idx = int(ctx[14 + k])
        p[k] = x[idx] if idx >= 0 else ctx[8 + k]


@nb.njit(cache=True)
def criterion_of_params(p, ctx):
    """C of eq. 23 for full physical parameters p[6]; inf when La or J <= 0 or the response blows up."""
    if p[1] <= 0.0 or p[3] <= 0.0:
        return math.inf
    ka = ctx[0]
    kb = ctx[1]
    dt = ctx[2]
    m = int(ctx[3])
    d = int(ctx[4])
    v = ctx[5]
    ia = ctx[6]
    w = ctx[7]
    # eq. 22 forward Euler with the divisions hoisted: ia' = ia + dt (v - Ra ia - K w) / La, ...
    ge = dt / p[1]
    gm = dt / p[3]
    ra = p[0]
    bm = p[2]
    k = p[4]
    tl = p[5]
    c = 0.0
    for j in range(d):
        for _ in range(m):
            dia = ge * (v - ra * ia - k * w)
            w += gm * (k * ia - bm * w - tl)
            ia += dia
        c += ka * abs(ctx[HEADER + j] - ia) + kb * abs(ctx[HEADER + d + j] - w)
    if not math.isfinite(c):
        return math.inf
    return c


@nb.njit(cache=True)
def identification_criterion(x, ctx):
    """(C of eq. 23, violation) of the free parameters x; violation 1 when the model is not finite."""
    p = np.empty(6)
    _params(x, ctx, p)
    c = criterion_of_params(p, ctx)
    if not math.isfinite(c):
        return math.inf, 1.0
    return c, 0.0


@nb.njit(cache=True)
def sampled_response(p, ia0, w0, v, dt, m, d, out):
    """Forward-Euler response of eq. 22 sampled every m steps of dt: out[j] = (i_a, w) at t = (j + 1) m dt."""
    ia = ia0
    w = w0
    for j in range(d):
        for _ in range(m):
            dia, dw = rates(ia, w, v, p)
            ia += dt * dia
            w += dt * dw
        out[j, 0] = ia
        out[j, 1] = w


@nb.njit(cache=True)
def add_gaussian(values, std, rng):
    """Add N(0, std^2) noise in place (Box-Muller over the SplitMix64 state `rng`)."""
    n = values.shape[0]
    for i in range(0, n, 2):
        u1 = uniform(rng)
        u2 = uniform(rng)
        r = math.sqrt(-2.0 * math.log(1.0 - u1))
        values[i] += std * r * math.cos(2.0 * math.pi * u2)
        if i + 1 < n:
            values[i + 1] += std * r * math.sin(2.0 * math.pi * u2)
