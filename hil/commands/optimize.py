"""Minimise a benchmark function F1-F7 of paper 001 with one optimiser; report x, f, P (eq. 13), loops.

Examples:
  hil optimize --function F3 --optimizer rcoa --seed 1 --json
  hil optimize --function F6 --n 5 --optimizer coa --map tent --K1 600 --eps 0.02
  hil optimize --function F1 --optimizer rcoa --map quadratic --map logistic --map logistic --x0 0.1
  hil optimize --function F7 --optimizer sa --runs 10 --json         # seeds SEED..SEED+9
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from hil.commands.common import emit

HELP = "minimise a benchmark function (F1-F7) with COA / R-COA / GA / SA and report P of eq. 13"
OPTIMIZERS = ("rcoa", "coa", "grcoa", "ga", "sa", "code", "ode", "oga", "opso")
_COA = ("rcoa", "coa", "grcoa")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--function", required=True, metavar="NAME", help="F1..F7 (or goldstein_price)")
    p.add_argument("--optimizer", default="rcoa", metavar="NAME", help=f"one of {', '.join(OPTIMIZERS)}")
    p.add_argument("--n", type=int, default=2, help="number of variables (F3, F4: only 2); default 2")
    p.add_argument("--seed", type=int, default=1, help="seed (COA: draws the initial chaotic value unless --x0)")
    p.add_argument("--runs", type=int, default=1, metavar="N", help="run seeds SEED..SEED+N-1 and summarise")
    c = p.add_argument_group("COA / R-COA (section 2)")
    c.add_argument("--map", dest="maps", action="append", metavar="NAME",
                   help="chaotic map of wave 1 (repeat for waves 2, 3): logistic, tent, sine, quadratic, lozi")
    for k in ("K1", "K2", "K3"):
        c.add_argument(f"--{k}", type=int, help=f"stall criterion {k} (evaluations without improvement)")
    c.add_argument("--eps", type=float, help="shrink fraction of the second wave (eq. 12)")
    c.add_argument("--delta", type=float, help="shrink fraction of the third wave (eq. 14)")
    c.add_argument("--amplifiers", choices=("centred", "printed", "generic"), help="reading of eqs. 12/14")
    c.add_argument("--follow", action="store_true", help="re-centre waves 2-3 on every improvement")
    c.add_argument("--x0", type=float, help="initial chaotic value in (0, 1) (the paper: 0.1)")
    p.add_argument("--max-evals", type=int, help="evaluation budget (0: none)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def _hyper(args, n: int) -> np.ndarray:
    from hil.optim import hyper_vector
    from hil.optim.coa import coa_hyper
    from hil.optim.matlab_ga import ga_hyper
    from hil.optim.sa import sa_hyper

    name = args.optimizer
    coa_opts = {"maps": args.maps, "K1": args.K1, "K2": args.K2, "K3": args.K3, "eps": args.eps,
                "delta": args.delta, "amplifiers": args.amplifiers, "max_evals": args.max_evals}
    if name in _COA:
        kw = {k: v for k, v in coa_opts.items() if v is not None}
        if args.follow:
            kw["follow"] = True
        if args.x0 is not None:
            kw["x0"] = args.x0
        return coa_hyper(name, **kw)
    used = [f"--{k}" for k, v in coa_opts.items() if v is not None and k != "max_evals"]
    if used or args.x0 is not None or args.follow:
        raise ValueError(f"{', '.join(used) or '--x0/--follow'} only apply to rcoa, coa, grcoa")
    if name == "ga":
        return ga_hyper(max_evals=args.max_evals or 0)
    if name == "sa":
        return sa_hyper(max_evals=args.max_evals or 0)
    np_ = 10 * n
    gmax = max(1, (args.max_evals or 5000) // np_ - 1)
    return hyper_vector(name, {"NP": np_, "Gmax": gmax, "CR": 0.9, "F": 0.5})


def _one(args, bench, hyper, seed: int) -> dict:
    from hil.objectives.benchmarks import precision_index
    from hil.optim import OptimizerState, minimize
    from hil.optim.coa import minimize_staged

    lo, hi = bench.bounds(args.n)
    state = OptimizerState.from_seed(seed)
    ctx = np.zeros(1)
    t0 = time.perf_counter()
    if args.optimizer in _COA:
        r = minimize_staged(bench.problem, ctx, lo, hi, hyper, state)
        loops = r.loops[: r.waves]
    else:
        r = minimize(args.optimizer, bench.problem, ctx, lo, hi, hyper, state)
        loops = [r.evaluations]
    wall = time.perf_counter() - t0
    name = bench.label or bench.problem
    return {"function": name, "optimizer": args.optimizer, "n": args.n, "seed": seed,
            "x": [float(v) for v in r.x], "f": float(r.cost), "f_star": float(bench.f_star(args.n)),
            "P": precision_index(r.x, name), "loops": loops, "evaluations": int(r.evaluations), "wall_s": wall}


def run(args: argparse.Namespace) -> int:
    from hil.objectives.benchmarks import get

    if args.optimizer not in OPTIMIZERS:
        raise ValueError(f"unknown optimizer {args.optimizer!r}; known: {', '.join(OPTIMIZERS)}")
    if args.runs < 1:
        raise ValueError(f"--runs must be >= 1, got {args.runs}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.max_evals is not None and args.max_evals < 0:
        raise ValueError(f"--max-evals must be >= 0, got {args.max_evals}")
    bench = get(args.function)
    bench.check_n(args.n)
    hyper = _hyper(args, args.n)
    runs = [_one(args, bench, hyper, s) for s in range(args.seed, args.seed + args.runs)]
    if args.runs == 1:
        out = runs[0]
        emit(out, args.json, [
            f"{out['function']} (n = {out['n']}) by {out['optimizer']}, seed {out['seed']}",
            f"  x       {np.array2string(np.array(out['x']), precision=6)}",
            f"  f       {out['f']:.8g}   (minimum {out['f_star']:.8g})",
            f"  P       {out['P']:.4e}",
            f"  loops   {out['loops']}  ({out['evaluations']} evaluations, {out['wall_s']:.4f} s)",
        ])
        return 0
    ps = np.array([r["P"] for r in runs])
    out = {"function": runs[0]["function"], "optimizer": args.optimizer, "n": args.n,
           "seeds": [r["seed"] for r in runs], "P": {"median": float(np.median(ps)), "mean": float(ps.mean()),
                                                      "max": float(ps.max())},
           "f": [r["f"] for r in runs], "evaluations_mean": float(np.mean([r["evaluations"] for r in runs])),
           "wall_s": float(sum(r["wall_s"] for r in runs)), "runs": runs}
    emit(out, args.json, [
        f"{out['function']} (n = {out['n']}) by {out['optimizer']}: {args.runs} runs",
        f"  P median {out['P']['median']:.4e}  mean {out['P']['mean']:.4e}  max {out['P']['max']:.4e}",
        f"  evaluations mean {out['evaluations_mean']:.0f}, {out['wall_s']:.3f} s",
    ])
    return 0
