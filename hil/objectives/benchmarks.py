"""Benchmark objective functions F1-F7 of paper 001 (section 2.3) as numba kernels (x: float64[n]) -> float.

The Python registry `FUNCTIONS` (name -> `Benchmark`: kind, bounds, minimum value, minimiser,
allowed n) and the precision index P of eq. 13 are at the end of this module. The paper's
Tables 1-5 (bounds) are figures missing from the text; the domains are the standard ones of the
literature, named per function in `Benchmark.source`.
"""

import math
from collections.abc import Callable
from dataclasses import dataclass

import numba as nb
import numpy as np

from hil.objectives.kinds import KINDS


@nb.njit(cache=True)
def rosenbrock(x):
    """F1, Rosenbrock: sum 100 (x_{i+1} - x_i^2)^2 + (1 - x_i)^2; minimum 0 at x = 1."""
    s = 0.0
    for i in range(x.shape[0] - 1):
        s += 100.0 * (x[i + 1] - x[i] * x[i]) ** 2 + (1.0 - x[i]) ** 2
    return s


@nb.njit(cache=True)
def parabolic(x):
    """F2, parabolic (sphere): sum x_i^2; minimum 0 at x = 0."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * x[i]
    return s


@nb.njit(cache=True)
def goldstein_price_paper(x):
    """F3 as printed in paper 001, eq. 7: A(x) (30 + (2x1 - 3x2)^2) B(x), n = 2.

    A = 1 + (x1 + x2 + 1)^2 (19 - 14x1 + 3x1^2 - 14x2 + 6x1x2 + 3x2^2) and
    B = 18 - 32x1 + 12x1^2 + 48x2 - 36x1x2 + 27x2^2. The bracket differs from the textbook
    Goldstein-Price ([30 + (2x1 - 3x2)^2 B]); B can be negative, and the minimum on [-2, 2]^2 is
    -1.0156e5 at (-1.7693, -2), the values of the paper's Tables 10-12.
    """
    x1 = x[0]
    x2 = x[1]
    a = 1.0 + (x1 + x2 + 1.0) ** 2 * (19.0 - 14.0 * x1 + 3.0 * x1 * x1 - 14.0 * x2 + 6.0 * x1 * x2 + 3.0 * x2 * x2)
    b = 18.0 - 32.0 * x1 + 12.0 * x1 * x1 + 48.0 * x2 - 36.0 * x1 * x2 + 27.0 * x2 * x2
    return a * (30.0 + (2.0 * x1 - 3.0 * x2) ** 2) * b


@nb.njit(cache=True)
def goldstein_price(x):
    """Textbook Goldstein-Price (n = 2): minimum 3 at (0, -1) on [-2, 2]^2."""
    x1 = x[0]
    x2 = x[1]
    a = 1.0 + (x1 + x2 + 1.0) ** 2 * (19.0 - 14.0 * x1 + 3.0 * x1 * x1 - 14.0 * x2 + 6.0 * x1 * x2 + 3.0 * x2 * x2)
    b = 18.0 - 32.0 * x1 + 12.0 * x1 * x1 + 48.0 * x2 - 36.0 * x1 * x2 + 27.0 * x2 * x2
    return a * (30.0 + (2.0 * x1 - 3.0 * x2) ** 2 * b)


@nb.njit(cache=True)
def schaffer(x):
    """F4, eq. 8 as printed: 0.5 - (sin^2 r - 0.5) / (1 + 0.001 r^2)^2 with r^2 = x1^2 + x2^2.

    Minimum 0.0024559 on the circle r* = 1.5692 (the paper's r*).
    """
    r2 = x[0] * x[0] + x[1] * x[1]
    s = math.sin(math.sqrt(r2))
    return 0.5 - (s * s - 0.5) / (1.0 + 0.001 * r2) ** 2


@nb.njit(cache=True)
def step(x):
    """F5, eq. 9: sum floor(x_i); minimum -6 n on [-5.12, 5.12]^n, reached for all x_i < -5."""
    s = 0.0
    for i in range(x.shape[0]):
        s += math.floor(x[i])
    return s


@nb.njit(cache=True)
def schwefel(x):
    """F6, eq. 10, normalised Schwefel: -(1/n) sum x_i sin(sqrt|x_i|); minimum -418.9829 at 420.9687."""
    s = 0.0
    for i in range(x.shape[0]):
        s += x[i] * math.sin(math.sqrt(abs(x[i])))
    return -s / x.shape[0]


@nb.njit(cache=True)
def rastrigin(x):
    """F7, eq. 11: 10 n + sum (x_i^2 - 10 cos(2 pi x_i)); minimum 0 at x = 0."""
    s = 10.0 * x.shape[0]
    for i in range(x.shape[0]):
        s += x[i] * x[i] - 10.0 * math.cos(2.0 * math.pi * x[i])
    return s


# --- Registry: name -> kind, bounds, minimum, minimiser, allowed n ---------------------------------

F3_XSTAR = (-1.7692967415657512, -2.0)
F3_FSTAR = -101562.06263117016
F4_RSTAR = 1.569230959473072
F4_FSTAR = 0.0024558581714967387
F6_XSTAR = 420.968746
F6_FSTAR = -418.9828872724338


@dataclass(frozen=True)
class Benchmark:
    """A benchmark problem. Bounds are the same interval [lo, hi] for every variable."""

    label: str              # F1..F7 (paper 001) or "" for extras
    problem: str            # name in hil.objectives.kinds.KINDS
    lo: float
    hi: float
    f_star: Callable[[int], float]                  # minimum value for n variables
    x_star: Callable[[np.ndarray], np.ndarray]      # the minimiser nearest to a point x (sets: F4, F5)
    n_min: int = 1
    n_max: int | None = None                        # None: any n >= n_min
    source: str = ""

    @property
    def kind(self) -> int:
        return KINDS[self.problem]

    def bounds(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) float64[n] of the search box; ValueError for an n the function is not defined for."""
        self.check_n(n)
        return np.full(n, self.lo), np.full(n, self.hi)

    def check_n(self, n: int) -> None:
        if n < self.n_min or (self.n_max is not None and n > self.n_max):
            allowed = f"n = {self.n_min}" if self.n_max == self.n_min else f"n >= {self.n_min}"
            raise ValueError(f"{self.label or self.problem} is defined for {allowed}, got n = {n}")


def _const(v):
    return lambda x: np.full(np.asarray(x).shape[0], float(v))


def _f4_star(x):
    """Radial projection of x onto the circle r = r* (the nearest global minimiser of F4)."""
    x = np.asarray(x, dtype=np.float64)
    r = float(np.hypot(x[0], x[1]))
    if r == 0.0:
        return np.array([F4_RSTAR, 0.0])
    return x * (F4_RSTAR / r)


def _f5_star(x):
    """A point of the minimiser set [-5.12, -5)^n of F5 within 1e-9 of the nearest one to x."""
    x = np.asarray(x, dtype=np.float64)
    return np.where(x < -5.0, x, -5.0 - 1e-9)


FUNCTIONS: dict[str, Benchmark] = {
    "F1": Benchmark("F1", "rosenbrock", -2.048, 2.048, lambda n: 0.0, _const(1.0), 2, None,
                    "De Jong (1975) F2 domain, as in Molga & Smutnicki (2005) 2.5 and Jamil & Yang (2013)"),
    "F2": Benchmark("F2", "parabolic", -5.12, 5.12, lambda n: 0.0, _const(0.0), 1, None,
                    "paper 001 section 2.3 (De Jong 1975 F1)"),
    "F3": Benchmark("F3", "goldstein_price_paper", -2.0, 2.0, lambda n: F3_FSTAR, lambda x: np.array(F3_XSTAR),
                    2, 2, "Goldstein-Price domain [-2, 2]^2 of Jamil & Yang (2013) no. 58; eq. 7 as printed"),
    "F4": Benchmark("F4", "schaffer", -100.0, 100.0, lambda n: F4_FSTAR, _f4_star, 2, 2,
                    "Schaffer domain [-100, 100]^2 of Jamil & Yang (2013) nos. 112-115; eq. 8 as printed"),
    "F5": Benchmark("F5", "step", -5.12, 5.12, lambda n: -6.0 * n, _f5_star, 1, None,
                    "De Jong (1975) F3 step function domain [-5.12, 5.12]^n (Molga & Smutnicki 2005)"),
    "F6": Benchmark("F6", "schwefel", -500.0, 500.0, lambda n: F6_FSTAR, _const(F6_XSTAR), 1, None,
                    "Schwefel 2.26 domain [-500, 500]^n of Jamil & Yang (2013) no. 128"),
    "F7": Benchmark("F7", "rastrigin", -5.0, 5.0, lambda n: 0.0, _const(0.0), 1, None,
                    "paper 001 Table 6 (the literature uses [-5.12, 5.12], Jamil & Yang 2013)"),
    "goldstein_price": Benchmark("", "goldstein_price", -2.0, 2.0, lambda n: 3.0, lambda x: np.array([0.0, -1.0]),
                                 2, 2, "textbook Goldstein-Price, Jamil & Yang (2013) no. 58"),
}


def get(name: str) -> Benchmark:
    """The benchmark `name` (F1..F7, case-insensitive, or goldstein_price); ValueError otherwise."""
    key = name.upper() if name.upper() in FUNCTIONS else name
    if key not in FUNCTIONS:
        raise ValueError(f"unknown benchmark function {name!r}; known: {', '.join(FUNCTIONS)}")
    return FUNCTIONS[key]


def precision_index(x, name: str) -> float:
    """P of eq. 13: sum |x_i - x*_i| / sum |hi_i - lo_i|, with x* the minimiser nearest to x."""
    b = get(name)
    x = np.asarray(x, dtype=np.float64)
    lo, hi = b.bounds(x.shape[0])
    return float(np.sum(np.abs(x - b.x_star(x))) / np.sum(np.abs(hi - lo)))
