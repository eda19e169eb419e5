"""The identification stage (eq. 15) solved by our CODE/ODE kernel vs scipy's differential_evolution.

    python benchmarks/bench_identification_vs_scipy.py [--condition doc] [--at 0.6] [--ours 300] [--scipy 20]

The window is real: a CATSCG closed loop (plant kernel + tuner, as `hil simulate` runs it) is run
up to the tuning instant nearest `--at` seconds, and the tuner's input there (n_w + 1 measured
states and n_w voltages) is packed into the identification context. Both sides minimise the same
numba cost (7 parameters Theta, the bounds of section 4.1 from the tuner config) with the same
budget: NP = 25, Gmax = 10, i.e. 275 evaluations; scipy gets `init` = a 25-row population (so
its population is 25 too), maxiter = 10, polish = False, tol = atol = 0 (no early stop),
DE/rand/1/bin with F = 0.5, CR = 0.5 and generational ('deferred') updating, like ours.

Two settings: "cold" (random initial population on both sides) and "elite" (the tuner's previous
Theta as a member of the initial population: our elite, scipy's x0), as the tuner calls it.
scipy calls the cost once per candidate through Python (its ordinary use) and, for reference, once
per generation with the whole population (vectorized=True) through our batched kernel.

Prints one JSON object: wall times per solve (median over repeats), the ratio scipy / ours
(goal >= 20), and the costs reached (median over seeds).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

import numpy as np

GOAL_RATIO = 20.0


def capture_window(condition: str, at_s: float, seed: int = 1):
    """(ctx, lo, hi, elite, step) of the identification stage at the tuning instant nearest at_s."""
    from firmware_sim.plant import N_TRACE, advance_bldc, measure_bldc
    from firmware_sim.scenario import Plant
    from hil.config import build_run
    from hil.objectives.catscg_bldc import ID_HEADER
    from hil.protocol.schedule import tuning_steps
    from hil.tuner.catscg import Catscg

    cfg = build_run(scenario=condition, seed=seed)
    motor, scen, tcfg = cfg["motor"], cfg["scenario"], cfg["tuner"]
    plant = Plant.from_config(motor, scen, seed)
    tuner = Catscg(motor, tcfg, seed)
    dt = tcfg["dt_s"]
    instants = tuning_steps(tcfg, round(scen["duration_s"] / dt))
    target = int(instants[np.argmin(np.abs(instants * dt - at_s))])
    x = plant.x0.copy()
    gains = np.array([tcfg["initial_gains"]["kp"], tcfg["initial_gains"]["ki"]])
    meas = np.empty(5)
    k = 0
    for k_l in instants[instants <= target]:
        n = int(k_l) - k
        trace = np.empty((n, N_TRACE))
        advance_bldc(x, k, n, dt, plant.p_nom, plant.pole_pairs, gains, plant.u_limit, plant.ref_t, plant.ref_v,
                     plant.scen, plant.drift_amp, plant.drift_omega, plant.shape, plant.noise_seed, trace)
        k = int(k_l)
        hist = trace[-tuner.n_w:]
        measure_bldc(x, k, plant.scen, plant.noise_seed, meas)
        states = np.vstack([hist[:, :5], meas])
        u = np.ascontiguousarray(hist[:, 5])
        if k == target:
            ctx = np.zeros(ID_HEADER + 5 * (tuner.n_w + 1) + tuner.n_w)
            ctx[:ID_HEADER] = [float(motor["pole_pairs"]), dt, tuner.n_w,
                               0.0 if tcfg["identification"]["integration"] == "backward" else 1.0]
            ctx[ID_HEADER:ID_HEADER + 5 * (tuner.n_w + 1)] = states.ravel()
            ctx[ID_HEADER + 5 * (tuner.n_w + 1):] = u
            return ctx, tuner.id_lo.copy(), tuner.id_hi.copy(), tuner.theta.copy(), k, tcfg["optimizer"]
        ref = plant.reference(k * dt + np.arange(tuner.n_ref) * tuner.pred_dt)
        gains = np.array(tuner.cycle(k, states, u, ref).gains)
    raise RuntimeError("no tuning instant reached")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--condition", default="doc")
    ap.add_argument("--at", type=float, default=0.6, help="tuning instant (s) whose window is used")
    ap.add_argument("--ours", type=int, default=300, help="solves (seeds) on our side")
    ap.add_argument("--scipy", type=int, default=20, help="solves (seeds) on scipy's side")
    a = ap.parse_args()

    from scipy.optimize import differential_evolution

    from hil.objectives.dispatch import KINDS, evaluate, evaluate_batch
    from hil.optim import OptimizerState, hyper_vector, minimize

    ctx, lo, hi, elite, step, opt = capture_window(a.condition, a.at)
    kind = KINDS["bldc_identification"]
    np_, gmax = int(opt["NP"]), int(opt["Gmax"])
    budget = np_ * (gmax + 1)
    bounds = list(zip(lo, hi, strict=True))
    d = lo.shape[0]

    counted = [0]   # candidates evaluated, counted here (scipy's nfev counts calls when vectorized)

    def cost(theta):
        counted[0] += 1
        return evaluate(kind, np.ascontiguousarray(theta), ctx)[0]

    def cost_vec(thetas):  # scipy passes (d, S)
        xs = np.ascontiguousarray(thetas.T)
        counted[0] += xs.shape[0]
        c, v = np.empty(xs.shape[0]), np.empty(xs.shape[0])
        evaluate_batch(kind, xs, ctx, c, v)
        return c

    def ours(method, seed, use_elite):
        st = OptimizerState.from_seed(seed, 1)
        t = time.perf_counter()
        r = minimize(method, kind, ctx, lo, hi, hyper_vector(method, opt), st, elite=elite if use_elite else None)
        return time.perf_counter() - t, r.cost, r.evaluations

    def scipy_de(seed, use_elite, vectorized):
        rng = np.random.default_rng(seed)
        init = lo + rng.random((np_, d)) * (hi - lo)
        kw = {"x0": elite} if use_elite else {}
        counted[0] = 0
        t = time.perf_counter()
        r = differential_evolution(cost_vec if vectorized else cost, bounds, strategy="rand1bin", maxiter=gmax,
                                   popsize=np_, init=init, mutation=0.5, recombination=0.5, tol=0.0, atol=0.0,
                                   polish=False, updating="deferred", vectorized=vectorized, rng=rng, **kw)
        return time.perf_counter() - t, float(r.fun), counted[0]

    # warm both sides (numba dispatch, scipy imports)
    ours("code", 0, True)
    ours("ode", 0, True)
    scipy_de(0, True, False)
    scipy_de(0, True, True)

    out = {
        "benchmark": "identification_vs_scipy",
        "window": {"condition": a.condition, "step": step, "t_s": step * ctx[1], "n_w": int(ctx[2]),
                   "integration": "backward" if ctx[3] == 0.0 else "forward"},
        "dimensions": d,
        "bounds": {"lo": lo.tolist(), "hi": hi.tolist()},
        "budget": {"NP": np_, "Gmax": gmax, "evaluations": budget},
        "cost_at_elite": cost(elite),
        "goal_ratio": GOAL_RATIO,
    }
    for setting, use_elite in (("cold", False), ("elite", True)):
        res = {}
        for method in ("code", "ode"):
            runs = [ours(method, s, use_elite) for s in range(1, a.ours + 1)]
            assert all(r[2] == budget for r in runs), "evaluation count differs from NP (Gmax + 1)"
            res[method] = {"median_s": statistics.median(r[0] for r in runs), "solves": len(runs),
                           "cost_median": statistics.median(r[1] for r in runs),
                           "cost_best": min(r[1] for r in runs), "evaluations": runs[0][2]}
        for name, vec in (("scipy", False), ("scipy_vectorized", True)):
            runs = [scipy_de(s, use_elite, vec) for s in range(1, a.scipy + 1)]
            res[name] = {"median_s": statistics.median(r[0] for r in runs), "solves": len(runs),
                         "cost_median": statistics.median(r[1] for r in runs),
                         "cost_best": min(r[1] for r in runs), "evaluations": runs[0][2],
                         "evaluations_match": all(r[2] == budget for r in runs)}
        sc = res["scipy"]["median_s"]
        res["ratio_scipy_over_code"] = sc / res["code"]["median_s"]
        res["ratio_scipy_over_ode"] = sc / res["ode"]["median_s"]
        res["ratio_scipy_vectorized_over_code"] = res["scipy_vectorized"]["median_s"] / res["code"]["median_s"]
        res["meets_goal"] = res["ratio_scipy_over_code"] >= GOAL_RATIO
        out[setting] = res
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
