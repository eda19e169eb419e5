"""Cost of recording: wall time of a 3 s DOC run with and without its MCAP record.

    python benchmarks/bench_record.py [--runs 5] [--netns NAME]
    python benchmarks/bench_record.py --simulate [--runs 5]

Bench (lockstep): the host's wall time. With --netns (root; made with scripts/netns-bus.sh up NAME)
drive and host are two processes over udp_multicast, the product's shape; without it, both share
one process on the virtual bus (where the recorder competes with the drive thread for the GIL: a
worst case). --simulate: `hil simulate --record` in process, timed from the start of the run to
the closed file (truth trace, summary and footer included). Prints one JSON object: median wall
with and without recording, overhead %, record bytes per simulated second.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def one(netns: str | None, record: Path | None) -> dict:
    cfg = "configs/bench/lockstep-netns.yaml" if netns else "configs/bench/lockstep-virtual.yaml"
    cmd = [sys.executable, "-m", "hil.cli", "bench", "--config", cfg, "--spawn-drive", "--set", "run.scenario=doc",
           "--json"]
    if record:
        cmd += ["--record", str(record)]
    if netns:
        cmd = ["ip", "netns", "exec", netns, *cmd]
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, timeout=300, check=True)
    return json.loads(out.stdout)


def one_simulate(record: Path | None) -> dict:
    import time

    from hil.config import build_run
    from hil.record.writer import Recorder
    from hil.runs.simulate import run_closed_loop

    cfg = build_run(None, scenario="doc")
    t0 = time.perf_counter()
    if record is None:
        r = run_closed_loop(cfg)
    else:
        rec = Recorder(record)
        rec.config(cfg)
        r = run_closed_loop(cfg, recorder=rec)
        rec.summary(dict(r.summary(), log=str(record)))
        rec.finish()
    return {"wall_s": time.perf_counter() - t0, "sim_s": r.sim_s}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--netns", help="network namespace for the cross-process bus")
    ap.add_argument("--simulate", action="store_true", help="time hil simulate --record in process instead")
    a = ap.parse_args()
    run_one = (lambda _netns, record: one_simulate(record)) if a.simulate else one
    rec = Path(tempfile.mkdtemp()) / "run.mcap"
    run_one(a.netns, None)   # warm the kernels' cache
    run_one(a.netns, rec)    # and the recorder's imports
    with_rec, without = [], []
    for _ in range(a.runs):   # alternate, so a slow spell hits both
        without.append(run_one(a.netns, None)["wall_s"])
        s = run_one(a.netns, rec)
        with_rec.append(s["wall_s"])
    m_with, m_without = statistics.median(with_rec), statistics.median(without)
    size = rec.stat().st_size
    shape = "udp_multicast (2 processes)" if a.netns else "virtual (1 process)"
    json.dump({"run": "hil simulate (in process)" if a.simulate else f"hil bench over {shape}", "runs": a.runs,
               "wall_s_without": m_without, "wall_s_with": m_with,
               "overhead_pct": 100.0 * (m_with - m_without) / m_without,
               "record_bytes": size, "bytes_per_sim_s": size / s["sim_s"], "goal_overhead_pct": 10.0,
               "all_without": without, "all_with": with_rec}, sys.stdout)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
