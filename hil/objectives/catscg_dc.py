"""CATSCG's two costs on the DC motor (paper 001, eq. 22, in the ratio form Theta), batched.

Theta = [Ra/La, K/La, 1/La, Bm/J, K/J, TL/J]; window states [ia (A), w (rad/s), integral (rad)].
Context layouts as in hil.objectives.catscg_bldc (same headers), with 3 state columns and 6 parameters.
"""

import math

import numba as nb
import numpy as np

from hil.models import dc
from hil.objectives.catscg_bldc import ID_HEADER, PRED_HEADER, PRED_SATURATE, constrain, sure_to_lose

N_STATE = 3
N_THETA = 6


@nb.njit(cache=True)
def dc_identification_costs(thetas, ctx, cost, viol):
    """Integral over the window of the squared current and speed errors of the model (eq. 15 for DC)."""
    m = thetas.shape[0]
    dt = ctx[1]
    n = int(ctx[2])
    backward = ctx[3] == 0.0
    s0 = ID_HEADER
    u0 = s0 + N_STATE * (n + 1)
    sign = -dt if backward else dt
    r = s0 + N_STATE * n if backward else s0
    x = np.empty((m, 2))
    for i in range(m):
        x[i, 0] = ctx[r]
        x[i, 1] = ctx[r + 1]
        cost[i] = 0.0
    for j in range(n):
        k = n - 1 - j if backward else j
        v = ctx[u0 + k]
        r = s0 + N_STATE * (k if backward else k + 1)
        a0, a1 = ctx[r], ctx[r + 1]
        for i in range(m):
            d0, d1 = dc.rates_theta(x[i, 0], x[i, 1], v, thetas[i])
            x[i, 0] += sign * d0
            x[i, 1] += sign * d1
            cost[i] += dt * ((a0 - x[i, 0]) ** 2 + (a1 - x[i, 1]) ** 2)
    for i in range(m):
        viol[i] = 0.0
        if not math.isfinite(cost[i]):
            cost[i] = math.inf
            viol[i] = 1.0


@nb.njit(cache=True, inline="always")
def drop_losers(active, n_active, cost, viol, bound, saturate):
    """Keep in active[:n] the rows not sure_to_lose, in order; returns n. (The DC kernel keeps its
    rows in place and steps the active ones through this index list.)"""
    n = 0
    for a in range(n_active):
        i = active[a]
        if not sure_to_lose(cost[i], viol[i], bound[i], saturate):
            active[n] = i
            n += 1
    return n


@nb.njit(cache=True)
def dc_prediction_costs(gains, ctx, cost, viol, bound):
    """Integral of the squared predicted speed error under PI gains (eqs. 19-25 for DC); bound as
    in hil.objectives.catscg_bldc.prediction_costs."""
    m = gains.shape[0]
    dt = ctx[1]
    n = int(ctx[2])
    u_min, u_max, mode = ctx[3], ctx[4], ctx[5]
    th = ctx[PRED_HEADER:PRED_HEADER + N_THETA]
    s = PRED_HEADER + N_THETA
    ref0 = s + N_STATE
    saturate = mode == PRED_SATURATE
    x = np.empty((m, N_STATE))
    active = np.arange(m)
    n_active = m
    for i in range(m):
        for c in range(N_STATE):
            x[i, c] = ctx[s + c]
        cost[i] = 0.0
        viol[i] = 0.0
    for k in range(n):
        ref = ctx[ref0 + k]
        for a in range(n_active):
            i = active[a]
            err = ref - x[i, 1]
            u, dv = constrain(gains[i, 0] * err + gains[i, 1] * x[i, 2], u_min, u_max, mode)
            viol[i] += dv
            d0, d1 = dc.rates_theta(x[i, 0], x[i, 1], u, th)
            x[i, 0] += dt * d0
            x[i, 1] += dt * d1
            x[i, 2] += dt * err
            cost[i] += dt * (ref - x[i, 1]) ** 2
        n_active = drop_losers(active, n_active, cost, viol, bound, saturate)
        if n_active == 0:
            break
    for i in range(m):
        if saturate:
            viol[i] = 0.0
        if not math.isfinite(cost[i]):
            cost[i] = math.inf
            viol[i] += 1.0


@nb.njit(cache=True)
def dc_prediction_lead(th, x0, gains, ref, pp, dt, u_min, u_max, mode):
    """State (3,) of the DC model under the PI law with the gains in force after len(ref) steps
    of dt (s) from x0 (latency compensation; pp unused, kept for a common signature)."""
    x = x0.copy()
    for k in range(ref.size):
        err = ref[k] - x[1]
        u, _dv = constrain(gains[0] * err + gains[1] * x[2], u_min, u_max, mode)
        d0, d1 = dc.rates_theta(x[0], x[1], u, th)
        x[0] += dt * d0
        x[1] += dt * d1
        x[2] += dt * err
    return x


@nb.njit(cache=True)
def dc_steady_load(th, states, pp):
    """Theta_6 (T_L/J) that makes the model's mean acceleration over the window zero (see
    costs.steady_load). states (n, 3) measured [ia, w, integral]; pp unused."""
    acc = 0.0
    for k in range(states.shape[0]):
        acc += th[4] * states[k, 0] - th[3] * states[k, 1]
    return acc / states.shape[0]
