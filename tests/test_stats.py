"""hil.campaign.stats: the tests scipy has agree with scipy; what we wrote reproduces published values.

Published values used:
- paper 000 (shared/seeds/000_dfc378b372e6c9a2.txt), section 4.2: Table 5 (R+, R-, p of the exact two-sided
  Wilcoxon test, n = 30; the p-values printed with 4 decimals are truncated, not rounded), Table 6, Table 7
  (average ranks, chi-square, p), Table 8 (z, unadjusted, Holm, Shaffer, Bergmann for k = 4, N = 30) and Table 9.
- Demsar (2006), "Statistical comparisons of classifiers over multiple data sets", JMLR 7:1-30, section 3.2.2
  and Table 6 (four C4.5 variants on 14 data sets): average ranks 3.143, 2.000, 2.893, 1.964, chi2_F = 9.28,
  F_F = 3.69 - the worked Friedman example that Garcia & Herrera (2008) build on.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy import stats as st

from hil.campaign import stats as S
from hil.campaign.tables import PAPER

NAMES = ["catscg", "ode", "oga", "opso"]

# paper 000, Table 5: (first, second): (R+, R-, printed p), as hil.campaign.tables prints it beside ours
TABLE5 = PAPER["table5"]
TABLE6 = {"noc": {"catscg": 3, "ode": 1, "oga": 1, "opso": 0}, "doc": {"catscg": 3, "ode": 1, "oga": 1, "opso": 0}}
# paper 000, Table 7: printed average ranks (3 decimals), chi-square, p
TABLE7 = {"noc": ([1.667, 2.667, 2.4, 3.267], 23.76, 2.8034e-5), "doc": ([1.9, 2.467, 2.267, 3.367], 21.0, 1.0528e-4)}
# paper 000, Table 8: unadjusted, Holm, Shaffer, Bergmann, z, pairs in itertools.combinations order
TABLE8 = {
    "noc": [(2.6998e-3, 1.3499e-2, 8.0994e-3, 8.0994e-3, -3.0), (2.7807e-2, 8.3421e-2, 8.3421e-2, 5.5614e-2, -2.2),
            (1.5867e-6, 9.5199e-6, 9.5199e-6, 9.5199e-6, -4.8), (4.2371e-1, 4.2371e-1, 4.2371e-1, 4.2371e-1, 0.8),
            (7.1861e-2, 1.4372e-1, 1.4372e-1, 7.1861e-2, -1.8), (9.3224e-3, 3.7290e-2, 2.7967e-2, 2.7967e-2, -2.6)],
    "doc": [(8.9131e-2, 2.6739e-1, 2.6739e-1, 2.6739e-1, -1.7), (2.7133e-1, 5.4266e-1, 5.4266e-1, 2.7133e-1, -1.1),
            (1.0825e-5, 6.4951e-5, 6.4951e-5, 6.4951e-5, -4.4), (5.4851e-1, 5.4851e-1, 5.4851e-1, 5.4851e-1, 0.6),
            (6.9339e-3, 2.7736e-2, 2.0802e-2, 1.3868e-2, -2.7), (9.6685e-4, 4.8342e-3, 2.9005e-3, 2.9005e-3, -3.3)],
}
TABLE9 = {"noc": {"catscg": 9, "ode": 0, "oga": 4, "opso": 0}, "doc": {"catscg": 4, "ode": 4, "oga": 4, "opso": 0}}


def _exact_ranks(printed, n):
    """The printed average ranks are rounded to 3 decimals; without ties they are multiples of 1/N."""
    return [round(r * n) / n for r in printed]


def _pair_with(r_plus: int, n: int = 30):
    """(a, b) of n pairs whose differences have ranks 1..n and the first is better on ranks summing to r_plus."""
    better, left = set(), r_plus
    for r in range(n, 0, -1):
        if r <= left:
            better.add(r)
            left -= r
    assert left == 0
    b = np.full(n, 100.0)
    d = np.array([-float(r) if r in better else float(r) for r in range(1, n + 1)])
    return b + d, b


# ------------------------------------------------------------------------------ agreement with scipy

@pytest.mark.parametrize("n", [6, 30, 60])
def test_wilcoxon_agrees_with_scipy(n):
    rng = np.random.default_rng(n)
    for _ in range(20):
        a = rng.normal(25, 0.6, n)
        b = a + rng.normal(0.2, 0.5, n)
        w = S.wilcoxon_pair(a, b)
        ref = st.wilcoxon(a, b, alternative="two-sided")
        assert w["r_plus"] + w["r_minus"] == n * (n + 1) / 2
        assert abs(min(w["r_plus"], w["r_minus"]) - ref.statistic) <= 1e-12
        assert abs(w["p"] - ref.pvalue) <= 1e-12


def test_signed_ranks_direction():
    # the first is better (smaller) on all three pairs: R+ takes every rank
    assert S.signed_ranks([1.0, 2.0, 3.0], [2.0, 4.0, 6.0]) == (6.0, 0.0, 3)
    assert S.signed_ranks([2.0, 4.0, 6.0], [1.0, 2.0, 3.0]) == (0.0, 6.0, 3)
    w = S.wilcoxon_pair(*_pair_with(451))
    assert w["winner"] == 0 and w["r_plus"] == 451


@pytest.mark.parametrize("shape", [(30, 4), (10, 3), (50, 6)])
def test_friedman_ranks_agree_with_scipy(shape):
    rng = np.random.default_rng(sum(shape))
    for _ in range(10):
        m = rng.normal(0, 1, shape) + np.linspace(0, 0.5, shape[1])
        names = [f"s{j}" for j in range(shape[1])]
        fr = S.friedman(m, names)
        ref = st.friedmanchisquare(*m.T)
        mine = S.friedman_from_ranks(list(fr["ranks"].values()), shape[0])
        assert abs(mine["statistic"] - ref.statistic) <= 1e-12 * max(1.0, ref.statistic)
        assert abs(mine["p"] - ref.pvalue) <= 1e-12
        assert abs(fr["p"] - ref.pvalue) <= 1e-12
        assert sum(fr["ranks"].values()) == pytest.approx(shape[1] * (shape[1] + 1) / 2, abs=1e-12)


def test_holm_hand_case_and_statsmodels():
    assert S.holm([0.01, 0.04, 0.03]) == pytest.approx([0.03, 0.06, 0.06])
    assert S.holm([0.5, 0.9]) == pytest.approx([1.0, 1.0])
    from statsmodels.stats import multitest as sm  # in the dev extra: a cross-check that runs, never skips
    rng = np.random.default_rng(3)
    for _ in range(20):
        p = rng.uniform(0, 0.2, 6) ** 2
        assert S.holm(p) == pytest.approx(sm.multipletests(p, method="holm")[1], abs=1e-15)


# ------------------------------------------------------------------------------ paper 000, Tables 5-9

@pytest.mark.parametrize("cond", ["noc", "doc"])
def test_paper_table5_pvalues_and_table6_wins(cond):
    wins = dict.fromkeys(NAMES, 0)
    for (first, second), (r_plus, r_minus, printed) in TABLE5[cond].items():
        assert r_plus + r_minus == 465
        w = S.wilcoxon_pair(*_pair_with(r_plus))
        assert (w["r_plus"], w["r_minus"]) == (r_plus, r_minus)
        if printed >= 1e-4 and printed < 1:  # printed as 0.xxxx: truncated to 4 decimals
            assert math.floor(w["p"] * 1e4) / 1e4 == pytest.approx(printed, abs=1e-12), (first, second, w["p"])
        if printed < 1e-4 or "e" in repr(printed):  # printed with 5 significant digits
            assert w["p"] == pytest.approx(printed, rel=1e-4), (first, second, w["p"])
        if w["winner"] is not None:
            wins[(first, second)[w["winner"]]] += 1
    assert wins == TABLE6[cond]


@pytest.mark.parametrize("cond", ["noc", "doc"])
def test_paper_table7_statistic_from_its_ranks(cond):
    printed, chi2, p = TABLE7[cond]
    fr = S.friedman_from_ranks(_exact_ranks(printed, 30), 30)
    assert fr["statistic"] == pytest.approx(chi2, abs=5e-3)
    assert fr["p"] == pytest.approx(p, rel=1e-4)


@pytest.mark.parametrize("cond", ["noc", "doc"])
def test_paper_table8_posthoc_columns_and_table9_wins(cond):
    ranks = _exact_ranks(TABLE7[cond][0], 30)
    rows = S.posthoc(ranks, 30, NAMES)
    assert [(r["first"], r["second"]) for r in rows] == list(itertools.combinations(NAMES, 2))
    for r, (unadj, holm, shaffer, bergmann, z) in zip(rows, TABLE8[cond], strict=True):
        assert r["z"] == pytest.approx(z, abs=5e-3)
        # printed with 5 significant digits
        for m, v in (("unadjusted", unadj), ("holm", holm), ("shaffer", shaffer), ("bergmann", bergmann)):
            assert r[m] == pytest.approx(v, rel=6e-5), (cond, r["first"], r["second"], m, r[m], v)
    assert S.posthoc_wins(rows, NAMES) == TABLE9[cond]


# ------------------------------------------------------------------------------ Demsar (2006) and structure

DEMSAR_TABLE6_RANKS = np.array([  # Demsar 2006, Table 6: ranks of C4.5, C4.5+m, C4.5+cf, C4.5+m+cf on 14 data sets
    [4, 3, 2, 1], [1, 2, 3, 4], [4, 1, 2, 3], [4, 1, 3, 2], [4, 2, 3, 1], [1, 2.5, 4, 2.5], [3, 2, 4, 1],
    [2.5, 2.5, 4, 1], [4, 3, 2, 1], [2.5, 2.5, 2.5, 2.5], [4, 2.5, 1, 2.5], [3, 2, 4, 1], [4, 1, 2, 3], [3, 1, 4, 2],
])


def test_demsar_2006_friedman_example():
    ranks = S.average_ranks(DEMSAR_TABLE6_RANKS)
    assert ranks == pytest.approx([3.143, 2.000, 2.893, 1.964], abs=5e-4)
    fr = S.friedman_from_ranks(ranks, 14)
    assert round(fr["statistic"], 2) == 9.28
    assert round(fr["iman_davenport"], 2) == 3.69


def test_shaffer_counts():
    assert sorted(S.shaffer_true_counts(4)) == [0, 1, 2, 3, 6]
    assert sorted(S.shaffer_true_counts(3)) == [0, 1, 3]
    assert sorted(S.shaffer_true_counts(5)) == [0, 1, 2, 3, 4, 6, 10]


def _brute_force_exhaustive(k):
    """Non-empty sets of pairs closed under transitivity (i~j and j~l => i~l), found over all 2^m subsets."""
    pairs = list(itertools.combinations(range(k), 2))
    out = set()
    for mask in range(1, 1 << len(pairs)):
        s = {pairs[i] for i in range(len(pairs)) if mask >> i & 1}

        def rel(a, b, s=s):
            return (min(a, b), max(a, b)) in s

        if all(not (rel(i, j) and rel(j, l)) or rel(i, l) for i, j, l in itertools.permutations(range(k), 3)):
            out.add(frozenset(s))
    return out


@pytest.mark.parametrize("k", [3, 4, 5])
def test_exhaustive_sets_are_the_transitive_sets(k):
    assert set(S.exhaustive_sets(k)) == _brute_force_exhaustive(k)


@pytest.mark.parametrize("k", [4, 5])
def test_bergmann_le_shaffer_le_holm(k):
    rng = np.random.default_rng(k)
    m = k * (k - 1) // 2
    for _ in range(50):
        p = rng.uniform(0, 0.1, m) ** 2
        h, s, b = S.holm(p), S.shaffer(p, k), S.bergmann_hommel(p, k)
        assert np.all(b <= s + 1e-15) and np.all(s <= h + 1e-15) and np.all(p <= b + 1e-15)
