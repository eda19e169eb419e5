"""Where in time a tuner loses (or wins) against fixed gains: the squared speed error in bins.

    python benchmarks/where_ise.py --condition doc --seeds 10                  # default tuner vs (50, 200)
    python benchmarks/where_ise.py --condition doc --seeds 10 --set tuner.prediction.gain_move_fraction=1
    python benchmarks/where_ise.py --condition payload --kp 200 --ki 150 --bin-ms 5

Runs the scenario in process (hil.runs.simulate.run_closed_loop) for seeds 1..N, with the tuner (after
any --set) and with fixed gains (--kp, --ki), and integrates (ref - w_true)^2 dt (rad^2/s) in bins
of --bin-ms. Prints ONE JSON object: the machine, the means over the seeds of ise_after_startup
for both, the difference from the first full bin after start-up on (rad^2/s), the --top bins whose
difference is largest in size (t0 s, tuner, fixed, difference), and the difference summed per
100 ms. Two worker processes.
"""

from __future__ import annotations

import argparse
import json
from multiprocessing import Pool

import numpy as np

from hil.config import build_run
from hil.runs.simulate import run_closed_loop
from hil.sysinfo import machine


def _bins(job):
    condition, seed, sets, gains, bin_s = job
    cfg = build_run(scenario=condition, seed=seed, sets=sets)
    r = run_closed_loop(cfg, strategy="fixed" if gains else None, gains=gains, decimate=1)
    t, w, ref = r.trace[:, 0], r.trace[:, 7], r.trace[:, 8]
    k = np.floor(t / bin_s + 1e-9).astype(int)
    e2 = np.bincount(k, weights=(ref - w) ** 2 * cfg["tuner"]["dt_s"], minlength=round(t[-1] / bin_s) + 1)
    return e2, r.ise_after_startup


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--condition", default="doc", help="scenario name (configs/scenarios)")
    p.add_argument("--seeds", type=int, default=10, help="seeds 1..N")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="PATH=VALUE",
                   help="override a run field for the tuner's runs (repeatable)")
    p.add_argument("--kp", type=float, default=50.0, help="fixed proportional gain (V s/rad)")
    p.add_argument("--ki", type=float, default=200.0, help="fixed integral gain (V/rad)")
    p.add_argument("--bin-ms", type=float, default=10.0, help="bin width (ms)")
    p.add_argument("--top", type=int, default=12, help="bins to list")
    a = p.parse_args()
    bin_s = a.bin_ms * 1e-3
    seeds = range(1, a.seeds + 1)
    jobs = [(a.condition, s, a.sets, None, bin_s) for s in seeds]
    jobs += [(a.condition, s, [], (a.kp, a.ki), bin_s) for s in seeds]
    with Pool(2) as pool:
        res = pool.map(_bins, jobs)
    n = min(r[0].size for r in res)
    tuned = np.mean([r[0][:n] for r in res[:a.seeds]], axis=0)
    fixed = np.mean([r[0][:n] for r in res[a.seeds:]], axis=0)
    diff = tuned - fixed
    cfg = build_run(scenario=a.condition, sets=a.sets)
    startup_s = cfg["tuner"]["first_tuning_s"] + cfg["tuner"]["period_s"]
    first = int(np.ceil(startup_s / bin_s - 1e-9))
    per = max(1, round(0.1 / bin_s))
    top = sorted(range(first, n), key=lambda i: -abs(diff[i]))[:a.top]
    out = {
        "benchmark": "where_ise", "machine": machine(), "condition": a.condition, "seeds": a.seeds,
        "sets": a.sets, "fixed_gains": [a.kp, a.ki], "bin_s": bin_s,
        "ise_after_startup": {"tuner": float(np.mean([r[1] for r in res[:a.seeds]])),
                              "fixed": float(np.mean([r[1] for r in res[a.seeds:]]))},
        "difference_from_s": first * bin_s, "difference": float(diff[first:].sum()),
        "top_bins": [{"t0_s": round(i * bin_s, 9), "tuner": float(tuned[i]), "fixed": float(fixed[i]),
                      "difference": float(diff[i])} for i in top],
        "difference_per_100ms": [round(float(diff[j:j + per].sum()), 6) for j in range(0, n, per)],
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
