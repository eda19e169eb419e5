"""What this plant allows: the ISE floor of paper 000's scenario under a +-250 V drive.

    python benchmarks/paper000_floor.py [--condition noc]

Prints one JSON object with
- the ISE of fixed PI gains over a grid of (kp, ki) in the tuner's bounds [0, 200]^2, and the best;
- the ISE of the first 5 ms (before the paper's first tuning instant) whatever the gains, and of
  a near-bang-bang loop (kp = 1e4) that holds u at the +-250 V limit until the speed arrives,
  segment by segment (start-up, the steps at 1 s and 2 s): a lower bound for any PI tuning;
- the same start-up segment for an unsaturated drive, to show what saturation costs.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--condition", default="noc")
    a = ap.parse_args()
    from hil.config import build_run
    from hil.runs.simulate import run_closed_loop

    cfg = build_run(scenario=a.condition, tuner="catscg")
    grid = [0.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 150.0, 200.0]
    rows = []
    for kp in grid:
        for ki in grid:
            r = run_closed_loop(cfg, strategy="fixed", gains=(kp, ki))
            rows.append({"kp": kp, "ki": ki, "ise": r.ise, "ise_first_5ms": r.ise_first_5ms})
    best = min(rows, key=lambda r: r["ise"])
    r = run_closed_loop(cfg, strategy="fixed", gains=(1e4, 0.0), decimate=1)
    t, e = r.trace[:, 0], r.trace[:, 8] - r.trace[:, 7]
    dt = cfg["tuner"]["dt_s"]
    seg = {name: float(np.sum(e[(t >= lo) & (t < hi)] ** 2) * dt)
           for name, lo, hi in (("startup_0_5ms", 0, 5e-3), ("step_1s", 1.0, 1.05), ("step_2s", 2.0, 2.05))}
    unsat = build_run(scenario=a.condition, tuner="catscg", sets=["motor.u_limit_V=null"])
    u = run_closed_loop(unsat, strategy="fixed", gains=(50.0, 200.0))
    out = {
        "condition": a.condition,
        "fixed_grid": rows,
        "best_fixed": best,
        "first_5ms_min_over_grid": min(r["ise_first_5ms"] for r in rows),
        "bang_bang": {"ise": r.ise, "segments": seg, "floor_sum": sum(seg.values())},
        "unsaturated_50_200": {"ise": u.ise, "ise_first_5ms": u.ise_first_5ms},
        "paper_catscg_mean": {"noc": 25.0690, "doc": 28.2791}[a.condition],
    }
    json.dump(out, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
