"""COA / R-COA / generic R-COA (paper 001 sections 2.1-2.6) and the MATLAB-default GA and SA baselines."""

import warnings

import numpy as np
import pytest
from scipy.optimize import dual_annealing

from hil.objectives import benchmarks as B
from hil.objectives.dispatch import evaluate
from hil.optim import OPTIMIZERS, OptimizerState, hyper_vector, minimize
from hil.optim.coa import coa_hyper, minimize_staged
from hil.optim.matlab_ga import ga_hyper
from hil.optim.sa import sa_hyper

CTX = np.zeros(1)


def run(method, name, n=2, seed=1, hyper=None, elite=None):
    b = B.get(name)
    lo, hi = b.bounds(n)
    h = hyper if hyper is not None else hyper_vector(method, {})
    return minimize(method, b.problem, CTX, lo, hi, h, OptimizerState.from_seed(seed), elite=elite)


def staged(name, n=2, seed=1, lo=None, hi=None, **kw):
    b = B.get(name)
    blo, bhi = b.bounds(n)
    return minimize_staged(b.problem, CTX, blo if lo is None else lo, bhi if hi is None else hi,
                           coa_hyper(kw.pop("variant", "rcoa"), **kw), OptimizerState.from_seed(seed))


def test_registered_behind_one_call_shape():
    for name in ("coa", "rcoa", "grcoa", "ga", "sa"):
        assert name in OPTIMIZERS
        r = run(name, "F2")
        lo, hi = B.get("F2").bounds(2)
        assert np.all((r.x >= lo) & (r.x <= hi)) and r.violations == 0 and r.evaluations > 0
        assert r.cost == evaluate(B.get("F2").kind, r.x, CTX)[0]


def test_staged_result_agrees_with_minimize_and_counts_loops():
    r = staged("F7", K1=200, K2=150, K3=100)
    m = run("rcoa", "F7", hyper=coa_hyper("rcoa", K1=200, K2=150, K3=100))
    assert np.array_equal(r.x, m.x) and r.evaluations == m.evaluations
    assert sum(r.loops) == r.evaluations
    assert r.loops[0] >= 201 and r.loops[1] >= 150 and r.loops[2] >= 100  # each wave runs at least K_w
    assert r.total_loops == list(np.cumsum(r.loops))
    assert r.stage_cost[0] >= r.stage_cost[1] >= r.stage_cost[2]


def test_repeatable_and_seeded():
    a, b = staged("F6", seed=3), staged("F6", seed=3)
    assert np.array_equal(a.x, b.x) and a.loops == b.loops
    assert not np.array_equal(a.x, staged("F6", seed=4).x)           # the seed draws x0
    assert np.array_equal(staged("F6", seed=3, x0=0.1).x, staged("F6", seed=9, x0=0.1).x)  # paper's x0: no rng


def test_evaluation_cap():
    for cap in (1, 37, 500):
        r = staged("F1", max_evals=cap)
        assert r.evaluations == cap
    assert run("ga", "F1", hyper=ga_hyper(max_evals=300)).evaluations <= 300
    assert run("sa", "F1", hyper=sa_hyper(max_evals=300)).evaluations <= 300


def test_waves_refine():
    rough = staged("F2", waves=1, K1=400, x0=0.3)
    fine = staged("F2", waves=2, K1=400, x0=0.3)
    refined = staged("F2", waves=3, K1=400, x0=0.3)
    p = [B.precision_index(r.x, "F2") for r in (rough, fine, refined)]
    assert p[0] > p[1] > p[2] and p[2] < p[0] / 5
    assert np.array_equal(rough.stage_x[0], fine.stage_x[0])


def test_printed_amplifiers_are_one_sided_at_a_zero_lower_bound():
    # eq. 12 as printed: e_i = -eps |lo_i| = 0 for lo = 0, so waves 2-3 only search above the rough best;
    # F2 on [0, 5]^2 increases away from the bound, so they can never improve. The centred reading can.
    lo, hi = np.zeros(2), np.full(2, 5.0)
    printed = staged("F2", lo=lo, hi=hi, amplifiers="printed", x0=0.3)
    centred = staged("F2", lo=lo, hi=hi, amplifiers="centred", x0=0.3)
    assert np.array_equal(printed.stage_x[2], printed.stage_x[0])
    assert centred.cost < printed.cost


@pytest.mark.parametrize("name", ["logistic", "tent", "sine", "quadratic"])
def test_every_map_drives_the_waves(name):
    r = staged("F3", maps=[name])
    assert r.cost - B.F3_FSTAR < 5.0   # the boundary minimum of F3 as printed is found with any map


def test_lozi_waves_run_but_nearby_starts_stay_correlated():
    # Lozi orbits from x0 and x0 + 1e-4 part slowly, so the variables move together: weaker search
    r = staged("F3", maps=["lozi"])
    assert r.stage_cost[2] < r.stage_cost[0] and np.all(np.abs(r.x) <= 2.0)


@pytest.mark.parametrize("variant,name,p_max", [("rcoa", "F2", 1e-3), ("rcoa", "F3", 1e-4), ("rcoa", "F6", 1e-3),
                                                ("grcoa", "F1", 5e-2), ("coa", "F4", 1e-3)])
def test_quality_over_seeds(variant, name, p_max):
    ps = [B.precision_index(staged(name, seed=s, variant=variant).x, name) for s in range(1, 6)]
    assert np.median(ps) < p_max


def test_elite_is_kept():
    r = run("rcoa", "F2", elite=np.zeros(2))
    assert r.cost == 0.0 and np.array_equal(r.x, np.zeros(2))


@pytest.mark.parametrize("kw,msg", [({"K1": 0}, "K1 must be an integer >= 1"), ({"K3": 2.5}, "K3"),
                                    ({"maps": ["henon"]}, "unknown chaotic map"), ({"waves": 4}, "waves"),
                                    ({"eps": 0.0}, "eps"), ({"amplifiers": "wide"}, "amplifiers"),
                                    ({"x0": 1.0}, "x0"), ({"max_evals": -1}, "max_evals"), ({"K4": 1}, "unknown")])
def test_bad_settings(kw, msg):
    with pytest.raises(ValueError, match=msg):
        coa_hyper("rcoa", **kw)


def test_inverted_bounds_rejected():
    with pytest.raises(ValueError, match="lo <= hi"):
        minimize_staged("parabolic", CTX, np.array([1.0, 0.0]), np.array([0.0, 1.0]), coa_hyper(),
                        OptimizerState.from_seed(1))
    with pytest.raises(ValueError, match="lo <= hi"):
        minimize("sa", "parabolic", CTX, np.array([1.0]), np.array([0.0]), sa_hyper(), OptimizerState.from_seed(1))


# --- baselines ---------------------------------------------------------------------------------------

def test_ga_matlab_population_rule():
    # 50 individuals for <= 5 variables (3 elites kept), 200 above (10 elites): evaluations = N + k (N - elites)
    r2 = run("ga", "F7", n=2, hyper=ga_hyper(max_gens=7))
    assert r2.evaluations == 50 + 7 * 47
    r6 = run("ga", "F7", n=6, hyper=ga_hyper(max_gens=3))
    assert r6.evaluations == 200 + 3 * 190


def _gap(name, x):
    b = B.get(name)
    return evaluate(b.kind, np.asarray(x, dtype=np.float64), CTX)[0] - b.f_star(len(x))


@pytest.mark.parametrize("name", ["F2", "F3"])
def test_sa_matches_dual_annealing_quality(name):
    """Both annealers reach the global minimum (gap < 1e-3 relative) in >= 4 of 5 seeds on F2 and F3.

    The reference is scipy's dual_annealing as shipped (with its local search), at a 3000-evaluation budget.
    """
    b = B.get(name)
    lo, hi = b.bounds(2)
    tol = 1e-3 * max(1.0, abs(b.f_star(2)))
    ours = [run("sa", name, seed=s).cost - b.f_star(2) for s in range(1, 6)]
    ref = [dual_annealing(lambda x: _gap(name, x), list(zip(lo, hi, strict=True)), seed=s, maxfun=3000).fun
           for s in range(1, 6)]
    assert sum(g < tol for g in ref) >= 4
    assert sum(g < tol for g in ours) >= 4


def test_sa_fails_on_schwefel_like_the_paper():
    # Table 13: MATLAB's SA never converged on F6 (far-away global minimum); the same defaults here
    assert sum(B.precision_index(run("sa", "F6", seed=s).x, "F6") < 1e-3 for s in range(1, 6)) <= 1


@pytest.mark.parametrize("name", ["F1", "F2", "F6"])
def test_ga_at_least_as_good_as_pygad(name):
    import pygad  # in the dev extra: the peer comparison runs, never skips
    b = B.get(name)
    lo, hi = b.bounds(2)
    tol = 1e-2 * max(1.0, abs(b.f_star(2)))
    ref = []
    for s in range(1, 6):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            ga = pygad.GA(num_generations=200, num_parents_mating=10, sol_per_pop=50, num_genes=2,
                          fitness_func=lambda _ga, x, _i: -_gap(name, x),
                          gene_space=[{"low": lo[0], "high": hi[0]}] * 2, random_seed=s, keep_elitism=3,
                          mutation_type="random", mutation_percent_genes=50, suppress_warnings=True,
                          stop_criteria="saturate_50")
            ga.run()
        ref.append(_gap(name, ga.best_solution()[0]))
    ours = [_gap(name, run("ga", name, seed=s).x) for s in range(1, 6)]
    assert sum(g < tol for g in ours) >= sum(g < tol for g in ref) - 1
    assert np.median(ours) <= 10 * np.median(ref) + 1e-9


def test_raw_start_reproduces_table_7_f2():
    # "let xbar'_i = x_{i,0}": the rough search starts at (0.1, 0.1001) itself; on F2 nothing in the next
    # K1 = 100 chaotic points beats it, so the paper reports 100 loops at 2 % error (Table 7)
    r = staged("F2", waves=1, K1=100, x0=0.1, raw_start=True)
    assert r.evaluations == 101 and np.allclose(r.x, [0.1, 0.1001], rtol=0, atol=1e-15)
    assert not np.allclose(staged("F2", waves=1, K1=100, x0=0.1).x, [0.1, 0.1001])
