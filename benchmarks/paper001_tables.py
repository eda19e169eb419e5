"""Paper 001 (Fiori & Di Filippo 2017) comparison tables from fresh runs; prints ONE JSON object.

  .venv/bin/python benchmarks/paper001_tables.py [--runs 10] [--quick]

- tables_7_9:  rough search only (wave 1), per map, K1 of the paper's row, x0 = 0.1 as in the paper
- table_10:    COA (waves 1-2, logistic), K2 of the paper's first row, eps in {2, 3, 8} %
- table_11:    R-COA (waves 1-3), K3 of the paper's row, (eps, delta) from the paper's sets
- table_15:    generic R-COA (eqs. 15-17)
- tables_13_14: SA and GA (MATLAB defaults) over `runs` seeds on F1-F7
- table_27:    DC identification, R-COA vs GA vs SA over `runs` seeds (+ R-COA with fixed windows, and
               GA capped at R-COA's mean evaluations)
- timing:      one warm full R-COA DC identification (goal <= 1 s), and the first call
- eq24_check:  eq. 24 recomputed from the paper's own parameter rows
"""

from __future__ import annotations

import argparse
import itertools
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil.objectives import benchmarks as B  # noqa: E402
from hil.objectives.dc_identification import criterion_of_params  # noqa: E402
from hil.optim import OptimizerState, hyper_vector, minimize  # noqa: E402
from hil.optim.coa import coa_hyper, minimize_staged  # noqa: E402
from hil.runs.identify import (  # noqa: E402
    CASES,
    PARAM_NAMES,
    identify,
    load_motor,
    load_settings,
    make_record,
    pack_context,
    param_error,
    true_params,
)

CTX = np.zeros(1)
# Tables 7-9: (K1, Total Loops, Error %) per function and map
PAPER_ROUGH = {
    "F1": {"logistic": (400, 553, 7.90), "quadratic": (1000, 3210, 3.50), "sine": (100, 108, 9.80),
           "tent": (100, 108, 8.00)},
    "F2": {"logistic": (100, 100, 2.00), "quadratic": (100, 100, 2.00), "sine": (100, 100, 2.00),
           "tent": (100, 100, 2.00)},
    "F3": {"logistic": (100, 133, 1.75), "quadratic": (600, 1431, 0.20), "sine": (400, 632, 1.60),
           "tent": (400, 826, 1.80)},
    "F4": {"logistic": (100, 100, 0.00), "quadratic": (100, 3526, 0.00), "sine": (800, 141, 0.00),
           "tent": (100, 114, 0.00)},
    "F6": {"logistic": (600, 1010, 1.26), "quadratic": (100, 177, 2.60), "sine": (600, 1067, 2.00),
           "tent": (800, 1516, 4.00)},
    "F7": {"logistic": (100, 100, 2.00), "quadratic": (400, 588, 9.90), "sine": (100, 100, 2.00),
           "tent": (100, 116, 1.80)},
}
# Table 10 first rows (K2, Total Loops, P) and Table 11 (K3, Total Loops, P)
PAPER_T10 = {"F1": (200, 1032, 1.0547e-2), "F2": (1000, 1568, 5.4751e-4), "F3": (100, 1228, 1.2678e-4),
             "F4": (200, 538, None), "F5": (100, 137, None), "F6": (100, 1239, 1.1557e-4),
             "F7": (500, 1068, 5.9844e-4)}
PAPER_T11 = {"F1": (1000, 2812, 1.0657e-4), "F2": (300, 851, 5.7872e-7), "F3": (800, 2705, 1.3514e-5),
             "F6": (600, 1884, 3.2198e-6), "F7": (100, 438, 5.7785e-5)}
PAPER_T15_LOOPS = {"F1": 2055, "F2": 2055, "F3": 5283, "F4": 2055, "F6": 3662, "F7": 2105}
PAPER_T27 = {"rcoa": {"loops": 4624, "total_error": 4.3600, "param_error": 1.0743,
                      "params": [0.6274, 0.0337, 0.0992, 0.5645, 1.8465, 15.6379]},
             "ga": {"loops": 1578, "total_error": 204.1683, "param_error": 4.6403,
                    "params": [0.4048, 0.0183, 0.0511, 0.5147, 1.8508, 13.2203]},
             "sa": {"loops": 9767, "total_error": 242.6949, "param_error": 6.1314,
                    "params": [0.3873, 0.0139, 0.0500, 0.4123, 1.8475, 14.8479]}}
PAPER_PARAM_ROWS = {  # (Ra, La, Bm, J, K, TL), printed Parameter Error
    "T22 first carrier": ([0.7693, 0.0235, 0.2053, 0.7687, 1.8285, 13.5296], 5.1975),
    "T22 second carrier": ([0.6346, 0.0339, 0.0954, 0.5253, 1.8432, 15.9757], 1.6334),
    "T22 third carrier (1928 loops)": ([0.5594, 0.0280, 0.1004, 0.5705, 1.8551, 15.5225], 0.9623),
    "T22 third carrier (4624 loops, La 0.3370 read 0.0337)": ([0.6274, 0.0337, 0.0992, 0.5645, 1.8465, 15.6379],
                                                              1.0743),
    "T22 third carrier (4624 loops, La 0.3370 as printed)": ([0.6274, 0.3370, 0.0992, 0.5645, 1.8465, 15.6379],
                                                             1.0743),
    "T25 first carrier": ([0.7077, 0.0291, 0.2256, 0.3888, 1.9174, 11.6350], 10.7149),
    "T25 third carrier (9037 loops)": ([0.6260, 0.0297, 0.0996, 0.6589, 1.8469, 16.1967], 1.0058),
    "T26 third carrier (2582 loops)": ([0.7516, 0.0429, 0.0973, 0.5987, 1.8534, 15.4716], 1.8114),
    "T27 GA": ([0.4048, 0.0183, 0.0511, 0.5147, 1.8508, 13.2203], 4.6403),
    "T27 SA": ([0.3873, 0.0139, 0.0500, 0.4123, 1.8475, 14.8479], 6.1314),
}


def bench_run(name, hyper, seed=1, n=2):
    b = B.get(name)
    lo, hi = b.bounds(n)
    return minimize_staged(b.problem, CTX, lo, hi, hyper, OptimizerState.from_seed(seed))


def rough_tables():
    out = {}
    for f, rows in PAPER_ROUGH.items():
        out[f] = {}
        for m, (k1, loops, err) in rows.items():
            r = bench_run(f, coa_hyper("coa", waves=1, K1=k1, maps=[m], x0=0.1))
            raw = bench_run(f, coa_hyper("coa", waves=1, K1=k1, maps=[m], x0=0.1, raw_start=True))
            out[f][m] = {"K1": k1, "loops": r.evaluations, "P": B.precision_index(r.x, f),
                         "loops_raw_start": raw.evaluations, "P_raw_start": B.precision_index(raw.x, f),
                         "paper_loops": loops, "paper_error_pct": err}
    out["F5"] = {m: {"K1": 100, "f": bench_run("F5", coa_hyper("coa", waves=1, K1=100, maps=[m], x0=0.1)).cost,
                     "f_star": -12.0} for m in ("logistic", "quadratic", "sine", "tent")}
    return out


def median_over_seeds(f, hyper_kw, variant, runs):
    ps, loops = [], []
    for s in range(1, runs + 1):
        r = bench_run(f, coa_hyper(variant, **hyper_kw), seed=s)
        ps.append(B.precision_index(r.x, f))
        loops.append(r.evaluations)
    return {"P_median": float(np.median(ps)), "P_max": float(np.max(ps)), "loops_mean": float(np.mean(loops))}


def table_10(runs):
    out = {}
    for f, (k2, loops, p_paper) in PAPER_T10.items():
        k1 = PAPER_ROUGH.get(f, {}).get("logistic", (100,))[0]
        best = None
        for eps in (0.02, 0.03, 0.08):
            kw = {"waves": 2, "K1": k1, "K2": k2, "maps": ["logistic"], "eps": eps}
            r = bench_run(f, coa_hyper("coa", x0=0.1, **kw))
            p = B.precision_index(r.x, f)
            if best is None or p < best[0]:
                best = (p, eps, r, kw)
        p, eps, r, kw = best
        out[f] = {"K1": k1, "K2": k2, "eps": eps, "x": r.x.tolist(), "f": r.cost, "P": p, "loops": r.evaluations,
                  "paper_loops": loops, "paper_P": p_paper, "seeds": median_over_seeds(f, kw, "coa", runs)}
    return out


def table_11(runs):
    out = {}
    for f, (k3, loops, p_paper) in PAPER_T11.items():
        k1 = PAPER_ROUGH[f]["logistic"][0]
        k2 = PAPER_T10[f][0]
        best = None
        for eps, delta in itertools.product((0.02, 0.03, 0.08), (0.025, 0.015, 0.005)):
            kw = {"waves": 3, "K1": k1, "K2": k2, "K3": k3, "maps": ["logistic"], "eps": eps, "delta": delta}
            r = bench_run(f, coa_hyper("rcoa", x0=0.1, **kw))
            p = B.precision_index(r.x, f)
            if best is None or p < best[0]:
                best = (p, kw, r)
        p, kw, r = best
        printed = bench_run(f, coa_hyper("rcoa", x0=0.1, amplifiers="printed", **kw))
        follow = bench_run(f, coa_hyper("rcoa", x0=0.1, follow=True, **kw))
        raw = bench_run(f, coa_hyper("rcoa", x0=0.1, raw_start=True, **kw))
        out[f] = {**{k: kw[k] for k in ("K1", "K2", "K3", "eps", "delta")}, "x": r.x.tolist(), "f": r.cost,
                  "P": p, "loops": r.evaluations, "paper_P": p_paper, "paper_loops": loops,
                  "P_ratio_to_paper": p / p_paper, "within_10x": bool(p <= 10 * p_paper),
                  "P_printed_amplifiers": B.precision_index(printed.x, f),
                  "P_follow_windows": B.precision_index(follow.x, f),
                  "P_raw_start": B.precision_index(raw.x, f), "loops_raw_start": raw.evaluations,
                  "seeds": median_over_seeds(f, kw, "rcoa", runs)}
    return out


def table_15(runs):
    out = {}
    for f, loops in PAPER_T15_LOOPS.items():
        r = bench_run(f, coa_hyper("grcoa", x0=0.1))
        out[f] = {"x": r.x.tolist(), "P": B.precision_index(r.x, f), "loops": r.evaluations, "paper_loops": loops,
                  "seeds": median_over_seeds(f, {}, "grcoa", runs)}
    return out


def tables_13_14(runs):
    out = {}
    for method in ("sa", "ga"):
        out[method] = {}
        for f in ("F1", "F2", "F3", "F4", "F5", "F6", "F7"):
            b = B.get(f)
            lo, hi = b.bounds(2)
            xs, ev, ps = [], [], []
            for s in range(1, runs + 1):
                r = minimize(method, b.problem, CTX, lo, hi, hyper_vector(method, {}), OptimizerState.from_seed(s))
                xs.append(r.x)
                ev.append(r.evaluations)
                ps.append(B.precision_index(r.x, f))
            xs = np.array(xs)
            out[method][f] = {"mean_x": xs.mean(0).tolist(), "std_x": xs.std(0, ddof=1).tolist(),
                              "mean_evaluations": float(np.mean(ev)), "converged_P_below_1e-2": int(np.sum(
                                  np.array(ps) < 1e-2)), "P_median": float(np.median(ps))}
    return out


def table_27(runs, settings, motor):
    rows = {}
    for name, label, over in (("rcoa", "rcoa", None), ("ga", "ga", None), ("sa", "sa", None),
                              ("rcoa", "rcoa_fixed_windows", {"follow": False}),
                              ("ga", "ga_at_rcoa_budget", "budget")):
        if over == "budget":
            over = {"max_evals": int(rows["rcoa"]["loops_mean"])}
        res = [identify(name, "full", s, settings, motor, overrides=over) for s in range(1, runs + 1)]
        rows[label] = {
            "params_mean": {k: float(np.mean([r["params"][k] for r in res])) for k in PARAM_NAMES},
            "total_error_mean": float(np.mean([r["total_error"] for r in res])),
            "total_error_per_sample_mean": float(np.mean([r["total_error_per_sample"] for r in res])),
            "param_error_mean": float(np.mean([r["param_error"] for r in res])),
            "param_error_std": float(np.std([r["param_error"] for r in res], ddof=1)) if runs > 1 else 0.0,
            "param_error_per_seed": [r["param_error"] for r in res],
            "loops_mean": float(np.mean([r["loops"] for r in res])),
            "wall_s_mean": float(np.mean([r["wall_s"] for r in res])),
        }
    _t, ia, w = make_record(motor, settings)
    m = round(settings["sample_dt_s"] / settings["model_dt_s"])
    ctx = pack_context(ia, w, settings["voltage_V"], *(motor["initial_state"][k] for k in ("ia_A", "w_rad_s")),
                       settings["model_dt_s"], m, true_params(motor), CASES["full"])
    paper = {k: {**v, "total_error_on_our_record": float(criterion_of_params(np.array(v["params"]), ctx)),
                 "param_error_recomputed_eq24": param_error(v["params"], true_params(motor))}
             for k, v in PAPER_T27.items()}
    return {"runs": runs, "samples": len(ia), "true_params_total_error": float(criterion_of_params(
        true_params(motor), ctx)), "measured": rows, "paper": paper}


# Table 20 (T_L = 0; Ra, La, Bm, J, K free): (weights ka, kb) -> rows (loops, params, total error)
PAPER_T20 = {
    "ka=1,kb=1": [(521, [0.5904, 0.0295, 0.0982, 0.6388, 1.8516], 9.9568),
                  (5229, [0.5942, 0.0312, 0.1001, 0.6503, 1.8505], 7.3798)],
    "ka=1,kb=0.5": [(521, [0.6029, 0.0295, 0.1005, 0.6521, 1.8504], 7.9601),
                    (5229, [0.5942, 0.0312, 0.1001, 0.6503, 1.8505], 7.3798)],
    "ka=1,kb=2": [(582, [0.5904, 0.0295, 0.0982, 0.6399, 1.8516], 12.6972),
                  (7143, [0.5926, 0.0321, 0.1001, 0.6503, 1.8505], 8.9209)],
}
T20_BUDGETS = {"low": {"K1": 200, "K2": 200, "K3": 300}, "high": None}   # R-COA carrier-wave loops


def table_20(runs, settings):
    """Joint estimation without load torque, for the three weightings of eq. 23, at a small and
    at the default R-COA budget (means over seeds 1..runs)."""
    motor = load_motor("dc-no-load")
    p_true = true_params(motor)
    out = {}
    for label, (ka, kb) in (("ka=1,kb=1", (1.0, 1.0)), ("ka=1,kb=0.5", (1.0, 0.5)), ("ka=1,kb=2", (1.0, 2.0))):
        s = {**settings, "weights": {"ka": ka, "kb": kb}}
        rows = {}
        for budget, over in T20_BUDGETS.items():
            res = [identify("rcoa", "joint", seed, s, motor, overrides=over) for seed in range(1, runs + 1)]
            rows[budget] = {
                "loops_mean": float(np.mean([r["loops"] for r in res])),
                "params_mean": {k: float(np.mean([r["params"][k] for r in res])) for k in CASES["joint"]},
                "total_error_mean": float(np.mean([r["total_error"] for r in res])),
                "param_error_mean": float(np.mean([r["param_error"] for r in res])),
                "param_error_std": float(np.std([r["param_error"] for r in res], ddof=1)) if runs > 1 else 0.0,
            }
        paper = [{"loops": n, "params": dict(zip(CASES["joint"], p, strict=True)), "total_error_printed": e,
                  "param_error_eq24": param_error([*p, 0.0], p_true)} for n, p, e in PAPER_T20[label]]
        out[label] = {"measured": rows, "paper": paper}
    return out


def timing(settings, motor):
    t0 = time.perf_counter()
    identify("rcoa", "full", 1, settings, motor)
    first = time.perf_counter() - t0
    walls, loops = [], 0
    for _ in range(3):
        r = identify("rcoa", "full", 1, settings, motor)
        walls.append(r["wall_s"])
        loops = r["loops"]
    return {"first_call_s": first, "warm_wall_s_median": float(np.median(walls)), "warm_wall_s": walls,
            "loops": loops, "us_per_evaluation": 1e6 * float(np.median(walls)) / loops, "goal_s": 1.0,
            "meets_goal": bool(np.median(walls) <= 1.0)}


def eq24_check(motor):
    p_true = true_params(motor)
    rows = {k: {"paper": pe, "recomputed": param_error(p, p_true)} for k, (p, pe) in PAPER_PARAM_ROWS.items()}
    try:
        from scipy.optimize import nnls

        names = [k for k in PAPER_PARAM_ROWS if "as printed" not in k]
        a = np.array([np.abs(np.array(PAPER_PARAM_ROWS[k][0]) - p_true) for k in names])
        b = np.array([PAPER_PARAM_ROWS[k][1] for k in names])
        wts, res = nnls(a, b)
        fit = {"weights_Ra_La_Bm_J_K_TL": wts.tolist(), "residual": float(res),
               "note": "best non-negative weights over the rows; no weighting reproduces the printed column"}
    except ImportError:  # pragma: no cover
        fit = None
    return {"formula": "|dRa| + |dBm| + 10 |dJ| + 100 |dLa| + 0.1 |dTL| (eq. 24, no K term)", "rows": rows,
            "nnls_fit": fit}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10, help="seeds per optimiser (paper: 10)")
    ap.add_argument("--quick", action="store_true", help="3 seeds, for a smoke run")
    args = ap.parse_args(argv)
    runs = 3 if args.quick else args.runs
    settings = load_settings()
    motor = load_motor(settings["motor"])
    t0 = time.perf_counter()
    out = {"benchmark": "paper001_tables", "runs": runs}
    out["timing"] = timing(settings, motor)
    out["tables_7_9"] = rough_tables()
    out["table_10"] = table_10(runs)
    out["table_11"] = table_11(runs)
    out["table_15"] = table_15(runs)
    out["tables_13_14"] = tables_13_14(runs)
    out["table_20"] = table_20(runs, settings)
    out["table_27"] = table_27(runs, settings, motor)
    out["eq24_check"] = eq24_check(motor)
    out["wall_s_total"] = time.perf_counter() - t0
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
