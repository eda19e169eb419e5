"""Explicit-state random numbers for numba kernels.

Every random draw in the bench goes through these functions, so a run is repeated bit for bit
from its seed and resumed from a recorded state. The generator is SplitMix64 (Steele, Lea and
Flood 2014): the whole state is one uint64, kept in a 1-element array so kernels can advance it.
`hash_uniform` is the counter-based form (a pure function of seed and counter), used where the
same draw must come out whatever order the caller asks for it in (measurement noise per step).
"""

import numba as nb
import numpy as np

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0  # 2**-53


@nb.njit(cache=True, inline="always")
def _mix(z):
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@nb.njit(cache=True)
def next_u64(state):
    """Advance `state` (uint64[1]) and return the next 64-bit output."""
    state[0] = state[0] + _GAMMA
    return _mix(state[0])


@nb.njit(cache=True, inline="always")
def uniform_at(s):
    """(next state, uniform in [0, 1)) from the state value s (uint64): `uniform` for a kernel that
    keeps the state in a local variable through its loop and stores it back (the same draws; the
    state then stays in a register instead of going through memory at every draw)."""
    s = s + _GAMMA
    return s, float(_mix(s) >> _S11) * _INV53


@nb.njit(cache=True, inline="always")
def randint_at(s, n):
    """(next state, integer uniform in [0, n)) from the state value s: `randint` on a local state."""
    s, u = uniform_at(s)
    k = int(u * n)
    return s, (k if k < n else n - 1)


@nb.njit(cache=True)
def uniform(state):
    """Next float64 uniform in [0, 1) from `state` (uint64[1])."""
    state[0], u = uniform_at(state[0])
    return u


@nb.njit(cache=True)
def randint(state, n):
    """Next integer uniform in [0, n) (n < 2**53)."""
    state[0], k = randint_at(state[0], n)
    return k


@nb.njit(cache=True)
def hash_uniform(seed, counter):
    """Uniform in [0, 1) as a pure function of (seed, counter), both uint64."""
    return float(_mix(seed + counter * _GAMMA) >> _S11) * _INV53


def new_state(seed: int, stream: int = 0) -> np.ndarray:
    """A generator state for `seed`, with independent `stream`s per consumer (tuner, plant)."""
    if seed < 0:
        raise ValueError(f"seed must be >= 0, got {seed}")
    s = np.array([(seed * 0x9E3779B97F4A7C15 + stream * 0xD1B54A32D192ED03) % 2**64], dtype=np.uint64)
    next_u64(s)  # decorrelate neighbouring seeds
    return s
