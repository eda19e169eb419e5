"""The scenario's speed reference (rad/s), piecewise constant: ref_v[i] from ref_t[i] (s) on, and
ref_v[0] before ref_t[0]; read the same way by the drive's plant, the in-process run and the host."""

import numba as nb
import numpy as np


@nb.njit(cache=True, inline="always")
def reference_at(t, ref_t, ref_v):
    """The reference (rad/s) at time t (s) (ref_t strictly increasing). A binary search: a
    day-long profile costs no more."""
    lo, hi = 0, ref_t.shape[0]   # the last i with ref_t[i] <= t is in [lo - 1, hi)
    while lo < hi:
        mid = (lo + hi) // 2
        if t >= ref_t[mid]:
            lo = mid + 1
        else:
            hi = mid
    return ref_v[max(lo - 1, 0)]


@nb.njit(cache=True)
def reference_ahead(ref_t, ref_v, t0, step_s, n):
    """The reference at t0 + k step_s (s), k = 0..n-1: a tuning cycle's reference points."""
    out = np.empty(n)
    for k in range(n):
        out[k] = reference_at(t0 + k * step_s, ref_t, ref_v)
    return out
