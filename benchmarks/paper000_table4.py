"""Paper 000, Table 4 from fresh runs: ISE mean, std, min, max over seeds per strategy and condition.

    python benchmarks/paper000_table4.py [--tuner catscg] [--seeds 30] [--workers 2]

Prints one JSON object: our table, the paper's, and the relative difference of the means.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

PAPER_TABLE4 = {  # mean, std, min, max (paper 000, Table 4)
    "noc": {"catscg": (25.0690, 0.5515, 24.7177, 26.7540), "ode": (25.7099, 0.6303, 24.8184, 26.5760),
            "oga": (25.6657, 0.6827, 24.7470, 26.4691), "opso": (26.1632, 0.4290, 24.8573, 26.9761)},
    "doc": {"catscg": (28.2791, 1.0214, 27.3197, 31.3868), "ode": (28.7739, 0.9620, 27.2317, 30.6307),
            "oga": (28.8977, 0.8481, 27.1414, 30.0556), "opso": (29.5448, 0.6452, 27.7060, 30.9074)},
}


def one(job):
    tuner, condition, strategy, seed = job
    from hil.config import build_run
    from hil.runs.simulate import run_closed_loop

    cfg = build_run(scenario=condition, tuner=tuner, seed=seed)
    r = run_closed_loop(cfg, strategy=strategy).summary()
    return condition, strategy, seed, r["ise"], r["cycle_us"]["p99"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tuner", default="catscg")
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = [(a.tuner, c, s, seed) for c in ("noc", "doc") for s in ("catscg", "ode", "oga", "opso")
            for seed in range(1, a.seeds + 1)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as ex:
        results = list(ex.map(one, jobs, chunksize=4))
    table, p99 = {}, {}
    for c, s, _seed, ise, cp99 in results:
        table.setdefault(c, {}).setdefault(s, []).append(ise)
        p99[f"{c}/{s}"] = max(p99.get(f"{c}/{s}", 0.0), cp99)
    out = {"tuner": a.tuner, "seeds": a.seeds, "wall_s": time.perf_counter() - t0, "table4": {},
           "cycle_us_p99_max": p99}
    for c, rows in table.items():
        out["table4"][c] = {}
        for s, v in rows.items():
            v = np.array(v)
            mean = float(v.mean())
            paper = PAPER_TABLE4[c][s]
            out["table4"][c][s] = {
                "mean": mean, "std": float(v.std(ddof=1)), "min": float(v.min()), "max": float(v.max()),
                "paper": dict(zip(("mean", "std", "min", "max"), paper, strict=True)),
                "mean_rel_diff": (mean - paper[0]) / paper[0],
            }
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
