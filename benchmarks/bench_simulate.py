"""Speed of `hil simulate`: a warm 3 s CATSCG run, its tuning cycles, and the numba compile cost.

    python benchmarks/bench_simulate.py [--repeats 5] [--condition noc] [--tuner catscg] [--no-cold]
    python benchmarks/bench_simulate.py --tuner catscg --against catscg-euler [--repeats 5] [--no-cold]

Prints one JSON object:
- warm: wall time (s) of a 3 s BLDC run with CATSCG (600 tuning cycles) once the kernels are
  loaded, median/min/max over `repeats` runs (goal of the paper-literal catscg-paper: median
  <= 0.25 s; none for the default tuner, whose 5 ms prediction costs ~4x more);
- cycle_us: identification + prediction time per tuning cycle, p50/p99/max pooled over the warm
  runs (goal: p99 within the host allowance of the bench configs: 500 us for catscg-paper, 800 us
  for the default catscg; the period is 5 ms);
- cold: child processes running the same scenario twice, (a) with NUMBA_CACHE_DIR set to a fresh
  empty directory (every kernel compiled: first run minus second run is the compile time) and
  (b) with that now filled cache (a new process loading the cached kernels).

With --against T2, the two tuners run side by side in this one process: `repeats` rounds, each
running both (the order alternating from round to round), and the JSON gives each one's warm
runs and cycles (`tuners`: p50/p99/max, identification and prediction p50, the transient cycles'
p50/p99) and their ratios (`ratio`: --tuner over --against; issue 21's goal: cycle p50 and p99 at
most 0.25 of catscg-euler's), with the machine (lscpu's model name, load). Only ratios measured
in one run are to be trusted on a shared machine. Each tuner's `p99_best_of_repeats` (and its
ratio, `cycle_p99_best_of_repeats`) tells the tuner's own tail from the machine's: the runs are
deterministic, so each cycle is timed `repeats` times; the p99 over cycles of each one's fastest
time keeps the costly cycles (a step's transient horizon) and drops an interruption or a slow
spell of the machine, which seldom hits the same cycle twice. It is a diagnostic: the goal is
judged on the pooled p99.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

GOALS = {"catscg-paper": (0.25, 500.0)}   # tuner -> (warm median s, cycle p99 us)
GOAL_DEFAULT = (None, 800.0)             # the other tuners: the bench configs' host allowance
GOAL_RATIO = 0.25                        # --against: cycle p50 and p99 over the other tuner's (issue 21)

# run in a child: import, two runs of the scenario, timings as one JSON line
CHILD = r"""
import json, sys, time
t0 = time.perf_counter()
from hil.config import build_run
from hil.runs.simulate import run_closed_loop
t1 = time.perf_counter()
cfg = build_run(scenario=sys.argv[1], seed=1, tuner=sys.argv[2])
walls = []
for _ in range(2):
    t = time.perf_counter()
    r = run_closed_loop(cfg)
    walls.append(time.perf_counter() - t)
print(json.dumps({"import_s": t1 - t0, "first_run_s": walls[0], "second_run_s": walls[1], "ise": r.ise}))
"""


def _child(scenario: str, tuner: str, cache_dir: str) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-c", CHILD, scenario, tuner], capture_output=True, text=True, env=env,
                         timeout=900)
    total = time.perf_counter() - t
    if res.returncode != 0:
        raise RuntimeError(f"child failed ({res.returncode}):\n{res.stderr}")
    out = json.loads(res.stdout.strip().splitlines()[-1])
    out["process_s"] = total
    out["compile_s"] = out["first_run_s"] - out["second_run_s"]
    return out


def _pct(values, q):
    import numpy as np

    return float(np.percentile(np.asarray(values), q))


def _stats(runs: list) -> dict:
    """Cycle statistics (us) pooled over warm runs (hil.runs.simulate.RunResult)."""
    import numpy as np

    total = [c.total_us for r in runs for c in r.cycles]
    trans = [c.total_us for r in runs for c in r.cycles if c.extra.get("transient")]
    out = {"n": len(total), "p50": _pct(total, 50), "p99": _pct(total, 99), "max": max(total),
           "identification_p50": _pct([c.id_us for r in runs for c in r.cycles], 50),
           "prediction_p50": _pct([c.pred_us for r in runs for c in r.cycles], 50),
           "transient_cycles": len(trans)}
    if len({len(r.cycles) for r in runs}) == 1:   # (the same cycles in every run: each one's fastest)
        best = np.array([[c.total_us for c in r.cycles] for r in runs]).min(axis=0)
        out["p99_best_of_repeats"] = _pct(best, 99)
    if trans:
        out.update(transient_p50=_pct(trans, 50), transient_p99=_pct(trans, 99))
    return out


def against(a) -> dict:
    """--tuner and --against side by side in this process, interleaved (see the module's docstring)."""
    from hil.config import build_run
    from hil.host import rtsched
    from hil.runs.simulate import run_closed_loop
    from hil.sysinfo import machine

    names = [a.tuner, a.against]
    cfgs = {n: build_run(scenario=a.condition, seed=1, tuner=n) for n in names}
    first = {n: run_closed_loop(cfgs[n]) for n in names}     # loads (or compiles) every kernel
    rtsched.freeze_heap()   # as the host runs: the collector does not walk start-up's objects in a cycle
    runs, walls = {n: [] for n in names}, {n: [] for n in names}
    for k in range(a.repeats):
        for n in (names if k % 2 == 0 else names[::-1]):
            t = time.perf_counter()
            runs[n].append(run_closed_loop(cfgs[n]))
            walls[n].append(time.perf_counter() - t)
    tuners = {}
    for n in names:
        ises = [r.ise for r in runs[n]]
        tuners[n] = {"ise": first[n].ise, "ise_after_startup": first[n].ise_after_startup,
                     "deterministic": len(set(ises)) == 1 and ises[0] == first[n].ise,
                     "warm": {"median_s": statistics.median(walls[n]), "runs_s": walls[n]},
                     "cycle_us": _stats(runs[n])}
    ta, tb = tuners[a.tuner]["cycle_us"], tuners[a.against]["cycle_us"]
    ratio = {"cycle_p50": ta["p50"] / tb["p50"], "cycle_p99": ta["p99"] / tb["p99"],
             "identification_p50": ta["identification_p50"] / tb["identification_p50"],
             "prediction_p50": ta["prediction_p50"] / tb["prediction_p50"],
             "warm_median": tuners[a.tuner]["warm"]["median_s"] / tuners[a.against]["warm"]["median_s"]}
    if "p99_best_of_repeats" in ta and "p99_best_of_repeats" in tb:
        ratio["cycle_p99_best_of_repeats"] = ta["p99_best_of_repeats"] / tb["p99_best_of_repeats"]
    if "transient_p50" in ta and "transient_p50" in tb:
        ratio["transient_p50"] = ta["transient_p50"] / tb["transient_p50"]
    return {"benchmark": "simulate-against", "machine": machine(),
            "scenario": f"bldc {a.condition} seed 1, 3 s", "tuner": a.tuner, "against": a.against,
            "repeats": a.repeats, "tuners": tuners, "ratio": ratio, "goal_ratio": GOAL_RATIO,
            "meets_goal": ratio["cycle_p50"] <= GOAL_RATIO and ratio["cycle_p99"] <= GOAL_RATIO}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--condition", default="noc", help="scenario name (noc, doc)")
    ap.add_argument("--tuner", default="catscg",
                    help="tuner config name (catscg: the default; catscg-paper: the paper-literal settings)")
    ap.add_argument("--against", default=None, metavar="TUNER",
                    help="a second tuner run side by side in this process (e.g. catscg-euler): ratios of the cycles")
    ap.add_argument("--no-cold", action="store_true", help="skip the cold-start child processes")
    a = ap.parse_args()
    if a.against:
        out = against(a)
        if not a.no_cold:
            with tempfile.TemporaryDirectory(prefix="hil-numba-cold-") as d:
                cold, cached = _child(a.condition, a.tuner, d), _child(a.condition, a.tuner, d)
            out["cold"] = {"tuner": a.tuner, "fresh_cache": cold, "filled_cache": cached,
                           "compile_s": cold["compile_s"], "cache_load_s": cached["compile_s"],
                           "same_ise_as_in_process": cold["ise"] == out["tuners"][a.tuner]["ise"] == cached["ise"]}
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
        return 0

    from hil.config import build_run
    from hil.runs.simulate import run_closed_loop

    cfg = build_run(scenario=a.condition, seed=1, tuner=a.tuner)
    goal_warm, goal_p99 = GOALS.get(a.tuner, GOAL_DEFAULT)
    t = time.perf_counter()
    first = run_closed_loop(cfg)          # loads (or compiles) every kernel
    first_s = time.perf_counter() - t
    walls, cycle_us, id_us, ises = [], [], [], []
    for _ in range(a.repeats):
        t = time.perf_counter()
        r = run_closed_loop(cfg)
        walls.append(time.perf_counter() - t)
        cycle_us.extend(c.total_us for c in r.cycles)
        id_us.extend(c.id_us for c in r.cycles)
        ises.append(r.ise)
    out = {
        "benchmark": "simulate",
        "scenario": f"bldc {a.condition} {a.tuner} seed 1, 3 s",
        "cycles_per_run": len(first.cycles),
        "deterministic": len(set(ises)) == 1 and ises[0] == first.ise,
        "in_process_first_run_s": first_s,
        "warm": {"repeats": a.repeats, "median_s": statistics.median(walls), "min_s": min(walls),
                 "max_s": max(walls), "runs_s": walls, "goal_s": goal_warm,
                 "meets_goal": None if goal_warm is None else statistics.median(walls) <= goal_warm},
        "cycle_us": {"n": len(cycle_us), "p50": _pct(cycle_us, 50), "p99": _pct(cycle_us, 99),
                     "max": max(cycle_us), "identification_p50": _pct(id_us, 50),
                     "goal_p99": goal_p99, "meets_goal": _pct(cycle_us, 99) <= goal_p99},
    }
    if not a.no_cold:
        with tempfile.TemporaryDirectory(prefix="hil-numba-cold-") as d:
            cold = _child(a.condition, a.tuner, d)
            cached = _child(a.condition, a.tuner, d)
        out["cold"] = {
            "fresh_cache": cold,
            "filled_cache": cached,
            "compile_s": cold["compile_s"],
            "cache_load_s": cached["compile_s"],
            "same_ise_as_in_process": cold["ise"] == first.ise == cached["ise"],
        }
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
