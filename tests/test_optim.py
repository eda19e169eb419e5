"""Random numbers, the Lozi map and the optimisers behind `hil.optim.minimize`.

Reference values come from published test vectors (SplitMix64), from plain-Python
re-implementations of the papers' equations (Lozi map, eqs. 29-31), or from the known minima of
the benchmark functions; none is copied from a run.
"""

import math
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy import stats

from hil.optim import OPTIMIZERS, OptimizerState, hyper_vector, minimize
from hil.optim.chaos import LOZI_A, LOZI_B, LOZI_Z1_MAX, LOZI_Z1_MIN, lozi01, lozi_step, new_lozi_state
from hil.optim.common import init_population, prefer
from hil.rng import hash_uniform, new_state, next_u64, randint, uniform

MASK = 2**64 - 1


# ---------------------------------------------------------------------------------------------
# SplitMix64
# ---------------------------------------------------------------------------------------------

def splitmix64_ref(state):
    """Steele, Lea and Flood's SplitMix64 in plain Python: (new state, output)."""
    state = (state + 0x9E3779B97F4A7C15) & MASK
    z = state
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & MASK
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & MASK
    return state, z ^ (z >> 31)


def test_next_u64_matches_published_splitmix64_vectors():
    # Rosetta Code "Pseudo-random numbers/Splitmix64", seed 1234567: the first five outputs
    s = np.array([1234567], dtype=np.uint64)
    want = [6457827717110365317, 3203168211198807973, 9817491932198370423, 4593380528125082431,
            16408922859458223821]
    assert [int(next_u64(s)) for _ in range(5)] == want
    # seed 0: first output 0xE220A8397B1DCDAF (splitmix64.c)
    assert int(next_u64(np.zeros(1, dtype=np.uint64))) == 0xE220A8397B1DCDAF


def test_uniform_is_top_53_bits_of_splitmix64():
    s = np.array([987654321], dtype=np.uint64)
    ref = 987654321
    for _ in range(100):
        ref, out = splitmix64_ref(ref)
        assert uniform(s) == (out >> 11) / 2.0**53
    assert int(s[0]) == ref


def test_uniform_is_deterministic_and_in_unit_interval():
    a, b = new_state(42), new_state(42)
    xa = np.array([uniform(a) for _ in range(100_000)])
    xb = np.array([uniform(b) for _ in range(100_000)])
    assert np.array_equal(xa, xb)
    assert xa.min() >= 0.0 and xa.max() < 1.0
    # uniform: KS test against U(0, 1); mean 1/2 and variance 1/12 within 5 standard errors
    assert stats.kstest(xa, "uniform").pvalue > 1e-4
    assert abs(xa.mean() - 0.5) < 5 * math.sqrt(1 / 12 / xa.size)
    assert abs(xa.var() - 1 / 12) < 0.002
    # successive draws are uncorrelated
    assert abs(np.corrcoef(xa[:-1], xa[1:])[0, 1]) < 5 / math.sqrt(xa.size)


def test_seeds_and_streams_give_different_sequences():
    def draws(seed, stream):
        s = new_state(seed, stream)
        return [uniform(s) for _ in range(64)]

    seqs = {(seed, stream): draws(seed, stream) for seed in (0, 1, 2, 12345) for stream in (0, 1, 2)}
    keys = list(seqs)
    for i, ka in enumerate(keys):
        for kb in keys[i + 1:]:
            same = sum(x == y for x, y in zip(seqs[ka], seqs[kb], strict=True))
            assert same == 0, (ka, kb)
    assert draws(5, 1) == draws(5, 1)


def test_new_state_rejects_negative_seed():
    with pytest.raises(ValueError):
        new_state(-1)


def test_randint_covers_range_uniformly():
    s = new_state(3)
    n = 7
    counts = np.zeros(n, dtype=int)
    for _ in range(70_000):
        k = randint(s, n)
        assert 0 <= k < n
        counts[k] += 1
    assert stats.chisquare(counts).pvalue > 1e-4


def test_hash_uniform_is_a_pure_function():
    seed = np.uint64(0xDEADBEEF)
    counters = [np.uint64(c) for c in (0, 1, 2, 3, 1000, 2**40, 2**63)]
    forward = [hash_uniform(seed, c) for c in counters]
    backward = [hash_uniform(seed, c) for c in reversed(counters)][::-1]
    assert forward == backward                   # order of calls does not matter
    assert len(set(forward)) == len(forward)     # different counters differ
    assert all(0.0 <= v < 1.0 for v in forward)
    # equals the SplitMix64 output for state seed + (counter - 1) * gamma, i.e. mix(seed + counter gamma)
    for c, v in zip(counters, forward, strict=True):
        _, out = splitmix64_ref((int(seed) + (int(c) - 1) * 0x9E3779B97F4A7C15) & MASK)
        assert v == (out >> 11) / 2.0**53
    assert hash_uniform(np.uint64(1), np.uint64(5)) != hash_uniform(np.uint64(2), np.uint64(5))
    xs = np.array([hash_uniform(seed, np.uint64(c)) for c in range(50_000)])
    assert stats.kstest(xs, "uniform").pvalue > 1e-4


# ---------------------------------------------------------------------------------------------
# Lozi map (paper 000, eqs. 29-31)
# ---------------------------------------------------------------------------------------------

def test_lozi_constants_are_the_papers():
    # section 3.3.2: a = 1.7, b = 0.5, z1 in [-1.29, 1.35]
    assert (LOZI_A, LOZI_B, LOZI_Z1_MIN, LOZI_Z1_MAX) == (1.7, 0.5, -1.29, 1.35)


def test_lozi_orbit_from_origin_matches_eq29():
    # Figure 5 of paper 000: a = 1.7, b = 0.5, z(0) = (0, 0), 10,000 iterations. By hand the
    # first iterates are z1 = 1, then 1 - 1.7 = -0.7, then 1 - 1.19 + 0.5 = 0.31.
    state = np.zeros(2)
    first = [lozi_step(state) for _ in range(3)]
    assert first == pytest.approx([1.0, -0.7, 0.31], abs=1e-15)
    state = np.zeros(2)
    z1, z2 = 0.0, 0.0
    orbit = []
    for n in range(10_000):
        got = lozi_step(state)
        z1, z2 = 1.0 - 1.7 * abs(z1) + 0.5 * z2, z1
        if n < 40:  # a chaotic orbit amplifies rounding: compare the early part exactly
            assert got == z1 and state[1] == z2
        orbit.append(got)
    orbit = np.array(orbit)
    # bounded: on the attractor z1 stays inside the normalisation bounds of eq. 31
    assert np.all(np.isfinite(orbit))
    assert orbit.min() >= LOZI_Z1_MIN - 1e-9 and orbit.max() <= LOZI_Z1_MAX + 1e-9
    # and it is not periodic with a short period: it fills most of the interval
    assert orbit.max() - orbit.min() > 2.0
    assert len(np.unique(np.round(orbit, 6))) > 9000


def test_lozi01_is_eq31_and_in_unit_interval():
    state = np.zeros(2)
    ref = np.zeros(2)
    vals = []
    for _ in range(5000):
        v = lozi01(state)
        z = lozi_step(ref)
        assert v == pytest.approx(min(max((z + 1.29) / (1.35 + 1.29), 0.0), 1.0), abs=1e-15)
        vals.append(v)
    vals = np.array(vals)
    assert vals.min() >= 0.0 and vals.max() <= 1.0
    assert vals.min() < 0.05 and vals.max() > 0.95   # spans [0, 1]


def test_lozi_state_carries_over_between_calls():
    k = 250
    s_split = np.zeros(2)
    s_whole = np.zeros(2)
    two_calls = [lozi01(s_split) for _ in range(k)] + [lozi01(s_split) for _ in range(k)]
    one_call = [lozi01(s_whole) for _ in range(2 * k)]
    assert two_calls == one_call and np.array_equal(s_split, s_whole)
    # the same through the optimisers' chaotic initialisation (eq. 30): two populations of k
    # rows drawn one after the other equal one population of 2k rows
    lo, hi = np.array([-1.0, 0.0, 10.0]), np.array([1.0, 5.0, 20.0])
    no_elite = np.full(1, np.nan)
    st_a, st_b = OptimizerState.from_seed(9), OptimizerState.from_seed(9)
    pa1, pa2, pb = np.empty((k, 3)), np.empty((k, 3)), np.empty((2 * k, 3))
    init_population(pa1, lo, hi, no_elite, True, st_a.rng, st_a.lozi)
    init_population(pa2, lo, hi, no_elite, True, st_a.rng, st_a.lozi)
    init_population(pb, lo, hi, no_elite, True, st_b.rng, st_b.lozi)
    assert np.array_equal(np.vstack([pa1, pa2]), pb)
    assert np.array_equal(st_a.lozi, st_b.lozi)
    assert np.all(pb >= lo) and np.all(pb <= hi)


def test_lozi_state_from_rng_is_deterministic_and_on_attractor():
    a = new_lozi_state(new_state(4))
    b = new_lozi_state(new_state(4))
    c = new_lozi_state(new_state(5))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert LOZI_Z1_MIN - 1e-9 <= a[0] <= LOZI_Z1_MAX + 1e-9


def test_code_advances_lozi_and_ode_does_not():
    # CODE draws its initial population from the Lozi map (eq. 30); ODE from the uniform generator
    lo, hi = np.full(3, -5.0), np.full(3, 5.0)
    s = {"NP": 10, "Gmax": 3, "CR": 0.5, "F": 0.5}
    for method, moves in (("code", True), ("ode", False)):
        st = OptimizerState.from_seed(2)
        before = st.lozi.copy()
        minimize(method, "parabolic", np.zeros(1), lo, hi, hyper_vector(method, s), st)
        assert (not np.array_equal(before, st.lozi)) == moves, method


# ---------------------------------------------------------------------------------------------
# Feasibility rules (section 3.3.1)
# ---------------------------------------------------------------------------------------------

def test_prefer_both_feasible_lower_cost_wins_ties_keep_first():
    s = new_state(1)
    before = s.copy()
    assert prefer(1.0, 0.0, 2.0, 0.0, s)
    assert not prefer(2.0, 0.0, 1.0, 0.0, s)
    assert prefer(1.5, 0.0, 1.5, 0.0, s)
    assert np.array_equal(s, before)    # no random draw needed


def test_prefer_feasible_beats_infeasible_whatever_the_cost():
    s = new_state(1)
    assert prefer(1e9, 0.0, 0.0, 1.0, s)
    assert not prefer(-1e9, 3.0, 1e9, 0.0, s)


def test_prefer_both_infeasible_fewer_violations_win():
    s = new_state(1)
    assert prefer(1e9, 1.0, 0.0, 2.0, s)
    assert not prefer(0.0, 5.0, 1e9, 4.0, s)


def test_prefer_equal_violations_is_a_fair_coin_from_the_state():
    s = new_state(11)
    picks = [prefer(1.0, 2.0, 5.0, 2.0, s) for _ in range(4000)]
    assert 0.45 < np.mean(picks) < 0.55
    s1, s2 = new_state(11), new_state(11)
    assert [prefer(0.0, 1.0, 0.0, 1.0, s1) for _ in range(50)] == [prefer(0.0, 1.0, 0.0, 1.0, s2) for _ in range(50)]


# ---------------------------------------------------------------------------------------------
# Every optimiser of the registry
# ---------------------------------------------------------------------------------------------

ALL = sorted(OPTIMIZERS)
CATSCG = ["code", "ode", "oga", "opso"]   # the optimisers of paper 000, held to a quality bar
SMALL = {"NP": 12, "Gmax": 8, "CR": 0.5, "F": 0.5}
CTX = np.zeros(1)


def _run(method, problem, lo, hi, settings=SMALL, seed=1, elite=None, state=None):
    st = state or OptimizerState.from_seed(seed)
    return minimize(method, problem, CTX, np.asarray(lo, float), np.asarray(hi, float),
                    hyper_vector(method, settings), st, elite=elite), st


def test_registry_holds_the_catscg_optimisers():
    assert set(CATSCG) <= set(OPTIMIZERS)


@pytest.mark.parametrize("method", ALL)
def test_call_shape_and_budget(method):
    d = 4
    r, st = _run(method, "parabolic", np.full(d, -3.0), np.full(d, 3.0))
    assert isinstance(r.x, np.ndarray) and r.x.shape == (d,) and r.x.dtype == np.float64
    assert isinstance(r.cost, float) and math.isfinite(r.cost)
    assert r.violations == 0.0
    assert isinstance(r.evaluations, int) and r.evaluations > 0
    # the reported cost is the cost of the reported x
    assert r.cost == pytest.approx(float(np.sum(r.x**2)), rel=1e-12, abs=1e-300)


@pytest.mark.parametrize("method", CATSCG)
@pytest.mark.parametrize("settings", [{"NP": 6, "Gmax": 1}, {"NP": 25, "Gmax": 10}, {"NP": 9, "Gmax": 20}])
def test_evaluation_count_is_np_times_gmax_plus_one(method, settings):
    # the budget of paper 000's optimisers: the initial population, then NP per generation
    # (paper 001's COA/GA/SA have their own stopping rules and are not held to it)
    s = {"CR": 0.5, "F": 0.5, **settings}
    r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=s)
    assert r.evaluations == s["NP"] * (s["Gmax"] + 1)


@pytest.mark.parametrize("method", ALL)
def test_deterministic_from_the_same_state(method):
    lo, hi = [-2.0, -1.0, -3.0], [2.0, 4.0, 1.0]
    a, sa = _run(method, "rosenbrock", lo, hi, seed=21)
    b, sb = _run(method, "rosenbrock", lo, hi, seed=21)
    assert np.array_equal(a.x, b.x) and a.cost == b.cost and a.evaluations == b.evaluations
    assert sa.snapshot() == sb.snapshot()
    # the call advanced the generator: the next call differs, and a restored snapshot repeats it
    snap = sa.snapshot()
    c, _ = _run(method, "rosenbrock", lo, hi, state=sa)
    assert snap != OptimizerState.from_seed(21).snapshot()
    d, _ = _run(method, "rosenbrock", lo, hi, state=OptimizerState.restore(snap))
    assert np.array_equal(c.x, d.x) and c.cost == d.cost
    assert not np.array_equal(a.x, c.x)
    e, _ = _run(method, "rosenbrock", lo, hi, seed=22)
    assert not np.array_equal(a.x, e.x)


@pytest.mark.parametrize("method", ALL)
def test_elite_is_used(method):
    # With the elite at the optimum (f = 0) the result is at least as good: exactly 0.
    d = 3
    r, _ = _run(method, "parabolic", np.full(d, -5.0), np.full(d, 5.0), elite=np.zeros(d))
    assert r.cost <= 0.0
    # Rosenbrock's optimum (1, 1) as elite with a budget far too small to find it otherwise
    tiny = {"NP": 6, "Gmax": 1, "CR": 0.5, "F": 0.5}
    r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=tiny, elite=np.ones(2))
    assert r.cost <= 0.0 and np.array_equal(r.x, np.ones(2))
    # a merely good elite: the result is no worse than it, for every seed
    elite = np.array([0.9, 0.8])
    f_elite = 100 * (0.8 - 0.81) ** 2 + 0.1**2
    for seed in range(5):
        r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=tiny, elite=elite, seed=seed)
        assert r.cost <= f_elite


@pytest.mark.parametrize("method", ["code", "ode"])
def test_de_reports_the_elites_cost_from_its_initial_population(method):
    # the elite (0.9, 0.8) inside the bounds: its cost as the initial population gave it, the
    # closed form of Rosenbrock, whatever the seed; outside them (clipped) or with none: None
    f_elite = 100 * (0.8 - 0.81) ** 2 + 0.1**2
    tiny = {"NP": 6, "Gmax": 1, "CR": 0.5, "F": 0.5}
    for seed in range(3):
        r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=tiny, elite=np.array([0.9, 0.8]),
                    seed=seed)
        assert r.elite is not None and r.elite[1] == 0.0 and r.elite[0] == pytest.approx(f_elite, rel=1e-12)
    r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=tiny, elite=np.array([2.5, 0.8]))
    assert r.elite is None
    r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=tiny)
    assert r.elite is None


@pytest.mark.parametrize("method", ALL)
def test_bounds_respected(method):
    # The minimum of the sphere lies outside the box [1, 3] x [-4, -2] x [0.5, 9]: the best point
    # in the box is its corner nearest the origin, (1, -2, 0.5), f = 5.25.
    lo, hi = np.array([1.0, -4.0, 0.5]), np.array([3.0, -2.0, 9.0])
    s = {"NP": 20, "Gmax": 40, "CR": 0.5, "F": 0.5}
    for seed in range(3):
        r, _ = _run(method, "parabolic", lo, hi, settings=s, seed=seed)
        assert np.all(r.x >= lo) and np.all(r.x <= hi)
    # an elite outside the box is brought inside
    r, _ = _run(method, "parabolic", lo, hi, settings=s, elite=np.array([0.0, 0.0, 0.0]))
    assert np.all(r.x >= lo) and np.all(r.x <= hi)


@pytest.mark.parametrize("method", ALL)
def test_degenerate_dimension_stays_at_its_value(method):
    # minimize accepts lo <= hi: a dimension with lo == hi is fixed at that value
    r, _ = _run(method, "parabolic", [1.0, 2.0], [1.0, 5.0], settings={"NP": 20, "Gmax": 40, "CR": 0.5, "F": 0.5})
    assert r.x[0] == 1.0 and 2.0 <= r.x[1] <= 5.0


@pytest.mark.parametrize("method", CATSCG)
def test_bounded_minimum_at_corner(method):
    lo, hi = np.array([1.0, -4.0, 0.5]), np.array([3.0, -2.0, 9.0])
    r, _ = _run(method, "parabolic", lo, hi, settings={"NP": 20, "Gmax": 40, "CR": 0.5, "F": 0.5})
    np.testing.assert_allclose(r.x, [1.0, -2.0, 0.5], atol=0.05)
    assert r.cost == pytest.approx(5.25, abs=0.1)


GENEROUS = {"NP": 30, "Gmax": 200, "CR": 0.5, "F": 0.5}   # 6030 evaluations


@pytest.mark.parametrize("method", CATSCG)
def test_finds_sphere_minimum(method):
    # F2 (sphere) in 5-D on [-5, 5]^5: minimum 0 at the origin. With 6030 evaluations every
    # method gets within 1e-3 of it (DE-type methods converge geometrically and get far closer).
    for seed in range(3):
        r, _ = _run(method, "parabolic", np.full(5, -5.0), np.full(5, 5.0), settings=GENEROUS, seed=seed)
        assert r.cost < 1e-3
        assert np.max(np.abs(r.x)) < 0.05
        if method in ("code", "ode"):
            assert r.cost < 1e-8


@pytest.mark.parametrize("method", CATSCG)
def test_finds_rosenbrock_minimum(method):
    # F1 (Rosenbrock) in 2-D on [-2, 2]^2: minimum 0 at (1, 1), at the end of a curved valley.
    for seed in range(3):
        r, _ = _run(method, "rosenbrock", [-2.0, -2.0], [2.0, 2.0], settings=GENEROUS, seed=seed)
        assert r.cost < 2e-2
        np.testing.assert_allclose(r.x, [1.0, 1.0], atol=0.15)
        if method in ("code", "ode"):
            assert r.cost < 1e-8


def test_minimize_rejects_unknown_method_and_bad_bounds():
    with pytest.raises(ValueError, match="unknown optimizer"):
        minimize("nelder-mead", "parabolic", CTX, [0.0], [1.0], np.zeros(5), OptimizerState.from_seed(1))
    with pytest.raises(ValueError, match="unknown optimizer"):
        hyper_vector("nelder-mead", SMALL)
    with pytest.raises(ValueError):
        _run("code", "parabolic", [1.0, 0.0], [0.0, 1.0])
    with pytest.raises(ValueError):
        _run("code", "parabolic", [0.0, 0.0], [1.0, 1.0, 1.0])


def test_hyper_vector_missing_setting_is_not_reported_as_unknown_optimizer():
    # A settings mapping without Gmax must say what is missing, not that "code" is unknown.
    with pytest.raises((KeyError, ValueError)) as e:
        hyper_vector("code", {"NP": 25, "CR": 0.5, "F": 0.5})
    assert "Gmax" in str(e.value)
    assert "unknown optimizer" not in str(e.value)


def test_minimize_rejects_elite_of_wrong_length():
    # the kernels read elite[j] for j < d without bounds checks: a short elite must be refused
    with pytest.raises(ValueError):
        _run("code", "parabolic", np.full(4, -1.0), np.full(4, 1.0), elite=np.array([0.5, 0.5]))


def test_de_with_too_small_population_is_refused_not_hung():
    # DE/rand/1 needs three distinct partners besides the target: NP >= 4. With NP = 3 the
    # partner draw cannot terminate, so minimize must refuse it (run in a child with a timeout).
    code = textwrap.dedent("""
        import numpy as np
        from hil.optim import OptimizerState, minimize
        try:
            minimize("ode", "parabolic", np.zeros(1), np.full(2, -1.0), np.full(2, 1.0),
                     np.array([3.0, 2.0, 0.5, 0.5, 0.0]), OptimizerState.from_seed(1))
        except ValueError as e:
            print("refused:", e)
        else:
            print("accepted")
    """)
    try:
        # a hang guard, not a speed check: the child's imports alone can take seconds on a busy machine
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    except subprocess.TimeoutExpired:
        pytest.fail("minimize('ode', NP=3) hangs instead of raising ValueError")
    assert out.stdout.startswith("refused:"), out.stdout + out.stderr
