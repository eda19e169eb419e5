"""Chaotic maps with explicit state, as numba kernels.

Lozi map (paper 000, eqs. 29-31): z1' = 1 - a|z1| + b z2, z2' = z1, with a = 1.7, b = 0.5, and
the normalisation of eq. 31 with z1 in [-1.29, 1.35]. State is a float64[2] array [z1, z2] that
the caller keeps, so the orbit carries over from one optimiser call to the next.

Paper 001 (section 2.2) adds the logistic (r = 4), tent (mu = 1.9999), sine (lambda = 1) and
quadratic maps; each has an integer id (`MAPS`) and a float64[2] state, and `chaos01(map_id,
state)` returns the next value in [0, 1] of any of them (Lozi included), so the COA kernels pick a
map per carrier wave.
"""

import math

import numba as nb
import numpy as np

from hil.rng import uniform

LOZI_A = 1.7
LOZI_B = 0.5
LOZI_Z1_MIN = -1.29
LOZI_Z1_MAX = 1.35


@nb.njit(cache=True)
def lozi_step(state):
    """Advance the Lozi state [z1, z2] one iteration (eq. 29); return the new z1."""
    z1 = 1.0 - LOZI_A * abs(state[0]) + LOZI_B * state[1]
    state[1] = state[0]
    state[0] = z1
    return z1


@nb.njit(cache=True)
def lozi01(state):
    """Next Lozi value normalised into [0, 1] (eq. 31), clipped at the bounds."""
    z = (lozi_step(state) - LOZI_Z1_MIN) / (LOZI_Z1_MAX - LOZI_Z1_MIN)
    if z < 0.0:
        return 0.0
    if z > 1.0:
        return 1.0
    return z


@nb.njit(cache=True)
def lozi_seed(rng, state, burn_in):
    """Random initial condition in [-0.5, 0.5]^2 from `rng`, then `burn_in` iterations onto the attractor."""
    state[0] = uniform(rng) - 0.5
    state[1] = uniform(rng) - 0.5
    for _ in range(burn_in):
        lozi_step(state)


def new_lozi_state(rng: np.ndarray, burn_in: int = 100) -> np.ndarray:
    """A Lozi state drawn from the generator `rng` (uint64[1]), as at t = 0 of a run."""
    s = np.zeros(2)
    lozi_seed(rng, s, burn_in)
    return s


# --- One-dimensional maps of paper 001, section 2.2 (eqs. 1-4) ------------------------------------
#
# Every map keeps its orbit in a float64[2] state [x, aux] (aux is used by Lozi only) and returns
# the next value normalised into [0, 1], so a carrier wave is `lo + (hi - lo) * value` for any map.
# Integer ids let the optimiser kernels pick a map per carrier wave without jitted-function args.

LOGISTIC = 0
TENT = 1
SINE = 2
QUADRATIC = 3
LOZI = 4
MAPS = {"logistic": LOGISTIC, "tent": TENT, "sine": SINE, "quadratic": QUADRATIC, "lozi": LOZI}
MAP_NAMES = {v: k for k, v in MAPS.items()}

LOGISTIC_R = 4.0       # eq. 1, fully chaotic
TENT_MU = 1.9999       # eq. 3, the value of the paper's tests (mu = 2 collapses to 0 in binary floats)
SINE_LAMBDA = 1.0      # eq. 4
QUADRATIC_C = 2.0      # eq. 2 read with c = 2: y' = y^2 - 2 (see quadratic_step)
_KICK = 0.2718281828459045  # deterministic restart of an orbit that fell on a fixed point (0 or 1)


@nb.njit(cache=True)
def logistic_step(state):
    """Logistic map x' = r x (1 - x), r = 4 (eq. 1); state[0] in (0, 1); returns x'."""
    x = LOGISTIC_R * state[0] * (1.0 - state[0])
    if not (0.0 < x < 1.0):  # 0 and 1 are absorbing in floating point
        x = _KICK
    state[0] = x
    return x


@nb.njit(cache=True)
def tent_step(state):
    """Tent map x' = mu x (x < 1/2), mu (1 - x) (x >= 1/2), mu = 1.9999 (eq. 3); returns x'."""
    x = state[0]
    x = TENT_MU * x if x < 0.5 else TENT_MU * (1.0 - x)
    if not (0.0 < x < 1.0):
        x = _KICK
    state[0] = x
    return x


@nb.njit(cache=True)
def sine_step(state):
    """Sine map x' = lambda sin(pi x), lambda = 1 (eq. 4); returns x' in [0, 1]."""
    x = SINE_LAMBDA * math.sin(math.pi * state[0])
    if not (0.0 < x <= 1.0):
        x = _KICK
    state[0] = x
    return x


@nb.njit(cache=True)
def quadratic_step(state):
    """Quadratic map y' = y^2 - c with c = 2 on [-2, 2] (eq. 2); returns (y' + 2) / 4 in [0, 1].

    Eq. 2 prints c = -2, i.e. y' = y^2 + 2, which diverges from every start. With c = 2 (the sign
    of c read as the typo) the map is the chaotic Chebyshev map y = 2 cos t -> 2 cos 2t, whose
    ergodic area is the [-2, 2] of the text and Figure 2; state[0] holds the raw y. Note: every
    fully chaotic real quadratic map is conjugate to the logistic map; normalised, this one is
    x' = 1 - 4 x (1 - x), the mirror image of eq. 1, so it differs from the logistic map only in
    its orbits, not in its statistics.
    """
    y = state[0] * state[0] - QUADRATIC_C
    if not (-2.0 < y < 2.0):  # y = 2 is absorbing (and -2 maps onto it)
        y = 4.0 * _KICK - 2.0
    state[0] = y
    return 0.25 * (y + 2.0)


@nb.njit(cache=True)
def chaos01(map_id, state):
    """Next value in [0, 1] of map `map_id` (LOGISTIC, TENT, SINE, QUADRATIC, LOZI) advancing state[2]."""
    if map_id == LOGISTIC:
        return logistic_step(state)
    if map_id == TENT:
        return tent_step(state)
    if map_id == SINE:
        return sine_step(state)
    if map_id == QUADRATIC:
        return quadratic_step(state)
    return lozi01(state)


@nb.njit(cache=True)
def chaos_init(map_id, state, x0):
    """Put state[2] of map `map_id` at the normalised start x0 in (0, 1) (raw y = 4 x0 - 2 for quadratic)."""
    if map_id == QUADRATIC:
        state[0] = 4.0 * x0 - 2.0
    elif map_id == LOZI:
        state[0] = LOZI_Z1_MIN + x0 * (LOZI_Z1_MAX - LOZI_Z1_MIN)
    else:
        state[0] = x0
    state[1] = 0.0


@nb.njit(cache=True)
def chaos_orbit(map_id, state, out):
    """Fill out[k] with the next len(out) normalised values of the map, advancing state."""
    for k in range(out.shape[0]):
        out[k] = chaos01(map_id, state)


def map_id(name) -> int:
    """Integer id of a map given by name (logistic, tent, sine, quadratic, lozi) or id; ValueError otherwise."""
    if isinstance(name, (int, np.integer)) and int(name) in MAP_NAMES:
        return int(name)
    if isinstance(name, str) and name.lower() in MAPS:
        return MAPS[name.lower()]
    raise ValueError(f"unknown chaotic map {name!r}; known: {', '.join(MAPS)}")


def new_map_state(name, x0: float = 0.1) -> np.ndarray:
    """A float64[2] state of map `name` starting at the normalised value x0 in (0, 1)."""
    if not 0.0 < float(x0) < 1.0:
        raise ValueError(f"initial value must be in (0, 1), got {x0}")
    s = np.zeros(2)
    chaos_init(map_id(name), s, float(x0))
    return s


def orbit(name, x0: float, n: int, state: np.ndarray | None = None) -> np.ndarray:
    """The next n normalised values of map `name` from x0 (or from `state`, which is advanced)."""
    s = new_map_state(name, x0) if state is None else state
    out = np.empty(int(n))
    chaos_orbit(map_id(name), s, out)
    return out
