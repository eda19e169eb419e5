"""Benchmark functions F1-F7 of paper 001 (eqs. 5-11), their registry and the precision index P (eq. 13)."""

import math

import numpy as np
import pytest

from hil.objectives import benchmarks as B
from hil.objectives.dispatch import KINDS, evaluate

CTX = np.zeros(1)


def f(name, x):
    return evaluate(B.get(name).kind, np.asarray(x, dtype=np.float64), CTX)[0]


def test_hand_values():
    assert f("F1", [0.0, 0.0]) == 1.0 and f("F1", [1.0, 2.0]) == 100.0
    assert f("F2", [1.0, -2.0, 3.0]) == 14.0
    # F3 as printed: A(0,0) = 1 + 1 * 19 = 20, (30 + 0) * B(0,0) = 30 * 18 -> 10800
    assert f("F3", [0.0, 0.0]) == 10800.0
    assert f("goldstein_price", [0.0, 0.0]) == 600.0 and f("goldstein_price", [0.0, -1.0]) == 3.0
    assert f("F4", [0.0, 0.0]) == 1.0
    assert f("F5", [-5.5, 0.3]) == -6.0 and f("F5", [-5.0, 4.99]) == -1.0
    assert f("F6", [0.0, 0.0]) == 0.0
    assert f("F7", [1.0, 0.0]) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("name", list(B.FUNCTIONS))
@pytest.mark.parametrize("n", [2, 5])
def test_minimum_at_minimiser_and_below_a_grid(name, n):
    b = B.get(name)
    if b.n_max is not None and n > b.n_max:
        with pytest.raises(ValueError, match="defined for"):
            b.bounds(n)
        return
    lo, hi = b.bounds(n)
    probe = np.full(n, 0.3 * lo[0] + 0.7 * hi[0])
    xs = b.x_star(probe)
    assert np.all((xs >= lo) & (xs <= hi))
    assert f(name, xs) == pytest.approx(b.f_star(n), rel=1e-9, abs=1e-9)
    # no point of a 101-per-axis grid over the first two variables (others at the minimiser) is lower
    g = np.linspace(lo[0], hi[0], 101)
    x = xs.copy()
    low = math.inf
    for a in g:
        for c in g:
            x[0], x[1] = a, c
            low = min(low, f(name, x))
    assert low >= b.f_star(n) - 1e-9 * max(1.0, abs(b.f_star(n)))


def test_paper_minima():
    assert B.F3_FSTAR == pytest.approx(-1.0156e5, rel=1e-4)           # Table 12
    assert B.F3_XSTAR[0] == pytest.approx(-1.7693, abs=1e-4)          # Table 10
    assert B.F4_RSTAR == pytest.approx(1.5692, abs=1e-4)              # section 2.3
    assert B.F6_FSTAR == pytest.approx(-418.9828, abs=1e-4) and B.F6_XSTAR == pytest.approx(420.9687, abs=1e-4)
    # F4: every point of the circle r* is a minimiser
    for t in (0.0, 1.0, 2.5):
        assert f("F4", [B.F4_RSTAR * math.cos(t), B.F4_RSTAR * math.sin(t)]) == pytest.approx(B.F4_FSTAR, abs=1e-12)


def test_precision_index():
    assert B.precision_index([0.0, 0.0], "F2") == 0.0
    assert B.precision_index([0.1, -0.2], "F2") == pytest.approx(0.3 / 20.48)
    assert B.precision_index([B.F4_RSTAR, 0.0], "F4") == pytest.approx(0.0, abs=1e-15)
    assert B.precision_index([0.0, 2 * B.F4_RSTAR], "F4") == pytest.approx(B.F4_RSTAR / 400.0)
    assert B.precision_index([-5.1, -5.05], "F5") == 0.0
    assert B.precision_index([-4.0, -5.05], "F5") == pytest.approx(1.0 / 20.48)
    # Table 11 F6 row: (420.9641, 420.9719) -> (0.0046 + 0.0032) / 2000
    assert B.precision_index([420.9641, 420.9719], "F6") == pytest.approx(0.0078 / 2000, rel=1e-3)


def test_registry():
    assert [k for k in B.FUNCTIONS if k.startswith("F")] == [f"F{i}" for i in range(1, 8)]
    for b in B.FUNCTIONS.values():
        assert b.problem in KINDS and b.lo < b.hi and b.source
    assert B.get("f7") is B.FUNCTIONS["F7"]
    with pytest.raises(ValueError, match="unknown benchmark function 'F8'"):
        B.get("F8")
    with pytest.raises(ValueError, match="n = 2"):
        B.get("F3").bounds(3)
    with pytest.raises(ValueError, match="n >= 2"):
        B.get("F1").bounds(1)


def test_non_finite_is_infeasible():
    assert evaluate(KINDS["rastrigin"], np.array([np.inf, 0.0]), CTX) == (math.inf, 1.0)
